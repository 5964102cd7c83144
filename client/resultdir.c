/* resultdir.c - the one result folder (resultdir.h). */
#include "resultdir.h"

#include <errno.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <dirent.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cJSON.h>

#include "gltf.h"
#include "mesh.h"
#include "meshio.h"
#include "pointio.h"
#include "scene.h"

typedef struct {
    char *msg;
    size_t cap;
} sink;

static int fail(sink *s, const char *fmt, ...) __attribute__((format(printf, 2, 3)));

static int fail(sink *s, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(s->msg, s->cap, fmt, ap);
    va_end(ap);
    return -1;
}

static int wrote(const char *path)
{
    printf("wrote: %s\n", path);
    return 0;
}

/* The reply header, minus its frame list, as the result's JSON document. */
static int write_template_json(sink *a, const sp_proto_frame *header, const char *path)
{
    cJSON *root = cJSON_ParseWithLength(header->data, header->size);
    if (!root)
        return fail(a, "%s: the reply header does not parse", path);
    cJSON_DeleteItemFromObjectCaseSensitive(root, "frames");
    char *text = cJSON_Print(root);
    cJSON_Delete(root);
    if (!text)
        return fail(a, "%s: no memory", path);
    FILE *f = fopen(path, "w");
    int bad = !f || fputs(text, f) < 0 || fputc('\n', f) < 0;
    if (f && fclose(f))
        bad = 1;
    cJSON_free(text);
    if (bad) {
        remove(path);
        return fail(a, "%s: %s", path, strerror(errno));
    }
    return wrote(path);
}

/* Each box as 12 labelled triangles (outward normals), its corners moved by the row-major
 * 4x4 transform when one is given (parse: canonical frame -> the scan's). */
static int boxes_mesh(const sp_proto_box *boxes, int n, const double *to_caller, sp_mesh *m,
                      sp_error *err)
{
    static const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                                    {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
    sp_mesh_init(m);
    for (int b = 0; b < n; b++) {
        int label = sp_mesh_label(m, boxes[b].label, err);
        if (label < 0)
            return err->code;
        uint32_t v0 = 0;
        for (int k = 0; k < 8; k++) {
            float p[3];
            for (int ax = 0; ax < 3; ax++)
                p[ax] = boxes[b].centre[ax] + (((k >> ax) & 1) ? 0.5f : -0.5f) * boxes[b].size[ax];
            if (to_caller) {
                float q[3];
                for (int r = 0; r < 3; r++)
                    q[r] = (float)(to_caller[4 * r] * p[0] + to_caller[4 * r + 1] * p[1] +
                                   to_caller[4 * r + 2] * p[2] + to_caller[4 * r + 3]);
                memcpy(p, q, sizeof p);
            }
            uint32_t idx;
            int rc = sp_mesh_add_vertex(m, p[0], p[1], p[2], &idx, err);
            if (rc)
                return rc;
            if (k == 0)
                v0 = idx;
        }
        for (int q = 0; q < 6; q++) {
            const int *c = quads[q];
            int rc = sp_mesh_add_face(m, v0 + c[0], v0 + c[1], v0 + c[2], label, err);
            if (!rc)
                rc = sp_mesh_add_face(m, v0 + c[0], v0 + c[2], v0 + c[3], label, err);
            if (rc)
                return rc;
        }
    }
    return 0;
}

static int write_mesh_pair(sink *a, const sp_mesh *m, const char *dir, const char *what)
{
    const char *exts[2] = {"obj", "ply"};
    for (int i = 0; i < 2; i++) {
        char path[4096];
        snprintf(path, sizeof path, "%s/%s.%s", dir, what, exts[i]);
        sp_error err = {0};
        if (sp_mesh_write(path, m, &err))
            return fail(a, "%s", err.msg);
        wrote(path);
    }
    return 0;
}

static int write_points(sink *a, const float *xyz, size_t n, const int32_t *labels,
                        const char (*names)[SP_PROTO_NAME_MAX], int n_names, const char *dir)
{
    char path[4096];
    snprintf(path, sizeof path, "%s/points.ply", dir);
    const char *ptrs[SP_PROTO_MAX_LABELS];
    for (int i = 0; i < n_names; i++)
        ptrs[i] = names[i];
    sp_error err = {0};
    if (sp_points_write_ply(path, xyz, n, labels, NULL, ptrs, n_names, &err))
        return fail(a, "%s", err.msg);
    wrote(path);
    /* the same points as PCD (binary; the part colours as rgb), for PCL and ROS tools */
    snprintf(path, sizeof path, "%s/points.pcd", dir);
    uint8_t *rgb = malloc(3 * n + 3);
    if (!rgb)
        return fail(a, "%s: no memory", path);
    for (size_t i = 0; i < n; i++)
        sp_points_label_colour(labels ? labels[i] : SP_LABEL_NONE, rgb + 3 * i);
    int rc = n ? sp_points_write_pcd(path, xyz, rgb, n, SP_PCD_BINARY, &err) : 0;
    free(rgb);
    if (rc)
        return fail(a, "%s", err.msg);
    return n ? wrote(path) : 0;
}

static int ensure_dir(sink *a, const char *dir)
{
    struct stat st;
    if (stat(dir, &st) == 0)
        return S_ISDIR(st.st_mode) ? 0 : fail(a, "%s: not a folder", dir);
    if (mkdir(dir, 0777) && errno != EEXIST)
        return fail(a, "%s: %s", dir, strerror(errno));
    return 0;
}

int sp_resultdir_write(const char *dir, const sp_proto_frame *header, const sp_proto_reply *r,
                       const float *xyz, size_t n, char *msg, size_t cap)
{
    sink s = {msg, cap}, *a = &s;
    int rc;
    msg[0] = '\0';
    if ((rc = ensure_dir(a, dir)))
        goto done;
    char path[4096];
    snprintf(path, sizeof path, "%s/template.json", dir);
    if ((rc = write_template_json(a, header, path)))
        goto done;
    const sp_proto_box *boxes;
    const double *to_caller = NULL;
    int n_boxes;
    if (r->type == SP_PROTO_T_FIT) {
        const sp_proto_fit_reply *f = &r->fit;
        if ((rc = write_points(a, xyz, n, f->point_labels, f->labels, f->n_labels, dir)))
            goto done;
        boxes = f->boxes;
        n_boxes = f->n_boxes;
    } else {
        const sp_proto_parse_reply *p = &r->parse;
        if (p->point_labels && (rc = write_points(a, xyz, n, p->point_labels, p->labels,
                                                  p->n_labels, dir)))
            goto done;
        if (p->has_mesh) {
            sp_mesh m;
            sp_error err = {0};
            sp_mesh_init(&m);
            for (int i = 0; i < p->n_labels && !err.code; i++)
                sp_mesh_label(&m, p->labels[i], &err);
            for (size_t v = 0; v < p->n_vertices && !err.code; v++) {
                uint32_t idx;
                sp_mesh_add_vertex(&m, p->vertices[3 * v], p->vertices[3 * v + 1],
                                   p->vertices[3 * v + 2], &idx, &err);
            }
            for (size_t f = 0; f < p->n_faces && !err.code; f++)
                sp_mesh_add_face(&m, p->faces[3 * f], p->faces[3 * f + 1], p->faces[3 * f + 2],
                                 p->face_labels[f], &err);
            rc = err.code ? fail(a, "mesh: %s", err.msg)
                          : write_mesh_pair(a, &m, dir, "mesh");
            if (!rc && m.n_faces) {
                float to_caller_f[16];
                for (int k = 0; k < 16; k++)
                    to_caller_f[k] = (float)p->to_caller[k];
                snprintf(path, sizeof path, "%s/mesh.glb", dir);
                rc = sp_gltf_write(path, &m, to_caller_f, &err) ? fail(a, "%s", err.msg)
                                                              : wrote(path);
            }
            sp_mesh_clear(&m);
            if (rc)
                goto done;
        }
        boxes = p->boxes;
        n_boxes = p->n_boxes;
        to_caller = p->to_caller;
    }
    sp_mesh bm;
    sp_error err = {0};
    if (boxes_mesh(boxes, n_boxes, to_caller, &bm, &err))
        rc = fail(a, "boxes: %s", err.msg);
    else
        rc = write_mesh_pair(a, &bm, dir, "boxes");
    sp_mesh_clear(&bm);
done:
    return rc ? -1 : 0;
}

int sp_scenedir_write(const char *dir, const sp_proto_frame *header,
                      const sp_proto_scene_reply *s, const float *xyz, const uint8_t *rgb,
                      size_t n, char *msg, size_t cap)
{
    sink sk = {msg, cap}, *a = &sk;
    msg[0] = '\0';
    if (ensure_dir(a, dir))
        return -1;
    char path[4096];
    snprintf(path, sizeof path, "%s/objects.json", dir);
    if (write_template_json(a, header, path))
        return -1;
    sp_error err = {0};
    sp_mesh mesh;
    sp_mesh_init(&mesh);
    int rc = 0;
    for (int i = 0; i < s->n_mesh_labels && !rc; i++)
        rc = sp_mesh_label(&mesh, s->mesh_labels[i], &err) < 0;
    for (size_t v = 0; v < s->n_vertices && !rc; v++)
        rc = sp_mesh_add_vertex(&mesh, s->vertices[3 * v], s->vertices[3 * v + 1],
                                s->vertices[3 * v + 2], NULL, &err) != 0;
    for (size_t f = 0; f < s->n_faces && !rc; f++)
        rc = sp_mesh_add_face(&mesh, s->faces[3 * f], s->faces[3 * f + 1], s->faces[3 * f + 2],
                              s->face_labels[f], &err) != 0;
    static const char *const kinds[2] = {"scene.ply", "scene.obj"};
    for (int k = 0; k < 2 && !rc; k++) {
        snprintf(path, sizeof path, "%s/%s", dir, kinds[k]);
        rc = sp_scene_write_merged(path, xyz, rgb, n, s->point_objects, &mesh, s->face_objects,
                                   &err) != 0;
        if (!rc)
            wrote(path);
    }
    sp_mesh_clear(&mesh);
    if (rc)
        return fail(a, "%s", err.msg);
    /* the frame's points with depth, labelled by object (-1 background) */
    snprintf(path, sizeof path, "%s/frame.ply", dir);
    float *v = malloc(12 * n + 12);
    int32_t *l = malloc(4 * n + 4);
    size_t nv = 0;
    for (size_t i = 0; v && l && i < n; i++)
        if (s->point_objects[i] != SP_SCENE_NO_DEPTH) {
            memcpy(v + 3 * nv, xyz + 3 * i, 12);
            l[nv++] = s->point_objects[i];
        }
    rc = !v || !l ? sp_fail(&err, SP_ENOMEM, "no memory for %zu points", n)
                  : sp_points_write_ply(path, v, nv, l, NULL, NULL, 0, &err);
    free(v);
    free(l);
    if (rc)
        return fail(a, "%s", err.msg);
    wrote(path);
    if (s->n_inferred) {
        snprintf(path, sizeof path, "%s/completed.ply", dir);
        if (sp_scene_write_completed(path, xyz, n, s->inferred, s->n_inferred, &err))
            return fail(a, "%s", err.msg);
        wrote(path);
    }
    return 0;
}

static int list_push(sp_scan_list *l, const char *path)
{
    if (l->n == l->cap) {
        int cap = l->cap ? 2 * l->cap : 16;
        char **grown = realloc(l->paths, (size_t)cap * sizeof *grown);
        if (!grown)
            return -1;
        l->paths = grown;
        l->cap = cap;
    }
    return (l->paths[l->n] = strdup(path)) ? (l->n++, 0) : -1;
}

static int point_file(const char *name)
{
    const char *dot = strrchr(name, '.');
    return dot && (!strcasecmp(dot, ".ply") || !strcasecmp(dot, ".pcd") ||
                   !strcasecmp(dot, ".xyz") || !strcasecmp(dot, ".obj"));
}

static int cmp_str(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

int sp_scan_list_add(sp_scan_list *l, const char *arg, char *msg, size_t cap)
{
    struct stat st;
    if (stat(arg, &st) != 0 || !S_ISDIR(st.st_mode))
        return list_push(l, arg) ? (snprintf(msg, cap, "no memory"), -1) : 0;
    DIR *d = opendir(arg);
    if (!d) {
        snprintf(msg, cap, "%s: %s", arg, strerror(errno));
        return -1;
    }
    int first = l->n, rc = 0;
    struct dirent *e;
    while (!rc && (e = readdir(d))) {
        if (e->d_name[0] == '.' || !point_file(e->d_name))
            continue;
        char path[4096];
        snprintf(path, sizeof path, "%s%s%s", arg, arg[strlen(arg) - 1] == '/' ? "" : "/",
                 e->d_name);
        rc = list_push(l, path);
    }
    closedir(d);
    if (rc) {
        snprintf(msg, cap, "no memory");
        return -1;
    }
    if (l->n == first) {
        snprintf(msg, cap, "%s: no .ply, .pcd, .xyz or .obj files in this folder", arg);
        return -1;
    }
    qsort(l->paths + first, (size_t)(l->n - first), sizeof *l->paths, cmp_str);
    l->from_folder = 1;
    return 0;
}

void sp_scan_list_clear(sp_scan_list *l)
{
    for (int i = 0; i < l->n; i++)
        free(l->paths[i]);
    free(l->paths);
    memset(l, 0, sizeof *l);
}

void sp_scan_stem(const char *path, char *out, size_t cap)
{
    const char *base = strrchr(path, '/');
    base = base ? base + 1 : path;
    snprintf(out, cap, "%s", base);
    char *dot = strrchr(out, '.');
    if (dot && dot != out)
        *dot = '\0';
}

void sp_scan_progress(int i, int n, const char *path)
{
    if (isatty(2))
        fprintf(stderr, "[%d/%d] %s\n", i, n, path);
}
