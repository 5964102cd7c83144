#include "synth.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "orderstats.h"
#include "rng.h"

/* Keeps the points whose projection on a random direction is below the (1 - frac)
 * quantile; returns the count kept, or 0 without memory. */
static size_t cut_by_plane(float *xyz, size_t m, double frac, sp_rng *r)
{
    double d[3], len = 0;
    for (int k = 0; k < 3; k++) {
        d[k] = sp_rng_gauss(r);
        len += d[k] * d[k];
    }
    len = sqrt(len);
    float *proj = malloc(m * sizeof *proj), *sorted = malloc(m * sizeof *sorted);
    if (!proj || !sorted) {
        free(proj);
        free(sorted);
        return 0;
    }
    for (size_t i = 0; i < m; i++)
        proj[i] = sorted[i] = (float)((xyz[3 * i] * d[0] + xyz[3 * i + 1] * d[1] +
                                        xyz[3 * i + 2] * d[2]) / len);
    sp_sort_floats(sorted, m);
    float cut = sorted[(size_t)((1.0 - frac) * (double)(m - 1))];
    size_t kept = 0;
    for (size_t i = 0; i < m; i++)
        if (proj[i] <= cut) {
            memmove(xyz + 3 * kept, xyz + 3 * i, 3 * sizeof *xyz);
            kept++;
        }
    free(proj);
    free(sorted);
    return kept;
}

size_t sp_synth_box_scan(const sp_box *boxes, int n_boxes, size_t k, uint64_t seed,
                         double noise_frac, double cut_frac, float *xyz)
{
    size_t m = sp_boxes_sample_surface(boxes, (size_t)n_boxes, k, seed, xyz);
    sp_bounds b = sp_bounds_of_boxes(boxes, (size_t)n_boxes);
    float sigma = (float)noise_frac * sp_bounds_diagonal(&b);
    sp_rng r;
    sp_rng_seed(&r, seed ^ 0x5ca9ba75ull);
    for (size_t i = 0; i < 3 * m; i++)
        xyz[i] += sigma * (float)sp_rng_gauss(&r);
    if (cut_frac > 0 && m > 0)
        m = cut_by_plane(xyz, m, cut_frac, &r);
    return m;
}
