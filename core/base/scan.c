#include "scan.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define DEG (3.14159265358979323846 / 180.0)

void sp_scan_options_default(sp_scan_options *opt)
{
    memset(opt, 0, sizeof *opt);
    opt->width = 640;
    opt->height = 480;
    opt->fov_x_deg = 58.0f;
    opt->fov_y_deg = 45.0f;
    opt->elev_min_deg = 10.0f;
    opt->elev_max_deg = 50.0f;
    opt->dist_min = 1.5f;
    opt->dist_max = 3.0f;
    opt->look_jitter = 0.05f;
    opt->range_min = 0.0f;
    opt->range_max = 0.0f;
    opt->noise_k = 1.5e-3f;
    opt->noise_sigma0 = 0.0f;
    opt->dropout = 0.05f;
    opt->grazing_max_deg = 80.0f;
    opt->edge_jump = 0.05f;
    opt->edge_drop = 0.5f;
    opt->edge_smear = 0.3f;
    opt->shape_id = NULL;
}

static int in_range(float x, float lo, float hi)
{
    return x >= lo && x <= hi; /* false for NaN */
}

int sp_scan_options_check(const sp_scan_options *o, sp_error *err)
{
    if (o->width < 1 || o->height < 1 || o->width > 4096 || o->height > 4096)
        return sp_fail(err, SP_EINVAL, "scan: resolution %d x %d, expected 1 to 4096 each",
                       o->width, o->height);
    if (!in_range(o->fov_x_deg, 1, 170) || !in_range(o->fov_y_deg, 1, 170))
        return sp_fail(err, SP_EINVAL, "scan: field of view %g x %g degrees, expected 1 to 170",
                       o->fov_x_deg, o->fov_y_deg);
    if (!in_range(o->elev_min_deg, -89, 89) || !in_range(o->elev_max_deg, o->elev_min_deg, 89))
        return sp_fail(err, SP_EINVAL,
                       "scan: elevation %g to %g degrees, expected -89 <= min <= max <= 89",
                       o->elev_min_deg, o->elev_max_deg);
    if (!(o->dist_min > 0) || !in_range(o->dist_max, o->dist_min, 1e6f))
        return sp_fail(err, SP_EINVAL,
                       "scan: distance %g to %g diagonals, expected 0 < min <= max", o->dist_min,
                       o->dist_max);
    if (!in_range(o->look_jitter, 0, 1e3f))
        return sp_fail(err, SP_EINVAL, "scan: look_jitter %g, expected >= 0", o->look_jitter);
    if (!in_range(o->range_min, 0, INFINITY) ||
        !(o->range_max == 0 || in_range(o->range_max, o->range_min, INFINITY)))
        return sp_fail(err, SP_EINVAL,
                       "scan: range %g to %g, expected 0 <= min, max 0 (none) or >= min",
                       o->range_min, o->range_max);
    if (!in_range(o->noise_k, 0, 1e6f) || !in_range(o->noise_sigma0, 0, 1e6f))
        return sp_fail(err, SP_EINVAL, "scan: noise_k %g, noise_sigma0 %g, expected >= 0",
                       o->noise_k, o->noise_sigma0);
    if (!in_range(o->dropout, 0, 1))
        return sp_fail(err, SP_EINVAL, "scan: dropout %g, expected 0 to 1", o->dropout);
    if (!in_range(o->grazing_max_deg, 0, 180))
        return sp_fail(err, SP_EINVAL, "scan: grazing_max_deg %g, expected 0 to 180",
                       o->grazing_max_deg);
    if (!in_range(o->edge_jump, 0, 1e6f) || !in_range(o->edge_drop, 0, 1) ||
        !in_range(o->edge_smear, 0, 1) || !(o->edge_drop + o->edge_smear <= 1.0f + 1e-6f))
        return sp_fail(err, SP_EINVAL,
                       "scan: edge_jump %g, edge_drop %g, edge_smear %g, expected jump >= 0 "
                       "and probabilities summing to at most 1",
                       o->edge_jump, o->edge_drop, o->edge_smear);
    if (o->shape_id && strlen(o->shape_id) >= SP_SCAN_ID_MAX)
        return sp_fail(err, SP_EINVAL, "scan: shape id of %zu characters, limit %d",
                       strlen(o->shape_id), SP_SCAN_ID_MAX - 1);
    return 0;
}

float sp_scan_noise_sigma(const sp_scan_options *opt, float z)
{
    return opt->noise_sigma0 + opt->noise_k * z * z;
}

static int finite3(const float v[3])
{
    return isfinite(v[0]) && isfinite(v[1]) && isfinite(v[2]);
}

static void normalize3(double v[3])
{
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    v[0] /= n;
    v[1] /= n;
    v[2] /= n;
}

static void cross3d(const double a[3], const double b[3], double o[3])
{
    o[0] = a[1] * b[2] - a[2] * b[1];
    o[1] = a[2] * b[0] - a[0] * b[2];
    o[2] = a[0] * b[1] - a[1] * b[0];
}

int sp_scan_view_look_at(const float eye[3], const float target[3],
                         const sp_scan_options *opt, sp_scan_view *view, sp_error *err)
{
    int rc = sp_scan_options_check(opt, err);
    if (rc)
        return rc;
    if (!finite3(eye) || !finite3(target))
        return sp_fail(err, SP_EINVAL, "scan: eye or target is not finite");
    double f[3] = {(double)target[0] - eye[0], (double)target[1] - eye[1],
                   (double)target[2] - eye[2]};
    double len = sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
    if (!(len > 0))
        return sp_fail(err, SP_EINVAL, "scan: eye and target coincide");
    normalize3(f);
    double up[3] = {0, 1, 0}, r[3], d[3];
    cross3d(f, up, r);
    if (sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2]) < 1e-6) {
        /* Looking straight up or down: let -Z play "up" in the image. */
        double alt[3] = {0, 0, -1};
        cross3d(f, alt, r);
    }
    normalize3(r);
    cross3d(f, r, d); /* down = forward x right, so that right x down = forward */
    for (int k = 0; k < 3; k++) {
        view->eye[k] = eye[k];
        view->target[k] = target[k];
        view->rot[3 * k + 0] = (float)r[k];
        view->rot[3 * k + 1] = (float)d[k];
        view->rot[3 * k + 2] = (float)f[k];
    }
    view->width = opt->width;
    view->height = opt->height;
    view->fx = (float)(0.5 * opt->width / tan(0.5 * opt->fov_x_deg * DEG));
    view->fy = (float)(0.5 * opt->height / tan(0.5 * opt->fov_y_deg * DEG));
    view->cx = 0.5f * (float)opt->width;
    view->cy = 0.5f * (float)opt->height;
    return 0;
}

int sp_scan_view_random(const sp_bounds *object, const sp_scan_options *opt, sp_rng *r,
                        sp_scan_view *view, sp_error *err)
{
    int rc = sp_scan_options_check(opt, err);
    if (rc)
        return rc;
    /* An empty or point-like object is scanned as if it had diagonal 1 (it gives no
     * points, or next to none, either way). */
    double c[3] = {0, 0, 0}, diag = 1;
    if (!sp_bounds_is_empty(object)) {
        for (int k = 0; k < 3; k++)
            c[k] = 0.5 * ((double)object->lo[k] + object->hi[k]);
        double dg = sp_bounds_diagonal(object);
        if (dg > 0 && isfinite(dg))
            diag = dg;
    }
    double az = 2.0 * 3.14159265358979323846 * sp_rng_uniform(r);
    double el = (opt->elev_min_deg + (opt->elev_max_deg - opt->elev_min_deg) *
                                         sp_rng_uniform(r)) * DEG;
    double dist = (opt->dist_min + (opt->dist_max - opt->dist_min) * sp_rng_uniform(r)) * diag;
    float eye[3] = {(float)(c[0] + dist * cos(el) * sin(az)), (float)(c[1] + dist * sin(el)),
                    (float)(c[2] + dist * cos(el) * cos(az))};
    float target[3];
    for (int k = 0; k < 3; k++)
        target[k] = (float)(c[k] + opt->look_jitter * diag * sp_rng_gauss(r));
    return sp_scan_view_look_at(eye, target, opt, view, err);
}

void sp_scan_init(sp_scan *s)
{
    memset(s, 0, sizeof *s);
}

void sp_scan_clear(sp_scan *s)
{
    free(s->xyz);
    free(s->label);
    free(s->face);
    free(s->pixel);
    sp_scan_init(s);
}

/* The world direction of the ray through pixel (col, row), scaled so that its component
 * along the optical axis is 1: the hit parameter t is then the depth z. */
static void pixel_dir(const sp_scan_view *v, int col, int row, float d[3])
{
    float x = ((float)col + 0.5f - v->cx) / v->fx;
    float y = ((float)row + 0.5f - v->cy) / v->fy;
    for (int k = 0; k < 3; k++)
        d[k] = v->rot[3 * k] * x + v->rot[3 * k + 1] * y + v->rot[3 * k + 2];
}

static int view_check(const sp_scan_view *v, sp_error *err)
{
    if (v->width < 1 || v->height < 1 || v->width > 4096 || v->height > 4096)
        return sp_fail(err, SP_EINVAL, "scan: view resolution %d x %d, expected 1 to 4096",
                       v->width, v->height);
    if (!(v->fx > 0) || !(v->fy > 0) || !isfinite(v->fx) || !isfinite(v->fy) ||
        !isfinite(v->cx) || !isfinite(v->cy) || !finite3(v->eye) || !finite3(v->rot) ||
        !finite3(v->rot + 3) || !finite3(v->rot + 6))
        return sp_fail(err, SP_EINVAL, "scan: view has a non-finite or non-positive value");
    return 0;
}

int sp_scan_render_view(const sp_bvh *bvh, const sp_mesh *m, const sp_scan_options *opt,
                        const sp_scan_view *view_in, uint64_t seed, sp_scan *out,
                        sp_error *err)
{
    /* Copied first: the caller may pass the view of the scan being replaced. */
    const sp_scan_view view_copy = *view_in, *view = &view_copy;
    sp_scan_clear(out);
    int rc = sp_scan_options_check(opt, err);
    if (rc)
        return rc;
    if ((rc = view_check(view, err)))
        return rc;
    if (sp_bvh_face_count(bvh) != m->n_faces)
        return sp_fail(err, SP_EINVAL, "scan: hierarchy of %zu faces for a mesh of %zu",
                       sp_bvh_face_count(bvh), m->n_faces);

    const int W = view->width, H = view->height;
    const size_t np = (size_t)W * (size_t)H;
    float *zc = malloc(np * sizeof *zc);     /* clean depth, 0 = miss */
    float *zf = malloc(np * sizeof *zf);     /* final depth, 0 = no point */
    uint32_t *fc = malloc(np * sizeof *fc);  /* hit face */
    if (!zc || !zf || !fc) {
        rc = sp_fail(err, SP_ENOMEM, "scan: no memory for a %d x %d image", W, H);
        goto done;
    }

    /* Pass 1: cast every ray; lose out-of-range and grazing hits (kept in zc for the
     * edge test, which is about the geometry, but marked lost in zf). */
    const double cos_graze = opt->grazing_max_deg >= 90 ? -1.0 : cos(opt->grazing_max_deg * DEG);
    for (int row = 0; row < H; row++)
        for (int col = 0; col < W; col++) {
            size_t i = (size_t)row * W + col;
            float d[3];
            pixel_dir(view, col, row, d);
            sp_bvh_hit h;
            zc[i] = 0;
            zf[i] = 0;
            fc[i] = 0;
            if (!sp_bvh_intersect(bvh, view->eye, d, 0.0f, INFINITY, &h))
                continue;
            zc[i] = h.t;
            fc[i] = h.face;
            if (h.t < opt->range_min || (opt->range_max > 0 && h.t > opt->range_max))
                continue;
            const uint32_t *f = m->f + 3 * (size_t)h.face;
            const float *a = m->v + 3 * (size_t)f[0], *b = m->v + 3 * (size_t)f[1],
                        *c = m->v + 3 * (size_t)f[2];
            double e1[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
            double e2[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
            double n[3], dd[3] = {d[0], d[1], d[2]};
            cross3d(e1, e2, n);
            double nn = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
            double dn = sqrt(dd[0] * dd[0] + dd[1] * dd[1] + dd[2] * dd[2]);
            double cosi = fabs(n[0] * dd[0] + n[1] * dd[1] + n[2] * dd[2]) / (nn * dn);
            if (!(cosi >= cos_graze))
                continue;
            zf[i] = h.t;
        }

    /* Pass 2, in pixel order from one seeded stream: edges, dropout, noise. */
    sp_rng r;
    sp_rng_seed(&r, seed);
    size_t n = 0;
    for (int row = 0; row < H; row++)
        for (int col = 0; col < W; col++) {
            size_t i = (size_t)row * W + col;
            float z = zf[i];
            if (z == 0)
                continue;
            if (opt->edge_jump > 0) {
                int edge = 0;
                float jump = 0, other = 0;
                const int dc[4] = {-1, 1, 0, 0}, dr[4] = {0, 0, -1, 1};
                for (int k = 0; k < 4; k++) {
                    int cc = col + dc[k], rr = row + dr[k];
                    if (cc < 0 || cc >= W || rr < 0 || rr >= H)
                        continue;   /* the image border is not a discontinuity */
                    float zn = zc[(size_t)rr * W + cc];
                    if (zn == 0) {
                        edge = 1;
                        continue;
                    }
                    float dz = fabsf(zn - zc[i]);
                    if (dz > opt->edge_jump * fminf(zn, zc[i])) {
                        edge = 1;
                        if (dz > jump) {
                            jump = dz;
                            other = zn;
                        }
                    }
                }
                if (edge) {
                    double u = sp_rng_uniform(&r);
                    if (u < opt->edge_drop) {
                        zf[i] = 0;
                        continue;
                    }
                    if (u < opt->edge_drop + opt->edge_smear && jump > 0)
                        z += (float)sp_rng_uniform(&r) * (other - z);
                }
            }
            if (opt->dropout > 0 && sp_rng_uniform(&r) < opt->dropout) {
                zf[i] = 0;
                continue;
            }
            float sigma = sp_scan_noise_sigma(opt, z);
            if (sigma > 0)
                z += sigma * (float)sp_rng_gauss(&r);
            zf[i] = z > 0 ? z : 0;
            n += zf[i] > 0;
        }

    out->view = *view;
    memcpy(out->origin, view->eye, sizeof out->origin);
    out->seed = seed;
    if (opt->shape_id)
        memcpy(out->shape_id, opt->shape_id, strlen(opt->shape_id) + 1);
    if (n) {
        out->xyz = malloc(n * 3 * sizeof *out->xyz);
        out->label = malloc(n * sizeof *out->label);
        out->face = malloc(n * sizeof *out->face);
        out->pixel = malloc(n * sizeof *out->pixel);
        if (!out->xyz || !out->label || !out->face || !out->pixel) {
            sp_scan_clear(out);
            rc = sp_fail(err, SP_ENOMEM, "scan: no memory for %zu points", n);
            goto done;
        }
    }
    size_t j = 0;
    for (int row = 0; row < H; row++)
        for (int col = 0; col < W; col++) {
            size_t i = (size_t)row * W + col;
            if (zf[i] == 0)
                continue;
            float d[3];
            pixel_dir(view, col, row, d);
            for (int k = 0; k < 3; k++)
                out->xyz[3 * j + k] = view->eye[k] + zf[i] * d[k];
            out->face[j] = fc[i];
            out->label[j] = m->face_label ? m->face_label[fc[i]] : SP_LABEL_NONE;
            out->pixel[j] = (uint32_t)i;
            j++;
        }
    out->n = n;
done:
    free(zc);
    free(zf);
    free(fc);
    return rc;
}

int sp_scan_render(const sp_bvh *bvh, const sp_mesh *m, const sp_scan_options *opt,
                   uint64_t seed, sp_scan *out, sp_error *err)
{
    sp_scan_clear(out);
    int rc = sp_scan_options_check(opt, err);
    if (rc)
        return rc;
    /* The view and the artefacts draw from two streams of one seed: the artefacts' is
     * seeded with the seed itself (as sp_scan_render_view does), the view's with the
     * seed xor a constant, so that the two are unrelated and a fixed-view render with the
     * same seed draws the same artefacts. */
    sp_rng r;
    sp_rng_seed(&r, seed ^ 0x76696577u /* "view" */);
    sp_bounds b = sp_bvh_bounds(bvh);
    sp_scan_view view;
    if ((rc = sp_scan_view_random(&b, opt, &r, &view, err)))
        return rc;
    return sp_scan_render_view(bvh, m, opt, &view, seed, out, err);
}
