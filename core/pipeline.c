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
    if (majority_families(m, err) || load_label_sources(m, dir, err))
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
}

void sp_parse_result_init(sp_parse_result *r)
{
    memset(r, 0, sizeof *r);
    r->shape = -1;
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

/* The classifier's top-k clusters (restricted to the family hint). */
static int classify(const sp_models *m, const float *xyz, size_t n, const float *sensor,
                    const sp_scan_input *s, double log_scale, int top_k, candidate *cands,
                    int *n_cands, sp_parse_result *out, sp_error *err)
{
    const sp_net_arch *arch = sp_net_get_arch(m->net);
    sp_field_options fo;
    sp_field_options_default(&fo);
    fo.resolution = arch->in_size[0];
    int k = sp_net_n_outputs(m->net), rc = 0;
    float *field = malloc(sp_field_size(&fo) * sizeof *field);
    float *prob = malloc((size_t)k * sizeof *prob);
    sp_net_scratch *scratch = sp_net_scratch_new(m->net, 1, err);
    if (!field || !prob || !scratch) {
        rc = scratch ? sp_fail(err, SP_ENOMEM, "no memory to classify") : err->code;
        goto done;
    }
    if ((rc = sp_field_build(xyz, n, sensor, &fo, field, err)))
        goto done;
    /* the network was trained on the quantised fields of the dataset: quantise alike */
    size_t cells = (size_t)fo.resolution * fo.resolution * fo.resolution;
    for (size_t i = 0; i < cells; i++) {
        float v = fminf(fabsf(field[i]), 1.0f);
        int q = (int)lrintf(v * 127.0f);
        int known = field[cells + i] > 0.5f;
        field[i] = known ? q / 127.0f : -(float)(q > 0 ? q : 1) / 127.0f;
        field[cells + i] = known ? 1.0f : 0.0f;
    }
    if ((rc = sp_net_predict(m->net, scratch, field, 1, prob)))
        goto done;
    /* clusters of an implausible size drop out, unless that leaves nothing */
    int plausible = 0;
    for (int c = 0; c < k; c++)
        plausible += family_allowed(m, c, s->family) && size_gap(m, c, log_scale) <= log(SIZE_GATE);
    for (int chosen = 0; chosen < top_k;) {
        int best = -1;
        for (int c = 0; c < k; c++)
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
        snprintf(pc->template_name, sizeof pc->template_name, "%s",
                 m->db.template_names[m->db.clusters[best].template_index]);
        prob[best] = -1;
        chosen++;
    }
done:
    free(field);
    free(prob);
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
    int top_k = opt->top_k < 1 ? 1 : opt->top_k > SP_PARSE_MAX_TOPK ? SP_PARSE_MAX_TOPK : opt->top_k;
    float *xyz = malloc(3 * scan->n * sizeof *xyz);
    candidate *cands = calloc(SP_PARSE_MAX_TOPK, sizeof *cands);
    sp_cloud cloud = {0};
    if (!xyz || !cands) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for %zu points", scan->n);
        goto done;
    }
    float identity[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    const float *pose = scan->has_pose ? scan->pose : identity;
    invert_affine(pose, out->to_caller);
    for (size_t i = 0; i < scan->n; i++)
        apply(pose, scan->xyz + 3 * i, xyz + 3 * i);
    float sensor[3];
    if (scan->has_sensor)
        apply(pose, scan->sensor, sensor);
    /* identification */
    int n_cands = 0;
    t = now();
    sp_bounds sb = sp_bounds_of_points(xyz, scan->n);
    double log_scale = opt->unscaled ? NAN : log(fmax(sp_bounds_diagonal(&sb), 1e-6));
    if (m->net && !opt->no_classifier)
        rc = classify(m, xyz, scan->n, scan->has_sensor ? sensor : NULL, scan, log_scale, top_k,
                      cands, &n_cands, out, err);
    else
        all_templates(m, scan->family, log_scale, cands, &n_cands);
    out->seconds.classify = now() - t;
    if (rc || (rc = stop_asked(opt, "fitting", err)))
        goto done;
    if (n_cands == 0) {
        rc = sp_fail(err, SP_EINVAL, "no cluster of the model set serves %s",
                     scan->family ? scan->family : "any family");
        goto done;
    }
    t = now();
    if ((rc = sp_cloud_prepare(xyz, scan->n, opt->max_points, opt->seed, &cloud, err)))
        goto done;
    sp_fit_result best;
    int best_cand;
    if ((rc = fit_candidates(m, &cloud, opt, log_scale, cands, n_cands, &best, &best_cand, out,
                             err)))
        goto done;
    out->seconds.fit = now() - t;
    const sp_template *tp = &m->catalogue.templates[cands[best_cand].template_index];
    snprintf(out->template_name, sizeof out->template_name, "%s", tp->name);
    out->n_boxes = tp->n_nodes;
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
    sp_retrieval rv = sp_retrieve(&m->db, tp, best.params, log_scale, cands[best_cand].clusters,
                                  cands[best_cand].n_clusters, opt->exclude_shape);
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
    if ((rc = label_points(out, box_labels, xyz, scan->n, sp_bounds_diagonal(&sb), err)))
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
    if (rc)
        sp_parse_result_clear(out);
    return rc;
}
