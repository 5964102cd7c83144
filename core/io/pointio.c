#include "pointio.h"

#include <ctype.h>
#include <errno.h>
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fileio.h"
#include "meshio.h"
#include "textscan.h"
#include "token.h"

/* ---- Coordinates ---------------------------------------------------------------------- */

/* A coordinate: NaN passes (missing depth), infinity and overflow of float do not. */
static int coordinate_ok(double d)
{
    return isnan(d) || (isfinite(d) && fabs(d) <= FLT_MAX);
}

/* ---- Results -------------------------------------------------------------------------- */

void sp_cloud_file_clear(sp_cloud_file *c)
{
    free(c->xyz);
    free(c->label);
    free(c->rgb);
    memset(c, 0, sizeof *c);
}

static const sp_points_options default_options = {0};

/* Counts NaN points and, unless they are kept, drops them; fills in the layout. */
static int finish(const char *path, const sp_points_options *opt, sp_cloud_file *out,
                  sp_error *err)
{
    if (out->n == 0)
        return sp_fail(err, SP_EFORMAT, "%s: no points", path);
    out->n_file = out->n;
    if (out->width == 0) {
        out->width = (uint32_t)out->n;
        out->height = 1;
    }
    size_t k = 0;
    for (size_t i = 0; i < out->n; i++) {
        const float *p = out->xyz + 3 * i;
        int nan = isnan(p[0]) || isnan(p[1]) || isnan(p[2]);
        out->n_nan += (size_t)nan;
        if (nan && !opt->keep_nan)
            continue;
        if (k != i) {
            memcpy(out->xyz + 3 * k, p, 3 * sizeof(float));
            if (out->label)
                out->label[k] = out->label[i];
            if (out->rgb)
                memcpy(out->rgb + 3 * k, out->rgb + 3 * i, 3);
        }
        k++;
    }
    out->n = k;
    return 0;
}

/* xyz triples growing by doubling, up to the point limit. */
static int push_point(sp_cloud_file *c, size_t *cap, const float p[3], const sp_text *t,
                      sp_error *err)
{
    if (c->n == *cap) {
        if (c->n >= SP_POINTIO_MAX_POINTS)
            return sp_text_fail(t, err, SP_ELIMIT, "more than %zu points", SP_POINTIO_MAX_POINTS);
        size_t nc = *cap ? 2 * *cap : 1024;
        if (nc > SP_POINTIO_MAX_POINTS)
            nc = SP_POINTIO_MAX_POINTS;
        float *q = realloc(c->xyz, nc * 3 * sizeof(float));
        if (!q)
            return sp_text_fail(t, err, SP_ENOMEM, "no memory for %zu points", nc);
        c->xyz = q;
        *cap = nc;
    }
    memcpy(c->xyz + 3 * c->n, p, 3 * sizeof(float));
    c->n++;
    return 0;
}

/* x y z from the tokens after q; at least three numbers. */
static int line_xyz(const sp_text *t, const char **q, float p[3], sp_error *err)
{
    const char *ts, *te;
    for (int k = 0; k < 3; k++) {
        double d;
        if (!sp_text_token(t, q, &ts, &te))
            return sp_text_fail(t, err, SP_EFORMAT, "%d values, expected at least 3 (x y z)", k);
        if (sp_tok_double(ts, te, &d))
            return sp_text_fail(t, err, SP_EFORMAT, "coordinate " SP_TOK_FMT " is not a number",
                                SP_TOK_ARG(ts, te));
        if (!coordinate_ok(d))
            return sp_text_fail(t, err, SP_EFORMAT, "coordinate " SP_TOK_FMT " is not a finite "
                                "float", SP_TOK_ARG(ts, te));
        p[k] = (float)d;
    }
    return 0;
}

/* ---- XYZ and OBJ ---------------------------------------------------------------------- */

static int read_text_points(const char *path, const sp_bytes *mem,
                            const sp_points_options *opt, int obj, sp_cloud_file *out,
                            sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    if (!opt)
        opt = &default_options;
    memset(out, 0, sizeof *out);
    size_t len, cap = 0;
    char *buf = sp_text_load(path, mem, SP_POINTIO_MAX_FILE_BYTES, &len, err);
    if (!buf)
        return err->code;
    int rc = sp_text_check(path, buf, 0, len, err);
    sp_text t;
    sp_text_init(&t, path, buf, len, '#');
    t.csv = !obj;
    while (!rc && sp_text_next(&t)) {
        const char *q = t.ls, *ts, *te;
        if (!sp_text_token(&t, &q, &ts, &te))
            continue;
        if (obj) {
            if (!sp_tok_is(ts, te, "v"))
                continue;
        } else {
            q = ts; /* the first token is x */
        }
        float p[3];
        if (!(rc = line_xyz(&t, &q, p, err)))
            rc = push_point(out, &cap, p, &t, err);
    }
    if (!rc)
        rc = finish(path, opt, out, err);
    free(buf);
    if (rc)
        sp_cloud_file_clear(out);
    return rc;
}

int sp_points_read_xyz(const char *path, const sp_points_options *opt, sp_cloud_file *out,
                       sp_error *err)
{
    return read_text_points(path, NULL, opt, 0, out, err);
}

int sp_points_read_obj(const char *path, const sp_points_options *opt, sp_cloud_file *out,
                       sp_error *err)
{
    return read_text_points(path, NULL, opt, 1, out, err);
}

/* ---- PLY -------------------------------------------------------------------------------- */

static int read_ply(const char *path, const sp_bytes *mem, const sp_points_options *opt,
                    sp_cloud_file *out, sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    if (!opt)
        opt = &default_options;
    memset(out, 0, sizeof *out);
    sp_ply p;
    int rc = mem ? sp_ply_read_mem(path, mem->data, mem->len, SP_PLY_ALLOW_NAN, &p, err)
                 : sp_ply_read(path, SP_PLY_ALLOW_NAN, &p, err);
    if (rc)
        return rc;
    out->n = p.n_vertices;
    out->xyz = p.xyz;
    out->label = p.vertex_label;
    out->rgb = p.rgb;
    out->n_label_names = p.n_names;
    memcpy(out->label_names, p.names, sizeof p.names);
    p.xyz = NULL;
    p.vertex_label = NULL;
    p.rgb = NULL;
    sp_ply_clear(&p);
    if ((rc = finish(path, opt, out, err)))
        sp_cloud_file_clear(out);
    return rc;
}

int sp_points_read_ply(const char *path, const sp_points_options *opt, sp_cloud_file *out,
                       sp_error *err)
{
    return read_ply(path, NULL, opt, out, err);
}

/* ---- LZF ------------------------------------------------------------------------------ */

/* Output bytes per input byte of the densest LZF item (a 3-byte back reference of 264). */
#define LZF_MAX_EXPANSION 88

int sp_lzf_decompress(const uint8_t *in, size_t n_in, uint8_t *out, size_t n_out,
                      sp_error *err)
{
    size_t ip = 0, op = 0;
    while (ip < n_in) {
        size_t at = ip;
        unsigned ctrl = in[ip++];
        if (ctrl < 32) {
            /* A literal run of ctrl + 1 bytes. */
            size_t len = ctrl + 1u;
            if (n_in - ip < len)
                return sp_fail(err, SP_EFORMAT, "LZF byte %zu: literal run of %zu bytes, "
                               "the stream holds %zu more", at, len, n_in - ip);
            if (n_out - op < len)
                return sp_fail(err, SP_EFORMAT, "LZF byte %zu: output longer than %zu bytes",
                               at, n_out);
            memcpy(out + op, in + ip, len);
            ip += len;
            op += len;
        } else {
            /* A back reference: length (ctrl >> 5) + 2, 7 meaning "add the next byte";
             * distance ((ctrl & 31) << 8) + next byte + 1. */
            size_t len = ctrl >> 5;
            if (len == 7) {
                if (ip == n_in)
                    return sp_fail(err, SP_EFORMAT, "LZF byte %zu: stream ends inside a back "
                                   "reference", at);
                len += in[ip++];
            }
            if (ip == n_in)
                return sp_fail(err, SP_EFORMAT, "LZF byte %zu: stream ends inside a back "
                               "reference", at);
            size_t back = ((size_t)(ctrl & 31u) << 8) + in[ip++] + 1;
            len += 2;
            if (back > op)
                return sp_fail(err, SP_EFORMAT, "LZF byte %zu: back reference %zu bytes "
                               "before output byte %zu", at, back, op);
            if (n_out - op < len)
                return sp_fail(err, SP_EFORMAT, "LZF byte %zu: output longer than %zu bytes",
                               at, n_out);
            /* Byte by byte: the copy may overlap what it writes (runs). */
            for (size_t k = 0; k < len; k++, op++)
                out[op] = out[op - back];
        }
    }
    if (op != n_out)
        return sp_fail(err, SP_EFORMAT, "LZF stream ends after %zu of %zu bytes", op, n_out);
    return 0;
}

/* ---- PCD ------------------------------------------------------------------------------ */

enum { KW_VERSION, KW_FIELDS, KW_SIZE, KW_TYPE, KW_COUNT, KW_WIDTH, KW_HEIGHT, KW_VIEWPOINT,
       KW_POINTS, KW_DATA, KW_N };
static const char *const pcd_keywords[KW_N] = {"VERSION", "FIELDS", "SIZE", "TYPE", "COUNT",
                                               "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS",
                                               "DATA"};

typedef struct {
    char name[32];
    int size;
    char type;       /* 'F', 'I' or 'U' */
    size_t count;
    size_t offset;   /* bytes before it in a point record */
} pcd_field;

typedef struct {
    int n_fields;
    pcd_field f[SP_PCD_MAX_FIELDS];
    int seen[KW_N];
    long long width, height, points;
    int data;
    size_t point_size, n_values; /* bytes and values per point */
    int ix, iy, iz, irgb, ilabel;
} pcd_header;

/* A list of values on a header line; n must match FIELDS where it is given. */
static int pcd_list(const sp_text *t, const char *q, const pcd_header *h, const char *kw,
                    const char **ts, const char **te, int max, int *n, sp_error *err)
{
    *n = 0;
    while (sp_text_token(t, &q, &ts[*n], &te[*n]))
        if (++*n > max)
            return sp_text_fail(t, err, SP_ELIMIT, "%s has more than %d entries", kw, max);
    if (*n == 0)
        return sp_text_fail(t, err, SP_EFORMAT, "bad header: %s has no entries", kw);
    if (h && *n != h->n_fields)
        return sp_text_fail(t, err, SP_EFORMAT, "bad header: %s has %d entries, FIELDS has %d",
                            kw, *n, h->n_fields);
    return 0;
}

static int pcd_header_read(sp_text *t, pcd_header *h, sp_error *err)
{
    const char *ts[SP_PCD_MAX_FIELDS + 1], *te[SP_PCD_MAX_FIELDS + 1];
    int n, rc;
    h->ix = h->iy = h->iz = h->irgb = h->ilabel = -1;
    for (;;) {
        if (!sp_text_next_content(t))
            return sp_text_fail(t, err, SP_EFORMAT, "truncated header: no DATA line");
        const char *q = t->ls, *ks, *ke;
        sp_text_token(t, &q, &ks, &ke);
        int kw = 0;
        while (kw < KW_N && !sp_tok_is(ks, ke, pcd_keywords[kw]))
            kw++;
        if (kw == KW_N)
            return sp_text_fail(t, err, SP_EFORMAT, "bad header: unknown line " SP_TOK_FMT
                                " (not a PCD file?)", SP_TOK_ARG(ks, ke));
        if (h->seen[kw])
            return sp_text_fail(t, err, SP_EFORMAT, "bad header: second %s line",
                                pcd_keywords[kw]);
        if ((kw == KW_SIZE || kw == KW_TYPE || kw == KW_COUNT) && !h->seen[KW_FIELDS])
            return sp_text_fail(t, err, SP_EFORMAT, "bad header: %s before FIELDS",
                                pcd_keywords[kw]);
        h->seen[kw] = 1;
        switch (kw) {
        case KW_VERSION:
            if ((rc = pcd_list(t, q, NULL, "VERSION", ts, te, 1, &n, err)))
                return rc;
            if (!(sp_tok_is(ts[0], te[0], "0.7") || sp_tok_is(ts[0], te[0], ".7") ||
                  sp_tok_is(ts[0], te[0], "0.6") || sp_tok_is(ts[0], te[0], ".6") ||
                  sp_tok_is(ts[0], te[0], "0.5") || sp_tok_is(ts[0], te[0], ".5")))
                return sp_text_fail(t, err, SP_EFORMAT, "unsupported PCD version " SP_TOK_FMT,
                                    SP_TOK_ARG(ts[0], te[0]));
            break;
        case KW_FIELDS:
            if ((rc = pcd_list(t, q, NULL, "FIELDS", ts, te, SP_PCD_MAX_FIELDS, &n, err)))
                return rc;
            h->n_fields = n;
            for (int i = 0; i < n; i++) {
                pcd_field *f = &h->f[i];
                size_t len = (size_t)(te[i] - ts[i]);
                if (len >= sizeof f->name)
                    return sp_text_fail(t, err, SP_ELIMIT, "field name " SP_TOK_FMT " too long",
                                        SP_TOK_ARG(ts[i], te[i]));
                memcpy(f->name, ts[i], len);
                f->name[len] = '\0';
                f->count = 1;
                int *slot = strcmp(f->name, "x") == 0 ? &h->ix
                            : strcmp(f->name, "y") == 0 ? &h->iy
                            : strcmp(f->name, "z") == 0 ? &h->iz
                            : strcmp(f->name, "rgb") == 0 || strcmp(f->name, "rgba") == 0
                                ? &h->irgb
                            : strcmp(f->name, "label") == 0 ? &h->ilabel : NULL;
                if (slot && *slot >= 0)
                    return sp_text_fail(t, err, SP_EFORMAT, "bad header: field '%s' given twice",
                                        f->name);
                if (slot)
                    *slot = i;
            }
            break;
        case KW_SIZE:
        case KW_COUNT:
            if ((rc = pcd_list(t, q, h, pcd_keywords[kw], ts, te, SP_PCD_MAX_FIELDS, &n, err)))
                return rc;
            for (int i = 0; i < n; i++) {
                long long v;
                long long max = kw == KW_SIZE ? 8 : 1000000;
                if (sp_tok_int(ts[i], te[i], &v) || v < 1 || v > max)
                    return sp_text_fail(t, err, SP_EFORMAT, "bad header: %s of field '%s' is "
                                        SP_TOK_FMT " (1 to %lld allowed)", pcd_keywords[kw],
                                        h->f[i].name, SP_TOK_ARG(ts[i], te[i]), max);
                if (kw == KW_SIZE)
                    h->f[i].size = (int)v;
                else
                    h->f[i].count = (size_t)v;
            }
            break;
        case KW_TYPE:
            if ((rc = pcd_list(t, q, h, "TYPE", ts, te, SP_PCD_MAX_FIELDS, &n, err)))
                return rc;
            for (int i = 0; i < n; i++) {
                if (te[i] - ts[i] != 1 || !strchr("FIU", *ts[i]))
                    return sp_text_fail(t, err, SP_EFORMAT, "bad header: TYPE of field '%s' is "
                                        SP_TOK_FMT ", expected F, I or U", h->f[i].name,
                                        SP_TOK_ARG(ts[i], te[i]));
                h->f[i].type = *ts[i];
            }
            break;
        case KW_WIDTH:
        case KW_HEIGHT:
        case KW_POINTS: {
            long long v;
            if ((rc = pcd_list(t, q, NULL, pcd_keywords[kw], ts, te, 1, &n, err)))
                return rc;
            if (sp_tok_int(ts[0], te[0], &v) || v < 0)
                return sp_text_fail(t, err, SP_EFORMAT, "bad header: %s " SP_TOK_FMT " is not a "
                                    "count", pcd_keywords[kw], SP_TOK_ARG(ts[0], te[0]));
            if ((unsigned long long)v > SP_POINTIO_MAX_POINTS)
                return sp_text_fail(t, err, SP_ELIMIT, "%s %lld, limit %zu", pcd_keywords[kw], v,
                                    SP_POINTIO_MAX_POINTS);
            *(kw == KW_WIDTH ? &h->width : kw == KW_HEIGHT ? &h->height : &h->points) = v;
            break;
        }
        case KW_VIEWPOINT:
            if ((rc = pcd_list(t, q, NULL, "VIEWPOINT", ts, te, 7, &n, err)))
                return rc;
            for (int i = 0; i < n; i++) {
                double d;
                if (sp_tok_double(ts[i], te[i], &d) || !isfinite(d))
                    return sp_text_fail(t, err, SP_EFORMAT, "bad header: VIEWPOINT value "
                                        SP_TOK_FMT " is not a number", SP_TOK_ARG(ts[i], te[i]));
            }
            if (n != 7)
                return sp_text_fail(t, err, SP_EFORMAT, "bad header: VIEWPOINT has %d values, "
                                    "expected 7 (tx ty tz qw qx qy qz)", n);
            break;
        case KW_DATA:
            if ((rc = pcd_list(t, q, NULL, "DATA", ts, te, 1, &n, err)))
                return rc;
            if (sp_tok_is(ts[0], te[0], "ascii"))
                h->data = SP_PCD_ASCII;
            else if (sp_tok_is(ts[0], te[0], "binary"))
                h->data = SP_PCD_BINARY;
            else if (sp_tok_is(ts[0], te[0], "binary_compressed"))
                h->data = SP_PCD_BINARY_COMPRESSED;
            else
                return sp_text_fail(t, err, SP_EFORMAT, "unknown DATA format " SP_TOK_FMT
                                    " (expected ascii, binary or binary_compressed)",
                                    SP_TOK_ARG(ts[0], te[0]));
            goto check;
        }
    }
check:
    for (int kw = KW_FIELDS; kw <= KW_HEIGHT; kw++)
        if (kw != KW_COUNT && !h->seen[kw])
            return sp_text_fail(t, err, SP_EFORMAT, "bad header: no %s line before DATA",
                                pcd_keywords[kw]);
    if (!h->seen[KW_POINTS])
        h->points = h->width * h->height;
    if ((unsigned long long)h->points > SP_POINTIO_MAX_POINTS)
        return sp_text_fail(t, err, SP_ELIMIT, "%lld points, limit %zu", h->points,
                            SP_POINTIO_MAX_POINTS);
    if (h->width * h->height != h->points)
        return sp_text_fail(t, err, SP_EFORMAT, "bad header: POINTS %lld, but WIDTH x HEIGHT = "
                            "%lld x %lld", h->points, h->width, h->height);
    for (int i = 0; i < h->n_fields; i++) {
        pcd_field *f = &h->f[i];
        int ok = f->type == 'F' ? f->size == 4 || f->size == 8
                                : f->size == 1 || f->size == 2 || f->size == 4 || f->size == 8;
        if (!ok)
            return sp_text_fail(t, err, SP_EFORMAT, "bad header: field '%s' has TYPE %c and "
                                "SIZE %d", f->name, f->type, f->size);
        f->offset = h->point_size;
        h->point_size += (size_t)f->size * f->count;
        h->n_values += f->count;
    }
    static const char *const axis[] = {"x", "y", "z"};
    int ixyz[3] = {h->ix, h->iy, h->iz};
    for (int k = 0; k < 3; k++) {
        if (ixyz[k] < 0)
            return sp_text_fail(t, err, SP_EFORMAT, "bad header: no field '%s'", axis[k]);
        if (h->f[ixyz[k]].type != 'F' || h->f[ixyz[k]].count != 1)
            return sp_text_fail(t, err, SP_EFORMAT, "field '%s' must be one float (TYPE F, "
                                "COUNT 1)", axis[k]);
    }
    if (h->irgb >= 0 && (h->f[h->irgb].size != 4 || h->f[h->irgb].count != 1))
        return sp_text_fail(t, err, SP_EFORMAT, "field '%s' must be 4 packed bytes (SIZE 4, "
                            "COUNT 1)", h->f[h->irgb].name);
    if (h->ilabel >= 0 && (h->f[h->ilabel].type == 'F' || h->f[h->ilabel].count != 1))
        return sp_text_fail(t, err, SP_EFORMAT, "field 'label' must be one integer (TYPE I or U, "
                            "COUNT 1)");
    return 0;
}

/* A little-endian value of a field's type, as a double; rgb fields use bits32 instead. */
static double pcd_decode(const uint8_t *p, char type, int size)
{
    uint64_t u = 0;
    for (int i = size - 1; i >= 0; i--)
        u = (u << 8) | p[i];
    if (type == 'F') {
        if (size == 4) {
            uint32_t w = (uint32_t)u;
            float f;
            memcpy(&f, &w, 4);
            return f;
        }
        double d;
        memcpy(&d, &u, 8);
        return d;
    }
    if (type == 'U')
        return (double)u;
    switch (size) {
    case 1: return (int8_t)u;
    case 2: return (int16_t)u;
    case 4: return (int32_t)u;
    default: return (double)(int64_t)u;
    }
}

static uint32_t bits32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static void unpack_rgb(uint32_t u, uint8_t *rgb)
{
    rgb[0] = (uint8_t)(u >> 16);
    rgb[1] = (uint8_t)(u >> 8);
    rgb[2] = (uint8_t)u;
}

static int pcd_alloc(const char *path, const pcd_header *h, sp_cloud_file *out, sp_error *err)
{
    size_t n = (size_t)h->points;
    out->xyz = malloc((n ? n : 1) * 3 * sizeof(float));
    if (h->ilabel >= 0)
        out->label = malloc((n ? n : 1) * sizeof(int32_t));
    if (h->irgb >= 0)
        out->rgb = malloc((n ? n : 1) * 3);
    if (!out->xyz || (h->ilabel >= 0 && !out->label) || (h->irgb >= 0 && !out->rgb))
        return sp_fail(err, SP_ENOMEM, "%s: no memory for %zu points", path, n);
    return 0;
}

/* Label values: integers in int32 range, negative meaning none. */
static int label_ok(double v)
{
    return v <= INT32_MAX && v >= INT32_MIN;
}

static int pcd_ascii(sp_text *t, const pcd_header *h, sp_cloud_file *out, sp_error *err)
{
    size_t n = (size_t)h->points;
    for (size_t i = 0; i < n; i++) {
        if (!sp_text_next_content(t))
            return sp_text_fail(t, err, SP_EFORMAT, "truncated: file ends after %zu of %zu points",
                                i, n);
        const char *q = t->ls, *ts, *te;
        for (int fi = 0; fi < h->n_fields; fi++) {
            const pcd_field *f = &h->f[fi];
            for (size_t c = 0; c < f->count; c++) {
                if (!sp_text_token(t, &q, &ts, &te))
                    return sp_text_fail(t, err, SP_EFORMAT, "point %zu has too few values "
                                        "(missing field '%s'; %zu values per point)", i, f->name,
                                        h->n_values);
                double d = 0;
                long long v = 0;
                int is_int = f->type != 'F';
                if (is_int ? sp_tok_int(ts, te, &v) : sp_tok_double(ts, te, &d))
                    return sp_text_fail(t, err, SP_EFORMAT, "point %zu: field '%s' value "
                                        SP_TOK_FMT " is not %s", i, f->name, SP_TOK_ARG(ts, te),
                                        is_int ? "an integer" : "a number");
                if (fi == h->ix || fi == h->iy || fi == h->iz) {
                    if (!coordinate_ok(d))
                        return sp_text_fail(t, err, SP_EFORMAT, "point %zu: coordinate " SP_TOK_FMT
                                            " is not a finite float", i, SP_TOK_ARG(ts, te));
                    out->xyz[3 * i + (size_t)(fi == h->ix ? 0 : fi == h->iy ? 1 : 2)] =
                        (float)d;
                } else if (fi == h->irgb) {
                    uint32_t u;
                    if (is_int) {
                        u = (uint32_t)v;
                    } else {
                        float fl = (float)d;
                        memcpy(&u, &fl, 4);
                    }
                    unpack_rgb(u, out->rgb + 3 * i);
                } else if (fi == h->ilabel) {
                    if (!label_ok((double)v))
                        return sp_text_fail(t, err, SP_EFORMAT, "point %zu: label %lld out of "
                                            "range", i, v);
                    out->label[i] = v < 0 ? SP_LABEL_NONE : (int32_t)v;
                }
            }
        }
        if (!sp_text_rest_blank(t, q))
            return sp_text_fail(t, err, SP_EFORMAT, "point %zu has more than its %zu values", i,
                                h->n_values);
    }
    if (sp_text_next_content(t))
        return sp_text_fail(t, err, SP_EFORMAT, "extra data after %zu points (POINTS does not "
                            "match the data)", n);
    return 0;
}

/* Point data in memory: field f of point i starts at data + base[f] + i * stride[f]
 * (point by point for binary, column by column for binary_compressed). at names the
 * position in messages: the file offset of data, or "decompressed". */
static int pcd_extract(const char *path, const pcd_header *h, const uint8_t *data,
                       const size_t *base, const size_t *stride, size_t file_off,
                       int compressed, sp_cloud_file *out, sp_error *err)
{
    size_t n = (size_t)h->points;
    const int ixyz[3] = {h->ix, h->iy, h->iz};
    for (size_t i = 0; i < n; i++) {
        for (int k = 0; k < 3; k++) {
            const pcd_field *f = &h->f[ixyz[k]];
            size_t off = base[ixyz[k]] + i * stride[ixyz[k]];
            double d = pcd_decode(data + off, f->type, f->size);
            if (!coordinate_ok(d)) {
                if (compressed)
                    return sp_fail(err, SP_EFORMAT, "%s: point %zu (decompressed byte %zu): "
                                   "coordinate %s = %g is not a finite float", path, i, off,
                                   f->name, d);
                return sp_fail(err, SP_EFORMAT, "%s: byte %zu: point %zu: coordinate %s = %g "
                               "is not a finite float", path, file_off + off, i, f->name, d);
            }
            out->xyz[3 * i + (size_t)k] = (float)d;
        }
        if (h->irgb >= 0)
            unpack_rgb(bits32(data + base[h->irgb] + i * stride[h->irgb]), out->rgb + 3 * i);
        if (h->ilabel >= 0) {
            const pcd_field *f = &h->f[h->ilabel];
            size_t off = base[h->ilabel] + i * stride[h->ilabel];
            double v = pcd_decode(data + off, f->type, f->size);
            if (!label_ok(v))
                return sp_fail(err, SP_EFORMAT, "%s: %s %zu: point %zu: label %.0f out of range",
                               path, compressed ? "decompressed byte" : "byte",
                               compressed ? off : file_off + off, i, v);
            out->label[i] = v < 0 ? SP_LABEL_NONE : (int32_t)v;
        }
    }
    return 0;
}

static int read_pcd(const char *path, const sp_bytes *mem, const sp_points_options *opt,
                    sp_cloud_file *out, sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    if (!opt)
        opt = &default_options;
    memset(out, 0, sizeof *out);
    size_t len;
    char *buf = sp_text_load(path, mem, SP_POINTIO_MAX_FILE_BYTES, &len, err);
    if (!buf)
        return err->code;
    uint8_t *raw = NULL;
    pcd_header *h = calloc(1, sizeof *h);
    int rc = 0;
    if (!h) {
        rc = sp_fail(err, SP_ENOMEM, "%s: no memory for the header", path);
        goto done;
    }
    sp_text t;
    sp_text_init(&t, path, buf, len, '#');
    /* The header is text; only the part before DATA is looked at as lines. */
    if ((rc = pcd_header_read(&t, h, err)))
        goto done;
    size_t n = (size_t)h->points, off = t.pos, avail = len - off;
    out->width = (uint32_t)h->width;
    out->height = (uint32_t)h->height;
    if (n == 0) {
        rc = sp_fail(err, SP_EFORMAT, "%s: no points (POINTS 0)", path);
        goto done;
    }
    if (h->data == SP_PCD_ASCII) {
        /* Each point needs at least two bytes per value ("0 "), so a count the file cannot
         * hold is refused before the allocation. */
        if (n > avail / (2 * h->n_values)) {
            rc = sp_fail(err, SP_EFORMAT, "%s: truncated: %zu points need at least %zu bytes "
                         "of ascii data, %zu follow the header", path, n, 2 * h->n_values * n,
                         avail);
            goto done;
        }
        if ((rc = sp_text_check(path, buf, off, len, err)) || (rc = pcd_alloc(path, h, out, err)) ||
            (rc = pcd_ascii(&t, h, out, err)))
            goto done;
    } else if (h->data == SP_PCD_BINARY) {
        size_t need = n * h->point_size;
        if (avail / h->point_size < n) {
            rc = sp_fail(err, SP_EFORMAT, "%s: byte %zu: truncated: %zu bytes of binary data, "
                         "%zu points of %zu bytes need %zu", path, len, avail, n,
                         h->point_size, need);
            goto done;
        }
        size_t base[SP_PCD_MAX_FIELDS], stride[SP_PCD_MAX_FIELDS];
        for (int i = 0; i < h->n_fields; i++) {
            base[i] = h->f[i].offset;
            stride[i] = h->point_size;
        }
        if ((rc = pcd_alloc(path, h, out, err)) ||
            (rc = pcd_extract(path, h, (const uint8_t *)buf + off, base, stride, off, 0, out,
                              err)))
            goto done;
    } else {
        if (avail < 8) {
            rc = sp_fail(err, SP_EFORMAT, "%s: byte %zu: truncated: no compressed and "
                         "uncompressed sizes after DATA", path, len);
            goto done;
        }
        const uint8_t *d = (const uint8_t *)buf + off;
        size_t csize = bits32(d), usize = bits32(d + 4);
        size_t need = n * h->point_size;
        if (usize != need) {
            rc = sp_fail(err, SP_EFORMAT, "%s: byte %zu: uncompressed size %zu, but %zu points "
                         "of %zu bytes need %zu", path, off + 4, usize, n, h->point_size, need);
            goto done;
        }
        if (csize > avail - 8) {
            rc = sp_fail(err, SP_EFORMAT, "%s: byte %zu: truncated: compressed size %zu, only "
                         "%zu bytes follow", path, off, csize, avail - 8);
            goto done;
        }
        /* LZF's largest item is a 3-byte back reference copying 264 bytes, so a stream
         * expands at most 88 times: refuse a size no stream of csize bytes can give before
         * allocating it (a few bytes of header could otherwise ask for gigabytes). */
        if (usize / LZF_MAX_EXPANSION > csize) {
            rc = sp_fail(err, SP_EFORMAT, "%s: byte %zu: uncompressed size %zu cannot come "
                         "from %zu bytes of LZF data (at most %d times as many)", path, off + 4,
                         usize, csize, LZF_MAX_EXPANSION);
            goto done;
        }
        if (!(raw = malloc(usize))) {
            rc = sp_fail(err, SP_ENOMEM, "%s: no memory for %zu bytes", path, usize);
            goto done;
        }
        if ((rc = sp_lzf_decompress(d + 8, csize, raw, usize, err))) {
            sp_error_prefix(err, "%s: byte %zu: corrupt binary_compressed data: ", path,
                            off + 8);
            goto done;
        }
        size_t base[SP_PCD_MAX_FIELDS], stride[SP_PCD_MAX_FIELDS];
        for (int i = 0; i < h->n_fields; i++) {
            base[i] = n * h->f[i].offset;
            stride[i] = (size_t)h->f[i].size * h->f[i].count;
        }
        if ((rc = pcd_alloc(path, h, out, err)) ||
            (rc = pcd_extract(path, h, raw, base, stride, 0, 1, out, err)))
            goto done;
    }
    out->n = n;
    rc = finish(path, opt, out, err);
done:
    free(raw);
    free(h);
    free(buf);
    if (rc)
        sp_cloud_file_clear(out);
    return rc;
}

int sp_points_read_pcd(const char *path, const sp_points_options *opt, sp_cloud_file *out,
                       sp_error *err)
{
    return read_pcd(path, NULL, opt, out, err);
}

/* ---- Dispatch ------------------------------------------------------------------------- */

static int read_any(const char *path, const sp_bytes *mem, const sp_points_options *opt,
                    sp_cloud_file *out, sp_error *err)
{
    const char *slash = strrchr(path, '/'), *dot = strrchr(path, '.');
    char ext[8] = "";
    if (dot && !(slash && dot < slash) && strlen(dot + 1) < sizeof ext) {
        size_t i = 0;
        for (const char *p = dot + 1; *p; p++)
            ext[i++] = (char)tolower((unsigned char)*p);
        ext[i] = '\0';
    }
    if (strcmp(ext, "ply") == 0)
        return read_ply(path, mem, opt, out, err);
    if (strcmp(ext, "pcd") == 0)
        return read_pcd(path, mem, opt, out, err);
    if (strcmp(ext, "xyz") == 0)
        return read_text_points(path, mem, opt, 0, out, err);
    if (strcmp(ext, "obj") == 0)
        return read_text_points(path, mem, opt, 1, out, err);
    memset(out, 0, sizeof *out);
    return sp_fail(err, SP_EINVAL, "%s: unknown point file extension '%s' (expected .ply, "
                   ".pcd, .xyz or .obj)", path, ext);
}

int sp_points_read(const char *path, const sp_points_options *opt, sp_cloud_file *out,
                   sp_error *err)
{
    return read_any(path, NULL, opt, out, err);
}

int sp_points_read_mem(const char *name, const void *data, size_t len,
                       const sp_points_options *opt, sp_cloud_file *out, sp_error *err)
{
    sp_bytes mem = {.data = data, .len = len};
    return read_any(name, &mem, opt, out, err);
}

/* ---- Writers -------------------------------------------------------------------------- */

void sp_points_label_colour(int32_t label, uint8_t rgb[3])
{
    static const uint8_t palette[16][3] = {
        {31, 119, 180}, {255, 127, 14}, {44, 160, 44},  {214, 39, 40},
        {148, 103, 189}, {140, 86, 75}, {227, 119, 194}, {188, 189, 34},
        {23, 190, 207}, {174, 199, 232}, {255, 187, 120}, {152, 223, 138},
        {255, 152, 150}, {197, 176, 213}, {196, 156, 148}, {219, 219, 141}};
    if (label < 0) {
        rgb[0] = rgb[1] = rgb[2] = 128;
        return;
    }
    memcpy(rgb, palette[label % 16], 3);
}

static int write_points_ply(const char *path, const float *xyz, size_t n,
                            const int32_t *label, const int32_t *part, const uint8_t *rgb,
                            const char *const *names, int n_names,
                            const char *const *part_names, int n_parts, sp_error *err)
{
    uint8_t *colours = NULL;
    int32_t *labels = NULL;
    if (!rgb) {
        colours = malloc((n ? n : 1) * 3);
        if (!colours)
            return sp_fail(err, SP_ENOMEM, "%s: no memory for %zu colours", path, n);
        for (size_t i = 0; i < n; i++)
            sp_points_label_colour(label ? label[i] : SP_LABEL_NONE, colours + 3 * i);
        rgb = colours;
    }
    if (!label) {
        labels = malloc((n ? n : 1) * sizeof(int32_t));
        if (!labels) {
            free(colours);
            return sp_fail(err, SP_ENOMEM, "%s: no memory for %zu labels", path, n);
        }
        for (size_t i = 0; i < n; i++)
            labels[i] = SP_LABEL_NONE;
        label = labels;
    }
    sp_ply_out o = {.xyz = xyz, .n_vertices = n, .rgb = rgb, .vertex_label = label,
                    .names = names, .n_names = n_names, .binary = 1, .vertex_part = part,
                    .part_names = part ? part_names : NULL, .n_part_names = part ? n_parts : 0};
    int rc = sp_ply_write(path, &o, err);
    free(colours);
    free(labels);
    return rc;
}

int sp_points_write_ply(const char *path, const float *xyz, size_t n, const int32_t *label,
                        const uint8_t *rgb, const char *const *names, int n_names,
                        sp_error *err)
{
    return write_points_ply(path, xyz, n, label, NULL, rgb, names, n_names, NULL, 0, err);
}

int sp_points_write_ply_parts(const char *path, const float *xyz, size_t n,
                              const int32_t *label, const int32_t *part,
                              const char *const *names, int n_names,
                              const char *const *part_names, int n_parts, sp_error *err)
{
    return write_points_ply(path, xyz, n, label, part, NULL, names, n_names, part_names,
                            n_parts, err);
}

static void put32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)v;
    p[1] = (uint8_t)(v >> 8);
    p[2] = (uint8_t)(v >> 16);
    p[3] = (uint8_t)(v >> 24);
}

static uint32_t pack_rgb(const uint8_t *c)
{
    return (uint32_t)c[0] << 16 | (uint32_t)c[1] << 8 | c[2];
}

int sp_points_write_pcd(const char *path, const float *xyz, const uint8_t *rgb, size_t n,
                        int data, sp_error *err)
{
    int nf = rgb ? 4 : 3;
    size_t raw_size = n * 4 * (size_t)nf;
    if (n == 0 || n > SP_POINTIO_MAX_POINTS || raw_size > UINT32_MAX / 2)
        return sp_fail(err, SP_EINVAL, "%s: %zu points (1 to %zu, and under 2 GiB of data)",
                       path, n, SP_POINTIO_MAX_POINTS);
    if (data < SP_PCD_ASCII || data > SP_PCD_BINARY_COMPRESSED)
        return sp_fail(err, SP_EINVAL, "%s: unknown PCD data form %d", path, data);
    FILE *f = fopen(path, "wb");
    if (!f)
        return sp_fail(err, SP_EIO, "%s: cannot open for writing: %s", path, strerror(errno));
    static const char *const data_names[] = {"ascii", "binary", "binary_compressed"};
    fprintf(f, "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
               "FIELDS x y z%s\nSIZE 4 4 4%s\nTYPE F F F%s\nCOUNT 1 1 1%s\n"
               "WIDTH %zu\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS %zu\nDATA %s\n",
            rgb ? " rgb" : "", rgb ? " 4" : "", rgb ? " F" : "", rgb ? " 1" : "", n, n,
            data_names[data]);
    int rc = 0;
    if (data == SP_PCD_ASCII) {
        for (size_t i = 0; i < n; i++) {
            const float *p = xyz + 3 * i;
            fprintf(f, "%.9g %.9g %.9g", p[0], p[1], p[2]);
            if (rgb) {
                uint32_t u = pack_rgb(rgb + 3 * i);
                float fl;
                memcpy(&fl, &u, 4);
                fprintf(f, " %.9g", fl);
            }
            fputc('\n', f);
        }
    } else {
        uint8_t *raw = malloc(raw_size);
        uint8_t *lzf = data == SP_PCD_BINARY_COMPRESSED ? malloc(raw_size + raw_size / 32 + 8)
                                                        : NULL;
        if (!raw || (data == SP_PCD_BINARY_COMPRESSED && !lzf)) {
            rc = sp_fail(err, SP_ENOMEM, "%s: no memory for %zu bytes", path, raw_size);
        } else {
            for (size_t i = 0; i < n; i++) {
                for (int k = 0; k < nf; k++) {
                    uint32_t u;
                    if (k < 3)
                        memcpy(&u, xyz + 3 * i + k, 4);
                    else
                        u = pack_rgb(rgb + 3 * i);
                    /* binary: point by point; compressed: field by field. */
                    size_t at = data == SP_PCD_BINARY ? (i * (size_t)nf + (size_t)k) * 4
                                                      : ((size_t)k * n + i) * 4;
                    put32(raw + at, u);
                }
            }
            if (data == SP_PCD_BINARY) {
                fwrite(raw, 1, raw_size, f);
            } else {
                /* Literal runs of up to 32 bytes: control byte run length - 1. */
                size_t c = 8;
                for (size_t i = 0; i < raw_size; i += 32) {
                    size_t run = raw_size - i < 32 ? raw_size - i : 32;
                    lzf[c++] = (uint8_t)(run - 1);
                    memcpy(lzf + c, raw + i, run);
                    c += run;
                }
                put32(lzf, (uint32_t)(c - 8));
                put32(lzf + 4, (uint32_t)raw_size);
                fwrite(lzf, 1, c, f);
            }
        }
        free(raw);
        free(lzf);
    }
    int bad = ferror(f);
    if (fclose(f) != 0)
        bad = 1;
    if (!rc && bad)
        rc = sp_fail(err, SP_EIO, "%s: write failed", path);
    if (rc)
        remove(path);
    return rc;
}
