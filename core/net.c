/* net.c - layers, forward and backward passes, Adam and the weights file of the cluster
 * classifier (net.h says what it promises; models/README.md documents the file).
 *
 * Layout. Activations are [C][batch][voxels] inside (channel first): a convolution over
 * the whole batch is then W [out][in * k^3] times the vol2col matrix [in * k^3][batch *
 * voxels], whose product is already the output tensor; a 1x1x1 convolution is W times the
 * input itself. The public NCDHW layout is converted at the two ends only, which for one
 * input channel is a plain copy.
 *
 * Memory. vol2col matrices are large (a 6^3 kernel over 14^3 outputs is 593k values per
 * sample), so a convolution processes the batch in chunks of samples whose matrix fits
 * COL_BUDGET floats, and the backward pass rebuilds the matrix instead of keeping it (the
 * default net's first two convolutions would keep 140 MB at batch 32).
 *
 * Speed. The products run in OpenBLAS; everything else is written so that gcc vectorises
 * it at -O2 (omp simd loops over contiguous memory). A strided convolution first splits its
 * input by phase along W (phases()), so that vol2col copies contiguous runs instead of
 * gathering every s-th value. On the development machine training the default net spends
 * about half its time in sgemm and a fifth in vol2col. */
#include "net.h"

#include <cblas.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "clusterdb.h"   /* sp_crc32 */
#include "fileio.h"
#include "rng.h"
#include "lebuf.h"

#define COL_BUDGET ((size_t)1 << 22)   /* floats of one vol2col chunk (16 MiB) */
#define BN_EPS 1e-5
#define BN_MOMENTUM 0.1
#define NET_FILE_MAX ((size_t)1 << 32)
#define NET_MAGIC "SPNET\r\n\032"      /* 8 bytes: catches text-mode mangling */
#define NET_VERSION 1u
#define NET_FLAG_OPTIMISER 1u
#define MAX_TENSORS (4 * SP_NET_MAX_LAYERS)

enum { L_CONV, L_CONV1, L_FC, L_BN, L_RELU, L_DROP };
static const char *const kind_names[] = {"conv", "conv1", "fc", "bn", "relu", "drop"};

/* Tensor kinds as the weights file numbers them. */
enum { T_WEIGHT = 1, T_BIAS = 2, T_BN_SCALE = 3, T_BN_SHIFT = 4, T_BN_MEAN = 5, T_BN_VAR = 6 };
static const char *const tensor_names[] = {"", "weight", "bias", "bn scale", "bn shift",
                                           "bn running mean", "bn running variance"};

typedef struct {
    int kind;
    int in_c, in_d, in_h, in_w;
    int out_c, out_d, out_h, out_w;
    int k, s, p;              /* conv; conv1 has 1, 1, 0 */
    float drop;
    int has_bias;
    size_t in_p, out_p;       /* voxels of one channel of one sample */
    size_t rows;              /* conv: in_c * k^3 (vol2col rows); conv1: in_c; fc: in_c * in_p */
    size_t w_off, n_w;        /* weight (conv, conv1, fc) or bn scale, in params */
    size_t b_off, n_b;        /* bias or bn shift, in params; n_b = 0: none */
    size_t st_off;            /* bn: running mean at stats + st_off, variance after it */
} layer;

struct sp_net {
    sp_net_arch arch;
    int n_layers;
    layer layers[SP_NET_MAX_LAYERS];
    size_t n_params, n_stats;
    float *params;            /* trainable, tensor after tensor */
    float *stats;             /* bn running means and variances */
    size_t max_act;           /* largest activation of one sample, input included */
    char *meta;               /* never NULL once built */
};

/* A parameter tensor in file order. */
typedef struct {
    int layer, kind, trainable, decay;
    size_t off, n;            /* into params when trainable, else into stats */
} tensor;

static int list_tensors(const sp_net *net, tensor *t)
{
    int n = 0;
    for (int i = 0; i < net->n_layers; i++) {
        const layer *L = &net->layers[i];
        if (L->kind == L_CONV || L->kind == L_CONV1 || L->kind == L_FC) {
            t[n++] = (tensor){i, T_WEIGHT, 1, 1, L->w_off, L->n_w};
            if (L->has_bias)
                t[n++] = (tensor){i, T_BIAS, 1, 0, L->b_off, L->n_b};
        } else if (L->kind == L_BN) {
            t[n++] = (tensor){i, T_BN_SCALE, 1, 0, L->w_off, L->n_w};
            t[n++] = (tensor){i, T_BN_SHIFT, 1, 0, L->b_off, L->n_b};
            t[n++] = (tensor){i, T_BN_MEAN, 0, 0, L->st_off, (size_t)L->out_c};
            t[n++] = (tensor){i, T_BN_VAR, 0, 0, L->st_off + (size_t)L->out_c, (size_t)L->out_c};
        }
    }
    return n;
}

/* --- the spec ------------------------------------------------------------------------- */

static int spec_fail(sp_error *err, int index, const char *text, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

static int spec_fail(sp_error *err, int index, const char *text, const char *fmt, ...)
{
    char why[160];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(why, sizeof why, fmt, ap);
    va_end(ap);
    return sp_fail(err, SP_EINVAL, "spec layer %d (\"%.60s\"): %s", index + 1, text, why);
}

/* A count: a decimal integer in 1..max, or K for n_classes. */
static int parse_count(const char *word, int n_classes, long max, long *v)
{
    if (strcmp(word, "K") == 0) {
        if (n_classes < 1)
            return -1;
        *v = n_classes;
        return 0;
    }
    char *end;
    errno = 0;
    long x = strtol(word, &end, 10);
    if (errno || end == word || *end || x < 1 || x > max)
        return -1;
    *v = x;
    return 0;
}

static int parse_int(const char *word, long lo, long hi, long *v)
{
    char *end;
    errno = 0;
    long x = strtol(word, &end, 10);
    if (errno || end == word || *end || x < lo || x > hi)
        return -1;
    *v = x;
    return 0;
}

/* Parses arch->spec into net->layers, following shapes from the input, and lays out the
 * parameter and statistics arrays (offsets and sizes only). */
static int parse_arch(const sp_net_arch *a, sp_net *net, sp_error *err)
{
    if (a->in_channels < 1 || a->in_channels > SP_NET_MAX_CHANNELS)
        return sp_fail(err, SP_EINVAL, "in_channels %d, expected 1..%d", a->in_channels,
                       SP_NET_MAX_CHANNELS);
    for (int i = 0; i < 3; i++)
        if (a->in_size[i] < 1 || a->in_size[i] > SP_NET_MAX_SIDE)
            return sp_fail(err, SP_EINVAL, "in_size[%d] %d, expected 1..%d", i, a->in_size[i],
                           SP_NET_MAX_SIDE);
    if (a->n_classes < 0)
        return sp_fail(err, SP_EINVAL, "n_classes %d is negative", a->n_classes);
    if (!memchr(a->spec, '\0', sizeof a->spec))
        return sp_fail(err, SP_ELIMIT, "spec longer than %d bytes", SP_NET_SPEC_MAX - 1);

    char buf[SP_NET_SPEC_MAX];
    memcpy(buf, a->spec, sizeof buf);
    int c = a->in_channels, d = a->in_size[0], h = a->in_size[1], w = a->in_size[2];
    size_t n_params = 0, n_stats = 0;
    size_t max_act = (size_t)c * d * h * w;
    int n = 0;
    char *seg = buf;
    for (;;) {
        char *bar = strchr(seg, '|');
        if (bar)
            *bar = '\0';
        char text[SP_NET_SPEC_MAX];
        snprintf(text, sizeof text, "%s", seg);
        char *words[8];
        int nw = 0;
        for (char *tok = strtok(seg, " \t\r\n"); tok; tok = strtok(NULL, " \t\r\n")) {
            if (nw == 8)
                return spec_fail(err, n, text, "too many words");
            words[nw++] = tok;
        }
        if (nw == 0)
            return spec_fail(err, n, text, "empty layer");
        if (n == SP_NET_MAX_LAYERS)
            return spec_fail(err, n, text, "more than %d layers", SP_NET_MAX_LAYERS);
        layer *L = &net->layers[n];
        memset(L, 0, sizeof *L);
        L->in_c = c, L->in_d = d, L->in_h = h, L->in_w = w;
        L->k = 1, L->s = 1, L->p = 0;
        long v[4] = {0, 0, 0, 0};
        const char *kw = words[0];
        if (strcmp(kw, "conv") == 0) {
            if (nw != 4 && nw != 5)
                return spec_fail(err, n, text, "expected conv C k s [p]");
            if (parse_count(words[1], a->n_classes, SP_NET_MAX_CHANNELS, &v[0]) ||
                parse_int(words[2], 1, 32, &v[1]) || parse_int(words[3], 1, 32, &v[2]) ||
                (nw == 5 && parse_int(words[4], 0, 31, &v[3])))
                return spec_fail(err, n, text, "C in 1..%d (or K with n_classes > 0), k and s "
                                 "in 1..32, p in 0..31", SP_NET_MAX_CHANNELS);
            L->kind = L_CONV;
            L->out_c = (int)v[0], L->k = (int)v[1], L->s = (int)v[2], L->p = (int)v[3];
            if (L->p >= L->k)
                return spec_fail(err, n, text, "padding %d must be below the kernel size %d",
                                 L->p, L->k);
            int side[3] = {d, h, w}, out[3];
            for (int i = 0; i < 3; i++) {
                if (side[i] + 2 * L->p < L->k)
                    return spec_fail(err, n, text, "kernel %d is larger than the padded input "
                                     "(%d x %d x %d, padding %d)", L->k, d, h, w, L->p);
                out[i] = (side[i] + 2 * L->p - L->k) / L->s + 1;
            }
            L->out_d = out[0], L->out_h = out[1], L->out_w = out[2];
            L->rows = (size_t)c * L->k * L->k * L->k;
        } else if (strcmp(kw, "conv1") == 0 || strcmp(kw, "fc") == 0) {
            int fc = kw[0] == 'f';
            if (nw != 2 || parse_count(words[1], a->n_classes, SP_NET_MAX_CHANNELS, &v[0]))
                return spec_fail(err, n, text, "expected %s %s with a count in 1..%d (or K "
                                 "with n_classes > 0)", kw, fc ? "N" : "C", SP_NET_MAX_CHANNELS);
            L->kind = fc ? L_FC : L_CONV1;
            L->out_c = (int)v[0];
            if (fc) {
                L->out_d = L->out_h = L->out_w = 1;
                L->rows = (size_t)c * d * h * w;
            } else {
                L->out_d = d, L->out_h = h, L->out_w = w;
                L->rows = (size_t)c;
            }
        } else if (strcmp(kw, "bn") == 0 || strcmp(kw, "relu") == 0) {
            if (nw != 1)
                return spec_fail(err, n, text, "%s takes no arguments", kw);
            L->kind = kw[0] == 'b' ? L_BN : L_RELU;
            L->out_c = c, L->out_d = d, L->out_h = h, L->out_w = w;
        } else if (strcmp(kw, "drop") == 0) {
            char *end;
            double q = nw == 2 ? strtod(words[1], &end) : -1;
            if (nw != 2 || *end || !(q >= 0 && q < 1))
                return spec_fail(err, n, text, "expected drop q with 0 <= q < 1");
            L->kind = L_DROP;
            L->drop = (float)q;
            L->out_c = c, L->out_d = d, L->out_h = h, L->out_w = w;
        } else {
            return spec_fail(err, n, text, "unknown layer \"%.20s\" (conv, conv1, fc, bn, "
                             "relu, drop)", kw);
        }
        L->in_p = (size_t)d * h * w;
        L->out_p = (size_t)L->out_d * L->out_h * L->out_w;
        c = L->out_c, d = L->out_d, h = L->out_h, w = L->out_w;
        size_t act = (size_t)c * L->out_p;
        if (act > (size_t)INT_MAX || L->rows > (size_t)INT_MAX)
            return spec_fail(err, n, text, "%zu values per sample, limit %d",
                             act > L->rows ? act : L->rows, INT_MAX);
        if (act > max_act)
            max_act = act;
        n++;
        if (!bar)
            break;
        seg = bar + 1;
    }

    /* Biases, then the offsets of every tensor. */
    for (int i = 0; i < n; i++) {
        layer *L = &net->layers[i];
        int next_bn = i + 1 < n && net->layers[i + 1].kind == L_BN;
        if (L->kind == L_CONV || L->kind == L_CONV1 || L->kind == L_FC) {
            L->has_bias = !next_bn;
            L->n_w = (size_t)L->out_c * L->rows;
            L->n_b = L->has_bias ? (size_t)L->out_c : 0;
        } else if (L->kind == L_BN) {
            L->has_bias = 1;
            L->n_w = L->n_b = (size_t)L->out_c;
            L->st_off = n_stats;
            n_stats += 2 * (size_t)L->out_c;
        }
        if (L->n_w > SP_NET_MAX_PARAMS || n_params + L->n_w + L->n_b > SP_NET_MAX_PARAMS)
            return sp_fail(err, SP_ELIMIT, "spec layer %d: more than %ld parameters", i + 1,
                           SP_NET_MAX_PARAMS);
        L->w_off = n_params;
        n_params += L->n_w;
        L->b_off = n_params;
        n_params += L->n_b;
    }
    net->n_layers = n;
    net->n_params = n_params;
    net->n_stats = n_stats;
    net->max_act = max_act;
    net->arch = *a;
    return 0;
}

/* A net with its arrays allocated; parameters all zero, running variances 1. */
static sp_net *net_build(const sp_net_arch *arch, sp_error *err)
{
    sp_net *net = calloc(1, sizeof *net);
    if (!net) {
        sp_fail(err, SP_ENOMEM, "no memory for a network");
        return NULL;
    }
    if (parse_arch(arch, net, err)) {
        free(net);
        return NULL;
    }
    size_t n_params = net->n_params;
    net->params = calloc(n_params ? n_params : 1, sizeof(float));
    net->stats = calloc(net->n_stats ? net->n_stats : 1, sizeof(float));
    net->meta = calloc(1, 1);
    if (!net->params || !net->stats || !net->meta) {
        sp_net_destroy(&net);
        sp_fail(err, SP_ENOMEM, "no memory for %zu parameters", n_params);
        return NULL;
    }
    return net;
}

void sp_net_arch_default(sp_net_arch *a, int in_channels, int n_classes)
{
    memset(a, 0, sizeof *a);
    a->in_channels = in_channels;
    a->in_size[0] = a->in_size[1] = a->in_size[2] = 32;
    a->n_classes = n_classes;
    snprintf(a->spec, sizeof a->spec, "%s", SP_NET_DEFAULT_SPEC);
}

sp_net *sp_net_new(const sp_net_arch *arch, uint64_t seed, sp_error *err)
{
    sp_net *net = net_build(arch, err);
    if (!net)
        return NULL;
    sp_rng rng;
    sp_rng_seed(&rng, seed);
    for (int i = 0; i < net->n_layers; i++) {
        const layer *L = &net->layers[i];
        if (L->kind == L_CONV || L->kind == L_CONV1 || L->kind == L_FC) {
            double sd = sqrt(2.0 / (double)L->rows);   /* He: fan_in = rows */
            for (size_t j = 0; j < L->n_w; j++)
                net->params[L->w_off + j] = (float)(sd * sp_rng_gauss(&rng));
        } else if (L->kind == L_BN) {
            for (int j = 0; j < L->out_c; j++) {
                net->params[L->w_off + j] = 1.0f;
                net->stats[L->st_off + L->out_c + j] = 1.0f;
            }
        }
    }
    return net;
}

void sp_net_destroy(sp_net **net)
{
    if (!net || !*net)
        return;
    free((*net)->params);
    free((*net)->stats);
    free((*net)->meta);
    free(*net);
    *net = NULL;
}

const sp_net_arch *sp_net_get_arch(const sp_net *net) { return &net->arch; }

int sp_net_n_inputs(const sp_net *net)
{
    const sp_net_arch *a = &net->arch;
    return a->in_channels * a->in_size[0] * a->in_size[1] * a->in_size[2];
}

int sp_net_n_outputs(const sp_net *net)
{
    const layer *L = &net->layers[net->n_layers - 1];
    return (int)((size_t)L->out_c * L->out_p);
}

size_t sp_net_n_params(const sp_net *net) { return net->n_params; }
int sp_net_n_layers(const sp_net *net) { return net->n_layers; }

int sp_net_layer(const sp_net *net, int i, sp_net_layer_info *info)
{
    if (i < 0 || i >= net->n_layers)
        return SP_EINVAL;
    const layer *L = &net->layers[i];
    memset(info, 0, sizeof *info);
    info->kind = kind_names[L->kind];
    info->in_c = L->in_c, info->in_d = L->in_d, info->in_h = L->in_h, info->in_w = L->in_w;
    info->out_c = L->out_c, info->out_d = L->out_d, info->out_h = L->out_h;
    info->out_w = L->out_w;
    info->k = L->k, info->stride = L->s, info->pad = L->p;
    info->drop = L->drop;
    info->has_bias = L->kind != L_RELU && L->kind != L_DROP && L->has_bias;
    info->n_params = L->n_w + L->n_b;
    if (L->kind == L_CONV || L->kind == L_CONV1 || L->kind == L_FC)
        info->macs = (double)L->out_c * (double)L->out_p * (double)L->rows;
    return 0;
}

float *sp_net_params(sp_net *net, size_t *n)
{
    if (n)
        *n = net->n_params;
    return net->params;
}

const char *sp_net_meta(const sp_net *net) { return net->meta; }

int sp_net_set_meta(sp_net *net, const char *text, sp_error *err)
{
    size_t n = strlen(text);
    if (n > SP_NET_META_MAX)
        return sp_fail(err, SP_ELIMIT, "metadata of %zu bytes, limit %d", n, SP_NET_META_MAX);
    char *copy = malloc(n + 1);
    if (!copy)
        return sp_fail(err, SP_ENOMEM, "no memory for %zu bytes of metadata", n);
    memcpy(copy, text, n + 1);
    free(net->meta);
    net->meta = copy;
    return 0;
}

/* --- layer kernels (internal layout [C][batch][voxels]) ------------------------------- */

/* Samples per vol2col chunk of a conv layer at batch b. */
static int conv_chunk(const layer *L, int b)
{
    size_t per = L->rows * L->out_p;
    size_t nb = per ? COL_BUDGET / per : (size_t)b;
    if (nb < 1)
        nb = 1;
    return nb < (size_t)b ? (int)nb : b;
}

/* Floats of the column / transpose buffer the net needs at batch b. */
static size_t col_need(const sp_net *net, int b)
{
    size_t need = 1;
    for (int i = 0; i < net->n_layers; i++) {
        const layer *L = &net->layers[i];
        size_t n = 0;
        if (L->kind == L_CONV)
            n = L->rows * L->out_p * (size_t)conv_chunk(L, b);
        else if (L->kind == L_FC && L->in_p > 1)
            n = L->rows * (size_t)b;
        if (n > need)
            need = n;
    }
    return need;
}

/* Strided convolutions read their input split by phase along W: a row of W values becomes
 * s rows of wp = ceil(W / s), phase r holding columns r, r + s, r + 2s, ... Every run of
 * output columns then reads a contiguous run of input, which vectorises, where it would
 * otherwise gather every s-th value. */
static int phase_width(const layer *L) { return (L->in_w + L->s - 1) / L->s; }

static size_t phase_need(const sp_net *net, int b)
{
    size_t need = 1;
    for (int i = 0; i < net->n_layers; i++) {
        const layer *L = &net->layers[i];
        if (L->kind == L_CONV && L->s > 1) {
            size_t n = (size_t)L->in_c * b * L->in_d * L->in_h * L->s * phase_width(L);
            if (n > need)
                need = n;
        }
    }
    return need;
}

/* x [in_c][B][D][H][W] -> xp [in_c][B][D][H][s][wp] (from = 0), or back (from = 1). */
static void phases(const layer *L, float *x, float *xp, int B, int from)
{
    const int s = L->s, wi = L->in_w, wp = phase_width(L);
    size_t rows = (size_t)L->in_c * B * L->in_d * L->in_h;
    for (size_t r = 0; r < rows; r++) {
        float *xr = x + r * wi, *pr = xp + r * (size_t)s * wp;
        for (int ph = 0; ph < s; ph++)
            for (int j = 0; j < wp; j++) {
                int w = j * s + ph;
                if (from) {
                    if (w < wi)
                        xr[w] = pr[ph * wp + j];
                } else {
                    pr[ph * wp + j] = w < wi ? xr[w] : 0;
                }
            }
    }
}

/* The output positions o whose input position o * s - p + kk lies in 0..n-1: [*lo, *hi). */
static void valid_range(int kk, int s, int p, int n, int out, int *lo, int *hi)
{
    int a = 0, b;
    if (kk - p < 0)
        a = (p - kk + s - 1) / s;
    int last = n - 1 - kk + p;         /* o * s <= last */
    b = last < 0 ? 0 : last / s + 1;
    if (b > out)
        b = out;
    if (a > b)
        a = b;
    *lo = a, *hi = b;
}

/* col [rows][m * out_p] from samples n0..n0+m-1 of x (the layer input, split by phase when
 * s > 1); with add != 0 the reverse, col2vol: every column entry is added back to the
 * input position it came from. */
static void vol2col(const layer *L, float *x, int B, int n0, int m, float *col, int add)
{
    const int k = L->k, s = L->s, p = L->p;
    const int dout = L->out_d, hout = L->out_h, wout = L->out_w;
    const int wp = s > 1 ? phase_width(L) : L->in_w;
    const size_t rowlen = (size_t)s * wp, plane = L->in_h * rowlen, chan = L->in_d * plane;
    const size_t block = (size_t)hout * wout;
    float *row = col;
    for (int c = 0; c < L->in_c; c++)
        for (int kd = 0; kd < k; kd++)
            for (int kh = 0; kh < k; kh++)
                for (int kw = 0; kw < k; kw++) {
                    int dlo, dhi, hlo, hhi, wlo, whi;
                    valid_range(kd, s, p, L->in_d, dout, &dlo, &dhi);
                    valid_range(kh, s, p, L->in_h, hout, &hlo, &hhi);
                    valid_range(kw, s, p, L->in_w, wout, &wlo, &whi);
                    /* input column ow * s + q is phase qr, index ow + qd */
                    int q = kw - p, qr = ((q % s) + s) % s, qd = (q - qr) / s;
                    ptrdiff_t off = (ptrdiff_t)qr * wp + qd;
                    for (int n = 0; n < m; n++) {
                        float *xs = x + ((size_t)c * B + (size_t)(n0 + n)) * chan;
                        for (int od = 0; od < dout; od++) {
                            if (od < dlo || od >= dhi) {
                                if (!add)
                                    memset(row, 0, block * sizeof *row);
                                row += block;
                                continue;
                            }
                            int id = od * s - p + kd;
                            for (int oh = 0; oh < hout; oh++, row += wout) {
                                if (oh < hlo || oh >= hhi) {
                                    if (!add)
                                        memset(row, 0, (size_t)wout * sizeof *row);
                                    continue;
                                }
                                int ih = oh * s - p + kh;
                                ptrdiff_t base = (ptrdiff_t)(id * plane + ih * rowlen) + off;
                                float *restrict src = xs + base + wlo;   /* input of ow = wlo */
                                float *restrict dst = row + wlo;
                                int len = whi - wlo;
                                if (add) {
#pragma omp simd
                                    for (int j = 0; j < len; j++)
                                        src[j] += dst[j];
                                } else {
                                    for (int ow = 0; ow < wlo; ow++)
                                        row[ow] = 0;
#pragma omp simd
                                    for (int j = 0; j < len; j++)
                                        dst[j] = src[j];
                                    for (int ow = whi; ow < wout; ow++)
                                        row[ow] = 0;
                                }
                            }
                        }
                    }
                }
}

static void add_bias(const layer *L, const float *bias, float *y, int B)
{
    size_t m = (size_t)B * L->out_p;
    for (int c = 0; c < L->out_c; c++) {
        float bc = bias[c], *restrict yc = y + (size_t)c * m;
#pragma omp simd
        for (size_t i = 0; i < m; i++)
            yc[i] += bc;
    }
}

static void bias_grad(const layer *L, const float *dy, float *db, int B)
{
    size_t m = (size_t)B * L->out_p;
    for (int c = 0; c < L->out_c; c++) {
        const float *restrict d = dy + (size_t)c * m;
        double s = 0;
#pragma omp simd reduction(+ : s)
        for (size_t i = 0; i < m; i++)
            s += d[i];
        db[c] += (float)s;
    }
}

/* ph: a phase buffer (phase_need floats), used when s > 1. */
static void conv_forward(const layer *L, const float *W, const float *bias, const float *x,
                         float *y, int B, float *col, float *ph)
{
    const int nb = conv_chunk(L, B);
    const int ldy = (int)((size_t)B * L->out_p);
    float *src = (float *)x;       /* vol2col only reads it when add == 0 */
    if (L->s > 1) {
        phases(L, src, ph, B, 0);
        src = ph;
    }
    for (int n0 = 0; n0 < B; n0 += nb) {
        int m = B - n0 < nb ? B - n0 : nb;
        int cols = (int)((size_t)m * L->out_p);
        vol2col(L, src, B, n0, m, col, 0);
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, L->out_c, cols, (int)L->rows,
                    1.0f, W, (int)L->rows, col, cols, 0.0f, y + (size_t)n0 * L->out_p, ldy);
    }
    if (L->has_bias)
        add_bias(L, bias, y, B);
}

/* ph, dph: phase buffers for the input and its gradient, used when s > 1. */
static void conv_backward(const layer *L, const float *W, const float *x, const float *dy,
                          float *dW, float *db, float *dx, int B, float *col, float *ph,
                          float *dph)
{
    const int nb = conv_chunk(L, B);
    const int ldy = (int)((size_t)B * L->out_p);
    float *src = (float *)x, *dacc = dx;
    if (L->has_bias)
        bias_grad(L, dy, db, B);
    if (L->s > 1) {
        phases(L, src, ph, B, 0);
        src = ph;
        dacc = dx ? dph : NULL;
    }
    if (dacc) {
        size_t n = L->s > 1 ? (size_t)L->in_c * B * L->in_d * L->in_h * L->s * phase_width(L)
                            : (size_t)L->in_c * B * L->in_p;
        memset(dacc, 0, n * sizeof *dacc);
    }
    for (int n0 = 0; n0 < B; n0 += nb) {
        int m = B - n0 < nb ? B - n0 : nb;
        int cols = (int)((size_t)m * L->out_p);
        const float *dyc = dy + (size_t)n0 * L->out_p;
        vol2col(L, src, B, n0, m, col, 0);
        cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, L->out_c, (int)L->rows, cols,
                    1.0f, dyc, ldy, col, cols, 1.0f, dW, (int)L->rows);
        if (dacc) {
            cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, (int)L->rows, cols, L->out_c,
                        1.0f, W, (int)L->rows, dyc, ldy, 0.0f, col, cols);
            vol2col(L, dacc, B, n0, m, col, 1);
        }
    }
    if (dx && L->s > 1)
        phases(L, dx, dph, B, 1);
}

static void conv1_forward(const layer *L, const float *W, const float *bias, const float *x,
                          float *y, int B)
{
    int n = (int)((size_t)B * L->out_p);
    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, L->out_c, n, L->in_c, 1.0f, W,
                L->in_c, x, n, 0.0f, y, n);
    if (L->has_bias)
        add_bias(L, bias, y, B);
}

static void conv1_backward(const layer *L, const float *W, const float *x, const float *dy,
                           float *dW, float *db, float *dx, int B)
{
    int n = (int)((size_t)B * L->out_p);
    if (L->has_bias)
        bias_grad(L, dy, db, B);
    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, L->out_c, L->in_c, n, 1.0f, dy, n, x,
                n, 1.0f, dW, L->in_c);
    if (dx)
        cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, L->in_c, n, L->out_c, 1.0f, W,
                    L->in_c, dy, n, 0.0f, dx, n);
}

/* x [in_c][B][in_p] as the fc input matrix [in_c * in_p][B] (sample n's values in column n,
 * in C,D,H,W order); scatter = 1 does the reverse. */
static void fc_transpose(const layer *L, float *x, float *xf, int B, int scatter)
{
    size_t P = L->in_p;
    for (int c = 0; c < L->in_c; c++)
        for (int n = 0; n < B; n++) {
            float *xs = x + ((size_t)c * B + n) * P;
            float *xt = xf + (size_t)c * P * B + n;
            if (scatter)
                for (size_t p = 0; p < P; p++)
                    xs[p] = xt[p * B];
            else
                for (size_t p = 0; p < P; p++)
                    xt[p * B] = xs[p];
        }
}

static void fc_forward(const layer *L, const float *W, const float *bias, const float *x,
                       float *y, int B, float *tmp)
{
    const float *xf = x;
    if (L->in_p > 1) {
        fc_transpose(L, (float *)x, tmp, B, 0);   /* reads x only */
        xf = tmp;
    }
    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, L->out_c, B, (int)L->rows, 1.0f, W,
                (int)L->rows, xf, B, 0.0f, y, B);
    if (L->has_bias)
        add_bias(L, bias, y, B);
}

static void fc_backward(const layer *L, const float *W, const float *x, const float *dy,
                        float *dW, float *db, float *dx, int B, float *tmp)
{
    const float *xf = x;
    if (L->in_p > 1) {
        fc_transpose(L, (float *)x, tmp, B, 0);
        xf = tmp;
    }
    if (L->has_bias)
        bias_grad(L, dy, db, B);
    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasTrans, L->out_c, (int)L->rows, B, 1.0f, dy,
                B, xf, B, 1.0f, dW, (int)L->rows);
    if (!dx)
        return;
    float *dxf = L->in_p > 1 ? tmp : dx;
    cblas_sgemm(CblasRowMajor, CblasTrans, CblasNoTrans, (int)L->rows, B, L->out_c, 1.0f, W,
                (int)L->rows, dy, B, 0.0f, dxf, B);
    if (L->in_p > 1)
        fc_transpose(L, dx, tmp, B, 1);
}

/* Inference: y = scale * (x - running mean) / sqrt(running var + eps) + shift; x may be y. */
static void bn_infer(const layer *L, const float *gamma, const float *beta, const float *stats,
                     const float *x, float *y, int B)
{
    size_t m = (size_t)B * L->out_p;
    const float *mean = stats + L->st_off, *var = mean + L->out_c;
    for (int c = 0; c < L->out_c; c++) {
        /* (x - mean) first: a * x + (beta - mean * a) would cancel when |mean| >> std */
        float a = (float)(gamma[c] / sqrt((double)var[c] + BN_EPS));
        float mu = mean[c], b = beta[c];
        const float *xc = x + (size_t)c * m;
        float *yc = y + (size_t)c * m;
#pragma omp simd
        for (size_t i = 0; i < m; i++)
            yc[i] = a * (xc[i] - mu) + b;
    }
}

/* Training: batch statistics per channel (kept in mean / invstd for the backward pass),
 * running averages updated in stats. */
static void bn_train(const layer *L, const float *gamma, const float *beta, float *stats,
                     const float *x, float *y, int B, float *mean, float *invstd)
{
    size_t m = (size_t)B * L->out_p;
    float *rmean = stats + L->st_off, *rvar = rmean + L->out_c;
    for (int c = 0; c < L->out_c; c++) {
        const float *restrict xc = x + (size_t)c * m;
        float *restrict yc = y + (size_t)c * m;
        double s = 0, ss = 0;
#pragma omp simd reduction(+ : s)
        for (size_t i = 0; i < m; i++)
            s += xc[i];
        double mu = s / (double)m;
#pragma omp simd reduction(+ : ss)
        for (size_t i = 0; i < m; i++) {
            double e = xc[i] - mu;
            ss += e * e;
        }
        double var = ss / (double)m;
        double is = 1.0 / sqrt(var + BN_EPS);
        mean[c] = (float)mu;
        invstd[c] = (float)is;
        float a = (float)(gamma[c] * is), b = beta[c], muf = (float)mu;
#pragma omp simd
        for (size_t i = 0; i < m; i++)
            yc[i] = a * (xc[i] - muf) + b;
        double unbiased = m > 1 ? var * (double)m / (double)(m - 1) : var;
        rmean[c] = (float)((1 - BN_MOMENTUM) * rmean[c] + BN_MOMENTUM * mu);
        rvar[c] = (float)((1 - BN_MOMENTUM) * rvar[c] + BN_MOMENTUM * unbiased);
    }
}

/* dx = scale * invstd * (dy - mean(dy) - xhat * mean(dy * xhat)), xhat the normalised
 * input; d scale += sum(dy * xhat), d shift += sum(dy). */
static void bn_backward(const layer *L, const float *gamma, const float *x, const float *dy,
                        float *dx, const float *mean, const float *invstd, float *dgamma,
                        float *dbeta, int B)
{
    size_t m = (size_t)B * L->out_p;
    for (int c = 0; c < L->out_c; c++) {
        const float *restrict xc = x + (size_t)c * m, *restrict dc = dy + (size_t)c * m;
        float mu = mean[c], is = invstd[c];
        double sd = 0, sdx = 0;
#pragma omp simd reduction(+ : sd, sdx)
        for (size_t i = 0; i < m; i++) {
            sd += dc[i];
            sdx += (double)dc[i] * ((xc[i] - mu) * is);
        }
        dgamma[c] += (float)sdx;
        dbeta[c] += (float)sd;
        if (!dx)
            continue;
        float a = (float)(gamma[c] * is), mean_d = (float)(sd / (double)m);
        float mean_dx = (float)(sdx / (double)m);
        float *restrict o = dx + (size_t)c * m;
#pragma omp simd
        for (size_t i = 0; i < m; i++)
            o[i] = a * (dc[i] - mean_d - (xc[i] - mu) * is * mean_dx);
    }
}

static void relu_forward(const float *x, float *y, size_t n)
{
#pragma omp simd
    for (size_t i = 0; i < n; i++)
        y[i] = x[i] > 0 ? x[i] : 0;
}

static void relu_backward(const float *restrict y, const float *restrict dy,
                          float *restrict dx, size_t n)
{
#pragma omp simd
    for (size_t i = 0; i < n; i++) {
        float d = dy[i];           /* loaded unconditionally, so the select vectorises */
        dx[i] = y[i] > 0 ? d : 0.0f;
    }
}

/* Inverted dropout with the masks of layer i at step_seed: mask = 0 or 1/(1-q). */
static void drop_forward(const layer *L, int i, uint64_t step_seed, const float *x, float *y,
                         float *mask, size_t n)
{
    sp_rng r;
    sp_rng_seed(&r, step_seed ^ (0x9e3779b97f4a7c15ull * (uint64_t)(i + 1)));
    float keep = 1.0f / (1.0f - L->drop);
    for (size_t j = 0; j < n; j++)
        mask[j] = sp_rng_uniform(&r) < L->drop ? 0.0f : keep;
#pragma omp simd
    for (size_t j = 0; j < n; j++)
        y[j] = x[j] * mask[j];
}

/* [B][C][P] <-> [C][B][P] */
static void to_internal(const float *src, float *dst, int B, int C, size_t P)
{
    for (int n = 0; n < B; n++)
        for (int c = 0; c < C; c++)
            memcpy(dst + ((size_t)c * B + n) * P, src + ((size_t)n * C + c) * P, P * sizeof *dst);
}

static void to_public(const float *src, float *dst, int B, int C, size_t P)
{
    for (int n = 0; n < B; n++)
        for (int c = 0; c < C; c++)
            memcpy(dst + ((size_t)n * C + c) * P, src + ((size_t)c * B + n) * P, P * sizeof *dst);
}

/* --- inference ------------------------------------------------------------------------ */

struct sp_net_scratch {
    int max_batch;
    size_t act_cap, col_cap, ph_cap;  /* floats of each of a, b; of col; of ph */
    float *a, *b, *col, *ph;
};

sp_net_scratch *sp_net_scratch_new(const sp_net *net, int max_batch, sp_error *err)
{
    if (max_batch < 1 || max_batch > SP_NET_MAX_BATCH) {
        sp_fail(err, SP_EINVAL, "max_batch %d, expected 1..%d", max_batch, SP_NET_MAX_BATCH);
        return NULL;
    }
    if (net->max_act * (size_t)max_batch > (size_t)INT_MAX) {
        sp_fail(err, SP_ELIMIT, "batch %d of %zu values per layer exceeds %d", max_batch,
                net->max_act, INT_MAX);
        return NULL;
    }
    sp_net_scratch *s = calloc(1, sizeof *s);
    if (!s) {
        sp_fail(err, SP_ENOMEM, "no memory for a scratch");
        return NULL;
    }
    s->max_batch = max_batch;
    s->act_cap = net->max_act * (size_t)max_batch;
    s->col_cap = col_need(net, max_batch);
    s->ph_cap = phase_need(net, max_batch);
    s->a = malloc(s->act_cap * sizeof(float));
    s->b = malloc(s->act_cap * sizeof(float));
    s->col = malloc(s->col_cap * sizeof(float));
    s->ph = malloc(s->ph_cap * sizeof(float));
    if (!s->a || !s->b || !s->col || !s->ph) {
        sp_fail(err, SP_ENOMEM, "no memory for a scratch of %zu floats",
                2 * s->act_cap + s->col_cap + s->ph_cap);
        sp_net_scratch_destroy(&s);
        return NULL;
    }
    return s;
}

void sp_net_scratch_destroy(sp_net_scratch **s)
{
    if (!s || !*s)
        return;
    free((*s)->a);
    free((*s)->b);
    free((*s)->col);
    free((*s)->ph);
    free(*s);
    *s = NULL;
}

int sp_net_forward(const sp_net *net, sp_net_scratch *s, const float *input, int batch,
                   float *outputs)
{
    if (batch < 1 || batch > s->max_batch || net->max_act * (size_t)batch > s->act_cap ||
        col_need(net, batch) > s->col_cap || phase_need(net, batch) > s->ph_cap)
        return SP_EINVAL;
    const sp_net_arch *a = &net->arch;
    float *cur = s->a, *other = s->b;
    size_t p_in = (size_t)a->in_size[0] * a->in_size[1] * a->in_size[2];
    to_internal(input, cur, batch, a->in_channels, p_in);
    const float *P = net->params;
    for (int i = 0; i < net->n_layers; i++) {
        const layer *L = &net->layers[i];
        size_t n = (size_t)L->out_c * batch * L->out_p;
        switch (L->kind) {
        case L_CONV:
            conv_forward(L, P + L->w_off, P + L->b_off, cur, other, batch, s->col, s->ph);
            break;
        case L_CONV1:
            conv1_forward(L, P + L->w_off, P + L->b_off, cur, other, batch);
            break;
        case L_FC:
            fc_forward(L, P + L->w_off, P + L->b_off, cur, other, batch, s->col);
            break;
        case L_BN:
            bn_infer(L, P + L->w_off, P + L->b_off, net->stats, cur, cur, batch);
            continue;
        case L_RELU:
            relu_forward(cur, cur, n);
            continue;
        default:                 /* dropout: the identity outside training */
            continue;
        }
        float *t = cur;
        cur = other;
        other = t;
    }
    const layer *last = &net->layers[net->n_layers - 1];
    to_public(cur, outputs, batch, last->out_c, last->out_p);
    return 0;
}

static void softmax_row(const float *z, float *p, int k)
{
    float mx = z[0];
    for (int j = 1; j < k; j++)
        if (z[j] > mx)
            mx = z[j];
    double sum = 0;
    for (int j = 0; j < k; j++)
        sum += exp((double)z[j] - mx);
    for (int j = 0; j < k; j++)
        p[j] = (float)(exp((double)z[j] - mx) / sum);
}

int sp_net_predict(const sp_net *net, sp_net_scratch *s, const float *input, int batch,
                   float *probs)
{
    int rc = sp_net_forward(net, s, input, batch, probs);
    if (rc)
        return rc;
    int k = sp_net_n_outputs(net);
    for (int n = 0; n < batch; n++)
        softmax_row(probs + (size_t)n * k, probs + (size_t)n * k, k);   /* in place is fine */
    return 0;
}

double sp_net_softmax_ce(const float *logits, const int *labels, int batch, int k,
                         float *probs, float *dlogits)
{
    for (int n = 0; n < batch; n++)
        if (labels[n] < 0 || labels[n] >= k)
            return NAN;
    double loss = 0;
    for (int n = 0; n < batch; n++) {
        const float *z = logits + (size_t)n * k;
        float mx = z[0];
        for (int j = 1; j < k; j++)
            if (z[j] > mx)
                mx = z[j];
        double sum = 0;
        for (int j = 0; j < k; j++)
            sum += exp((double)z[j] - mx);
        double lse = mx + log(sum);
        loss += lse - z[labels[n]];
        for (int j = 0; j < k; j++) {
            double p = exp((double)z[j] - lse);
            if (probs)
                probs[(size_t)n * k + j] = (float)p;
            if (dlogits)
                dlogits[(size_t)n * k + j] = (float)((p - (j == labels[n])) / batch);
        }
    }
    return loss / batch;
}

/* --- training ------------------------------------------------------------------------- */

struct sp_net_train {
    sp_net *net;
    sp_net_train_options opt;
    float *grads, *m, *v;
    long step;
    float *act[SP_NET_MAX_LAYERS + 1];    /* act[0] the input, act[i + 1] layer i's output */
    float *mask[SP_NET_MAX_LAYERS];       /* dropout layers */
    float *bn_mean, *bn_invstd;           /* per bn channel, at the layer's st_off / 2 */
    float *da, *db;                       /* gradient ping-pong */
    float *col, *ph, *dph;                /* vol2col and phase buffers */
    float *out, *dout;                    /* [batch][n_outputs] */
    int batch;                            /* of the last forward pass; 0: none */
};

void sp_net_train_options_default(sp_net_train_options *o)
{
    o->lr = 1e-3f;
    o->beta1 = 0.9f;
    o->beta2 = 0.999f;
    o->eps = 1e-8f;
    o->weight_decay = 1e-2f;
    o->clip_norm = 0;
    o->max_batch = 32;
}

static void *alloc_floats(size_t n, int *failed)
{
    float *p = calloc(n ? n : 1, sizeof(float));
    if (!p)
        *failed = 1;
    return p;
}

sp_net_train *sp_net_train_new(sp_net *net, const sp_net_train_options *opt, sp_error *err)
{
    sp_net_train_options o;
    if (opt)
        o = *opt;
    else
        sp_net_train_options_default(&o);
    if (!(o.lr >= 0 && o.beta1 >= 0 && o.beta1 < 1 && o.beta2 >= 0 && o.beta2 < 1 &&
          o.eps > 0 && o.weight_decay >= 0 && o.clip_norm >= 0 && isfinite(o.lr))) {
        sp_fail(err, SP_EINVAL, "training options out of range (lr >= 0, 0 <= beta < 1, "
                "eps > 0, weight_decay >= 0, clip_norm >= 0)");
        return NULL;
    }
    if (o.max_batch < 1 || o.max_batch > SP_NET_MAX_BATCH) {
        sp_fail(err, SP_EINVAL, "max_batch %d, expected 1..%d", o.max_batch, SP_NET_MAX_BATCH);
        return NULL;
    }
    size_t B = (size_t)o.max_batch;
    if (net->max_act * B > (size_t)INT_MAX) {
        sp_fail(err, SP_ELIMIT, "batch %zu of %zu values per layer exceeds %d", B,
                net->max_act, INT_MAX);
        return NULL;
    }
    sp_net_train *t = calloc(1, sizeof *t);
    if (!t) {
        sp_fail(err, SP_ENOMEM, "no memory for a training workspace");
        return NULL;
    }
    t->net = net;
    t->opt = o;
    int failed = 0;
    t->grads = alloc_floats(net->n_params, &failed);
    t->m = alloc_floats(net->n_params, &failed);
    t->v = alloc_floats(net->n_params, &failed);
    t->bn_mean = alloc_floats(net->n_stats / 2, &failed);
    t->bn_invstd = alloc_floats(net->n_stats / 2, &failed);
    t->act[0] = alloc_floats((size_t)sp_net_n_inputs(net) * B, &failed);
    size_t total = (size_t)sp_net_n_inputs(net) * B;
    for (int i = 0; i < net->n_layers && !failed; i++) {
        const layer *L = &net->layers[i];
        size_t n = (size_t)L->out_c * L->out_p * B;
        t->act[i + 1] = alloc_floats(n, &failed);
        total += n;
        if (L->kind == L_DROP) {
            t->mask[i] = alloc_floats(n, &failed);
            total += n;
        }
    }
    t->da = alloc_floats(net->max_act * B, &failed);
    t->db = alloc_floats(net->max_act * B, &failed);
    t->col = alloc_floats(col_need(net, o.max_batch), &failed);
    t->ph = alloc_floats(phase_need(net, o.max_batch), &failed);
    t->dph = alloc_floats(phase_need(net, o.max_batch), &failed);
    t->out = alloc_floats((size_t)sp_net_n_outputs(net) * B, &failed);
    t->dout = alloc_floats((size_t)sp_net_n_outputs(net) * B, &failed);
    if (failed) {
        sp_fail(err, SP_ENOMEM, "no memory for a training workspace (%zu activations at "
                "batch %zu)", total, B);
        sp_net_train_destroy(&t);
        return NULL;
    }
    return t;
}

void sp_net_train_destroy(sp_net_train **tp)
{
    if (!tp || !*tp)
        return;
    sp_net_train *t = *tp;
    free(t->grads);
    free(t->m);
    free(t->v);
    free(t->bn_mean);
    free(t->bn_invstd);
    for (int i = 0; i <= SP_NET_MAX_LAYERS; i++)
        free(t->act[i]);
    for (int i = 0; i < SP_NET_MAX_LAYERS; i++)
        free(t->mask[i]);
    free(t->da);
    free(t->db);
    free(t->col);
    free(t->ph);
    free(t->dph);
    free(t->out);
    free(t->dout);
    free(t);
    *tp = NULL;
}

void sp_net_train_set_lr(sp_net_train *t, float lr) { t->opt.lr = lr; }

int sp_net_train_forward(sp_net_train *t, const float *input, int batch, uint64_t step_seed,
                         sp_error *err)
{
    sp_net *net = t->net;
    if (batch < 1 || batch > t->opt.max_batch)
        return sp_fail(err, SP_EINVAL, "batch %d, expected 1..%d", batch, t->opt.max_batch);
    const sp_net_arch *a = &net->arch;
    size_t p_in = (size_t)a->in_size[0] * a->in_size[1] * a->in_size[2];
    to_internal(input, t->act[0], batch, a->in_channels, p_in);
    float *P = net->params;
    for (int i = 0; i < net->n_layers; i++) {
        const layer *L = &net->layers[i];
        const float *x = t->act[i];
        float *y = t->act[i + 1];
        size_t n = (size_t)L->out_c * batch * L->out_p;
        switch (L->kind) {
        case L_CONV:
            conv_forward(L, P + L->w_off, P + L->b_off, x, y, batch, t->col, t->ph);
            break;
        case L_CONV1:
            conv1_forward(L, P + L->w_off, P + L->b_off, x, y, batch);
            break;
        case L_FC:
            fc_forward(L, P + L->w_off, P + L->b_off, x, y, batch, t->col);
            break;
        case L_BN:
            bn_train(L, P + L->w_off, P + L->b_off, net->stats, x, y, batch,
                     t->bn_mean + L->st_off / 2, t->bn_invstd + L->st_off / 2);
            break;
        case L_RELU:
            relu_forward(x, y, n);
            break;
        default:
            drop_forward(L, i, step_seed, x, y, t->mask[i], n);
            break;
        }
    }
    const layer *last = &net->layers[net->n_layers - 1];
    to_public(t->act[net->n_layers], t->out, batch, last->out_c, last->out_p);
    t->batch = batch;
    return 0;
}

const float *sp_net_train_output(const sp_net_train *t) { return t->out; }

int sp_net_train_backward(sp_net_train *t, const float *d_output, float *d_input,
                          sp_error *err)
{
    sp_net *net = t->net;
    const int B = t->batch;
    if (B < 1)
        return sp_fail(err, SP_EINVAL, "backward pass without a forward pass");
    const layer *last = &net->layers[net->n_layers - 1];
    float *dy = t->da, *dx = t->db;
    to_internal(d_output, dy, B, last->out_c, last->out_p);
    const float *P = net->params;
    float *G = t->grads;
    for (int i = net->n_layers - 1; i >= 0; i--) {
        const layer *L = &net->layers[i];
        const float *x = t->act[i];
        float *dxi = i > 0 || d_input ? dx : NULL;
        size_t n = (size_t)L->out_c * B * L->out_p;
        switch (L->kind) {
        case L_CONV:
            conv_backward(L, P + L->w_off, x, dy, G + L->w_off, G + L->b_off, dxi, B, t->col,
                          t->ph, t->dph);
            break;
        case L_CONV1:
            conv1_backward(L, P + L->w_off, x, dy, G + L->w_off, G + L->b_off, dxi, B);
            break;
        case L_FC:
            fc_backward(L, P + L->w_off, x, dy, G + L->w_off, G + L->b_off, dxi, B, t->col);
            break;
        case L_BN:
            bn_backward(L, P + L->w_off, x, dy, dxi, t->bn_mean + L->st_off / 2,
                        t->bn_invstd + L->st_off / 2, G + L->w_off, G + L->b_off, B);
            break;
        case L_RELU:
            if (dxi)
                relu_backward(t->act[i + 1], dy, dxi, n);
            break;
        default:
            if (dxi) {
                const float *mask = t->mask[i];
#pragma omp simd
                for (size_t j = 0; j < n; j++)
                    dxi[j] = dy[j] * mask[j];
            }
            break;
        }
        if (!dxi)
            break;
        float *tmp = dy;
        dy = dx;
        dx = tmp;
    }
    if (d_input) {
        const sp_net_arch *a = &net->arch;
        size_t p_in = (size_t)a->in_size[0] * a->in_size[1] * a->in_size[2];
        to_public(dy, d_input, B, a->in_channels, p_in);
    }
    return 0;
}

const float *sp_net_train_grads(const sp_net_train *t, size_t *n)
{
    if (n)
        *n = t->net->n_params;
    return t->grads;
}

void sp_net_train_zero_grad(sp_net_train *t)
{
    memset(t->grads, 0, t->net->n_params * sizeof *t->grads);
}

void sp_net_train_step(sp_net_train *t)
{
    const sp_net_train_options *o = &t->opt;
    sp_net *net = t->net;
    float scale = 1.0f;
    if (o->clip_norm > 0) {
        double ss = 0;
        for (size_t i = 0; i < net->n_params; i++)
            ss += (double)t->grads[i] * t->grads[i];
        double norm = sqrt(ss);
        if (norm > o->clip_norm)
            scale = (float)(o->clip_norm / norm);
    }
    t->step++;
    const float bc1 = (float)(1.0 - pow(o->beta1, (double)t->step));
    const float bc2 = (float)(1.0 - pow(o->beta2, (double)t->step));
    const float lr = o->lr, b1 = o->beta1, b2 = o->beta2, eps = o->eps;
    const float shrink = 1.0f - o->lr * o->weight_decay;
    tensor ts[MAX_TENSORS];
    int nt = list_tensors(net, ts);
    for (int k = 0; k < nt; k++) {
        if (!ts[k].trainable)
            continue;
        float *p = net->params + ts[k].off, *g = t->grads + ts[k].off;
        float *m = t->m + ts[k].off, *v = t->v + ts[k].off;
        const float keep = ts[k].decay ? shrink : 1.0f;
#pragma omp simd
        for (size_t i = 0; i < ts[k].n; i++) {
            float gi = g[i] * scale;
            m[i] = b1 * m[i] + (1 - b1) * gi;
            v[i] = b2 * v[i] + (1 - b2) * gi * gi;
            p[i] = p[i] * keep - lr * (m[i] / bc1) / (sqrtf(v[i] / bc2) + eps);
        }
    }
    sp_net_train_zero_grad(t);
}

long sp_net_train_steps(const sp_net_train *t) { return t->step; }

int sp_net_train_batch(sp_net_train *t, const float *input, const int *labels, int batch,
                       uint64_t step_seed, float *loss, int *n_correct, sp_error *err)
{
    const int k = sp_net_n_outputs(t->net);
    for (int n = 0; n < batch; n++)
        if (labels[n] < 0 || labels[n] >= k)
            return sp_fail(err, SP_EINVAL, "label %d of sample %d, expected 0..%d", labels[n],
                           n, k - 1);
    int rc = sp_net_train_forward(t, input, batch, step_seed, err);
    if (rc)
        return rc;
    double l = sp_net_softmax_ce(t->out, labels, batch, k, NULL, t->dout);
    if (n_correct) {
        int c = 0;
        for (int n = 0; n < batch; n++) {
            const float *z = t->out + (size_t)n * k;
            int best = 0;
            for (int j = 1; j < k; j++)
                if (z[j] > z[best])
                    best = j;
            c += best == labels[n];
        }
        *n_correct = c;
    }
    if (loss)
        *loss = (float)l;
    rc = sp_net_train_backward(t, t->dout, NULL, err);
    if (rc)
        return rc;
    sp_net_train_step(t);
    return 0;
}

const float *sp_net_train_activation(const sp_net_train *t, int i, size_t *n)
{
    const sp_net *net = t->net;
    if (i < 0 || i > net->n_layers || t->batch < 1)
        return NULL;
    if (n) {
        if (i == 0)
            *n = (size_t)sp_net_n_inputs(net) * t->batch;
        else
            *n = (size_t)net->layers[i - 1].out_c * net->layers[i - 1].out_p * t->batch;
    }
    return t->act[i];
}

/* --- the weights file ----------------------------------------------------------------- */

static void encode(const sp_net *net, const sp_net_train *t, sp_lebuf *b)
{
    const sp_net_arch *a = &net->arch;
    sp_lebuf_put(b, NET_MAGIC, 8);
    sp_lebuf_u32(b, NET_VERSION);
    sp_lebuf_u32(b, t ? NET_FLAG_OPTIMISER : 0);
    sp_lebuf_u32(b, (uint32_t)a->in_channels);
    for (int i = 0; i < 3; i++)
        sp_lebuf_u32(b, (uint32_t)a->in_size[i]);
    sp_lebuf_u32(b, (uint32_t)a->n_classes);
    size_t sl = strlen(a->spec), ml = strlen(net->meta);
    sp_lebuf_u32(b, (uint32_t)sl);
    sp_lebuf_put(b, a->spec, sl);
    sp_lebuf_u32(b, (uint32_t)ml);
    sp_lebuf_put(b, net->meta, ml);
    tensor ts[MAX_TENSORS];
    int nt = list_tensors(net, ts);
    sp_lebuf_u32(b, (uint32_t)nt);
    for (int k = 0; k < nt; k++) {
        sp_lebuf_u32(b, (uint32_t)ts[k].layer);
        sp_lebuf_u32(b, (uint32_t)ts[k].kind);
        sp_lebuf_u32(b, (uint32_t)ts[k].n);
        sp_lebuf_f32s(b, (ts[k].trainable ? net->params : net->stats) + ts[k].off, ts[k].n);
    }
    if (t) {
        sp_lebuf_u64(b, (uint64_t)t->step);
        sp_lebuf_u32(b, (uint32_t)net->n_params);
        sp_lebuf_f32s(b, t->m, net->n_params);
        sp_lebuf_f32s(b, t->v, net->n_params);
    }
    if (!b->failed)
        sp_lebuf_u32(b, sp_crc32(0, b->p, b->n));
}

static int write_file(const sp_net *net, const sp_net_train *t, const char *path,
                      sp_error *err)
{
    sp_lebuf b = {0};
    encode(net, t, &b);
    if (b.failed) {
        free(b.p);
        return sp_fail(err, SP_ENOMEM, "%s: no memory to encode the network", path);
    }
    char tmp[1100];
    snprintf(tmp, sizeof tmp, "%.1000s.tmp%ld", path, (long)getpid());
    FILE *f = fopen(tmp, "wb");
    if (!f) {
        free(b.p);
        return sp_fail(err, SP_EIO, "%s: %s", tmp, strerror(errno));
    }
    int ok = fwrite(b.p, 1, b.n, f) == b.n;
    ok = ok && fflush(f) == 0 && fsync(fileno(f)) == 0;
    int saved = errno;
    ok = fclose(f) == 0 && ok;
    free(b.p);
    if (!ok || rename(tmp, path) != 0) {
        if (ok)
            saved = errno;
        remove(tmp);
        return sp_fail(err, SP_EIO, "%s: cannot write: %s", path, strerror(saved));
    }
    return 0;
}

int sp_net_save(const sp_net *net, const char *path, sp_error *err)
{
    return write_file(net, NULL, path, err);
}

int sp_net_train_save(const sp_net_train *t, const char *path, sp_error *err)
{
    return write_file(t->net, t, path, err);
}

/* Reading: a cursor over the bytes before the checksum that fails at the first problem,
 * naming the byte offset. */
typedef struct {
    const unsigned char *p;
    size_t n, at;
    const char *path;
    sp_error *err;
    int failed, crc_ok;
} rbuf;

static void bad(rbuf *r, size_t at, const char *fmt, ...) __attribute__((format(printf, 3, 4)));

static void bad(rbuf *r, size_t at, const char *fmt, ...)
{
    if (r->failed)
        return;
    char why[200];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(why, sizeof why, fmt, ap);
    va_end(ap);
    sp_fail(r->err, SP_EFORMAT, "%s: byte %zu: %s%s", r->path, at, why,
            r->crc_ok ? "" : " (and the checksum does not match: damaged or truncated)");
    r->failed = 1;
}

static int have(rbuf *r, size_t bytes, const char *what)
{
    if (r->failed)
        return 0;
    if (r->n - r->at < bytes) {
        r->crc_ok = 1;    /* the note would repeat what this message says */
        bad(r, r->at, "the file ends inside %s (%zu bytes needed, %zu left): truncated", what,
            bytes, r->n - r->at);
        return 0;
    }
    return 1;
}

static uint32_t get_u32(rbuf *r, const char *what)
{
    if (!have(r, 4, what))
        return 0;
    const unsigned char *c = r->p + r->at;
    r->at += 4;
    return (uint32_t)c[0] | (uint32_t)c[1] << 8 | (uint32_t)c[2] << 16 | (uint32_t)c[3] << 24;
}

static uint64_t get_u64(rbuf *r, const char *what)
{
    uint64_t lo = get_u32(r, what);
    return lo | (uint64_t)get_u32(r, what) << 32;
}

/* n floats into x (or checked and skipped when x is NULL); all must be finite, and >= 0
 * when nonneg. */
static void get_f32s(rbuf *r, float *x, size_t n, int nonneg, const char *what)
{
    if (!have(r, 4 * n, what))
        return;
    for (size_t i = 0; i < n; i++) {
        const unsigned char *c = r->p + r->at + 4 * i;
        uint32_t u = (uint32_t)c[0] | (uint32_t)c[1] << 8 | (uint32_t)c[2] << 16 |
                     (uint32_t)c[3] << 24;
        float f;
        memcpy(&f, &u, 4);
        if (!isfinite(f) || (nonneg && f < 0)) {
            bad(r, r->at + 4 * i, "%s value %zu is %g, expected a finite%s number", what, i,
                (double)f, nonneg ? " non-negative" : "");
            return;
        }
        if (x)
            x[i] = f;
    }
    r->at += 4 * n;
}

static int same_arch(const sp_net_arch *a, const sp_net_arch *b)
{
    return a->in_channels == b->in_channels && a->in_size[0] == b->in_size[0] &&
           a->in_size[1] == b->in_size[1] && a->in_size[2] == b->in_size[2] &&
           a->n_classes == b->n_classes && strcmp(a->spec, b->spec) == 0;
}

/* Reads path into a new net; with t, also the optimiser state, into t and its net. */
static sp_net *read_file(const char *path, const sp_bytes *mem, sp_net_train *t,
                         sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    size_t len = 0;
    unsigned char *data = (unsigned char *)sp_read_input(path, mem, NET_FILE_MAX, &len, err);
    if (!data)
        return NULL;
    sp_net *net = NULL;
    float *m = NULL, *v = NULL;
    const size_t header = 8 + 4 + 4;
    if (len < 8 && memcmp(data, NET_MAGIC, len) == 0) {
        sp_fail(err, SP_EFORMAT, "%s: %zu bytes, the start of a network weights file: "
                "truncated", path, len);
        goto fail;
    }
    if (len < 8 || memcmp(data, NET_MAGIC, 8) != 0) {
        sp_fail(err, SP_EFORMAT, "%s: byte 0: not a scanparse network weights file (magic "
                "\"SPNET\\r\\n\\032\" expected)", path);
        goto fail;
    }
    if (len < header + 4) {
        sp_fail(err, SP_EFORMAT, "%s: %zu bytes, too short for a network weights file: "
                "truncated", path, len);
        goto fail;
    }
    uint32_t stored = (uint32_t)data[len - 4] | (uint32_t)data[len - 3] << 8 |
                      (uint32_t)data[len - 2] << 16 | (uint32_t)data[len - 1] << 24;
    uint32_t actual = sp_crc32(0, data, len - 4);
    rbuf r = {.p = data, .n = len - 4, .at = 8, .path = path, .err = err,
              .crc_ok = stored == actual};
    uint32_t version = get_u32(&r, "the version");
    if (version != NET_VERSION) {
        bad(&r, 8, "format version %u, this build reads version %u", version, NET_VERSION);
        goto fail_r;
    }
    uint32_t flags = get_u32(&r, "the flags");
    if (flags & ~NET_FLAG_OPTIMISER) {
        bad(&r, 12, "unknown flags 0x%x", flags);
        goto fail_r;
    }
    sp_net_arch a;
    memset(&a, 0, sizeof a);
    size_t at_arch = r.at;
    uint32_t dims[5];
    for (int i = 0; i < 5; i++)
        dims[i] = get_u32(&r, "the input shape");
    uint32_t sl = get_u32(&r, "the spec length");
    if (!r.failed && (sl < 1 || sl >= SP_NET_SPEC_MAX))
        bad(&r, r.at - 4, "spec length %u, expected 1..%d", sl, SP_NET_SPEC_MAX - 1);
    if (have(&r, sl, "the spec")) {
        memcpy(a.spec, r.p + r.at, sl);
        if (memchr(a.spec, '\0', sl))
            bad(&r, r.at, "the spec holds a NUL byte");
        r.at += sl;
    }
    uint32_t ml = get_u32(&r, "the metadata length");
    if (!r.failed && ml > SP_NET_META_MAX)
        bad(&r, r.at - 4, "metadata of %u bytes, limit %d", ml, SP_NET_META_MAX);
    size_t at_meta = r.at;
    if (!have(&r, ml, "the metadata"))
        goto fail_r;
    if (memchr(r.p + r.at, '\0', ml)) {
        bad(&r, r.at, "the metadata holds a NUL byte");
        goto fail_r;
    }
    r.at += ml;
    if (r.failed)
        goto fail_r;
    for (int i = 0; i < 5; i++)
        if (dims[i] > INT_MAX) {
            bad(&r, at_arch + 4 * i, "input shape value %u out of range", dims[i]);
            goto fail_r;
        }
    a.in_channels = (int)dims[0];
    a.in_size[0] = (int)dims[1], a.in_size[1] = (int)dims[2], a.in_size[2] = (int)dims[3];
    a.n_classes = (int)dims[4];
    sp_error e = {0};
    sp_net *shape = calloc(1, sizeof *shape);     /* layers only, to size the file first */
    if (!shape) {
        sp_fail(err, SP_ENOMEM, "%s: no memory for a network", path);
        goto fail;
    }
    int parsed = parse_arch(&a, shape, &e);
    size_t values = shape->n_params + shape->n_stats;
    free(shape);
    if (parsed) {
        bad(&r, at_arch, "architecture: %s", e.msg);
        goto fail_r;
    }
    /* A damaged header could ask for up to SP_NET_MAX_PARAMS values: allocate no more than
     * the file can hold, give or take 64 MiB (a near miss gets the exact tensor message) */
    if (values > (r.n - r.at) / 4 + ((size_t)1 << 24)) {
        bad(&r, at_arch, "the architecture has %zu parameter values, the %zu bytes left "
            "hold far fewer: truncated or damaged", values, r.n - r.at);
        goto fail_r;
    }
    net = net_build(&a, &e);
    if (!net) {
        sp_fail(err, e.code, "%s: %s", path, e.msg);
        goto fail;
    }
    if (t && !same_arch(&a, &t->net->arch)) {
        bad(&r, at_arch, "the architecture differs from the one being trained (%d x %d x %d "
            "x %d, %d classes, spec \"%.40s...\")", a.in_channels, a.in_size[0],
            a.in_size[1], a.in_size[2], a.n_classes, a.spec);
        goto fail_r;
    }
    char *meta = malloc((size_t)ml + 1);
    if (!meta) {
        sp_fail(err, SP_ENOMEM, "%s: no memory for the metadata", path);
        goto fail;
    }
    memcpy(meta, r.p + at_meta, ml);
    meta[ml] = '\0';
    free(net->meta);
    net->meta = meta;

    tensor ts[MAX_TENSORS];
    int nt = list_tensors(net, ts);
    size_t at = r.at;
    uint32_t count = get_u32(&r, "the tensor count");
    if (!r.failed && count != (uint32_t)nt)
        bad(&r, at, "%u tensors, the architecture has %d", count, nt);
    for (int k = 0; k < nt && !r.failed; k++) {
        at = r.at;
        uint32_t li = get_u32(&r, "a tensor header");
        uint32_t kind = get_u32(&r, "a tensor header");
        uint32_t n = get_u32(&r, "a tensor header");
        if (r.failed)
            break;
        if (li != (uint32_t)ts[k].layer || kind != (uint32_t)ts[k].kind || n != ts[k].n) {
            char said[32];
            if (kind >= T_WEIGHT && kind <= T_BN_VAR)
                snprintf(said, sizeof said, "%s", tensor_names[kind]);
            else
                snprintf(said, sizeof said, "kind %u", kind);
            bad(&r, at, "tensor %d is layer %lu %s with %u values; the architecture expects "
                "layer %d (%s) %s with %zu values", k, (unsigned long)li + 1, said, n,
                ts[k].layer + 1, kind_names[net->layers[ts[k].layer].kind],
                tensor_names[ts[k].kind], ts[k].n);
            break;
        }
        char what[64];
        snprintf(what, sizeof what, "tensor %d (layer %d %s)", k, ts[k].layer + 1,
                 tensor_names[ts[k].kind]);
        get_f32s(&r, (ts[k].trainable ? net->params : net->stats) + ts[k].off, ts[k].n,
                 ts[k].kind == T_BN_VAR, what);
    }
    long step = 0;
    if (!r.failed && (flags & NET_FLAG_OPTIMISER)) {
        at = r.at;
        uint64_t s = get_u64(&r, "the optimiser step count");
        if (!r.failed && s > (uint64_t)LONG_MAX)
            bad(&r, at, "optimiser step count %llu out of range", (unsigned long long)s);
        step = (long)s;
        at = r.at;
        uint32_t np = get_u32(&r, "the optimiser state size");
        if (!r.failed && np != net->n_params)
            bad(&r, at, "optimiser state of %u values, the network has %zu parameters", np,
                net->n_params);
        if (t && !r.failed) {
            m = malloc(net->n_params * sizeof *m + 1);
            v = malloc(net->n_params * sizeof *v + 1);
            if (!m || !v) {
                sp_fail(err, SP_ENOMEM, "%s: no memory for the optimiser state", path);
                goto fail;
            }
        }
        get_f32s(&r, m, net->n_params, 0, "Adam first moment");
        get_f32s(&r, v, net->n_params, 1, "Adam second moment");
    } else if (!r.failed && t) {
        bad(&r, 12, "no optimiser state: a weights file, not a training checkpoint");
    }
    if (!r.failed && r.at != r.n)
        bad(&r, r.at, "%zu bytes of trailing data before the checksum", r.n - r.at);
    if (r.failed)
        goto fail_r;
    if (stored != actual) {
        sp_fail(err, SP_EFORMAT, "%s: byte %zu: checksum mismatch (stored %08x, computed "
                "%08x): the file is damaged", path, len - 4, stored, actual);
        goto fail;
    }
    if (t) {
        sp_net *tn = t->net;
        memcpy(tn->params, net->params, net->n_params * sizeof(float));
        memcpy(tn->stats, net->stats, net->n_stats * sizeof(float));
        memcpy(t->m, m, net->n_params * sizeof(float));
        memcpy(t->v, v, net->n_params * sizeof(float));
        t->step = step;
        sp_net_train_zero_grad(t);
        char *swap = tn->meta;
        tn->meta = net->meta;
        net->meta = swap;
    }
    free(m);
    free(v);
    free(data);
    return net;
fail_r:
    if (!r.failed)
        bad(&r, r.at, "malformed");
fail:
    free(m);
    free(v);
    free(data);
    sp_net_destroy(&net);
    return NULL;
}

sp_net *sp_net_load(const char *path, sp_error *err)
{
    return read_file(path, NULL, NULL, err);
}

sp_net *sp_net_load_mem(const char *name, const void *data, size_t len, sp_error *err)
{
    sp_bytes mem = {.data = data, .len = len};
    return read_file(name, &mem, NULL, err);
}

int sp_net_train_resume(sp_net_train *t, const char *path, sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    sp_net *net = read_file(path, NULL, t, err);
    if (!net)
        return err->code;
    sp_net_destroy(&net);
    return 0;
}
