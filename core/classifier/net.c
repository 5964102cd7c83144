/* net.c - the cluster classifier's architecture (the spec, the layer table, He
 * initialisation, the accessors) and inference (scratch buffers, the forward pass, softmax).
 * net.h says what it promises. The layer kernels are in netlayers.c, training in
 * nettrain.c, the weights file in netfile.c; netimpl.h holds what they share.
 *
 * Layout. Activations are [C][batch][voxels] inside (channel first): a convolution over
 * the whole batch is then W [out][in * k^3] times the vol2col matrix [in * k^3][batch *
 * voxels], whose product is already the output tensor; a 1x1x1 convolution is W times the
 * input itself. The public NCDHW layout is converted at the two ends only, which for one
 * input channel is a plain copy. */
#include "net.h"

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "netimpl.h"
#include "rng.h"

const char *const sp_net_kind_names[] = {"conv", "conv1", "fc", "bn", "relu", "drop"};

int sp_net_list_tensors(const sp_net *net, tensor *t)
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
int sp_net_parse_arch(const sp_net_arch *a, sp_net *net, sp_error *err)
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
sp_net *sp_net_build(const sp_net_arch *arch, sp_error *err)
{
    sp_net *net = calloc(1, sizeof *net);
    if (!net) {
        sp_fail(err, SP_ENOMEM, "no memory for a network");
        return NULL;
    }
    if (sp_net_parse_arch(arch, net, err)) {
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
    sp_net *net = sp_net_build(arch, err);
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
    info->kind = sp_net_kind_names[L->kind];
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
    s->col_cap = sp_netk_col_need(net, max_batch);
    s->ph_cap = sp_netk_phase_need(net, max_batch);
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
        sp_netk_col_need(net, batch) > s->col_cap || sp_netk_phase_need(net, batch) > s->ph_cap)
        return SP_EINVAL;
    const sp_net_arch *a = &net->arch;
    float *cur = s->a, *other = s->b;
    size_t p_in = (size_t)a->in_size[0] * a->in_size[1] * a->in_size[2];
    sp_netk_to_internal(input, cur, batch, a->in_channels, p_in);
    const float *P = net->params;
    for (int i = 0; i < net->n_layers; i++) {
        const layer *L = &net->layers[i];
        size_t n = (size_t)L->out_c * batch * L->out_p;
        switch (L->kind) {
        case L_CONV:
            sp_netk_conv_forward(L, P + L->w_off, P + L->b_off, cur, other, batch, s->col, s->ph);
            break;
        case L_CONV1:
            sp_netk_conv1_forward(L, P + L->w_off, P + L->b_off, cur, other, batch);
            break;
        case L_FC:
            sp_netk_fc_forward(L, P + L->w_off, P + L->b_off, cur, other, batch, s->col);
            break;
        case L_BN:
            sp_netk_bn_infer(L, P + L->w_off, P + L->b_off, net->stats, cur, cur, batch);
            continue;
        case L_RELU:
            sp_netk_relu_forward(cur, cur, n);
            continue;
        default:                 /* dropout: the identity outside training */
            continue;
        }
        float *t = cur;
        cur = other;
        other = t;
    }
    const layer *last = &net->layers[net->n_layers - 1];
    sp_netk_to_public(cur, outputs, batch, last->out_c, last->out_p);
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
