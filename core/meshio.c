#include "meshio.h"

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
#include "token.h"

/* ---- Whole files and lines ------------------------------------------------------------ */

/* Reads path into memory; an empty file is an error, and so is a NUL byte in a file that
 * must be text (a binary file given to a text reader would otherwise fail later with a
 * puzzling message). */
static char *load(const char *path, const sp_bytes *mem, int text_only, size_t *len,
                  sp_error *err)
{
    char *buf = sp_read_input(path, mem, SP_MESHIO_MAX_FILE_BYTES, len, err);
    if (!buf)
        return NULL;
    if (*len == 0) {
        sp_fail(err, SP_EFORMAT, "%s: empty file", path);
        free(buf);
        return NULL;
    }
    if (text_only) {
        const char *nul = memchr(buf, '\0', *len);
        if (nul) {
            sp_fail(err, SP_EFORMAT, "%s: byte %zu: NUL byte, not a text file", path,
                    (size_t)(nul - buf));
            free(buf);
            return NULL;
        }
    }
    return buf;
}

/* A text being read line by line: [ls, le) is the current line, without its '\n'. */
typedef struct {
    const char *path;
    const char *buf;
    size_t len, pos; /* pos: start of the next line */
    size_t line;     /* number of the current line, from 1 */
    const char *ls, *le;
    char comment;    /* the character that starts a comment, or 0 */
} text;

static void text_init(text *t, const char *path, const char *buf, size_t len, char comment)
{
    memset(t, 0, sizeof *t);
    t->path = path;
    t->buf = buf;
    t->len = len;
    t->comment = comment;
}

static int text_next(text *t)
{
    if (t->pos >= t->len)
        return 0;
    const char *s = t->buf + t->pos;
    const char *nl = memchr(s, '\n', t->len - t->pos);
    t->ls = s;
    t->le = nl ? nl : t->buf + t->len;
    t->pos = (size_t)(t->le - t->buf) + (nl ? 1 : 0);
    t->line++;
    return 1;
}

static int is_space(char c)
{
    return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f';
}

/* The next token of the current line from *q: [*ts, *te); 0 at the end of the line or at
 * a comment. */
static int text_token(const text *t, const char **q, const char **ts, const char **te)
{
    const char *p = *q;
    while (p < t->le && is_space(*p))
        p++;
    if (p == t->le || (t->comment && *p == t->comment)) {
        *q = p;
        return 0;
    }
    *ts = p;
    while (p < t->le && !is_space(*p) && !(t->comment && *p == t->comment))
        p++;
    *te = p;
    *q = p;
    return 1;
}

/* Whether the rest of the current line from q holds no token. */
static int text_rest_blank(const text *t, const char *q)
{
    const char *ts, *te;
    return !text_token(t, &q, &ts, &te);
}

/* Advances to the next line holding a token; 0 at the end of the file. */
static int text_next_content(text *t)
{
    while (text_next(t))
        if (!text_rest_blank(t, t->ls))
            return 1;
    return 0;
}

/* Fails with "path:line: message". */
static int text_fail(const text *t, sp_error *err, int code, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
static int text_fail(const text *t, sp_error *err, int code, const char *fmt, ...)
{
    char msg[256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    return sp_fail(err, code, "%s:%zu: %s", t->path, t->line, msg);
}

/* Shown tokens are cut short so that a message keeps room for the path. */
#define TOK_FMT "'%.*s'"
#define TOK_ARG(ts, te) (int)((te) - (ts) > 24 ? 24 : (te) - (ts)), (ts)

/* Three coordinates from the tokens after q: finite and within float range (a mesh has no
 * missing vertices; NaN is an error here, unlike in the point readers). */
static int text_xyz(const text *t, const char **q, float xyz[3], sp_error *err)
{
    const char *ts, *te;
    for (int k = 0; k < 3; k++) {
        if (!text_token(t, q, &ts, &te))
            return text_fail(t, err, SP_EFORMAT, "vertex has %d coordinates, expected 3", k);
        double d;
        if (sp_tok_double(ts, te, &d))
            return text_fail(t, err, SP_EFORMAT, "coordinate " TOK_FMT " is not a number",
                             TOK_ARG(ts, te));
        if (!isfinite(d) || fabs(d) > FLT_MAX)
            return text_fail(t, err, SP_EFORMAT, "non-finite coordinate " TOK_FMT,
                             TOK_ARG(ts, te));
        xyz[k] = (float)d;
    }
    return 0;
}

/* ---- Extensions -------------------------------------------------------------------- */

/* The extension of path after its last dot, lower-cased into ext; "" when none. */
static void extension(const char *path, char ext[8])
{
    const char *slash = strrchr(path, '/');
    const char *dot = strrchr(path, '.');
    ext[0] = '\0';
    if (!dot || (slash && dot < slash) || strlen(dot + 1) >= 8)
        return;
    size_t i = 0;
    for (const char *p = dot + 1; *p; p++)
        ext[i++] = (char)tolower((unsigned char)*p);
    ext[i] = '\0';
}

/* ---- OBJ ------------------------------------------------------------------------------ */

static const char *const obj_ignored[] = {
    "vt", "vn", "vp", "usemtl", "mtllib", "s", "l", "p", "cstype", "deg", "bmat", "step",
    "curv", "curv2", "surf", "parm", "trim", "hole", "scrv", "sp", "end", "con", "mg",
    "lod", "usemap", "maplib", "shadow_obj", "trace_obj", "ctech", "stech", "bevel",
    "c_interp", "d_interp", NULL};

/* The label named by the rest of the line after q (trimmed, up to a comment). */
static int obj_label(const text *t, sp_mesh *m, const char *q, int32_t *label, sp_error *err)
{
    const char *s = q, *e = t->le;
    const char *hash = memchr(s, '#', (size_t)(e - s));
    if (hash)
        e = hash;
    while (s < e && is_space(*s))
        s++;
    while (e > s && is_space(e[-1]))
        e--;
    if (s == e) {
        *label = SP_LABEL_NONE;
        return 0;
    }
    size_t n = (size_t)(e - s);
    if (n >= SP_LABEL_NAME_MAX)
        return text_fail(t, err, SP_ELIMIT, "name of %zu characters, limit %d", n,
                         SP_LABEL_NAME_MAX - 1);
    char name[SP_LABEL_NAME_MAX];
    memcpy(name, s, n);
    name[n] = '\0';
    sp_error e2 = {0};
    int l = sp_mesh_label(m, name, &e2);
    if (l < 0)
        return text_fail(t, err, e2.code, "label '%s': %s", name, e2.msg);
    *label = l;
    return 0;
}

/* One face corner, `i`, `i/t`, `i//n` or `i/t/n`, as a 0-based vertex index. */
static int obj_corner(const text *t, const sp_mesh *m, const char *ts, const char *te,
                      uint32_t *index, sp_error *err)
{
    const char *slash = memchr(ts, '/', (size_t)(te - ts));
    const char *ie = slash ? slash : te;
    long long i;
    if (sp_tok_int(ts, ie, &i))
        return text_fail(t, err, SP_EFORMAT, "bad face corner " TOK_FMT, TOK_ARG(ts, te));
    if (slash) {
        /* t and n parts: optional t, then optional "/n"; numbers only. */
        const char *p = slash + 1, *s2 = memchr(p, '/', (size_t)(te - p));
        long long dummy;
        if ((s2 ? s2 : te) > p && sp_tok_int(p, s2 ? s2 : te, &dummy))
            return text_fail(t, err, SP_EFORMAT, "bad face corner " TOK_FMT, TOK_ARG(ts, te));
        if (s2 && sp_tok_int(s2 + 1, te, &dummy))
            return text_fail(t, err, SP_EFORMAT, "bad face corner " TOK_FMT, TOK_ARG(ts, te));
    }
    long long n = (long long)m->n_vertices;
    long long k = i > 0 ? i - 1 : n + i;
    if (i == 0 || k < 0 || k >= n)
        return text_fail(t, err, SP_EFORMAT,
                         "face index %lld out of range (%lld vertices so far; indices start "
                         "at 1, negative ones count back)", i, n);
    *index = (uint32_t)k;
    return 0;
}

static int read_obj(const char *path, const sp_bytes *mem, sp_mesh *out, sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    sp_mesh_init(out);
    size_t len;
    char *buf = load(path, mem, 1, &len, err);
    if (!buf)
        return err->code;
    text t;
    text_init(&t, path, buf, len, '#');
    int rc = 0, seen_o = 0;
    int32_t label = SP_LABEL_NONE;
    uint32_t corner[SP_MESHIO_MAX_CORNERS];
    while (text_next(&t)) {
        const char *q = t.ls, *ks, *ke;
        if (!text_token(&t, &q, &ks, &ke))
            continue;
        if (sp_tok_is(ks, ke, "v")) {
            float p[3];
            if ((rc = text_xyz(&t, &q, p, err)))
                goto fail;
            if (out->n_vertices >= SP_MESHIO_MAX_VERTICES) {
                rc = text_fail(&t, err, SP_ELIMIT, "more than %zu vertices",
                               SP_MESHIO_MAX_VERTICES);
                goto fail;
            }
            if ((rc = sp_mesh_add_vertex(out, p[0], p[1], p[2], NULL, err)))
                goto fail;
        } else if (sp_tok_is(ks, ke, "f")) {
            int k = 0;
            const char *ts, *te;
            while (text_token(&t, &q, &ts, &te)) {
                if (k == SP_MESHIO_MAX_CORNERS) {
                    rc = text_fail(&t, err, SP_ELIMIT, "face with more than %d corners",
                                   SP_MESHIO_MAX_CORNERS);
                    goto fail;
                }
                if ((rc = obj_corner(&t, out, ts, te, &corner[k++], err)))
                    goto fail;
            }
            if (k < 3) {
                rc = text_fail(&t, err, SP_EFORMAT, "face with %d corners, at least 3 needed",
                               k);
                goto fail;
            }
            if (out->n_faces + (size_t)(k - 2) > SP_MESHIO_MAX_TRIANGLES) {
                rc = text_fail(&t, err, SP_ELIMIT, "more than %zu triangles",
                               SP_MESHIO_MAX_TRIANGLES);
                goto fail;
            }
            for (int j = 1; j + 1 < k; j++)
                if ((rc = sp_mesh_add_face(out, corner[0], corner[j], corner[j + 1], label,
                                           err)))
                    goto fail;
        } else if (sp_tok_is(ks, ke, "o")) {
            seen_o = 1;
            if ((rc = obj_label(&t, out, q, &label, err)))
                goto fail;
        } else if (sp_tok_is(ks, ke, "g")) {
            if (!seen_o && (rc = obj_label(&t, out, q, &label, err)))
                goto fail;
        } else {
            int known = 0;
            for (int i = 0; obj_ignored[i] && !known; i++)
                known = sp_tok_is(ks, ke, obj_ignored[i]);
            if (!known) {
                rc = text_fail(&t, err, SP_EFORMAT, "unknown statement " TOK_FMT,
                               TOK_ARG(ks, ke));
                goto fail;
            }
        }
    }
    if (out->n_faces == 0) {
        rc = sp_fail(err, SP_EFORMAT, "%s: no faces (%zu vertices, %zu lines)", path,
                     out->n_vertices, t.line);
        goto fail;
    }
    free(buf);
    return 0;
fail:
    free(buf);
    sp_mesh_clear(out);
    return rc;
}

int sp_mesh_read_obj(const char *path, sp_mesh *out, sp_error *err)
{
    return read_obj(path, NULL, out, err);
}

/* ---- OFF ------------------------------------------------------------------------------ */

/* A count from the tokens after q. */
static int text_count(const text *t, const char **q, const char *what, size_t limit,
                      size_t *n, sp_error *err)
{
    const char *ts, *te;
    long long v;
    if (!text_token(t, q, &ts, &te))
        return text_fail(t, err, SP_EFORMAT, "missing %s count", what);
    if (sp_tok_int(ts, te, &v) || v < 0)
        return text_fail(t, err, SP_EFORMAT, "%s count " TOK_FMT " is not a count", what,
                         TOK_ARG(ts, te));
    if ((unsigned long long)v > limit)
        return text_fail(t, err, SP_ELIMIT, "%s count %lld over the limit %zu", what, v,
                         limit);
    *n = (size_t)v;
    return 0;
}

static int read_off(const char *path, const sp_bytes *mem, sp_mesh *out, sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    sp_mesh_init(out);
    size_t len;
    char *buf = load(path, mem, 1, &len, err);
    if (!buf)
        return err->code;
    text t;
    text_init(&t, path, buf, len, '#');
    int rc = 0;
    const char *q, *ts, *te;
    if (!text_next_content(&t)) {
        rc = sp_fail(err, SP_EFORMAT, "%s: no OFF header (only comments and blank lines)",
                     path);
        goto fail;
    }
    q = t.ls;
    text_token(&t, &q, &ts, &te);
    if (!(sp_tok_is(ts, te, "OFF") || sp_tok_is(ts, te, "COFF") || sp_tok_is(ts, te, "NOFF") ||
          sp_tok_is(ts, te, "CNOFF") || sp_tok_is(ts, te, "NCOFF"))) {
        rc = text_fail(&t, err, SP_EFORMAT,
                       "bad header " TOK_FMT " (expected OFF, COFF, NOFF or CNOFF)",
                       TOK_ARG(ts, te));
        goto fail;
    }
    if (text_rest_blank(&t, q)) {
        if (!text_next_content(&t)) {
            rc = text_fail(&t, err, SP_EFORMAT, "truncated: no vertex and face counts");
            goto fail;
        }
        q = t.ls;
    } else {
        const char *q2 = q;
        text_token(&t, &q2, &ts, &te);
        if (sp_tok_is(ts, te, "BINARY")) {
            rc = text_fail(&t, err, SP_EFORMAT, "binary OFF is not supported");
            goto fail;
        }
    }
    size_t nv, nf, ne;
    if ((rc = text_count(&t, &q, "vertex", SP_MESHIO_MAX_VERTICES, &nv, err)) ||
        (rc = text_count(&t, &q, "face", SP_MESHIO_MAX_TRIANGLES, &nf, err)))
        goto fail;
    if (!text_rest_blank(&t, q) &&
        (rc = text_count(&t, &q, "edge", (size_t)-1, &ne, err)))
        goto fail;
    if (!text_rest_blank(&t, q)) {
        rc = text_fail(&t, err, SP_EFORMAT, "extra values after the counts");
        goto fail;
    }
    for (size_t i = 0; i < nv; i++) {
        if (!text_next_content(&t)) {
            rc = text_fail(&t, err, SP_EFORMAT,
                           "truncated: file ends after %zu of %zu vertices", i, nv);
            goto fail;
        }
        float p[3];
        q = t.ls;
        if ((rc = text_xyz(&t, &q, p, err)) ||
            (rc = sp_mesh_add_vertex(out, p[0], p[1], p[2], NULL, err)))
            goto fail;
    }
    uint32_t corner[SP_MESHIO_MAX_CORNERS];
    for (size_t i = 0; i < nf; i++) {
        if (!text_next_content(&t)) {
            rc = text_fail(&t, err, SP_EFORMAT, "truncated: file ends after %zu of %zu faces",
                           i, nf);
            goto fail;
        }
        q = t.ls;
        long long k;
        text_token(&t, &q, &ts, &te);
        if (sp_tok_int(ts, te, &k)) {
            rc = text_fail(&t, err, SP_EFORMAT, "face %zu: corner count " TOK_FMT
                           " is not an integer", i, TOK_ARG(ts, te));
            goto fail;
        }
        if (k < 3 || k > SP_MESHIO_MAX_CORNERS) {
            rc = text_fail(&t, err, k < 3 ? SP_EFORMAT : SP_ELIMIT,
                           "face %zu has %lld corners (3 to %d allowed)", i, k,
                           SP_MESHIO_MAX_CORNERS);
            goto fail;
        }
        for (int j = 0; j < k; j++) {
            long long v;
            if (!text_token(&t, &q, &ts, &te)) {
                rc = text_fail(&t, err, SP_EFORMAT, "face %zu has %d of its %lld indices", i,
                               j, k);
                goto fail;
            }
            if (sp_tok_int(ts, te, &v)) {
                rc = text_fail(&t, err, SP_EFORMAT, "face %zu: index " TOK_FMT
                               " is not an integer", i, TOK_ARG(ts, te));
                goto fail;
            }
            if (v < 0 || (unsigned long long)v >= nv) {
                rc = text_fail(&t, err, SP_EFORMAT,
                               "face %zu: index %lld out of range (%zu vertices)", i, v, nv);
                goto fail;
            }
            corner[j] = (uint32_t)v;
        }
        /* Whatever follows is a colour; ignored. */
        if (out->n_faces + (size_t)(k - 2) > SP_MESHIO_MAX_TRIANGLES) {
            rc = text_fail(&t, err, SP_ELIMIT, "more than %zu triangles",
                           SP_MESHIO_MAX_TRIANGLES);
            goto fail;
        }
        for (int j = 1; j + 1 < k; j++)
            if ((rc = sp_mesh_add_face(out, corner[0], corner[j], corner[j + 1],
                                       SP_LABEL_NONE, err)))
                goto fail;
    }
    if (text_next_content(&t)) {
        rc = text_fail(&t, err, SP_EFORMAT,
                       "extra data after %zu vertices and %zu faces (counts do not match)",
                       nv, nf);
        goto fail;
    }
    if (nf == 0) {
        rc = sp_fail(err, SP_EFORMAT, "%s: no faces", path);
        goto fail;
    }
    free(buf);
    return 0;
fail:
    free(buf);
    sp_mesh_clear(out);
    return rc;
}

int sp_mesh_read_off(const char *path, sp_mesh *out, sp_error *err)
{
    return read_off(path, NULL, out, err);
}

/* ---- PLY ------------------------------------------------------------------------------ */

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
static int ply_label_comment(const text *t, const char *q, sp_ply *out, sp_error *err)
{
    const char *ts, *te, *vs, *ve;
    if (!text_token(t, &q, &ts, &te) || !sp_tok_is(ts, te, "label"))
        return 0;
    long long v;
    if (!text_token(t, &q, &vs, &ve) || sp_tok_int(vs, ve, &v))
        return 0;
    const char *s = q, *e = t->le;
    while (s < e && is_space(*s))
        s++;
    while (e > s && is_space(e[-1]))
        e--;
    if (s == e)
        return 0;
    if (v < 0 || v >= SP_MESH_MAX_LABELS)
        return text_fail(t, err, SP_ELIMIT, "label comment: value %lld out of range 0..%d", v,
                         SP_MESH_MAX_LABELS - 1);
    if (out->names[v][0])
        return text_fail(t, err, SP_EFORMAT, "label comment: value %lld named twice", v);
    if (copy_name(out->names[v], SP_LABEL_NAME_MAX, s, e))
        return text_fail(t, err, SP_ELIMIT, "label comment: name of %zu characters, limit %d",
                         (size_t)(e - s), SP_LABEL_NAME_MAX - 1);
    if (v + 1 > out->n_names)
        out->n_names = (int)v + 1;
    return 0;
}

/* Gives each property its role and checks the types of the ones that are read. */
static int ply_roles(const text *t, ply_elem *el, sp_error *err)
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
            return text_fail(t, err, SP_EFORMAT, "vertex property '%s' is a list", p->name);
    } else if (el->kind == EL_FACE) {
        if (strcmp(p->name, "vertex_indices") == 0 || strcmp(p->name, "vertex_index") == 0) {
            if (p->count_type == PT_NONE)
                return text_fail(t, err, SP_EFORMAT, "face property '%s' is not a list",
                                 p->name);
            if (!pt_is_int(p->type))
                return text_fail(t, err, SP_EFORMAT,
                                 "face property '%s' has %s indices, expected an integer type",
                                 p->name, pt_name[p->type]);
            p->role = ROLE_INDICES;
        } else if (strcmp(p->name, "label") == 0) {
            if (p->count_type != PT_NONE)
                return text_fail(t, err, SP_EFORMAT, "face property 'label' is a list");
            p->role = ROLE_LABEL;
        }
    }
    if (p->role == ROLE_LABEL && !pt_is_int(p->type))
        return text_fail(t, err, SP_EFORMAT,
                         "property 'label' has type %s, expected an integer type",
                         pt_name[p->type]);
    for (int i = 0; i + 1 < el->n_props; i++)
        if (p->role != ROLE_SKIP && el->props[i].role == p->role)
            return text_fail(t, err, SP_EFORMAT, "%s property '%s' given twice", el->name,
                             p->name);
    return 0;
}

/* Parses the header up to end_header; *body gets the offset of the first body byte. */
static int ply_header_read(text *t, ply_header *h, sp_ply *out, size_t *body, sp_error *err)
{
    const char *q, *ts, *te;
    int seen_format = 0;
    if (!text_next(t) || (q = t->ls, !text_token(t, &q, &ts, &te)) || !sp_tok_is(ts, te, "ply") ||
        !text_rest_blank(t, q))
        return sp_fail(err, SP_EFORMAT, "%s:1: bad header: not a PLY file (first line is not "
                       "'ply')", t->path);
    for (;;) {
        if (!text_next(t))
            return text_fail(t, err, SP_EFORMAT, "truncated header: no end_header line");
        q = t->ls;
        if (!text_token(t, &q, &ts, &te))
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
                return text_fail(t, err, SP_EFORMAT, "bad header: second format line");
            if (!text_token(t, &q, &ts, &te))
                return text_fail(t, err, SP_EFORMAT, "bad header: format line names no format");
            if (sp_tok_is(ts, te, "ascii"))
                h->format = FMT_ASCII;
            else if (sp_tok_is(ts, te, "binary_little_endian"))
                h->format = FMT_LE;
            else if (sp_tok_is(ts, te, "binary_big_endian"))
                h->format = FMT_BE;
            else
                return text_fail(t, err, SP_EFORMAT, "unknown format " TOK_FMT,
                                 TOK_ARG(ts, te));
            if (!text_token(t, &q, &vs, &ve) || !(sp_tok_is(vs, ve, "1.0") || sp_tok_is(vs, ve, "1")))
                return text_fail(t, err, SP_EFORMAT, "bad header: PLY version is not 1.0");
            seen_format = 1;
        } else if (sp_tok_is(ts, te, "element")) {
            if (h->n_elems == PLY_MAX_ELEMENTS)
                return text_fail(t, err, SP_ELIMIT, "more than %d elements", PLY_MAX_ELEMENTS);
            ply_elem *el = &h->elems[h->n_elems];
            memset(el, 0, sizeof *el);
            const char *cs, *ce;
            long long n;
            if (!text_token(t, &q, &ts, &te) || !text_token(t, &q, &cs, &ce) ||
                !text_rest_blank(t, q))
                return text_fail(t, err, SP_EFORMAT,
                                 "bad header: element line is not 'element <name> <count>'");
            if (copy_name(el->name, sizeof el->name, ts, te))
                return text_fail(t, err, SP_ELIMIT, "element name longer than %d characters",
                                 PLY_NAME_MAX - 1);
            if (sp_tok_int(cs, ce, &n) || n < 0)
                return text_fail(t, err, SP_EFORMAT, "element '%s': count " TOK_FMT
                                 " is not a count", el->name, TOK_ARG(cs, ce));
            el->kind = strcmp(el->name, "vertex") == 0 ? EL_VERTEX
                       : strcmp(el->name, "face") == 0 ? EL_FACE : EL_OTHER;
            for (int i = 0; i < h->n_elems; i++)
                if (el->kind != EL_OTHER && h->elems[i].kind == el->kind)
                    return text_fail(t, err, SP_EFORMAT, "bad header: second '%s' element",
                                     el->name);
            size_t limit = el->kind == EL_VERTEX ? SP_MESHIO_MAX_VERTICES
                                                 : SP_MESHIO_MAX_TRIANGLES;
            if ((unsigned long long)n > limit)
                return text_fail(t, err, SP_ELIMIT, "element '%s' has %lld items, limit %zu",
                                 el->name, n, limit);
            el->count = (size_t)n;
            h->n_elems++;
        } else if (sp_tok_is(ts, te, "property")) {
            if (h->n_elems == 0)
                return text_fail(t, err, SP_EFORMAT, "bad header: property before any element");
            ply_elem *el = &h->elems[h->n_elems - 1];
            if (el->n_props == PLY_MAX_PROPS)
                return text_fail(t, err, SP_ELIMIT, "element '%s' has more than %d properties",
                                 el->name, PLY_MAX_PROPS);
            ply_prop *p = &el->props[el->n_props];
            memset(p, 0, sizeof *p);
            if (!text_token(t, &q, &ts, &te))
                return text_fail(t, err, SP_EFORMAT, "bad header: property line is empty");
            if (sp_tok_is(ts, te, "list")) {
                if (!text_token(t, &q, &ts, &te))
                    return text_fail(t, err, SP_EFORMAT, "bad header: list without types");
                if (!(p->count_type = pt_lookup(ts, te)))
                    return text_fail(t, err, SP_EFORMAT, "unknown property type " TOK_FMT,
                                     TOK_ARG(ts, te));
                if (!pt_is_int(p->count_type))
                    return text_fail(t, err, SP_EFORMAT, "list count type " TOK_FMT
                                     " is not an integer type", TOK_ARG(ts, te));
                if (!text_token(t, &q, &ts, &te))
                    return text_fail(t, err, SP_EFORMAT, "bad header: list without item type");
            }
            if (!(p->type = pt_lookup(ts, te)))
                return text_fail(t, err, SP_EFORMAT, "unknown property type " TOK_FMT,
                                 TOK_ARG(ts, te));
            if (!text_token(t, &q, &ts, &te) || !text_rest_blank(t, q))
                return text_fail(t, err, SP_EFORMAT,
                                 "bad header: property line is not '<type> <name>'");
            if (copy_name(p->name, sizeof p->name, ts, te))
                return text_fail(t, err, SP_ELIMIT, "property name longer than %d characters",
                                 PLY_NAME_MAX - 1);
            el->n_props++;
            int rc = ply_roles(t, el, err);
            if (rc)
                return rc;
        } else {
            return text_fail(t, err, SP_EFORMAT, "bad header: unknown line " TOK_FMT,
                             TOK_ARG(ts, te));
        }
    }
    if (!seen_format)
        return text_fail(t, err, SP_EFORMAT, "bad header: no format line");
    return 0;
}

/* Where the body is read from: bytes (binary) or lines of tokens (ascii). */
typedef struct {
    const char *path;
    int format;
    const unsigned char *buf;
    size_t len, pos;   /* binary */
    text t;            /* ascii */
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
    if (!text_token(&s->t, &s->q, &ts, &te))
        return src_fail(s, err, SP_EFORMAT, "%s %zu has too few values (missing '%s')",
                        el->name, item, prop);
    if (pt_is_int(type)) {
        long long i;
        if (sp_tok_int(ts, te, &i))
            return src_fail(s, err, SP_EFORMAT, "%s %zu: '%s' value " TOK_FMT
                            " is not an integer", el->name, item, prop, TOK_ARG(ts, te));
        if ((double)i < pt_min[type] || (double)i > pt_max[type])
            return src_fail(s, err, SP_EFORMAT, "%s %zu: '%s' value %lld out of range for %s",
                            el->name, item, prop, i, pt_name[type]);
        *v = (double)i;
    } else if (sp_tok_double(ts, te, v)) {
        return src_fail(s, err, SP_EFORMAT, "%s %zu: '%s' value " TOK_FMT " is not a number",
                        el->name, item, prop, TOK_ARG(ts, te));
    }
    return 0;
}

static int src_item_begin(ply_src *s, const ply_elem *el, size_t item, sp_error *err)
{
    if (s->format != FMT_ASCII) {
        s->mark = s->pos;
        return 0;
    }
    if (!text_next_content(&s->t))
        return src_fail(s, err, SP_EFORMAT, "truncated: file ends before %s %zu of %zu",
                        el->name, item, el->count);
    s->q = s->t.ls;
    return 0;
}

static int src_item_end(ply_src *s, const ply_elem *el, size_t item, sp_error *err)
{
    if (s->format == FMT_ASCII && !text_rest_blank(&s->t, s->q))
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
    if (s->format == FMT_ASCII ? text_next_content(&s->t) : s->pos < s->len) {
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
    char *buf = load(path, mem, 0, &len, err);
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
    text_init(&s.t, path, buf, len, 0);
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

/* A mesh from what a PLY file holds: label values become label names (see meshio.h). */
static int read_ply(const char *path, const sp_bytes *mem, sp_mesh *out, sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    sp_mesh_init(out);
    sp_ply p;
    int rc = ply_read(path, mem, SP_PLY_FACES, &p, err);
    if (rc)
        return rc;
    if (p.n_triangles == 0) {
        rc = sp_fail(err, SP_EFORMAT, "%s: no faces (%zu vertices)", path, p.n_vertices);
        goto fail;
    }
    /* The label values, sorted: the named ones and the ones faces use. */
    int32_t values[SP_MESH_MAX_LABELS];
    int n_values = 0;
    for (int v = 0; v < p.n_names; v++)
        if (p.names[v][0])
            values[n_values++] = v;
    int32_t last = SP_LABEL_NONE;
    for (size_t i = 0; p.face_label && i < p.n_triangles; i++) {
        int32_t l = p.face_label[i];
        if (l == SP_LABEL_NONE || l == last)
            continue;
        last = l;
        int at = 0;
        while (at < n_values && values[at] < l)
            at++;
        if (at < n_values && values[at] == l)
            continue;
        if (n_values == SP_MESH_MAX_LABELS) {
            rc = sp_fail(err, SP_ELIMIT, "%s: more than %d distinct label values", path,
                         SP_MESH_MAX_LABELS);
            goto fail;
        }
        memmove(values + at + 1, values + at, (size_t)(n_values - at) * sizeof values[0]);
        values[at] = l;
        n_values++;
    }
    for (int i = 0; i < n_values; i++) {
        char digits[16];
        const char *name = values[i] < p.n_names && p.names[values[i]][0]
                               ? p.names[values[i]] : digits;
        snprintf(digits, sizeof digits, "%d", (int)values[i]);
        if (sp_mesh_label(out, name, err) < 0) {
            rc = err->code;
            sp_error_prefix(err, "%s: ", path);
            goto fail;
        }
    }
    if (!p.face_label) {
        p.face_label = malloc(p.n_triangles * sizeof(int32_t));
        if (!p.face_label) {
            rc = sp_fail(err, SP_ENOMEM, "%s: no memory for %zu face labels", path,
                         p.n_triangles);
            goto fail;
        }
        for (size_t i = 0; i < p.n_triangles; i++)
            p.face_label[i] = SP_LABEL_NONE;
    } else {
        last = SP_LABEL_NONE;
        int32_t last_index = SP_LABEL_NONE;
        for (size_t i = 0; i < p.n_triangles; i++) {
            int32_t l = p.face_label[i];
            if (l != SP_LABEL_NONE && l != last) {
                int lo = 0, hi = n_values - 1;
                while (lo < hi) {
                    int mid = (lo + hi) / 2;
                    if (values[mid] < l)
                        lo = mid + 1;
                    else
                        hi = mid;
                }
                last = l;
                last_index = lo;
            }
            p.face_label[i] = l == SP_LABEL_NONE ? SP_LABEL_NONE : last_index;
        }
    }
    /* Hand the arrays over: the mesh frees them with free() like its own. */
    out->v = p.xyz;
    out->n_vertices = out->cap_vertices = p.n_vertices;
    out->f = p.tri;
    out->face_label = p.face_label;
    out->n_faces = out->cap_faces = p.n_triangles;
    p.xyz = NULL;
    p.tri = NULL;
    p.face_label = NULL;
    sp_ply_clear(&p);
    return 0;
fail:
    sp_ply_clear(&p);
    sp_mesh_clear(out);
    return rc;
}

int sp_mesh_read_ply(const char *path, sp_mesh *out, sp_error *err)
{
    return read_ply(path, NULL, out, err);
}

/* ---- Writers -------------------------------------------------------------------------- */

static FILE *open_out(const char *path, sp_error *err)
{
    FILE *f = fopen(path, "wb");
    if (!f)
        sp_fail(err, SP_EIO, "%s: cannot open for writing: %s", path, strerror(errno));
    return f;
}

/* Closes f; on any write error (now or before) removes the file and fails. */
static int close_out(FILE *f, const char *path, int rc, sp_error *err)
{
    int bad = ferror(f);
    int saved = errno;
    if (fclose(f) != 0 && !bad) {
        bad = 1;
        saved = errno;
    }
    if (!rc && bad)
        rc = sp_fail(err, SP_EIO, "%s: write failed: %s", path, strerror(saved));
    if (rc)
        remove(path);
    return rc;
}

/* What every mesh writer checks first. */
static int mesh_check(const char *path, const sp_mesh *m, sp_error *err)
{
    for (size_t i = 0; i < 3 * m->n_vertices; i++)
        if (!isfinite(m->v[i]))
            return sp_fail(err, SP_EINVAL, "%s: vertex %zu has a non-finite coordinate", path,
                           i / 3);
    for (size_t i = 0; i < m->n_faces; i++) {
        const uint32_t *f = m->f + 3 * i;
        int32_t l = m->face_label[i];
        if (f[0] >= m->n_vertices || f[1] >= m->n_vertices || f[2] >= m->n_vertices)
            return sp_fail(err, SP_EINVAL, "%s: face %zu names a vertex beyond %zu", path, i,
                           m->n_vertices);
        if (l != SP_LABEL_NONE && (l < 0 || l >= m->n_labels))
            return sp_fail(err, SP_EINVAL, "%s: face %zu has label %d of %d", path, i, (int)l,
                           m->n_labels);
    }
    for (int i = 0; i < m->n_labels; i++)
        if (strpbrk(m->label_names[i], "\n\r#") || m->label_names[i][0] == '\0')
            return sp_fail(err, SP_EINVAL, "%s: label %d '%s' cannot be written (empty, or a "
                           "newline or '#' in it)", path, i, m->label_names[i]);
    return 0;
}

int sp_mesh_write_obj(const char *path, const sp_mesh *m, sp_error *err)
{
    int rc = mesh_check(path, m, err);
    if (rc)
        return rc;
    /* Faces in label order (none first, then label 0, 1, ...), stable: counting sort. */
    size_t *order = malloc((m->n_faces ? m->n_faces : 1) * sizeof(size_t));
    size_t start[SP_MESH_MAX_LABELS + 2] = {0};
    if (!order)
        return sp_fail(err, SP_ENOMEM, "%s: no memory for %zu faces", path, m->n_faces);
    for (size_t i = 0; i < m->n_faces; i++)
        start[m->face_label[i] + 2]++;
    for (int l = 1; l < SP_MESH_MAX_LABELS + 2; l++)
        start[l] += start[l - 1];
    size_t fill[SP_MESH_MAX_LABELS + 1];
    memcpy(fill, start, sizeof fill);
    for (size_t i = 0; i < m->n_faces; i++)
        order[fill[m->face_label[i] + 1]++] = i;
    FILE *f = open_out(path, err);
    if (!f) {
        free(order);
        return err ? err->code : SP_EIO;
    }
    fprintf(f, "# scanparse mesh: %zu vertices, %zu triangles, %d labels\n", m->n_vertices,
            m->n_faces, m->n_labels);
    for (size_t i = 0; i < m->n_vertices; i++)
        fprintf(f, "v %.9g %.9g %.9g\n", m->v[3 * i], m->v[3 * i + 1], m->v[3 * i + 2]);
    for (int l = -1; l < m->n_labels; l++) {
        if (l >= 0)
            fprintf(f, "g %s\n", m->label_names[l]);
        for (size_t k = start[l + 1]; k < start[l + 2]; k++) {
            const uint32_t *t3 = m->f + 3 * order[k];
            fprintf(f, "f %u %u %u\n", t3[0] + 1, t3[1] + 1, t3[2] + 1);
        }
    }
    free(order);
    return close_out(f, path, 0, err);
}

int sp_mesh_write_off(const char *path, const sp_mesh *m, sp_error *err)
{
    int rc = mesh_check(path, m, err);
    if (rc)
        return rc;
    FILE *f = open_out(path, err);
    if (!f)
        return err ? err->code : SP_EIO;
    fprintf(f, "OFF\n# scanparse mesh (labels are not kept in OFF)\n%zu %zu 0\n",
            m->n_vertices, m->n_faces);
    for (size_t i = 0; i < m->n_vertices; i++)
        fprintf(f, "%.9g %.9g %.9g\n", m->v[3 * i], m->v[3 * i + 1], m->v[3 * i + 2]);
    for (size_t i = 0; i < m->n_faces; i++)
        fprintf(f, "3 %u %u %u\n", m->f[3 * i], m->f[3 * i + 1], m->f[3 * i + 2]);
    return close_out(f, path, 0, err);
}

int sp_mesh_write_ply(const char *path, const sp_mesh *m, int binary, sp_error *err)
{
    int rc = mesh_check(path, m, err);
    if (rc)
        return rc;
    const char *names[SP_MESH_MAX_LABELS];
    for (int i = 0; i < m->n_labels; i++)
        names[i] = m->label_names[i];
    sp_ply_out o = {.xyz = m->v, .n_vertices = m->n_vertices, .tri = m->f,
                    .n_triangles = m->n_faces, .face_label = m->face_label, .names = names,
                    .n_names = m->n_labels, .binary = binary};
    return sp_ply_write(path, &o, err);
}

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
    FILE *f = open_out(path, err);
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
    return close_out(f, path, 0, err);
}

/* ---- Dispatch ------------------------------------------------------------------------- */

static int read_any(const char *path, const sp_bytes *mem, sp_mesh *out, sp_error *err)
{
    char ext[8];
    extension(path, ext);
    if (strcmp(ext, "obj") == 0)
        return read_obj(path, mem, out, err);
    if (strcmp(ext, "off") == 0)
        return read_off(path, mem, out, err);
    if (strcmp(ext, "ply") == 0)
        return read_ply(path, mem, out, err);
    sp_mesh_init(out);
    return sp_fail(err, SP_EINVAL, "%s: unknown mesh file extension '%s' (expected .obj, .off "
                   "or .ply)", path, ext);
}

int sp_mesh_read(const char *path, sp_mesh *out, sp_error *err)
{
    return read_any(path, NULL, out, err);
}

int sp_mesh_read_mem(const char *name, const void *data, size_t len, sp_mesh *out,
                     sp_error *err)
{
    sp_bytes mem = {.data = data, .len = len};
    return read_any(name, &mem, out, err);
}

int sp_mesh_write(const char *path, const sp_mesh *m, sp_error *err)
{
    char ext[8];
    extension(path, ext);
    if (strcmp(ext, "obj") == 0)
        return sp_mesh_write_obj(path, m, err);
    if (strcmp(ext, "off") == 0)
        return sp_mesh_write_off(path, m, err);
    if (strcmp(ext, "ply") == 0)
        return sp_mesh_write_ply(path, m, 1, err);
    return sp_fail(err, SP_EINVAL, "%s: unknown mesh file extension '%s' (expected .obj, .off "
                   "or .ply)", path, ext);
}
