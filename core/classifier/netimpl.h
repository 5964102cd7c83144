/* netimpl.h - the cluster classifier's insides, shared by its four files and by no one
 * else: the layer table and the sp_net and sp_net_train structs, the layer kernels
 * (netlayers.c) that inference (net.c) and training (nettrain.c) both run, and what the
 * weights file (netfile.c) needs of the architecture (net.c). net.h is the public face;
 * nothing outside core/classifier/net*.c includes this header.
 *
 * Owns: the definitions of struct sp_net and struct sp_net_train (whose memory each file's
 * constructor documents) and the internal layout [C][batch][voxels] of activations. */
#ifndef SP_NETIMPL_H
#define SP_NETIMPL_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "net.h"

#define NET_FILE_MAX ((size_t)1 << 32)
#define NET_MAGIC "SPNET\r\n\032"      /* 8 bytes: catches text-mode mangling */
#define NET_VERSION 1u
#define NET_FLAG_OPTIMISER 1u
#define MAX_TENSORS (4 * SP_NET_MAX_LAYERS)

enum { L_CONV, L_CONV1, L_FC, L_BN, L_RELU, L_DROP };
/* "conv", "conv1", ... by kind (net.c). */
extern const char *const sp_net_kind_names[];

/* Tensor kinds as the weights file numbers them. */
enum { T_WEIGHT = 1, T_BIAS = 2, T_BN_SCALE = 3, T_BN_SHIFT = 4, T_BN_MEAN = 5, T_BN_VAR = 6 };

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

/* The training workspace (nettrain.c makes it; netfile.c saves and resumes its Adam state). */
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

/* --- the architecture (net.c) --------------------------------------------------------- */

/* The parameter tensors of net in file order (at most MAX_TENSORS); returns their count. */
int sp_net_list_tensors(const sp_net *net, tensor *t);

/* Parses a's spec into net's layer table and sizes (no allocation); 0, or SP_EINVAL with
 * err naming the spec layer. */
int sp_net_parse_arch(const sp_net_arch *a, sp_net *net, sp_error *err);

/* A net with its arrays allocated; parameters all zero, running variances 1. The caller
 * owns it (sp_net_destroy). */
sp_net *sp_net_build(const sp_net_arch *arch, sp_error *err);

/* --- layer kernels (netlayers.c; activations [C][batch][voxels]) ---------------------- */

/* Floats of the column / transpose buffer, and of the phase buffer, net needs at batch b. */
size_t sp_netk_col_need(const sp_net *net, int b);
size_t sp_netk_phase_need(const sp_net *net, int b);

/* col: a column buffer of sp_netk_col_need floats; ph, dph: phase buffers (used when the
 * stride is over 1). Backward passes add to dW and db and write dx unless it is NULL. */
void sp_netk_conv_forward(const layer *L, const float *W, const float *bias, const float *x,
                          float *y, int B, float *col, float *ph);
void sp_netk_conv_backward(const layer *L, const float *W, const float *x, const float *dy,
                           float *dW, float *db, float *dx, int B, float *col, float *ph,
                           float *dph);
void sp_netk_conv1_forward(const layer *L, const float *W, const float *bias, const float *x,
                           float *y, int B);
void sp_netk_conv1_backward(const layer *L, const float *W, const float *x, const float *dy,
                            float *dW, float *db, float *dx, int B);
void sp_netk_fc_forward(const layer *L, const float *W, const float *bias, const float *x,
                        float *y, int B, float *tmp);
void sp_netk_fc_backward(const layer *L, const float *W, const float *x, const float *dy,
                         float *dW, float *db, float *dx, int B, float *tmp);
void sp_netk_bn_infer(const layer *L, const float *gamma, const float *beta,
                      const float *stats, const float *x, float *y, int B);
void sp_netk_bn_train(const layer *L, const float *gamma, const float *beta, float *stats,
                      const float *x, float *y, int B, float *mean, float *invstd);
void sp_netk_bn_backward(const layer *L, const float *gamma, const float *x, const float *dy,
                         float *dx, const float *mean, const float *invstd, float *dgamma,
                         float *dbeta, int B);
void sp_netk_relu_forward(const float *x, float *y, size_t n);
void sp_netk_relu_backward(const float *restrict y, const float *restrict dy,
                           float *restrict dx, size_t n);
void sp_netk_drop_forward(const layer *L, int i, uint64_t step_seed, const float *x, float *y,
                          float *mask, size_t n);

/* [B][C][P] (public, sample first) <-> [C][B][P] (internal, channel first). */
void sp_netk_to_internal(const float *src, float *dst, int B, int C, size_t P);
void sp_netk_to_public(const float *src, float *dst, int B, int C, size_t P);

#endif
