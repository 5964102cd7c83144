/* bench_net - the classifier's costs on one thread: building the 32^3 distance field of a
 * scan (`field_ms`, 2,000 and 20,000 points), one inference (`net_infer_ms`), and training
 * throughput (`train_samples_per_s`, batches of 32 with the backward pass and Adam), for
 * the default architecture and the committed weights when present. Beside them, measured
 * in the same run, the sgemm rate the network's products rest on, so that the figures can
 * be compared across machines. Prints `name: value` lines. */
#include <cblas.h>
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

#include "field.h"
#include "net.h"
#include "rng.h"

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* Points on a unit sphere's visible half, seen from +Z: a scan-like cloud. */
static void cloud(float *xyz, size_t n, uint64_t seed)
{
    sp_rng r;
    sp_rng_seed(&r, seed);
    for (size_t i = 0; i < n; i++) {
        double x = sp_rng_gauss(&r), y = sp_rng_gauss(&r), z = sp_rng_gauss(&r);
        double l = sqrt(x * x + y * y + z * z);
        xyz[3 * i] = (float)(x / l);
        xyz[3 * i + 1] = (float)(y / l);
        xyz[3 * i + 2] = (float)(fabs(z) / l);
    }
}

static double field_ms(size_t n)
{
    float *xyz = malloc(3 * n * sizeof *xyz);
    sp_field_options fo;
    sp_field_options_default(&fo);
    float *f = malloc(sp_field_size(&fo) * sizeof *f);
    float origin[3] = {0, 0, 3};
    double best = 1e9;
    cloud(xyz, n, 3);
    for (int rep = 0; rep < 20; rep++) {
        double t0 = now();
        if (sp_field_build(xyz, n, origin, &fo, f, NULL))
            break;
        double ms = 1e3 * (now() - t0);
        best = ms < best ? ms : best;
    }
    free(xyz);
    free(f);
    return best;
}

static double sgemm_gflops(void)
{
    const int n = 512;
    float *a = calloc((size_t)n * n, 4), *b = calloc((size_t)n * n, 4), *c = calloc((size_t)n * n, 4);
    double best = 0;
    for (int rep = 0; rep < 5; rep++) {
        double t0 = now();
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, n, n, n, 1, a, n, b, n, 0, c, n);
        double g = 2.0 * n * n * n / (now() - t0) / 1e9;
        best = g > best ? g : best;
    }
    free(a);
    free(b);
    free(c);
    return best;
}

int main(int argc, char **argv)
{
    const char *weights = argc > 1 ? argv[1] : "models/net.weights";
    omp_set_num_threads(1);
    openblas_set_num_threads(1);
    sp_error err = {0};
    printf("sgemm_1thread_gflops: %.1f\n", sgemm_gflops());
    printf("field_ms: %.2f\n", field_ms(2000));
    printf("field_20k_ms: %.2f\n", field_ms(20000));
    sp_net *net = sp_net_load(weights, &err);
    const char *source = "committed weights";
    if (!net) {
        sp_net_arch arch;
        sp_net_arch_default(&arch, 2, 210);
        net = sp_net_new(&arch, 1, &err);
        source = "default architecture, fresh weights";
    }
    if (!net) {
        fprintf(stderr, "bench_net: %s\n", err.msg);
        return 1;
    }
    printf("net_source: %s\n", source);
    printf("net_params: %zu\n", sp_net_n_params(net));
    int in = sp_net_n_inputs(net), k = sp_net_n_outputs(net);
    enum { B = 32 };
    float *x = malloc((size_t)B * in * sizeof *x), *p = malloc((size_t)B * k * sizeof *p);
    sp_rng r;
    sp_rng_seed(&r, 5);
    for (long i = 0; i < (long)B * in; i++)
        x[i] = (float)sp_rng_uniform(&r);
    sp_net_scratch *s = sp_net_scratch_new(net, 1, &err);
    double best = 1e9;
    for (int rep = 0; rep < 20 && s; rep++) {
        double t0 = now();
        sp_net_predict(net, s, x, 1, p);
        double ms = 1e3 * (now() - t0);
        best = ms < best ? ms : best;
    }
    printf("net_infer_ms: %.2f\n", best);
    /* For bench/torch_compare.py: one input and our probabilities for it. */
    FILE *io = s ? fopen("build/bench/net_io.bin", "wb") : NULL;
    if (io) {
        uint32_t hdr[3] = {1, (uint32_t)in, (uint32_t)k};
        sp_net_predict(net, s, x, 1, p);
        fwrite(hdr, sizeof hdr, 1, io);
        fwrite(x, sizeof *x, (size_t)in, io);
        fwrite(p, sizeof *p, (size_t)k, io);
        fclose(io);
    }
    sp_net_scratch_destroy(&s);
    sp_net_train_options to;
    sp_net_train_options_default(&to);
    sp_net_train *t = sp_net_train_new(net, &to, &err);
    int labels[B];
    for (int i = 0; i < B; i++)
        labels[i] = i % k;
    double t0 = now();
    int steps = 4;
    for (int i = 0; t && i < steps; i++)
        sp_net_train_batch(t, x, labels, B, (uint64_t)i, NULL, NULL, &err);
    printf("train_samples_per_s: %.1f\n", steps * B / (now() - t0));
    sp_net_train_destroy(&t);
    sp_net_destroy(&net);
    free(x);
    free(p);
    return 0;
}
