/* meshio.c - OBJ and OFF meshes (read and write), the mesh side of PLY (labels from label
 * values; the codec itself is ply.c), the mesh writers' checks and the choice of format by
 * extension. meshio.h says what a file means here; textscan.c scans the text formats. */
#include "meshio.h"

#include <ctype.h>
#include <errno.h>
#include <float.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fileio.h"
#include "textscan.h"
#include "token.h"

/* ---- Text ---------------------------------------------------------------------------- */

/* Reads path (or mem) into memory for a text reader: empty files and NUL bytes are
 * errors. */
static char *load(const char *path, const sp_bytes *mem, size_t *len, sp_error *err)
{
    char *buf = sp_text_load(path, mem, SP_MESHIO_MAX_FILE_BYTES, len, err);
    if (buf && sp_text_check(path, buf, 0, *len, err)) {
        free(buf);
        return NULL;
    }
    return buf;
}

/* Three coordinates from the tokens after q: finite and within float range (a mesh has no
 * missing vertices; NaN is an error here, unlike in the point readers). */
static int text_xyz(const sp_text *t, const char **q, float xyz[3], sp_error *err)
{
    const char *ts, *te;
    for (int k = 0; k < 3; k++) {
        if (!sp_text_token(t, q, &ts, &te))
            return sp_text_fail(t, err, SP_EFORMAT, "vertex has %d coordinates, expected 3", k);
        double d;
        if (sp_tok_double(ts, te, &d))
            return sp_text_fail(t, err, SP_EFORMAT, "coordinate " SP_TOK_FMT " is not a number",
                                SP_TOK_ARG(ts, te));
        if (!isfinite(d) || fabs(d) > FLT_MAX)
            return sp_text_fail(t, err, SP_EFORMAT, "non-finite coordinate " SP_TOK_FMT,
                                SP_TOK_ARG(ts, te));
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
static int obj_label(const sp_text *t, sp_mesh *m, const char *q, int32_t *label, sp_error *err)
{
    const char *s = q, *e = t->le;
    const char *hash = memchr(s, '#', (size_t)(e - s));
    if (hash)
        e = hash;
    sp_text_trim(&s, &e);
    if (s == e) {
        *label = SP_LABEL_NONE;
        return 0;
    }
    size_t n = (size_t)(e - s);
    if (n >= SP_LABEL_NAME_MAX)
        return sp_text_fail(t, err, SP_ELIMIT, "name of %zu characters, limit %d", n,
                            SP_LABEL_NAME_MAX - 1);
    char name[SP_LABEL_NAME_MAX];
    memcpy(name, s, n);
    name[n] = '\0';
    sp_error e2 = {0};
    int l = sp_mesh_label(m, name, &e2);
    if (l < 0)
        return sp_text_fail(t, err, e2.code, "label '%s': %s", name, e2.msg);
    *label = l;
    return 0;
}

/* One face corner, `i`, `i/t`, `i//n` or `i/t/n`, as a 0-based vertex index. */
static int obj_corner(const sp_text *t, const sp_mesh *m, const char *ts, const char *te,
                      uint32_t *index, sp_error *err)
{
    const char *slash = memchr(ts, '/', (size_t)(te - ts));
    const char *ie = slash ? slash : te;
    long long i;
    if (sp_tok_int(ts, ie, &i))
        return sp_text_fail(t, err, SP_EFORMAT, "bad face corner " SP_TOK_FMT, SP_TOK_ARG(ts, te));
    if (slash) {
        /* t and n parts: optional t, then optional "/n"; numbers only. */
        const char *p = slash + 1, *s2 = memchr(p, '/', (size_t)(te - p));
        long long dummy;
        if ((s2 ? s2 : te) > p && sp_tok_int(p, s2 ? s2 : te, &dummy))
            return sp_text_fail(t, err, SP_EFORMAT, "bad face corner " SP_TOK_FMT,
                                SP_TOK_ARG(ts, te));
        if (s2 && sp_tok_int(s2 + 1, te, &dummy))
            return sp_text_fail(t, err, SP_EFORMAT, "bad face corner " SP_TOK_FMT,
                                SP_TOK_ARG(ts, te));
    }
    long long n = (long long)m->n_vertices;
    long long k = i > 0 ? i - 1 : n + i;
    if (i == 0 || k < 0 || k >= n)
        return sp_text_fail(t, err, SP_EFORMAT,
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
    char *buf = load(path, mem, &len, err);
    if (!buf)
        return err->code;
    sp_text t;
    sp_text_init(&t, path, buf, len, '#');
    int rc = 0, seen_o = 0;
    int32_t label = SP_LABEL_NONE;
    uint32_t corner[SP_MESHIO_MAX_CORNERS];
    while (sp_text_next(&t)) {
        const char *q = t.ls, *ks, *ke;
        if (!sp_text_token(&t, &q, &ks, &ke))
            continue;
        if (sp_tok_is(ks, ke, "v")) {
            float p[3];
            if ((rc = text_xyz(&t, &q, p, err)))
                goto fail;
            if (out->n_vertices >= SP_MESHIO_MAX_VERTICES) {
                rc = sp_text_fail(&t, err, SP_ELIMIT, "more than %zu vertices",
                                  SP_MESHIO_MAX_VERTICES);
                goto fail;
            }
            if ((rc = sp_mesh_add_vertex(out, p[0], p[1], p[2], NULL, err)))
                goto fail;
        } else if (sp_tok_is(ks, ke, "f")) {
            int k = 0;
            const char *ts, *te;
            while (sp_text_token(&t, &q, &ts, &te)) {
                if (k == SP_MESHIO_MAX_CORNERS) {
                    rc = sp_text_fail(&t, err, SP_ELIMIT, "face with more than %d corners",
                                      SP_MESHIO_MAX_CORNERS);
                    goto fail;
                }
                if ((rc = obj_corner(&t, out, ts, te, &corner[k++], err)))
                    goto fail;
            }
            if (k < 3) {
                rc = sp_text_fail(&t, err, SP_EFORMAT, "face with %d corners, at least 3 needed",
                                  k);
                goto fail;
            }
            if (out->n_faces + (size_t)(k - 2) > SP_MESHIO_MAX_TRIANGLES) {
                rc = sp_text_fail(&t, err, SP_ELIMIT, "more than %zu triangles",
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
                rc = sp_text_fail(&t, err, SP_EFORMAT, "unknown statement " SP_TOK_FMT,
                                  SP_TOK_ARG(ks, ke));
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

static int read_off(const char *path, const sp_bytes *mem, sp_mesh *out, sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    sp_mesh_init(out);
    size_t len;
    char *buf = load(path, mem, &len, err);
    if (!buf)
        return err->code;
    sp_text t;
    sp_text_init(&t, path, buf, len, '#');
    int rc = 0;
    const char *q, *ts, *te;
    if (!sp_text_next_content(&t)) {
        rc = sp_fail(err, SP_EFORMAT, "%s: no OFF header (only comments and blank lines)",
                     path);
        goto fail;
    }
    q = t.ls;
    sp_text_token(&t, &q, &ts, &te);
    if (!(sp_tok_is(ts, te, "OFF") || sp_tok_is(ts, te, "COFF") || sp_tok_is(ts, te, "NOFF") ||
          sp_tok_is(ts, te, "CNOFF") || sp_tok_is(ts, te, "NCOFF"))) {
        rc = sp_text_fail(&t, err, SP_EFORMAT,
                          "bad header " SP_TOK_FMT " (expected OFF, COFF, NOFF or CNOFF)",
                          SP_TOK_ARG(ts, te));
        goto fail;
    }
    if (sp_text_rest_blank(&t, q)) {
        if (!sp_text_next_content(&t)) {
            rc = sp_text_fail(&t, err, SP_EFORMAT, "truncated: no vertex and face counts");
            goto fail;
        }
        q = t.ls;
    } else {
        const char *q2 = q;
        sp_text_token(&t, &q2, &ts, &te);
        if (sp_tok_is(ts, te, "BINARY")) {
            rc = sp_text_fail(&t, err, SP_EFORMAT, "binary OFF is not supported");
            goto fail;
        }
    }
    size_t nv, nf, ne;
    if ((rc = sp_text_count(&t, &q, "vertex", SP_MESHIO_MAX_VERTICES, &nv, err)) ||
        (rc = sp_text_count(&t, &q, "face", SP_MESHIO_MAX_TRIANGLES, &nf, err)))
        goto fail;
    if (!sp_text_rest_blank(&t, q) &&
        (rc = sp_text_count(&t, &q, "edge", (size_t)-1, &ne, err)))
        goto fail;
    if (!sp_text_rest_blank(&t, q)) {
        rc = sp_text_fail(&t, err, SP_EFORMAT, "extra values after the counts");
        goto fail;
    }
    for (size_t i = 0; i < nv; i++) {
        if (!sp_text_next_content(&t)) {
            rc = sp_text_fail(&t, err, SP_EFORMAT,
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
        if (!sp_text_next_content(&t)) {
            rc = sp_text_fail(&t, err, SP_EFORMAT, "truncated: file ends after %zu of %zu faces",
                              i, nf);
            goto fail;
        }
        q = t.ls;
        long long k;
        sp_text_token(&t, &q, &ts, &te);
        if (sp_tok_int(ts, te, &k)) {
            rc = sp_text_fail(&t, err, SP_EFORMAT, "face %zu: corner count " SP_TOK_FMT
                              " is not an integer", i, SP_TOK_ARG(ts, te));
            goto fail;
        }
        if (k < 3 || k > SP_MESHIO_MAX_CORNERS) {
            rc = sp_text_fail(&t, err, k < 3 ? SP_EFORMAT : SP_ELIMIT,
                              "face %zu has %lld corners (3 to %d allowed)", i, k,
                              SP_MESHIO_MAX_CORNERS);
            goto fail;
        }
        for (int j = 0; j < k; j++) {
            long long v;
            if (!sp_text_token(&t, &q, &ts, &te)) {
                rc = sp_text_fail(&t, err, SP_EFORMAT, "face %zu has %d of its %lld indices", i,
                                  j, k);
                goto fail;
            }
            if (sp_tok_int(ts, te, &v)) {
                rc = sp_text_fail(&t, err, SP_EFORMAT, "face %zu: index " SP_TOK_FMT
                                  " is not an integer", i, SP_TOK_ARG(ts, te));
                goto fail;
            }
            if (v < 0 || (unsigned long long)v >= nv) {
                rc = sp_text_fail(&t, err, SP_EFORMAT,
                                  "face %zu: index %lld out of range (%zu vertices)", i, v, nv);
                goto fail;
            }
            corner[j] = (uint32_t)v;
        }
        /* Whatever follows is a colour; ignored. */
        if (out->n_faces + (size_t)(k - 2) > SP_MESHIO_MAX_TRIANGLES) {
            rc = sp_text_fail(&t, err, SP_ELIMIT, "more than %zu triangles",
                              SP_MESHIO_MAX_TRIANGLES);
            goto fail;
        }
        for (int j = 1; j + 1 < k; j++)
            if ((rc = sp_mesh_add_face(out, corner[0], corner[j], corner[j + 1],
                                       SP_LABEL_NONE, err)))
                goto fail;
    }
    if (sp_text_next_content(&t)) {
        rc = sp_text_fail(&t, err, SP_EFORMAT,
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

/* ---- PLY meshes (the codec is ply.c) ------------------------------------------------- */

/* A mesh from what a PLY file holds: label values become label names (see meshio.h). */
static int read_ply(const char *path, const sp_bytes *mem, sp_mesh *out, sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    sp_mesh_init(out);
    sp_ply p;
    int rc = mem ? sp_ply_read_mem(path, mem->data, mem->len, SP_PLY_FACES, &p, err)
                 : sp_ply_read(path, SP_PLY_FACES, &p, err);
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
    /* two values may carry one name (`comment label 1 leg`, `comment label 6 leg`): the
     * mesh has one label of that name, and both values map to it */
    int32_t index_of[SP_MESH_MAX_LABELS];
    for (int i = 0; i < n_values; i++) {
        char digits[16];
        const char *name = values[i] < p.n_names && p.names[values[i]][0]
                               ? p.names[values[i]] : digits;
        snprintf(digits, sizeof digits, "%d", (int)values[i]);
        if ((index_of[i] = sp_mesh_label(out, name, err)) < 0) {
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
                last_index = index_of[lo];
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
    FILE *f = sp_file_create(path, err);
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
    return sp_file_close(f, path, 0, err);
}

int sp_mesh_write_off(const char *path, const sp_mesh *m, sp_error *err)
{
    int rc = mesh_check(path, m, err);
    if (rc)
        return rc;
    FILE *f = sp_file_create(path, err);
    if (!f)
        return err ? err->code : SP_EIO;
    fprintf(f, "OFF\n# scanparse mesh (labels are not kept in OFF)\n%zu %zu 0\n",
            m->n_vertices, m->n_faces);
    for (size_t i = 0; i < m->n_vertices; i++)
        fprintf(f, "%.9g %.9g %.9g\n", m->v[3 * i], m->v[3 * i + 1], m->v[3 * i + 2]);
    for (size_t i = 0; i < m->n_faces; i++)
        fprintf(f, "3 %u %u %u\n", m->f[3 * i], m->f[3 * i + 1], m->f[3 * i + 2]);
    return sp_file_close(f, path, 0, err);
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
