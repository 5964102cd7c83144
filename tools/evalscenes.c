/* evalscenes - scene figures (reports/scenes.json): synthetic scenes built from held-out
 * collection shapes, and yaw recovery on virtual scans with random yaw.
 *
 *   evalscenes [--models DIR] [--collection DIR] [--out FILE] [--per-family N]
 *              [--yaw-per-family N] [--seed S]
 *
 * Scenes. Held-out shapes (tools/lib/dataset.h's split) of the floor families (chair, sofa,
 * bench, table, desk, dresser, lamp), three per scene, each turned by a random yaw and set
 * in a row on a floor (a 12 x 12 m quad), are scanned from one viewpoint by the virtual
 * Kinect (core/base/scan.h, 640 x 480, its default noise and artefacts) into an organised frame
 * in the camera's coordinates (x right, y down, z forward; NaN where a ray saw nothing).
 * The scene call (core/recovery/scene.h) gets the frame, no up (it is estimated) and, in turn, the
 * true boxes (each shape's bounding box in its own frame, placed and turned as the shape)
 * and the boxes jittered by 10% in each size and 10 degrees in yaw (random signs). Beside
 * them, each object parsed one by one (sp_parse) on exactly its own scan points with its
 * true pose: what the scene's box selection, up estimate and overlaps cost. Per object:
 * family accuracy (the result's family), part IoU of its points (core/recovery/label.h) and Chamfer
 * of its recovered mesh to the true one (mean squared distance both ways over the true
 * diagonal squared, as evalrecovery). Retrieval leaves the scanned shape out.
 *
 * Yaw. Held-out shapes of every family but airplane, one at a time at a random yaw on the
 * floor, scanned, and parsed as a scene with the box's yaw unknown (yaw_unknown, 4
 * hypotheses) and, for the cost, with the yaw known: the fraction whose chosen yaw is
 * within 20 degrees of the truth, within 20 degrees modulo 180 (a front/back symmetric
 * object: tables, benches) and modulo 90, and the seconds of both calls. */
#include <cJSON.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "args.h"
#include "bvh.h"
#include "clusterdb.h"
#include "dataset.h"
#include "geometry.h"
#include "label.h"
#include "meshio.h"
#include "pipeline.h"
#include "posefree.h"
#include "chamfer.h"
#include "progress.h"
#include "rng.h"
#include "sample.h"
#include "scan.h"
#include "scene.h"

#define PI 3.14159265358979
#define CHAMFER_POINTS 1500
#define PER_SCENE 3
#define MAX_OBJ 8

static const char *const floor_families[] = {"chair", "sofa", "bench", "table", "desk",
                                             "dresser", "lamp"};
#define N_FLOOR ((int)(sizeof floor_families / sizeof floor_families[0]))
static const char *const yaw_families[] = {"chair", "sofa", "bench", "table", "desk", "dresser",
                                           "lamp", "monitor", "mug"};
#define N_YAW ((int)(sizeof yaw_families / sizeof yaw_families[0]))

enum { TRUE_BOXES, JITTERED, ONE_BY_ONE, N_COND };
static const char *const cond_names[N_COND] = {"scene_true_boxes", "scene_jittered_boxes",
                                               "one_by_one"};

typedef struct {
    int objects, parsed;
    double family_right, iou, chamfer;
} figures;

/* One placed object of a synthetic scene. */
typedef struct {
    int shape;
    float yaw;                /* world, about +Y */
    float t[3];               /* world position of its canonical origin */
    sp_mesh mesh;             /* world frame, owned */
    size_t face0, faces;      /* its faces in the scene mesh */
    sp_bounds canon;          /* bounds in its own canonical frame */
} placed;

typedef struct {
    sp_mesh mesh;             /* floor + objects, world frame, owned */
    int n;
    placed obj[MAX_OBJ];
    sp_scan_view view;
    float *frame;             /* width x height xyz, camera frame, NaN: none; owned */
    int32_t *frame_face;      /* per pixel: the face hit, -1; owned */
    int32_t *frame_label;     /* per pixel: the scene mesh's face label, -1; owned */
    size_t n_pixels;
    float up_cam[3];
} scene;

static void scene_clear(scene *s)
{
    sp_mesh_clear(&s->mesh);
    for (int i = 0; i < s->n; i++)
        sp_mesh_clear(&s->obj[i].mesh);
    free(s->frame);
    free(s->frame_face);
    free(s->frame_label);
    memset(s, 0, sizeof *s);
}

static void world_of(const placed *p, const float q[3], float out[3])
{
    float c = cosf(p->yaw), s = sinf(p->yaw);
    out[0] = c * q[0] + s * q[2] + p->t[0];
    out[1] = q[1] + p->t[1];
    out[2] = -s * q[0] + c * q[2] + p->t[2];
}

/* p_cam = rot^T (p - eye) */
static void to_cam(const sp_scan_view *v, const float p[3], float out[3])
{
    float d[3] = {p[0] - v->eye[0], p[1] - v->eye[1], p[2] - v->eye[2]};
    for (int i = 0; i < 3; i++)
        out[i] = v->rot[i] * d[0] + v->rot[3 + i] * d[1] + v->rot[6 + i] * d[2];
}

static void dir_to_cam(const sp_scan_view *v, const float d[3], float out[3])
{
    for (int i = 0; i < 3; i++)
        out[i] = v->rot[i] * d[0] + v->rot[3 + i] * d[1] + v->rot[6 + i] * d[2];
}

/* Builds, places and scans a scene of the given shapes (yaws drawn from r). */
static int build_scene(const sp_cdb *db, const char *collection, const int *shapes, int n,
                       sp_rng *r, uint64_t seed, scene *s, sp_error *err)
{
    memset(s, 0, sizeof *s);
    sp_mesh_init(&s->mesh);
    int rc = 0;
    uint32_t a, b, c, d;
    if ((rc = sp_mesh_add_vertex(&s->mesh, -6, 0, -6, &a, err)) ||
        (rc = sp_mesh_add_vertex(&s->mesh, 6, 0, -6, &b, err)) ||
        (rc = sp_mesh_add_vertex(&s->mesh, 6, 0, 6, &c, err)) ||
        (rc = sp_mesh_add_vertex(&s->mesh, -6, 0, 6, &d, err)) ||
        (rc = sp_mesh_add_face(&s->mesh, a, c, b, SP_LABEL_NONE, err)) ||
        (rc = sp_mesh_add_face(&s->mesh, a, d, c, SP_LABEL_NONE, err)))
        return rc;
    float x = 0;
    for (int i = 0; i < n; i++) {
        placed *p = &s->obj[s->n++];
        memset(p, 0, sizeof *p);
        sp_mesh_init(&p->mesh);
        p->shape = shapes[i];
        char path[1400];
        snprintf(path, sizeof path, "%.1000s/%.300s", collection, db->shapes[shapes[i]].source);
        if ((rc = sp_mesh_read(path, &p->mesh, err)))
            return rc;
        p->canon = sp_mesh_bounds(&p->mesh);
        p->yaw = (float)(2 * PI * sp_rng_uniform(r) - PI);
        /* its footprint radius, so neighbours do not overlap by much */
        float rx = fmaxf(fabsf(p->canon.lo[0]), fabsf(p->canon.hi[0]));
        float rz = fmaxf(fabsf(p->canon.lo[2]), fabsf(p->canon.hi[2]));
        float rad = sqrtf(rx * rx + rz * rz);
        x += (i ? 0.15f : 0) + rad;
        p->t[0] = x;
        p->t[1] = -p->canon.lo[1]; /* resting on the floor */
        p->t[2] = (float)(0.4 * sp_rng_uniform(r) - 0.2);
        x += rad;
        for (size_t v = 0; v < p->mesh.n_vertices; v++) {
            float q[3] = {p->mesh.v[3 * v], p->mesh.v[3 * v + 1], p->mesh.v[3 * v + 2]};
            world_of(p, q, p->mesh.v + 3 * v);
        }
        p->face0 = s->mesh.n_faces;
        if ((rc = sp_mesh_append(&s->mesh, &p->mesh, err)))
            return rc;
        p->faces = s->mesh.n_faces - p->face0;
    }
    /* the row centred on x = 0 */
    float shift = -0.5f * x;
    for (int i = 0; i < s->n; i++) {
        s->obj[i].t[0] += shift;
        for (size_t v = 0; v < s->obj[i].mesh.n_vertices; v++)
            s->obj[i].mesh.v[3 * v] += shift;
    }
    for (size_t v = 4; v < s->mesh.n_vertices; v++)
        s->mesh.v[3 * v] += shift;
    sp_scan_options so;
    sp_scan_options_default(&so);
    float dist = fmaxf(2.5f, 1.1f * x);
    float eye[3] = {(float)(0.6 * sp_rng_uniform(r) - 0.3), 1.6f, dist},
          target[3] = {0, 0.45f, 0};
    sp_bvh *bvh = NULL;
    sp_scan sc;
    sp_scan_init(&sc);
    if ((rc = sp_scan_view_look_at(eye, target, &so, &s->view, err)) ||
        !(bvh = sp_bvh_new(&s->mesh, err)) ||
        (rc = sp_scan_render_view(bvh, &s->mesh, &so, &s->view, seed, &sc, err))) {
        rc = rc ? rc : err->code;
        goto done;
    }
    s->n_pixels = (size_t)s->view.width * s->view.height;
    s->frame = malloc(3 * s->n_pixels * sizeof *s->frame);
    s->frame_face = malloc(s->n_pixels * sizeof *s->frame_face);
    s->frame_label = malloc(s->n_pixels * sizeof *s->frame_label);
    if (!s->frame || !s->frame_face || !s->frame_label) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for a frame");
        goto done;
    }
    for (size_t i = 0; i < 3 * s->n_pixels; i++)
        s->frame[i] = NAN;
    for (size_t i = 0; i < s->n_pixels; i++)
        s->frame_face[i] = s->frame_label[i] = -1;
    for (size_t i = 0; i < sc.n; i++) {
        uint32_t px = sc.pixel[i];
        to_cam(&s->view, sc.xyz + 3 * i, s->frame + 3 * px);
        s->frame_face[px] = (int32_t)sc.face[i];
        s->frame_label[px] = sc.label[i];
    }
    float up[3] = {0, 1, 0};
    dir_to_cam(&s->view, up, s->up_cam);
done:
    sp_scan_clear(&sc);
    sp_bvh_destroy(&bvh);
    return rc;
}

static int object_of_face(const scene *s, int32_t f)
{
    for (int i = 0; i < s->n; i++)
        if (f >= 0 && (size_t)f >= s->obj[i].face0 && (size_t)f < s->obj[i].face0 + s->obj[i].faces)
            return i;
    return -1;
}

/* The true box of object i in the camera frame, its yaw in the level frame of up. */
static sp_scene_box true_box(const scene *s, int i, const float level[9])
{
    const placed *p = &s->obj[i];
    sp_scene_box b = {{0}, {0}, 0, ""};
    float cc[3], cw[3], cam[3];
    for (int k = 0; k < 3; k++) {
        cc[k] = 0.5f * (p->canon.lo[k] + p->canon.hi[k]);
        b.size[k] = p->canon.hi[k] - p->canon.lo[k];
    }
    world_of(p, cc, cw);
    to_cam(&s->view, cw, cam);
    memcpy(b.centre, cam, sizeof cam);
    float f[3] = {sinf(p->yaw), 0, cosf(p->yaw)}, fc[3];
    dir_to_cam(&s->view, f, fc);
    float fx = fc[0] * level[0] + fc[1] * level[1] + fc[2] * level[2];
    float fz = fc[0] * level[6] + fc[1] * level[7] + fc[2] * level[8];
    b.yaw = atan2f(fx, fz);
    return b;
}

/* Chamfer of a recovered mesh (camera frame) to the true object (its world mesh). */
static double chamfer(const sp_mesh *rec, const scene *s, int i, sp_error *err)
{
    const sp_mesh *truth = &s->obj[i].mesh;
    sp_samples a, t;
    if (rec->n_faces == 0 || sp_sample_surface(rec, CHAMFER_POINTS, 5, &a, err))
        return 1.0;
    if (sp_sample_surface(truth, CHAMFER_POINTS, 3, &t, err)) {
        sp_samples_clear(&a);
        return 1.0;
    }
    for (size_t k = 0; k < t.n; k++) {
        float q[3] = {t.xyz[3 * k], t.xyz[3 * k + 1], t.xyz[3 * k + 2]};
        to_cam(&s->view, q, t.xyz + 3 * k);
    }
    sp_bounds tb = sp_mesh_bounds(truth);
    double diag = sp_bounds_diagonal(&tb);
    double c = sp_chamfer_points(a.xyz, a.n, t.xyz, t.n) / (diag * diag);
    sp_samples_clear(&a);
    sp_samples_clear(&t);
    return c;
}

static int label_in(const sp_family *f, const char *name)
{
    for (int i = 0; f && i < f->n_labels; i++)
        if (!strcmp(f->labels[i], name))
            return i;
    return -1;
}

/* Part IoU over object i's own frame points: pred[j] indexes the result's label names. */
static double object_iou(const scene *s, int i, const size_t *pix, size_t n, const int *pred,
                         const sp_parse_result *r, const sp_family *fam)
{
    int *p = malloc((n + 1) * sizeof *p), *g = malloc((n + 1) * sizeof *g);
    double iou = 0;
    if (p && g) {
        for (size_t k = 0; k < n; k++) {
            p[k] = pred[k] >= 0 && pred[k] < r->n_labels ? label_in(fam, r->label_names[pred[k]]) : -1;
            int32_t l = s->frame_label[pix[k]];
            g[k] = l >= 0 && l < s->mesh.n_labels ? label_in(fam, s->mesh.label_names[l]) : -1;
        }
        iou = sp_part_iou(p, g, n, fam ? fam->n_labels : 0);
    }
    free(p);
    free(g);
    (void)i;
    return iou;
}

static void add(figures *f, int ok, int fam_right, double iou, double ch)
{
    f->objects++;
    f->parsed += ok;
    f->family_right += fam_right;
    f->iou += iou;
    f->chamfer += ch;
}

static cJSON *figures_json(const figures *f)
{
    cJSON *o = cJSON_CreateObject();
    double n = f->objects ? f->objects : 1;
    cJSON_AddNumberToObject(o, "objects", f->objects);
    cJSON_AddNumberToObject(o, "parsed", f->parsed);
    cJSON_AddNumberToObject(o, "family_accuracy", f->family_right / n);
    cJSON_AddNumberToObject(o, "part_iou", 100 * f->iou / n);
    cJSON_AddNumberToObject(o, "chamfer", f->chamfer / n);
    return o;
}

/* One scene under the three conditions. */
/* exclude: 1 when the shapes are the cluster database's own (models older than the split),
 * so each is left out of retrieval by its index; 0 when they come from heldout.db. */
static int eval_scene(const sp_models *m, const sp_cdb *db, int exclude, scene *s, sp_rng *r,
                      figures fig[N_COND][N_FLOOR + 1], double *up_err, double seconds[N_COND],
                      sp_error *err)
{
    const sp_catalogue *cat = sp_models_catalogue(m);
    sp_scene_box boxes[2][MAX_OBJ];
    float level[9];
    sp_scene_level_frame(s->up_cam, level);
    for (int i = 0; i < s->n; i++) {
        boxes[0][i] = true_box(s, i, level);
        boxes[1][i] = boxes[0][i];
        for (int k = 0; k < 3; k++)
            boxes[1][i].size[k] *= sp_rng_uniform(r) < 0.5 ? 0.9f : 1.1f;
        boxes[1][i].yaw += (float)((sp_rng_uniform(r) < 0.5 ? -10 : 10) * PI / 180);
    }
    /* each object's own points (perfect segmentation), for the one-by-one baseline */
    size_t *pix[MAX_OBJ] = {0}, npix[MAX_OBJ] = {0};
    for (int i = 0; i < s->n; i++)
        pix[i] = malloc(s->n_pixels * sizeof *pix[i]);
    for (size_t q = 0; q < s->n_pixels; q++) {
        int o = object_of_face(s, s->frame_face[q]);
        if (o >= 0 && pix[o])
            pix[o][npix[o]++] = q;
    }
    /* scored on its own points inside its true box: flying pixels smeared metres behind it
     * keep its face but are no part of the object a detector would cut out */
    for (int i = 0; i < s->n; i++) {
        float pose[16];
        sp_scene_box_pose(level, &boxes[0][i], pose);
        const float *bs = boxes[0][i].size;
        size_t kept = 0;
        for (size_t k = 0; pix[i] && k < npix[i]; k++) {
            const float *p = s->frame + 3 * pix[i][k];
            float q[3];
            sp_affine_apply(pose, p, q);
            if (fabsf(q[0]) <= 0.5f * bs[0] + 0.01f && fabsf(q[2]) <= 0.5f * bs[2] + 0.01f &&
                q[1] >= -0.01f && q[1] <= bs[1] + 0.01f)
                pix[i][kept++] = pix[i][k];
        }
        npix[i] = kept;
    }
    int rc = 0;
    for (int c = 0; c < 2 && rc == 0; c++) {
        sp_scene_input in = {.xyz = s->frame, .n = s->n_pixels, .width = s->view.width,
                             .height = s->view.height, .boxes = boxes[c], .n_boxes = s->n};
        sp_scene_options so;
        sp_scene_options_default(&so);
        int excl[MAX_OBJ];
        for (int i = 0; i < s->n; i++)
            excl[i] = exclude ? s->obj[i].shape : -1;
        so.exclude_shapes = excl;
        sp_scene_result res;
        if ((rc = sp_scene_parse(m, &in, &so, &res, err)))
            break;
        if (c == 0)
            up_err[0] += sp_updir_angle_deg(res.up, s->up_cam);
        seconds[c] += res.seconds;
        for (int i = 0; i < s->n; i++) {
            const char *truth = db->shapes[s->obj[i].shape].family;
            int fi = 0;
            while (fi < N_FLOOR && strcmp(floor_families[fi], truth))
                fi++;
            const sp_scene_object *ob = &res.objects[i];
            double iou = 0, ch = 1.0;
            int ok = ob->code == 0, right = ok && !strcmp(ob->result.family, truth);
            if (ok) {
                /* the object's own points, as the scene labelled them */
                int *pred = malloc((npix[i] + 1) * sizeof *pred);
                for (size_t k = 0; pred && k < npix[i]; k++)
                    pred[k] = res.point_object[pix[i][k]] == i ? res.point_label[pix[i][k]] : -1;
                if (pred)
                    iou = object_iou(s, i, pix[i], npix[i], pred, &ob->result,
                                     sp_catalogue_family(cat, truth));
                free(pred);
                ch = chamfer(&ob->result.mesh, s, i, err);
            }
            add(&fig[c][fi], ok, right, iou, ch);
            add(&fig[c][N_FLOOR], ok, right, iou, ch);
        }
        sp_scene_result_clear(&res);
    }
    /* one by one: sp_parse on each object's own points with its true pose */
    for (int i = 0; i < s->n && rc == 0; i++) {
        const char *truth = db->shapes[s->obj[i].shape].family;
        int fi = 0;
        while (fi < N_FLOOR && strcmp(floor_families[fi], truth))
            fi++;
        sp_scan_input si = {.has_pose = 1, .has_sensor = 1};
        sp_scene_box_pose(level, &boxes[0][i], si.pose);
        float *xyz = malloc((3 * npix[i] + 3) * sizeof *xyz);
        for (size_t k = 0; xyz && k < npix[i]; k++)
            memcpy(xyz + 3 * k, s->frame + 3 * pix[i][k], 3 * sizeof *xyz);
        si.xyz = xyz;
        si.n = npix[i];
        sp_parse_options po;
        sp_parse_options_default(&po);
        po.exclude_shape = exclude ? s->obj[i].shape : -1;
        sp_parse_result pr;
        sp_error perr = {0};
        double iou = 0, ch = 1.0;
        int ok = xyz && sp_parse(m, &si, &po, &pr, &perr) == 0;
        int right = ok && !strcmp(pr.family, truth);
        if (ok) {
            seconds[ONE_BY_ONE] += pr.seconds.total;
            iou = object_iou(s, i, pix[i], npix[i], pr.point_labels, &pr,
                             sp_catalogue_family(cat, truth));
            ch = chamfer(&pr.mesh, s, i, err);
            sp_parse_result_clear(&pr);
        }
        add(&fig[ONE_BY_ONE][fi], ok, right, iou, ch);
        add(&fig[ONE_BY_ONE][N_FLOOR], ok, right, iou, ch);
        free(xyz);
    }
    for (int i = 0; i < s->n; i++)
        free(pix[i]);
    return rc;
}

static double angle_err(double a, double b, double period)
{
    double d = fmod(fabs(a - b), period);
    return fmin(d, period - d);
}

int main(int argc, char **argv)
{
    const char *models_dir = "models", *collection = "build/collection",
               *out = "reports/scenes.json";
    int per_family = 6, yaw_per_family = 4;
    uint64_t seed = 8080;
    int bad = 0; /* a numeric value was refused (args.h said which) */
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            printf("usage: evalscenes [--models DIR] [--collection DIR] [--out FILE]\n"
                   "                  [--per-family N] [--yaw-per-family N] [--seed S]\n");
            return 0;
        }
        if (!v) {
            fprintf(stderr, "evalscenes: %s needs a value\n", a);
            return 2;
        }
        i++;
        if (!strcmp(a, "--models")) models_dir = v;
        else if (!strcmp(a, "--collection")) collection = v;
        else if (!strcmp(a, "--out")) out = v;
        else if (!strcmp(a, "--per-family"))
            bad |= sp_arg_int("evalscenes", a, v, 0, INT_MAX, &per_family);
        else if (!strcmp(a, "--yaw-per-family"))
            bad |= sp_arg_int("evalscenes", a, v, 0, INT_MAX, &yaw_per_family);
        else if (!strcmp(a, "--seed"))
            bad |= sp_arg_u64("evalscenes", a, v, &seed);
        else {
            fprintf(stderr, "evalscenes: unknown option %s\n", a);
            return 2;
        }
    }
    if (bad)
        return 2;
    sp_error err = {0};
    sp_models *m = sp_models_load(models_dir, collection, &err);
    char db_path[1200];
    snprintf(db_path, sizeof db_path, "%.1000s/clusters.db", models_dir);
    sp_cdb db, held;
    if (!m || sp_cdb_read(db_path, &db, &err)) {
        fprintf(stderr, "evalscenes: %s\n", err.msg);
        return 1;
    }
    const sp_cdb *src;
    int exclude;
    if (sp_pf_held_out("evalscenes", models_dir, &db, db_path, &held, &src, &exclude))
        return 1;
    /* held-out picks: per floor family for the scenes, per yaw family for yaw */
    int *pick = malloc(((size_t)src->n_shapes + 1) * sizeof *pick), n_pick = 0;
    int *ypick = malloc(((size_t)src->n_shapes + 1) * sizeof *ypick), n_ypick = 0;
    int count[N_FLOOR] = {0}, ycount[N_YAW] = {0};
    for (int round = 0; round < per_family; round++) /* interleaved: scenes mix families */
        for (int f = 0; f < N_FLOOR; f++)
            for (int i = 0, seen = 0; i < src->n_shapes; i++)
                if (sp_dataset_split_of(src->shapes[i].id) && !strcmp(src->shapes[i].family, floor_families[f]) &&
                    seen++ == count[f]) {
                    pick[n_pick++] = i;
                    count[f]++;
                    break;
                }
    for (int f = 0; f < N_YAW; f++)
        for (int i = src->n_shapes - 1; i >= 0 && ycount[f] < yaw_per_family; i--)
            if (sp_dataset_split_of(src->shapes[i].id) && !strcmp(src->shapes[i].family, yaw_families[f])) {
                ypick[n_ypick++] = i;
                ycount[f]++;
            }
    static figures fig[N_COND][N_FLOOR + 1];
    sp_rng r;
    sp_rng_seed(&r, seed);
    int n_scenes = (n_pick + PER_SCENE - 1) / PER_SCENE, rc = 0;
    double up_err = 0, seconds[N_COND] = {0};
    sp_progress pr;
    sp_progress_start(&pr, "scenes", n_scenes, 0);
    for (int k = 0; k < n_scenes && rc == 0; k++) {
        scene s;
        int n = n_pick - k * PER_SCENE < PER_SCENE ? n_pick - k * PER_SCENE : PER_SCENE;
        rc = build_scene(src, collection, pick + k * PER_SCENE, n, &r, seed + 101u * (uint64_t)k,
                         &s, &err);
        if (rc == 0)
            rc = eval_scene(m, src, exclude, &s, &r, fig, &up_err, seconds, &err);
        scene_clear(&s);
        sp_progress_update(&pr, k + 1);
    }
    if (rc) {
        fprintf(stderr, "evalscenes: %s\n", err.msg);
        return 1;
    }
    sp_progress_finish(&pr);
    /* yaw recovery */
    int yaw_n = 0, within = 0, within180 = 0, within90 = 0, within_sym = 0;
    double t_unknown = 0, t_known = 0;
    int fam_n[N_YAW] = {0}, fam_in[N_YAW] = {0}, fam_sym[N_YAW] = {0};
    sp_progress_start(&pr, "yaw", n_ypick, 0);
    for (int k = 0; k < n_ypick && rc == 0; k++) {
        scene s;
        if ((rc = build_scene(src, collection, &ypick[k], 1, &r, seed + 7u * (uint64_t)k + 99991u, &s,
                              &err)))
            break;
        float level[9];
        sp_scene_level_frame(s.up_cam, level);
        sp_scene_box truth = true_box(&s, 0, level), given = truth;
        given.yaw = 0;
        sp_scene_input in = {.xyz = s.frame, .n = s.n_pixels, .width = s.view.width,
                             .height = s.view.height, .has_up = 1, .boxes = &given, .n_boxes = 1};
        memcpy(in.up, s.up_cam, sizeof in.up);
        sp_scene_options so;
        sp_scene_options_default(&so);
        so.parse.want_mesh = 0;
        so.yaw_unknown = 1;
        int none = -1;
        so.exclude_shapes = exclude ? &ypick[k] : &none;
        sp_scene_result res;
        if ((rc = sp_scene_parse(m, &in, &so, &res, &err)))
            break;
        t_unknown += res.seconds;
        if (res.objects[0].code == 0) {
            double e = angle_err(res.objects[0].yaw, truth.yaw, 2 * PI) * 180 / PI;
            double e180 = angle_err(res.objects[0].yaw, truth.yaw, PI) * 180 / PI;
            double e90 = angle_err(res.objects[0].yaw, truth.yaw, PI / 2) * 180 / PI;
            const char *fam = src->shapes[ypick[k]].family;
            int sym = !strcmp(fam, "table") || !strcmp(fam, "bench");
            int f = 0;
            while (f < N_YAW && strcmp(yaw_families[f], fam))
                f++;
            within += e <= 20;
            within180 += e180 <= 20;
            within90 += e90 <= 20;
            within_sym += (sym ? e180 : e) <= 20;
            if (f < N_YAW) {
                fam_n[f]++;
                fam_in[f] += e <= 20;
                fam_sym[f] += (sym ? e180 : e) <= 20;
            }
        }
        yaw_n++;
        sp_scene_result_clear(&res);
        given.yaw = truth.yaw;
        so.yaw_unknown = 0;
        if ((rc = sp_scene_parse(m, &in, &so, &res, &err)))
            break;
        t_known += res.seconds;
        sp_scene_result_clear(&res);
        scene_clear(&s);
        sp_progress_update(&pr, k + 1);
    }
    if (rc) {
        fprintf(stderr, "evalscenes: %s\n", err.msg);
        return 1;
    }
    sp_progress_finish(&pr);
    printf("%-22s %-9s %7s %7s %9s %9s\n", "condition", "family", "objects", "family", "part_iou",
           "chamfer");
    for (int c = 0; c < N_COND; c++)
        for (int f = 0; f <= N_FLOOR; f++) {
            const figures *x = &fig[c][f];
            double n = x->objects ? x->objects : 1;
            printf("%-22s %-9s %7d %7.3f %9.2f %9.5f\n", cond_names[c],
                   f < N_FLOOR ? floor_families[f] : "overall", x->objects, x->family_right / n,
                   100 * x->iou / n, x->chamfer / n);
        }
    double yn = yaw_n ? yaw_n : 1;
    printf("yaw: %d scans, within 20 deg %.3f, within 20 deg up to symmetry %.3f, modulo 180 "
           "%.3f, modulo 90 %.3f; seconds per object %.3f with yaw unknown, %.3f known (x%.2f)\n",
           yaw_n, within / yn, within_sym / yn, within180 / yn, within90 / yn, t_unknown / yn,
           t_known / yn, t_known > 0 ? t_unknown / t_known : 0);
    printf("up estimate: mean error %.2f deg over %d scenes\n", up_err / (n_scenes ? n_scenes : 1),
           n_scenes);
    for (int c = 0; c < N_COND; c++)
        printf("%s: %.2f s per scene of %d objects\n", cond_names[c],
               seconds[c] / (n_scenes ? n_scenes : 1), PER_SCENE);
    cJSON *root = cJSON_CreateObject();
    /* DESIGN.md 9: overall and families are the main figures (scenes with the true boxes) */
    cJSON_AddItemToObject(root, "overall", figures_json(&fig[TRUE_BOXES][N_FLOOR]));
    cJSON *main_fams = cJSON_AddObjectToObject(root, "families");
    for (int f = 0; f < N_FLOOR; f++)
        cJSON_AddItemToObject(main_fams, floor_families[f], figures_json(&fig[TRUE_BOXES][f]));
    cJSON_AddNumberToObject(root, "scenes", n_scenes);
    cJSON_AddNumberToObject(root, "objects_per_scene", PER_SCENE);
    cJSON_AddNumberToObject(root, "up_error_deg_mean", up_err / (n_scenes ? n_scenes : 1));
    for (int c = 0; c < N_COND; c++) {
        cJSON *o = cJSON_AddObjectToObject(root, cond_names[c]);
        cJSON *fams = cJSON_AddObjectToObject(o, "families");
        for (int f = 0; f < N_FLOOR; f++)
            cJSON_AddItemToObject(fams, floor_families[f], figures_json(&fig[c][f]));
        cJSON_AddItemToObject(o, "overall", figures_json(&fig[c][N_FLOOR]));
        /* a scene call covers its three objects; one by one is the sum of their parses */
        cJSON_AddNumberToObject(o, "seconds_per_scene", seconds[c] / (n_scenes ? n_scenes : 1));
    }
    cJSON *y = cJSON_AddObjectToObject(root, "yaw_recovery");
    cJSON_AddNumberToObject(y, "scans", yaw_n);
    cJSON_AddNumberToObject(y, "hypotheses", 4);
    cJSON_AddNumberToObject(y, "within_20_deg", within / yn);
    cJSON_AddNumberToObject(y, "within_20_deg_up_to_symmetry", within_sym / yn);
    cJSON_AddNumberToObject(y, "within_20_deg_mod_180", within180 / yn);
    cJSON_AddNumberToObject(y, "within_20_deg_mod_90", within90 / yn);
    cJSON_AddNumberToObject(y, "seconds_per_object_yaw_unknown", t_unknown / yn);
    cJSON_AddNumberToObject(y, "seconds_per_object_yaw_known", t_known / yn);
    cJSON *yf = cJSON_AddObjectToObject(y, "families");
    for (int f = 0; f < N_YAW; f++) {
        cJSON *o = cJSON_AddObjectToObject(yf, yaw_families[f]);
        cJSON_AddNumberToObject(o, "scans", fam_n[f]);
        cJSON_AddNumberToObject(o, "within_20_deg", fam_n[f] ? (double)fam_in[f] / fam_n[f] : 0);
        cJSON_AddNumberToObject(o, "within_20_deg_up_to_symmetry",
                                fam_n[f] ? (double)fam_sym[f] / fam_n[f] : 0);
    }
    cJSON_AddNumberToObject(root, "seed", (double)seed);
    cJSON_AddBoolToObject(root, "classifier", sp_models_has_classifier(m));
    char *text = cJSON_Print(root);
    FILE *f = fopen(out, "w");
    if (!f || !text || fputs(text, f) < 0) {
        fprintf(stderr, "evalscenes: cannot write %s\n", out);
        rc = 1;
    }
    if (f)
        fclose(f);
    free(text);
    cJSON_Delete(root);
    free(pick);
    free(ypick);
    sp_cdb_clear(&held);
    sp_cdb_clear(&db);
    sp_models_destroy(&m);
    return rc ? 1 : 0;
}
