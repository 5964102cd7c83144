#include "chamfer.h"

#include <math.h>

/* Mean of squared nearest-neighbour distances from a to b. */
static double one_way(const float *a, size_t na, const float *b, size_t nb)
{
    double sum = 0;
    for (size_t i = 0; i < na; i++) {
        float best = INFINITY;
        for (size_t j = 0; j < nb; j++) {
            float dx = a[3 * i] - b[3 * j], dy = a[3 * i + 1] - b[3 * j + 1];
            float dz = a[3 * i + 2] - b[3 * j + 2];
            float d = dx * dx + dy * dy + dz * dz;
            best = d < best ? d : best;
        }
        sum += best;
    }
    return na ? sum / (double)na : 0;
}

double sp_chamfer_points(const float *a, size_t na, const float *b, size_t nb)
{
    return one_way(a, na, b, nb) + one_way(b, nb, a, na);
}
