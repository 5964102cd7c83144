/* ply.c - the PLY codec of meshio.h (ascii, binary little and big endian): the header,
 * the body as sp_ply arrays (vertices, colours, labels, faces as triangle fans), and the
 * writer of sp_ply_out. meshio.c makes meshes of it, pointio.c point clouds. */
#include "meshio.h"

#include <errno.h>
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fileio.h"
#include "textscan.h"
#include "token.h"

enum { PT_NONE, PT_I8, PT_U8, PT_I16, PT_U16, PT_I32, PT_U32, PT_F32, PT_F64 };
static const int pt_size[] = {0, 1, 1, 2, 2, 4, 4, 4, 8};
static const char *const pt_name[] = {"?", "char", "uchar", "short", "ushort", "int", "uint",
                                      "float", "double"};
static const struct {
    const char *name;
    int type;
} pt_names[] = {
    {"char", PT_I8},     {"int8", PT_I8},       {"uchar", PT_U8},   {"uint8", PT_U8},
    {"short", PT_I16},   {"int16", PT_I16},     {"ushort", PT_U16}, {"uint16", PT_U16},
    {"int", PT_I32},     {"int32", PT_I32},     {"uint", PT_U32},   {"uint32", PT_U32},
    {"float", PT_F32},   {"float32", PT_F32},   {"double", PT_F64}, {"float64", PT_F64},
};

static int pt_is_int(int t)
{
    return t >= PT_I8 && t <= PT_U32;
}

static int pt_lookup(const char *ts, const char *te)
{
    for (size_t i = 0; i < sizeof pt_names / sizeof pt_names[0]; i++)
        if (sp_tok_is(ts, te, pt_names[i].name))
            return pt_names[i].type;
    return PT_NONE;
}

enum { ROLE_SKIP, ROLE_X, ROLE_Y, ROLE_Z, ROLE_LABEL, ROLE_R, ROLE_G, ROLE_B, ROLE_INDICES };
enum { EL_OTHER, EL_VERTEX, EL_FACE };
enum { FMT_ASCII, FMT_LE, FMT_BE };

#define PLY_MAX_ELEMENTS 16
#define PLY_MAX_PROPS 32
#define PLY_NAME_MAX 48

typedef struct {
    char name[PLY_NAME_MAX];
    int type;        /* the value type; for a list, the type of its items */
    int count_type;  /* a list's count type; PT_NONE for a scalar */
    int role;
} ply_prop;

typedef struct {
    char name[PLY_NAME_MAX];
    int kind;
    size_t count;
    int n_props;
    ply_prop props[PLY_MAX_PROPS];
} ply_elem;

typedef struct {
    int format;
    int n_elems;
    ply_elem elems[PLY_MAX_ELEMENTS];
} ply_header;

/* Copies a token into a fixed name buffer; -1 when it does not fit. */
static int copy_name(char *dst, size_t cap, const char *ts, const char *te)
{
    size_t n = (size_t)(te - ts);
    if (n >= cap)
        return -1;
    memcpy(dst, ts, n);
    dst[n] = '\0';
    return 0;
}

/* `comment label <value> <name>`: names label value; other comments are just comments. */
static int ply_label_comment(const sp_text *t, const char *q, sp_ply *out, sp_error *err)
{
    const char *ts, *te, *vs, *ve;
    if (!sp_text_token(t, &q, &ts, &te) || !sp_tok_is(ts, te, "label"))
        return 0;
    long long v;
    if (!sp_text_token(t, &q, &vs, &ve) || sp_tok_int(vs, ve, &v))
        return 0;
    const char *s = q, *e = t->le;
    sp_text_trim(&s, &e);
    if (s == e)
        return 0;
    if (v < 0 || v >= SP_MESH_MAX_LABELS)
        return sp_text_fail(t, err, SP_ELIMIT, "label comment: value %lld out of range 0..%d", v,
                            SP_MESH_MAX_LABELS - 1);
    if (out->names[v][0])
        return sp_text_fail(t, err, SP_EFORMAT, "label comment: value %lld named twice", v);
    if (copy_name(out->names[v], SP_LABEL_NAME_MAX, s, e))
        return sp_text_fail(t, err, SP_ELIMIT, "label comment: name of %zu characters, limit %d",
                            (size_t)(e - s), SP_LABEL_NAME_MAX - 1);
    if (v + 1 > out->n_names)
        out->n_names = (int)v + 1;
    return 0;
}

/* Gives each property its role and checks the types of the ones that are read. */
static int ply_roles(const sp_text *t, ply_elem *el, sp_error *err)
{
    static const struct {
        const char *name;
        int role;
    } vroles[] = {{"x", ROLE_X},           {"y", ROLE_Y},           {"z", ROLE_Z},
                  {"label", ROLE_LABEL},   {"red", ROLE_R},         {"green", ROLE_G},
                  {"blue", ROLE_B},        {"diffuse_red", ROLE_R}, {"diffuse_green", ROLE_G},
                  {"diffuse_blue", ROLE_B}};
    ply_prop *p = &el->props[el->n_props - 1];
    p->role = ROLE_SKIP;
    if (el->kind == EL_VERTEX) {
        for (size_t i = 0; i < sizeof vroles / sizeof vroles[0]; i++)
            if (strcmp(p->name, vroles[i].name) == 0)
                p->role = vroles[i].role;
        if (p->role != ROLE_SKIP && p->count_type != PT_NONE)
            return sp_text_fail(t, err, SP_EFORMAT, "vertex property '%s' is a list", p->name);
    } else if (el->kind == EL_FACE) {
        if (strcmp(p->name, "vertex_indices") == 0 || strcmp(p->name, "vertex_index") == 0) {
            if (p->count_type == PT_NONE)
                return sp_text_fail(t, err, SP_EFORMAT, "face property '%s' is not a list",
                                    p->name);
            if (!pt_is_int(p->type))
                return sp_text_fail(t, err, SP_EFORMAT,
                                    "face property '%s' has %s indices, expected an integer type",
                                    p->name, pt_name[p->type]);
            p->role = ROLE_INDICES;
        } else if (strcmp(p->name, "label") == 0) {
            if (p->count_type != PT_NONE)
                return sp_text_fail(t, err, SP_EFORMAT, "face property 'label' is a list");
            p->role = ROLE_LABEL;
        }
    }
    if (p->role == ROLE_LABEL && !pt_is_int(p->type))
        return sp_text_fail(t, err, SP_EFORMAT,
                            "property 'label' has type %s, expected an integer type",
                            pt_name[p->type]);
    for (int i = 0; i + 1 < el->n_props; i++)
        if (p->role != ROLE_SKIP && el->props[i].role == p->role)
            return sp_text_fail(t, err, SP_EFORMAT, "%s property '%s' given twice", el->name,
                                p->name);
    return 0;
}

/* Parses the header up to end_header; *body gets the offset of the first body byte. */
static int ply_header_read(sp_text *t, ply_header *h, sp_ply *out, size_t *body, sp_error *err)
{
    const char *q, *ts, *te;
    int seen_format = 0;
    if (!sp_text_next(t) || (q = t->ls, !sp_text_token(t, &q, &ts, &te)) ||
        !sp_tok_is(ts, te, "ply") || !sp_text_rest_blank(t, q))
        return sp_fail(err, SP_EFORMAT, "%s:1: bad header: not a PLY file (first line is not "
                       "'ply')", t->path);
    for (;;) {
        if (!sp_text_next(t))
            return sp_text_fail(t, err, SP_EFORMAT, "truncated header: no end_header line");
        q = t->ls;
        if (!sp_text_token(t, &q, &ts, &te))
            continue;
        if (sp_tok_is(ts, te, "end_header")) {
            *body = t->pos;
            break;
        } else if (sp_tok_is(ts, te, "comment")) {
            int rc = ply_label_comment(t, q, out, err);
            if (rc)
                return rc;
        } else if (sp_tok_is(ts, te, "obj_info")) {
            continue;
        } else if (sp_tok_is(ts, te, "format")) {
            const char *vs, *ve;
            if (seen_format)
                return sp_text_fail(t, err, SP_EFORMAT, "bad header: second format line");
            if (!sp_text_token(t, &q, &ts, &te))
                return sp_text_fail(t, err, SP_EFORMAT, "bad header: format line names no format");
            if (sp_tok_is(ts, te, "ascii"))
                h->format = FMT_ASCII;
            else if (sp_tok_is(ts, te, "binary_little_endian"))
                h->format = FMT_LE;
            else if (sp_tok_is(ts, te, "binary_big_endian"))
                h->format = FMT_BE;
            else
                return sp_text_fail(t, err, SP_EFORMAT, "unknown format " SP_TOK_FMT,
                                    SP_TOK_ARG(ts, te));
            if (!sp_text_token(t, &q, &vs, &ve) ||
                !(sp_tok_is(vs, ve, "1.0") || sp_tok_is(vs, ve, "1")))
                return sp_text_fail(t, err, SP_EFORMAT, "bad header: PLY version is not 1.0");
            seen_format = 1;
        } else if (sp_tok_is(ts, te, "element")) {
            if (h->n_elems == PLY_MAX_ELEMENTS)
                return sp_text_fail(t, err, SP_ELIMIT, "more than %d elements", PLY_MAX_ELEMENTS);
            ply_elem *el = &h->elems[h->n_elems];
            memset(el, 0, sizeof *el);
            const char *cs, *ce;
            long long n;
            if (!sp_text_token(t, &q, &ts, &te) || !sp_text_token(t, &q, &cs, &ce) ||
                !sp_text_rest_blank(t, q))
                return sp_text_fail(t, err, SP_EFORMAT,
                                    "bad header: element line is not 'element <name> <count>'");
            if (copy_name(el->name, sizeof el->name, ts, te))
                return sp_text_fail(t, err, SP_ELIMIT, "element name longer than %d characters",
                                    PLY_NAME_MAX - 1);
            if (sp_tok_int(cs, ce, &n) || n < 0)
                return sp_text_fail(t, err, SP_EFORMAT, "element '%s': count " SP_TOK_FMT
                                    " is not a count", el->name, SP_TOK_ARG(cs, ce));
            el->kind = strcmp(el->name, "vertex") == 0 ? EL_VERTEX
                       : strcmp(el->name, "face") == 0 ? EL_FACE : EL_OTHER;
            for (int i = 0; i < h->n_elems; i++)
                if (el->kind != EL_OTHER && h->elems[i].kind == el->kind)
                    return sp_text_fail(t, err, SP_EFORMAT, "bad header: second '%s' element",
                                        el->name);
            size_t limit = el->kind == EL_VERTEX ? SP_MESHIO_MAX_VERTICES
                                                 : SP_MESHIO_MAX_TRIANGLES;
            if ((unsigned long long)n > limit)
                return sp_text_fail(t, err, SP_ELIMIT, "element '%s' has %lld items, limit %zu",
                                    el->name, n, limit);
            el->count = (size_t)n;
            h->n_elems++;
        } else if (sp_tok_is(ts, te, "property")) {
            if (h->n_elems == 0)
                return sp_text_fail(t, err, SP_EFORMAT, "bad header: property before any element");
            ply_elem *el = &h->elems[h->n_elems - 1];
            if (el->n_props == PLY_MAX_PROPS)
                return sp_text_fail(t, err, SP_ELIMIT, "element '%s' has more than %d properties",
                                    el->name, PLY_MAX_PROPS);
            ply_prop *p = &el->props[el->n_props];
            memset(p, 0, sizeof *p);
            if (!sp_text_token(t, &q, &ts, &te))
                return sp_text_fail(t, err, SP_EFORMAT, "bad header: property line is empty");
            if (sp_tok_is(ts, te, "list")) {
                if (!sp_text_token(t, &q, &ts, &te))
                    return sp_text_fail(t, err, SP_EFORMAT, "bad header: list without types");
                if (!(p->count_type = pt_lookup(ts, te)))
                    return sp_text_fail(t, err, SP_EFORMAT, "unknown property type " SP_TOK_FMT,
                                        SP_TOK_ARG(ts, te));
                if (!pt_is_int(p->count_type))
                    return sp_text_fail(t, err, SP_EFORMAT, "list count type " SP_TOK_FMT
                                        " is not an integer type", SP_TOK_ARG(ts, te));
                if (!sp_text_token(t, &q, &ts, &te))
                    return sp_text_fail(t, err, SP_EFORMAT, "bad header: list without item type");
            }
            if (!(p->type = pt_lookup(ts, te)))
                return sp_text_fail(t, err, SP_EFORMAT, "unknown property type " SP_TOK_FMT,
                                    SP_TOK_ARG(ts, te));
            if (!sp_text_token(t, &q, &ts, &te) || !sp_text_rest_blank(t, q))
                return sp_text_fail(t, err, SP_EFORMAT,
                                    "bad header: property line is not '<type> <name>'");
            if (copy_name(p->name, sizeof p->name, ts, te))
                return sp_text_fail(t, err, SP_ELIMIT, "property name longer than %d characters",
                                    PLY_NAME_MAX - 1);
            el->n_props++;
            int rc = ply_roles(t, el, err);
            if (rc)
                return rc;
        } else {
            return sp_text_fail(t, err, SP_EFORMAT, "bad header: unknown line " SP_TOK_FMT,
                                SP_TOK_ARG(ts, te));
        }
    }
    if (!seen_format)
        return sp_text_fail(t, err, SP_EFORMAT, "bad header: no format line");
    return 0;
}

/* Where the body is read from: bytes (binary) or lines of tokens (ascii). */
typedef struct {
    const char *path;
    int format;
    const unsigned char *buf;
    size_t len, pos;   /* binary */
    sp_text t;            /* ascii */
    const char *q;
    size_t mark;       /* binary: the offset errors report */
} ply_src;

static int src_fail(const ply_src *s, sp_error *err, int code, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static int src_fail(const ply_src *s, sp_error *err, int code, const char *fmt, ...)
{
    char msg[256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (s->format == FMT_ASCII)
        return sp_fail(err, code, "%s:%zu: %s", s->path, s->t.line, msg);
    return sp_fail(err, code, "%s: byte %zu: %s", s->path, s->mark, msg);
}

static double decode(const unsigned char *p, int type, int big)
{
    unsigned char b[8];
    int n = pt_size[type];
    for (int i = 0; i < n; i++)
        b[i] = big ? p[n - 1 - i] : p[i];
    uint64_t u = 0;
    for (int i = n - 1; i >= 0; i--)
        u = (u << 8) | b[i];
    switch (type) {
    case PT_I8: return (double)(int8_t)u;
    case PT_U8: return (double)(uint8_t)u;
    case PT_I16: return (double)(int16_t)u;
    case PT_U16: return (double)(uint16_t)u;
    case PT_I32: return (double)(int32_t)u;
    case PT_U32: return (double)(uint32_t)u;
    case PT_F32: {
        uint32_t w = (uint32_t)u;
        float f;
        memcpy(&f, &w, 4);
        return f;
    }
    default: {
        double d;
        memcpy(&d, &u, 8);
        return d;
    }
    }
}

static const double pt_min[] = {0, -128, 0, -32768, 0, -2147483648.0, 0, 0, 0};
static const double pt_max[] = {0, 127, 255, 32767, 65535, 2147483647.0, 4294967295.0, 0, 0};

/* The next value of the given type. what/item say where, for messages. */
static int src_value(ply_src *s, int type, double *v, const ply_elem *el, size_t item,
                     const char *prop, sp_error *err)
{
    if (s->format != FMT_ASCII) {
        s->mark = s->pos;
        if (s->len - s->pos < (size_t)pt_size[type])
            return src_fail(s, err, SP_EFORMAT, "truncated: file ends in %s %zu of %zu "
                            "(property '%s')", el->name, item, el->count, prop);
        *v = decode(s->buf + s->pos, type, s->format == FMT_BE);
        s->pos += (size_t)pt_size[type];
        return 0;
    }
    const char *ts, *te;
    if (!sp_text_token(&s->t, &s->q, &ts, &te))
        return src_fail(s, err, SP_EFORMAT, "%s %zu has too few values (missing '%s')",
                        el->name, item, prop);
    if (pt_is_int(type)) {
        long long i;
        if (sp_tok_int(ts, te, &i))
            return src_fail(s, err, SP_EFORMAT, "%s %zu: '%s' value " SP_TOK_FMT
                            " is not an integer", el->name, item, prop, SP_TOK_ARG(ts, te));
        if ((double)i < pt_min[type] || (double)i > pt_max[type])
            return src_fail(s, err, SP_EFORMAT, "%s %zu: '%s' value %lld out of range for %s",
                            el->name, item, prop, i, pt_name[type]);
        *v = (double)i;
    } else if (sp_tok_double(ts, te, v)) {
        return src_fail(s, err, SP_EFORMAT, "%s %zu: '%s' value " SP_TOK_FMT " is not a number",
                        el->name, item, prop, SP_TOK_ARG(ts, te));
    }
    return 0;
}

static int src_item_begin(ply_src *s, const ply_elem *el, size_t item, sp_error *err)
{
    if (s->format != FMT_ASCII) {
        s->mark = s->pos;
        return 0;
    }
    if (!sp_text_next_content(&s->t))
        return src_fail(s, err, SP_EFORMAT, "truncated: file ends before %s %zu of %zu",
                        el->name, item, el->count);
    s->q = s->t.ls;
    return 0;
}

static int src_item_end(ply_src *s, const ply_elem *el, size_t item, sp_error *err)
{
    if (s->format == FMT_ASCII && !sp_text_rest_blank(&s->t, s->q))
        return src_fail(s, err, SP_EFORMAT, "%s %zu has more values than its %d properties",
                        el->name, item, el->n_props);
    return 0;
}

static uint8_t colour_byte(double v, int type)
{
    if (!pt_is_int(type))
        v *= 255.0;
    if (!(v > 0))
        return 0;
    return v >= 255 ? 255 : (uint8_t)(v + (pt_is_int(type) ? 0 : 0.5));
}

/* A label value: any integer type, negative meaning none. */
static int label_value(const ply_src *s, double v, const ply_elem *el, size_t item,
                       int32_t *out, sp_error *err)
{
    if (v > INT32_MAX)
        return src_fail(s, err, SP_EFORMAT, "%s %zu: label %.0f out of range", el->name, item,
                        v);
    *out = v < 0 ? SP_LABEL_NONE : (int32_t)v;
    return 0;
}

/* Majority label of a polygon's corners, ties to the earliest corner. */
static int32_t majority(const int32_t *vl, const uint32_t *c, int k)
{
    int best = 0, best_n = 0;
    for (int i = 0; i < k; i++) {
        int n = 0;
        for (int j = 0; j < k; j++)
            n += vl[c[j]] == vl[c[i]];
        if (n > best_n) {
            best_n = n;
            best = i;
        }
    }
    return vl[c[best]];
}

void sp_ply_clear(sp_ply *p)
{
    free(p->xyz);
    free(p->vertex_label);
    free(p->rgb);
    free(p->tri);
    free(p->face_label);
    memset(p, 0, sizeof *p);
}

static int ply_body(ply_src *s, const ply_header *h, int flags, sp_ply *out, sp_error *err)
{
    size_t remaining = s->format == FMT_ASCII ? s->t.len - s->t.pos : s->len - s->pos;
    size_t need = 0; /* the least number of bytes the elements so far take */
    const ply_elem *vel = NULL, *fel = NULL;
    for (int e = 0; e < h->n_elems; e++) {
        const ply_elem *el = &h->elems[e];
        if (el->kind == EL_VERTEX)
            vel = el;
        if (el->kind == EL_FACE && (flags & SP_PLY_FACES))
            fel = el;
        /* Every item takes at least one byte per property (ascii: two), so a count the
         * rest of the file cannot hold is refused before anything is allocated for it. */
        size_t min = 0;
        for (int i = 0; i < el->n_props; i++) {
            int t = el->props[i].count_type ? el->props[i].count_type : el->props[i].type;
            min += s->format == FMT_ASCII ? 2 : (size_t)pt_size[t];
        }
        if (el->count > 0 && min == 0)
            return sp_fail(err, SP_EFORMAT, "%s: bad header: element '%s' has no properties",
                           s->path, el->name);
        if (el->count > 0 && el->count > (remaining - need) / min) {
            s->mark = s->pos + need;
            return src_fail(s, err, SP_EFORMAT, "truncated: element '%s' of %zu items needs "
                            "at least %zu bytes, %zu are left after the header and the "
                            "elements before it", el->name, el->count, el->count * min,
                            remaining - need);
        }
        need += el->count * min;
    }
    if (!vel)
        return sp_fail(err, SP_EFORMAT, "%s: bad header: no vertex element", s->path);
    int has[ROLE_INDICES + 1] = {0};
    for (int i = 0; i < vel->n_props; i++)
        has[vel->props[i].role] = 1;
    static const char *const axis[] = {"x", "y", "z"};
    for (int k = 0; k < 3; k++)
        if (!has[ROLE_X + k])
            return sp_fail(err, SP_EFORMAT, "%s: bad header: vertex element has no '%s' "
                           "property", s->path, axis[k]);
    int face_has_label = 0;
    if (fel) {
        int ok = 0;
        for (int i = 0; i < fel->n_props; i++) {
            ok |= fel->props[i].role == ROLE_INDICES;
            face_has_label |= fel->props[i].role == ROLE_LABEL;
        }
        if (!ok)
            return sp_fail(err, SP_EFORMAT, "%s: bad header: face element has no "
                           "vertex_indices list", s->path);
    }
    size_t nv = vel->count;
    out->n_vertices = nv;
    out->xyz = malloc((nv ? nv : 1) * 3 * sizeof(float));
    if (has[ROLE_LABEL])
        out->vertex_label = malloc((nv ? nv : 1) * sizeof(int32_t));
    int has_rgb = has[ROLE_R] || has[ROLE_G] || has[ROLE_B];
    if (has_rgb)
        out->rgb = calloc(nv ? nv : 1, 3);
    if (!out->xyz || (has[ROLE_LABEL] && !out->vertex_label) || (has_rgb && !out->rgb))
        return sp_fail(err, SP_ENOMEM, "%s: no memory for %zu vertices", s->path, nv);
    size_t cap_tri = 0;
    uint8_t *fan_start = NULL; /* which triangles start a polygon, for vertex-label majority */
    int derive = fel && !face_has_label && out->vertex_label;
    if (fel) {
        cap_tri = fel->count ? fel->count : 1;
        out->tri = malloc(cap_tri * 3 * sizeof(uint32_t));
        if (face_has_label || derive)
            out->face_label = malloc(cap_tri * sizeof(int32_t));
        if (derive)
            fan_start = malloc(cap_tri);
        if (!out->tri || ((face_has_label || derive) && !out->face_label) ||
            (derive && !fan_start)) {
            free(fan_start);
            return sp_fail(err, SP_ENOMEM, "%s: no memory for %zu faces", s->path, fel->count);
        }
    }
    int rc = 0;
    uint32_t corner[SP_MESHIO_MAX_CORNERS];
    for (int e = 0; e < h->n_elems; e++) {
        const ply_elem *el = &h->elems[e];
        int kind = el == vel ? EL_VERTEX : el == fel ? EL_FACE : EL_OTHER;
        for (size_t item = 0; item < el->count; item++) {
            if ((rc = src_item_begin(s, el, item, err)))
                goto done;
            size_t item_at = s->pos;
            double xyz[3] = {0, 0, 0};
            int32_t label = SP_LABEL_NONE;
            int k = 0;
            for (int pi = 0; pi < el->n_props; pi++) {
                const ply_prop *p = &el->props[pi];
                double v;
                if (p->count_type == PT_NONE) {
                    if ((rc = src_value(s, p->type, &v, el, item, p->name, err)))
                        goto done;
                    if (kind == EL_OTHER || p->role == ROLE_SKIP)
                        continue;
                    if (p->role <= ROLE_Z)
                        xyz[p->role - ROLE_X] = v;
                    else if (p->role == ROLE_LABEL && (rc = label_value(s, v, el, item, &label,
                                                                        err)))
                        goto done;
                    else if (p->role >= ROLE_R && p->role <= ROLE_B)
                        out->rgb[3 * item + (size_t)(p->role - ROLE_R)] = colour_byte(v, p->type);
                    continue;
                }
                double cnt;
                if ((rc = src_value(s, p->count_type, &cnt, el, item, p->name, err)))
                    goto done;
                int use = kind == EL_FACE && p->role == ROLE_INDICES;
                if (cnt < 0 || (use && (cnt < 3 || cnt > SP_MESHIO_MAX_CORNERS))) {
                    rc = src_fail(s, err, cnt > SP_MESHIO_MAX_CORNERS ? SP_ELIMIT : SP_EFORMAT,
                                  "%s %zu: list '%s' has %.0f items%s", el->name, item,
                                  p->name, cnt, use ? " (3 to 1024 corners allowed)" : "");
                    goto done;
                }
                for (long long j = 0; j < (long long)cnt; j++) {
                    if ((rc = src_value(s, p->type, &v, el, item, p->name, err)))
                        goto done;
                    if (!use)
                        continue;
                    if (v < 0 || v >= (double)nv) {
                        rc = src_fail(s, err, SP_EFORMAT, "face %zu: index %.0f out of range "
                                      "(%zu vertices)", item, v, nv);
                        goto done;
                    }
                    corner[j] = (uint32_t)v;
                }
                if (use)
                    k = (int)cnt;
            }
            if ((rc = src_item_end(s, el, item, err)))
                goto done;
            if (kind == EL_VERTEX) {
                int nan = 0;
                for (int a = 0; a < 3; a++) {
                    if (isnan(xyz[a]) && (flags & SP_PLY_ALLOW_NAN)) {
                        nan = 1;
                    } else if (!isfinite(xyz[a]) || fabs(xyz[a]) > FLT_MAX) {
                        s->mark = item_at;
                        rc = src_fail(s, err, SP_EFORMAT, "vertex %zu has a non-finite "
                                      "coordinate (%s = %g)", item, axis[a], xyz[a]);
                        goto done;
                    }
                    out->xyz[3 * item + (size_t)a] = (float)xyz[a];
                }
                out->n_nan += (size_t)nan;
                if (out->vertex_label)
                    out->vertex_label[item] = label;
            } else if (kind == EL_FACE) {
                if (out->n_triangles + (size_t)(k - 2) > SP_MESHIO_MAX_TRIANGLES) {
                    rc = src_fail(s, err, SP_ELIMIT, "more than %zu triangles",
                                  SP_MESHIO_MAX_TRIANGLES);
                    goto done;
                }
                if (out->n_triangles + (size_t)(k - 2) > cap_tri) {
                    size_t c = 2 * cap_tri + (size_t)k;
                    uint32_t *nt = realloc(out->tri, c * 3 * sizeof(uint32_t));
                    if (nt)
                        out->tri = nt;
                    int32_t *nl = out->face_label ? realloc(out->face_label, c * sizeof(int32_t))
                                                  : NULL;
                    if (nl)
                        out->face_label = nl;
                    uint8_t *nf = fan_start ? realloc(fan_start, c) : NULL;
                    if (nf)
                        fan_start = nf;
                    if (!nt || (out->face_label && !nl) || (fan_start && !nf)) {
                        rc = src_fail(s, err, SP_ENOMEM, "no memory for %zu triangles", c);
                        goto done;
                    }
                    cap_tri = c;
                }
                for (int j = 1; j + 1 < k; j++) {
                    uint32_t *t3 = out->tri + 3 * out->n_triangles;
                    t3[0] = corner[0];
                    t3[1] = corner[j];
                    t3[2] = corner[j + 1];
                    if (face_has_label)
                        out->face_label[out->n_triangles] = label;
                    if (fan_start)
                        fan_start[out->n_triangles] = j == 1;
                    out->n_triangles++;
                }
            }
        }
    }
    if (s->format == FMT_ASCII ? sp_text_next_content(&s->t) : s->pos < s->len) {
        s->mark = s->pos;
        rc = src_fail(s, err, SP_EFORMAT, "extra data after the last element (%zu bytes; "
                      "do the header's counts match?)",
                      s->format == FMT_ASCII ? (size_t)(s->t.len - (size_t)(s->t.ls - s->t.buf))
                                             : s->len - s->pos);
        goto done;
    }
    if (derive) {
        /* Rebuild each polygon from its fan (corners 0, 1, 2 of the first triangle, then
         * the third corner of each following one) and give all its triangles one label. */
        for (size_t i = 0; i < out->n_triangles;) {
            size_t j = i + 1;
            while (j < out->n_triangles && !fan_start[j])
                j++;
            int k = 0;
            corner[k++] = out->tri[3 * i];
            corner[k++] = out->tri[3 * i + 1];
            for (size_t m = i; m < j; m++)
                corner[k++] = out->tri[3 * m + 2];
            int32_t l = majority(out->vertex_label, corner, k);
            for (size_t m = i; m < j; m++)
                out->face_label[m] = l;
            i = j;
        }
    }
done:
    free(fan_start);
    return rc;
}

static int ply_read(const char *path, const sp_bytes *mem, int flags, sp_ply *out,
                    sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    memset(out, 0, sizeof *out);
    size_t len;
    char *buf = sp_text_load(path, mem, SP_MESHIO_MAX_FILE_BYTES, &len, err);
    if (!buf)
        return err->code;
    int rc = 0;
    ply_header *h = calloc(1, sizeof *h);
    if (!h) {
        rc = sp_fail(err, SP_ENOMEM, "%s: no memory for the header", path);
        goto fail;
    }
    ply_src s;
    memset(&s, 0, sizeof s);
    s.path = path;
    sp_text_init(&s.t, path, buf, len, 0);
    size_t body = 0;
    /* The header is text even in a binary file: only look up to its end, so that the
     * binary body is never taken for lines. */
    if ((rc = ply_header_read(&s.t, h, out, &body, err)))
        goto fail;
    s.format = h->format;
    s.buf = (const unsigned char *)buf;
    s.len = len;
    s.pos = body;
    if (s.format == FMT_ASCII) {
        const char *nul = memchr(buf + body, '\0', len - body);
        if (nul) {
            rc = sp_fail(err, SP_EFORMAT, "%s: byte %zu: NUL byte in an ascii PLY body", path,
                         (size_t)(nul - buf));
            goto fail;
        }
    }
    if ((rc = ply_body(&s, h, flags, out, err)))
        goto fail;
    free(h);
    free(buf);
    return 0;
fail:
    free(h);
    free(buf);
    sp_ply_clear(out);
    return rc;
}

int sp_ply_read(const char *path, int flags, sp_ply *out, sp_error *err)
{
    return ply_read(path, NULL, flags, out, err);
}

int sp_ply_read_mem(const char *name, const void *data, size_t len, int flags, sp_ply *out,
                    sp_error *err)
{
    sp_bytes mem = {.data = data, .len = len};
    return ply_read(name, &mem, flags, out, err);
}

/* ---- Writer ------------------------------------------------------------------------- */

static void put32(unsigned char *p, uint32_t v)
{
    p[0] = (unsigned char)v;
    p[1] = (unsigned char)(v >> 8);
    p[2] = (unsigned char)(v >> 16);
    p[3] = (unsigned char)(v >> 24);
}

static void put_f32(unsigned char *p, float x)
{
    uint32_t u;
    memcpy(&u, &x, 4);
    put32(p, u);
}

int sp_ply_write(const char *path, const sp_ply_out *p, sp_error *err)
{
    for (int i = 0; i < p->n_names; i++) {
        const char *nm = p->names[i];
        if (!nm || !*nm)
            continue;
        if (strpbrk(nm, "\n\r") || strlen(nm) >= SP_LABEL_NAME_MAX || i >= SP_MESH_MAX_LABELS)
            return sp_fail(err, SP_EINVAL, "%s: label %d cannot be named '%s' in PLY", path,
                           i, nm);
    }
    for (int i = 0; i < p->n_part_names; i++) {
        const char *nm = p->part_names[i];
        if (nm && (strpbrk(nm, "\n\r") || strlen(nm) >= SP_LABEL_NAME_MAX))
            return sp_fail(err, SP_EINVAL, "%s: part %d cannot be named '%s' in PLY", path, i,
                           nm);
    }
    if (p->n_vertices > SP_MESHIO_MAX_VERTICES || p->n_triangles > SP_MESHIO_MAX_TRIANGLES)
        return sp_fail(err, SP_ELIMIT, "%s: %zu vertices and %zu triangles, limits %zu and %zu",
                       path, p->n_vertices, p->n_triangles, SP_MESHIO_MAX_VERTICES,
                       SP_MESHIO_MAX_TRIANGLES);
    FILE *f = sp_file_create(path, err);
    if (!f)
        return err ? err->code : SP_EIO;
    fprintf(f, "ply\nformat %s 1.0\ncomment written by scanparse\n",
            p->binary ? "binary_little_endian" : "ascii");
    for (int i = 0; i < p->n_names; i++)
        if (p->names[i] && *p->names[i])
            fprintf(f, "comment label %d %s\n", i, p->names[i]);
    for (int i = 0; i < p->n_part_names; i++)
        if (p->part_names[i] && *p->part_names[i])
            fprintf(f, "comment part %d %s\n", i, p->part_names[i]);
    fprintf(f, "element vertex %zu\nproperty float x\nproperty float y\nproperty float z\n",
            p->n_vertices);
    if (p->rgb)
        fprintf(f, "property uchar red\nproperty uchar green\nproperty uchar blue\n");
    if (p->vertex_label)
        fprintf(f, "property int label\n");
    if (p->vertex_part)
        fprintf(f, "property int part\n");
    if (p->tri) {
        fprintf(f, "element face %zu\nproperty list uchar int vertex_indices\n",
                p->n_triangles);
        if (p->face_label)
            fprintf(f, "property int label\n");
    }
    fprintf(f, "end_header\n");
    unsigned char rec[32];
    for (size_t i = 0; i < p->n_vertices; i++) {
        const float *x = p->xyz + 3 * i;
        if (p->binary) {
            size_t n = 0;
            for (int k = 0; k < 3; k++, n += 4)
                put_f32(rec + n, x[k]);
            if (p->rgb)
                for (int k = 0; k < 3; k++)
                    rec[n++] = p->rgb[3 * i + (size_t)k];
            if (p->vertex_label) {
                put32(rec + n, (uint32_t)p->vertex_label[i]);
                n += 4;
            }
            if (p->vertex_part) {
                put32(rec + n, (uint32_t)p->vertex_part[i]);
                n += 4;
            }
            fwrite(rec, 1, n, f);
        } else {
            fprintf(f, "%.9g %.9g %.9g", x[0], x[1], x[2]);
            if (p->rgb)
                fprintf(f, " %u %u %u", p->rgb[3 * i], p->rgb[3 * i + 1], p->rgb[3 * i + 2]);
            if (p->vertex_label)
                fprintf(f, " %d", (int)p->vertex_label[i]);
            if (p->vertex_part)
                fprintf(f, " %d", (int)p->vertex_part[i]);
            fputc('\n', f);
        }
    }
    for (size_t i = 0; p->tri && i < p->n_triangles; i++) {
        const uint32_t *t3 = p->tri + 3 * i;
        if (p->binary) {
            size_t n = 0;
            rec[n++] = 3;
            for (int k = 0; k < 3; k++, n += 4)
                put32(rec + n, t3[k]);
            if (p->face_label) {
                put32(rec + n, (uint32_t)p->face_label[i]);
                n += 4;
            }
            fwrite(rec, 1, n, f);
        } else {
            fprintf(f, "3 %u %u %u", t3[0], t3[1], t3[2]);
            if (p->face_label)
                fprintf(f, " %d", (int)p->face_label[i]);
            fputc('\n', f);
        }
    }
    return sp_file_close(f, path, 0, err);
}
