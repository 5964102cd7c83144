#include "stats.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

void sp_stats_latency(sp_stats *s, double ms)
{
    s->latency_ms[s->next_latency] = ms;
    s->next_latency = (s->next_latency + 1) % SP_STATS_WINDOW;
    if (s->n_latency < SP_STATS_WINDOW)
        s->n_latency++;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double rank(const double *sorted, size_t n, double p)
{
    size_t k = (size_t)ceil(p * (double)n);
    if (k < 1)
        k = 1;
    return sorted[k - 1];
}

void sp_stats_percentiles(const sp_stats *s, double *p50, double *p90, double *p99,
                          double *max)
{
    *p50 = *p90 = *p99 = *max = 0;
    size_t n = s->n_latency;
    if (!n)
        return;
    double v[SP_STATS_WINDOW];
    memcpy(v, s->latency_ms, n * sizeof v[0]);
    qsort(v, n, sizeof v[0], cmp_double);
    *p50 = rank(v, n, 0.50);
    *p90 = rank(v, n, 0.90);
    *p99 = rank(v, n, 0.99);
    *max = v[n - 1];
}
