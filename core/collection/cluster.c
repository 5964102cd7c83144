#include "cluster.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "rng.h"

static double dist2(const double *a, const double *b, int dim)
{
    double s = 0.0;
    for (int i = 0; i < dim; i++)
        s += (a[i] - b[i]) * (a[i] - b[i]);
    return s;
}

/* k-means++: the first centre uniformly, each next one with probability proportional to
 * the squared distance to the nearest centre so far. Stops early when every point sits on
 * a centre (fewer distinct points than k). Returns the number of centres chosen. */
static int seed_centres(const double *x, int n, int dim, int k, sp_rng *r, double *centres,
                        double *d2)
{
    int first = (int)sp_rng_below(r, (uint64_t)n);
    memcpy(centres, x + (size_t)first * dim, (size_t)dim * sizeof *centres);
    for (int i = 0; i < n; i++)
        d2[i] = dist2(x + (size_t)i * dim, centres, dim);
    int made = 1;
    while (made < k) {
        double total = 0.0;
        for (int i = 0; i < n; i++)
            total += d2[i];
        if (!(total > 0.0))
            break;
        double pick = sp_rng_uniform(r) * total;
        int chosen = n - 1;
        for (int i = 0; i < n; i++) {
            pick -= d2[i];
            if (pick < 0.0 && d2[i] > 0.0) {
                chosen = i;
                break;
            }
        }
        double *c = centres + (size_t)made * dim;
        memcpy(c, x + (size_t)chosen * dim, (size_t)dim * sizeof *c);
        for (int i = 0; i < n; i++) {
            double d = dist2(x + (size_t)i * dim, c, dim);
            d2[i] = d < d2[i] ? d : d2[i];
        }
        made++;
    }
    return made;
}

static int nearest(const double *p, const double *centres, int k, int dim, double *d)
{
    int best = 0;
    double bd = INFINITY;
    for (int j = 0; j < k; j++) {
        double dj = dist2(p, centres + (size_t)j * dim, dim);
        if (dj < bd) {
            bd = dj;
            best = j;
        }
    }
    *d = bd;
    return best;
}

/* An emptied cluster takes the point furthest from its centre, so every cluster keeps a
 * member and the result stays deterministic. */
static void refill_empty(const double *x, int n, int dim, sp_kmeans *km, int j)
{
    int far = 0;
    double fd = -1.0;
    for (int i = 0; i < n; i++) {
        if (km->sizes[km->assign[i]] <= 1)
            continue;
        double d = dist2(x + (size_t)i * dim, km->centres + (size_t)km->assign[i] * dim, dim);
        if (d > fd) {
            fd = d;
            far = i;
        }
    }
    if (fd < 0.0)
        return;
    km->sizes[km->assign[far]]--;
    km->assign[far] = j;
    km->sizes[j] = 1;
    memcpy(km->centres + (size_t)j * dim, x + (size_t)far * dim, (size_t)dim * sizeof(double));
}

int sp_kmeans_run(const double *x, int n, int dim, int k, uint64_t seed, int max_iter,
                  sp_kmeans *out, sp_error *err)
{
    memset(out, 0, sizeof *out);
    if (n < 1 || dim < 1 || k < 1)
        return sp_fail(err, SP_EINVAL, "k-means: need points (%d), dimensions (%d) and k (%d) "
                       "of at least 1", n, dim, k);
    for (long i = 0; i < (long)n * dim; i++)
        if (!isfinite(x[i]))
            return sp_fail(err, SP_EINVAL, "k-means: point %ld value %ld is not finite",
                           i / dim, i % dim);
    if (k > n)
        k = n;
    double *d2 = malloc((size_t)n * sizeof *d2);
    out->centres = malloc((size_t)k * dim * sizeof *out->centres);
    out->assign = malloc((size_t)n * sizeof *out->assign);
    out->sizes = calloc((size_t)k, sizeof *out->sizes);
    if (!d2 || !out->centres || !out->assign || !out->sizes) {
        free(d2);
        sp_kmeans_clear(out);
        return sp_fail(err, SP_ENOMEM, "k-means: no memory for %d points", n);
    }
    sp_rng r;
    sp_rng_seed(&r, seed);
    out->dim = dim;
    out->k = seed_centres(x, n, dim, k, &r, out->centres, d2);
    for (int i = 0; i < n; i++)
        out->assign[i] = -1;
    for (out->iterations = 0; out->iterations < (max_iter > 0 ? max_iter : 100);) {
        out->iterations++;
        int changed = 0;
        memset(out->sizes, 0, (size_t)out->k * sizeof *out->sizes);
        out->inertia = 0.0;
        for (int i = 0; i < n; i++) {
            double d;
            int j = nearest(x + (size_t)i * dim, out->centres, out->k, dim, &d);
            changed += j != out->assign[i];
            out->assign[i] = j;
            out->sizes[j]++;
            out->inertia += d;
        }
        for (int j = 0; j < out->k; j++)
            if (out->sizes[j] == 0)
                refill_empty(x, n, dim, out, j);
        if (!changed)
            break;
        memset(out->centres, 0, (size_t)out->k * dim * sizeof *out->centres);
        for (int i = 0; i < n; i++)
            for (int t = 0; t < dim; t++)
                out->centres[(size_t)out->assign[i] * dim + t] += x[(size_t)i * dim + t];
        for (int j = 0; j < out->k; j++)
            for (int t = 0; t < dim; t++)
                out->centres[(size_t)j * dim + t] /= out->sizes[j];
    }
    free(d2);
    return 0;
}

void sp_kmeans_clear(sp_kmeans *km)
{
    free(km->centres);
    free(km->assign);
    free(km->sizes);
    memset(km, 0, sizeof *km);
}
