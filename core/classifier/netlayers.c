/* netlayers.c - the cluster classifier's layer kernels, forward and backward: strided and
 * 1x1x1 convolutions, fully connected, batch normalisation, ReLU and dropout, over
 * activations in the internal layout [C][batch][voxels] (netimpl.h declares them;
 * inference in net.c and training in nettrain.c run them).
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
#include "netimpl.h"

#include <cblas.h>
#include <math.h>
#include <string.h>

#include "rng.h"

#define COL_BUDGET ((size_t)1 << 22)   /* floats of one vol2col chunk (16 MiB) */
#define BN_EPS 1e-5
#define BN_MOMENTUM 0.1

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
size_t sp_netk_col_need(const sp_net *net, int b)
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

size_t sp_netk_phase_need(const sp_net *net, int b)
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

/* ph: a phase buffer (sp_netk_phase_need floats), used when s > 1. */
void sp_netk_conv_forward(const layer *L, const float *W, const float *bias, const float *x,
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
void sp_netk_conv_backward(const layer *L, const float *W, const float *x, const float *dy,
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

void sp_netk_conv1_forward(const layer *L, const float *W, const float *bias, const float *x,
                           float *y, int B)
{
    int n = (int)((size_t)B * L->out_p);
    cblas_sgemm(CblasRowMajor, CblasNoTrans, CblasNoTrans, L->out_c, n, L->in_c, 1.0f, W,
                L->in_c, x, n, 0.0f, y, n);
    if (L->has_bias)
        add_bias(L, bias, y, B);
}

void sp_netk_conv1_backward(const layer *L, const float *W, const float *x, const float *dy,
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

void sp_netk_fc_forward(const layer *L, const float *W, const float *bias, const float *x,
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

void sp_netk_fc_backward(const layer *L, const float *W, const float *x, const float *dy,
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
void sp_netk_bn_infer(const layer *L, const float *gamma, const float *beta, const float *stats,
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
void sp_netk_bn_train(const layer *L, const float *gamma, const float *beta, float *stats,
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
void sp_netk_bn_backward(const layer *L, const float *gamma, const float *x, const float *dy,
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

void sp_netk_relu_forward(const float *x, float *y, size_t n)
{
#pragma omp simd
    for (size_t i = 0; i < n; i++)
        y[i] = x[i] > 0 ? x[i] : 0;
}

void sp_netk_relu_backward(const float *restrict y, const float *restrict dy,
                           float *restrict dx, size_t n)
{
#pragma omp simd
    for (size_t i = 0; i < n; i++) {
        float d = dy[i];           /* loaded unconditionally, so the select vectorises */
        dx[i] = y[i] > 0 ? d : 0.0f;
    }
}

/* Inverted dropout with the masks of layer i at step_seed: mask = 0 or 1/(1-q). */
void sp_netk_drop_forward(const layer *L, int i, uint64_t step_seed, const float *x, float *y,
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
void sp_netk_to_internal(const float *src, float *dst, int B, int C, size_t P)
{
    for (int n = 0; n < B; n++)
        for (int c = 0; c < C; c++)
            memcpy(dst + ((size_t)c * B + n) * P, src + ((size_t)n * C + c) * P, P * sizeof *dst);
}

void sp_netk_to_public(const float *src, float *dst, int B, int C, size_t P)
{
    for (int n = 0; n < B; n++)
        for (int c = 0; c < C; c++)
            memcpy(dst + ((size_t)n * C + c) * P, src + ((size_t)c * B + n) * P, P * sizeof *dst);
}
