/* cmaes.c - (mu/mu_w, lambda)-CMA-ES after Hansen's tutorial, with the boundary
 * transformation, IPOP restarts and a Householder + QR eigensolver. Equation names in
 * comments follow the tutorial ("The CMA Evolution Strategy: A Tutorial", 2016). */
#include "cmaes.h"

#include <float.h>
#include <math.h>
#include <omp.h>
#include <stdlib.h>
#include <string.h>

#include "orderstats.h"
#include "rng.h"

/* Half-width of the quadratic zone of the boundary transformation, in box widths: the
 * genotype interval [-MARGIN, MARGIN] maps onto [0, MARGIN] of the unit box. 0.05 is
 * Hansen's (1 + |lower|) / 20 for a box scaled to [0, 1]; we use it at both ends so that
 * the map does not depend on which end the scaling puts at 0. */
#define MARGIN 0.05
#define MAX_CONDITION 1e14
#define STAGNATION_MAX_GENS 20000

/* Everything whose size depends on lambda, so that a restart can swap it in one piece. */
typedef struct {
    int lambda;
    double *y;      /* lambda * n: B D z of each candidate, the step before sigma */
    double *xg;     /* lambda * n: genotypes, m + sigma y */
    double *xp;     /* lambda * n: phenotypes (what ask returns), inside the bounds */
    double *f;      /* lambda: fitness by candidate index */
    int *order;     /* lambda: candidate indices, best first */
    int *spare;     /* lambda: merge-sort scratch */
    double *w;      /* lambda / 2: recombination weights, summing to 1 */
} population;

struct sp_cmaes {
    int n;
    /* problem, copied from the options */
    double *g0;             /* start point in genotype space */
    double *lo, *width;     /* bounds as lower and upper - lower; NULL when unbounded */
    double sigma0, tol_fun, tol_x, target_f;
    long max_evals;
    int max_restarts;
    const atomic_int *cancel;
    sp_rng rng;

    /* strategy parameters, set from lambda by set_parameters */
    population pop;
    int mu;
    double mueff, cs, ds, cc, c1, cmu, chin;

    /* the search distribution of the current run */
    double *m, *C, *B, *D, *pc, *ps;
    double sigma;
    long gen;               /* generations told in this run */
    long run_evals;         /* evaluations in this run */
    long eigen_evals;       /* run_evals at the last eigendecomposition */
    int ill_conditioned;    /* the last eigendecomposition failed the condition limit */

    /* best f and median f of each generation of the run, a ring of hcap entries:
     * generation k (1-based) sits at (k - 1) % hcap */
    double *hbest, *hmedian, *hscratch;
    long hcap;

    double *work;           /* n * n + 3 n scratch for the eigensolver */
    double *tmp, *tmp2;     /* n scratch */

    /* results over all runs */
    double best_f;
    double *best_x;
    long evals;
    int restarts;
    int stop;
    int pending;            /* an ask is waiting for its tell */
};

/* ---- eigensolver ---------------------------------------------------------------- */

/* The eigensolver works in two stages (Golub & Van Loan, ch. 8): Householder reflections
 * bring A to tridiagonal form T = Q^T A Q, and implicit QR steps with Wilkinson shifts
 * diagonalise T, each step a chase of plane rotations down the band. About 9 n^3 flops
 * with vectors, several times less than cyclic Jacobi, which matters because CMA-ES
 * decomposes C every generation or two in small dimensions. */

/* Reduces the symmetric a (n*n, overwritten) to tridiagonal form: diagonal d[0..n-1],
 * off-diagonal e[0..n-2]; q (n*n) receives the orthogonal Q with Q^T A Q = T. u needs n
 * doubles, p another n. */
static void tridiagonalise(int n, double *a, double *d, double *e, double *q, double *u,
                           double *p)
{
    for (int i = 0; i < n * n; i++)
        q[i] = 0.0;
    for (int i = 0; i < n; i++)
        q[i * n + i] = 1.0;
    for (int k = 0; k + 2 < n; k++) {
        int m = n - k - 1;                  /* size of the trailing block */
        double *S = a + (size_t)(k + 1) * n + (k + 1);
        /* u = column k below the diagonal, scaled by its largest entry so that squaring
         * neither overflows nor underflows */
        double scale = 0.0;
        for (int i = 0; i < m; i++)
            scale = fmax(scale, fabs(a[(size_t)(k + 1 + i) * n + k]));
        if (scale == 0.0) {
            e[k] = 0.0;                     /* already reduced: H = I */
            continue;
        }
        double norm2 = 0.0;
        for (int i = 0; i < m; i++) {
            u[i] = a[(size_t)(k + 1 + i) * n + k] / scale;
            norm2 += u[i] * u[i];
        }
        /* H u = alpha e_1 with alpha of the sign opposite to u_0: no cancellation in
         * u_0 - alpha */
        double alpha = u[0] > 0 ? -sqrt(norm2) : sqrt(norm2);
        double beta = 1.0 / (alpha * (alpha - u[0]));  /* 2 / (v^T v) */
        u[0] -= alpha;
        e[k] = alpha * scale;

        /* S = H S H as a symmetric rank-two update: p = beta S v, w = p - (beta v.p / 2) v,
         * S -= v w^T + w v^T */
        double vp = 0.0;
        for (int i = 0; i < m; i++) {
            double acc = 0.0;
            for (int j = 0; j < m; j++)
                acc += S[(size_t)i * n + j] * u[j];
            p[i] = beta * acc;
            vp += u[i] * p[i];
        }
        double half = 0.5 * beta * vp;
        for (int i = 0; i < m; i++)
            p[i] -= half * u[i];
        for (int i = 0; i < m; i++)
            for (int j = 0; j < m; j++)
                S[(size_t)i * n + j] -= u[i] * p[j] + p[i] * u[j];

        /* Q = Q H on columns k+1 .. n-1 */
        for (int r = 0; r < n; r++) {
            double *Qr = q + (size_t)r * n + (k + 1);
            double acc = 0.0;
            for (int j = 0; j < m; j++)
                acc += Qr[j] * u[j];
            acc *= beta;
            for (int j = 0; j < m; j++)
                Qr[j] -= acc * u[j];
        }
    }
    for (int i = 0; i < n; i++)
        d[i] = a[(size_t)i * n + i];
    if (n >= 2)
        e[n - 2] = a[(size_t)(n - 1) * n + (n - 2)];
}

/* Applies the plane rotation [c s; -s c] to columns k and k+1 of Z, kept transposed (zt =
 * Z^T, so the two columns are two contiguous rows: unit stride, and vector code at -O3). */
static void rotate_rows(int n, double *restrict z0, double *restrict z1, double c, double s)
{
    for (int r = 0; r < n; r++) {
        double a = z0[r], b = z1[r];
        z0[r] = c * a - s * b;
        z1[r] = s * a + c * b;
    }
}

static void transpose(int n, double *m)
{
    for (int i = 0; i < n; i++)
        for (int j = i + 1; j < n; j++) {
            double t = m[(size_t)i * n + j];
            m[(size_t)i * n + j] = m[(size_t)j * n + i];
            m[(size_t)j * n + i] = t;
        }
}

/* One implicit QR step on the unreduced block l..m of (d, e), shifted by the eigenvalue
 * of the trailing 2x2 block nearer to d[m] (Wilkinson's shift, which converges cubically
 * in practice). The first rotation is fixed by the shifted first column; each later one
 * removes the bulge the previous one left below the band. */
static void qr_step(int n, double *d, double *e, double *zt, int l, int m)
{
    double delta = 0.5 * (d[m - 1] - d[m]);
    double b = e[m - 1];
    double mu = d[m] - b * b / (delta + copysign(hypot(delta, b), delta));
    double x = d[l] - mu, y = e[l];
    for (int k = l; k < m; k++) {
        double r = hypot(x, y);
        double c = r > 0 ? x / r : 1.0, s = r > 0 ? -y / r : 0.0;
        if (k > l)
            e[k - 1] = r;
        double a = d[k], bk = e[k], dd = d[k + 1];
        d[k] = a * c * c - 2.0 * bk * c * s + dd * s * s;
        d[k + 1] = a * s * s + 2.0 * bk * c * s + dd * c * c;
        e[k] = (a - dd) * c * s + bk * (c * c - s * s);
        if (k + 1 < m) {
            x = e[k];
            y = -s * e[k + 1];              /* the bulge at (k, k+2) */
            e[k + 1] *= c;
        }
        rotate_rows(n, zt + (size_t)k * n, zt + (size_t)(k + 1) * n, c, s);
    }
}

/* Sorts eigenvalues ascending, moving the eigenvector columns with them. */
static void sort_eigenpairs(int n, double *w, double *v)
{
    for (int i = 0; i < n - 1; i++) {
        int k = i;
        for (int j = i + 1; j < n; j++)
            if (w[j] < w[k])
                k = j;
        if (k == i)
            continue;
        double t = w[i];
        w[i] = w[k];
        w[k] = t;
        for (int r = 0; r < n; r++) {
            t = v[(size_t)r * n + i];
            v[(size_t)r * n + i] = v[(size_t)r * n + k];
            v[(size_t)r * n + k] = t;
        }
    }
}

int sp_cmaes_symeig(int n, const double *a, double *w, double *v, double *work)
{
    /* work: the copy of a that the reduction consumes, then e and two vectors */
    double *A = work, *e = work + (size_t)n * n, *u = e + n, *p = u + n;
    memcpy(A, a, (size_t)n * n * sizeof *A);
    tridiagonalise(n, A, w, e, v, u, p);
    e[n - 1] = 0.0;                         /* sentinel: the matrix ends there */
    transpose(n, v);                        /* the QR steps rotate rows of V^T */

    /* Deflate where an off-diagonal element is below the rounding error of its two
     * neighbours; work on the unreduced block that starts at l until it has shrunk to
     * d[l] alone. */
    int rc = 0, steps = 0;
    for (int l = 0; l < n && rc == 0; l++) {
        for (;;) {
            int m = l;
            while (m < n - 1 && fabs(e[m]) > DBL_EPSILON * (fabs(w[m]) + fabs(w[m + 1])))
                m++;
            if (m == l)
                break;
            if (++steps > 50 * n) {
                rc = -1;
                break;
            }
            qr_step(n, w, e, v, l, m);
        }
    }
    transpose(n, v);
    sort_eigenpairs(n, w, v);
    return rc;
}

/* ---- boundary transformation ---------------------------------------------------- */

/* Maps one genotype coordinate (box scaled to [0, 1]) into [0, 1]: fold it into one
 * period [-MARGIN, 2 + 3 MARGIN), mirror the second half back onto [-MARGIN, 1 + MARGIN],
 * then bend the margins into parabolas that meet the bounds with slope zero. The map is
 * continuously differentiable, which keeps CMA-ES's learning undisturbed near bounds. */
static double box_from_genotype(double g)
{
    const double a = MARGIN;
    const double period = 2.0 * (1.0 + 2.0 * a);
    g -= period * floor((g + a) / period);
    if (g > 1.0 + a)
        g = 2.0 * (1.0 + a) - g;
    double u;
    if (g < a)
        u = (g + a) * (g + a) / (4.0 * a);
    else if (g > 1.0 - a)
        u = 1.0 - (g - 1.0 - a) * (g - 1.0 - a) / (4.0 * a);
    else
        u = g;
    return fmin(1.0, fmax(0.0, u));
}

/* The inverse on [0, 1], choosing the branch in [-MARGIN, 1 + MARGIN]. */
static double genotype_from_box(double u)
{
    const double a = MARGIN;
    if (u < a)
        return -a + sqrt(4.0 * a * u);
    if (u > 1.0 - a)
        return 1.0 + a - sqrt(4.0 * a * (1.0 - u));
    return u;
}

static void phenotype(const sp_cmaes *s, const double *g, double *x)
{
    if (!s->lo) {
        memcpy(x, g, (size_t)s->n * sizeof *x);
        return;
    }
    for (int i = 0; i < s->n; i++) {
        double v = s->lo[i] + s->width[i] * box_from_genotype(g[i]);
        /* lower + width * 1 may round past upper; the promise is "inside the bounds" */
        x[i] = fmin(s->lo[i] + s->width[i], fmax(s->lo[i], v));
    }
}

/* ---- strategy parameters -------------------------------------------------------- */

static void population_free(population *p)
{
    free(p->y);
    free(p->xg);
    free(p->xp);
    free(p->f);
    free(p->order);
    free(p->spare);
    free(p->w);
    memset(p, 0, sizeof *p);
}

static int population_alloc(population *p, int lambda, int n)
{
    size_t ln = (size_t)lambda * n;
    memset(p, 0, sizeof *p);
    p->lambda = lambda;
    p->y = malloc(ln * sizeof *p->y);
    p->xg = malloc(ln * sizeof *p->xg);
    p->xp = malloc(ln * sizeof *p->xp);
    p->f = malloc((size_t)lambda * sizeof *p->f);
    p->order = malloc((size_t)lambda * sizeof *p->order);
    p->spare = malloc((size_t)lambda * sizeof *p->spare);
    p->w = malloc((size_t)(lambda / 2) * sizeof *p->w);
    if (!p->y || !p->xg || !p->xp || !p->f || !p->order || !p->spare || !p->w) {
        population_free(p);
        return -1;
    }
    return 0;
}

/* The tutorial's defaults (Table 1, positive weights only), for s->pop.lambda. */
static void set_parameters(sp_cmaes *s)
{
    int n = s->n, lambda = s->pop.lambda;
    double *w = s->pop.w;
    s->mu = lambda / 2;
    double sum = 0.0, sum2 = 0.0;
    for (int i = 0; i < s->mu; i++) {
        w[i] = log((lambda + 1) / 2.0) - log(i + 1.0);
        sum += w[i];
    }
    for (int i = 0; i < s->mu; i++) {
        w[i] /= sum;
        sum2 += w[i] * w[i];
    }
    double mueff = s->mueff = 1.0 / sum2;
    s->cs = (mueff + 2.0) / (n + mueff + 5.0);
    s->ds = 1.0 + 2.0 * fmax(0.0, sqrt((mueff - 1.0) / (n + 1.0)) - 1.0) + s->cs;
    s->cc = (4.0 + mueff / n) / (n + 4.0 + 2.0 * mueff / n);
    s->c1 = 2.0 / ((n + 1.3) * (n + 1.3) + mueff);
    s->cmu = fmin(1.0 - s->c1,
                  2.0 * (mueff - 2.0 + 1.0 / mueff) / ((n + 2.0) * (n + 2.0) + mueff));
    s->chin = sqrt((double)n) * (1.0 - 1.0 / (4.0 * n) + 1.0 / (21.0 * n * n));
}

/* Starts a run: mean at x0, sigma0, C = B = I, empty paths and history. */
static void reset_distribution(sp_cmaes *s)
{
    int n = s->n;
    memcpy(s->m, s->g0, (size_t)n * sizeof *s->m);
    s->sigma = s->sigma0;
    for (int i = 0; i < n * n; i++)
        s->C[i] = s->B[i] = 0.0;
    for (int i = 0; i < n; i++) {
        s->C[i * n + i] = s->B[i * n + i] = 1.0;
        s->D[i] = 1.0;
        s->pc[i] = s->ps[i] = 0.0;
    }
    s->gen = s->run_evals = s->eigen_evals = 0;
    s->ill_conditioned = 0;
}

/* ---- construction --------------------------------------------------------------- */

static int check_options(const sp_cmaes_options *o, sp_error *err)
{
    if (!o)
        return sp_fail(err, SP_EINVAL, "cmaes: options: NULL");
    if (o->dim < 1)
        return sp_fail(err, SP_EINVAL, "cmaes: dim: %d, must be >= 1", o->dim);
    if (o->dim > SP_CMAES_MAX_DIM)
        return sp_fail(err, SP_ELIMIT, "cmaes: dim: %d, limit %d", o->dim, SP_CMAES_MAX_DIM);
    if (!o->x0)
        return sp_fail(err, SP_EINVAL, "cmaes: x0: NULL, a start point of dim values is required");
    for (int i = 0; i < o->dim; i++)
        if (!isfinite(o->x0[i]))
            return sp_fail(err, SP_EINVAL, "cmaes: x0[%d]: %g, must be finite", i, o->x0[i]);
    if (!(o->sigma0 > 0.0) || !isfinite(o->sigma0))
        return sp_fail(err, SP_EINVAL, "cmaes: sigma0: %g, must be > 0 and finite", o->sigma0);
    if (!o->lower != !o->upper)
        return sp_fail(err, SP_EINVAL, "cmaes: lower/upper: %s is NULL, give both or neither",
                       o->lower ? "upper" : "lower");
    for (int i = 0; o->lower && i < o->dim; i++) {
        double lo = o->lower[i], hi = o->upper[i];
        if (!isfinite(lo) || !isfinite(hi) || !(lo < hi) || !isfinite(hi - lo))
            return sp_fail(err, SP_EINVAL,
                           "cmaes: lower[%d] = %g, upper[%d] = %g: need finite lower < upper",
                           i, lo, i, hi);
        if (!(o->x0[i] >= lo && o->x0[i] <= hi))
            return sp_fail(err, SP_EINVAL, "cmaes: x0[%d] = %g outside [lower, upper] = [%g, %g]",
                           i, o->x0[i], lo, hi);
    }
    if (o->lambda < 0 || o->lambda == 1)
        return sp_fail(err, SP_EINVAL, "cmaes: lambda: %d, must be 0 (default) or >= 2",
                       o->lambda);
    if (o->lambda > SP_CMAES_MAX_LAMBDA)
        return sp_fail(err, SP_ELIMIT, "cmaes: lambda: %d, limit %d", o->lambda,
                       SP_CMAES_MAX_LAMBDA);
    if (o->max_evals < 0)
        return sp_fail(err, SP_EINVAL, "cmaes: max_evals: %ld, must be >= 0 (0 = default)",
                       o->max_evals);
    if (isnan(o->target_f))
        return sp_fail(err, SP_EINVAL, "cmaes: target_f: NaN (use -INFINITY for no target)");
    if (!(o->tol_fun >= 0.0))
        return sp_fail(err, SP_EINVAL, "cmaes: tol_fun: %g, must be >= 0 (0 = default)",
                       o->tol_fun);
    if (!(o->tol_x >= 0.0))
        return sp_fail(err, SP_EINVAL, "cmaes: tol_x: %g, must be >= 0 (0 = default)", o->tol_x);
    if (o->max_restarts < 0)
        return sp_fail(err, SP_EINVAL, "cmaes: max_restarts: %d, must be >= 0",
                       o->max_restarts);
    return 0;
}

static int default_lambda(int n)
{
    return 4 + (int)floor(3.0 * log((double)n));
}

/* Generations of the stagnation rule's minimum history, 120 + 30 n / lambda. */
static long stagnation_min_gens(int n, int lambda)
{
    return 120 + (30L * n + lambda - 1) / lambda;
}

/* Copies the problem (bounds as scaled genotype space) into s. */
static void copy_problem(sp_cmaes *s, const sp_cmaes_options *o)
{
    int n = s->n;
    for (int i = 0; i < n; i++) {
        if (s->lo) {
            s->lo[i] = o->lower[i];
            s->width[i] = o->upper[i] - o->lower[i];
            double u = (o->x0[i] - o->lower[i]) / s->width[i];
            s->g0[i] = genotype_from_box(fmin(1.0, fmax(0.0, u)));
        } else {
            s->g0[i] = o->x0[i];
        }
        s->best_x[i] = o->x0[i];
    }
    s->sigma0 = o->sigma0;
    s->tol_fun = o->tol_fun > 0.0 ? o->tol_fun : 1e-12;
    s->tol_x = o->tol_x > 0.0 ? o->tol_x : 1e-12 * o->sigma0;
    s->target_f = o->target_f;
    s->max_evals = o->max_evals > 0 ? o->max_evals : 1000L * (n + 3) * (n + 3);
    s->max_restarts = o->max_restarts;
    s->cancel = o->cancel;
    s->best_f = INFINITY;
    s->stop = SP_CMAES_RUNNING;
    sp_rng_seed(&s->rng, o->seed);
}

sp_cmaes *sp_cmaes_new(const sp_cmaes_options *opt, sp_error *err)
{
    if (check_options(opt, err))
        return NULL;
    int n = opt->dim;
    int lambda = opt->lambda ? opt->lambda : default_lambda(n);
    if (opt->max_evals > 0 && opt->max_evals < lambda) {
        sp_fail(err, SP_EINVAL, "cmaes: max_evals: %ld, less than one population (lambda = %d)",
                opt->max_evals, lambda);
        return NULL;
    }
    sp_cmaes *s = calloc(1, sizeof *s);
    if (!s) {
        sp_fail(err, SP_ENOMEM, "cmaes: out of memory");
        return NULL;
    }
    /* Every buffer below belongs to s alone and is freed by sp_cmaes_destroy; the
     * population's buffers are replaced whole on a restart (try_restart). */
    s->n = n;
    size_t nn = (size_t)n * n;
    long smin = stagnation_min_gens(n, lambda);
    s->hcap = smin > STAGNATION_MAX_GENS ? smin : STAGNATION_MAX_GENS;
    int ok = population_alloc(&s->pop, lambda, n) == 0;
    s->g0 = malloc(n * sizeof *s->g0);
    s->best_x = malloc(n * sizeof *s->best_x);
    if (opt->lower) {
        s->lo = malloc(n * sizeof *s->lo);
        s->width = malloc(n * sizeof *s->width);
        ok = ok && s->lo && s->width;
    }
    s->m = malloc(n * sizeof *s->m);
    s->D = malloc(n * sizeof *s->D);
    s->pc = malloc(n * sizeof *s->pc);
    s->ps = malloc(n * sizeof *s->ps);
    s->tmp = malloc(n * sizeof *s->tmp);
    s->tmp2 = malloc(n * sizeof *s->tmp2);
    s->C = malloc(nn * sizeof *s->C);
    s->B = malloc(nn * sizeof *s->B);
    s->work = malloc((nn + 3 * (size_t)n) * sizeof *s->work);
    s->hbest = malloc(s->hcap * sizeof *s->hbest);
    s->hmedian = malloc(s->hcap * sizeof *s->hmedian);
    s->hscratch = malloc(s->hcap * sizeof *s->hscratch);
    ok = ok && s->g0 && s->best_x && s->m && s->D && s->pc && s->ps && s->tmp && s->tmp2 &&
         s->C && s->B && s->work && s->hbest && s->hmedian && s->hscratch;
    if (!ok) {
        sp_cmaes_destroy(&s);
        sp_fail(err, SP_ENOMEM, "cmaes: out of memory for dim %d, lambda %d", n, lambda);
        return NULL;
    }
    copy_problem(s, opt);
    set_parameters(s);
    reset_distribution(s);
    return s;
}

void sp_cmaes_destroy(sp_cmaes **self)
{
    if (!self || !*self)
        return;
    sp_cmaes *s = *self;
    population_free(&s->pop);
    free(s->g0);
    free(s->lo);
    free(s->width);
    free(s->m);
    free(s->C);
    free(s->B);
    free(s->D);
    free(s->pc);
    free(s->ps);
    free(s->hbest);
    free(s->hmedian);
    free(s->hscratch);
    free(s->work);
    free(s->tmp);
    free(s->tmp2);
    free(s->best_x);
    free(s);
    *self = NULL;
}

/* ---- ask ------------------------------------------------------------------------ */

const double *sp_cmaes_ask(sp_cmaes *s)
{
    if (s->stop != SP_CMAES_RUNNING)
        return NULL;
    if (s->pending)
        return s->pop.xp;
    int n = s->n;
    for (int k = 0; k < s->pop.lambda; k++) {
        double *y = s->pop.y + (size_t)k * n;
        double *xg = s->pop.xg + (size_t)k * n;
        /* y = B D z, z ~ N(0, I): a sample of N(0, C) (tutorial eq. 38-39) */
        for (int i = 0; i < n; i++)
            s->tmp[i] = s->D[i] * sp_rng_gauss(&s->rng);
        for (int i = 0; i < n; i++) {
            double acc = 0.0;
            const double *Bi = s->B + (size_t)i * n;
            for (int j = 0; j < n; j++)
                acc += Bi[j] * s->tmp[j];
            y[i] = acc;
            xg[i] = s->m[i] + s->sigma * acc;
        }
        phenotype(s, xg, s->pop.xp + (size_t)k * n);
    }
    s->pending = 1;
    return s->pop.xp;
}

/* ---- tell ----------------------------------------------------------------------- */

/* Orders candidates by f, best first, ties by index (a stable bottom-up merge sort), so
 * that the ranking never depends on how a library sort treats equal keys. */
static void rank_candidates(population *p)
{
    int lambda = p->lambda;
    const double *f = p->f;
    int *a = p->order, *b = p->spare;
    for (int k = 0; k < lambda; k++)
        a[k] = k;
    for (int run = 1; run < lambda; run *= 2) {
        for (int lo = 0; lo < lambda; lo += 2 * run) {
            int mid = lo + run < lambda ? lo + run : lambda;
            int hi = lo + 2 * run < lambda ? lo + 2 * run : lambda;
            int i = lo, j = mid, k = lo;
            while (i < mid && j < hi)
                b[k++] = f[a[j]] < f[a[i]] ? a[j++] : a[i++];
            while (i < mid)
                b[k++] = a[i++];
            while (j < hi)
                b[k++] = a[j++];
        }
        int *t = a;
        a = b;
        b = t;
    }
    if (a != p->order)
        memcpy(p->order, a, (size_t)lambda * sizeof *a);
}

static void record_best(sp_cmaes *s)
{
    int k = s->pop.order[0];
    if (s->pop.f[k] < s->best_f) {
        s->best_f = s->pop.f[k];
        memcpy(s->best_x, s->pop.xp + (size_t)k * s->n, (size_t)s->n * sizeof *s->best_x);
    }
}

/* C = (1 - c1 - cmu + c1 dh) C + c1 pc pc^T + cmu sum w_i y_i y_i^T (tutorial eq. 47,
 * sum w_i = 1). Only the upper triangle is computed and then mirrored, which both halves
 * the work and keeps C exactly symmetric for the eigensolver. */
static void update_covariance(sp_cmaes *s, int hsig)
{
    int n = s->n;
    double *C = s->C;
    const double *pc = s->pc;
    double dh = hsig ? 0.0 : s->cc * (2.0 - s->cc);
    double keep = 1.0 - s->c1 - s->cmu + s->c1 * dh;
    for (int i = 0; i < n; i++)
        for (int j = i; j < n; j++)
            C[i * n + j] = keep * C[i * n + j] + s->c1 * pc[i] * pc[j];
    for (int r = 0; r < s->mu; r++) {
        const double *y = s->pop.y + (size_t)s->pop.order[r] * n;
        double wr = s->cmu * s->pop.w[r];
        for (int i = 0; i < n; i++) {
            double wy = wr * y[i];
            for (int j = i; j < n; j++)
                C[i * n + j] += wy * y[j];
        }
    }
    for (int i = 0; i < n; i++)
        for (int j = i + 1; j < n; j++)
            C[j * n + i] = C[i * n + j];
}

/* One generation's update of mean, paths, covariance and step size (tutorial eq. 41-47). */
static void update_distribution(sp_cmaes *s)
{
    int n = s->n;
    const population *p = &s->pop;
    double *yw = s->tmp, *t = s->tmp2;

    for (int i = 0; i < n; i++)
        yw[i] = 0.0;
    for (int r = 0; r < s->mu; r++) {
        const double *y = p->y + (size_t)p->order[r] * n;
        for (int i = 0; i < n; i++)
            yw[i] += p->w[r] * y[i];
    }
    for (int i = 0; i < n; i++)
        s->m[i] += s->sigma * yw[i];            /* c_m = 1 */

    /* p_sigma accumulates C^{-1/2} y_w = B D^{-1} B^T y_w, which is N(0, I) under random
     * selection, so its length against E||N(0, I)|| tells whether steps are too short. */
    for (int j = 0; j < n; j++) {
        double acc = 0.0;
        for (int i = 0; i < n; i++)
            acc += s->B[i * n + j] * yw[i];
        t[j] = acc / s->D[j];
    }
    double cps = sqrt(s->cs * (2.0 - s->cs) * s->mueff), psn2 = 0.0;
    for (int i = 0; i < n; i++) {
        double acc = 0.0;
        for (int j = 0; j < n; j++)
            acc += s->B[i * n + j] * t[j];
        s->ps[i] = (1.0 - s->cs) * s->ps[i] + cps * acc;
        psn2 += s->ps[i] * s->ps[i];
    }
    double psn = sqrt(psn2);
    s->gen++;

    /* h_sigma stalls the p_c update while ||p_sigma|| is large, which happens early or
     * after a fast increase of sigma, so that C does not grow along a step that sigma
     * is already taking care of. */
    double bias = sqrt(1.0 - pow(1.0 - s->cs, 2.0 * s->gen));
    int hsig = psn / bias < (1.4 + 2.0 / (n + 1.0)) * s->chin;
    double cpc = hsig ? sqrt(s->cc * (2.0 - s->cc) * s->mueff) : 0.0;
    for (int i = 0; i < n; i++)
        s->pc[i] = (1.0 - s->cc) * s->pc[i] + cpc * yw[i];

    update_covariance(s, hsig);

    /* Cumulative step-size adaptation (eq. 44); the exponent is capped at 1 so that one
     * generation can at most multiply sigma by e, as in Hansen's reference code. */
    s->sigma *= exp(fmin(1.0, s->cs / s->ds * (psn / s->chin - 1.0)));

    /* Flat fitness: when the best quarter of the population has one f value, selection
     * carries no information; a larger sigma looks for a slope. (The candidate compared
     * with the best is at least the second, or lambda 2 and 3 would always look flat.) */
    int q = (int)(0.1 + p->lambda / 4.0);
    if (q < 1)
        q = 1;
    if (p->f[p->order[0]] == p->f[p->order[q]])
        s->sigma *= exp(0.2 + s->cs / s->ds);
}

/* Refreshes B and D from C once lambda / ((c1 + cmu) n 10) evaluations have passed: C
 * changes little per generation, and the lazy update keeps the O(n^3) decomposition at
 * O(n^2) per evaluation (tutorial, appendix C). */
static void update_eigensystem(sp_cmaes *s)
{
    int n = s->n;
    double gap = s->pop.lambda / ((s->c1 + s->cmu) * n * 10.0);
    if (s->run_evals - s->eigen_evals <= gap)
        return;
    s->eigen_evals = s->run_evals;
    /* eigenvalues come back ascending in D */
    if (sp_cmaes_symeig(n, s->C, s->D, s->B, s->work) != 0 || !(s->D[0] > 0.0) ||
        !isfinite(s->D[n - 1]) || s->D[n - 1] > MAX_CONDITION * s->D[0]) {
        s->ill_conditioned = 1;             /* the run stops before B, D are used again */
        return;
    }
    for (int i = 0; i < n; i++)
        s->D[i] = sqrt(s->D[i]);
}

/* ---- termination ---------------------------------------------------------------- */

static double history(const double *ring, long hcap, long gen)
{
    return ring[(gen - 1) % hcap];
}

static void record_history(sp_cmaes *s)
{
    const population *p = &s->pop;
    long slot = (s->gen - 1) % s->hcap;
    s->hbest[slot] = p->f[p->order[0]];
    s->hmedian[slot] = p->f[p->order[p->lambda / 2]];
}

static int tolx_reached(const sp_cmaes *s)
{
    int n = s->n;
    for (int i = 0; i < n; i++)
        if (s->sigma * sqrt(s->C[i * n + i]) >= s->tol_x || s->sigma * fabs(s->pc[i]) >= s->tol_x)
            return 0;
    return 1;
}

static int tolfun_reached(const sp_cmaes *s)
{
    const population *p = &s->pop;
    long len = 10 + (30L * s->n + p->lambda - 1) / p->lambda;
    if (s->gen < len)
        return 0;
    double lo = p->f[p->order[0]], hi = p->f[p->order[p->lambda - 1]];
    for (long g = s->gen - len + 1; g <= s->gen; g++) {
        double v = history(s->hbest, s->hcap, g);
        lo = fmin(lo, v);
        hi = fmax(hi, v);
    }
    double range = hi == lo ? 0.0 : hi - lo;    /* equal infinities span nothing */
    return range < s->tol_fun;
}

/* Median of the ring entries of generations first .. first + count - 1. */
static double history_median(const sp_cmaes *s, const double *ring, long first, long count)
{
    for (long k = 0; k < count; k++)
        s->hscratch[k] = history(ring, s->hcap, first + k);
    sp_sort_doubles(s->hscratch, (size_t)count);
    return 0.5 * (s->hscratch[(count - 1) / 2] + s->hscratch[count / 2]);
}

/* Hansen's stagnation rule (BIPOP-CMA-ES, BBOB 2009): over the last 20 % of the run's
 * generations, at least 120 + 30 n / lambda and at most 20000, neither the best nor the
 * median f of the most recent 30 % is better than that of the oldest 30 %. The medians
 * are taken every L/20 generations only: the answer moves slowly, the sorting does not
 * come free, and the delay is at most 5 % of the window. */
static int stagnated(const sp_cmaes *s)
{
    long g = s->gen;
    long min_len = stagnation_min_gens(s->n, s->pop.lambda);
    if (g < min_len)
        return 0;
    long len = (g + 4) / 5;
    if (len > STAGNATION_MAX_GENS)
        len = STAGNATION_MAX_GENS;
    if (len < min_len)
        len = min_len;
    long step = len / 20 > 1 ? len / 20 : 1;
    if (g % step)
        return 0;
    long part = (3 * len + 9) / 10;
    long old_first = g - len + 1, new_first = g - part + 1;
    return history_median(s, s->hbest, new_first, part) >=
               history_median(s, s->hbest, old_first, part) &&
           history_median(s, s->hmedian, new_first, part) >=
               history_median(s, s->hmedian, old_first, part);
}

static int local_stop(const sp_cmaes *s)
{
    if (s->ill_conditioned || !isfinite(s->sigma))
        return SP_CMAES_CONDITION;
    if (tolx_reached(s))
        return SP_CMAES_TOLX;
    if (tolfun_reached(s))
        return SP_CMAES_TOLFUN;
    if (stagnated(s))
        return SP_CMAES_STAGNATION;
    return SP_CMAES_RUNNING;
}

/* IPOP: a run that ended on a local criterion starts again from x0 and sigma0 with twice
 * the population, which makes the search more global (Auger & Hansen 2005). Returns
 * RUNNING when restarted, else the final reason: the local one when restarts are used up
 * (or the new population cannot be allocated), BUDGET when it would not fit the budget. */
static int try_restart(sp_cmaes *s, int reason)
{
    if (s->restarts >= s->max_restarts || s->pop.lambda > SP_CMAES_MAX_LAMBDA / 2)
        return reason;
    int lambda = 2 * s->pop.lambda;
    if (s->evals + lambda > s->max_evals)
        return SP_CMAES_BUDGET;
    population p;
    if (population_alloc(&p, lambda, s->n) != 0)
        return reason;
    population_free(&s->pop);
    s->pop = p;
    set_parameters(s);
    reset_distribution(s);
    s->restarts++;
    return SP_CMAES_RUNNING;
}

int sp_cmaes_tell(sp_cmaes *s, const double *f)
{
    if (s->stop != SP_CMAES_RUNNING || !s->pending || !f)
        return s->stop;
    s->pending = 0;
    population *p = &s->pop;
    /* f may be p->f itself (sp_cmaes_minimize evaluates into it): copy in place */
    for (int k = 0; k < p->lambda; k++)
        p->f[k] = isnan(f[k]) ? INFINITY : f[k];
    s->evals += p->lambda;
    s->run_evals += p->lambda;
    rank_candidates(p);
    record_best(s);

    if (s->cancel && atomic_load_explicit(s->cancel, memory_order_relaxed))
        return s->stop = SP_CMAES_CANCELED;
    if (s->best_f <= s->target_f)
        return s->stop = SP_CMAES_TARGET;

    update_distribution(s);
    record_history(s);
    update_eigensystem(s);
    int reason = local_stop(s);
    if (reason != SP_CMAES_RUNNING) {
        reason = try_restart(s, reason);
        if (reason != SP_CMAES_RUNNING)
            return s->stop = reason;
    }
    if (s->evals + s->pop.lambda > s->max_evals)
        return s->stop = SP_CMAES_BUDGET;
    return SP_CMAES_RUNNING;
}

/* ---- queries -------------------------------------------------------------------- */

int sp_cmaes_lambda(const sp_cmaes *s) { return s->pop.lambda; }
int sp_cmaes_dim(const sp_cmaes *s) { return s->n; }
int sp_cmaes_stop(const sp_cmaes *s) { return s->stop; }
long sp_cmaes_evaluations(const sp_cmaes *s) { return s->evals; }
int sp_cmaes_restarts(const sp_cmaes *s) { return s->restarts; }
double sp_cmaes_sigma(const sp_cmaes *s) { return s->sigma; }

double sp_cmaes_best(const sp_cmaes *s, double *x)
{
    if (x)
        memcpy(x, s->best_x, (size_t)s->n * sizeof *x);
    return s->best_f;
}

const char *sp_cmaes_stop_name(int reason)
{
    switch (reason) {
    case SP_CMAES_RUNNING: return "running";
    case SP_CMAES_TARGET: return "target";
    case SP_CMAES_TOLFUN: return "tolfun";
    case SP_CMAES_TOLX: return "tolx";
    case SP_CMAES_STAGNATION: return "stagnation";
    case SP_CMAES_CONDITION: return "condition";
    case SP_CMAES_BUDGET: return "budget";
    case SP_CMAES_CANCELED: return "canceled";
    default: return "unknown";
    }
}

/* ---- driver --------------------------------------------------------------------- */

int sp_cmaes_minimize(const sp_cmaes_options *opt, sp_cmaes_fn fn, void *ctx, double *x_best,
                      sp_cmaes_result *res, sp_error *err)
{
    if (!fn)
        return sp_fail(err, SP_EINVAL, "cmaes: fn: NULL");
    sp_error local = {0};
    sp_cmaes *s = sp_cmaes_new(opt, &local);
    if (!s) {
        if (err)
            *err = local;
        return local.code;
    }
    int n = s->n;
    while (s->stop == SP_CMAES_RUNNING) {
        if (s->cancel && atomic_load_explicit(s->cancel, memory_order_relaxed)) {
            s->stop = SP_CMAES_CANCELED;    /* skip evaluating a population nobody wants */
            break;
        }
        const double *x = sp_cmaes_ask(s);
        int lambda = s->pop.lambda;
        /* Each candidate's f goes to its own slot, so the thread count cannot change the
         * result; tell reads the values from this same buffer. */
        double *f = s->pop.f;
#pragma omp parallel for schedule(static)
        for (int k = 0; k < lambda; k++)
            f[k] = fn(x + (size_t)k * n, ctx, omp_get_thread_num());
        sp_cmaes_tell(s, f);
    }
    double best = sp_cmaes_best(s, x_best);
    if (res) {
        res->f = best;
        res->evaluations = s->evals;
        res->restarts = s->restarts;
        res->stop = s->stop;
    }
    int rc = 0;
    if (s->stop == SP_CMAES_CANCELED)
        rc = sp_fail(err, SP_ECANCELED, "cmaes: canceled after %ld evaluations", s->evals);
    sp_cmaes_destroy(&s);
    return rc;
}
