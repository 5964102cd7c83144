/* bench_core - the core engine's figures, each measured side by side with a reference in
 * the same run (machines here are shared and noisy; a ratio carries across them):
 *   the energy kernel's point-box evaluations per second and GFLOP/s (multiplies and adds
 *   only, SP_ENERGY_FLOPS_PER_PAIR) beside this machine's single-precision sgemm GFLOP/s
 *   and beside the FP32 peak of the kernel's instruction set, measured by a loop of
 *   independent FMA chains (all on one thread), and their ratios;
 *   the median time of one four-start fit of a chair template on 2,000 points (one core);
 *   CMA-ES's own eigensolver (sp_cmaes_symeig) against LAPACK's dsyevd (OpenBLAS, through
 *   LAPACKE) on covariance-like matrices of N = 10, 20, 40, the question of issue 14. Ours
 *   (rotating contiguous rows, no libm hypot) was faster at all three, so ours stays and
 *   LAPACK is linked by this benchmark only, to keep the question answered.
 * SP_ENERGY_ISA=baseline|avx2|avx512|neon forces the kernel's variant (default: the widest
 * the CPU runs); energy_isa says which ran. Prints one `name: value` line per figure. */
#include <cblas.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#if defined(__x86_64__)
#include <immintrin.h>
#elif defined(__aarch64__)
#include <arm_neon.h>
#endif

#include <lapacke.h>

#include "cmaes.h"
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

/* ---- the FP32 peak of each instruction set ------------------------------------------
 * CHAINS independent dependency chains c = c * a + b (one FMA each where the ISA has FMA,
 * a multiply and an add on the baseline, which has none), enough to cover the FMA latency
 * times the FMA ports of current cores (4 to 5 cycles, 2 to 4 ports), so the loop runs at
 * the throughput of the FP units: the most the kernel's instructions could reach. Counted
 * as sgemm counts: 2 flops per lane per chain and iteration. */
#define PEAK_ITERS (1L << 22)

#define PEAK_LOOP(T, CHAINS, INIT, STEP, SUM)                                               \
    T c[CHAINS];                                                                             \
    for (int k = 0; k < CHAINS; k++)                                                         \
        c[k] = INIT(1.0f + 0.01f * (float)k);                                                \
    for (long it = 0; it < iters; it++) {                                                    \
        _Pragma("GCC unroll 16") for (int k = 0; k < CHAINS; k++) c[k] = STEP(c[k]);         \
    }                                                                                        \
    float s = 0;                                                                             \
    for (int k = 0; k < CHAINS; k++)                                                         \
        s += SUM(c[k]);                                                                      \
    return s

#if defined(__x86_64__)
#define SSE_STEP(v) _mm_add_ps(_mm_mul_ps(v, _mm_set1_ps(0.999f)), _mm_set1_ps(1e-3f))
static float peak_sse(long iters, int *flops)
{
    *flops = 14 * 4 * 2; /* 14 chains + 2 constants fill the 16 xmm registers */
    PEAK_LOOP(__m128, 14, _mm_set1_ps, SSE_STEP, _mm_cvtss_f32);
}

#define AVX2_STEP(v) _mm256_fmadd_ps(v, _mm256_set1_ps(0.999f), _mm256_set1_ps(1e-3f))
#define AVX2_SUM(v) _mm256_cvtss_f32(v)
__attribute__((target("avx2,fma"))) static float peak_avx2(long iters, int *flops)
{
    *flops = 12 * 8 * 2;
    PEAK_LOOP(__m256, 12, _mm256_set1_ps, AVX2_STEP, AVX2_SUM);
}

#define AVX512_STEP(v) _mm512_fmadd_ps(v, _mm512_set1_ps(0.999f), _mm512_set1_ps(1e-3f))
#define AVX512_SUM(v) _mm512_cvtss_f32(v)
__attribute__((target("avx512f"))) static float peak_avx512(long iters, int *flops)
{
    *flops = 16 * 16 * 2;
    PEAK_LOOP(__m512, 16, _mm512_set1_ps, AVX512_STEP, AVX512_SUM);
}
#elif defined(__aarch64__)
#define NEON_STEP(v) vfmaq_f32(vdupq_n_f32(1e-3f), v, vdupq_n_f32(0.999f))
#define NEON_SUM(v) vgetq_lane_f32(v, 0)
static float peak_neon(long iters, int *flops)
{
    *flops = 16 * 4 * 2;
    PEAK_LOOP(float32x4_t, 16, vdupq_n_f32, NEON_STEP, NEON_SUM);
}
#endif

/* Best of five runs of the probe of isa, in GFLOP/s; 0 where this build has none. */
static double peak_gflops(sp_energy_isa isa)
{
    double best = 0;
    volatile float sink = 0;
    for (int rep = 0; rep < 5; rep++) {
        int flops = 0;
        double t0 = now_s();
        switch (isa) {
#if defined(__x86_64__)
        case SP_ENERGY_ISA_BASELINE: sink += peak_sse(PEAK_ITERS, &flops); break;
        case SP_ENERGY_ISA_AVX2: sink += peak_avx2(PEAK_ITERS, &flops); break;
        case SP_ENERGY_ISA_AVX512: sink += peak_avx512(PEAK_ITERS, &flops); break;
#elif defined(__aarch64__)
        case SP_ENERGY_ISA_NEON: sink += peak_neon(PEAK_ITERS, &flops); break;
#endif
        default: return 0;
        }
        double g = (double)flops * (double)PEAK_ITERS / (now_s() - t0) / 1e9;
        best = g > best ? g : best;
    }
    (void)sink;
    return best;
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
static double energy_pairs_per_s(sp_energy_isa isa, size_t n, int n_boxes)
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
            sink += sp_energy_projection_isa(isa, boxes, n_boxes, &pts, scratch);
        }
        double rate = (double)reps * (double)n * n_boxes / (now_s() - t0);
        best = rate > best ? rate : best;
    }
    (void)sink;
    free(x);
    return best;
}

/* Best-of-five microseconds per eigendecomposition of one n x n covariance-like matrix
 * (G G^T + a growing diagonal), ours and LAPACK's; -1 on a LAPACK error. */
static int eigen_us(int n, double *own_us, double *lapack_us)
{
    size_t nn = (size_t)n * n;
    double *a = malloc(nn * sizeof *a), *g = malloc(nn * sizeof *g), *v = malloc(nn * sizeof *v);
    double *w = malloc((size_t)n * sizeof *w);
    size_t lwork = 1 + 6 * (size_t)n + 2 * nn; /* dsyevd's with vectors, above ours */
    double *work = malloc(lwork * sizeof *work);
    lapack_int *iwork = malloc((3 + 5 * (size_t)n) * sizeof *iwork);
    int rc = -1;
    if (!a || !g || !v || !w || !work || !iwork)
        goto done;
    sp_rng r;
    sp_rng_seed(&r, (uint64_t)n);
    for (size_t i = 0; i < nn; i++)
        g[i] = sp_rng_gauss(&r);
    for (int i = 0; i < n; i++)
        for (int j = 0; j < n; j++) {
            double t = i == j ? 0.1 * (i + 1) : 0.0;
            for (int k = 0; k < n; k++)
                t += g[i * n + k] * g[j * n + k];
            a[i * n + j] = t;
        }
    int reps = 40000 / n;
    *own_us = *lapack_us = 1e30;
    for (int round = 0; round < 5; round++) {
        double t0 = now_s();
        for (int k = 0; k < reps; k++)
            sp_cmaes_symeig(n, a, w, v, work);
        double t = 1e6 * (now_s() - t0) / reps;
        *own_us = t < *own_us ? t : *own_us;
        t0 = now_s();
        for (int k = 0; k < reps; k++) {
            memcpy(v, a, nn * sizeof *v); /* symmetric: row- and column-major alike */
            if (LAPACKE_dsyevd_work(LAPACK_COL_MAJOR, 'V', 'L', n, v, n, w, work,
                                    (lapack_int)lwork, iwork, 3 + 5 * n) != 0)
                goto done;
        }
        t = 1e6 * (now_s() - t0) / reps;
        *lapack_us = t < *lapack_us ? t : *lapack_us;
    }
    rc = 0;
done:
    free(a); free(g); free(v); free(w); free(work); free(iwork);
    return rc;
}

static int fit_chair_ms(const char *dir, sp_energy_isa isa, double *out_ms, long *out_evals)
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
        o.energy.isa = isa;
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
    sp_energy_isa want = SP_ENERGY_ISA_AUTO;
    const char *forced = getenv("SP_ENERGY_ISA");
    if (forced && *forced && sp_energy_isa_parse(forced, &want)) {
        fprintf(stderr, "bench_core: SP_ENERGY_ISA=%s: not one of auto, baseline, avx2, "
                        "avx512, neon\n", forced);
        return 2;
    }
    if (!sp_energy_isa_supported(want)) {
        fprintf(stderr, "bench_core: SP_ENERGY_ISA=%s: this build or CPU has no such variant\n",
                forced);
        return 2;
    }
    sp_energy_isa isa = sp_energy_isa_resolve(want);
    openblas_set_num_threads(1);
    omp_set_num_threads(1);
    printf("energy_isa: %s\n", sp_energy_isa_name(isa));
    double peak = 0;
    for (int k = SP_ENERGY_ISA_BASELINE; k < SP_ENERGY_ISA_COUNT; k++)
        if (sp_energy_isa_supported((sp_energy_isa)k)) {
            double g = peak_gflops((sp_energy_isa)k);
            printf("peak_fp32_1thread_gflops_%s: %.2f\n", sp_energy_isa_name((sp_energy_isa)k), g);
            if (k == (int)isa)
                peak = g;
        }
    double sgemm = sgemm_gflops();
    double pairs = energy_pairs_per_s(isa, 2000, 10);
    double gflops = pairs * SP_ENERGY_FLOPS_PER_PAIR / 1e9;
    printf("sgemm_1thread_gflops: %.2f\n", sgemm);
    printf("energy_point_box_per_s: %.3e\n", pairs);
    printf("energy_flops_per_pair: %d\n", SP_ENERGY_FLOPS_PER_PAIR);
    printf("energy_gflops: %.2f\n", gflops);
    printf("energy_vs_sgemm: %.3f\n", sgemm > 0 ? gflops / sgemm : 0);
    printf("energy_vs_peak: %.3f\n", peak > 0 ? gflops / peak : 0);
    /* Every variant the CPU runs, measured in turn three times over in this run (a shared
     * machine's load moves between runs): each one's speed over the baseline's. */
    double best[SP_ENERGY_ISA_COUNT] = {0};
    for (int round = 0; round < 3; round++)
        for (int k = SP_ENERGY_ISA_BASELINE; k < SP_ENERGY_ISA_COUNT; k++)
            if (sp_energy_isa_supported((sp_energy_isa)k)) {
                double r = energy_pairs_per_s((sp_energy_isa)k, 2000, 10);
                best[k] = r > best[k] ? r : best[k];
            }
    sp_energy_isa base = sp_energy_isa_supported(SP_ENERGY_ISA_BASELINE) ? SP_ENERGY_ISA_BASELINE
                                                                         : SP_ENERGY_ISA_NEON;
    for (int k = SP_ENERGY_ISA_BASELINE; k < SP_ENERGY_ISA_COUNT; k++)
        if (best[k] > 0 && k != (int)base)
            printf("energy_%s_vs_%s: %.2f\n", sp_energy_isa_name((sp_energy_isa)k),
                   sp_energy_isa_name(base), best[k] / best[base]);
    double ms;
    long evals = 0;
    if (fit_chair_ms(dir, isa, &ms, &evals))
        return 1;
    printf("fit_chair_2000pts_evaluations: %ld\n", evals);
    printf("fit_chair_2000pts_ms: %.1f\n", ms);
    static const int dims[] = {10, 20, 40};
    for (int k = 0; k < 3; k++) {
        double own, lapack;
        if (eigen_us(dims[k], &own, &lapack)) {
            fprintf(stderr, "bench_core: LAPACKE_dsyevd failed at N = %d\n", dims[k]);
            return 1;
        }
        printf("cmaes_eigen_own_n%d_us: %.1f\n", dims[k], own);
        printf("cmaes_eigen_lapack_n%d_us: %.1f\n", dims[k], lapack);
        /* LAPACK's speed relative to ours: above 1 where LAPACK is faster */
        printf("cmaes_eigen_lapack_vs_own_n%d: %.2f\n", dims[k], own / lapack);
    }
    return 0;
}
