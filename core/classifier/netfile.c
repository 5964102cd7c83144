/* netfile.c - the cluster classifier's weights file and training checkpoint: encoding,
 * the write through a temporary file, and the reader that checks every field (layout in
 * models/README.md, "Network weights file"; net.h says what it promises). */
#include "net.h"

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
#include "lebuf.h"
#include "netimpl.h"

static const char *const tensor_names[] = {"", "weight", "bias", "bn scale", "bn shift",
                                           "bn running mean", "bn running variance"};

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
    int nt = sp_net_list_tensors(net, ts);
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
    int parsed = sp_net_parse_arch(&a, shape, &e);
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
    net = sp_net_build(&a, &e);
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
    int nt = sp_net_list_tensors(net, ts);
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
                ts[k].layer + 1, sp_net_kind_names[net->layers[ts[k].layer].kind],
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
