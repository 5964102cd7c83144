/* net.h - the 3D convolutional network that tells, from a partial scan's distance field
 * alone, which structural clusters it most likely belongs to (paper section 4.1, after the
 * 3D-NIN of Qi et al. 2016): mlpconv blocks (a strided 3D convolution followed by 1x1x1
 * convolutions), fully connected layers with dropout, softmax over the clusters.
 *
 * Owns: sp_net (an architecture and its parameters: weights, biases, batch-norm scales,
 * shifts and running statistics), sp_net_scratch (one caller's activation buffers for
 * inference) and sp_net_train (gradients, Adam moments and the activations a backward pass
 * needs). Promises: no static mutable state, no printing, no exits; file I/O only in the
 * save/load/checkpoint calls; one seed gives one initialisation, and one step seed one set
 * of dropout masks.
 *
 * Threads. sp_net_predict only reads the sp_net; every buffer it writes lives in the
 * caller's sp_net_scratch. Any number of threads may classify with one net at once, each
 * with its own scratch. Training (sp_net_train_*) changes the net it was made for, so a
 * net being trained must not be used for inference by another thread meanwhile.
 *
 * Tensors. Inputs are float arrays in NCDHW order, batch first: sample n, channel c, voxel
 * (d, h, w) is input[(((n * C + c) * D + d) * H + h) * W + w]. Outputs (logits, class
 * probabilities, or whatever the last layer gives) are [batch][n_outputs], the last layer's
 * C x D x H x W flattened in that order. Parameter tensors follow PyTorch's layouts (Conv3d
 * weight [out][in][kd][kh][kw], Linear weight [out][in] with `in` the flattened C,D,H,W of
 * one sample, BatchNorm weight/bias/running_mean/running_var per channel), so weights can
 * be moved to PyTorch and back tensor for tensor. Inside, activations are kept channel
 * first, [C][batch][D][H][W]: every convolution then is one sgemm over the whole batch
 * writing straight into its output, and a channel's batch-norm statistics are contiguous.
 *
 * Determinism. The library's own loops are serial and in a fixed order; dense products go
 * through OpenBLAS's cblas_sgemm, which may use several threads. For a fixed OpenBLAS
 * thread count one seed gives the same bits on every run (the tests check it), but
 * OpenBLAS 0.3.21 forms its sums in another order with another thread count: 1 and 2
 * threads give results equal only to rounding (about 1e-7 relative on a loss, after
 * training steps a few 1e-5 on a weight). Fix OPENBLAS_NUM_THREADS (or call
 * openblas_set_num_threads) where bits must repeat; another OpenBLAS build or CPU kernel
 * may also change the last bits. */
#ifndef SP_NET_H
#define SP_NET_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"

#define SP_NET_SPEC_MAX 1024         /* bytes of an architecture spec, NUL included */
#define SP_NET_MAX_LAYERS 64
#define SP_NET_MAX_CHANNELS 65536    /* of any layer, input included */
#define SP_NET_MAX_SIDE 1024         /* of the input grid, per axis */
#define SP_NET_MAX_PARAMS (1L << 28) /* trainable values */
#define SP_NET_MAX_BATCH 65536
#define SP_NET_META_MAX (1 << 20)    /* bytes of the free-form metadata text */

/* The default architecture for 32^3 distance fields: three mlpconv blocks as in 3D-NIN
 * (convolution 6/2, 5/2, 3/2, each followed by two 1x1x1 convolutions; every convolution
 * followed by batch normalisation and ReLU), then fc 256 with dropout 0.2 and fc K.
 * Grids 32 -> 14 -> 5 -> 2. See models/README.md for its size and speed. */
#define SP_NET_DEFAULT_SPEC                                                       \
    "conv 32 6 2 | bn | relu | conv1 32 | bn | relu | conv1 32 | bn | relu | "    \
    "conv 64 5 2 | bn | relu | conv1 64 | bn | relu | conv1 64 | bn | relu | "    \
    "conv 128 3 2 | bn | relu | conv1 128 | bn | relu | conv1 128 | bn | relu | " \
    "fc 256 | bn | relu | drop 0.2 | fc K"

/* An architecture. The spec is a list of layers separated by '|':
 *
 *   conv C k s [p]   3D convolution, C output channels, cubic kernel k, stride s, zero
 *                    padding p on every side (default 0); output side (in + 2p - k)/s + 1
 *   conv1 C          1x1x1 convolution (a per-voxel linear map of the channels)
 *   fc N             fully connected: all C x D x H x W values of a sample to N outputs
 *                    (the output is N channels of one voxel)
 *   bn               batch normalisation per channel (batch statistics while training,
 *                    running averages, momentum 0.1, for inference; eps 1e-5)
 *   relu             max(0, x)
 *   drop q           inverted dropout: while training each value is zeroed with
 *                    probability q (0 <= q < 1) and the rest scaled by 1/(1-q);
 *                    the identity for inference
 *
 * A count written K stands for n_classes. conv, conv1 and fc have a bias unless the next
 * layer is bn (which would cancel it). The network's outputs are the last layer's values;
 * the classifier ends in "fc K" and sp_net_predict turns them into probabilities. */
typedef struct {
    int in_channels;   /* 1 (distance) or 2 (distance + known/unknown mask), or more */
    int in_size[3];    /* input grid D, H, W */
    int n_classes;     /* substituted for K in spec; 0 when the spec has no K */
    char spec[SP_NET_SPEC_MAX];
} sp_net_arch;

/* Fills a with the default architecture for an in_channels x 32^3 input and n_classes. */
void sp_net_arch_default(sp_net_arch *a, int in_channels, int n_classes);

typedef struct sp_net sp_net;

/* A new network with freshly initialised parameters (He/Kaiming normal weights with
 * standard deviation sqrt(2 / fan_in), zero biases and shifts, unit batch-norm scales,
 * running mean 0 and variance 1), drawn from an sp_rng seeded with seed. Returns NULL with
 * err filled in when the arch is invalid (the message names the spec layer and why). The
 * caller owns the net (free with sp_net_destroy). */
sp_net *sp_net_new(const sp_net_arch *arch, uint64_t seed, sp_error *err);
void sp_net_destroy(sp_net **net);                 /* frees and sets *net = NULL */

const sp_net_arch *sp_net_get_arch(const sp_net *net);
int sp_net_n_inputs(const sp_net *net);            /* floats per sample: C * D * H * W */
int sp_net_n_outputs(const sp_net *net);           /* values per sample the last layer gives */
size_t sp_net_n_params(const sp_net *net);         /* trainable values */
int sp_net_n_layers(const sp_net *net);

/* One layer, for reports and tools. */
typedef struct {
    const char *kind;        /* "conv", "conv1", "fc", "bn", "relu" or "drop" */
    int in_c, in_d, in_h, in_w;
    int out_c, out_d, out_h, out_w;
    int k, stride, pad;      /* conv only (conv1: 1, 1, 0) */
    float drop;              /* drop only */
    int has_bias;            /* conv, conv1, fc: a bias; bn: always 1 (its shift) */
    size_t n_params;         /* trainable values of this layer */
    double macs;             /* multiply-adds per sample in the forward pass */
} sp_net_layer_info;

/* Fills info for layer i (0 <= i < sp_net_n_layers); returns SP_EINVAL when out of range.
 * kind points to a static string. */
int sp_net_layer(const sp_net *net, int i, sp_net_layer_info *info);

/* The trainable parameters, all tensors back to back in layer order (per layer: weight
 * then bias, or bn scale then shift; layouts as above), for training tools and gradient
 * checks. bn running statistics are not among them. Changing them changes
 * the net; do not do so while another thread predicts with it. */
float *sp_net_params(sp_net *net, size_t *n);

/* Free-form text saved with the weights (the trainer records there what the classes are,
 * the data and the settings it trained with). Empty by default. */
const char *sp_net_meta(const sp_net *net);
int sp_net_set_meta(sp_net *net, const char *text, sp_error *err);

/* --- the weights file (layout in models/README.md, "Network weights file") ---------- */

/* Writes the architecture, parameters, batch-norm running statistics and metadata to
 * path, through a temporary file renamed into place: a reader never sees half a file. */
int sp_net_save(const sp_net *net, const char *path, sp_error *err);

/* Reads a weights file (or a training checkpoint, whose optimiser state it skips). A file
 * that loaded passed every check: magic, version, architecture, every tensor's layer, kind
 * and size, finite values, CRC-32. Otherwise NULL, and err names the file, the byte offset
 * and what was wrong. The caller owns the net. */
sp_net *sp_net_load(const char *path, sp_error *err);
/* The same over len bytes at data (not kept); name stands for the path in messages. */
sp_net *sp_net_load_mem(const char *name, const void *data, size_t len, sp_error *err);

/* --- inference ------------------------------------------------------------------------ */

typedef struct sp_net_scratch sp_net_scratch;

/* Buffers for predicting up to max_batch samples at once with net, or with any net whose
 * layers need no more room. One scratch serves one thread at a time. */
sp_net_scratch *sp_net_scratch_new(const sp_net *net, int max_batch, sp_error *err);
void sp_net_scratch_destroy(sp_net_scratch **s);

/* Class probabilities (softmax of the outputs, [batch][n_outputs]) of batch samples in
 * inference mode (batch-norm running statistics, no dropout). input holds batch *
 * sp_net_n_inputs floats (NCDHW). Reads net, writes only s and probs. Returns 0, or
 * SP_EINVAL when batch is not in 1..the scratch's max_batch or s is too small for net. */
int sp_net_predict(const sp_net *net, sp_net_scratch *s, const float *input, int batch,
                   float *probs);

/* The same, with the raw outputs (logits) instead of probabilities. */
int sp_net_forward(const sp_net *net, sp_net_scratch *s, const float *input, int batch,
                   float *outputs);

/* Mean softmax cross-entropy of logits [batch][k] against labels (each in 0..k-1),
 * computed stably (log-sum-exp after subtracting each row's maximum). When not NULL,
 * probs gets the softmax and dlogits the gradient of the mean loss, (p - onehot) / batch.
 * Returns the loss, or NAN (writing nothing) when a label is out of range. */
double sp_net_softmax_ce(const float *logits, const int *labels, int batch, int k,
                         float *probs, float *dlogits);

/* --- training ------------------------------------------------------------------------- */

typedef struct {
    float lr;             /* Adam step size; default 1e-3 */
    float beta1, beta2;   /* moment decay rates; defaults 0.9, 0.999 */
    float eps;            /* default 1e-8 */
    float weight_decay;   /* decoupled (AdamW): each step multiplies conv and fc weights by
                             (1 - lr * weight_decay); biases and bn parameters are not
                             decayed; default 1e-2 (0 = none) */
    float clip_norm;      /* when > 0, the gradient is scaled down to this global L2 norm
                             before each step; default 0 (off) */
    int max_batch;        /* largest batch a forward pass takes; default 32 */
} sp_net_train_options;

void sp_net_train_options_default(sp_net_train_options *o);

typedef struct sp_net_train sp_net_train;

/* A training workspace for net (which it changes, and which must outlive it): gradient
 * buffers (zero), Adam moments (zero, step 0), and the activations of one batch. */
sp_net_train *sp_net_train_new(sp_net *net, const sp_net_train_options *opt, sp_error *err);
void sp_net_train_destroy(sp_net_train **t);

/* Changes the learning rate (for schedules); the other options stay. */
void sp_net_train_set_lr(sp_net_train *t, float lr);

/* Forward pass in training mode: batch statistics in bn layers (whose running averages it
 * updates) and dropout masks drawn from step_seed (one seed, one set of masks). batch is
 * 1..max_batch. The outputs are then at sp_net_train_output. */
int sp_net_train_forward(sp_net_train *t, const float *input, int batch, uint64_t step_seed,
                         sp_error *err);

/* The last forward pass's outputs, [batch][n_outputs]. */
const float *sp_net_train_output(const sp_net_train *t);

/* Backward pass of the last forward pass: given d_output (the loss gradient with respect to
 * the outputs, [batch][n_outputs]), adds the parameter gradients to the gradient buffers
 * (so several passes accumulate) and, when d_input is not NULL, writes the gradient with
 * respect to the input there (NCDHW). Returns SP_EINVAL when no forward pass came first. */
int sp_net_train_backward(sp_net_train *t, const float *d_output, float *d_input,
                          sp_error *err);

/* The accumulated gradients, in the order of sp_net_params. */
const float *sp_net_train_grads(const sp_net_train *t, size_t *n);
void sp_net_train_zero_grad(sp_net_train *t);

/* One Adam (AdamW) step from the accumulated gradients, which it then zeroes. */
void sp_net_train_step(sp_net_train *t);
long sp_net_train_steps(const sp_net_train *t);    /* steps taken so far */

/* The usual step in one call: forward, mean softmax cross-entropy against labels, backward,
 * Adam step. loss and n_correct (argmax == label), when not NULL, describe the batch before
 * the step. Returns SP_EINVAL for a label out of 0..n_outputs-1. */
int sp_net_train_batch(sp_net_train *t, const float *input, const int *labels, int batch,
                       uint64_t step_seed, float *loss, int *n_correct, sp_error *err);

/* The activation buffer after layer i - 1 of the last forward pass (i = 0: the input, i =
 * n_layers: the outputs), in the internal layout [C][batch][D][H][W], *n values. For
 * inspection and for gradient checks (which skip perturbations that flip a ReLU). */
const float *sp_net_train_activation(const sp_net_train *t, int i, size_t *n);

/* A training checkpoint: the weights file with the Adam state (step count, both moments)
 * appended (flag bit 0). sp_net_load reads it as a weights file; sp_net_train_resume reads
 * it back into a workspace whose net has the same architecture, so that training goes on
 * bit for bit as if it had not stopped. */
int sp_net_train_save(const sp_net_train *t, const char *path, sp_error *err);
int sp_net_train_resume(sp_net_train *t, const char *path, sp_error *err);

#endif
