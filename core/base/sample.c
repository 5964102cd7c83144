#include "sample.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "rng.h"

void sp_samples_clear(sp_samples *s)
{
    free(s->xyz);
    free(s->label);
    free(s->face);
    memset(s, 0, sizeof *s);
}

static double triangle_area(const sp_mesh *m, size_t i)
{
    const float *a = m->v + 3 * m->f[3 * i], *b = m->v + 3 * m->f[3 * i + 1],
                *c = m->v + 3 * m->f[3 * i + 2];
    double u[3], w[3];
    for (int k = 0; k < 3; k++) {
        u[k] = (double)b[k] - a[k];
        w[k] = (double)c[k] - a[k];
    }
    double x = u[1] * w[2] - u[2] * w[1], y = u[2] * w[0] - u[0] * w[2],
           z = u[0] * w[1] - u[1] * w[0];
    return 0.5 * sqrt(x * x + y * y + z * z);
}

int sp_sample_surface(const sp_mesh *m, size_t n, uint64_t seed, sp_samples *out,
                      sp_error *err)
{
    memset(out, 0, sizeof *out);
    if (n == 0 || n > SP_SAMPLE_MAX_POINTS)
        return sp_fail(err, SP_EINVAL, "sample: %zu points asked, 1 to %zu allowed", n,
                       SP_SAMPLE_MAX_POINTS);
    if (m->n_faces == 0)
        return sp_fail(err, SP_EINVAL, "sample: the mesh has no faces");
    /* cdf[i]: the area of faces 0..i. A point goes to the first face whose cdf exceeds
     * u * total, which a face of zero area never is. */
    double *cdf = malloc(m->n_faces * sizeof(double));
    if (!cdf)
        return sp_fail(err, SP_ENOMEM, "sample: no memory for %zu faces", m->n_faces);
    double total = 0.0;
    for (size_t i = 0; i < m->n_faces; i++) {
        total += triangle_area(m, i);
        cdf[i] = total;
    }
    if (!(total > 0) || !isfinite(total)) {
        free(cdf);
        return sp_fail(err, SP_EINVAL, "sample: the mesh's area is %g (%zu faces); it must "
                       "be positive and finite", total, m->n_faces);
    }
    out->xyz = malloc(n * 3 * sizeof(float));
    out->label = malloc(n * sizeof(int32_t));
    out->face = malloc(n * sizeof(uint32_t));
    if (!out->xyz || !out->label || !out->face) {
        free(cdf);
        sp_samples_clear(out);
        return sp_fail(err, SP_ENOMEM, "sample: no memory for %zu points", n);
    }
    sp_rng rng;
    sp_rng_seed(&rng, seed);
    for (size_t s = 0; s < n; s++) {
        double u = sp_rng_uniform(&rng) * total;
        size_t lo = 0, hi = m->n_faces - 1;
        while (lo < hi) {
            size_t mid = lo + (hi - lo) / 2;
            if (cdf[mid] > u)
                hi = mid;
            else
                lo = mid + 1;
        }
        /* Rounding can leave u at the very top: step back onto a face with area. */
        while (lo > 0 && cdf[lo] == cdf[lo - 1])
            lo--;
        const float *a = m->v + 3 * m->f[3 * lo], *b = m->v + 3 * m->f[3 * lo + 1],
                    *c = m->v + 3 * m->f[3 * lo + 2];
        double r1 = sqrt(sp_rng_uniform(&rng)), r2 = sp_rng_uniform(&rng);
        double wa = 1.0 - r1, wb = r1 * (1.0 - r2), wc = r1 * r2;
        for (int k = 0; k < 3; k++)
            out->xyz[3 * s + (size_t)k] = (float)(wa * a[k] + wb * b[k] + wc * c[k]);
        out->label[s] = m->face_label[lo];
        out->face[s] = (uint32_t)lo;
    }
    out->n = n;
    free(cdf);
    return 0;
}
