#include "posefree.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "bvh.h"
#include "chamfer.h"
#include "dataset.h"
#include "frame.h"
#include "label.h"
#include "rng.h"
#include "sample.h"
#include "scan.h"
#include "split.h"

#define PI 3.14159265358979
#define CHAMFER_POINTS 2000

const char *const sp_pf_condition_names[PF_CONDITIONS] = {"a_canonical", "b_yaw", "c_zup_yaw",
                                                          "d_optical_yaw", "e_millimetres",
                                                          "f_zup_yaw_millimetres"};

int sp_pf_half(const char *id)
{
    /* FNV-1a, then splitmix64's finaliser: the dataset split takes (h >> 33) % 5 of the
     * plain hash, and a bit of that hash (or of one with another basis) is correlated
     * with it; the finaliser's bits are not */
    uint64_t h = 1469598103934665603ull;
    for (; *id; id++)
        h = (h ^ (unsigned char)*id) * 1099511628211ull;
    h ^= h >> 30;
    h *= 0xbf58476d1ce4e5b9ULL;
    h ^= h >> 27;
    h *= 0x94d049bb133111ebULL;
    h ^= h >> 31;
    return (int)(h & 1);
}

static void matmul3(const float *a, const float *b, float *out)
{
    float r[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            r[3 * i + j] = a[3 * i] * b[j] + a[3 * i + 1] * b[3 + j] + a[3 * i + 2] * b[6 + j];
    memcpy(out, r, sizeof r);
}

void sp_pf_condition(int c, uint64_t seed, sp_pf_transform *t)
{
    sp_rng rng;
    sp_rng_seed(&rng, seed ^ 0x51ed27f1u);
    float yaw = (float)(2 * PI * sp_rng_uniform(&rng));
    float cy = cosf(yaw), sy = sinf(yaw);
    float ry[9] = {cy, 0, sy, 0, 1, 0, -sy, 0, cy};          /* about +Y */
    float zup[9] = {1, 0, 0, 0, 0, -1, 0, 1, 0};             /* +Y -> +Z, +Z -> -Y */
    float optical[9] = {1, 0, 0, 0, -1, 0, 0, 0, -1};        /* +Y -> -Y: 180 about X */
    float id[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
    t->scale = 1;
    switch (c) {
    case PF_YAW: memcpy(t->rot, ry, sizeof ry); break;
    case PF_ZUP: matmul3(zup, ry, t->rot); break;
    case PF_OPTICAL: matmul3(optical, ry, t->rot); break;
    case PF_MM: memcpy(t->rot, id, sizeof id); t->scale = 1000; break;
    case PF_ZUP_MM: matmul3(zup, ry, t->rot); t->scale = 1000; break;
    default: memcpy(t->rot, id, sizeof id); break;
    }
    for (int k = 0; k < 3; k++) {
        t->up[k] = t->rot[3 * k + 1];
        t->front[k] = t->rot[3 * k + 2];
    }
}

int sp_pf_held_out(const char *tool, const char *models_dir, const sp_cdb *db,
                   const char *db_path, sp_cdb *held, const sp_cdb **src, int *exclude)
{
    sp_split_status split;
    sp_split_check(db, db_path, &split);
    sp_cdb_init(held);
    *src = db;
    *exclude = 1;
    if (split.state == SP_SPLIT_BROKEN) {
        fprintf(stderr, "%s: refusing to evaluate: %s\n", tool, split.message);
        return -1;
    }
    if (split.state == SP_SPLIT_UNKNOWN) {
        fprintf(stderr, "%s: warning: %s\n", tool, split.message);
        return 0;
    }
    char path[1200];
    snprintf(path, sizeof path, "%.1000s/heldout.db", models_dir);
    sp_error err = {0};
    if (sp_cdb_read(path, held, &err)) {
        fprintf(stderr, "%s: %s (the held-out shapes of a clean split)\n", tool, err.msg);
        return -1;
    }
    *src = held;
    *exclude = 0;
    return 0;
}

int sp_pf_yaw_fold(const char *s)
{
    /* lamp_pendant is a straight lamp upside down: lathed shade, cord and canopy, all
     * round (tools/gen/lamp.c); it joined the catalogue after this list was written, as
     * did chair_stool, whose shapes are round seats on three legs at any phase: no front */
    if (!strcmp(s, "mug_plain") || !strcmp(s, "lamp_straight") || !strcmp(s, "lamp_pendant") ||
        !strcmp(s, "table_pedestal") || !strcmp(s, "chair_stool"))
        return 0;
    if (!strcmp(s, "table_four_legs") || !strcmp(s, "table_trestle") || !strcmp(s, "bench_plain"))
        return 2;
    return 1;
}

/* Whether turning every box a half (quarters 2) or a quarter (quarters 1) turn about the
 * vertical axis through (cx, cz) lands it on a box of b of the same size, within tol. */
static int turn_maps_onto(const sp_box *b, int n, float cx, float cz, int quarters, float tol)
{
    for (int i = 0; i < n; i++) {
        if (b[i].s[0] <= 0 || b[i].s[1] <= 0 || b[i].s[2] <= 0)
            continue;
        float dx = b[i].c[0] - cx, dz = b[i].c[2] - cz, c[3], sz[3];
        if (quarters == 2) {
            c[0] = cx - dx, c[2] = cz - dz;
            sz[0] = b[i].s[0], sz[2] = b[i].s[2];
        } else {
            c[0] = cx + dz, c[2] = cz - dx;
            sz[0] = b[i].s[2], sz[2] = b[i].s[0];
        }
        c[1] = b[i].c[1];
        sz[1] = b[i].s[1];
        int found = 0;
        for (int j = 0; j < n && !found; j++) {
            int same = 1;
            for (int k = 0; k < 3; k++)
                same &= fabsf(b[j].c[k] - c[k]) <= tol && fabsf(b[j].s[k] - sz[k]) <= tol;
            found = same;
        }
        if (!found)
            return 0;
    }
    return 1;
}

int sp_pf_shape_fold(const sp_catalogue *cat, const sp_cdb *db, const sp_cdb_shape *s)
{
    int structure = sp_pf_yaw_fold(s->type);
    if (structure == 0 || s->n_fits <= 0 || s->best_fit < 0 || s->best_fit >= s->n_fits)
        return structure;
    const sp_cdb_fit *f = &s->fits[s->best_fit];
    const sp_template *t = sp_catalogue_template(cat, db->template_names[f->template_index]);
    if (!t)
        return structure;
    sp_box b[SP_TEMPLATE_MAX_NODES];
    sp_template_instantiate(t, f->params, b);
    sp_bounds r = sp_bounds_of_boxes(b, (size_t)t->n_nodes);
    float cx = 0.5f * (r.lo[0] + r.hi[0]), cz = 0.5f * (r.lo[2] + r.hi[2]);
    float tol = 0.03f * sp_bounds_diagonal(&r);
    if (turn_maps_onto(b, t->n_nodes, cx, cz, 1, tol))
        return 4;
    if (turn_maps_onto(b, t->n_nodes, cx, cz, 2, tol))
        return structure > 2 ? structure : 2;
    return structure;
}

static void to_caller(const sp_pf_transform *t, const float *p, float *out)
{
    for (int i = 0; i < 3; i++)
        out[i] = (float)t->scale * (t->rot[3 * i] * p[0] + t->rot[3 * i + 1] * p[1] +
                                    t->rot[3 * i + 2] * p[2]);
}

static void from_caller(const sp_pf_transform *t, const float *p, float *out)
{
    for (int i = 0; i < 3; i++) /* R^T p / s */
        out[i] = (float)((t->rot[i] * p[0] + t->rot[3 + i] * p[1] + t->rot[6 + i] * p[2]) /
                         t->scale);
}

static int label_in(const sp_family *f, const char *name)
{
    for (int i = 0; i < f->n_labels; i++)
        if (!strcmp(f->labels[i], name))
            return i;
    return -1;
}

int sp_pf_run(const sp_models *m, const sp_mesh *mesh, const sp_family *fam, const char *family,
              int fold, int strict_fold, const sp_pf_transform *t, const sp_parse_options *po, uint64_t seed,
              int full_resolution, sp_pf_outcome *out, sp_error *err)
{
    memset(out, 0, sizeof *out);
    out->yaw_error_deg = out->yaw_error_strict_deg = out->confidence = NAN;
    sp_bvh *bvh = sp_bvh_new(mesh, err);
    if (!bvh)
        return err->code;
    sp_scan sc;
    sp_scan_init(&sc);
    sp_samples ts = {0}, rs = {0};
    sp_parse_result r;
    sp_parse_result_init(&r);
    float *xyz = NULL;
    int *pred = NULL, *gt = NULL, rc;
    sp_scan_options so;
    sp_bounds object = sp_mesh_bounds(mesh);
    sp_dataset_scan_options(&object, &so);
    if (full_resolution) {
        sp_scan_options sensor;
        sp_scan_options_default(&sensor);
        so.width = sensor.width;
        so.height = sensor.height;
    }
    for (int attempt = 0; attempt < 8; attempt++)
        if ((rc = sp_scan_render(bvh, mesh, &so, seed + 7919u * (uint64_t)attempt, &sc, err)) ||
            sc.n >= 64)
            break;
    if (rc)
        goto done;
    if (sc.n < 64) {
        rc = sp_fail(err, SP_EINVAL, "no scan with 64 points in 8 tries");
        goto done;
    }
    if (!(xyz = malloc(3 * sc.n * sizeof *xyz))) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for %zu points", sc.n);
        goto done;
    }
    for (size_t i = 0; i < sc.n; i++)
        to_caller(t, sc.xyz + 3 * i, xyz + 3 * i);
    sp_scan_input in = {.xyz = xyz, .n = sc.n, .has_sensor = 1};
    to_caller(t, sc.origin, in.sensor);
    if ((rc = sp_parse(m, &in, po, &r, err)))
        goto done;
    out->ok = 1;
    out->seconds = r.seconds.total;
    out->confidence = r.confidence;
    out->match_none = r.match_none;
    memcpy(out->features, r.features, sizeof out->features);
    snprintf(out->family, sizeof out->family, "%s", r.family);
    out->family_right = family && !strcmp(r.family, family);
    /* up and yaw: the result's canonical axes in the caller's frame against the truth's */
    float up[3] = {r.to_caller[1], r.to_caller[5], r.to_caller[9]};
    float front[3] = {r.to_caller[2], r.to_caller[6], r.to_caller[10]};
    out->up_error_deg = sp_frame_angle_deg(up, t->up);
    if (fold > 0) {
        float level[9];
        sp_frame_level(t->up, level);
        float a = atan2f(level[0] * front[0] + level[1] * front[1] + level[2] * front[2],
                         level[6] * front[0] + level[7] * front[1] + level[8] * front[2]);
        float b = atan2f(level[0] * t->front[0] + level[1] * t->front[1] + level[2] * t->front[2],
                         level[6] * t->front[0] + level[7] * t->front[1] + level[8] * t->front[2]);
        out->yaw_error_deg = sp_frame_yaw_error_deg(a, b, fold);
        if (strict_fold > 0)
            out->yaw_error_strict_deg = sp_frame_yaw_error_deg(a, b, strict_fold);
    }
    /* scale: caller units per metre, estimated (1 / frame.scale) against the truth */
    out->scale_error = fabs(1.0 / (r.frame.scale * t->scale) - 1.0);
    if (!fam)
        goto done;
    /* part IoU of the scan's points */
    pred = malloc(sc.n * sizeof *pred);
    gt = malloc(sc.n * sizeof *gt);
    if (!pred || !gt) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for labels");
        goto done;
    }
    for (size_t i = 0; i < sc.n; i++) {
        int p = r.point_labels[i];
        pred[i] = p >= 0 ? label_in(fam, r.label_names[p]) : -1;
        int l = sc.label[i];
        gt[i] = l >= 0 && l < mesh->n_labels ? label_in(fam, mesh->label_names[l]) : -1;
    }
    out->part_iou = sp_part_iou(pred, gt, sc.n, fam->n_labels);
    /* Chamfer of the recovered mesh, brought back through T^-1 */
    out->chamfer = 1.0;
    if (r.mesh.n_faces) {
        for (size_t i = 0; i < r.mesh.n_vertices; i++) {
            float p[3];
            from_caller(t, r.mesh.v + 3 * i, p);
            memcpy(r.mesh.v + 3 * i, p, sizeof p);
        }
        if (sp_sample_surface(mesh, CHAMFER_POINTS, 3, &ts, err) == 0 &&
            sp_sample_surface(&r.mesh, CHAMFER_POINTS, 5, &rs, err) == 0) {
            double diag = sp_bounds_diagonal(&object);
            out->chamfer = sp_chamfer_points(rs.xyz, rs.n, ts.xyz, ts.n) / (diag * diag);
        }
    }
done:
    free(pred);
    free(gt);
    free(xyz);
    sp_parse_result_clear(&r);
    sp_samples_clear(&ts);
    sp_samples_clear(&rs);
    sp_scan_clear(&sc);
    sp_bvh_destroy(&bvh);
    return rc;
}
