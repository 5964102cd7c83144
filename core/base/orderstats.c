/* orderstats.c - order statistics: see orderstats.h. */
#include "orderstats.h"

#include <math.h>
#include <stdlib.h>

static int compare_doubles(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static int compare_floats(const void *a, const void *b)
{
    float x = *(const float *)a, y = *(const float *)b;
    return (x > y) - (x < y);
}

void sp_sort_floats(float *x, size_t n)
{
    if (n > 1)
        qsort(x, n, sizeof *x, compare_floats);
}

void sp_sort_doubles(double *x, size_t n)
{
    if (n > 1)
        qsort(x, n, sizeof *x, compare_doubles);
}

double sp_median_in_place(double *x, size_t n)
{
    if (n == 0)
        return NAN;
    sp_sort_doubles(x, n);
    return n % 2 ? x[n / 2] : 0.5 * (x[n / 2 - 1] + x[n / 2]);
}
