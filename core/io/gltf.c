#include "gltf.h"

#include <cJSON.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "geometry.h"
#include "lebuf.h"
#include "pointio.h"

enum {
    GLB_MAGIC = 0x46546C67,      /* "glTF" */
    GLB_CHUNK_JSON = 0x4E4F534A, /* "JSON" */
    GLB_CHUNK_BIN = 0x004E4942,  /* "BIN\0" */
    GL_FLOAT = 5126,
    GL_UNSIGNED_INT = 5125,
    GL_ARRAY_BUFFER = 34962,
    GL_ELEMENT_ARRAY_BUFFER = 34963,
    GL_TRIANGLES = 4
};

static double srgb_to_linear(uint8_t v)
{
    double c = v / 255.0;
    return c <= 0.04045 ? c / 12.92 : pow((c + 0.055) / 1.055, 2.4);
}

/* One part: its vertices (indices into the mesh, first-use order) and its triangles
 * (indices into those). Owner: write_parts' locals. */
typedef struct {
    size_t nv, nf;
    uint32_t *vert; /* nv mesh vertex indices */
    uint32_t *tri;  /* 3 nf part-local indices */
} part;

static void add_accessor(cJSON *accessors, int view, int type_gl, size_t count,
                         const char *type, const float *mn, const float *mx)
{
    cJSON *a = cJSON_CreateObject();
    cJSON_AddNumberToObject(a, "bufferView", view);
    cJSON_AddNumberToObject(a, "componentType", type_gl);
    cJSON_AddNumberToObject(a, "count", (double)count);
    cJSON_AddStringToObject(a, "type", type);
    if (mn && mx) {
        double lo[3] = {mn[0], mn[1], mn[2]}, hi[3] = {mx[0], mx[1], mx[2]};
        cJSON_AddItemToObject(a, "min", cJSON_CreateDoubleArray(lo, 3));
        cJSON_AddItemToObject(a, "max", cJSON_CreateDoubleArray(hi, 3));
    }
    cJSON_AddItemToArray(accessors, a);
}

static void add_view(cJSON *views, size_t offset, size_t length, int target)
{
    cJSON *v = cJSON_CreateObject();
    cJSON_AddNumberToObject(v, "buffer", 0);
    cJSON_AddNumberToObject(v, "byteOffset", (double)offset);
    cJSON_AddNumberToObject(v, "byteLength", (double)length);
    cJSON_AddNumberToObject(v, "target", target);
    cJSON_AddItemToArray(views, v);
}

int sp_gltf_write(const char *path, const sp_mesh *m, const float *to_caller, sp_error *err)
{
    if (!m || m->n_faces == 0)
        return sp_fail(err, SP_EINVAL, "%s: a mesh without faces has nothing to write", path);
    float to_file[16];
    if (to_caller && sp_affine_invert(to_caller, to_file))
        return sp_fail(err, SP_EINVAL, "%s: the canonical-to-caller transform is singular",
                       path);
    int n_parts = m->n_labels + 1; /* the last one: faces without a label */
    part *parts = calloc((size_t)n_parts, sizeof *parts);  /* owner: this function */
    uint32_t *local = malloc((m->n_vertices ? m->n_vertices : 1) * sizeof *local); /* owner */
    float *pos = malloc(3 * (m->n_vertices ? m->n_vertices : 1) * sizeof *pos); /* owner */
    sp_lebuf bin = {0};                                     /* owner: this function */
    cJSON *root = NULL;
    char *json = NULL;
    FILE *f = NULL;
    int rc = 0;
    if (!parts || !local || !pos) {
        rc = sp_fail(err, SP_ENOMEM, "%s: no memory for %zu vertices", path, m->n_vertices);
        goto done;
    }
    for (size_t v = 0; v < m->n_vertices; v++) {
        const float *p = m->v + 3 * v;
        if (to_caller)
            sp_affine_apply(to_file, p, pos + 3 * v);
        else
            memcpy(pos + 3 * v, p, 3 * sizeof *p);
        if (!isfinite(pos[3 * v]) || !isfinite(pos[3 * v + 1]) || !isfinite(pos[3 * v + 2])) {
            rc = sp_fail(err, SP_EINVAL, "%s: vertex %zu is not finite", path, v);
            goto done;
        }
    }
    for (size_t t = 0; t < m->n_faces; t++) {
        int32_t l = m->face_label[t];
        parts[l >= 0 && l < m->n_labels ? l : m->n_labels].nf++;
    }
    for (int p = 0; p < n_parts; p++) {
        part *q = &parts[p];
        if (!q->nf)
            continue;
        q->tri = malloc(3 * q->nf * sizeof *q->tri);
        q->vert = malloc(3 * q->nf * sizeof *q->vert);
        if (!q->tri || !q->vert) {
            rc = sp_fail(err, SP_ENOMEM, "%s: no memory for part %d", path, p);
            goto done;
        }
        for (size_t v = 0; v < m->n_vertices; v++)
            local[v] = UINT32_MAX;
        size_t k = 0;
        for (size_t t = 0; t < m->n_faces; t++) {
            int32_t l = m->face_label[t];
            if ((l >= 0 && l < m->n_labels ? l : m->n_labels) != p)
                continue;
            for (int c = 0; c < 3; c++) {
                uint32_t v = m->f[3 * t + c];
                if (local[v] == UINT32_MAX) {
                    local[v] = (uint32_t)q->nv;
                    q->vert[q->nv++] = v;
                }
                q->tri[3 * k + c] = local[v];
            }
            k++;
        }
    }

    root = cJSON_CreateObject();
    cJSON *asset = cJSON_AddObjectToObject(root, "asset");
    cJSON_AddStringToObject(asset, "version", "2.0");
    cJSON_AddStringToObject(asset, "generator", "scanparse");
    cJSON_AddNumberToObject(root, "scene", 0);
    cJSON *scene = cJSON_CreateObject();
    cJSON *scene_nodes = cJSON_AddArrayToObject(scene, "nodes");
    cJSON_AddItemToArray(scene_nodes, cJSON_CreateNumber(0));
    cJSON *scenes = cJSON_AddArrayToObject(root, "scenes");
    cJSON_AddItemToArray(scenes, scene);
    cJSON *nodes = cJSON_AddArrayToObject(root, "nodes");
    cJSON *meshes = cJSON_AddArrayToObject(root, "meshes");
    cJSON *materials = cJSON_AddArrayToObject(root, "materials");
    cJSON *accessors = cJSON_AddArrayToObject(root, "accessors");
    cJSON *views = cJSON_AddArrayToObject(root, "bufferViews");
    cJSON *top = cJSON_CreateObject();
    cJSON_AddStringToObject(top, "name", "scanparse");
    cJSON *children = cJSON_AddArrayToObject(top, "children");
    if (to_caller) {
        double d[16];
        for (int i = 0; i < 16; i++)
            d[i] = to_caller[i];
        cJSON *extras = cJSON_AddObjectToObject(top, "extras");
        cJSON_AddItemToObject(extras, "canonical_to_caller", cJSON_CreateDoubleArray(d, 16));
    }
    cJSON_AddItemToArray(nodes, top);
    int n_written = 0;
    for (int p = 0; p < n_parts; p++) {
        part *q = &parts[p];
        if (!q->nf)
            continue;
        const char *name = p < m->n_labels ? m->label_names[p] : "unlabelled";
        float mn[3] = {INFINITY, INFINITY, INFINITY}, mx[3] = {-INFINITY, -INFINITY, -INFINITY};
        float *nrm = calloc(3 * q->nv, sizeof *nrm); /* owner: this loop turn */
        if (!nrm) {
            rc = sp_fail(err, SP_ENOMEM, "%s: no memory for normals", path);
            goto done;
        }
        for (size_t t = 0; t < q->nf; t++) {
            const float *a = pos + 3 * q->vert[q->tri[3 * t]];
            const float *b = pos + 3 * q->vert[q->tri[3 * t + 1]];
            const float *c = pos + 3 * q->vert[q->tri[3 * t + 2]];
            float u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
            float w[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
            float n[3] = {u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2],
                          u[0] * w[1] - u[1] * w[0]};
            for (int k = 0; k < 3; k++)
                for (int r = 0; r < 3; r++)
                    nrm[3 * q->tri[3 * t + k] + r] += n[r];
        }
        size_t off_pos = bin.n;
        for (size_t v = 0; v < q->nv; v++) {
            const float *p3 = pos + 3 * q->vert[v];
            for (int r = 0; r < 3; r++) {
                mn[r] = fminf(mn[r], p3[r]);
                mx[r] = fmaxf(mx[r], p3[r]);
            }
            sp_lebuf_f32s(&bin, p3, 3);
        }
        size_t off_nrm = bin.n;
        for (size_t v = 0; v < q->nv; v++) {
            float *n = nrm + 3 * v;
            double len = sqrt((double)n[0] * n[0] + (double)n[1] * n[1] + (double)n[2] * n[2]);
            float unit[3] = {0, 1, 0};
            if (len > 1e-20)
                for (int r = 0; r < 3; r++)
                    unit[r] = (float)(n[r] / len);
            sp_lebuf_f32s(&bin, unit, 3);
        }
        free(nrm);
        size_t off_idx = bin.n;
        for (size_t i = 0; i < 3 * q->nf; i++)
            sp_lebuf_u32(&bin, q->tri[i]);
        int view0 = cJSON_GetArraySize(views), acc0 = cJSON_GetArraySize(accessors);
        add_view(views, off_pos, off_nrm - off_pos, GL_ARRAY_BUFFER);
        add_view(views, off_nrm, off_idx - off_nrm, GL_ARRAY_BUFFER);
        add_view(views, off_idx, bin.n - off_idx, GL_ELEMENT_ARRAY_BUFFER);
        add_accessor(accessors, view0, GL_FLOAT, q->nv, "VEC3", mn, mx);
        add_accessor(accessors, view0 + 1, GL_FLOAT, q->nv, "VEC3", NULL, NULL);
        add_accessor(accessors, view0 + 2, GL_UNSIGNED_INT, 3 * q->nf, "SCALAR", NULL, NULL);

        uint8_t rgb[3];
        sp_points_label_colour(p < m->n_labels ? p : SP_LABEL_NONE, rgb);
        cJSON *mat = cJSON_CreateObject();
        cJSON_AddStringToObject(mat, "name", name);
        cJSON *pbr = cJSON_AddObjectToObject(mat, "pbrMetallicRoughness");
        double colour[4] = {srgb_to_linear(rgb[0]), srgb_to_linear(rgb[1]),
                            srgb_to_linear(rgb[2]), 1.0};
        cJSON_AddItemToObject(pbr, "baseColorFactor", cJSON_CreateDoubleArray(colour, 4));
        cJSON_AddNumberToObject(pbr, "metallicFactor", 0.0);
        cJSON_AddNumberToObject(pbr, "roughnessFactor", 0.8);
        cJSON_AddItemToArray(materials, mat);

        cJSON *mesh = cJSON_CreateObject();
        cJSON_AddStringToObject(mesh, "name", name);
        cJSON *prims = cJSON_AddArrayToObject(mesh, "primitives");
        cJSON *prim = cJSON_CreateObject();
        cJSON *attr = cJSON_AddObjectToObject(prim, "attributes");
        cJSON_AddNumberToObject(attr, "POSITION", acc0);
        cJSON_AddNumberToObject(attr, "NORMAL", acc0 + 1);
        cJSON_AddNumberToObject(prim, "indices", acc0 + 2);
        cJSON_AddNumberToObject(prim, "material", n_written);
        cJSON_AddNumberToObject(prim, "mode", GL_TRIANGLES);
        cJSON_AddItemToArray(prims, prim);
        cJSON_AddItemToArray(meshes, mesh);

        cJSON *node = cJSON_CreateObject();
        cJSON_AddStringToObject(node, "name", name);
        cJSON_AddNumberToObject(node, "mesh", n_written);
        cJSON_AddItemToArray(nodes, node);
        cJSON_AddItemToArray(children, cJSON_CreateNumber(1 + n_written));
        n_written++;
    }
    if (bin.failed) {
        rc = sp_fail(err, SP_ENOMEM, "%s: no memory for the binary chunk", path);
        goto done;
    }
    cJSON *buffers = cJSON_AddArrayToObject(root, "buffers");
    cJSON *buffer = cJSON_CreateObject();
    cJSON_AddNumberToObject(buffer, "byteLength", (double)bin.n);
    cJSON_AddItemToArray(buffers, buffer);
    json = cJSON_PrintUnformatted(root);
    if (!json) {
        rc = sp_fail(err, SP_ENOMEM, "%s: no memory for the JSON chunk", path);
        goto done;
    }
    size_t json_len = strlen(json), json_pad = (4 - json_len % 4) % 4;
    size_t bin_pad = (4 - bin.n % 4) % 4;
    size_t total = 12 + 8 + json_len + json_pad + 8 + bin.n + bin_pad;
    if (total > UINT32_MAX) {
        rc = sp_fail(err, SP_ELIMIT, "%s: %zu bytes, over glb's 4 GiB", path, total);
        goto done;
    }
    sp_lebuf head = {0}; /* owner: this block */
    sp_lebuf_u32(&head, GLB_MAGIC);
    sp_lebuf_u32(&head, 2);
    sp_lebuf_u32(&head, (uint32_t)total);
    sp_lebuf_u32(&head, (uint32_t)(json_len + json_pad));
    sp_lebuf_u32(&head, GLB_CHUNK_JSON);
    sp_lebuf_put(&head, json, json_len);
    sp_lebuf_put(&head, "   ", json_pad);
    sp_lebuf_u32(&head, (uint32_t)(bin.n + bin_pad));
    sp_lebuf_u32(&head, GLB_CHUNK_BIN);
    f = fopen(path, "wb");
    int ok = f && !head.failed && fwrite(head.p, 1, head.n, f) == head.n &&
             fwrite(bin.p, 1, bin.n, f) == bin.n && fwrite("\0\0\0", 1, bin_pad, f) == bin_pad;
    free(head.p);
    if (f && fclose(f))
        ok = 0;
    if (!ok) {
        rc = sp_fail(err, SP_EIO, "%s: %s", path, errno ? strerror(errno) : "cannot write");
        remove(path);
    }
done:
    if (parts)
        for (int p = 0; p < n_parts; p++) {
            free(parts[p].tri);
            free(parts[p].vert);
        }
    free(parts);
    free(local);
    free(pos);
    free(bin.p);
    cJSON_free(json);
    cJSON_Delete(root);
    return rc;
}
