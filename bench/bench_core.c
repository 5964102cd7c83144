/* bench_core - the core engine's figures, each measured side by side with a reference in
 * the same run (machines here are shared and noisy; a ratio carries across them):
 *   the energy kernel's point-box evaluations per second and GFLOP/s beside this machine's
 *   single-precision sgemm GFLOP/s (both on one thread), and their ratio;
 *   the median time of one four-start fit of a chair template on 2,000 points (one core).
 * Prints one `name: value` line per figure. */
#include <cblas.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "energy.h"
#include "fit.h"
#include "rng.h"
#include "synth.h"
#include "template.h"

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double median(double *v, int n)
{
    qsort(v, (size_t)n, sizeof *v, cmp_double);
    return n % 2 ? v[n / 2] : 0.5 * (v[n / 2 - 1] + v[n / 2]);
}

/* Best of several timed sgemm calls at a size where OpenBLAS runs near its peak. */
static double sgemm_gflops(void)
{
    const int n = 768;
    float *a = malloc((size_t)n * n * sizeof *a), *b = malloc((size_t)n * n * sizeof *b);
    float *c = malloc((size_t)n * n * sizeof *c);
    if (!a || !b || !c) {
        free(a); free(b); free(c);
        return 0;
    }
    for (int i = 0; i < n * n; i++) {
        a[i] = (float)((i * 7) % 13) * 0.1f;
        b[i] = (float)((i * 5) % 11) * 0.1f;
    }
    double best = 0;
    for (int rep = 0; rep < 7; rep++) {
        double t0 = now_s();
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, n, n, n, 1.0f, a, n, b, n, 0.0f,
                    c, n);
        double g = 2.0 * n * n * (double)n / (now_s() - t0) / 1e9;
        best = g > best ? g : best;
    }
    free(a); free(b); free(c);
    return best;
}

/* Best-of-several rate of the projection kernel on n points against n_boxes boxes. */
static double energy_pairs_per_s(size_t n, int n_boxes)
{
    float *x = malloc(4 * n * sizeof(float));
    if (!x)
        return 0;
    float *y = x + n, *z = y + n, *scratch = z + n;
    sp_rng r;
    sp_rng_seed(&r, 42);
    for (size_t i = 0; i < n; i++) {
        x[i] = (float)sp_rng_uniform(&r) - 0.5f;
        y[i] = (float)sp_rng_uniform(&r) - 0.5f;
        z[i] = (float)sp_rng_uniform(&r) - 0.5f;
    }
    sp_box boxes[32];
    for (int j = 0; j < n_boxes; j++)
        for (int k = 0; k < 3; k++) {
            boxes[j].c[k] = (float)sp_rng_uniform(&r) - 0.5f;
            boxes[j].s[k] = 0.05f + 0.3f * (float)sp_rng_uniform(&r);
        }
    sp_points pts = {x, y, z, n};
    const int reps = 2000;
    double best = 0;
    volatile float sink = 0;
    for (int round = 0; round < 5; round++) {
        double t0 = now_s();
        for (int k = 0; k < reps; k++) {
            boxes[0].c[0] = 0.001f * (float)k; /* keep the compiler from hoisting the work */
            sink += sp_energy_projection(boxes, n_boxes, &pts, scratch);
        }
        double rate = (double)reps * (double)n * n_boxes / (now_s() - t0);
        best = rate > best ? rate : best;
    }
    (void)sink;
    free(x);
    return best;
}

static int fit_chair_ms(const char *dir, double *out_ms, long *out_evals)
{
    sp_template t;
    sp_error err = {0};
    char path[512];
    snprintf(path, sizeof path, "%s/chair_four_legs.json", dir);
    if (sp_template_load(path, &t, &err)) {
        fprintf(stderr, "bench_core: %s\n", err.msg);
        return -1;
    }
    float *xyz = malloc(3 * 2000 * sizeof *xyz);
    if (!xyz)
        return -1;
    double p[SP_TEMPLATE_MAX_PARAMS], ms[11];
    sp_box truth[SP_TEMPLATE_MAX_NODES];
    sp_rng r;
    sp_rng_seed(&r, 7);
    for (int rep = 0; rep < 11; rep++) {
        for (int i = 0; i < t.n_params; i++)
            p[i] = t.params[i].lo + (t.params[i].hi - t.params[i].lo) * sp_rng_uniform(&r);
        sp_template_instantiate(&t, p, truth);
        size_t n = sp_synth_box_scan(truth, t.n_nodes, 2000, (uint64_t)rep + 1, 0.005, 0, xyz);
        sp_fit_options o;
        sp_fit_options_default(&o);
        o.starts = 4;
        sp_fit_result res;
        double t0 = now_s();
        if (sp_fit(&t, xyz, n, &o, &res, &err)) {
            fprintf(stderr, "bench_core: %s\n", err.msg);
            free(xyz);
            return -1;
        }
        ms[rep] = 1e3 * (now_s() - t0);
        *out_evals = res.evaluations;
    }
    *out_ms = median(ms, 11);
    free(xyz);
    return 0;
}

int main(int argc, char **argv)
{
    const char *dir = argc > 1 ? argv[1] : "models/templates";
    openblas_set_num_threads(1);
    omp_set_num_threads(1);
    double sgemm = sgemm_gflops();
    double pairs = energy_pairs_per_s(2000, 10);
    double gflops = pairs * SP_ENERGY_FLOPS_PER_PAIR / 1e9;
    printf("sgemm_1thread_gflops: %.2f\n", sgemm);
    printf("energy_point_box_per_s: %.3e\n", pairs);
    printf("energy_gflops: %.2f\n", gflops);
    printf("energy_vs_sgemm: %.3f\n", sgemm > 0 ? gflops / sgemm : 0);
    double ms;
    long evals = 0;
    if (fit_chair_ms(dir, &ms, &evals))
        return 1;
    printf("fit_chair_2000pts_evaluations: %ld\n", evals);
    printf("fit_chair_2000pts_ms: %.1f\n", ms);
    return 0;
}
