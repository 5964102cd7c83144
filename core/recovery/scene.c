#include "scene.h"

#include "frame.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <omp.h>

#include "meshio.h"
#include "pointio.h"
#include "sample.h"

#define PI_F 3.14159265358979f
#define COORD_LIMIT 1e6f
#define SUPPORT_NEAR 0.08f  /* metres: a plane this near a box's bottom is what it stands on */
#define SUPPORT_CLAIM 0.02f /* metres: a floor-level point this near a fitted part is the object's */

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

void sp_scene_options_default(sp_scene_options *o)
{
    memset(o, 0, sizeof *o);
    sp_parse_options_default(&o->parse);
    o->yaw_hypotheses = 4;
    o->complete_distance = 0.02f;
    o->floor_margin = 0.02f;
    o->box_margin = 0.03f;
    o->up_warn_deg = 25.0f;
    sp_updir_options_default(&o->updir);
}

void sp_scene_result_init(sp_scene_result *r)
{
    memset(r, 0, sizeof *r);
    r->up_disagreement_deg = NAN;
    sp_mesh_init(&r->mesh);
}

void sp_scene_result_clear(sp_scene_result *r)
{
    for (int i = 0; r->objects && i < r->n_objects; i++)
        sp_parse_result_clear(&r->objects[i].result);
    free(r->objects);
    free(r->point_object);
    free(r->point_label);
    sp_mesh_clear(&r->mesh);
    free(r->face_object);
    free(r->inferred_xyz);
    free(r->inferred_object);
    free(r->inferred_label);
    sp_scene_result_init(r);
}

static float dot3(const float *a, const float *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static void apply(const float *m, const float p[3], float out[3])
{
    for (int i = 0; i < 3; i++)
        out[i] = m[4 * i] * p[0] + m[4 * i + 1] * p[1] + m[4 * i + 2] * p[2] + m[4 * i + 3];
}

static int finite3(const float *p)
{
    return isfinite(p[0]) && isfinite(p[1]) && isfinite(p[2]);
}

void sp_scene_level_frame(const float up[3], float level[9])
{
    sp_frame_level(up, level); /* one level frame for scenes and pose-free parses */
}

void sp_scene_box_pose(const float level[9], const sp_scene_box *b, float pose[16])
{
    float c[3], pb[16];
    for (int i = 0; i < 3; i++)
        c[i] = dot3(level + 3 * i, b->centre);
    sp_pose_from_box(c, b->size, b->yaw, pb);
    memset(pose, 0, 16 * sizeof *pose);
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++)
            for (int k = 0; k < 3; k++)
                pose[4 * i + j] += pb[4 * i + k] * level[3 * k + j];
        pose[4 * i + 3] = pb[4 * i + 3];
    }
    pose[15] = 1;
}

/* --- input checks ---------------------------------------------------------------------- */

static int check_input(const sp_scene_input *in, const sp_scene_options *o, size_t *valid,
                       sp_error *err)
{
    if (!in->xyz || in->n == 0)
        return sp_fail(err, SP_EINVAL, "frame: no points");
    if (in->n > SP_PARSE_MAX_POINTS)
        return sp_fail(err, SP_ELIMIT, "frame: %zu points, limit %d", in->n, SP_PARSE_MAX_POINTS);
    if ((in->width || in->height) && (size_t)in->width * in->height != in->n)
        return sp_fail(err, SP_EINVAL, "frame: organised %u x %u is not its %zu points",
                       in->width, in->height, in->n);
    if (in->n_boxes < 0 || (in->n_boxes > 0 && !in->boxes))
        return sp_fail(err, SP_EINVAL, "boxes: %d boxes without an array", in->n_boxes);
    if (in->n_boxes > SP_SCENE_MAX_BOXES)
        return sp_fail(err, SP_ELIMIT, "boxes: %d, limit %d per scene", in->n_boxes,
                       SP_SCENE_MAX_BOXES);
    if (o->yaw_unknown && (o->yaw_hypotheses < 1 || o->yaw_hypotheses > SP_SCENE_MAX_HYPOTHESES))
        return sp_fail(err, SP_EINVAL, "yaw_hypotheses: %d, must be 1 to %d", o->yaw_hypotheses,
                       SP_SCENE_MAX_HYPOTHESES);
    if (!(o->complete_distance > 0) || !isfinite(o->complete_distance) ||
        !(o->floor_margin >= 0) || !isfinite(o->floor_margin) || !(o->box_margin >= 0) ||
        !isfinite(o->box_margin))
        return sp_fail(err, SP_EINVAL, "options: complete_distance %g must be > 0, floor_margin "
                       "%g and box_margin %g >= 0", o->complete_distance, o->floor_margin,
                       o->box_margin);
    *valid = 0;
    for (size_t i = 0; i < in->n; i++) {
        const float *p = in->xyz + 3 * i;
        for (int k = 0; k < 3; k++) {
            if (isinf(p[k]))
                return sp_fail(err, SP_EINVAL, "frame: point %zu: coordinate %c is infinite", i,
                               "xyz"[k]);
            if (fabsf(p[k]) > COORD_LIMIT)
                return sp_fail(err, SP_EINVAL, "frame: point %zu: coordinate %c = %g is beyond %g m",
                               i, "xyz"[k], p[k], COORD_LIMIT);
        }
        *valid += finite3(p);
    }
    if (*valid == 0)
        return sp_fail(err, SP_EINVAL, "frame: all %zu points are NaN (no depth anywhere)", in->n);
    if (!finite3(in->sensor))
        return sp_fail(err, SP_EINVAL, "sensor origin: not finite");
    for (int b = 0; b < in->n_boxes; b++) {
        const sp_scene_box *x = &in->boxes[b];
        if (!finite3(x->centre) || fabsf(x->centre[0]) > COORD_LIMIT ||
            fabsf(x->centre[1]) > COORD_LIMIT || fabsf(x->centre[2]) > COORD_LIMIT)
            return sp_fail(err, SP_EINVAL, "box %d: centre is not a finite point within %g m", b,
                           COORD_LIMIT);
        for (int k = 0; k < 3; k++)
            if (!(x->size[k] > 0) || !isfinite(x->size[k]) || x->size[k] > COORD_LIMIT)
                return sp_fail(err, SP_EINVAL, "box %d: size[%d] is %g, must be > 0 and finite", b,
                               k, x->size[k]);
        if (!isfinite(x->yaw) || fabsf(x->yaw) > 100.0f)
            return sp_fail(err, SP_EINVAL, "box %d: yaw %g is not a finite angle (radians)", b,
                           x->yaw);
    }
    if (in->has_up) {
        float len = sqrtf(dot3(in->up, in->up));
        if (!finite3(in->up) || !(len > 1e-6f))
            return sp_fail(err, SP_EINVAL, "up: (%g %g %g) is not a direction (zero or not finite)",
                           in->up[0], in->up[1], in->up[2]);
    }
    return 0;
}

/* --- the up direction -------------------------------------------------------------------- */

static int find_up(const sp_scene_input *in, const sp_scene_options *o, sp_scene_result *out,
                   sp_error *err)
{
    sp_updir_options uo = o->updir;
    memcpy(uo.sensor, in->sensor, sizeof uo.sensor);
    uo.width = in->width;
    uo.height = in->height;
    sp_error perr = {0};
    int rc = sp_updir_estimate(in->xyz, in->n, &uo, &out->plane, &perr);
    out->has_plane = rc == 0;
    if (in->has_up) {
        float len = sqrtf(dot3(in->up, in->up));
        for (int k = 0; k < 3; k++)
            out->up[k] = in->up[k] / len;
        out->up_estimated = 0;
        if (out->has_plane) {
            out->up_disagreement_deg = sp_updir_angle_deg(out->up, out->plane.normal);
            if (out->up_disagreement_deg > o->up_warn_deg)
                snprintf(out->warning, sizeof out->warning,
                         "the given up (%.3f %.3f %.3f) is %.0f degrees from the normal of the "
                         "frame's support plane (%.3f %.3f %.3f, %zu points): check the up "
                         "direction", out->up[0], out->up[1], out->up[2],
                         out->up_disagreement_deg, out->plane.normal[0], out->plane.normal[1],
                         out->plane.normal[2], out->plane.inliers);
        }
        return 0;
    }
    if (rc) {
        sp_fail(err, rc, "no up given, and it cannot be estimated: %s", perr.msg);
        return rc;
    }
    memcpy(out->up, out->plane.normal, sizeof out->up);
    out->up_estimated = 1;
    return 0;
}

/* --- one object ------------------------------------------------------------------------ */

typedef struct {
    size_t n;
    size_t *index;          /* n frame indices, owned (freed by the scene call) */
    float *xyz;             /* 3 n, scene frame, owned */
    size_t n_support;
    size_t *support;        /* n_support frame indices of the dropped floor points, owned */
} box_points;

/* How far from the support plane a point still belongs to it: the fit's tolerance, or
 * 2.5 sigma of the plane's own depth noise at the point's range (a Kinect's floor at 4 m is
 * +-2.4 cm), at most SUPPORT_NEAR. */
static float support_tolerance(const sp_scene_result *sr, const sp_scene_input *in,
                               const float p[3], float tol)
{
    float q[3] = {p[0] - in->sensor[0], p[1] - in->sensor[1], p[2] - in->sensor[2]};
    float t = 2.5f * sr->plane.noise_k * dot3(q, q);
    return fminf(fmaxf(t, tol), SUPPORT_NEAR);
}

/* The valid points inside box b (in its canonical frame: |x| <= w/2, 0 <= y <= h,
 * |z| <= d/2), less the support ones. */
static int select_points(const sp_scene_input *in, const sp_scene_result *sr,
                         const sp_scene_options *o, const float pose[16], const sp_scene_box *b,
                         box_points *bp, sp_error *err)
{
    memset(bp, 0, sizeof *bp);
    size_t cap = 0;
    float tol = o->updir.tolerance;
    /* the support plane is this box's only where it passes near the box's bottom (a desk
     * top is the support of a lamp on it, not of the wardrobe beside the desk) */
    int use_plane = sr->has_plane && (sr->up_estimated || sr->up_disagreement_deg <= 10.0f);
    if (use_plane) {
        float p0[3] = {-sr->plane.d * sr->plane.normal[0], -sr->plane.d * sr->plane.normal[1],
                       -sr->plane.d * sr->plane.normal[2]}, q0[3];
        apply(pose, p0, q0);
        use_plane = fabsf(q0[1]) <= SUPPORT_NEAR;
    }
    for (int pass = 0; pass < 2; pass++) {
        size_t k = 0, support = 0;
        for (size_t i = 0; i < in->n; i++) {
            const float *p = in->xyz + 3 * i;
            if (!finite3(p))
                continue;
            float q[3];
            apply(pose, p, q);
            float g = o->box_margin;
            if (fabsf(q[0]) > 0.5f * b->size[0] + g || fabsf(q[2]) > 0.5f * b->size[2] + g ||
                q[1] < 0 || q[1] > b->size[1] + g)
                continue;
            if (q[1] < o->floor_margin ||
                (use_plane && fabsf(dot3(sr->plane.normal, p) + sr->plane.d) <=
                                  support_tolerance(sr, in, p, tol))) {
                if (pass == 1)
                    bp->support[support] = i;
                support++;
                continue;
            }
            if (pass == 1) {
                bp->index[k] = i;
                memcpy(bp->xyz + 3 * k, p, 3 * sizeof *p);
            }
            k++;
        }
        if (pass == 0) {
            cap = k;
            bp->index = malloc((cap + 1) * sizeof *bp->index);
            bp->xyz = malloc((3 * cap + 3) * sizeof *bp->xyz);
            bp->support = malloc((support + 1) * sizeof *bp->support);
            if (!bp->index || !bp->xyz || !bp->support)
                return sp_fail(err, SP_ENOMEM, "no memory for %zu box points", cap + support);
        }
        bp->n = k;
        bp->n_support = support;
    }
    return 0;
}

/* The yaw (mod 90 degrees) of the smallest-area rectangle around the points seen from
 * above: core/recovery/frame.h's, the same as a pose-free parse uses. */
static float footprint_yaw(const float level[9], const float *xyz, size_t n)
{
    return sp_frame_footprint_yaw(level, xyz, n);
}

/* The yaw (mod 90 degrees) the object's visible sides face, from the pixel normals of an
 * organised frame: each near-vertical surface point votes with the azimuth of its normal,
 * as the circular mean of four times the angle (faces 90 degrees apart agree). Returns 0
 * when fewer than 50 points could vote (an unorganised frame, a round object). */
static int facing_yaw(const sp_scene_input *in, const float level[9], const box_points *bp,
                      float *yaw)
{
    if (!in->width || !in->height)
        return 0;
    double c = 0, s = 0;
    size_t votes = 0;
    for (size_t j = 0; j < bp->n; j++) {
        float nrm[3];
        if (!sp_updir_pixel_normal(in->xyz, in->width, in->height, bp->index[j], 2, nrm))
            continue;
        float nx = dot3(level, nrm), ny = dot3(level + 3, nrm), nz = dot3(level + 6, nrm);
        float hz = nx * nx + nz * nz;
        if (fabsf(ny) > 0.5f || hz < 1e-6f)
            continue;
        double a = 4.0 * atan2(nx, nz);
        c += hz * cos(a);
        s += hz * sin(a);
        votes++;
    }
    if (votes < 50 || c * c + s * s < 1e-12)
        return 0;
    *yaw = (float)(atan2(s, c) / 4.0);
    return 1;
}

/* A task: one object under one yaw hypothesis. */
typedef struct {
    int object, hypothesis;
    float yaw;
    float pose[16];
    int code;
    char message[256];
    sp_parse_result result;
} task;

static void run_task(const sp_models *m, const sp_scene_input *in, const sp_scene_options *o,
                     const box_points *bp, task *t)
{
    const sp_scene_box *b = &in->boxes[t->object];
    sp_scan_input s = {.xyz = bp->xyz, .n = bp->n, .has_pose = 1, .has_sensor = 1,
                       .family = b->family[0] ? b->family : NULL};
    memcpy(s.pose, t->pose, sizeof s.pose);
    memcpy(s.sensor, in->sensor, sizeof s.sensor);
    sp_error e = {0};
    sp_parse_options po = o->parse;
    if (o->exclude_shapes)
        po.exclude_shape = o->exclude_shapes[t->object];
    sp_parse_result_init(&t->result);
    if (po.cancel && atomic_load_explicit(po.cancel, memory_order_relaxed)) {
        /* canceled (deadline, cancel request): the objects not started are not begun */
        t->code = SP_ECANCELED;
        snprintf(t->message, sizeof t->message, "canceled before box %d", t->object);
        return;
    }
    t->code = sp_parse(m, &s, &po, &t->result, &e);
    if (t->code)
        snprintf(t->message, sizeof t->message, "box %d: %.200s", t->object, e.msg);
}

/* --- labels, merged mesh, completion ------------------------------------------------------ */

/* Distance from a scene point to object k's fitted parts (its canonical frame is metric). */
static float part_distance(const sp_scene_object *ob, const float p[3])
{
    float q[3], best = INFINITY;
    apply(ob->pose, p, q);
    for (int i = 0; i < ob->result.n_boxes; i++)
        best = fminf(best, sp_box_solid_distance(&ob->result.boxes[i], q));
    return best;
}

static int label_points(const sp_scene_input *in, sp_scene_result *out, box_points *bps,
                        sp_error *err)
{
    out->n_points = in->n;
    out->point_object = malloc(in->n * sizeof *out->point_object);
    out->point_label = malloc(in->n * sizeof *out->point_label);
    float *dist = malloc(in->n * sizeof *dist); /* owned here: the best distance so far */
    if (!out->point_object || !out->point_label || !dist) {
        free(dist);
        return sp_fail(err, SP_ENOMEM, "no memory for %zu point labels", in->n);
    }
    for (size_t i = 0; i < in->n; i++) {
        out->point_object[i] = finite3(in->xyz + 3 * i) ? SP_SCENE_BACKGROUND : SP_SCENE_NO_DEPTH;
        out->point_label[i] = -1;
        dist[i] = INFINITY;
    }
    for (int k = 0; k < out->n_objects; k++) {
        sp_scene_object *ob = &out->objects[k];
        if (ob->code)
            continue;
        for (size_t j = 0; j < bps[k].n; j++) {
            size_t i = bps[k].index[j];
            float d = part_distance(ob, in->xyz + 3 * i);
            if (d < dist[i]) {
                dist[i] = d;
                out->point_object[i] = k;
                out->point_label[i] = ob->result.point_labels[j];
            }
        }
    }
    /* the floor-level points left out of the fit (leg tips, a base on the floor) join the
     * object where its fitted parts reach them */
    for (int k = 0; k < out->n_objects; k++) {
        sp_scene_object *ob = &out->objects[k];
        if (ob->code)
            continue;
        int box_label[SP_TEMPLATE_MAX_NODES];
        for (int b = 0; b < ob->result.n_boxes; b++) {
            box_label[b] = -1;
            for (int l = 0; l < ob->result.n_labels; l++)
                if (!strcmp(ob->result.box_labels[b], ob->result.label_names[l]))
                    box_label[b] = l;
        }
        for (size_t j = 0; j < bps[k].n_support; j++) {
            size_t i = bps[k].support[j];
            if (out->point_object[i] != SP_SCENE_BACKGROUND && dist[i] <= 0)
                continue;
            float q[3];
            apply(ob->pose, in->xyz + 3 * i, q);
            int best = -1;
            float bd = INFINITY;
            for (int b = 0; b < ob->result.n_boxes; b++) {
                float d = sp_box_solid_distance(&ob->result.boxes[b], q);
                if (d < bd)
                    bd = d, best = b;
            }
            if (best >= 0 && bd <= support_tolerance(out, in, in->xyz + 3 * i, SUPPORT_CLAIM) &&
                bd < dist[i]) {
                dist[i] = bd;
                out->point_object[i] = k;
                out->point_label[i] = box_label[best];
            }
        }
    }
    free(dist);
    return 0;
}

static int merge_meshes(sp_scene_result *out, sp_error *err)
{
    size_t faces = 0;
    for (int k = 0; k < out->n_objects; k++)
        if (!out->objects[k].code)
            faces += out->objects[k].result.mesh.n_faces;
    out->face_object = malloc((faces + 1) * sizeof *out->face_object);
    if (!out->face_object)
        return sp_fail(err, SP_ENOMEM, "no memory for %zu faces", faces);
    for (int k = 0; k < out->n_objects; k++) {
        const sp_mesh *m = &out->objects[k].result.mesh;
        if (out->objects[k].code || m->n_faces == 0)
            continue;
        size_t f0 = out->mesh.n_faces;
        int rc = sp_mesh_append(&out->mesh, m, err);
        if (rc)
            return rc;
        for (size_t f = f0; f < out->mesh.n_faces; f++)
            out->face_object[f] = k;
    }
    return 0;
}

/* A sorted grid of the valid frame points, for "is any point within r of q". */
typedef struct {
    uint64_t *keys;         /* sorted cell keys, owned */
    float *xyz;             /* the points in key order, owned */
    size_t n;
    float cell;
} grid;

static uint64_t cell_key(long x, long y, long z)
{
    return ((uint64_t)(x & 0x1fffff) << 42) | ((uint64_t)(y & 0x1fffff) << 21) |
           (uint64_t)(z & 0x1fffff);
}

typedef struct {
    uint64_t key;
    size_t i;
} keyed;

static int keyed_cmp(const void *a, const void *b)
{
    uint64_t x = ((const keyed *)a)->key, y = ((const keyed *)b)->key;
    return x < y ? -1 : x > y;
}

static int grid_build(const float *xyz, size_t n, float cell, grid *g, sp_error *err)
{
    memset(g, 0, sizeof *g);
    g->cell = cell;
    keyed *k = malloc((n + 1) * sizeof *k); /* owned here */
    size_t m = 0;
    if (!k)
        return sp_fail(err, SP_ENOMEM, "no memory for a grid of %zu points", n);
    for (size_t i = 0; i < n; i++) {
        const float *p = xyz + 3 * i;
        if (!finite3(p))
            continue;
        k[m].key = cell_key(lrintf(floorf(p[0] / cell)), lrintf(floorf(p[1] / cell)),
                            lrintf(floorf(p[2] / cell)));
        k[m++].i = i;
    }
    qsort(k, m, sizeof *k, keyed_cmp);
    g->keys = malloc((m + 1) * sizeof *g->keys);
    g->xyz = malloc((3 * m + 3) * sizeof *g->xyz);
    if (!g->keys || !g->xyz) {
        free(k);
        free(g->keys);
        free(g->xyz);
        memset(g, 0, sizeof *g);
        return sp_fail(err, SP_ENOMEM, "no memory for a grid of %zu points", m);
    }
    for (size_t j = 0; j < m; j++) {
        g->keys[j] = k[j].key;
        memcpy(g->xyz + 3 * j, xyz + 3 * k[j].i, 3 * sizeof *xyz);
    }
    g->n = m;
    free(k);
    return 0;
}

static void grid_clear(grid *g)
{
    free(g->keys);
    free(g->xyz);
    memset(g, 0, sizeof *g);
}

static int grid_near(const grid *g, const float q[3], float r)
{
    long cx = lrintf(floorf(q[0] / g->cell)), cy = lrintf(floorf(q[1] / g->cell)),
         cz = lrintf(floorf(q[2] / g->cell));
    for (long dx = -1; dx <= 1; dx++)
        for (long dy = -1; dy <= 1; dy++)
            for (long dz = -1; dz <= 1; dz++) {
                uint64_t key = cell_key(cx + dx, cy + dy, cz + dz);
                size_t lo = 0, hi = g->n;
                while (lo < hi) {
                    size_t mid = lo + (hi - lo) / 2;
                    if (g->keys[mid] < key)
                        lo = mid + 1;
                    else
                        hi = mid;
                }
                for (size_t j = lo; j < g->n && g->keys[j] == key; j++) {
                    const float *p = g->xyz + 3 * j;
                    float ex = p[0] - q[0], ey = p[1] - q[1], ez = p[2] - q[2];
                    if (ex * ex + ey * ey + ez * ez <= r * r)
                        return 1;
                }
            }
    return 0;
}

static int complete_scan(const sp_scene_input *in, const sp_scene_options *o,
                         sp_scene_result *out, sp_error *err)
{
    grid g;
    int rc = grid_build(in->xyz, in->n, o->complete_distance, &g, err);
    if (rc)
        return rc;
    size_t cap = 0;
    for (int k = 0; k < out->n_objects; k++) {
        size_t want = 4 * out->objects[k].n_points;
        cap += want < 2000 ? 2000 : want > 50000 ? 50000 : want;
    }
    out->inferred_xyz = malloc((3 * cap + 3) * sizeof *out->inferred_xyz);
    out->inferred_object = malloc((cap + 1) * sizeof *out->inferred_object);
    out->inferred_label = malloc((cap + 1) * sizeof *out->inferred_label);
    if (!out->inferred_xyz || !out->inferred_object || !out->inferred_label) {
        grid_clear(&g);
        return sp_fail(err, SP_ENOMEM, "no memory for %zu inferred points", cap);
    }
    for (int k = 0; k < out->n_objects && rc == 0; k++) {
        const sp_scene_object *ob = &out->objects[k];
        if (ob->code || ob->result.mesh.n_faces == 0)
            continue;
        size_t want = 4 * ob->n_points;
        want = want < 2000 ? 2000 : want > 50000 ? 50000 : want;
        sp_samples s;
        if ((rc = sp_sample_surface(&ob->result.mesh, want, o->parse.seed + (uint64_t)k, &s, err)))
            break;
        for (size_t j = 0; j < s.n; j++) {
            const float *p = s.xyz + 3 * j;
            if (grid_near(&g, p, o->complete_distance))
                continue;
            size_t t = out->n_inferred++;
            memcpy(out->inferred_xyz + 3 * t, p, 3 * sizeof *p);
            out->inferred_object[t] = k;
            int32_t l = s.label[j];
            out->inferred_label[t] = l >= 0 && l < ob->result.n_labels ? l : -1;
        }
        sp_samples_clear(&s);
    }
    grid_clear(&g);
    return rc;
}

/* --- the call ------------------------------------------------------------------------- */

int sp_scene_parse(const sp_models *m, const sp_scene_input *in, const sp_scene_options *opt,
                   sp_scene_result *out, sp_error *err)
{
    sp_scene_options defaults;
    if (!opt) {
        sp_scene_options_default(&defaults);
        opt = &defaults;
    }
    sp_scene_result_init(out);
    double t0 = now();
    size_t valid = 0;
    int rc = check_input(in, opt, &valid, err);
    if (rc)
        return rc;
    for (int b = 0; b < in->n_boxes; b++)
        if (in->boxes[b].family[0] && !sp_catalogue_family(sp_models_catalogue(m), in->boxes[b].family))
            return sp_fail(err, SP_EINVAL, "box %d: family '%s' is not a family of the models", b,
                           in->boxes[b].family);
    if ((rc = find_up(in, opt, out, err)))
        goto done;
    sp_scene_level_frame(out->up, out->level);
    int nb = in->n_boxes, H = opt->yaw_unknown ? opt->yaw_hypotheses : 1, n_tasks = 0;
    box_points *bps = calloc((size_t)nb + 1, sizeof *bps);     /* owned here */
    task *tasks = calloc((size_t)nb * H + 1, sizeof *tasks);     /* owned here */
    out->objects = calloc((size_t)nb + 1, sizeof *out->objects);
    out->n_objects = nb;
    if (!bps || !tasks || !out->objects) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for %d objects", nb);
        goto free_tasks;
    }
    for (int k = 0; k < nb; k++)
        sp_parse_result_init(&out->objects[k].result);
    /* points per box, then the tasks */
    for (int k = 0; k < nb && rc == 0; k++) {
        sp_scene_object *ob = &out->objects[k];
        sp_scene_box_pose(out->level, &in->boxes[k], ob->pose);
        ob->yaw = in->boxes[k].yaw;
        if ((rc = select_points(in, out, opt, ob->pose, &in->boxes[k], &bps[k], err)))
            break;
        ob->n_points = bps[k].n;
        ob->n_support = bps[k].n_support;
        if (bps[k].n < SP_SCENE_MIN_OBJECT_POINTS) {
            ob->code = SP_EINVAL;
            snprintf(ob->message, sizeof ob->message,
                     "box %d: %zu frame point%s inside (%zu more on its floor), at least %d "
                     "needed: is the box where the object is?", k, bps[k].n,
                     bps[k].n == 1 ? "" : "s", bps[k].n_support, SP_SCENE_MIN_OBJECT_POINTS);
            continue;
        }
        float yaw0 = in->boxes[k].yaw;
        if (opt->yaw_unknown && !facing_yaw(in, out->level, &bps[k], &yaw0))
            yaw0 = footprint_yaw(out->level, bps[k].xyz, bps[k].n);
        ob->n_hypotheses = H;
        for (int h = 0; h < H; h++) {
            task *t = &tasks[n_tasks++];
            t->object = k;
            t->hypothesis = h;
            t->yaw = yaw0 + 2 * PI_F * (float)h / (float)H;
            if (t->yaw > PI_F)
                t->yaw -= 2 * PI_F;
            sp_scene_box turned = in->boxes[k];
            turned.yaw = t->yaw;
            sp_scene_box_pose(out->level, &turned, t->pose);
            ob->hypothesis_yaw[h] = t->yaw;
        }
    }
    if (rc)
        goto free_tasks;
    int threads = opt->threads > 0 ? opt->threads : omp_get_max_threads();
    if (threads == 1 || n_tasks <= 1) {
        for (int i = 0; i < n_tasks; i++)
            run_task(m, in, opt, &bps[tasks[i].object], &tasks[i]);
    } else {
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
        for (int i = 0; i < n_tasks; i++)
            run_task(m, in, opt, &bps[tasks[i].object], &tasks[i]);
    }
    /* per object: the lowest score among its hypotheses */
    for (int i = 0; i < n_tasks; i++) {
        task *t = &tasks[i];
        if (t->code == SP_ECANCELED || t->code == SP_ENOMEM) {
            rc = sp_fail(err, t->code, "%s", t->message);
            goto free_tasks;
        }
        sp_scene_object *ob = &out->objects[t->object];
        /* the fit's energy decides between turns of the same points (the selection score's
         * support term favours whichever turn hides more of the template, measured: 31%
         * within 20 degrees on evalscenes' yaw scans against 33% by energy) */
        ob->hypothesis_score[t->hypothesis] = t->code ? INFINITY : t->result.terms.total;
    }
    for (int k = 0; k < nb; k++) {
        sp_scene_object *ob = &out->objects[k];
        if (ob->code)
            continue;
        task *best = NULL;
        for (int i = 0; i < n_tasks; i++) {
            if (tasks[i].object != k)
                continue;
            double e = ob->hypothesis_score[tasks[i].hypothesis];
            if (!best || (best->code && !tasks[i].code) ||
                (!tasks[i].code && e < ob->hypothesis_score[best->hypothesis]))
                best = &tasks[i];
        }
        if (best->code) {
            ob->code = best->code;
            snprintf(ob->message, sizeof ob->message, "%s", best->message);
            continue;
        }
        ob->result = best->result; /* moved: the task no longer owns it */
        sp_parse_result_init(&best->result);
        ob->yaw = best->yaw;
        memcpy(ob->pose, best->pose, sizeof ob->pose);
    }
    if (opt->parse.cancel && atomic_load_explicit(opt->parse.cancel, memory_order_relaxed)) {
        rc = sp_fail(err, SP_ECANCELED, "canceled before the labels and the merged mesh");
        goto free_tasks;
    }
    if ((rc = label_points(in, out, bps, err)) || (rc = merge_meshes(out, err)))
        goto free_tasks;
    if (opt->complete && (rc = complete_scan(in, opt, out, err)))
        goto free_tasks;
    out->seconds = now() - t0;
free_tasks:
    for (int i = 0; tasks && i < n_tasks; i++)
        sp_parse_result_clear(&tasks[i].result);
    for (int k = 0; bps && k < nb; k++) {
        free(bps[k].index);
        free(bps[k].xyz);
        free(bps[k].support);
    }
    free(tasks);
    free(bps);
done:
    if (rc)
        sp_scene_result_clear(out);
    return rc;
}

/* --- files -------------------------------------------------------------------------------- */

/* A colour per object, none shared by the first eight; background points are grey. */
static void object_colour(int32_t k, uint8_t rgb[3])
{
    static const uint8_t palette[8][3] = {{228, 26, 28}, {55, 126, 184}, {77, 175, 74},
                                          {152, 78, 163}, {255, 127, 0}, {200, 200, 51},
                                          {166, 86, 40}, {247, 129, 191}};
    memcpy(rgb, palette[(k < 0 ? 0 : k) % 8], 3);
}

static int ends_with(const char *s, const char *suffix)
{
    size_t a = strlen(s), b = strlen(suffix);
    if (a < b)
        return 0;
    for (size_t i = 0; i < b; i++) {
        char c = s[a - b + i];
        if ((c >= 'A' && c <= 'Z' ? c - 'A' + 'a' : c) != suffix[i])
            return 0;
    }
    return 1;
}

int sp_scene_write_merged(const char *path, const float *xyz, const uint8_t *rgb, size_t n,
                          const int32_t *point_object, const sp_mesh *mesh,
                          const int32_t *face_object, sp_error *err)
{
    int ply = ends_with(path, ".ply");
    if (!ply && !ends_with(path, ".obj"))
        return sp_fail(err, SP_EINVAL, "%s: the merged scene is written as .ply or .obj", path);
    size_t bg = 0;
    for (size_t i = 0; i < n; i++)
        bg += point_object[i] == SP_SCENE_BACKGROUND;
    size_t nv = mesh->n_vertices + bg;
    /* all owned here, freed before return */
    float *v = malloc((3 * nv + 3) * sizeof *v);
    uint8_t *col = malloc(3 * nv + 3);
    int32_t *vlabel = malloc((nv + 1) * sizeof *vlabel);
    sp_mesh obj;
    sp_mesh_init(&obj);
    int rc = 0;
    if (!v || !col || !vlabel) {
        rc = sp_fail(err, SP_ENOMEM, "%s: no memory for %zu vertices", path, nv);
        goto done;
    }
    if (mesh->n_vertices) /* an empty mesh (no object parsed) has no vertex array */
        memcpy(v, mesh->v, 3 * mesh->n_vertices * sizeof *v);
    for (size_t i = 0; i < mesh->n_vertices; i++) {
        vlabel[i] = -1;
        memset(col + 3 * i, 200, 3);
    }
    for (size_t f = 0; f < mesh->n_faces; f++)
        for (int c = 0; c < 3; c++) {
            uint32_t vi = mesh->f[3 * f + c];
            vlabel[vi] = face_object ? face_object[f] : 0;
            object_colour(vlabel[vi], col + 3 * vi);
        }
    size_t k = mesh->n_vertices;
    for (size_t i = 0; i < n; i++) {
        if (point_object[i] != SP_SCENE_BACKGROUND)
            continue;
        memcpy(v + 3 * k, xyz + 3 * i, 3 * sizeof *v);
        if (rgb)
            memcpy(col + 3 * k, rgb + 3 * i, 3);
        else
            memset(col + 3 * k, 150, 3);
        vlabel[k++] = -1;
    }
    if (ply) {
        /* vertex label: the object a vertex belongs to, -1 for background points */
        sp_ply_out o = {.xyz = v, .n_vertices = nv, .rgb = col, .vertex_label = vlabel,
                        .tri = mesh->f, .n_triangles = mesh->n_faces, .binary = 1};
        rc = sp_ply_write(path, &o, err);
        goto done;
    }
    if ((rc = sp_mesh_append(&obj, mesh, err)))
        goto done;
    for (size_t i = mesh->n_vertices; i < nv && rc == 0; i++)
        rc = sp_mesh_add_vertex(&obj, v[3 * i], v[3 * i + 1], v[3 * i + 2], NULL, err);
    if (rc == 0)
        rc = sp_mesh_write_obj(path, &obj, err);
done:
    free(v);
    free(col);
    free(vlabel);
    sp_mesh_clear(&obj);
    return rc;
}

int sp_scene_write_completed(const char *path, const float *xyz, size_t n,
                             const float *inferred, size_t n_inferred, sp_error *err)
{
    size_t valid = 0;
    for (size_t i = 0; i < n; i++)
        valid += finite3(xyz + 3 * i);
    size_t total = valid + n_inferred;
    float *v = malloc((3 * total + 3) * sizeof *v);          /* owned here */
    int32_t *flag = malloc((total + 1) * sizeof *flag);      /* owned here */
    if (!v || !flag) {
        free(v);
        free(flag);
        return sp_fail(err, SP_ENOMEM, "%s: no memory for %zu points", path, total);
    }
    size_t k = 0;
    for (size_t i = 0; i < n; i++)
        if (finite3(xyz + 3 * i)) {
            memcpy(v + 3 * k, xyz + 3 * i, 3 * sizeof *v);
            flag[k++] = 0;
        }
    for (size_t i = 0; i < n_inferred; i++) {
        memcpy(v + 3 * k, inferred + 3 * i, 3 * sizeof *v);
        flag[k++] = 1;
    }
    const char *names[2] = {"observed", "inferred"};
    int rc = sp_points_write_ply(path, v, total, flag, NULL, names, 2, err);
    free(v);
    free(flag);
    return rc;
}
