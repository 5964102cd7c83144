/* The cluster classifier's network: finite-difference gradient checks of every layer and of
 * a whole small network, training on a tiny synthetic task, the weights file round trip
 * and its refusals, checkpoints, and inference from two threads at once. */
#include <cblas.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "clusterdb.h"   /* sp_crc32, to forge files with a valid checksum */
#include "fileio.h"
#include "net.h"
#include "rng.h"
#include "test.h"

static sp_net *make_net(const char *spec, int cin, int d, int h, int w, int k, uint64_t seed)
{
    sp_net_arch a;
    memset(&a, 0, sizeof a);
    a.in_channels = cin;
    a.in_size[0] = d, a.in_size[1] = h, a.in_size[2] = w;
    a.n_classes = k;
    snprintf(a.spec, sizeof a.spec, "%s", spec);
    sp_error err = {0};
    sp_net *net = sp_net_new(&a, seed, &err);
    if (!net)
        printf("    sp_net_new(\"%s\"): %s\n", spec, err.msg);
    return net;
}

static sp_net_train *make_train(sp_net *net, int max_batch, float lr)
{
    sp_net_train_options o;
    sp_net_train_options_default(&o);
    o.max_batch = max_batch;
    o.lr = lr;
    sp_error err = {0};
    sp_net_train *t = sp_net_train_new(net, &o, &err);
    if (!t)
        printf("    sp_net_train_new: %s\n", err.msg);
    return t;
}

static void fill_gauss(float *x, size_t n, sp_rng *r, double sd)
{
    for (size_t i = 0; i < n; i++)
        x[i] = (float)(sd * sp_rng_gauss(r));
}

static char *tmp_path(char *buf, size_t n, const char *name)
{
    snprintf(buf, n, "/tmp/sp_net_%d_%s", (int)getpid(), name);
    return buf;
}

/* --- architecture ----------------------------------------------------------------- */

TEST(net_default_arch_has_the_3d_nin_shapes)
{
    sp_net_arch a;
    sp_net_arch_default(&a, 2, 40);
    sp_error err = {0};
    sp_net *net = sp_net_new(&a, 1, &err);
    REQUIRE(net);
    CHECK_INT(sp_net_n_inputs(net), 2 * 32 * 32 * 32);
    CHECK_INT(sp_net_n_outputs(net), 40);
    int conv_sides[3], nc = 0;
    size_t total = 0;
    for (int i = 0; i < sp_net_n_layers(net); i++) {
        sp_net_layer_info li;
        REQUIRE(sp_net_layer(net, i, &li) == 0);
        if (strcmp(li.kind, "conv") == 0 && nc < 3)
            conv_sides[nc++] = li.out_d;
        /* conv, conv1 and fc before a bn have no bias; the last fc has one */
        if (strcmp(li.kind, "fc") == 0 || strcmp(li.kind, "conv") == 0 ||
            strcmp(li.kind, "conv1") == 0)
            CHECK_INT(li.has_bias, i == sp_net_n_layers(net) - 1);
        total += li.n_params;
    }
    REQUIRE(nc == 3);
    CHECK_INT(conv_sides[0], 14);
    CHECK_INT(conv_sides[1], 5);
    CHECK_INT(conv_sides[2], 2);
    CHECK_INT(total, sp_net_n_params(net));
    sp_net_layer_info first;
    sp_net_layer(net, 0, &first);
    CHECK_INT(first.n_params, 32 * 2 * 6 * 6 * 6);
    CHECK_NEAR(first.macs, 32.0 * 2 * 216 * 14 * 14 * 14, 0.5);
    sp_net_destroy(&net);
    CHECK(net == NULL);
}

TEST(net_spec_errors_name_the_layer_and_the_reason)
{
    static const struct {
        const char *spec, *expect;
    } cases[] = {
        {"conv 4 3 2 | pool 2", "layer 2"},
        {"conv 4 3", "conv C k s [p]"},
        {"conv 4 9 1", "larger than the padded input"},
        {"conv 4 3 1 3", "padding 3"},
        {"fc 0", "fc N"},
        {"fc K", "fc N"},             /* n_classes is 0 below */
        {"drop 1", "0 <= q < 1"},
        {"relu | | relu", "empty layer"},
        {"bn 3", "no arguments"},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        sp_net_arch a;
        memset(&a, 0, sizeof a);
        a.in_channels = 1;
        a.in_size[0] = a.in_size[1] = a.in_size[2] = 6;
        snprintf(a.spec, sizeof a.spec, "%s", cases[i].spec);
        sp_error err = {0};
        sp_net *net = sp_net_new(&a, 1, &err);
        CHECK(net == NULL);
        CHECK_INT(err.code, SP_EINVAL);
        if (!strstr(err.msg, cases[i].expect))
            printf("    \"%s\": message \"%s\" lacks \"%s\"\n", cases[i].spec, err.msg,
                   cases[i].expect);
        CHECK(strstr(err.msg, cases[i].expect) != NULL);
        sp_net_destroy(&net);
    }
}

TEST(net_same_seed_same_weights_other_seed_other_weights)
{
    sp_net *a = make_net("conv 4 3 2 | bn | relu | fc K", 1, 6, 6, 6, 3, 5);
    sp_net *b = make_net("conv 4 3 2 | bn | relu | fc K", 1, 6, 6, 6, 3, 5);
    sp_net *c = make_net("conv 4 3 2 | bn | relu | fc K", 1, 6, 6, 6, 3, 6);
    REQUIRE(a && b && c);
    size_t n;
    float *pa = sp_net_params(a, &n);
    CHECK(memcmp(pa, sp_net_params(b, NULL), n * sizeof(float)) == 0);   /* n set above */
    CHECK(memcmp(pa, sp_net_params(c, NULL), n * sizeof(float)) != 0);
    /* He initialisation: the first conv's weights have variance 2 / fan_in = 2 / 27 */
    double ss = 0;
    for (int i = 0; i < 4 * 27; i++)
        ss += (double)pa[i] * pa[i];
    CHECK_NEAR(ss / (4 * 27), 2.0 / 27, 0.4 * 2.0 / 27);
    sp_net_destroy(&a);
    sp_net_destroy(&b);
    sp_net_destroy(&c);
}

/* --- forward passes against direct formulas ---------------------------------------- */

/* The net's outputs against a direct, double-precision convolution with PyTorch's Conv3d
 * semantics and weight layout [out][in][kd][kh][kw] (NCDHW input, zero padding). */
static double conv_vs_direct(int cin, int cout, int d, int h, int w, int k, int s, int p,
                             int batch)
{
    char spec[64];
    snprintf(spec, sizeof spec, "conv %d %d %d %d", cout, k, s, p);
    sp_net *net = make_net(spec, cin, d, h, w, 0, 31);
    if (!net)
        return INFINITY;
    sp_rng rng;
    sp_rng_seed(&rng, 32);
    size_t n_par;
    float *par = sp_net_params(net, &n_par);
    fill_gauss(par, n_par, &rng, 1.0);       /* the bias too */
    int od = (d + 2 * p - k) / s + 1, oh = (h + 2 * p - k) / s + 1, ow = (w + 2 * p - k) / s + 1;
    size_t n_in = (size_t)cin * d * h * w * batch, n_out = (size_t)cout * od * oh * ow * batch;
    float *x = malloc(n_in * sizeof *x), *y = malloc(n_out * sizeof *y);
    sp_net_scratch *sc = sp_net_scratch_new(net, batch, NULL);
    double worst = INFINITY;
    if (x && y && sc && (size_t)sp_net_n_outputs(net) * batch == n_out) {
        fill_gauss(x, n_in, &rng, 1.0);
        worst = sp_net_forward(net, sc, x, batch, y) == 0 ? 0 : INFINITY;
        const float *W = par, *bias = par + (size_t)cout * cin * k * k * k;
        for (int n = 0; n < batch; n++)
            for (int o = 0; o < cout; o++)
                for (int a = 0; a < od; a++)
                    for (int b = 0; b < oh; b++)
                        for (int c = 0; c < ow; c++) {
                            double acc = bias[o];
                            for (int i = 0; i < cin; i++)
                                for (int u = 0; u < k; u++)
                                    for (int v = 0; v < k; v++)
                                        for (int q = 0; q < k; q++) {
                                            int zi = a * s - p + u, yi = b * s - p + v;
                                            int xi = c * s - p + q;
                                            if (zi < 0 || zi >= d || yi < 0 || yi >= h ||
                                                xi < 0 || xi >= w)
                                                continue;
                                            acc += (double)W[(((o * cin + i) * k + u) * k + v) *
                                                             k + q] *
                                                   x[(((size_t)(n * cin + i) * d + zi) * h +
                                                      yi) * w + xi];
                                        }
                            size_t at = (((size_t)(n * cout + o) * od + a) * oh + b) * ow + c;
                            worst = fmax(worst, fabs(y[at] - acc) / (1 + fabs(acc)));
                        }
    }
    free(x);
    free(y);
    sp_net_scratch_destroy(&sc);
    sp_net_destroy(&net);
    return worst;
}

TEST(net_conv_forward_matches_a_direct_convolution)
{
    static const int cases[][9] = {
        /* cin cout  d  h  w  k  s  p  batch */
        {1, 3, 9, 8, 10, 3, 2, 1, 2},
        {2, 4, 7, 9, 8, 4, 3, 2, 3},
        {3, 2, 6, 5, 7, 2, 1, 0, 2},
        {2, 3, 11, 10, 9, 5, 2, 3, 2},
        {1, 2, 5, 5, 5, 5, 1, 0, 1},
        {2, 2, 12, 7, 13, 6, 2, 0, 2},   /* the default net's first kernel */
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        const int *c = cases[i];
        double e = conv_vs_direct(c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7], c[8]);
        if (!(e < 1e-5))
            printf("    case %zu (k %d s %d p %d): error %g\n", i, c[5], c[6], c[7], e);
        CHECK(e < 1e-5);
    }
}

TEST(net_conv1_fc_bn_forward_match_their_formulas)
{
    /* conv1 then fc over the flattened C,D,H,W of a sample, then inference bn */
    const int cin = 2, c1 = 3, d = 2, h = 3, w = 2, nf = 4, batch = 2;
    sp_net *net = make_net("conv1 3 | fc 4 | bn", cin, d, h, w, 0, 33);
    REQUIRE(net);
    sp_rng rng;
    sp_rng_seed(&rng, 34);
    size_t n_par;
    float *par = sp_net_params(net, &n_par);
    fill_gauss(par, n_par, &rng, 1.0);
    const int P = d * h * w;
    CHECK_INT(n_par, c1 * cin + c1 + nf * c1 * P + 2 * nf);   /* fc has no bias before bn */
    const float *W1 = par, *b1 = par + c1 * cin, *W2 = b1 + c1, *g = W2 + nf * c1 * P,
                *beta = g + nf;
    float x[2 * 2 * 12], y[2 * 4];
    fill_gauss(x, sizeof x / sizeof x[0], &rng, 1.0);
    sp_net_scratch *s = sp_net_scratch_new(net, batch, NULL);
    REQUIRE(s);
    REQUIRE(sp_net_forward(net, s, x, batch, y) == 0);
    for (int n = 0; n < batch; n++) {
        double z[3][12];
        for (int o = 0; o < c1; o++)
            for (int v = 0; v < P; v++) {
                z[o][v] = b1[o];
                for (int i = 0; i < cin; i++)
                    z[o][v] += (double)W1[o * cin + i] * x[(n * cin + i) * P + v];
            }
        for (int f = 0; f < nf; f++) {
            double a = 0;
            for (int o = 0; o < c1; o++)
                for (int v = 0; v < P; v++)
                    a += (double)W2[(size_t)f * c1 * P + o * P + v] * z[o][v];
            /* running mean 0 and variance 1 of a new net */
            double expect = g[f] * a / sqrt(1 + 1e-5) + beta[f];
            CHECK_NEAR(y[n * nf + f], expect, 1e-5 * (1 + fabs(expect)));
        }
    }
    sp_net_scratch_destroy(&s);
    sp_net_destroy(&net);
}

/* --- gradient checks -------------------------------------------------------------- */

typedef struct {
    const char *spec;
    int cin, d, h, w, k, batch;
    int ce;              /* loss: softmax cross-entropy (needs k outputs), else sum r_i y_i */
    double eps;          /* central-difference step */
    int away_from_zero;  /* inputs with |x| >= 0.2 (for a lone ReLU) */
} gc_case;

/* Signs of every ReLU layer's input in the last forward pass. */
static size_t relu_signs(const sp_net *net, const sp_net_train *t, unsigned char *s, size_t cap)
{
    size_t m = 0;
    for (int i = 0; i < sp_net_n_layers(net); i++) {
        sp_net_layer_info li;
        sp_net_layer(net, i, &li);
        if (strcmp(li.kind, "relu") != 0)
            continue;
        size_t n;
        const float *x = sp_net_train_activation(t, i, &n);
        for (size_t j = 0; j < n && m < cap; j++)
            s[m++] = x[j] > 0;
    }
    return m;
}

/* The loss at x (forward pass in training mode, fixed dropout masks), and in *mag the size
 * of the terms it is formed from. */
static double eval_loss(sp_net_train *t, const float *x, const gc_case *c, const float *r,
                        const int *labels, int n_out, double *mag)
{
    sp_error err = {0};
    if (sp_net_train_forward(t, x, c->batch, 99, &err))
        return NAN;
    const float *o = sp_net_train_output(t);
    double s = 0, m = 0;
    if (c->ce) {
        s = sp_net_softmax_ce(o, labels, c->batch, n_out, NULL, NULL);
        for (int i = 0; i < c->batch * n_out; i++)
            m = fmax(m, fabs(o[i]));
        m += fabs(s);
    } else {
        for (int i = 0; i < c->batch * n_out; i++) {
            s += (double)r[i] * o[i];
            m += fabs((double)r[i] * o[i]);
        }
    }
    if (mag)
        *mag = m;
    return s;
}

typedef struct {
    int checked, skipped;   /* components compared; skipped for a ReLU flip */
    int resolved;           /* of those, with |gradient| >= 200 atol */
    double worst_rel;       /* largest relative error among the resolved ones */
    int failed;             /* components over 1e-2 relative + atol */
    double dir_rel;         /* relative error of the directional derivative along a
                               random direction in all parameters at once (0 without
                               parameters, inf when every step tried flipped a ReLU) */
    double dir_allow;       /* what rounding may add to it (5 sigma / h, relative) */
} gc_result;

/* Compares the analytic gradient with central differences at up to 250 inputs and 250
 * parameters. A component passes when |fd - g| <= 1e-2 max(|fd|, |g|) + atol, where atol =
 * (5 sigma + 1e-8 mag) / eps bounds what float rounding of the loss (measured: sigma; mag
 * the magnitude of the loss's terms) does to the difference quotient (7 standard
 * deviations). Components with |g| >= 200 atol are "resolved": rounding moves their
 * difference quotient by under 0.5 %, and their relative error alone is below 1e-2. A
 * perturbation that flips a ReLU is skipped (the loss has a kink there). */
static int grad_check(const gc_case *c, gc_result *res)
{
    memset(res, 0, sizeof *res);
    res->dir_rel = INFINITY;
    sp_net *net = make_net(c->spec, c->cin, c->d, c->h, c->w, c->k, 7);
    sp_net_train *t = net ? make_train(net, c->batch, 1e-3f) : NULL;
    if (!t) {
        sp_net_destroy(&net);
        return -1;
    }
    sp_rng rng;
    sp_rng_seed(&rng, 11);
    size_t n_par, n_in = (size_t)sp_net_n_inputs(net) * c->batch;
    float *par = sp_net_params(net, &n_par);
    /* every parameter moved off its initial value: bn scales off 1, shifts and biases off
     * 0, so that no gradient is special */
    for (size_t i = 0; i < n_par; i++)
        par[i] += (float)(0.2 * sp_rng_gauss(&rng));
    int n_out = sp_net_n_outputs(net);
    float *x = malloc(n_in * sizeof *x), *gx = malloc(n_in * sizeof *gx);
    float *r = malloc((size_t)c->batch * n_out * sizeof *r);
    float *dout = malloc((size_t)c->batch * n_out * sizeof *dout);
    float *gp = malloc(n_par * sizeof *gp), *p0 = malloc(n_par * sizeof *p0);
    float *dir = malloc(n_par * sizeof *dir);
    int *labels = malloc((size_t)c->batch * sizeof *labels);
    size_t cap = 1 << 20;
    unsigned char *s0 = malloc(cap), *s1 = malloc(cap), *s2 = malloc(cap);
    fill_gauss(x, n_in, &rng, 1.0);
    if (c->away_from_zero)
        for (size_t i = 0; i < n_in; i++)
            x[i] = x[i] >= 0 ? 0.2f + x[i] : -0.2f + x[i];
    fill_gauss(r, (size_t)c->batch * n_out, &rng, 1.0);
    for (int i = 0; i < c->batch; i++)
        labels[i] = (int)sp_rng_below(&rng, (uint64_t)n_out);

    double mag, l0 = eval_loss(t, x, c, r, labels, n_out, &mag);
    size_t ns = relu_signs(net, t, s0, cap);
    if (c->ce)
        sp_net_softmax_ce(sp_net_train_output(t), labels, c->batch, n_out, NULL, dout);
    else
        memcpy(dout, r, (size_t)c->batch * n_out * sizeof *r);
    sp_net_train_zero_grad(t);
    sp_error err = {0};
    int rc = sp_net_train_backward(t, dout, gx, &err);
    memcpy(gp, sp_net_train_grads(t, NULL), n_par * sizeof *gp);
    /* the rounding noise of the loss, measured: the loss moves by sigma when inputs and
     * parameters move by a few ulps, far too little for their true effect to show */
    double sigma = 0;
    for (int k = 0; k < 32 && rc == 0; k++) {
        float *v = k % 2 ? par : x;
        size_t i = (size_t)sp_rng_below(&rng, k % 2 ? n_par : n_in);
        float keep = v[i];
        v[i] = keep + 1e-6f * fmaxf(1.0f, fabsf(keep));
        double d = eval_loss(t, x, c, r, labels, n_out, NULL) - l0;
        v[i] = keep;
        sigma += d * d / 32;
    }
    sigma = sqrt(sigma);
    const double atol = (5 * sigma + 1e-8 * mag) / c->eps;
    for (int pass = 0; pass < 2 && rc == 0; pass++) {
        float *v = pass == 0 ? x : par;
        const float *g = pass == 0 ? gx : gp;
        size_t n = pass == 0 ? n_in : n_par;
        size_t m = n < 250 ? n : 250;
        for (size_t j = 0; j < m; j++) {
            size_t i = n <= 250 ? j : (size_t)sp_rng_below(&rng, n);
            float keep = v[i], up = (float)(keep + c->eps), down = (float)(keep - c->eps);
            v[i] = up;
            double lp = eval_loss(t, x, c, r, labels, n_out, NULL);
            int flip = relu_signs(net, t, s1, cap) != ns || memcmp(s0, s1, ns);
            v[i] = down;
            double lm = eval_loss(t, x, c, r, labels, n_out, NULL);
            flip = flip || relu_signs(net, t, s2, cap) != ns || memcmp(s0, s2, ns);
            v[i] = keep;
            if (flip) {
                res->skipped++;
                continue;
            }
            /* divided by the step float made, not the one asked for */
            double fd = (lp - lm) / ((double)up - down), big = fmax(fabs(fd), fabs(g[i]));
            res->checked++;
            if (fabs(fd - g[i]) > 1e-2 * big + atol) {
                res->failed++;
                printf("    %s %zu: finite difference %.6g, backward %.6g (atol %.2g)\n",
                       pass == 0 ? "input" : "param", i, fd, g[i], atol);
            }
            if (fabs(g[i]) >= 200 * atol) {
                res->resolved++;
                res->worst_rel = fmax(res->worst_rel, fabs(fd - g[i]) / big);
            }
        }
    }
    /* the directional derivative along a random direction in all parameters at once
     * (each moved by about eps / 10), with a step small enough that no ReLU flips; its
     * error may exceed 1e-2 by the rounding allowance 5 sigma / h */
    memcpy(p0, par, n_par * sizeof *p0);
    for (size_t i = 0; i < n_par; i++)
        dir[i] = (float)sp_rng_gauss(&rng);
    double gd = 0, nd = 0;
    for (size_t i = 0; i < n_par; i++) {
        gd += (double)dir[i] * gp[i];
        nd += (double)dir[i] * dir[i];
    }
    for (int tries = 0; tries < 10 && rc == 0 && n_par > 0 && !isfinite(res->dir_rel); tries++) {
        double h = 0.1 * c->eps * pow(0.5, tries) / sqrt(nd / (double)n_par);
        for (size_t i = 0; i < n_par; i++)
            par[i] = (float)(p0[i] + h * dir[i]);
        double lp = eval_loss(t, x, c, r, labels, n_out, NULL);
        int flip = relu_signs(net, t, s1, cap) != ns || memcmp(s0, s1, ns);
        for (size_t i = 0; i < n_par; i++)
            par[i] = (float)(p0[i] - h * dir[i]);
        double lm = eval_loss(t, x, c, r, labels, n_out, NULL);
        flip = flip || relu_signs(net, t, s2, cap) != ns || memcmp(s0, s2, ns);
        memcpy(par, p0, n_par * sizeof *p0);
        if (!flip) {
            res->dir_rel = fabs((lp - lm) / (2 * h) - gd) / fmax(fabs(gd), 1e-30);
            res->dir_allow = 5 * sigma / h / fmax(fabs(gd), 1e-30);
        }
    }
    if (n_par == 0)
        res->dir_rel = 0;
    free(x);
    free(gx);
    free(r);
    free(dout);
    free(gp);
    free(p0);
    free(dir);
    free(labels);
    free(s0);
    free(s1);
    free(s2);
    sp_net_train_destroy(&t);
    sp_net_destroy(&net);
    return rc;
}

static void run_check(const gc_case *c)
{
    gc_result r;
    REQUIRE(grad_check(c, &r) == 0);
    printf("    %s: %d checked, %d resolved, worst relative error %.3g, %d failed, %d "
               "skipped, directional %.3g (rounding %.2g)\n", c->spec, r.checked, r.resolved,
               r.worst_rel, r.failed, r.skipped, r.dir_rel, r.dir_allow);
    CHECK_INT(r.failed, 0);
    CHECK(r.worst_rel < 1e-2);
    CHECK(r.checked >= 20);
    CHECK(r.resolved >= 20 && r.resolved * 10 >= r.checked);   /* the check has teeth */
    CHECK(r.skipped * 4 <= r.checked);
    CHECK(r.dir_rel < 1e-2 + r.dir_allow);
}

TEST(net_grad_conv_with_stride_and_padding)
{
    /* a non-cubic input catches a swapped axis; stride 2 with padding 1 leaves the last
     * column of one axis unused, stride 3 without padding another */
    run_check(&(gc_case){"conv 3 3 2 1", 2, 5, 6, 7, 0, 2, 0, 1e-2, 0});
    run_check(&(gc_case){"conv 2 2 3", 3, 7, 5, 8, 0, 3, 0, 1e-2, 0});
}

TEST(net_grad_conv1)
{
    run_check(&(gc_case){"conv1 4", 3, 3, 2, 4, 0, 2, 0, 1e-2, 0});
}

TEST(net_grad_relu)
{
    run_check(&(gc_case){"relu", 2, 3, 3, 3, 0, 2, 0, 1e-2, 1});
}

TEST(net_grad_batchnorm)
{
    /* bn after a conv (per channel over batch and voxels) and after an fc (over the batch) */
    run_check(&(gc_case){"conv 3 2 1 | bn", 2, 3, 4, 3, 0, 3, 0, 1e-2, 0});
    run_check(&(gc_case){"fc 5 | bn", 2, 2, 3, 2, 0, 4, 0, 3e-3, 0});
}

TEST(net_grad_fc)
{
    run_check(&(gc_case){"fc 5", 2, 2, 3, 2, 0, 3, 0, 1e-2, 0});
    run_check(&(gc_case){"fc 4 | fc 3", 1, 2, 2, 2, 0, 2, 0, 1e-2, 0});
}

TEST(net_grad_dropout)
{
    run_check(&(gc_case){"conv1 3 | drop 0.4", 2, 3, 3, 3, 0, 2, 0, 1e-2, 0});
}

TEST(net_grad_softmax_cross_entropy)
{
    run_check(&(gc_case){"fc K", 2, 2, 2, 3, 5, 4, 1, 1e-2, 0});
}

TEST(net_grad_whole_small_network)
{
    /* every layer kind at once; the second convolution leaves 2 x 2 x 3 voxels, so the fc
     * flattens a grid */
    run_check(&(gc_case){"conv 4 3 2 1 | bn | relu | conv1 4 | bn | relu | conv 5 2 1 | relu | "
                         "conv1 5 | fc 8 | bn | relu | drop 0.25 | fc K",
                         2, 6, 5, 7, 3, 3, 1, 3e-3, 0});
}

TEST(net_softmax_ce_is_stable_for_huge_logits)
{
    float z[6] = {1000, -1000, 999, -50000, 50000, 49999};
    int labels[2] = {2, 1};
    float p[6], dz[6];
    double l = sp_net_softmax_ce(z, labels, 2, 3, p, dz);
    CHECK(isfinite(l));
    double expect = (1.0 + log(1 + exp(-1.0))) * 0.5 + log(1 + exp(-1.0)) * 0.5;
    CHECK_NEAR(l, expect, 1e-6);
    for (int n = 0; n < 2; n++)
        CHECK_NEAR(p[3 * n] + p[3 * n + 1] + p[3 * n + 2], 1.0, 1e-6);
    CHECK_NEAR(dz[2], (p[2] - 1) / 2, 1e-7);
    int bad[2] = {0, 3};
    CHECK(isnan(sp_net_softmax_ce(z, bad, 2, 3, NULL, NULL)));
}

/* --- training --------------------------------------------------------------------- */

/* An 8^3 truncated signed distance field of a sphere (0), an axis-aligned box (1) or a
 * slab across the grid (2), at a random position and size. */
static void make_shape(float *f, int cls, sp_rng *r)
{
    double c[3], e[3];
    for (int i = 0; i < 3; i++)
        c[i] = 3.5 + (sp_rng_uniform(r) - 0.5) * 1.5;
    int axis = (int)sp_rng_below(r, 3);
    double rad = 1.8 + sp_rng_uniform(r) * 1.2;
    for (int i = 0; i < 3; i++)
        e[i] = cls == 1 ? 1.4 + sp_rng_uniform(r) * 1.4 : i == axis ? 0.6 + sp_rng_uniform(r) * 0.5
                                                                    : 100;
    for (int z = 0; z < 8; z++)
        for (int y = 0; y < 8; y++)
            for (int x = 0; x < 8; x++) {
                double p[3] = {z - c[0], y - c[1], x - c[2]}, s;
                if (cls == 0) {
                    s = sqrt(p[0] * p[0] + p[1] * p[1] + p[2] * p[2]) - rad;
                } else {
                    double q[3], out = 0, in = -1e9;
                    for (int i = 0; i < 3; i++) {
                        q[i] = fabs(p[i]) - e[i];
                        out += q[i] > 0 ? q[i] * q[i] : 0;
                        in = fmax(in, q[i]);
                    }
                    s = sqrt(out) + fmin(in, 0);
                }
                s += 0.1 * sp_rng_gauss(r);
                f[(z * 8 + y) * 8 + x] = (float)(fmax(-3, fmin(3, s)) / 3);
            }
}

static const char *tiny_spec = "conv 8 3 2 1 | bn | relu | conv1 8 | bn | relu | "
                               "conv 16 3 2 1 | bn | relu | fc 32 | relu | drop 0.1 | fc K";

static double accuracy(const sp_net *net, const float *x, const int *labels, int n)
{
    sp_error err = {0};
    sp_net_scratch *s = sp_net_scratch_new(net, n, &err);
    float *p = malloc((size_t)n * 3 * sizeof *p);
    int ok = 0;
    if (s && p && sp_net_predict(net, s, x, n, p) == 0)
        for (int i = 0; i < n; i++) {
            const float *q = p + 3 * i;
            int best = q[1] > q[0] ? 1 : 0;
            if (q[2] > q[best])
                best = 2;
            ok += best == labels[i];
        }
    free(p);
    sp_net_scratch_destroy(&s);
    return (double)ok / n;
}

TEST(net_learns_sphere_box_slab)
{
    const int steps = sp_test_quick() ? 200 : 300, B = 16, n_test = 96;
    sp_net *net = make_net(tiny_spec, 1, 8, 8, 8, 3, 3);
    sp_net_train *t = net ? make_train(net, B, 3e-3f) : NULL;
    REQUIRE(t);
    sp_rng rng;
    sp_rng_seed(&rng, 21);
    float *x = malloc((size_t)n_test * 512 * sizeof *x);
    int labels[96];
    double first = 0, last = 0;
    for (int s = 0; s < steps; s++) {
        for (int i = 0; i < B; i++) {
            labels[i] = (int)sp_rng_below(&rng, 3);
            make_shape(x + 512 * i, labels[i], &rng);
        }
        float loss;
        sp_error err = {0};
        REQUIRE(sp_net_train_batch(t, x, labels, B, (uint64_t)s, &loss, NULL, &err) == 0);
        if (s < 10)
            first += loss / 10;
        if (s >= steps - 10)
            last += loss / 10;
    }
    for (int i = 0; i < n_test; i++) {
        labels[i] = i % 3;
        make_shape(x + 512 * i, labels[i], &rng);
    }
    double acc = accuracy(net, x, labels, n_test);
    printf("    loss %.3f -> %.3f, held-out accuracy %.3f after %d steps\n", first, last, acc,
           steps);
    CHECK(last < 0.5 * first);
    CHECK(acc >= 0.9);
    CHECK_INT(sp_net_train_steps(t), steps);
    free(x);
    sp_net_train_destroy(&t);
    sp_net_destroy(&net);
}

TEST(net_overfits_a_tiny_labelled_set)
{
    const int n = 24;
    sp_net *net = make_net(tiny_spec, 1, 8, 8, 8, 3, 4);
    sp_net_train *t = net ? make_train(net, n, 3e-3f) : NULL;
    REQUIRE(t);
    sp_rng rng;
    sp_rng_seed(&rng, 22);
    float *x = malloc((size_t)n * 512 * sizeof *x);
    int labels[24];
    for (int i = 0; i < n; i++) {
        labels[i] = i % 3;
        make_shape(x + 512 * i, labels[i], &rng);
    }
    int correct = 0;
    for (int s = 0; s < 150; s++)
        REQUIRE(sp_net_train_batch(t, x, labels, n, (uint64_t)s, NULL, &correct, NULL) == 0);
    CHECK_INT(correct, n);                      /* training mode, last batch */
    CHECK_NEAR(accuracy(net, x, labels, n), 1.0, 1e-9);   /* inference mode */
    free(x);
    sp_net_train_destroy(&t);
    sp_net_destroy(&net);
}

TEST(net_predict_matches_the_training_forward_pass_without_bn_and_dropout)
{
    sp_net *net = make_net("conv 3 3 2 1 | relu | conv1 4 | relu | fc K", 2, 6, 5, 7, 4, 8);
    sp_net_train *t = net ? make_train(net, 3, 1e-3f) : NULL;
    REQUIRE(t);
    sp_rng rng;
    sp_rng_seed(&rng, 3);
    float x[3 * 2 * 6 * 5 * 7], out[12];
    fill_gauss(x, sizeof x / sizeof x[0], &rng, 1.0);
    sp_net_scratch *s = sp_net_scratch_new(net, 3, NULL);
    REQUIRE(s);
    REQUIRE(sp_net_forward(net, s, x, 3, out) == 0);
    REQUIRE(sp_net_train_forward(t, x, 3, 1, NULL) == 0);
    CHECK(memcmp(out, sp_net_train_output(t), sizeof out) == 0);
    CHECK(sp_net_predict(net, s, x, 4, out) == SP_EINVAL);   /* over the scratch's batch */
    sp_net_scratch_destroy(&s);
    sp_net_train_destroy(&t);
    sp_net_destroy(&net);
}

/* --- the weights file ------------------------------------------------------------- */

/* A small trained-looking net (a few steps, so bn statistics are not the defaults). */
static sp_net *small_trained(void)
{
    sp_net *net = make_net(tiny_spec, 1, 8, 8, 8, 3, 9);
    sp_net_train *t = net ? make_train(net, 8, 3e-3f) : NULL;
    if (!t)
        return net;
    sp_rng rng;
    sp_rng_seed(&rng, 5);
    float x[8 * 512];
    int labels[8];
    for (int s = 0; s < 5; s++) {
        for (int i = 0; i < 8; i++) {
            labels[i] = i % 3;
            make_shape(x + 512 * i, labels[i], &rng);
        }
        sp_net_train_batch(t, x, labels, 8, (uint64_t)s, NULL, NULL, NULL);
    }
    sp_net_train_destroy(&t);
    return net;
}

TEST(net_file_round_trip_gives_identical_predictions)
{
    char path[256];
    tmp_path(path, sizeof path, "round.spnet");
    sp_net *net = small_trained();
    REQUIRE(net);
    REQUIRE(sp_net_set_meta(net, "{\"classes\": [\"a\", \"b\", \"c\"]}", NULL) == 0);
    sp_error err = {0};
    REQUIRE(sp_net_save(net, path, &err) == 0);
    sp_net *back = sp_net_load(path, &err);
    if (!back)
        printf("    %s\n", err.msg);
    REQUIRE(back);
    CHECK(strcmp(sp_net_get_arch(back)->spec, tiny_spec) == 0);
    CHECK(strcmp(sp_net_meta(back), sp_net_meta(net)) == 0);
    size_t n;
    const float *p_net = sp_net_params(net, &n);
    CHECK(memcmp(p_net, sp_net_params(back, NULL), n * sizeof(float)) == 0);
    sp_rng rng;
    sp_rng_seed(&rng, 6);
    float x[4 * 512], p1[12], p2[12];
    for (int i = 0; i < 4; i++)
        make_shape(x + 512 * i, i % 3, &rng);
    sp_net_scratch *s = sp_net_scratch_new(net, 4, NULL);
    REQUIRE(s);
    REQUIRE(sp_net_predict(net, s, x, 4, p1) == 0);
    REQUIRE(sp_net_predict(back, s, x, 4, p2) == 0);   /* one scratch serves both */
    CHECK(memcmp(p1, p2, sizeof p1) == 0);
    sp_net_scratch_destroy(&s);
    sp_net_destroy(&back);
    sp_net_destroy(&net);
    remove(path);
}

/* Writes bytes to path; returns 0 on success. */
static int write_bytes(const char *path, const void *p, size_t n)
{
    FILE *f = fopen(path, "wb");
    if (!f)
        return -1;
    int ok = fwrite(p, 1, n, f) == n;
    return fclose(f) == 0 && ok ? 0 : -1;
}

static void fix_crc(unsigned char *p, size_t n)
{
    uint32_t c = sp_crc32(0, p, n - 4);
    for (int i = 0; i < 4; i++)
        p[n - 4 + i] = (unsigned char)(c >> (8 * i));
}

/* Loading path fails with SP_EFORMAT (or want_code) and a message holding expect. */
static void check_refused(const char *path, int want_code, const char *expect)
{
    sp_error err = {0};
    sp_net *net = sp_net_load(path, &err);
    CHECK(net == NULL);
    CHECK_INT(err.code, want_code);
    if (!strstr(err.msg, expect))
        printf("    message \"%s\" lacks \"%s\"\n", err.msg, expect);
    CHECK(strstr(err.msg, expect) != NULL);
    CHECK(strstr(err.msg, path) != NULL);
    sp_net_destroy(&net);
}

TEST(net_file_refuses_damaged_truncated_and_foreign_files)
{
    char path[256], bad[256];
    tmp_path(path, sizeof path, "good.spnet");
    tmp_path(bad, sizeof bad, "bad.spnet");
    sp_net *net = small_trained();
    REQUIRE(net);
    REQUIRE(sp_net_save(net, path, NULL) == 0);
    size_t len;
    unsigned char *data = (unsigned char *)sp_read_file(path, 1 << 26, &len, NULL);
    REQUIRE(data);
    unsigned char *copy = malloc(len);
    REQUIRE(copy);
    size_t spec_len = strlen(tiny_spec);
    size_t first_tensor = 8 + 4 + 4 + 20 + 4 + spec_len + 4 + 0 + 4;

    /* one flipped bit in a weight */
    memcpy(copy, data, len);
    copy[len / 2] ^= 0x10;
    REQUIRE(write_bytes(bad, copy, len) == 0);
    check_refused(bad, SP_EFORMAT, "checksum mismatch");

    /* truncated anywhere: inside the header, the spec, a tensor, and by one byte */
    size_t cuts[] = {3, 14, 40, first_tensor + 30, len / 2, len - 1};
    for (size_t i = 0; i < sizeof cuts / sizeof cuts[0]; i++) {
        REQUIRE(write_bytes(bad, data, cuts[i]) == 0);
        sp_error err = {0};
        sp_net *n2 = sp_net_load(bad, &err);
        CHECK(n2 == NULL);
        CHECK_INT(err.code, SP_EFORMAT);
        CHECK(strstr(err.msg, "truncated") || strstr(err.msg, "checksum"));
        sp_net_destroy(&n2);
    }
    REQUIRE(write_bytes(bad, data, first_tensor + 30) == 0);
    check_refused(bad, SP_EFORMAT, "ends inside tensor 0 (layer 1 weight)");
    REQUIRE(write_bytes(bad, data, len - 1) == 0);   /* the last tensor is the fc bias */
    check_refused(bad, SP_EFORMAT, "ends inside tensor 18 (layer 13 bias)");

    /* not a weights file at all */
    REQUIRE(write_bytes(bad, "{\"clusters\": []}\n", 17) == 0);
    check_refused(bad, SP_EFORMAT, "not a scanparse network weights file");

    /* a later version */
    memcpy(copy, data, len);
    copy[8] = 2;
    fix_crc(copy, len);
    REQUIRE(write_bytes(bad, copy, len) == 0);
    check_refused(bad, SP_EFORMAT, "byte 8: format version 2, this build reads version 1");

    /* a tensor that does not fit the architecture (checksum made valid) */
    memcpy(copy, data, len);
    copy[first_tensor + 8] ^= 1;      /* the value count of the first tensor */
    fix_crc(copy, len);
    REQUIRE(write_bytes(bad, copy, len) == 0);
    check_refused(bad, SP_EFORMAT, "the architecture expects layer 1 (conv) weight with 216");

    /* an architecture that parses but does not fit the tensors: 2 input channels */
    memcpy(copy, data, len);
    copy[16] = 2;
    fix_crc(copy, len);
    REQUIRE(write_bytes(bad, copy, len) == 0);
    check_refused(bad, SP_EFORMAT, "tensor 0 is layer 1 weight with 216 values; the "
                  "architecture expects layer 1 (conv) weight with 432 values");

    /* an architecture that does not parse */
    memcpy(copy, data, len);
    memcpy(copy + 8 + 4 + 4 + 20 + 4, "conx", 4);
    fix_crc(copy, len);
    REQUIRE(write_bytes(bad, copy, len) == 0);
    check_refused(bad, SP_EFORMAT, "unknown layer \"conx\"");

    /* a NaN weight (checksum made valid) */
    memcpy(copy, data, len);
    const float nan = NAN;
    memcpy(copy + first_tensor + 12 + 4 * 5, &nan, 4);
    fix_crc(copy, len);
    REQUIRE(write_bytes(bad, copy, len) == 0);
    check_refused(bad, SP_EFORMAT, "value 5 is nan");

    /* trailing bytes */
    unsigned char *longer = malloc(len + 4);
    REQUIRE(longer);
    memcpy(longer, data, len - 4);
    memset(longer + len - 4, 0, 4);
    fix_crc(longer, len + 4);
    REQUIRE(write_bytes(bad, longer, len + 4) == 0);
    check_refused(bad, SP_EFORMAT, "4 bytes of trailing data");
    free(longer);

    tmp_path(bad, sizeof bad, "missing.spnet");
    check_refused(bad, SP_EIO, "No such file");

    free(copy);
    free(data);
    sp_net_destroy(&net);
    remove(path);
    tmp_path(bad, sizeof bad, "bad.spnet");
    remove(bad);
}

TEST(net_checkpoint_resumes_training_bit_for_bit)
{
    char path[256];
    tmp_path(path, sizeof path, "ckpt.spnet");
    const int B = 8;
    float x[8 * 512];
    int labels[8];
    sp_net *a = make_net(tiny_spec, 1, 8, 8, 8, 3, 12);
    sp_net *b = make_net(tiny_spec, 1, 8, 8, 8, 3, 13);   /* other weights, overwritten */
    sp_net_train *ta = a ? make_train(a, B, 2e-3f) : NULL;
    sp_net_train *tb = b ? make_train(b, B, 2e-3f) : NULL;
    REQUIRE(ta && tb);
    sp_rng rng;
    sp_rng_seed(&rng, 14);
    for (int s = 0; s < 10; s++) {
        if (s == 5) {
            sp_error err = {0};
            REQUIRE(sp_net_train_save(ta, path, &err) == 0);
            REQUIRE(sp_net_train_resume(tb, path, &err) == 0);
            CHECK_INT(sp_net_train_steps(tb), 5);
        }
        for (int i = 0; i < B; i++) {
            labels[i] = (int)sp_rng_below(&rng, 3);
            make_shape(x + 512 * i, labels[i], &rng);
        }
        REQUIRE(sp_net_train_batch(ta, x, labels, B, (uint64_t)s, NULL, NULL, NULL) == 0);
        if (s >= 5)
            REQUIRE(sp_net_train_batch(tb, x, labels, B, (uint64_t)s, NULL, NULL, NULL) == 0);
    }
    size_t n;
    const float *p_a = sp_net_params(a, &n);
    CHECK(memcmp(p_a, sp_net_params(b, NULL), n * sizeof(float)) == 0);
    /* a checkpoint loads as a weights file; a weights file is no checkpoint */
    sp_net *c = sp_net_load(path, NULL);
    CHECK(c != NULL);
    sp_net_destroy(&c);
    REQUIRE(sp_net_save(a, path, NULL) == 0);
    sp_error err = {0};
    CHECK(sp_net_train_resume(tb, path, &err) == SP_EFORMAT);
    CHECK(strstr(err.msg, "not a training checkpoint") != NULL);
    /* nor does a checkpoint of another architecture resume */
    sp_net *d = make_net("conv 4 3 2 | relu | fc K", 1, 8, 8, 8, 3, 1);
    sp_net_train *td = d ? make_train(d, B, 1e-3f) : NULL;
    REQUIRE(td);
    REQUIRE(sp_net_train_save(td, path, NULL) == 0);
    CHECK(sp_net_train_resume(tb, path, &err) == SP_EFORMAT);
    CHECK(strstr(err.msg, "architecture differs") != NULL);
    sp_net_train_destroy(&td);
    sp_net_destroy(&d);
    sp_net_train_destroy(&ta);
    sp_net_train_destroy(&tb);
    sp_net_destroy(&a);
    sp_net_destroy(&b);
    remove(path);
}

/* --- threads ---------------------------------------------------------------------- */

typedef struct {
    const sp_net *net;
    const float *x;
    int batch, rounds;
    float *probs;
    int rc;
} predict_job;

static void *predict_thread(void *arg)
{
    predict_job *j = arg;
    sp_net_scratch *s = sp_net_scratch_new(j->net, j->batch, NULL);
    j->rc = s ? 0 : -1;
    for (int r = 0; r < j->rounds && j->rc == 0; r++)
        j->rc = sp_net_predict(j->net, s, j->x, j->batch, j->probs);
    sp_net_scratch_destroy(&s);
    return NULL;
}

TEST(net_two_threads_predict_as_one)
{
    const int B = 3, side = 16, k = 5;
    sp_net *net = make_net("conv 8 4 2 1 | bn | relu | conv1 8 | bn | relu | conv 16 3 2 | "
                           "bn | relu | fc 32 | bn | relu | drop 0.2 | fc K",
                           2, side, side, side, k, 15);
    sp_net_train *t = net ? make_train(net, B, 1e-2f) : NULL;
    REQUIRE(t);
    size_t n_in = (size_t)sp_net_n_inputs(net) * B;
    float *x[2], *solo[2], *duo[2];
    sp_rng rng;
    sp_rng_seed(&rng, 16);
    for (int i = 0; i < 2; i++) {
        x[i] = malloc(n_in * sizeof(float));
        solo[i] = malloc((size_t)B * k * sizeof(float));
        duo[i] = malloc((size_t)B * k * sizeof(float));
        REQUIRE(x[i] && solo[i] && duo[i]);
        fill_gauss(x[i], n_in, &rng, 1.0);
    }
    /* a few steps, so that weights and bn statistics are not the initial ones */
    int labels[3] = {0, 3, 4};
    for (int s = 0; s < 3; s++)
        REQUIRE(sp_net_train_batch(t, x[s % 2], labels, B, (uint64_t)s, NULL, NULL, NULL) == 0);
    sp_net_train_destroy(&t);
    predict_job jobs[2];
    for (int i = 0; i < 2; i++) {
        jobs[i] = (predict_job){net, x[i], B, 1, solo[i], 0};
        predict_thread(&jobs[i]);
        CHECK_INT(jobs[i].rc, 0);
    }
    int rounds = sp_test_quick() ? 5 : 40;
    pthread_t th[2];
    for (int i = 0; i < 2; i++) {
        jobs[i] = (predict_job){net, x[i], B, rounds, duo[i], 0};
        REQUIRE(pthread_create(&th[i], NULL, predict_thread, &jobs[i]) == 0);
    }
    for (int i = 0; i < 2; i++) {
        pthread_join(th[i], NULL);
        CHECK_INT(jobs[i].rc, 0);
        CHECK(memcmp(solo[i], duo[i], (size_t)B * k * sizeof(float)) == 0);
        free(x[i]);
        free(solo[i]);
        free(duo[i]);
    }
    sp_net_destroy(&net);
}

/* Three training steps of a net whose first convolution runs in vol2col chunks; returns the
 * parameters (malloc'd) and the loss of the last step. */
static float *train_three_steps(int blas_threads, size_t *n, float *loss)
{
    openblas_set_num_threads(blas_threads);
    sp_net_arch a;
    sp_net_arch_default(&a, 2, 7);
    a.in_size[0] = a.in_size[1] = a.in_size[2] = sp_test_quick() ? 24 : 32;
    snprintf(a.spec, sizeof a.spec, "%s",
             "conv 16 6 2 | bn | relu | conv1 16 | bn | relu | conv 32 5 2 | bn | relu | "
             "fc 64 | bn | relu | drop 0.2 | fc K");
    sp_net *net = sp_net_new(&a, 17, NULL);
    sp_net_train *t = net ? make_train(net, 8, 1e-3f) : NULL;
    size_t n_in = net ? (size_t)sp_net_n_inputs(net) * 8 : 0;
    float *x = malloc(n_in * sizeof *x), *params = NULL;
    if (t && x) {
        sp_rng rng;
        sp_rng_seed(&rng, 18);
        int labels[8], rc = 0;
        for (int s = 0; s < 3 && rc == 0; s++) {
            fill_gauss(x, n_in, &rng, 1.0);
            for (int i = 0; i < 8; i++)
                labels[i] = (int)sp_rng_below(&rng, 7);
            rc = sp_net_train_batch(t, x, labels, 8, (uint64_t)s, loss, NULL, NULL);
        }
        const float *p = sp_net_params(net, n);
        params = rc ? NULL : malloc(*n * sizeof(float));
        if (params)
            memcpy(params, p, *n * sizeof(float));
    }
    free(x);
    sp_net_train_destroy(&t);
    sp_net_destroy(&net);
    return params;
}

TEST(net_training_repeats_bit_for_bit_at_one_blas_thread_count)
{
    /* OpenBLAS gives the same bits for the same thread count, but its kernels sum in
     * another order with another count: 1 and 2 threads agree to rounding only */
    int saved = openblas_get_num_threads();
    size_t n = 0;
    float l1, l2a, l2b;
    float *p1 = train_three_steps(1, &n, &l1);
    float *p2a = train_three_steps(2, &n, &l2a);
    float *p2b = train_three_steps(2, &n, &l2b);
    openblas_set_num_threads(saved);
    REQUIRE(p1 && p2a && p2b);
    CHECK(memcmp(p2a, p2b, n * sizeof(float)) == 0);
    CHECK(l2a == l2b);
    CHECK_NEAR(l1, l2a, 1e-5 * l2a);
    double worst = 0;
    for (size_t i = 0; i < n; i++)
        worst = fmax(worst, fabs(p1[i] - p2a[i]));
    printf("    loss %.7f (1 thread) %.7f (2 threads), parameters apart by up to %.3g\n", l1,
           l2a, worst);
    /* Adam moves a value by at most lr (1 - beta1) / sqrt(1 - beta2) = 3.2 lr a step */
    CHECK(worst <= 2 * 3 * 3.2e-3);
    free(p1);
    free(p2a);
    free(p2b);
}

/* A convolution whose vol2col matrix exceeds the chunk budget (3.5M floats a sample) gives
 * for a batch what it gives sample by sample: outputs, input and weight gradients. */
TEST(net_batch_in_vol2col_chunks_matches_samples_one_by_one)
{
    const int B = 3, side = sp_test_quick() ? 36 : 40;
    sp_net *net = make_net("conv 4 3 1 1 | relu | conv 4 4 4 | relu | fc K", 2, side, side,
                           side, 3, 19);
    sp_net_train *t = net ? make_train(net, B, 1e-3f) : NULL;
    REQUIRE(t);
    size_t n_par, per = (size_t)sp_net_n_inputs(net);
    sp_net_params(net, &n_par);
    float *x = malloc(B * per * sizeof *x), *dx = malloc(B * per * sizeof *dx);
    float *dx1 = malloc(per * sizeof *dx1), *g = malloc(n_par * sizeof *g);
    float *gsum = calloc(n_par, sizeof *gsum), out[9], dout[9];
    REQUIRE(x && dx && dx1 && g && gsum);
    sp_rng rng;
    sp_rng_seed(&rng, 20);
    fill_gauss(x, B * per, &rng, 1.0);
    int labels[3] = {0, 2, 1};
    REQUIRE(sp_net_train_forward(t, x, B, 1, NULL) == 0);
    memcpy(out, sp_net_train_output(t), sizeof out);
    sp_net_softmax_ce(out, labels, B, 3, NULL, dout);
    sp_net_train_zero_grad(t);
    REQUIRE(sp_net_train_backward(t, dout, dx, NULL) == 0);
    memcpy(g, sp_net_train_grads(t, NULL), n_par * sizeof *g);
    double worst_out = 0, worst_dx = 0, worst_g = 0, gmax = 0, dxmax = 0;
    for (int n = 0; n < B; n++) {
        REQUIRE(sp_net_train_forward(t, x + n * per, 1, 1, NULL) == 0);
        float d1[3];
        for (int j = 0; j < 3; j++)
            worst_out = fmax(worst_out, fabs(sp_net_train_output(t)[j] - out[3 * n + j]));
        sp_net_softmax_ce(sp_net_train_output(t), &labels[n], 1, 3, NULL, d1);
        for (int j = 0; j < 3; j++)
            d1[j] /= B;                       /* the batch loss is the mean over samples */
        sp_net_train_zero_grad(t);
        REQUIRE(sp_net_train_backward(t, d1, dx1, NULL) == 0);
        const float *g1 = sp_net_train_grads(t, NULL);
        for (size_t i = 0; i < n_par; i++)
            gsum[i] += g1[i];
        for (size_t i = 0; i < per; i++) {
            worst_dx = fmax(worst_dx, fabs(dx1[i] - dx[n * per + i]));
            dxmax = fmax(dxmax, fabs(dx1[i]));
        }
    }
    for (size_t i = 0; i < n_par; i++) {
        worst_g = fmax(worst_g, fabs(gsum[i] - g[i]));
        gmax = fmax(gmax, fabs(g[i]));
    }
    CHECK(worst_out <= 1e-4);
    CHECK(worst_dx <= 1e-4 * dxmax);
    CHECK(worst_g <= 1e-4 * gmax);
    free(x);
    free(dx);
    free(dx1);
    free(g);
    free(gsum);
    sp_net_train_destroy(&t);
    sp_net_destroy(&net);
}
