#include "pipeline.h"
#include "modelhash.h"

#include <cJSON.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "clusterdb.h"
#include "deform.h"
#include "field.h"
#include "fileio.h"
#include "label.h"
#include "labelmap.h"
#include "meshio.h"
#include "net.h"
#include "retrieve.h"

#define COORD_LIMIT 1e6f /* metres: anything beyond is not a scan of an object */

/* Size as evidence. Scans are in metres, and after normalisation a cup and a cabinet of
 * the same proportions look alike, so candidates whose clusters are far from the scan's
 * size are gated out (a factor over SIZE_GATE) and the rest pay SIZE_WEIGHT per unit of
 * |log size ratio| in their selection score. A partial scan is smaller than its object,
 * hence the wide gate. */
#define SIZE_GATE 3.0
#define SIZE_WEIGHT 0.004

/* Labels from the retrieved mesh (fractions of the scan's bounding-box diagonal): a point
 * takes the label of the deformed mesh's nearest face within MESH_LABEL_LIMIT, and fusion
 * lets that label win where a fitted box of it lies within FUSE_NEAR (label.h). */
#define MESH_LABEL_LIMIT 0.05f
#define FUSE_NEAR 0.02f

/* Frame hypotheses (core/frame.h proposes them). The classifier sees every up at four
 * yaws square to its footprint, and its three best ups at the four between (on at most
 * FRAME_FIELD_POINTS points); the best REFINE_BEST turns are tried again REFINE_DEG either
 * side. Every classified turn then gets a quick fit (its top cluster's template, two
 * starts, QUICK_POINTS points), whose energy divided by the up's prior ranks the turns:
 * the classifier was trained on upright scans and is as sure of many a lying turn, while
 * a template fits its own upright shape best. The unit is chosen on the best turn, and the
 * best frame_fits distinct turns get the full fit (top-k clusters); the lowest energy over
 * prior wins. A scan's extent is plausible for a family between PARTIAL_SHARE of its
 * smallest member's size (a partial scan sees part of the object) and SIZE_SLACK times
 * its largest's. */
#define FRAME_FIELD_POINTS 20000
#define FRAME_MAX_HYP (SP_FRAME_MAX_UPS * SP_FRAME_YAWS + 8)
#define REFINE_BEST 2
#define QUICK_POINTS 500         /* points of a quick fit */
#define QUICK_UPS SP_FRAME_MAX_UPS /* ups whose turns get a quick fit: all */
#define REFINE_DEG 15.0f
#define PARTIAL_SHARE 0.3
#define SIZE_SLACK 1.25
#define PI_F 3.14159265358979f

/* The calibration (models/calibration.json, written by tools/calibrate): a logistic map
 * from the answer's features to P(family right), and the confidence under which the
 * answer is "none". */
#define CAL_FEATURES 4
typedef struct {
    int loaded;
    double weights[CAL_FEATURES], bias, none_threshold;
} calibration;

struct sp_models {
    sp_catalogue catalogue;
    sp_cdb db;
    sp_net *net;            /* NULL: no classifier */
    char collection[1024];
    sp_labelmap labelmap;   /* the collection's labels.json (empty without one) */
    char version[160];
    int *cluster_family;    /* per cluster: index of its members' majority family */
    int label_source[SP_CATALOGUE_MAX_FAMILIES]; /* per catalogue family (label_sources.json) */
    double *cluster_log_scale; /* per cluster: mean log of its members' sizes (metres) */
    double family_size[SP_CATALOGUE_MAX_FAMILIES][2]; /* min, max diagonal (metres) */
    calibration cal;
};

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static int family_index(const sp_catalogue *c, const char *name)
{
    for (int i = 0; i < c->n_families; i++)
        if (strcmp(c->families[i].name, name) == 0)
            return i;
    return -1;
}

static int check_db_against_catalogue(const sp_models *m, const char *path, sp_error *err)
{
    for (int t = 0; t < m->db.n_templates; t++) {
        const sp_template *tp = sp_catalogue_template(&m->catalogue, m->db.template_names[t]);
        if (!tp || tp->n_params != m->db.template_params[t])
            return sp_fail(err, SP_EFORMAT, "%s: template %s %s", path, m->db.template_names[t],
                           tp ? "has another parameter count than its file"
                              : "is not in the template folder");
    }
    return 0;
}

static int majority_families(sp_models *m, sp_error *err)
{
    m->cluster_family = calloc((size_t)m->db.n_clusters + 1, sizeof *m->cluster_family);
    if (!m->cluster_family)
        return sp_fail(err, SP_ENOMEM, "no memory for clusters");
    for (int c = 0; c < m->db.n_clusters; c++) {
        int votes[SP_CATALOGUE_MAX_FAMILIES] = {0}, best = 0;
        const sp_cdb_cluster *cl = &m->db.clusters[c];
        for (int k = 0; k < cl->n_members; k++) {
            int f = family_index(&m->catalogue, m->db.shapes[cl->members[k]].family);
            if (f >= 0 && ++votes[f] > votes[best])
                best = f;
        }
        m->cluster_family[c] = best;
    }
    m->cluster_log_scale = calloc((size_t)m->db.n_clusters + 1, sizeof *m->cluster_log_scale);
    if (!m->cluster_log_scale)
        return sp_fail(err, SP_ENOMEM, "no memory for clusters");
    for (int c = 0; c < m->db.n_clusters; c++) {
        const sp_cdb_cluster *cl = &m->db.clusters[c];
        double sum = 0;
        for (int k = 0; k < cl->n_members; k++)
            sum += log((double)m->db.shapes[cl->members[k]].frame_scale);
        m->cluster_log_scale[c] = cl->n_members ? sum / cl->n_members : 0;
    }
    return 0;
}

/* Family size ranges: dir/sizes.json when present (tools/calibrate --sizes), else the
 * collection's own sizes as the cluster database records them (the same measure). */
static int load_sizes(sp_models *m, const char *dir, sp_error *err)
{
    for (int f = 0; f < m->catalogue.n_families; f++)
        m->family_size[f][0] = INFINITY, m->family_size[f][1] = 0;
    for (int i = 0; i < m->db.n_shapes; i++) {
        int f = family_index(&m->catalogue, m->db.shapes[i].family);
        double d = m->db.shapes[i].frame_scale;
        if (f >= 0 && d > 0) {
            m->family_size[f][0] = fmin(m->family_size[f][0], d);
            m->family_size[f][1] = fmax(m->family_size[f][1], d);
        }
    }
    char path[1200];
    snprintf(path, sizeof path, "%.1000s/sizes.json", dir);
    FILE *probe = fopen(path, "rb");
    if (!probe)
        return 0;
    fclose(probe);
    size_t len = 0;
    char *text = sp_read_file(path, 1 << 20, &len, err);
    if (!text)
        return err->code;
    cJSON *root = cJSON_ParseWithLength(text, len);
    free(text);
    const cJSON *fams = cJSON_GetObjectItemCaseSensitive(root, "families");
    int rc = 0;
    if (!cJSON_IsObject(fams))
        rc = sp_fail(err, SP_EFORMAT, "%s: no \"families\" object", path);
    for (const cJSON *it = fams ? fams->child : NULL; !rc && it; it = it->next) {
        int f = family_index(&m->catalogue, it->string);
        const cJSON *lo = cJSON_GetObjectItemCaseSensitive(it, "min_m"),
                    *hi = cJSON_GetObjectItemCaseSensitive(it, "max_m");
        if (f < 0)
            continue; /* a family these templates do not serve */
        if (!cJSON_IsNumber(lo) || !cJSON_IsNumber(hi) || !(lo->valuedouble > 0) ||
            !(hi->valuedouble >= lo->valuedouble) || !isfinite(hi->valuedouble))
            rc = sp_fail(err, SP_EFORMAT, "%s: %s: min_m and max_m must be numbers, 0 < min <= max",
                         path, it->string);
        else
            m->family_size[f][0] = lo->valuedouble, m->family_size[f][1] = hi->valuedouble;
    }
    cJSON_Delete(root);
    return rc;
}

static int load_calibration(sp_models *m, const char *dir, sp_error *err)
{
    char path[1200];
    snprintf(path, sizeof path, "%.1000s/calibration.json", dir);
    FILE *probe = fopen(path, "rb");
    if (!probe)
        return 0; /* no calibration: confidence NAN, never "none" */
    fclose(probe);
    size_t len = 0;
    char *text = sp_read_file(path, 1 << 20, &len, err);
    if (!text)
        return err->code;
    cJSON *root = cJSON_ParseWithLength(text, len);
    free(text);
    const cJSON *w = cJSON_GetObjectItemCaseSensitive(root, "weights"),
                *b = cJSON_GetObjectItemCaseSensitive(root, "bias"),
                *t = cJSON_GetObjectItemCaseSensitive(root, "none_threshold");
    int rc = 0;
    if (!cJSON_IsArray(w) || cJSON_GetArraySize(w) != CAL_FEATURES || !cJSON_IsNumber(b) ||
        !cJSON_IsNumber(t))
        rc = sp_fail(err, SP_EFORMAT, "%s: needs weights (%d numbers), bias and none_threshold",
                     path, CAL_FEATURES);
    for (int k = 0; !rc && k < CAL_FEATURES; k++) {
        const cJSON *x = cJSON_GetArrayItem(w, k);
        if (!cJSON_IsNumber(x) || !isfinite(x->valuedouble))
            rc = sp_fail(err, SP_EFORMAT, "%s: weights[%d] is not a finite number", path, k);
        else
            m->cal.weights[k] = x->valuedouble;
    }
    if (!rc && (!isfinite(b->valuedouble) || !(t->valuedouble >= 0 && t->valuedouble <= 1)))
        rc = sp_fail(err, SP_EFORMAT, "%s: bias must be finite, none_threshold in [0, 1]", path);
    if (!rc) {
        m->cal.bias = b->valuedouble;
        m->cal.none_threshold = t->valuedouble;
        m->cal.loaded = 1;
    }
    cJSON_Delete(root);
    return rc;
}

/* dir/label_sources.json: {"families": {"<family>": "boxes" | "mesh" | "fused", ...}, and
 * optionally "chosen_on" (text) and "validation" (the figures the choice was made on, any
 * JSON)}. Absent: every family takes the boxes' labels. */
static int load_label_sources(sp_models *m, const char *dir, sp_error *err)
{
    for (int f = 0; f < SP_CATALOGUE_MAX_FAMILIES; f++)
        m->label_source[f] = SP_LABELS_BOXES;
    char path[1200];
    snprintf(path, sizeof path, "%.1000s/label_sources.json", dir);
    FILE *probe = fopen(path, "rb");
    if (!probe)
        return 0;
    fclose(probe);
    char *text = sp_read_file(path, (size_t)1 << 20, NULL, err);
    if (!text)
        return err->code;
    cJSON *root = cJSON_Parse(text);
    free(text);
    int rc = 0;
    const cJSON *fams = cJSON_GetObjectItemCaseSensitive(root, "families");
    if (!cJSON_IsObject(root) || !cJSON_IsObject(fams)) {
        rc = sp_fail(err, SP_EFORMAT, "%s: expected {\"families\": {family: source}}", path);
        goto done;
    }
    for (const cJSON *it = root->child; it; it = it->next)
        if (strcmp(it->string, "families") && strcmp(it->string, "chosen_on") &&
            strcmp(it->string, "validation")) {
            rc = sp_fail(err, SP_EFORMAT, "%s: unknown field '%s'", path, it->string);
            goto done;
        }
    for (const cJSON *it = fams->child; it; it = it->next) {
        int f = family_index(&m->catalogue, it->string);
        int s = cJSON_IsString(it) ? sp_label_source_parse(it->valuestring) : -1;
        if (f < 0 || s < 0) {
            rc = sp_fail(err, SP_EFORMAT, "%s: families.%s: %s", path, it->string,
                         f < 0 ? "not a family of the templates"
                               : "expected \"boxes\", \"mesh\" or \"fused\"");
            goto done;
        }
        m->label_source[f] = s;
    }
done:
    cJSON_Delete(root);
    return rc;
}

sp_models *sp_models_load(const char *dir, const char *collection, sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    sp_models *m = calloc(1, sizeof *m);
    if (!m) {
        sp_fail(err, SP_ENOMEM, "no memory for a model set");
        return NULL;
    }
    char path[1200];
    snprintf(m->collection, sizeof m->collection, "%s", collection ? collection : ".");
    if (collection && sp_labelmap_read(collection, &m->labelmap, err))
        goto fail;
    snprintf(path, sizeof path, "%.1000s/templates", dir);
    if (sp_catalogue_load(path, &m->catalogue, err))
        goto fail;
    snprintf(path, sizeof path, "%.1000s/clusters.db", dir);
    if (sp_cdb_read(path, &m->db, err) || check_db_against_catalogue(m, path, err))
        goto fail;
    snprintf(path, sizeof path, "%.1000s/net.weights", dir);
    /* Only a missing net.weights means "no classifier": one that is there and cannot be
     * read (not a regular file, no permission) fails the load. */
    if (access(path, F_OK) != 0 && errno != ENOENT) {
        sp_fail(err, SP_EIO, "%s: %s", path, strerror(errno));
        goto fail;
    }
    if (access(path, F_OK) == 0) {
        if (!(m->net = sp_net_load(path, err)))
            goto fail;
        if (sp_net_n_outputs(m->net) != m->db.n_clusters) {
            sp_fail(err, SP_EFORMAT, "%s: %d classes, but the cluster database has %d clusters",
                    path, sp_net_n_outputs(m->net), m->db.n_clusters);
            goto fail;
        }
    }
    if (majority_families(m, err) || load_label_sources(m, dir, err) ||
        load_sizes(m, dir, err) || load_calibration(m, dir, err))
        goto fail;
    /* over the bytes as stored (modelhash.h): what status, replies and scanparse-models
     * info report */
    if (sp_model_files_version(dir, m->version, NULL, err))
        goto fail;
    return m;
fail:
    sp_models_destroy(&m);
    return NULL;
}

void sp_models_destroy(sp_models **mp)
{
    sp_models *m = mp ? *mp : NULL;
    if (!m)
        return;
    sp_catalogue_clear(&m->catalogue);
    sp_cdb_clear(&m->db);
    sp_net_destroy(&m->net);
    free(m->cluster_family);
    free(m->cluster_log_scale);
    free(m);
    *mp = NULL;
}

const char *sp_models_version(const sp_models *m)
{
    return m->version;
}

const sp_catalogue *sp_models_catalogue(const sp_models *m)
{
    return &m->catalogue;
}

int sp_models_has_classifier(const sp_models *m)
{
    return m->net != NULL;
}

int sp_models_label_source(const sp_models *m, const char *family)
{
    int f = family_index(&m->catalogue, family);
    return f >= 0 ? m->label_source[f] : SP_LABELS_BOXES;
}

int sp_models_family_size(const sp_models *m, const char *family, double range[2])
{
    int f = family_index(&m->catalogue, family);
    if (f < 0 || !(m->family_size[f][1] > 0))
        return -1;
    range[0] = m->family_size[f][0];
    range[1] = m->family_size[f][1];
    return 0;
}

int sp_models_has_calibration(const sp_models *m)
{
    return m->cal.loaded;
}

void sp_pose_from_box(const float centre[3], const float size[3], float yaw, float pose[16])
{
    /* canonical = R(-yaw) (p - centre) + (0, size_y / 2, 0) */
    float c = cosf(yaw), s = sinf(yaw);
    float rot[9] = {c, 0, -s, 0, 1, 0, s, 0, c};
    memset(pose, 0, 16 * sizeof *pose);
    for (int i = 0; i < 3; i++) {
        float t = 0;
        for (int j = 0; j < 3; j++) {
            pose[4 * i + j] = rot[3 * i + j];
            t -= rot[3 * i + j] * centre[j];
        }
        pose[4 * i + 3] = t + (i == 1 ? 0.5f * size[1] : 0.0f);
    }
    pose[15] = 1;
}

void sp_pose_from_matrix(const double m[16], float pose[16])
{
    /* a rigid inverse: the transposed rotation, and minus it times the translation */
    memset(pose, 0, 16 * sizeof *pose);
    for (int r = 0; r < 3; r++) {
        double t = 0;
        for (int c = 0; c < 3; c++) {
            pose[4 * r + c] = (float)m[4 * c + r];
            t -= m[4 * c + r] * m[4 * c + 3];
        }
        pose[4 * r + 3] = (float)t;
    }
    pose[15] = 1;
}

void sp_parse_options_default(sp_parse_options *o)
{
    memset(o, 0, sizeof *o);
    o->top_k = 3;
    o->starts = 4;
    o->max_points = SP_FIT_DEFAULT_MAX_POINTS;
    o->seed = 1;
    o->want_mesh = 1;
    o->exclude_shape = -1;
    o->frame_fits = 2;
    /* auto is opt-in (a request's frame or up) until reports/posefree.json shows it
     * matches the canonical reading on canonical scans: today it does not (issue 13 notes) */
    o->frame = SP_FRAME_CANONICAL;
}

void sp_parse_result_init(sp_parse_result *r)
{
    memset(r, 0, sizeof *r);
    r->shape = -1;
    r->confidence = NAN;
    sp_mesh_init(&r->mesh);
}

void sp_parse_result_clear(sp_parse_result *r)
{
    free(r->point_labels);
    free(r->point_parts);
    for (int k = 0; k < SP_LABEL_SOURCES; k++)
        free(r->point_labels_by[k]);
    sp_mesh_clear(&r->mesh);
    sp_parse_result_init(r);
}

static void apply(const float *m, const float p[3], float out[3])
{
    for (int i = 0; i < 3; i++)
        out[i] = m[4 * i] * p[0] + m[4 * i + 1] * p[1] + m[4 * i + 2] * p[2] + m[4 * i + 3];
}

/* Inverse of an affine 4x4 (row-major); returns -1 when its 3x3 part is singular. */
static int invert_affine(const float *m, float *inv)
{
    double a = m[0], b = m[1], c = m[2], d = m[4], e = m[5], f = m[6], g = m[8], h = m[9], i = m[10];
    double det = a * (e * i - f * h) - b * (d * i - f * g) + c * (d * h - e * g);
    double scale = fabs(a) + fabs(b) + fabs(c) + fabs(d) + fabs(e) + fabs(f) + fabs(g) + fabs(h) + fabs(i);
    if (!isfinite(det) || fabs(det) <= 1e-9 * scale * scale * scale || scale == 0)
        return -1;
    double r[9] = {(e * i - f * h) / det, (c * h - b * i) / det, (b * f - c * e) / det,
                   (f * g - d * i) / det, (a * i - c * g) / det, (c * d - a * f) / det,
                   (d * h - e * g) / det, (b * g - a * h) / det, (a * e - b * d) / det};
    memset(inv, 0, 16 * sizeof *inv);
    for (int row = 0; row < 3; row++) {
        double t = 0;
        for (int col = 0; col < 3; col++) {
            inv[4 * row + col] = (float)r[3 * row + col];
            t -= r[3 * row + col] * m[4 * col + 3];
        }
        inv[4 * row + 3] = (float)t;
    }
    inv[15] = 1;
    return 0;
}

static int validate_scan(const sp_scan_input *s, sp_error *err)
{
    if (!s->xyz || s->n == 0)
        return sp_fail(err, SP_EINVAL, "empty scan: no points");
    if (s->n < SP_FIT_MIN_POINTS)
        return sp_fail(err, SP_EINVAL, "%zu point%s: a parse needs at least %d", s->n,
                       s->n == 1 ? "" : "s", SP_FIT_MIN_POINTS);
    if (s->n > SP_PARSE_MAX_POINTS)
        return sp_fail(err, SP_ELIMIT, "%zu points, limit %d", s->n, SP_PARSE_MAX_POINTS);
    for (size_t i = 0; i < 3 * s->n; i++) {
        if (!isfinite(s->xyz[i]))
            return sp_fail(err, SP_EINVAL, "point %zu: coordinate %c is %s", i / 3, "xyz"[i % 3],
                           isnan(s->xyz[i]) ? "NaN" : "infinite");
        if (fabsf(s->xyz[i]) > COORD_LIMIT)
            return sp_fail(err, SP_EINVAL, "point %zu: coordinate %c = %g is beyond %g m",
                           i / 3, "xyz"[i % 3], s->xyz[i], COORD_LIMIT);
    }
    if (s->has_pose) {
        for (int k = 0; k < 16; k++)
            if (!isfinite(s->pose[k]))
                return sp_fail(err, SP_EINVAL, "pose: element %d is not finite", k);
        if (s->pose[12] != 0 || s->pose[13] != 0 || s->pose[14] != 0 || s->pose[15] != 1)
            return sp_fail(err, SP_EINVAL, "pose: the last row must be 0 0 0 1 (affine)");
        float inv[16];
        if (invert_affine(s->pose, inv))
            return sp_fail(err, SP_EINVAL, "pose: degenerate (its 3x3 part is singular)");
    }
    if (s->has_sensor)
        for (int k = 0; k < 3; k++)
            if (!isfinite(s->sensor[k]))
                return sp_fail(err, SP_EINVAL, "sensor origin: coordinate %c is not finite",
                               "xyz"[k]);
    return 0;
}

/* --- identification --------------------------------------------------------------- */

typedef struct {
    int template_index;                         /* catalogue index */
    int n_clusters;
    int clusters[SP_PARSE_MAX_TOPK];
    double inits[SP_PARSE_MAX_TOPK][SP_TEMPLATE_MAX_PARAMS];
    float probability;
} candidate;

static double size_gap(const sp_models *m, int cluster, double log_scale)
{
    return isfinite(log_scale) ? fabs(log_scale - m->cluster_log_scale[cluster]) : 0.0;
}

static int family_allowed(const sp_models *m, int cluster, const char *family)
{
    if (!family)
        return 1;
    int f = family_index(&m->catalogue, family);
    if (f < 0)
        return 0;
    const sp_cdb_cluster *cl = &m->db.clusters[cluster];
    for (int k = 0; k < cl->n_members; k++)
        if (strcmp(m->db.shapes[cl->members[k]].family, family) == 0)
            return 1;
    return 0;
}

static int add_cluster_candidate(const sp_models *m, int cluster, float prob, candidate *cands,
                                 int *n_cands)
{
    const sp_cdb_cluster *cl = &m->db.clusters[cluster];
    const sp_template *t = sp_catalogue_template(&m->catalogue,
                                                 m->db.template_names[cl->template_index]);
    int ti = (int)(t - m->catalogue.templates);
    candidate *c = NULL;
    for (int k = 0; k < *n_cands; k++)
        if (cands[k].template_index == ti)
            c = &cands[k];
    if (!c) {
        if (*n_cands == SP_PARSE_MAX_TOPK)
            return 0;
        c = &cands[(*n_cands)++];
        memset(c, 0, sizeof *c);
        c->template_index = ti;
    }
    if (c->n_clusters == SP_PARSE_MAX_TOPK)
        return 0;
    memcpy(c->inits[c->n_clusters], cl->mean, (size_t)t->n_params * sizeof(double));
    c->clusters[c->n_clusters++] = cluster;
    c->probability += prob;
    return 0;
}

/* The network's input for n points, quantised as the training set's fields were. */
static int field_input(const sp_models *m, const float *xyz, size_t n, const float *sensor,
                       float *field, sp_error *err)
{
    const sp_net_arch *arch = sp_net_get_arch(m->net);
    sp_field_options fo;
    sp_field_options_default(&fo);
    fo.resolution = arch->in_size[0];
    int rc = sp_field_build(xyz, n, sensor, &fo, field, err);
    if (rc)
        return rc;
    size_t cells = (size_t)fo.resolution * fo.resolution * fo.resolution;
    for (size_t i = 0; i < cells; i++) {
        float v = fminf(fabsf(field[i]), 1.0f);
        int q = (int)lrintf(v * 127.0f);
        int known = field[cells + i] > 0.5f;
        field[i] = known ? q / 127.0f : -(float)(q > 0 ? q : 1) / 127.0f;
        field[cells + i] = known ? 1.0f : 0.0f;
    }
    return 0;
}

static size_t field_floats(const sp_models *m)
{
    const sp_net_arch *arch = sp_net_get_arch(m->net);
    sp_field_options fo;
    sp_field_options_default(&fo);
    fo.resolution = arch->in_size[0];
    return sp_field_size(&fo);
}

/* Whether a scan of log diagonal log_scale (metres) can be of cluster c's family. */
static int size_plausible(const sp_models *m, int cluster, double log_scale)
{
    if (!isfinite(log_scale))
        return 1;
    const double *r = m->family_size[m->cluster_family[cluster]];
    if (!(r[1] > 0))
        return 1;
    return log_scale >= log(r[0] * PARTIAL_SHARE) && log_scale <= log(r[1] * SIZE_SLACK);
}

/* The classifier's top-k clusters of prob (restricted to the family hint, and to
 * plausible sizes unless that leaves nothing) as candidates. */
static void pick_clusters(const sp_models *m, const float *prob_in, const sp_scan_input *s,
                          double log_scale, int top_k, candidate *cands, int *n_cands,
                          sp_parse_result *out)
{
    int k = sp_net_n_outputs(m->net);
    float prob[4096];
    int kk = k < 4096 ? k : 4096;
    memcpy(prob, prob_in, (size_t)kk * sizeof *prob);
    int plausible = 0;
    for (int c = 0; c < kk; c++)
        plausible += family_allowed(m, c, s->family) && size_gap(m, c, log_scale) <= log(SIZE_GATE);
    for (int chosen = 0; chosen < top_k;) {
        int best = -1;
        for (int c = 0; c < kk; c++)
            if (prob[c] >= 0 && family_allowed(m, c, s->family) &&
                (!plausible || size_gap(m, c, log_scale) <= log(SIZE_GATE)) &&
                (best < 0 || prob[c] > prob[best]))
                best = c;
        if (best < 0)
            break;
        add_cluster_candidate(m, best, prob[best], cands, n_cands);
        sp_parse_candidate *pc = &out->candidates[out->n_candidates++];
        pc->cluster = best;
        pc->probability = prob[best];
        pc->energy = pc->score = NAN;
        snprintf(pc->template_name, sizeof pc->template_name, "%s",
                 m->db.template_names[m->db.clusters[best].template_index]);
        prob[best] = -1;
        chosen++;
    }
}

/* Class probabilities of nb fields, a chunk at a time (bounded scratch). */
static int predict_fields(const sp_models *m, const float *fields, int nb, float *prob,
                          sp_error *err)
{
    enum { CHUNK = 8 };
    size_t ff = field_floats(m);
    int k = sp_net_n_outputs(m->net);
    sp_net_scratch *scratch = sp_net_scratch_new(m->net, nb < CHUNK ? nb : CHUNK, err);
    if (!scratch)
        return err->code;
    int rc = 0;
    for (int i = 0; i < nb && !rc; i += CHUNK) {
        int b = nb - i < CHUNK ? nb - i : CHUNK;
        rc = sp_net_predict(m->net, scratch, fields + (size_t)i * ff, b, prob + (size_t)i * k);
    }
    sp_net_scratch_destroy(&scratch);
    return rc;
}

/* Without a classifier: every template of the hinted family (or of every family), each
 * started from the means of its three clusters nearest the scan's size. */
static void all_templates(const sp_models *m, const char *family, double log_scale,
                          candidate *cands, int *n_cands)
{
    int n = m->db.n_clusters, *order = malloc(((size_t)n + 1) * sizeof *order);
    if (!order)
        return;
    for (int c = 0; c < n; c++)
        order[c] = c;
    for (int i = 1; i < n; i++) /* by size gap; a few hundred clusters */
        for (int j = i; j > 0 && size_gap(m, order[j], log_scale) < size_gap(m, order[j - 1], log_scale); j--) {
            int t = order[j];
            order[j] = order[j - 1];
            order[j - 1] = t;
        }
    for (int i = 0; i < n; i++) {
        int c = order[i];
        if (!family_allowed(m, c, family))
            continue;
        int already = 0;
        const sp_template *t = sp_catalogue_template(&m->catalogue,
                                                     m->db.template_names[m->db.clusters[c].template_index]);
        for (int k = 0; k < *n_cands; k++)
            if (cands[k].template_index == (int)(t - m->catalogue.templates))
                already = cands[k].n_clusters;
        if (already < 3)
            add_cluster_candidate(m, c, 0.0f, cands, n_cands);
    }
    free(order);
}

/* --- the call ------------------------------------------------------------------------- */

static int fit_candidates(const sp_models *m, const sp_cloud *cloud, const sp_parse_options *o,
                          double log_scale, candidate *cands, int n_cands, sp_fit_result *best,
                          int *best_cand, sp_parse_result *out, sp_error *err)
{
    *best_cand = -1;
    for (int k = 0; k < n_cands; k++) {
        const sp_template *t = &m->catalogue.templates[cands[k].template_index];
        sp_fit_options fo;
        sp_fit_options_default(&fo);
        fo.starts = o->starts;
        fo.seed = o->seed;
        fo.cancel = o->cancel;
        fo.energy.isa = o->energy_isa;
        fo.n_inits = cands[k].n_clusters;
        /* the cluster means, packed for the fitter (n_params values each) */
        double flat[SP_PARSE_MAX_TOPK * SP_TEMPLATE_MAX_PARAMS];
        for (int j = 0; j < cands[k].n_clusters; j++)
            memcpy(flat + (size_t)j * t->n_params, cands[k].inits[j],
                   (size_t)t->n_params * sizeof *flat);
        fo.inits = flat;
        sp_fit_result r;
        int rc = sp_fit_cloud(t, cloud, &fo, &r, err);
        if (rc)
            return rc;
        double gap = INFINITY;
        for (int j = 0; j < cands[k].n_clusters; j++)
            gap = fmin(gap, size_gap(m, cands[k].clusters[j], log_scale));
        r.score += SIZE_WEIGHT * gap;
        for (int j = 0; j < out->n_candidates; j++)
            if (!strcmp(out->candidates[j].template_name, t->name)) {
                out->candidates[j].energy = r.terms.total;
                out->candidates[j].score = r.score;
            }
        if (*best_cand < 0 || r.score < best->score) {
            *best = r;
            *best_cand = k;
        }
    }
    return *best_cand < 0 ? sp_fail(err, SP_EINVAL, "no template to fit") : 0;
}

static int labels_of_family(const sp_models *m, const char *family, sp_parse_result *out)
{
    const sp_family *f = sp_catalogue_family(&m->catalogue, family);
    out->n_labels = 0;
    for (int i = 0; f && i < f->n_labels && i < 16; i++)
        snprintf(out->label_names[out->n_labels++], SP_NAME_MAX, "%s", f->labels[i]);
    return out->n_labels;
}

static int label_index(const sp_parse_result *out, const char *name)
{
    for (int i = 0; i < out->n_labels; i++)
        if (!strcmp(out->label_names[i], name))
            return i;
    return -1;
}

/* Reads the retrieved shape's mesh and deforms it from its own fit onto the scan's. */
static int deform_mesh(const sp_models *m, const sp_template *t, int shape, int fit,
                       const sp_box *target, sp_parse_result *out, sp_error *err)
{
    const sp_cdb_shape *s = &m->db.shapes[shape];
    char path[1400];
    snprintf(path, sizeof path, "%.1000s/%.300s", m->collection, s->source);
    sp_mesh src;
    sp_mesh_init(&src);
    int rc = sp_mesh_read(path, &src, err);
    if (rc)
        return rc;
    sp_box nb[SP_TEMPLATE_MAX_NODES], sb[SP_TEMPLATE_MAX_NODES];
    sp_frame fr = {{s->frame_centre[0], s->frame_centre[1], s->frame_centre[2]}, s->frame_scale};
    sp_template_instantiate(t, s->fits[fit].params, nb);
    for (int i = 0; i < t->n_nodes; i++)
        sp_frame_box_to_caller(&fr, &nb[i], &sb[i]);
    sp_deform_points(sb, target, t->n_nodes, src.v, src.n_vertices, 1);
    /* the result's labels are the family's: the collection's names go through its
     * labels.json, and a face whose part is not one of the family's has none, so a reply
     * never carries a label outside the family's range */
    sp_mesh_clear(&out->mesh);
    const sp_family *fam = sp_catalogue_family(&m->catalogue, out->family);
    sp_labelmap_apply(&m->labelmap, &src);
    if (fam && (rc = sp_labelmap_restrict(&src, fam, err))) {
        sp_mesh_clear(&src);
        return rc;
    }
    for (int i = 0; i < out->n_labels; i++)
        if (sp_mesh_label(&out->mesh, out->label_names[i], err) < 0) {
            sp_mesh_clear(&src);
            return err->code;
        }
    rc = sp_mesh_append(&out->mesh, &src, err);
    sp_mesh_clear(&src);
    return rc;
}

/* The points' labels from each source, the chosen ones, and each point's part: the nearest
 * box of its label (the nearest box of all when no box has it). xyz canonical, the mesh
 * still in the canonical frame. */
static int label_points(sp_parse_result *out, const int *box_labels, const float *xyz,
                        size_t n, float diag, sp_error *err)
{
    out->point_labels = malloc(n * sizeof *out->point_labels);
    out->point_parts = malloc(n * sizeof *out->point_parts);
    for (int k = 0; k < SP_LABEL_SOURCES; k++)
        out->point_labels_by[k] = malloc(n * sizeof *out->point_labels_by[k]);
    int *lb = out->point_labels_by[SP_LABELS_BOXES], *lm = out->point_labels_by[SP_LABELS_MESH],
        *lf = out->point_labels_by[SP_LABELS_FUSED];
    if (!out->point_labels || !out->point_parts || !lb || !lm || !lf)
        return sp_fail(err, SP_ENOMEM, "no memory for %zu labels", n);
    out->n_points = n;
    int nb = out->n_boxes;
    sp_label_nearest_box(out->boxes, nb, xyz, n, out->point_parts);
    for (size_t i = 0; i < n; i++)
        lb[i] = out->point_parts[i] >= 0 ? box_labels[out->point_parts[i]] : -1;
    if (out->mesh.n_faces) {
        int rc = sp_label_by_mesh(&out->mesh, xyz, n, MESH_LABEL_LIMIT * diag, lm, err);
        if (rc)
            return rc;
        for (size_t i = 0; i < n; i++)
            if (lm[i] >= out->n_labels)
                lm[i] = -1; /* a label of another family's mesh: no evidence here */
        sp_label_fuse(lb, lm, out->boxes, box_labels, nb, xyz, n, FUSE_NEAR * diag, lf);
        for (size_t i = 0; i < n; i++)
            if (lm[i] < 0)
                lm[i] = lb[i]; /* no face near enough: the box's */
    } else {
        memcpy(lm, lb, n * sizeof *lm);
        memcpy(lf, lb, n * sizeof *lf);
    }
    memcpy(out->point_labels, out->point_labels_by[out->label_source], n * sizeof *lb);
    if (out->label_source == SP_LABELS_BOXES)
        return 0;
    for (size_t i = 0; i < n; i++) {
        const float *p = xyz + 3 * i;
        int best = -1;
        float bd = INFINITY;
        for (int j = 0; j < nb; j++) {
            float d = box_labels[j] == out->point_labels[i] ? sp_box_solid_distance(&out->boxes[j], p)
                                                             : INFINITY;
            if (d < bd) {
                bd = d;
                best = j;
            }
        }
        if (best >= 0)
            out->point_parts[i] = best;
    }
    return 0;
}

static void to_caller(sp_parse_result *out)
{
    for (size_t i = 0; i < out->mesh.n_vertices; i++) {
        float p[3] = {out->mesh.v[3 * i], out->mesh.v[3 * i + 1], out->mesh.v[3 * i + 2]};
        apply(out->to_caller, p, out->mesh.v + 3 * i);
    }
    for (int i = 0; i < out->n_boxes; i++)
        apply(out->to_caller, out->boxes[i].c, out->box_centre_caller[i]);
}

static void transform(const float *pose, const float *xyz, size_t n, float *out)
{
    for (size_t i = 0; i < n; i++)
        apply(pose, xyz + 3 * i, out + 3 * i);
}

/* The direction of canonical +Y and the yaw of canonical +Z about it, in the caller's
 * frame, from to_caller (canonical -> caller). */
static void frame_of_pose(const float *to_caller, sp_parse_frame *f)
{
    float up[3] = {to_caller[1], to_caller[5], to_caller[9]};
    float front[3] = {to_caller[2], to_caller[6], to_caller[10]};
    float l = sqrtf(up[0] * up[0] + up[1] * up[1] + up[2] * up[2]);
    for (int k = 0; k < 3; k++)
        f->up[k] = l > 0 ? up[k] / l : 0;
    float level[9];
    sp_frame_level(f->up, level);
    float x = level[0] * front[0] + level[1] * front[1] + level[2] * front[2];
    float z = level[6] * front[0] + level[7] * front[1] + level[8] * front[2];
    f->yaw = atan2f(x, z);
}

/* One turn of the scan the classifier looks at. */
typedef struct {
    int up;                 /* index into the up candidates */
    float yaw;
    double log_diag;        /* log of the turned points' bounding-box diagonal (caller units) */
    float top;              /* best allowed, plausible cluster probability */
} hypothesis;

static void make_level_pose(const sp_frame_candidates *fc, int up, float yaw, double scale,
                            const float *xyz, size_t n, float pose[16])
{
    float level[9];
    sp_frame_level(fc->up[up], level);
    sp_frame_pose(level, yaw, scale, xyz, n, pose);
}

static float hypothesis_top(const sp_models *m, const float *prob, const sp_scan_input *s,
                            double log_scale)
{
    int k = sp_net_n_outputs(m->net);
    float top = 0, any = 0;
    for (int c = 0; c < k; c++) {
        if (!family_allowed(m, c, s->family))
            continue;
        any = fmaxf(any, prob[c]);
        if (size_plausible(m, c, log_scale))
            top = fmaxf(top, prob[c]);
    }
    return top > 0 ? top : any;
}

static double plausible_mass(const sp_models *m, const float *prob, const sp_scan_input *s,
                             double log_scale)
{
    int k = sp_net_n_outputs(m->net);
    double mass = 0;
    for (int c = 0; c < k; c++)
        if (family_allowed(m, c, s->family) && size_plausible(m, c, log_scale))
            mass += prob[c];
    return mass;
}

/* Classifies the turns hyp[from..to) of the scan (sub: at most FRAME_FIELD_POINTS of its
 * points; work: 3 n_sub floats) into prob (K per turn). */
static int classify_turns(const sp_models *m, const sp_frame_candidates *fc, hypothesis *hyp,
                          int from, int to, const float *sub, size_t n_sub, const float *sensor,
                          float *work, float *fields, float *prob, sp_error *err)
{
    size_t ff = field_floats(m);
    int k = sp_net_n_outputs(m->net);
    for (int h = from; h < to; h++) {
        float pose[16], sens[3];
        make_level_pose(fc, hyp[h].up, hyp[h].yaw, 1.0, sub, n_sub, pose);
        transform(pose, sub, n_sub, work);
        if (sensor)
            apply(pose, sensor, sens);
        sp_bounds b = sp_bounds_of_points(work, n_sub);
        hyp[h].log_diag = log(fmax(sp_bounds_diagonal(&b), 1e-9));
        int rc = field_input(m, work, n_sub, sensor ? sens : NULL, fields + (size_t)(h - from) * ff, err);
        if (rc)
            return rc;
    }
    return predict_fields(m, fields, to - from, prob + (size_t)from * k, err);
}

typedef struct {
    float pose[16];
    double log_scale;
    int hyp;
    float prior;            /* of its up (core/frame.h); 1 for a given pose */
} frame_choice;

/* The frame of a scan without a pose (core/frame.h): up candidates, yaw hypotheses ranked
 * by the classifier, a refinement of the best, the scale by plausible mass; the caller
 * fits the best few (choices, n_choices, best first). prob_out: the K probabilities of
 * each choice. */
static int estimate_frame(const sp_models *m, const sp_scan_input *scan, const sp_parse_options *o,
                          sp_parse_frame *fr, frame_choice *choices, int *n_choices,
                          float *prob_out, sp_error *err)
{
    int k = sp_net_n_outputs(m->net), rc = 0;
    size_t n = scan->n, n_sub = n, step = 1;
    if (n > FRAME_FIELD_POINTS) {
        step = (n + FRAME_FIELD_POINTS - 1) / FRAME_FIELD_POINTS;
        n_sub = (n + step - 1) / step;
    }
    float *sub = malloc(3 * n_sub * sizeof *sub), *work = malloc(3 * n_sub * sizeof *work);
    size_t ff = field_floats(m);
    float *fields = malloc((size_t)FRAME_MAX_HYP * ff * sizeof *fields);
    float *prob = malloc((size_t)FRAME_MAX_HYP * k * sizeof *prob);
    hypothesis *hyp = calloc(FRAME_MAX_HYP, sizeof *hyp);
    if (!sub || !work || !fields || !prob || !hyp) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for the frame hypotheses");
        goto done;
    }
    for (size_t i = 0, j = 0; i < n; i += step, j++)
        memcpy(sub + 3 * j, scan->xyz + 3 * i, 3 * sizeof *sub);
    float given[3];
    if (scan->has_up) {
        memcpy(given, scan->up, sizeof given);
        float l = sqrtf(given[0] * given[0] + given[1] * given[1] + given[2] * given[2]);
        for (int q = 0; q < 3; q++)
            given[q] /= l;
    }
    sp_frame_candidates fc;
    if ((rc = sp_frame_candidates_find(sub, n_sub, scan->has_up ? given : NULL,
                                       scan->has_sensor ? scan->sensor : NULL, &fc, err)))
        goto done;
    /* every up at four yaws square to its footprint, then the best three ups at the four
     * between (round objects have no footprint direction) */
    int nh = 0;
    for (int u = 0; u < fc.n; u++)
        for (int y = 0; y < SP_FRAME_YAWS; y += 2) {
            float yaw = fc.yaw0[u] + 2 * PI_F * (float)y / SP_FRAME_YAWS;
            hyp[nh++] = (hypothesis){.up = u, .yaw = yaw > PI_F ? yaw - 2 * PI_F : yaw};
        }
    const float *sensor = scan->has_sensor ? scan->sensor : NULL;
    if ((rc = classify_turns(m, &fc, hyp, 0, nh, sub, n_sub, sensor, work, fields, prob, err)))
        goto done;
    {
        float up_top[SP_FRAME_MAX_UPS] = {0};
        for (int h = 0; h < nh; h++)
            up_top[hyp[h].up] = fmaxf(up_top[hyp[h].up], fc.prior[hyp[h].up] *
                                      hypothesis_top(m, prob + (size_t)h * k, scan, NAN));
        int n1 = nh;
        for (int r = 0; r < 3 && r < fc.n; r++) {
            int bu = 0;
            for (int u = 1; u < fc.n; u++)
                if (up_top[u] > up_top[bu])
                    bu = u;
            up_top[bu] = -1;
            for (int y = 1; y < SP_FRAME_YAWS; y += 2) {
                float yaw = fc.yaw0[bu] + 2 * PI_F * (float)y / SP_FRAME_YAWS;
                hyp[nh++] = (hypothesis){.up = bu, .yaw = yaw > PI_F ? yaw - 2 * PI_F : yaw};
            }
        }
        if ((rc = classify_turns(m, &fc, hyp, n1, nh, sub, n_sub, sensor, work, fields, prob, err)))
            goto done;
    }
    /* until the unit is chosen (after the turn), size is evidence only when given */
    double log_unit = o->unscaled || o->units == SP_UNITS_AUTO ? NAN : log(sp_units_scale(o->units));

    for (int h = 0; h < nh; h++)
        hyp[h].top = fc.prior[hyp[h].up] *
                     hypothesis_top(m, prob + (size_t)h * k, scan, hyp[h].log_diag + log_unit);
    /* refinement: the best turns again, REFINE_DEG either side */
    int order[FRAME_MAX_HYP];
    int n0 = nh;
    for (int r = 0; r < REFINE_BEST && nh + 2 <= FRAME_MAX_HYP; r++) {
        int best = -1;
        for (int h = 0; h < n0; h++) {
            int taken = 0;
            for (int q = 0; q < r; q++)
                taken |= order[q] == h;
            if (!taken && (best < 0 || hyp[h].top > hyp[best].top))
                best = h;
        }
        if (best < 0)
            break;
        order[r] = best;
        for (int sgn = -1; sgn <= 1; sgn += 2)
            hyp[nh++] = (hypothesis){.up = hyp[best].up,
                                     .yaw = hyp[best].yaw + sgn * REFINE_DEG * PI_F / 180};
    }
    if ((rc = classify_turns(m, &fc, hyp, n0, nh, sub, n_sub, sensor, work, fields, prob, err)))
        goto done;
    for (int h = n0; h < nh; h++)
        hyp[h].top = fc.prior[hyp[h].up] *
                     hypothesis_top(m, prob + (size_t)h * k, scan, hyp[h].log_diag + log_unit);
    /* the best distinct turns, best first */
    for (int h = 0; h < nh; h++)
        order[h] = h;
    for (int i = 1; i < nh; i++)
        for (int j = i; j > 0 && hyp[order[j]].top > hyp[order[j - 1]].top; j--) {
            int t = order[j];
            order[j] = order[j - 1];
            order[j - 1] = t;
        }
    int want = o->frame_fits < 1 ? 1 : o->frame_fits > 8 ? 8 : o->frame_fits;
    /* the yaw about the best up by a quick fit of each turn's top cluster (two starts,
     * 800 points): the fit's energy tells a chair's front from its side where the
     * classifier, trained on upright scans at any yaw, often does not */
    int ups[QUICK_UPS], n_qu = 0, n_turns = 0, turn[FRAME_MAX_HYP];
    for (int i = 0; i < nh && n_qu < QUICK_UPS; i++) {
        int seen = 0;
        for (int q = 0; q < n_qu; q++)
            seen |= ups[q] == hyp[order[i]].up;
        if (!seen)
            ups[n_qu++] = hyp[order[i]].up;
    }
    double quick[FRAME_MAX_HYP];
    /* the best ups' turns; between ups the energy is weighed by the up's prior */
    for (int i = 0; i < nh; i++)
        for (int q = 0; q < n_qu; q++)
            if (hyp[order[i]].up == ups[q])
                turn[n_turns++] = order[i];
    for (int i = 0; i < n_turns; i++) {
        const hypothesis *h = &hyp[turn[i]];
        const float *ph = prob + (size_t)turn[i] * k;
        int best_c = -1;
        for (int c = 0; c < k; c++)
            if (family_allowed(m, c, scan->family) &&
                size_gap(m, c, h->log_diag + log_unit) <= log(SIZE_GATE) &&
                (best_c < 0 || ph[c] > ph[best_c]))
                best_c = c;
        quick[turn[i]] = INFINITY;
        if (best_c < 0)
            continue;
        const sp_template *t = sp_catalogue_template(
            &m->catalogue, m->db.template_names[m->db.clusters[best_c].template_index]);
        float pose[16];
        make_level_pose(&fc, h->up, h->yaw, 1.0, sub, n_sub, pose);
        transform(pose, sub, n_sub, work);
        sp_cloud cl = {0};
        sp_fit_options fo;
        sp_fit_options_default(&fo);
        fo.starts = 2;
        fo.seed = o->seed;
        fo.cancel = o->cancel;
        fo.inits = m->db.clusters[best_c].mean;
        fo.n_inits = 1;
        sp_fit_result r;
        if ((rc = sp_cloud_prepare(work, n_sub, QUICK_POINTS, o->seed, &cl, err)))
            goto done;
        rc = sp_fit_cloud(t, &cl, &fo, &r, err);
        sp_cloud_clear(&cl);
        if (rc)
            goto done;
        quick[turn[i]] = r.terms.total / fc.prior[h->up];
    }
    for (int i = 1; i < n_turns; i++)
        for (int j = i; j > 0 && quick[turn[j]] < quick[turn[j - 1]]; j--) {
            int t = turn[j];
            turn[j] = turn[j - 1];
            turn[j - 1] = t;
        }
    /* the scale: the unit under which the chosen turn's plausible mass is largest */
    double scale = 1, mass[4] = {0, 0, 0, 0};
    int chosen_unit = SP_UNITS_M;
    if (o->unscaled) {
        snprintf(fr->units, sizeof fr->units, "unscaled");
        snprintf(fr->units_source, sizeof fr->units_source, "given");
    } else if (o->units != SP_UNITS_AUTO) {
        scale = sp_units_scale(o->units);
        chosen_unit = o->units;
        snprintf(fr->units, sizeof fr->units, "%s", sp_units_name(o->units));
        snprintf(fr->units_source, sizeof fr->units_source, "given");
    } else {
        /* on the chosen turn: a wrong turn's probabilities say little about the size */
        for (int u = SP_UNITS_M; u <= SP_UNITS_MM; u++)
            mass[u] = plausible_mass(m, prob + (size_t)turn[0] * k, scan,
                                     hyp[turn[0]].log_diag + log(sp_units_scale((sp_units)u)));
        /* metres win ties: the unit of every ROS message and most files */
        for (int u = SP_UNITS_CM; u <= SP_UNITS_MM; u++)
            if (mass[u] > mass[chosen_unit] + 1e-6)
                chosen_unit = u;
        double second = 0;
        for (int u = SP_UNITS_M; u <= SP_UNITS_MM; u++)
            if (u != chosen_unit)
                second = fmax(second, mass[u]);
        fr->scale_margin = (float)(mass[chosen_unit] - second);
        scale = sp_units_scale((sp_units)chosen_unit);
        snprintf(fr->units, sizeof fr->units, "%s", sp_units_name((sp_units)chosen_unit));
        snprintf(fr->units_source, sizeof fr->units_source, "auto");
    }
    log_unit = o->unscaled ? NAN : log(scale);
    *n_choices = 0;
    for (int i = 0; i < n_turns && *n_choices < want; i++) {
        const hypothesis *h = &hyp[turn[i]];
        int near = 0;
        for (int c = 0; c < *n_choices; c++)
            near |= hyp[choices[c].hyp].up == h->up &&
                    sp_frame_yaw_error_deg(hyp[choices[c].hyp].yaw, h->yaw, 1) < 20;
        if (near)
            continue;
        frame_choice *c = &choices[(*n_choices)++];
        c->hyp = turn[i];
        c->prior = fc.prior[h->up];
        make_level_pose(&fc, h->up, h->yaw, scale, scan->xyz, n, c->pose);
        c->log_scale = h->log_diag + log_unit;
        memcpy(prob_out + (size_t)(*n_choices - 1) * k, prob + (size_t)turn[i] * k,
               (size_t)k * sizeof *prob);
    }
    /* margins against the best of the others */
    const hypothesis *b = &hyp[order[0]];
    float other_up = 0, other_yaw = 0;
    for (int h = 0; h < nh; h++) {
        if (sp_frame_angle_deg(fc.up[hyp[h].up], fc.up[b->up]) > 10)
            other_up = fmaxf(other_up, hyp[h].top);
        else if (sp_frame_yaw_error_deg(hyp[h].yaw, b->yaw, 1) > 20)
            other_yaw = fmaxf(other_yaw, hyp[h].top);
    }
    fr->up_margin = fc.n > 1 ? b->top - other_up : 1;
    fr->yaw_margin = b->top - other_yaw;
    fr->scale = o->unscaled ? 1 : scale;
    fr->n_ups = fc.n;
    fr->n_hypotheses = nh;
    fr->estimated = 1;
    snprintf(fr->up_source, sizeof fr->up_source, "%s", scan->has_up ? "given" : "data");
    /* keep the hypothesis index space for the caller: store the up and yaw per choice */
    for (int c = 0; c < *n_choices; c++) {
        const hypothesis *h = &hyp[choices[c].hyp];
        choices[c].hyp = c;
        (void)h;
    }
done:
    free(sub);
    free(work);
    free(fields);
    free(prob);
    free(hyp);
    return rc;
}

static double logistic(double x)
{
    return 1.0 / (1.0 + exp(-x));
}

/* Confidence and alternatives of the answer (out's family, template, candidates) from the
 * probabilities prob of the chosen turn (NULL without a classifier). */
static void judge(const sp_models *m, const float *prob, const sp_fit_result *best,
                  sp_parse_result *out)
{
    double fam_mass[SP_CATALOGUE_MAX_FAMILIES] = {0};
    float top = 0;
    int k = m->net ? sp_net_n_outputs(m->net) : 0;
    for (int c = 0; prob && c < k; c++) {
        fam_mass[m->cluster_family[c]] += prob[c];
        top = fmaxf(top, prob[c]);
    }
    int fi = family_index(&m->catalogue, out->family);
    double mine = fi >= 0 ? fam_mass[fi] : 0, next = 0;
    for (int f = 0; f < m->catalogue.n_families; f++)
        if (f != fi)
            next = fmax(next, fam_mass[f]);
    out->features[0] = top;
    out->features[1] = mine - next;
    out->features[2] = log10(fmax(best->terms.total, 1e-6));
    out->features[3] = best->support;
    if (m->cal.loaded) {
        double z = m->cal.bias;
        for (int q = 0; q < CAL_FEATURES; q++)
            z += m->cal.weights[q] * out->features[q];
        out->confidence = logistic(z);
        out->match_none = out->confidence < m->cal.none_threshold;
    }
    /* alternatives: fitted templates by score, then families by the classifier */
    out->n_alternatives = 0;
    for (int pass = 0; pass < 2 && out->n_alternatives < 2; pass++) {
        for (;;) {
            int pick = -1;
            for (int j = 0; j < out->n_candidates; j++) {
                const sp_parse_candidate *c = &out->candidates[j];
                int fitted = isfinite(c->score);
                if (!strcmp(c->template_name, out->template_name) || fitted != (pass == 0))
                    continue;
                int dup = 0;
                for (int a = 0; a < out->n_alternatives; a++)
                    dup |= !strcmp(out->alternatives[a].template_name, c->template_name);
                if (dup)
                    continue;
                if (pick < 0 || (pass == 0 ? c->score < out->candidates[pick].score
                                           : c->probability > out->candidates[pick].probability))
                    pick = j;
            }
            if (pick < 0 || out->n_alternatives == 2)
                break;
            const sp_parse_candidate *c = &out->candidates[pick];
            sp_parse_alternative *a = &out->alternatives[out->n_alternatives++];
            snprintf(a->family, sizeof a->family, "%s",
                     m->catalogue.families[m->cluster_family[c->cluster]].name);
            memcpy(a->template_name, c->template_name, sizeof a->template_name);
            a->score = c->score;
            int f = family_index(&m->catalogue, a->family);
            a->probability = f >= 0 ? (float)fam_mass[f] : 0;
        }
    }
    /* then other families the classifier believed in, by their top cluster */
    while (prob && out->n_alternatives < 2) {
        int best_c = -1;
        for (int c = 0; c < k; c++) {
            const char *fam = m->catalogue.families[m->cluster_family[c]].name;
            int used = !strcmp(fam, out->family);
            for (int a = 0; a < out->n_alternatives; a++)
                used |= !strcmp(out->alternatives[a].family, fam);
            if (!used && (best_c < 0 || prob[c] > prob[best_c]))
                best_c = c;
        }
        if (best_c < 0)
            break;
        sp_parse_alternative *a = &out->alternatives[out->n_alternatives++];
        snprintf(a->family, sizeof a->family, "%s",
                 m->catalogue.families[m->cluster_family[best_c]].name);
        snprintf(a->template_name, sizeof a->template_name, "%s",
                 m->db.template_names[m->db.clusters[best_c].template_index]);
        a->score = NAN;
        a->probability = (float)fam_mass[m->cluster_family[best_c]];
    }
}

/* Between stages: the cancel flag (a deadline or a cancel request) stops the parse there,
 * not only inside the fitter. */
static int stop_asked(const sp_parse_options *o, const char *stage, sp_error *err)
{
    if (o->cancel && atomic_load_explicit(o->cancel, memory_order_relaxed))
        return sp_fail(err, SP_ECANCELED, "canceled before %s", stage);
    return 0;
}

int sp_parse(const sp_models *m, const sp_scan_input *scan, const sp_parse_options *opt,
             sp_parse_result *out, sp_error *err)
{
    sp_parse_options defaults;
    if (!opt) {
        sp_parse_options_default(&defaults);
        opt = &defaults;
    }
    sp_parse_result_init(out);
    double t_start = now(), t;
    int rc = validate_scan(scan, err);
    if (rc)
        return rc;
    if (scan->family && !sp_catalogue_family(&m->catalogue, scan->family))
        return sp_fail(err, SP_EINVAL, "family hint '%s' is not a known family", scan->family);
    if (opt->frame != SP_FRAME_AUTO && opt->frame != SP_FRAME_CANONICAL)
        return sp_fail(err, SP_EINVAL, "frame mode %d is not auto or canonical", (int)opt->frame);
    if ((int)opt->units < SP_UNITS_AUTO || opt->units > SP_UNITS_MM)
        return sp_fail(err, SP_EINVAL, "units %d is not auto, m, cm or mm", (int)opt->units);
    if (scan->has_up) {
        float l2 = scan->up[0] * scan->up[0] + scan->up[1] * scan->up[1] + scan->up[2] * scan->up[2];
        if (!isfinite(l2) || !(l2 > 1e-12f))
            return sp_fail(err, SP_EINVAL, "up: (%g, %g, %g) is not a direction", scan->up[0],
                           scan->up[1], scan->up[2]);
    }
    int top_k = opt->top_k < 1 ? 1 : opt->top_k > SP_PARSE_MAX_TOPK ? SP_PARSE_MAX_TOPK : opt->top_k;
    int estimate = !scan->has_pose && opt->frame == SP_FRAME_AUTO && m->net && !opt->no_classifier;
    int k_out = m->net ? sp_net_n_outputs(m->net) : 0;
    float *xyz = malloc(3 * scan->n * sizeof *xyz);
    candidate *cands = calloc(SP_PARSE_MAX_TOPK, sizeof *cands);
    candidate *best_cands = calloc(SP_PARSE_MAX_TOPK, sizeof *best_cands);
    float *probs = m->net ? malloc(8 * (size_t)k_out * sizeof *probs) : NULL;
    sp_parse_candidate *best_list = malloc(sizeof out->candidates);
    frame_choice choices[8];
    int n_choices = 1, n_cands = 0, best_n_cands = 0, best_n_list = 0, chosen = 0;
    sp_cloud cloud = {0};
    if (!xyz || !cands || !best_cands || !best_list || (m->net && !probs)) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for %zu points", scan->n);
        goto done;
    }
    t = now();
    if (estimate) {
        if ((rc = estimate_frame(m, scan, opt, &out->frame, choices, &n_choices, probs, err)))
            goto done;
    } else {
        /* a given pose, or the canonical frame; explicit units scale either */
        float identity[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
        memcpy(choices[0].pose, scan->has_pose ? scan->pose : identity, sizeof choices[0].pose);
        choices[0].prior = 1;
        double scale = opt->units == SP_UNITS_AUTO ? 1 : sp_units_scale(opt->units);
        for (int i = 0; i < 12; i++)
            choices[0].pose[i] *= (float)scale;
        out->frame.scale = scale;
        snprintf(out->frame.units, sizeof out->frame.units, "%s",
                 opt->unscaled ? "unscaled" : opt->units == SP_UNITS_AUTO ? "m" : sp_units_name(opt->units));
        snprintf(out->frame.units_source, sizeof out->frame.units_source, "%s",
                 opt->units == SP_UNITS_AUTO && !opt->unscaled ? "auto" : "given");
        snprintf(out->frame.up_source, sizeof out->frame.up_source, "%s",
                 scan->has_pose ? "pose" : "canonical");
        out->frame.up_margin = out->frame.yaw_margin = out->frame.scale_margin = NAN;
        out->frame.n_ups = out->frame.n_hypotheses = 1;
        transform(choices[0].pose, scan->xyz, scan->n, xyz);
        sp_bounds sb = sp_bounds_of_points(xyz, scan->n);
        choices[0].log_scale = opt->unscaled ? NAN : log(fmax(sp_bounds_diagonal(&sb), 1e-6));
        if (m->net && !opt->no_classifier) {
            float sensor[3];
            if (scan->has_sensor)
                apply(choices[0].pose, scan->sensor, sensor);
            size_t ff = field_floats(m);
            float *field = malloc(ff * sizeof *field);
            if (!field) {
                rc = sp_fail(err, SP_ENOMEM, "no memory to classify");
                goto done;
            }
            rc = field_input(m, xyz, scan->n, scan->has_sensor ? sensor : NULL, field, err);
            if (!rc)
                rc = predict_fields(m, field, 1, probs, err);
            free(field);
            if (rc)
                goto done;
        }
    }
    out->seconds.classify = now() - t;
    /* identification: each chosen frame's top clusters fitted; the lowest score wins */
    t = now();
    sp_fit_result best = {0};
    double best_score = INFINITY;
    for (int c = 0; c < n_choices; c++) {
        if ((rc = stop_asked(opt, "fitting", err)))
            goto done;
        transform(choices[c].pose, scan->xyz, scan->n, xyz);
        n_cands = 0;
        out->n_candidates = 0;
        memset(cands, 0, SP_PARSE_MAX_TOPK * sizeof *cands);
        if (probs)
            pick_clusters(m, probs + (size_t)c * k_out, scan, choices[c].log_scale, top_k, cands,
                          &n_cands, out);
        else
            all_templates(m, scan->family, choices[c].log_scale, cands, &n_cands);
        if (n_cands == 0) {
            rc = sp_fail(err, SP_EINVAL, "no cluster of the model set serves %s",
                         scan->family ? scan->family : "any family");
            goto done;
        }
        sp_cloud_clear(&cloud);
        if ((rc = sp_cloud_prepare(xyz, scan->n, opt->max_points, opt->seed, &cloud, err)))
            goto done;
        sp_fit_result r;
        int best_cand;
        if ((rc = fit_candidates(m, &cloud, opt, choices[c].log_scale, cands, n_cands, &r,
                                 &best_cand, out, err)))
            goto done;
        /* between turns of the same points the fit's energy decides (the selection score's
         * support term favours whichever turn hides more of the template; core/scene.h) */
        double weighed = r.terms.total / (choices[c].prior > 0 ? choices[c].prior : 1);
        if (c == 0 || weighed < best_score) {
            best_score = weighed;
            best = r;
            chosen = c;
            best_cands[0] = cands[best_cand];
            best_n_cands = 1;
            best_n_list = out->n_candidates;
            memcpy(best_list, out->candidates, (size_t)out->n_candidates * sizeof *best_list);
        }
    }
    out->frame.n_fitted = n_choices;
    out->n_candidates = best_n_list;
    memcpy(out->candidates, best_list, (size_t)best_n_list * sizeof *best_list);
    (void)best_n_cands;
    float *pose = choices[chosen].pose;
    double log_scale = choices[chosen].log_scale;
    memcpy(out->frame.pose, pose, sizeof out->frame.pose);
    invert_affine(pose, out->to_caller);
    frame_of_pose(out->to_caller, &out->frame);
    if (estimate) {
        float l = sqrtf(out->to_caller[1] * out->to_caller[1] + out->to_caller[5] * out->to_caller[5] +
                        out->to_caller[9] * out->to_caller[9]);
        out->frame.scale = l; /* caller units per metre is 1 / scale: the column has it */
        out->frame.scale = 1.0 / (l > 0 ? l : 1);
        if (!opt->unscaled)
            out->frame.scale = sp_units_scale(sp_units_of_scale(out->frame.scale) == SP_UNITS_AUTO
                                                  ? SP_UNITS_M
                                                  : sp_units_of_scale(out->frame.scale));
        else
            out->frame.scale = 1;
    }
    transform(pose, scan->xyz, scan->n, xyz);
    out->seconds.fit = now() - t;
    const sp_template *tp = &m->catalogue.templates[best_cands[0].template_index];
    snprintf(out->template_name, sizeof out->template_name, "%s", tp->name);
    out->n_boxes = tp->n_nodes;
    /* the fit's boxes are in the frame the cloud was given in: the chosen turn's */
    memcpy(out->boxes, best.boxes, sizeof out->boxes);
    for (int i = 0; i < tp->n_nodes; i++) {
        snprintf(out->box_labels[i], SP_NAME_MAX, "%s", tp->nodes[i].label);
        snprintf(out->box_names[i], SP_NAME_MAX, "%s", tp->nodes[i].name);
    }
    out->n_params = tp->n_params;
    memcpy(out->params, best.params, sizeof out->params);
    out->terms = best.terms;
    out->score = best.score;
    /* retrieval: among the chosen clusters of the winning template (every cluster of it
     * without a classifier) */
    if ((rc = stop_asked(opt, "retrieval", err)))
        goto done;
    t = now();
    sp_retrieval rv = sp_retrieve(&m->db, tp, best.params, log_scale, best_cands[0].clusters,
                                  best_cands[0].n_clusters, opt->exclude_shape);
    if (rv.shape < 0)
        rv = sp_retrieve(&m->db, tp, best.params, log_scale, NULL, 0, opt->exclude_shape);
    out->seconds.retrieve = now() - t;
    out->shape = rv.shape;
    const char *family = scan->family ? scan->family
                         : rv.shape >= 0 ? m->db.shapes[rv.shape].family
                                         : tp->families[0];
    snprintf(out->family, sizeof out->family, "%s", family);
    labels_of_family(m, family, out);
    if (rv.shape >= 0) {
        snprintf(out->shape_id, sizeof out->shape_id, "%s", m->db.shapes[rv.shape].id);
        snprintf(out->shape_family, sizeof out->shape_family, "%s", m->db.shapes[rv.shape].family);
    }
    judge(m, probs ? probs + (size_t)chosen * k_out : NULL, &best, out);
    /* deformation: also when the mesh is not wanted but the family's labels come from it */
    if ((rc = stop_asked(opt, "deformation", err)))
        goto done;
    int fam = family_index(&m->catalogue, family);
    out->label_source = fam >= 0 ? m->label_source[fam] : SP_LABELS_BOXES;
    t = now();
    if ((opt->want_mesh || out->label_source != SP_LABELS_BOXES) && rv.shape >= 0 &&
        (rc = deform_mesh(m, tp, rv.shape, rv.fit, out->boxes, out, err))) {
        if (opt->want_mesh)
            goto done;
        /* the mesh was wanted for its labels only (its file may be absent where the models
         * serve without the collection): the boxes' labels then */
        rc = 0;
        out->label_source = SP_LABELS_BOXES;
        sp_mesh_clear(&out->mesh);
    }
    out->seconds.deform = now() - t;
    /* labels */
    t = now();
    int box_labels[SP_TEMPLATE_MAX_NODES];
    for (int i = 0; i < tp->n_nodes; i++)
        box_labels[i] = label_index(out, tp->nodes[i].label);
    sp_bounds lb = sp_bounds_of_points(xyz, scan->n); /* the chosen frame's points */
    if ((rc = label_points(out, box_labels, xyz, scan->n, sp_bounds_diagonal(&lb), err)))
        goto done;
    if (!opt->want_mesh)
        sp_mesh_clear(&out->mesh);
    out->seconds.label = now() - t;
    to_caller(out);
    out->seconds.total = now() - t_start;
done:
    sp_cloud_clear(&cloud);
    free(xyz);
    free(cands);
    free(best_cands);
    free(probs);
    free(best_list);
    if (rc)
        sp_parse_result_clear(out);
    return rc;
}
