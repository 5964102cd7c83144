#include "mesh.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

void sp_mesh_init(sp_mesh *m)
{
    memset(m, 0, sizeof *m);
}

void sp_mesh_clear(sp_mesh *m)
{
    free(m->v);
    free(m->f);
    free(m->face_label);
    sp_mesh_init(m);
}

/* Grows an array to hold at least `need` items of `size` bytes, doubling. */
static int grow(void **p, size_t *cap, size_t need, size_t size)
{
    if (need <= *cap)
        return 0;
    size_t c = *cap ? *cap : 64;
    while (c < need)
        c *= 2;
    void *q = realloc(*p, c * size);
    if (!q)
        return -1;
    *p = q;
    *cap = c;
    return 0;
}

int sp_mesh_add_vertex(sp_mesh *m, float x, float y, float z, uint32_t *index, sp_error *err)
{
    if (m->n_vertices >= UINT32_MAX)
        return sp_fail(err, SP_ELIMIT, "mesh: more than %u vertices", UINT32_MAX);
    if (grow((void **)&m->v, &m->cap_vertices, m->n_vertices + 1, 3 * sizeof(float)))
        return sp_fail(err, SP_ENOMEM, "mesh: no memory for %zu vertices", m->n_vertices + 1);
    float *p = m->v + 3 * m->n_vertices;
    p[0] = x;
    p[1] = y;
    p[2] = z;
    if (index)
        *index = (uint32_t)m->n_vertices;
    m->n_vertices++;
    return 0;
}

int sp_mesh_add_face(sp_mesh *m, uint32_t a, uint32_t b, uint32_t c, int32_t label,
                     sp_error *err)
{
    if (a >= m->n_vertices || b >= m->n_vertices || c >= m->n_vertices)
        return sp_fail(err, SP_EINVAL, "mesh: face (%u, %u, %u) names a vertex beyond %zu", a,
                       b, c, m->n_vertices);
    if (label != SP_LABEL_NONE && (label < 0 || label >= m->n_labels))
        return sp_fail(err, SP_EINVAL, "mesh: face label %d out of range (%d labels)", label,
                       m->n_labels);
    size_t cap = m->cap_faces;
    if (grow((void **)&m->f, &cap, m->n_faces + 1, 3 * sizeof(uint32_t)))
        return sp_fail(err, SP_ENOMEM, "mesh: no memory for %zu faces", m->n_faces + 1);
    size_t cap_l = m->cap_faces;
    if (grow((void **)&m->face_label, &cap_l, m->n_faces + 1, sizeof(int32_t)))
        return sp_fail(err, SP_ENOMEM, "mesh: no memory for %zu faces", m->n_faces + 1);
    m->cap_faces = cap < cap_l ? cap : cap_l;
    uint32_t *f = m->f + 3 * m->n_faces;
    f[0] = a;
    f[1] = b;
    f[2] = c;
    m->face_label[m->n_faces] = label;
    m->n_faces++;
    return 0;
}

int sp_mesh_label(sp_mesh *m, const char *name, sp_error *err)
{
    size_t len = name ? strlen(name) : 0;
    if (len == 0 || len >= SP_LABEL_NAME_MAX) {
        sp_fail(err, SP_EINVAL, "mesh: label names have 1 to %d characters",
                SP_LABEL_NAME_MAX - 1);
        return -1;
    }
    for (int i = 0; i < m->n_labels; i++)
        if (strcmp(m->label_names[i], name) == 0)
            return i;
    if (m->n_labels == SP_MESH_MAX_LABELS) {
        sp_fail(err, SP_ELIMIT, "mesh: more than %d labels", SP_MESH_MAX_LABELS);
        return -1;
    }
    memcpy(m->label_names[m->n_labels], name, len + 1);
    return m->n_labels++;
}

int sp_mesh_append(sp_mesh *dst, const sp_mesh *src, sp_error *err)
{
    int map[SP_MESH_MAX_LABELS];
    for (int i = 0; i < src->n_labels; i++)
        if ((map[i] = sp_mesh_label(dst, src->label_names[i], err)) < 0)
            return err ? err->code : SP_ELIMIT;
    uint32_t base = (uint32_t)dst->n_vertices;
    for (size_t i = 0; i < src->n_vertices; i++) {
        const float *p = src->v + 3 * i;
        int rc = sp_mesh_add_vertex(dst, p[0], p[1], p[2], NULL, err);
        if (rc)
            return rc;
    }
    for (size_t i = 0; i < src->n_faces; i++) {
        const uint32_t *f = src->f + 3 * i;
        int32_t l = src->face_label[i];
        int rc = sp_mesh_add_face(dst, base + f[0], base + f[1], base + f[2],
                                  l == SP_LABEL_NONE ? SP_LABEL_NONE : map[l], err);
        if (rc)
            return rc;
    }
    return 0;
}

sp_bounds sp_mesh_bounds(const sp_mesh *m)
{
    return sp_bounds_of_points(m->v, m->n_vertices);
}

double sp_mesh_area(const sp_mesh *m)
{
    double area = 0.0;
    for (size_t i = 0; i < m->n_faces; i++) {
        const float *a = m->v + 3 * m->f[3 * i], *b = m->v + 3 * m->f[3 * i + 1],
                    *c = m->v + 3 * m->f[3 * i + 2];
        double u[3], w[3];
        for (int k = 0; k < 3; k++) {
            u[k] = (double)b[k] - a[k];
            w[k] = (double)c[k] - a[k];
        }
        double x = u[1] * w[2] - u[2] * w[1], y = u[2] * w[0] - u[0] * w[2],
               z = u[0] * w[1] - u[1] * w[0];
        area += 0.5 * sqrt(x * x + y * y + z * z);
    }
    return area;
}
