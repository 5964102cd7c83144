#include "render.h"

#include <cJSON.h>
#include <dirent.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "fileio.h"
#include "geometry.h"
#include "meshio.h"
#include "pointio.h"

void sp_render_label_colour(int label, uint8_t rgb[3])
{
    sp_points_label_colour(label, rgb);
}

void sp_render_options_default(sp_render_options *o)
{
    o->azimuth_deg = 35;
    o->elevation_deg = 25;
    o->panel = 360;
    o->layout = SP_RENDER_SIDE_BY_SIDE;
    o->legend = 1;
}

int sp_render_parse_view(const char *text, sp_render_options *o)
{
    static const struct {
        const char *name;
        float az, el;
    } named[] = {{"three-quarter", 35, 25}, {"front", 0, 0},  {"back", 180, 0},
                 {"left", -90, 0},          {"right", 90, 0}, {"top", 0, 89.9f}};
    for (size_t i = 0; i < sizeof named / sizeof named[0]; i++)
        if (!strcmp(text, named[i].name)) {
            o->azimuth_deg = named[i].az;
            o->elevation_deg = named[i].el;
            return 0;
        }
    char *end;
    double az = strtod(text, &end);
    if (end == text || *end != ',')
        return -1;
    const char *s = end + 1;
    double el = strtod(s, &end);
    if (end == s || *end || !isfinite(az) || !(el >= -90 && el <= 90) || fabs(az) > 720)
        return -1;
    o->azimuth_deg = (float)az;
    o->elevation_deg = (float)(fabs(el) > 89.9 ? (el > 0 ? 89.9 : -89.9) : el);
    return 0;
}

/* ------------------------------------------------------------------ loading */

static int top(const sp_render_options *o);

void sp_render_scene_clear(sp_render_scene *s)
{
    free(s->xyz);
    free(s->point_label);
    sp_mesh_clear(&s->mesh);
    memset(s, 0, sizeof *s);
}

static int label_index(sp_render_scene *s, const char *name, sp_error *err)
{
    for (int i = 0; i < s->n_labels; i++)
        if (!strcmp(s->labels[i], name))
            return i;
    if (s->n_labels == SP_MESH_MAX_LABELS)
        return sp_fail(err, SP_ELIMIT, "more than %d part labels", SP_MESH_MAX_LABELS), -1;
    snprintf(s->labels[s->n_labels], SP_LABEL_NAME_MAX, "%s", name);
    return s->n_labels++;
}

static int read_vec(const cJSON *o, const char *key, float *out, int n)
{
    const cJSON *a = cJSON_GetObjectItemCaseSensitive(o, key);
    if (!cJSON_IsArray(a) || cJSON_GetArraySize(a) != n)
        return -1;
    for (int i = 0; i < n; i++) {
        const cJSON *v = cJSON_GetArrayItem(a, i);
        if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble))
            return -1;
        out[i] = (float)v->valuedouble;
    }
    return 0;
}

static int file_exists(const char *path)
{
    struct stat st;
    return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

/* The JSON path and the prefix of the other files: "" (scanparse-local) or "STEM.". */
static int find_result(const char *dir, const char *stem, char *json, size_t cap, char *prefix,
                       size_t pcap, sp_error *err)
{
    if (stem) {
        snprintf(json, cap, "%s/%s.template.json", dir, stem);
        snprintf(prefix, pcap, "%s.", stem);
        if (!file_exists(json))
            return sp_fail(err, SP_EIO, "%s: no such result file", json);
        return 0;
    }
    snprintf(json, cap, "%s/template.json", dir);
    prefix[0] = '\0';
    if (file_exists(json))
        return 0;
    DIR *d = opendir(dir);
    if (!d)
        return sp_fail(err, SP_EIO, "%s: %s", dir, strerror(errno));
    int found = 0;
    char first[256] = "", second[256] = "";
    for (struct dirent *e; (e = readdir(d));) {
        size_t n = strlen(e->d_name), k = strlen(".template.json");
        if (n <= k || strcmp(e->d_name + n - k, ".template.json") || n - k >= sizeof first)
            continue;
        /* readdir's order is arbitrary: keep the names sorted so the choice is stable */
        char name[256];
        snprintf(name, sizeof name, "%.*s", (int)(n - k), e->d_name);
        if (!found || strcmp(name, first) < 0) {
            snprintf(second, sizeof second, "%s", first);
            snprintf(first, sizeof first, "%s", name);
        } else if (found == 1 || strcmp(name, second) < 0) {
            snprintf(second, sizeof second, "%s", name);
        }
        found++;
    }
    closedir(d);
    if (found == 0)
        return sp_fail(err, SP_EIO, "%s: no template.json or STEM.template.json: not a result "
                       "folder of scanparse parse, fit or scanparse-local", dir);
    if (found > 1)
        return sp_fail(err, SP_EINVAL, "%s: %d results (%s, %s, ...): choose one with --stem",
                       dir, found, first, second);
    snprintf(json, cap, "%s/%s.template.json", dir, first);
    snprintf(prefix, pcap, "%s.", first);
    return 0;
}

/* Boxes, labels, transform and title from either JSON form (see render.h). */
static int load_json(const char *path, sp_render_scene *s, float to_canonical[16],
                     sp_error *err)
{
    size_t n;
    char *text = sp_read_file(path, (size_t)16 << 20, &n, err); /* owner: this function */
    if (!text)
        return err->code;
    cJSON *root = cJSON_ParseWithLength(text, n);
    free(text);
    int rc = 0;
    if (!cJSON_IsObject(root)) {
        rc = sp_fail(err, SP_EFORMAT, "%s: not a JSON object", path);
        goto done;
    }
    const cJSON *t = cJSON_GetObjectItemCaseSensitive(root, "template");
    const cJSON *boxes, *name, *family, *m;
    const char *centre_key;
    if (cJSON_IsObject(t)) { /* the reply header (client) */
        name = cJSON_GetObjectItemCaseSensitive(t, "name");
        family = cJSON_GetObjectItemCaseSensitive(t, "family");
        if (!cJSON_IsString(family))
            family = cJSON_GetArrayItem(cJSON_GetObjectItemCaseSensitive(t, "families"), 0);
        boxes = cJSON_GetObjectItemCaseSensitive(t, "boxes");
        m = cJSON_GetObjectItemCaseSensitive(t, "to_caller");
        centre_key = "centre";
    } else { /* sp_results_json (scanparse-local) */
        name = t;
        family = cJSON_GetObjectItemCaseSensitive(root, "family");
        boxes = cJSON_GetObjectItemCaseSensitive(root, "boxes");
        m = cJSON_GetObjectItemCaseSensitive(root, "canonical_to_caller");
        centre_key = "centre_canonical";
    }
    if (!cJSON_IsString(name) || !cJSON_IsArray(boxes)) {
        rc = sp_fail(err, SP_EFORMAT, "%s: no template name or boxes: not a scanparse result",
                     path);
        goto done;
    }
    float to_caller[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    if (m && (read_vec(cJSON_IsObject(t) ? t : root,
                       cJSON_IsObject(t) ? "to_caller" : "canonical_to_caller", to_caller, 16) ||
              sp_affine_invert(to_caller, to_canonical))) {
        rc = sp_fail(err, SP_EFORMAT, "%s: the canonical-to-scan transform is not 16 numbers "
                     "of an invertible affine map", path);
        goto done;
    }
    if (!m)
        memcpy(to_canonical, to_caller, sizeof to_caller);
    const cJSON *labels = cJSON_GetObjectItemCaseSensitive(root, "labels");
    for (int i = 0; i < cJSON_GetArraySize(labels); i++) {
        const cJSON *l = cJSON_GetArrayItem(labels, i);
        if (!cJSON_IsString(l) || !l->valuestring[0]) {
            rc = sp_fail(err, SP_EFORMAT, "%s: labels[%d] is not a name", path, i);
            goto done;
        }
        if (label_index(s, l->valuestring, err) < 0) {
            rc = err->code;
            goto done;
        }
    }
    int nb = cJSON_GetArraySize(boxes);
    if (nb > SP_RENDER_MAX_BOXES) {
        rc = sp_fail(err, SP_ELIMIT, "%s: %d boxes, at most %d drawn", path, nb,
                     SP_RENDER_MAX_BOXES);
        goto done;
    }
    for (int b = 0; b < nb; b++) {
        const cJSON *box = cJSON_GetArrayItem(boxes, b);
        const cJSON *label = cJSON_GetObjectItemCaseSensitive(box, "label");
        float c[3], sz[3];
        if (read_vec(box, centre_key, c, 3) || read_vec(box, "size", sz, 3) ||
            !cJSON_IsString(label) || !label->valuestring[0]) {
            rc = sp_fail(err, SP_EFORMAT, "%s: boxes[%d]: needs label, %s and size", path, b,
                         centre_key);
            goto done;
        }
        if ((s->box_label[b] = label_index(s, label->valuestring, err)) < 0) {
            rc = err->code;
            goto done;
        }
        for (int k = 0; k < 8; k++)
            for (int ax = 0; ax < 3; ax++)
                s->box[b][k][ax] = c[ax] + (((k >> ax) & 1) ? 0.5f : -0.5f) * sz[ax];
        s->n_boxes++;
    }
    const cJSON *energy = cJSON_GetObjectItemCaseSensitive(
        cJSON_GetObjectItemCaseSensitive(root, "energy"), "total");
    snprintf(s->title, sizeof s->title, "%.60s (%.40s)", name->valuestring,
             cJSON_IsString(family) ? family->valuestring : "?");
    if (cJSON_IsNumber(energy)) {
        size_t k = strlen(s->title);
        snprintf(s->title + k, sizeof s->title - k, ", energy %.4f", energy->valuedouble);
    }
done:
    cJSON_Delete(root);
    return rc;
}

int sp_render_scene_set_mesh(sp_render_scene *s, const sp_mesh *m, const float *to_canonical,
                             sp_error *err)
{
    static const float identity[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    if (!to_canonical)
        to_canonical = identity;
    sp_mesh_clear(&s->mesh);
    sp_mesh_init(&s->mesh);
    int map[SP_MESH_MAX_LABELS], rc = 0;
    for (int l = 0; l < m->n_labels && !rc; l++)
        if ((map[l] = label_index(s, m->label_names[l], err)) < 0)
            rc = err->code;
    /* the scene mesh names the scene's labels in their order, so indices agree */
    for (int l = 0; l < s->n_labels && !rc; l++)
        rc = sp_mesh_label(&s->mesh, s->labels[l], err) < 0 ? err->code : 0;
    for (size_t v = 0; v < m->n_vertices && !rc; v++) {
        float q[3];
        uint32_t idx;
        sp_affine_apply(to_canonical, m->v + 3 * v, q);
        rc = sp_mesh_add_vertex(&s->mesh, q[0], q[1], q[2], &idx, err);
    }
    for (size_t f = 0; f < m->n_faces && !rc; f++) {
        int32_t l = m->face_label[f];
        rc = sp_mesh_add_face(&s->mesh, m->f[3 * f], m->f[3 * f + 1], m->f[3 * f + 2],
                              l >= 0 && l < m->n_labels ? map[l] : SP_LABEL_NONE, err);
    }
    if (rc) {
        sp_mesh_clear(&s->mesh);
        sp_mesh_init(&s->mesh);
    }
    return rc;
}

void sp_render_panel_rect(const sp_render_options *o, int panel, int rect[4])
{
    rect[0] = panel * o->panel;
    rect[1] = top(o);
    rect[2] = o->panel;
    rect[3] = o->panel;
}

/* A scene folder (objects.json of `scanparse scene` or `scanparse-local scene`): the
 * frame's points grey (frame.ply), each object's boxes (its fitted template, moved by its
 * to_scene) and meshes in place (scene.ply: the recovered meshes), all turned so that the
 * frame's up is the picture's +Y. */
static int load_scene_folder(const char *dir, sp_render_scene *s, sp_error *err)
{
    char path[4400];
    snprintf(path, sizeof path, "%s/objects.json", dir);
    size_t n;
    char *text = sp_read_file(path, (size_t)64 << 20, &n, err); /* owner: this function */
    if (!text)
        return err->code;
    cJSON *root = cJSON_ParseWithLength(text, n);
    free(text);
    int rc = 0;
    const cJSON *objs = cJSON_GetObjectItemCaseSensitive(root, "objects");
    float up[3] = {0, 1, 0};
    if (!cJSON_IsArray(objs)) {
        rc = sp_fail(err, SP_EFORMAT, "%s: no objects: not a scene folder", path);
        goto done;
    }
    read_vec(cJSON_GetObjectItemCaseSensitive(root, "up"), "vector", up, 3);
    /* a rotation taking up to +Y: rows x', y' = up, z' (right-handed) */
    float len = sqrtf(up[0] * up[0] + up[1] * up[1] + up[2] * up[2]);
    if (!(len > 0))
        up[0] = 0, up[1] = 1, up[2] = 0, len = 1;
    float y[3] = {up[0] / len, up[1] / len, up[2] / len};
    float a[3] = {fabsf(y[0]) < 0.9f ? 1.0f : 0.0f, fabsf(y[0]) < 0.9f ? 0.0f : 1.0f, 0};
    float z[3] = {a[1] * y[2] - a[2] * y[1], a[2] * y[0] - a[0] * y[2], a[0] * y[1] - a[1] * y[0]};
    float zl = sqrtf(z[0] * z[0] + z[1] * z[1] + z[2] * z[2]);
    for (int k = 0; k < 3; k++)
        z[k] /= zl;
    float x[3] = {y[1] * z[2] - y[2] * z[1], y[2] * z[0] - y[0] * z[2], y[0] * z[1] - y[1] * z[0]};
    float to_view[16] = {x[0], x[1], x[2], 0, y[0], y[1], y[2], 0, z[0], z[1], z[2], 0, 0, 0, 0, 1};
    int k = 0;
    const cJSON *o;
    cJSON_ArrayForEach(o, objs) {
        const cJSON *st = cJSON_GetObjectItemCaseSensitive(o, "status");
        const cJSON *bs = cJSON_GetObjectItemCaseSensitive(o, "boxes");
        const cJSON *fam = cJSON_GetObjectItemCaseSensitive(o, "family");
        float m[16];
        if (!cJSON_IsString(st) || strcmp(st->valuestring, "ok") || !cJSON_IsArray(bs) ||
            read_vec(o, "to_scene", m, 16))
            continue;
        char name[64];
        snprintf(name, sizeof name, "%d %.40s", k++,
                 cJSON_IsString(fam) ? fam->valuestring : "object");
        int label = label_index(s, name, err);
        if (label < 0) {
            rc = err->code;
            goto done;
        }
        const cJSON *b;
        cJSON_ArrayForEach(b, bs) {
            float c[3], sz[3];
            if (s->n_boxes == SP_RENDER_MAX_BOXES || read_vec(b, "centre", c, 3) ||
                read_vec(b, "size", sz, 3))
                break;
            for (int q = 0; q < 8; q++) {
                float p[3], w[3];
                for (int ax = 0; ax < 3; ax++)
                    p[ax] = c[ax] + (((q >> ax) & 1) ? 0.5f : -0.5f) * sz[ax];
                sp_affine_apply(m, p, w);
                sp_affine_apply(to_view, w, s->box[s->n_boxes][q]);
            }
            s->box_label[s->n_boxes++] = label;
        }
    }
    /* the frame's points with depth (label = object index: not a part, so grey) */
    snprintf(path, sizeof path, "%s/frame.ply", dir);
    if (file_exists(path)) {
        sp_cloud_file cf;
        if ((rc = sp_points_read_ply(path, NULL, &cf, err)))
            goto done;
        s->xyz = malloc(3 * (cf.n ? cf.n : 1) * sizeof *s->xyz);
        s->point_label = malloc((cf.n ? cf.n : 1) * sizeof *s->point_label);
        if (!s->xyz || !s->point_label)
            rc = sp_fail(err, SP_ENOMEM, "%s: no memory for %zu points", path, cf.n);
        for (size_t i = 0; !rc && i < cf.n; i++) {
            sp_affine_apply(to_view, cf.xyz + 3 * i, s->xyz + 3 * i);
            s->point_label[i] = -1;
        }
        s->n_points = cf.n;
        sp_cloud_file_clear(&cf);
        if (rc)
            goto done;
    }
    snprintf(path, sizeof path, "%s/scene.ply", dir);
    if (file_exists(path)) {
        sp_mesh mesh;
        if ((rc = sp_mesh_read(path, &mesh, err)))
            goto done;
        rc = sp_render_scene_set_mesh(s, &mesh, to_view, err);
        sp_mesh_clear(&mesh);
        if (rc)
            goto done;
    }
    snprintf(s->title, sizeof s->title, "scene: %d objects", k);
done:
    cJSON_Delete(root);
    return rc;
}

int sp_render_scene_load(const char *dir, const char *stem, sp_render_scene *s, sp_error *err)
{
    memset(s, 0, sizeof *s);
    sp_mesh_init(&s->mesh);
    char json[4096], prefix[300], path[4400];
    float to_canonical[16];
    snprintf(path, sizeof path, "%s/objects.json", dir);
    if (!stem && file_exists(path)) {
        snprintf(json, sizeof json, "%s/template.json", dir);
        if (!file_exists(json)) {
            int src = load_scene_folder(dir, s, err);
            if (src)
                sp_render_scene_clear(s);
            return src;
        }
    }
    int rc = find_result(dir, stem, json, sizeof json, prefix, sizeof prefix, err);
    if (rc || (rc = load_json(json, s, to_canonical, err)))
        goto fail;
    /* the points: STEM.labels.ply (client) or points.ply (scanparse-local) */
    if (prefix[0])
        snprintf(path, sizeof path, "%s/%slabels.ply", dir, prefix);
    else
        snprintf(path, sizeof path, "%s/points.ply", dir);
    if (file_exists(path)) {
        sp_cloud_file cf;
        if ((rc = sp_points_read_ply(path, NULL, &cf, err)))
            goto fail;
        s->xyz = malloc(3 * (cf.n ? cf.n : 1) * sizeof *s->xyz);
        s->point_label = malloc((cf.n ? cf.n : 1) * sizeof *s->point_label);
        int map[SP_MESH_MAX_LABELS];
        for (int v = 0; v < SP_MESH_MAX_LABELS && !rc; v++) {
            const char *nm = v < cf.n_label_names ? cf.label_names[v] : "";
            map[v] = nm[0] ? label_index(s, nm, err) : (v < s->n_labels ? v : -1);
            if (nm[0] && map[v] < 0)
                rc = err->code;
        }
        if (!rc && (!s->xyz || !s->point_label))
            rc = sp_fail(err, SP_ENOMEM, "%s: no memory for %zu points", path, cf.n);
        for (size_t i = 0; !rc && i < cf.n; i++) {
            sp_affine_apply(to_canonical, cf.xyz + 3 * i, s->xyz + 3 * i);
            int32_t v = cf.label ? cf.label[i] : -1;
            s->point_label[i] = v >= 0 && v < SP_MESH_MAX_LABELS ? map[v] : -1;
        }
        s->n_points = cf.n;
        sp_cloud_file_clear(&cf);
        if (rc)
            goto fail;
    }
    /* the mesh: STEM.mesh.ply or mesh.ply (OBJ when there is no PLY) */
    snprintf(path, sizeof path, "%s/%smesh.ply", dir, prefix);
    if (!file_exists(path))
        snprintf(path, sizeof path, "%s/%smesh.obj", dir, prefix);
    if (file_exists(path)) {
        sp_mesh m;
        if ((rc = sp_mesh_read(path, &m, err)))
            goto fail;
        rc = sp_render_scene_set_mesh(s, &m, to_canonical, err);
        sp_mesh_clear(&m);
        if (rc)
            goto fail;
    }
    return 0;
fail:
    sp_render_scene_clear(s);
    return rc ? rc : SP_EFORMAT;
}

/* ------------------------------------------------------------------ drawing */

enum { TITLE_H = 28, CAPTION_H = 18, SWATCH = 12, LEGEND_ROW = 18, MARGIN = 8 };

static void bounds(const sp_render_scene *s, float lo[3], float hi[3])
{
    for (int k = 0; k < 3; k++) {
        lo[k] = INFINITY;
        hi[k] = -INFINITY;
    }
#define GROW(p)                                                                          \
    for (int k = 0; k < 3; k++) {                                                        \
        lo[k] = fminf(lo[k], (p)[k]);                                                    \
        hi[k] = fmaxf(hi[k], (p)[k]);                                                    \
    }
    for (size_t i = 0; i < s->n_points; i++)
        GROW(s->xyz + 3 * i);
    for (int b = 0; b < s->n_boxes; b++)
        for (int c = 0; c < 8; c++)
            GROW(s->box[b][c]);
    for (size_t v = 0; v < s->mesh.n_vertices; v++)
        GROW(s->mesh.v + 3 * v);
#undef GROW
    if (!(lo[0] <= hi[0]))
        for (int k = 0; k < 3; k++) {
            lo[k] = -0.5f;
            hi[k] = 0.5f;
        }
}

static int panels(const sp_render_options *o)
{
    return o->layout == SP_RENDER_OVERLAY ? 1 : 3;
}

static int top(const sp_render_options *o)
{
    return o->legend ? TITLE_H : 0;
}

void sp_render_camera(const sp_render_scene *s, const sp_render_options *o, int panel,
                      sp_camera *cam)
{
    float lo[3], hi[3];
    bounds(s, lo, hi);
    float r2 = 0;
    for (int k = 0; k < 3; k++) {
        cam->centre[k] = 0.5f * (lo[k] + hi[k]);
        r2 += 0.25f * (hi[k] - lo[k]) * (hi[k] - lo[k]);
    }
    float radius = sqrtf(r2) > 1e-9f ? sqrtf(r2) : 1.0f;
    double az = o->azimuth_deg * 3.14159265358979 / 180,
           el = o->elevation_deg * 3.14159265358979 / 180;
    float e[3] = {(float)(sin(az) * cos(el)), (float)sin(el), (float)(cos(az) * cos(el))};
    /* right = up x e, up' = e x right (up = +Y) */
    float r[3] = {e[2], 0, -e[0]};
    float rn = sqrtf(r[0] * r[0] + r[2] * r[2]);
    r[0] /= rn;
    r[2] /= rn;
    float u[3] = {e[1] * r[2] - e[2] * r[1], e[2] * r[0] - e[0] * r[2],
                  e[0] * r[1] - e[1] * r[0]};
    memcpy(cam->toward, e, sizeof e);
    memcpy(cam->right, r, sizeof r);
    memcpy(cam->up, u, sizeof u);
    int P = o->panel, inner = P - CAPTION_H;
    cam->scale = 0.47f * (float)inner / radius;
    cam->px = (float)(panel * P) + 0.5f * (float)P;
    cam->py = (float)(top(o) + CAPTION_H) + 0.5f * (float)inner;
}

void sp_camera_project(const sp_camera *cam, const float p[3], float out[3])
{
    float d[3] = {p[0] - cam->centre[0], p[1] - cam->centre[1], p[2] - cam->centre[2]};
    float x = d[0] * cam->right[0] + d[1] * cam->right[1] + d[2] * cam->right[2];
    float y = d[0] * cam->up[0] + d[1] * cam->up[1] + d[2] * cam->up[2];
    float z = d[0] * cam->toward[0] + d[1] * cam->toward[1] + d[2] * cam->toward[2];
    out[0] = cam->px + cam->scale * x;
    out[1] = cam->py - cam->scale * y;
    out[2] = -z;
}

/* Legend entries laid out in rows of the picture's width: returns the rows used, and
 * draws them when im is not NULL. */
static int legend(const sp_render_scene *s, sp_image *im, int width, int y0)
{
    int x = MARGIN, rows = s->n_labels ? 1 : 0;
    static const uint8_t ink[3] = {40, 40, 40};
    for (int i = 0; i < s->n_labels; i++) {
        int w = SWATCH + 6 + sp_image_text_width(s->labels[i], 1) + 16;
        if (x > MARGIN && x + w > width - MARGIN) {
            x = MARGIN;
            rows++;
        }
        if (im) {
            uint8_t c[3];
            sp_render_label_colour(i, c);
            int y = y0 + (rows - 1) * LEGEND_ROW + 3;
            sp_image_rect(im, x, y, SWATCH, SWATCH, c);
            sp_image_frame(im, x, y, SWATCH, SWATCH, ink);
            sp_image_text(im, x + SWATCH + 6, y + 1, 1, s->labels[i], ink);
        }
        x += w;
    }
    return rows;
}

static void shade(const uint8_t base[3], float k, uint8_t out[3])
{
    for (int c = 0; c < 3; c++) {
        float v = (float)base[c] * k;
        out[c] = (uint8_t)(v > 255 ? 255 : v);
    }
}

static void draw_points(const sp_render_scene *s, const sp_camera *cam, sp_image *im,
                        float radius, int faded, float bias)
{
    for (size_t i = 0; i < s->n_points; i++) {
        float q[3];
        sp_camera_project(cam, s->xyz + 3 * i, q);
        q[2] -= bias;
        uint8_t c[3];
        if (faded) {
            c[0] = c[1] = c[2] = 175;
        } else {
            sp_render_label_colour(s->point_label[i], c);
        }
        sp_image_dot(im, q, radius, c);
    }
}

static void draw_boxes(const sp_render_scene *s, const sp_camera *cam, sp_image *im, float w)
{
    for (int b = 0; b < s->n_boxes; b++) {
        uint8_t c[3];
        sp_render_label_colour(s->box_label[b], c);
        float q[8][3];
        for (int k = 0; k < 8; k++)
            sp_camera_project(cam, s->box[b][k], q[k]);
        for (int k = 0; k < 8; k++)
            for (int ax = 0; ax < 3; ax++)
                if (!((k >> ax) & 1))
                    sp_image_line(im, q[k], q[k | (1 << ax)], w, INFINITY, c);
    }
}

static void draw_mesh(const sp_render_scene *s, const sp_camera *cam, sp_image *im, float pale)
{
    /* a light from over the viewer's right shoulder, both faces lit (retrieved meshes do
     * not all wind their faces the same way) */
    float l[3];
    for (int k = 0; k < 3; k++)
        l[k] = cam->toward[k] + 0.5f * cam->up[k] + 0.3f * cam->right[k];
    float ln = sqrtf(l[0] * l[0] + l[1] * l[1] + l[2] * l[2]);
    const sp_mesh *m = &s->mesh;
    for (size_t f = 0; f < m->n_faces; f++) {
        const float *a = m->v + 3 * m->f[3 * f], *b = m->v + 3 * m->f[3 * f + 1],
                    *c = m->v + 3 * m->f[3 * f + 2];
        float u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
        float v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
        float n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2],
                      u[0] * v[1] - u[1] * v[0]};
        float nn = sqrtf(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
        if (!(nn > 0))
            continue;
        float k = 0.35f + 0.65f * fabsf(n[0] * l[0] + n[1] * l[1] + n[2] * l[2]) / (nn * ln);
        uint8_t base[3], col[3];
        sp_render_label_colour(m->face_label[f], base);
        shade(base, k, col);
        for (int ch = 0; ch < 3; ch++)
            col[ch] = (uint8_t)((float)col[ch] * (1 - pale) + 255.0f * pale);
        float pa[3], pb[3], pc[3];
        sp_camera_project(cam, a, pa);
        sp_camera_project(cam, b, pb);
        sp_camera_project(cam, c, pc);
        sp_image_triangle(im, pa, pb, pc, col);
    }
}

int sp_render_draw(const sp_render_scene *s, const sp_render_options *o, sp_image *out,
                   sp_error *err)
{
    if (o->panel < 64 || o->panel > 4096)
        return sp_fail(err, SP_EINVAL, "panel of %d pixels: 64 .. 4096", o->panel);
    int n = panels(o), W = n * o->panel;
    int rows = o->legend ? legend(s, NULL, W, 0) : 0;
    int H = top(o) + o->panel + (o->legend ? rows * LEGEND_ROW + MARGIN : 0);
    static const uint8_t bg[3] = {255, 255, 255}, ink[3] = {40, 40, 40}, rule[3] = {210, 210, 210};
    int rc = sp_image_init(out, W, H, bg, err);
    if (rc)
        return rc;
    float dot = o->panel / 240.0f > 1.0f ? o->panel / 240.0f : 1.0f;
    float lo[3], hi[3];
    bounds(s, lo, hi);
    float size = fmaxf(hi[0] - lo[0], fmaxf(hi[1] - lo[1], hi[2] - lo[2]));
    static const char *const captions[3] = {"scan: part labels", "template: boxes",
                                            "mesh: deformed"};
    for (int p = 0; p < n; p++) {
        sp_camera cam;
        sp_render_camera(s, o, p, &cam);
        int x0 = p * o->panel, y0 = top(o);
        if (n == 1) {
            draw_mesh(s, &cam, out, 0.35f);
            draw_points(s, &cam, out, dot, 0, 0.01f * size);
            draw_boxes(s, &cam, out, 1.5f);
        } else if (p == 0) {
            draw_points(s, &cam, out, dot, 0, 0);
        } else if (p == 1) {
            draw_points(s, &cam, out, 0.8f * dot, 1, 0);
            draw_boxes(s, &cam, out, 2.0f);
        } else {
            draw_mesh(s, &cam, out, 0);
        }
        char caption[64];
        snprintf(caption, sizeof caption, "%s%s", n == 1 ? "overlay: points, boxes, mesh"
                                                         : captions[p],
                 (n == 1 || p == 2) && s->mesh.n_faces == 0 ? " (no mesh)"
                 : p == 0 && s->n_points == 0 && n > 1      ? " (no points)" : "");
        sp_image_rect(out, x0, y0, o->panel, CAPTION_H, bg);
        sp_image_text(out, x0 + MARGIN, y0 + 4, 1, caption, ink);
        if (p > 0)
            sp_image_rect(out, x0, y0, 1, o->panel, rule);
    }
    if (o->legend) {
        sp_image_rect(out, 0, 0, W, TITLE_H, bg);
        int big = sp_image_text_width(s->title, 2) <= W - 2 * MARGIN;
        sp_image_text(out, MARGIN, big ? 4 : 9, big ? 2 : 1, s->title, ink);
        sp_image_rect(out, 0, TITLE_H - 1, W, 1, rule);
        sp_image_rect(out, 0, top(o) + o->panel, W, H - top(o) - o->panel, bg);
        sp_image_rect(out, 0, top(o) + o->panel, W, 1, rule);
        legend(s, out, W, top(o) + o->panel + 2);
    }
    return 0;
}
