#include "fit.h"

#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>

#include "cmaes.h"
#include "orderstats.h"
#include "rng.h"

void sp_fit_options_default(sp_fit_options *o)
{
    memset(o, 0, sizeof *o);
    o->energy = sp_energy_default_config();
    o->starts = 4;
    o->jitter = 0.15;
    o->sigma0 = 0.12;
    o->max_points = SP_FIT_DEFAULT_MAX_POINTS;
    o->seed = 1;
    o->param_cost = 0.008f;
    o->support_weight = 0.03f;
    o->support_samples = 512;
}

static int validate_points(const float *xyz, size_t n, sp_error *err)
{
    if (!xyz || n == 0)
        return sp_fail(err, SP_EINVAL, "empty point cloud");
    if (n < SP_FIT_MIN_POINTS)
        return sp_fail(err, SP_EINVAL, "%zu point%s: fitting needs at least %d", n,
                       n == 1 ? "" : "s", SP_FIT_MIN_POINTS);
    for (size_t i = 0; i < 3 * n; i++)
        if (!isfinite(xyz[i]))
            return sp_fail(err, SP_EINVAL, "point %zu: coordinate %c is %s", i / 3,
                           "xyz"[i % 3], isnan(xyz[i]) ? "NaN" : "infinite");
    return 0;
}

/* Chooses k of n indices, deterministic from the seed (a partial Fisher-Yates shuffle),
 * then sorts them so the kept points keep their input order. */
static int cmp_size(const void *a, const void *b)
{
    size_t x = *(const size_t *)a, y = *(const size_t *)b;
    return (x > y) - (x < y);
}

static size_t *choose_indices(size_t n, size_t k, uint64_t seed)
{
    size_t *idx = malloc(n * sizeof *idx);
    if (!idx)
        return NULL;
    for (size_t i = 0; i < n; i++)
        idx[i] = i;
    sp_rng rng;
    sp_rng_seed(&rng, seed);
    for (size_t i = 0; i < k; i++) {
        size_t j = i + (size_t)(sp_rng_uniform(&rng) * (double)(n - i));
        if (j >= n)
            j = n - 1;
        size_t t = idx[i];
        idx[i] = idx[j];
        idx[j] = t;
    }
    qsort(idx, k, sizeof *idx, cmp_size);
    return idx;
}

/* Bounds that ignore the outermost SP_FIT_BOUNDS_TRIM of the points on each side of each
 * axis: sensor noise pushes the extreme points out by a few sigma, and the bounding-box
 * term would otherwise inflate every fit by that much. */
static int robust_bounds(sp_cloud *c, sp_error *err)
{
    size_t n = c->n, cut = (size_t)(SP_FIT_BOUNDS_TRIM * (double)n);
    float *tmp = malloc(n * sizeof *tmp);
    if (!tmp)
        return sp_fail(err, SP_ENOMEM, "no memory for %zu points", n);
    const float *axes[3] = {c->x, c->y, c->z};
    for (int a = 0; a < 3; a++) {
        memcpy(tmp, axes[a], n * sizeof *tmp);
        sp_sort_floats(tmp, n);
        c->bounds.lo[a] = tmp[cut];
        c->bounds.hi[a] = tmp[n - 1 - cut];
    }
    free(tmp);
    return 0;
}

/* Median distance from a deterministic subset of the points to their nearest neighbour:
 * the scan's sampling spacing, below which a template surface counts as backed by points. */
static float point_spacing(const sp_cloud *c)
{
    enum { PROBES = 128 };
    float d[PROBES];
    size_t step = c->n > PROBES ? c->n / PROBES : 1;
    int m = 0;
    for (size_t k = 0; k < c->n && m < PROBES; k += step) {
        float best = INFINITY;
        for (size_t i = 0; i < c->n; i++) {
            if (i == k)
                continue;
            float dx = c->x[i] - c->x[k], dy = c->y[i] - c->y[k], dz = c->z[i] - c->z[k];
            float d2 = dx * dx + dy * dy + dz * dz;
            best = d2 < best ? d2 : best;
        }
        d[m++] = sqrtf(best);
    }
    sp_sort_floats(d, (size_t)m);
    return m ? d[m / 2] : 0.0f;
}

int sp_cloud_prepare(const float *xyz, size_t n, size_t max_points, uint64_t seed,
                     sp_cloud *out, sp_error *err)
{
    size_t *idx = NULL;
    memset(out, 0, sizeof *out);
    int rc = validate_points(xyz, n, err);
    if (rc)
        return rc;
    sp_bounds all = sp_bounds_of_points(xyz, n);
    float diag = sp_bounds_diagonal(&all);
    if (!(diag > 0.0f))
        return sp_fail(err, SP_EINVAL, "all %zu points are at one spot (%g, %g, %g): no "
                       "extent to fit", n, xyz[0], xyz[1], xyz[2]);
    if (max_points == 0)
        max_points = SP_FIT_DEFAULT_MAX_POINTS;
    size_t k = n < max_points ? n : max_points;
    if (k < n && !(idx = choose_indices(n, k, seed)))
        return sp_fail(err, SP_ENOMEM, "no memory to subsample %zu points", n);
    size_t kc = k / SP_FIT_COARSE_STRIDE >= SP_FIT_COARSE_MIN_POINTS ? k / SP_FIT_COARSE_STRIDE : 0;
    out->x = malloc(3 * (k + kc) * sizeof(float));
    if (!out->x) {
        free(idx);
        return sp_fail(err, SP_ENOMEM, "no memory for %zu points", k);
    }
    out->y = out->x + k;
    out->z = out->y + k;
    out->n = k;
    out->n_input = n;
    for (int a = 0; a < 3; a++)
        out->frame.centre[a] = 0.5f * (all.lo[a] + all.hi[a]);
    out->frame.scale = diag;
    for (size_t i = 0; i < k; i++) {
        const float *p = xyz + 3 * (idx ? idx[i] : i);
        float q[3];
        for (int a = 0; a < 3; a++)
            q[a] = (p[a] - out->frame.centre[a]) / diag;
        out->x[i] = q[0];
        out->y[i] = q[1];
        out->z[i] = q[2];
    }
    free(idx);
    if (kc) {
        out->n_coarse = kc;
        out->xc = out->z + k;
        out->yc = out->xc + kc;
        out->zc = out->yc + kc;
        for (size_t i = 0; i < kc; i++) {
            out->xc[i] = out->x[i * SP_FIT_COARSE_STRIDE];
            out->yc[i] = out->y[i * SP_FIT_COARSE_STRIDE];
            out->zc[i] = out->z[i * SP_FIT_COARSE_STRIDE];
        }
    }
    out->spacing = point_spacing(out);
    if (robust_bounds(out, err) != 0) {
        sp_cloud_clear(out);
        return err ? err->code : SP_ENOMEM;
    }
    return 0;
}

void sp_cloud_clear(sp_cloud *c)
{
    free(c->x); /* y, z and the coarse points live in the same block */
    memset(c, 0, sizeof *c);
}

sp_points sp_cloud_points(const sp_cloud *c)
{
    sp_points p = {c->x, c->y, c->z, c->n};
    return p;
}

void sp_frame_box_to_caller(const sp_frame *f, const sp_box *in, sp_box *out)
{
    for (int a = 0; a < 3; a++) {
        out->c[a] = in->c[a] * f->scale + f->centre[a];
        out->s[a] = in->s[a] * f->scale;
    }
}

void sp_frame_box_to_normalised(const sp_frame *f, const sp_box *in, sp_box *out)
{
    for (int a = 0; a < 3; a++) {
        out->c[a] = (in->c[a] - f->centre[a]) / f->scale;
        out->s[a] = in->s[a] / f->scale;
    }
}

/* The plane a left-right symmetric template mirrors the scan about: its root's mid-plane. */
static float mirror_plane(const sp_template *t, const sp_box *boxes)
{
    return t->symmetric_x ? boxes[0].c[0] : NAN;
}

/* What one energy evaluation needs. */
typedef struct {
    const sp_template *t;
    const sp_cloud *cloud;
    sp_points pts;
    const sp_energy_config *cfg;
} eval_ctx;

/* Fills starts[k * np ...] with the k-th initialisation; returns how many. */
static int build_starts(const sp_template *t, const sp_fit_options *o, double *starts)
{
    int np = t->n_params, n = 0;
    int want = o->starts < 1 ? 1 : o->starts > SP_FIT_MAX_STARTS ? SP_FIT_MAX_STARTS : o->starts;
    sp_template_start(t, starts);
    n++;
    for (int k = 0; k < o->n_inits && n < want; k++, n++)
        for (int i = 0; i < np; i++) {
            double lo = t->params[i].lo, hi = t->params[i].hi, v = o->inits[k * np + i];
            starts[n * np + i] = v < lo ? lo : v > hi ? hi : v;
        }
    sp_rng rng;
    sp_rng_seed(&rng, o->seed ^ 0x9e3779b97f4a7c15ull);
    for (; n < want; n++)
        for (int i = 0; i < np; i++) {
            double lo = t->params[i].lo, hi = t->params[i].hi;
            double v = t->params[i].start + o->jitter * (hi - lo) * (2.0 * sp_rng_uniform(&rng) - 1.0);
            starts[n * np + i] = v < lo ? lo : v > hi ? hi : v;
        }
    return n;
}

float sp_fit_support(const sp_box *boxes, int n_boxes, const sp_cloud *cloud, int samples)
{
    if (samples <= 0 || cloud->n == 0)
        return 0.0f;
    float *xyz = malloc(3 * (size_t)samples * sizeof *xyz);
    if (!xyz)
        return -1.0f;
    size_t m = sp_boxes_sample_surface(boxes, (size_t)n_boxes, (size_t)samples, 0x5eed, xyz);
    /* A surface spot within a few point spacings of the scan is backed; beyond that its
     * distance counts, up to the cap, so the term is the unsupported share of the surface. */
    const float slack = SP_FIT_SUPPORT_SLACK * cloud->spacing;
    double sum = 0.0;
    for (size_t s = 0; s < m; s++) {
        const float px = xyz[3 * s], py = xyz[3 * s + 1], pz = xyz[3 * s + 2];
        float best = INFINITY;
        for (size_t i = 0; i < cloud->n; i++) {
            float dx = cloud->x[i] - px, dy = cloud->y[i] - py, dz = cloud->z[i] - pz;
            float d2 = dx * dx + dy * dy + dz * dz;
            best = d2 < best ? d2 : best;
        }
        float gap = sqrtf(best) - slack;
        gap = gap < 0.0f ? 0.0f : gap > SP_FIT_SUPPORT_CAP ? SP_FIT_SUPPORT_CAP : gap;
        sum += gap / SP_FIT_SUPPORT_CAP;
    }
    free(xyz);
    return m ? (float)(sum / (double)m) : 0.0f;
}

static void finish_result(const sp_template *t, const sp_cloud *cloud, const double *best,
                          const sp_fit_options *o, float *scratch, sp_fit_result *out)
{
    sp_box boxes[SP_TEMPLATE_MAX_NODES];
    sp_points pts = sp_cloud_points(cloud);
    out->tmpl = t;
    out->n_params = t->n_params;
    memcpy(out->params, best, (size_t)t->n_params * sizeof *best);
    out->n_boxes = t->n_nodes;
    sp_template_instantiate(t, best, boxes);
    sp_energy_eval(boxes, t->n_nodes, &pts, &cloud->bounds, &o->energy, mirror_plane(t, boxes),
                   scratch, &out->terms);
    for (int i = 0; i < t->n_nodes; i++)
        sp_frame_box_to_caller(&cloud->frame, &boxes[i], &out->boxes[i]);
    out->support = sp_fit_support(boxes, t->n_nodes, cloud, o->support_samples);
    out->score = out->terms.total * (1.0 + o->param_cost * t->n_params) +
                 o->support_weight * out->support;
    out->frame = cloud->frame;
}

/* One CMA-ES run from one start, evaluated serially: fits are small (a few thousand points
 * times a few boxes per evaluation, tens of microseconds), too small to pay for a parallel
 * region per generation, so parallelism comes from running the starts side by side. */
static int run_stage(const eval_ctx *ctx, const sp_points *pts, const sp_cmaes_options *co,
                     float *scratch, double *x, double *f, long *evals, int *stop, sp_error *err)
{
    sp_cmaes *es = sp_cmaes_new(co, err);
    if (!es)
        return err ? err->code : SP_EINVAL;
    sp_box boxes[SP_TEMPLATE_MAX_NODES];
    double fv[4096];
    int st = SP_CMAES_RUNNING;
    while (st == SP_CMAES_RUNNING) {
        const double *pop = sp_cmaes_ask(es);
        int lambda = sp_cmaes_lambda(es);
        if (lambda > (int)(sizeof fv / sizeof fv[0])) {
            sp_cmaes_destroy(&es);
            return sp_fail(err, SP_ELIMIT, "population %d over the fitter's limit", lambda);
        }
        for (int k = 0; k < lambda; k++) {
            sp_energy_terms terms;
            sp_template_instantiate(ctx->t, pop + (size_t)k * co->dim, boxes);
            sp_energy_eval(boxes, ctx->t->n_nodes, pts, &ctx->cloud->bounds, ctx->cfg,
                           mirror_plane(ctx->t, boxes), scratch, &terms);
            fv[k] = terms.total;
        }
        st = sp_cmaes_tell(es, fv);
    }
    *f = sp_cmaes_best(es, x);
    *evals = sp_cmaes_evaluations(es);
    *stop = st;
    sp_cmaes_destroy(&es);
    return 0;
}

/* One start: a coarse stage on the thinned-out points finds the basin cheaply, a fine stage
 * on all points from its optimum, with a smaller step, settles the details. Clouds too small
 * to thin out get the fine stage alone. */
static int run_start(const eval_ctx *ctx, sp_cmaes_options co, float *scratch, double *x,
                     double *f, long *evals, int *stop, sp_error *err)
{
    long budget = co.max_evals, coarse_evals = 0;
    const sp_cloud *c = ctx->cloud;
    if (c->n_coarse) {
        sp_points coarse = {c->xc, c->yc, c->zc, c->n_coarse};
        co.max_evals = (long)(SP_FIT_COARSE_SHARE * (double)budget);
        int rc = run_stage(ctx, &coarse, &co, scratch, x, f, &coarse_evals, stop, err);
        if (rc || *stop == SP_CMAES_CANCELED) {
            *evals = coarse_evals;
            return rc;
        }
        co.x0 = x;
        co.sigma0 *= 0.25;
        co.seed ^= 0xf1e2d3c4b5a69788ull;
        co.max_evals = budget - coarse_evals;
        co.max_restarts = 0;
    }
    int rc = run_stage(ctx, &ctx->pts, &co, scratch, x, f, evals, stop, err);
    *evals += coarse_evals;
    return rc;
}

int sp_fit_cloud(const sp_template *t, const sp_cloud *cloud, const sp_fit_options *opt,
                 sp_fit_result *out, sp_error *err)
{
    sp_fit_options defaults;
    if (!opt) {
        sp_fit_options_default(&defaults);
        opt = &defaults;
    }
    if (!t || !cloud || cloud->n == 0)
        return sp_fail(err, SP_EINVAL, "fit: no template or an empty cloud");
    if (t->n_params == 0)
        return sp_fail(err, SP_EINVAL, "template %s has no free parameters", t->name);
    int np = t->n_params, rc = 0;
    memset(out, 0, sizeof *out);
    eval_ctx ctx = {.t = t, .cloud = cloud, .pts = sp_cloud_points(cloud), .cfg = &opt->energy};
    double *starts = malloc((size_t)SP_FIT_MAX_STARTS * np * sizeof *starts);
    double *xs = malloc((size_t)SP_FIT_MAX_STARTS * np * sizeof *xs);
    float *scratch = malloc((size_t)SP_FIT_MAX_STARTS * cloud->n * sizeof(float));
    double fs[SP_FIT_MAX_STARTS], lower[SP_TEMPLATE_MAX_PARAMS], upper[SP_TEMPLATE_MAX_PARAMS];
    long evals[SP_FIT_MAX_STARTS];
    int stops[SP_FIT_MAX_STARTS], rcs[SP_FIT_MAX_STARTS];
    sp_error errs[SP_FIT_MAX_STARTS];
    if (!starts || !xs || !scratch) {
        rc = sp_fail(err, SP_ENOMEM, "fit %s: no memory for %zu points", t->name, cloud->n);
        goto done;
    }
    for (int i = 0; i < np; i++) {
        lower[i] = t->params[i].lo;
        upper[i] = t->params[i].hi;
    }
    int n_starts = build_starts(t, opt, starts);
    /* Each start writes only its own slots, so the result does not depend on threads. */
#pragma omp parallel for schedule(dynamic, 1) if (n_starts > 1)
    for (int s = 0; s < n_starts; s++) {
        sp_cmaes_options co = {
            .dim = np, .x0 = starts + (size_t)s * np, .sigma0 = opt->sigma0,
            .lower = lower, .upper = upper, .seed = opt->seed * 7919u + (uint64_t)s,
            .max_evals = opt->max_evals > 0 ? opt->max_evals : 250L * np + 1000,
            .target_f = -INFINITY, .tol_fun = 1e-7, .max_restarts = opt->restarts,
            .cancel = opt->cancel,
        };
        errs[s].code = 0;
        rcs[s] = run_start(&ctx, co, scratch + (size_t)s * cloud->n, xs + (size_t)s * np,
                           &fs[s], &evals[s], &stops[s], &errs[s]);
    }
    int best = -1;
    for (int s = 0; s < n_starts; s++) {
        if (rcs[s]) {
            rc = sp_fail(err, rcs[s], "fit %s, start %d: %s", t->name, s, errs[s].msg);
            goto done;
        }
        out->evaluations += evals[s];
        if (stops[s] == SP_CMAES_CANCELED) {
            rc = sp_fail(err, SP_ECANCELED, "fit %s: canceled", t->name);
            goto done;
        }
        if (best < 0 || fs[s] < fs[best])
            best = s;
    }
    long evaluations = out->evaluations;
    finish_result(t, cloud, xs + (size_t)best * np, opt, scratch, out);
    out->evaluations = evaluations;
    out->best_start = best;
done:
    free(starts);
    free(xs);
    free(scratch);
    return rc;
}

int sp_fit(const sp_template *t, const float *xyz, size_t n, const sp_fit_options *opt,
           sp_fit_result *out, sp_error *err)
{
    sp_fit_options defaults;
    if (!opt) {
        sp_fit_options_default(&defaults);
        opt = &defaults;
    }
    sp_cloud cloud;
    int rc = sp_cloud_prepare(xyz, n, opt->max_points, opt->seed, &cloud, err);
    if (rc)
        return rc;
    rc = sp_fit_cloud(t, &cloud, opt, out, err);
    sp_cloud_clear(&cloud);
    return rc;
}

int sp_select(const sp_template *const *templates, int n_templates, const float *xyz,
              size_t n, const sp_fit_options *opt, sp_fit_result *results, int *order,
              sp_error *err)
{
    sp_fit_options o;
    if (opt)
        o = *opt;
    else
        sp_fit_options_default(&o);
    if (n_templates < 1)
        return sp_fail(err, SP_EINVAL, "select: no templates");
    sp_cloud cloud;
    int rc = sp_cloud_prepare(xyz, n, o.max_points, o.seed, &cloud, err);
    if (rc)
        return rc;
    for (int k = 0; k < n_templates && rc == 0; k++) {
        sp_fit_options ok = o;
        if (o.n_inits > 0 && templates[k]->n_params != templates[0]->n_params)
            ok.n_inits = 0;
        rc = sp_fit_cloud(templates[k], &cloud, &ok, &results[k], err);
        order[k] = k;
    }
    sp_cloud_clear(&cloud);
    if (rc)
        return rc;
    /* Insertion sort by score; ties keep the caller's order. */
    for (int i = 1; i < n_templates; i++)
        for (int j = i; j > 0 && results[order[j]].score < results[order[j - 1]].score; j--) {
            int tmp = order[j];
            order[j] = order[j - 1];
            order[j - 1] = tmp;
        }
    return 0;
}

int sp_fit_energy(const sp_template *t, const sp_cloud *cloud, const double *params,
                  const sp_energy_config *cfg, sp_energy_terms *out, sp_error *err)
{
    float *scratch = malloc(cloud->n * sizeof(float));
    if (!scratch)
        return sp_fail(err, SP_ENOMEM, "no memory for %zu points", cloud->n);
    sp_box boxes[SP_TEMPLATE_MAX_NODES];
    sp_points pts = sp_cloud_points(cloud);
    sp_template_instantiate(t, params, boxes);
    sp_energy_eval(boxes, t->n_nodes, &pts, &cloud->bounds, cfg, mirror_plane(t, boxes),
                   scratch, out);
    free(scratch);
    return 0;
}
