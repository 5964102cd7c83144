/* nettrain.c - training the cluster classifier: the workspace (gradients, Adam moments,
 * one batch's activations), the training forward pass (batch statistics, dropout masks),
 * the backward pass and the AdamW step with optional gradient clipping. net.h says what
 * it promises; the kernels are netlayers.c's. */
#include "net.h"

#include <limits.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "netimpl.h"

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
    t->col = alloc_floats(sp_netk_col_need(net, o.max_batch), &failed);
    t->ph = alloc_floats(sp_netk_phase_need(net, o.max_batch), &failed);
    t->dph = alloc_floats(sp_netk_phase_need(net, o.max_batch), &failed);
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
    sp_netk_to_internal(input, t->act[0], batch, a->in_channels, p_in);
    float *P = net->params;
    for (int i = 0; i < net->n_layers; i++) {
        const layer *L = &net->layers[i];
        const float *x = t->act[i];
        float *y = t->act[i + 1];
        size_t n = (size_t)L->out_c * batch * L->out_p;
        switch (L->kind) {
        case L_CONV:
            sp_netk_conv_forward(L, P + L->w_off, P + L->b_off, x, y, batch, t->col, t->ph);
            break;
        case L_CONV1:
            sp_netk_conv1_forward(L, P + L->w_off, P + L->b_off, x, y, batch);
            break;
        case L_FC:
            sp_netk_fc_forward(L, P + L->w_off, P + L->b_off, x, y, batch, t->col);
            break;
        case L_BN:
            sp_netk_bn_train(L, P + L->w_off, P + L->b_off, net->stats, x, y, batch,
                             t->bn_mean + L->st_off / 2, t->bn_invstd + L->st_off / 2);
            break;
        case L_RELU:
            sp_netk_relu_forward(x, y, n);
            break;
        default:
            sp_netk_drop_forward(L, i, step_seed, x, y, t->mask[i], n);
            break;
        }
    }
    const layer *last = &net->layers[net->n_layers - 1];
    sp_netk_to_public(t->act[net->n_layers], t->out, batch, last->out_c, last->out_p);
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
    sp_netk_to_internal(d_output, dy, B, last->out_c, last->out_p);
    const float *P = net->params;
    float *G = t->grads;
    for (int i = net->n_layers - 1; i >= 0; i--) {
        const layer *L = &net->layers[i];
        const float *x = t->act[i];
        float *dxi = i > 0 || d_input ? dx : NULL;
        size_t n = (size_t)L->out_c * B * L->out_p;
        switch (L->kind) {
        case L_CONV:
            sp_netk_conv_backward(L, P + L->w_off, x, dy, G + L->w_off, G + L->b_off, dxi, B,
                                  t->col, t->ph, t->dph);
            break;
        case L_CONV1:
            sp_netk_conv1_backward(L, P + L->w_off, x, dy, G + L->w_off, G + L->b_off, dxi, B);
            break;
        case L_FC:
            sp_netk_fc_backward(L, P + L->w_off, x, dy, G + L->w_off, G + L->b_off, dxi, B, t->col);
            break;
        case L_BN:
            sp_netk_bn_backward(L, P + L->w_off, x, dy, dxi, t->bn_mean + L->st_off / 2,
                                t->bn_invstd + L->st_off / 2, G + L->w_off, G + L->b_off, B);
            break;
        case L_RELU:
            if (dxi)
                sp_netk_relu_backward(t->act[i + 1], dy, dxi, n);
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
        sp_netk_to_public(dy, d_input, B, a->in_channels, p_in);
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
    int nt = sp_net_list_tensors(net, ts);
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
