#include "dataset.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char magic[8] = {'S', 'P', 'D', 'S', '\r', '\n', '\032', '\n'};

void sp_dataset_init(sp_dataset *d)
{
    memset(d, 0, sizeof *d);
}

void sp_dataset_clear(sp_dataset *d)
{
    free(d->shape);
    free(d->scan);
    free(d->label);
    free(d->split);
    free(d->field);
    sp_dataset_init(d);
}

static size_t cells(int r)
{
    return (size_t)r * (size_t)r * (size_t)r;
}

int sp_dataset_alloc(sp_dataset *d, int resolution, int n, int n_classes, uint64_t seed,
                     sp_error *err)
{
    sp_dataset_init(d);
    if (resolution < 4 || resolution > 256 || n < 0 || n_classes < 1)
        return sp_fail(err, SP_EINVAL, "dataset: resolution %d, %d samples, %d classes",
                       resolution, n, n_classes);
    d->resolution = resolution;
    d->n = n;
    d->n_classes = n_classes;
    d->seed = seed;
    size_t m = (size_t)n + 1;
    d->shape = calloc(m, sizeof *d->shape);
    d->scan = calloc(m, sizeof *d->scan);
    d->label = calloc(m, sizeof *d->label);
    d->split = calloc(m, sizeof *d->split);
    d->field = calloc(m * cells(resolution), 1);
    if (!d->shape || !d->scan || !d->label || !d->split || !d->field) {
        sp_dataset_clear(d);
        return sp_fail(err, SP_ENOMEM, "dataset: no memory for %d samples", n);
    }
    return 0;
}

void sp_dataset_put_field(sp_dataset *d, int i, const float *field)
{
    size_t c = cells(d->resolution);
    int8_t *q = d->field + (size_t)i * c;
    for (size_t k = 0; k < c; k++) {
        float v = fabsf(field[k]) * 127.0f;
        int iv = (int)lrintf(v > 127.0f ? 127.0f : v);
        /* known voxels keep a non-negative code, unknown ones a negative one (at least -1,
         * so an unknown voxel at distance 0 stays unknown) */
        q[k] = (int8_t)(field[c + k] > 0.5f ? iv : -(iv > 0 ? iv : 1));
    }
}

void sp_dataset_expand(const int8_t *q, int resolution, float *input)
{
    size_t c = cells(resolution);
    for (size_t k = 0; k < c; k++) {
        int known = q[k] >= 0;
        input[k] = (float)q[k] / 127.0f;
        input[c + k] = known ? 1.0f : 0.0f;
    }
}

void sp_dataset_get_input(const sp_dataset *d, int i, float *input)
{
    sp_dataset_expand(d->field + (size_t)i * cells(d->resolution), d->resolution, input);
}

static uint64_t id_hash(const char *shape_id)
{
    uint64_t h = 1469598103934665603ull; /* FNV-1a */
    for (const unsigned char *p = (const unsigned char *)shape_id; *p; p++)
        h = (h ^ *p) * 1099511628211ull;
    return h;
}

int sp_dataset_split_of(const char *shape_id)
{
    return (id_hash(shape_id) >> 33) % 5 == 0;
}

int sp_dataset_eval_half(const char *shape_id)
{
    return (int)((id_hash(shape_id) >> 13) & 1);
}

static void le32(unsigned char *b, uint32_t v)
{
    for (int k = 0; k < 4; k++)
        b[k] = (unsigned char)(v >> (8 * k));
}

static uint32_t rd32(const unsigned char *b)
{
    return (uint32_t)b[0] | (uint32_t)b[1] << 8 | (uint32_t)b[2] << 16 | (uint32_t)b[3] << 24;
}

int sp_dataset_write(const sp_dataset *d, const char *path, sp_error *err)
{
    char tmp[1024];
    snprintf(tmp, sizeof tmp, "%.1000s.tmp", path);
    FILE *f = fopen(tmp, "wb");
    if (!f)
        return sp_fail(err, SP_EIO, "%s: %s", tmp, strerror(errno));
    unsigned char h[32];
    memcpy(h, magic, 8);
    le32(h + 8, SP_DATASET_VERSION);
    le32(h + 12, (uint32_t)d->resolution);
    le32(h + 16, (uint32_t)d->n);
    le32(h + 20, (uint32_t)d->n_classes);
    le32(h + 24, (uint32_t)d->seed);
    le32(h + 28, (uint32_t)(d->seed >> 32));
    int ok = fwrite(h, 1, 32, f) == 32;
    size_t c = cells(d->resolution);
    for (int i = 0; ok && i < d->n; i++) {
        unsigned char r[13];
        le32(r, d->shape[i]);
        le32(r + 4, d->scan[i]);
        le32(r + 8, d->label[i]);
        r[12] = d->split[i];
        ok = fwrite(r, 1, 13, f) == 13 && fwrite(d->field + (size_t)i * c, 1, c, f) == c;
    }
    ok &= fclose(f) == 0;
    if (!ok || rename(tmp, path) != 0) {
        remove(tmp);
        return sp_fail(err, SP_EIO, "%s: cannot write: %s", path, strerror(errno));
    }
    return 0;
}

int sp_dataset_read(const char *path, sp_dataset *d, sp_error *err)
{
    sp_dataset_init(d);
    FILE *f = fopen(path, "rb");
    if (!f)
        return sp_fail(err, SP_EIO, "%s: %s", path, strerror(errno));
    unsigned char h[32];
    int rc = 0;
    if (fread(h, 1, 32, f) != 32 || memcmp(h, magic, 8) != 0) {
        rc = sp_fail(err, SP_EFORMAT, "%s: not a scanparse dataset (bad or short header)", path);
        goto done;
    }
    if (rd32(h + 8) != SP_DATASET_VERSION) {
        rc = sp_fail(err, SP_EFORMAT, "%s: dataset version %u, this build reads %d", path,
                     rd32(h + 8), SP_DATASET_VERSION);
        goto done;
    }
    uint64_t seed = rd32(h + 24) | (uint64_t)rd32(h + 28) << 32;
    if ((rc = sp_dataset_alloc(d, (int)rd32(h + 12), (int)rd32(h + 16), (int)rd32(h + 20), seed,
                               err)))
        goto done;
    size_t c = cells(d->resolution);
    for (int i = 0; i < d->n; i++) {
        unsigned char r[13];
        if (fread(r, 1, 13, f) != 13 || fread(d->field + (size_t)i * c, 1, c, f) != c) {
            rc = sp_fail(err, SP_EFORMAT, "%s: truncated in sample %d of %d", path, i, d->n);
            goto done;
        }
        d->shape[i] = rd32(r);
        d->scan[i] = rd32(r + 4);
        d->label[i] = rd32(r + 8);
        d->split[i] = r[12];
        if ((int)d->label[i] >= d->n_classes || d->split[i] > 1) {
            rc = sp_fail(err, SP_EFORMAT, "%s: sample %d: class %u of %d or split %u", path, i,
                         d->label[i], d->n_classes, d->split[i]);
            goto done;
        }
    }
    if (fgetc(f) != EOF)
        rc = sp_fail(err, SP_EFORMAT, "%s: bytes after the last sample", path);
done:
    fclose(f);
    if (rc)
        sp_dataset_clear(d);
    return rc;
}

void sp_dataset_scan_options(const sp_bounds *object, sp_scan_options *so)
{
    sp_scan_options_default(so);
    so->width = SP_SCAN_TRAINING_WIDTH;
    so->height = SP_SCAN_TRAINING_HEIGHT;
    float diag = sp_bounds_diagonal(object);
    /* sigma = k z^2 on the scaled object, times the scale back: k z^2 (D' / D) */
    if (diag > SP_DATASET_SCANNED_DIAG)
        so->noise_k *= SP_DATASET_SCANNED_DIAG / diag;
}
