#include "pipeline.h"
#include "framesearch.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "deform.h"
#include "label.h"
#include "labelmap.h"
#include "meshio.h"
#include "net.h"
#include "retrieve.h"

#define COORD_LIMIT 1e6f /* metres: anything beyond is not a scan of an object */

/* Size as evidence: candidates whose clusters are far from the scan's size are gated out
 * (SP_MODELS_SIZE_GATE, models.h) and the rest pay SIZE_WEIGHT per unit of |log size
 * ratio| in their selection score. */
#define SIZE_WEIGHT 0.004

/* Labels from the retrieved mesh (fractions of the scan's bounding-box diagonal): a point
 * takes the label of the deformed mesh's nearest face within MESH_LABEL_LIMIT, and fusion
 * lets that label win where a fitted box of it lies within FUSE_NEAR (label.h). */
#define MESH_LABEL_LIMIT 0.05f
#define FUSE_NEAR 0.02f

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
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
    o->frame_fits = 1;
    o->frame = SP_FRAME_AUTO;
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
        if (sp_affine_invert(s->pose, inv))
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
        plausible += sp_models_cluster_serves(m, c, s->family) && sp_models_size_gap(m, c, log_scale) <= log(SP_MODELS_SIZE_GATE);
    for (int chosen = 0; chosen < top_k;) {
        int best = -1;
        for (int c = 0; c < kk; c++)
            if (prob[c] >= 0 && sp_models_cluster_serves(m, c, s->family) &&
                (!plausible || sp_models_size_gap(m, c, log_scale) <= log(SP_MODELS_SIZE_GATE)) &&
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


/* Without a classifier: every template of the hinted family (or of every family), each
 * started from the means of its three clusters nearest the scan's size. */
static void all_templates(const sp_models *m, const char *family, double log_scale,
                          candidate *cands, int *n_cands, sp_parse_result *out)
{
    int n = m->db.n_clusters, *order = malloc(((size_t)n + 1) * sizeof *order);
    if (!order)
        return;
    for (int c = 0; c < n; c++)
        order[c] = c;
    for (int i = 1; i < n; i++) /* by size gap; a few hundred clusters */
        for (int j = i; j > 0 && sp_models_size_gap(m, order[j], log_scale) < sp_models_size_gap(m, order[j - 1], log_scale); j--) {
            int t = order[j];
            order[j] = order[j - 1];
            order[j - 1] = t;
        }
    for (int i = 0; i < n; i++) {
        int c = order[i];
        if (!sp_models_cluster_serves(m, c, family))
            continue;
        int already = 0;
        const sp_template *t = sp_catalogue_template(&m->catalogue,
                                                     m->db.template_names[m->db.clusters[c].template_index]);
        for (int k = 0; k < *n_cands; k++)
            if (cands[k].template_index == (int)(t - m->catalogue.templates))
                already = cands[k].n_clusters;
        if (already < 3)
            add_cluster_candidate(m, c, 0.0f, cands, n_cands);
        /* each template once in the answer's list (its nearest cluster by size), so that
         * the alternatives are the other fitted templates, as with a classifier */
        int listed = 0;
        for (int j = 0; j < out->n_candidates; j++)
            listed |= !strcmp(out->candidates[j].template_name, t->name);
        if (!listed && out->n_candidates < SP_PARSE_MAX_TOPK * 4) {
            sp_parse_candidate *pc = &out->candidates[out->n_candidates++];
            pc->cluster = c;
            pc->probability = 0;
            pc->energy = pc->score = NAN;
            snprintf(pc->template_name, sizeof pc->template_name, "%s", t->name);
        }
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
            gap = fmin(gap, sp_models_size_gap(m, cands[k].clusters[j], log_scale));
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
 * box of its label (the nearest box of all when no box has it), as the box of the part
 * instance it is a piece of (box_instance, sp_template_node.instance). xyz canonical, the
 * mesh still in the canonical frame. */
static int label_points(sp_parse_result *out, const int *box_labels, const int *box_instance,
                        const float *xyz, size_t n, float diag, sp_error *err)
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
    /* a point whose label is not its nearest box's: the nearest box of its label */
    for (size_t i = 0; i < n && out->label_source != SP_LABELS_BOXES; i++) {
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
    for (size_t i = 0; i < n; i++)
        if (out->point_parts[i] >= 0)
            out->point_parts[i] = box_instance[out->point_parts[i]];
    return 0;
}

static void to_caller(sp_parse_result *out)
{
    for (size_t i = 0; i < out->mesh.n_vertices; i++) {
        float p[3] = {out->mesh.v[3 * i], out->mesh.v[3 * i + 1], out->mesh.v[3 * i + 2]};
        sp_affine_apply(out->to_caller, p, out->mesh.v + 3 * i);
    }
    for (int i = 0; i < out->n_boxes; i++)
        sp_affine_apply(out->to_caller, out->boxes[i].c, out->box_centre_caller[i]);
}

/* The up margin feature, clipped at UP_MARGIN_CAP. Where no up was searched (given, or the
 * pose or canonical frame) it is the value that says nothing, the calibration's
 * up_margin_not_searched (tools/calibrate: the mean over its scans, known and unknown
 * objects weighed alike), as a given up says nothing of the object; NAN without a
 * calibration, which tools/calibrate fills in the same way. */
#define UP_MARGIN_CAP 3.0

/* How far (log) the scan's size lies outside the sizes of a family's collection shapes:
 * 0 inside, and 0 when the size is unknown. A partial scan is somewhat smaller than its
 * object, so a little under the smallest is common; a carton scanned as a dresser is a
 * third of the smallest dresser. */
static double size_outside(const sp_models *m, const char *family, double log_scale)
{
    double r[2];
    if (!isfinite(log_scale) || sp_models_family_size(m, family, r))
        return 0;
    double lo = log(r[0]), hi = log(r[1]);
    return log_scale < lo ? lo - log_scale : log_scale > hi ? log_scale - hi : 0;
}

/* Confidence and alternatives of the answer (out's family, template, candidates) from the
 * probabilities prob of the chosen turn (NULL without a classifier), the fit, the
 * retrieved shape's distance (in the template's spacings) and the scan's log size (metres;
 * NAN unscaled). */
static void judge(const sp_models *m, const float *prob, const sp_fit_result *best,
                  double shape_distance, double log_scale, sp_parse_result *out)
{
    double fam_mass[SP_CATALOGUE_MAX_FAMILIES] = {0};
    float top = 0;
    int k = m->net ? sp_net_n_outputs(m->net) : 0;
    for (int c = 0; prob && c < k; c++) {
        fam_mass[m->cluster_family[c]] += prob[c];
        top = fmaxf(top, prob[c]);
    }
    int fi = sp_models_family_index(m, out->family);
    double mine = fi >= 0 ? fam_mass[fi] : 0, next = 0;
    for (int f = 0; f < m->catalogue.n_families; f++)
        if (f != fi)
            next = fmax(next, fam_mass[f]);
    out->features[0] = top;
    out->features[1] = mine - next;
    out->features[2] = log10(fmax(best->terms.total, 1e-6));
    out->features[3] = best->support;
    out->features[4] = isfinite(shape_distance) ? shape_distance : 2.0;
    out->features[5] = size_outside(m, out->family, log_scale);
    /* an object of no family (a box, a bottle) fits lying as well as standing: a clear up
     * is evidence of a known shape (on the calibration half's samples its AUC between known
     * and unknown objects is 0.76, the family margin's 0.84) */
    double um = out->frame.up_margin;
    out->features[6] = !isfinite(um) ? (m->cal.loaded ? m->cal.up_margin_not_searched : NAN)
                       : um < 0 ? 0 : um > UP_MARGIN_CAP ? UP_MARGIN_CAP : um;
    if (m->cal.loaded) {
        out->confidence = sp_models_logistic(&m->cal.confidence, out->features);
        out->match_none = out->confidence *
                              sp_models_logistic(&m->cal.in_catalogue, out->features) <
                          m->cal.none_threshold;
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
            int f = sp_models_family_index(m, a->family);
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
    int k_out = m->net ? sp_net_n_outputs(m->net) : 0;
    float *xyz = malloc(3 * scan->n * sizeof *xyz);
    candidate *cands = calloc(SP_PARSE_MAX_TOPK, sizeof *cands);
    candidate *best_cands = calloc(SP_PARSE_MAX_TOPK, sizeof *best_cands);
    /* the classifier's probabilities of each frame choice; none asked of it without a
     * classifier or with no_classifier (identification then fits every template) */
    int classify = m->net && !opt->no_classifier;
    int estimate = !scan->has_pose && opt->frame == SP_FRAME_AUTO && classify;
    float *probs = classify ? malloc(SP_FRAME_MAX_CHOICES * (size_t)k_out * sizeof *probs) : NULL;
    sp_parse_candidate *best_list = malloc(sizeof out->candidates);
    sp_frame_choice choices[SP_FRAME_MAX_CHOICES];
    int n_choices = 1, n_cands = 0, best_n_cands = 0, best_n_list = 0, chosen = 0;
    sp_cloud cloud = {0};
    if (!xyz || !cands || !best_cands || !best_list || (classify && !probs)) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for %zu points", scan->n);
        goto done;
    }
    t = now();
    if (estimate) {
        if ((rc = sp_frame_search(m, scan, opt, &out->frame, choices, &n_choices, probs, err)))
            goto done;
    } else {
        /* a given pose, or the canonical frame; explicit units scale either */
        float identity[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
        memcpy(choices[0].pose, scan->has_pose ? scan->pose : identity, sizeof choices[0].pose);
        choices[0].prior = 1;
        choices[0].top = 1;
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
        sp_affine_apply_points(choices[0].pose, scan->xyz, scan->n, xyz);
        sp_bounds sb = sp_bounds_of_points(xyz, scan->n);
        choices[0].log_scale = opt->unscaled ? NAN : log(fmax(sp_bounds_diagonal(&sb), 1e-6));
        if (classify) {
            float sensor[3];
            if (scan->has_sensor)
                sp_affine_apply(choices[0].pose, scan->sensor, sensor);
            size_t ff = sp_models_field_floats(m);
            float *field = malloc(ff * sizeof *field);
            if (!field) {
                rc = sp_fail(err, SP_ENOMEM, "no memory to classify");
                goto done;
            }
            rc = sp_models_field(m, xyz, scan->n, scan->has_sensor ? sensor : NULL, field, err);
            if (!rc)
                rc = sp_models_predict(m, field, 1, probs, err);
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
        sp_affine_apply_points(choices[c].pose, scan->xyz, scan->n, xyz);
        n_cands = 0;
        out->n_candidates = 0;
        memset(cands, 0, SP_PARSE_MAX_TOPK * sizeof *cands);
        if (probs)
            pick_clusters(m, probs + (size_t)c * k_out, scan, choices[c].log_scale, top_k, cands,
                          &n_cands, out);
        else
            all_templates(m, scan->family, choices[c].log_scale, cands, &n_cands, out);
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
        /* between turns of the same points the frame search's turn score decides, on the
         * full fit (the selection score's support term favours whichever turn hides more
         * of the template; core/recovery/scene.h) */
        double weighed = 0;
        if (n_choices > 1) {
            const sp_template *ct = &m->catalogue.templates[cands[best_cand].template_index];
            double dist = sp_retrieve(&m->db, ct, r.params, NAN, NULL, 0, opt->exclude_shape).distance;
            weighed = sp_frame_turn_score(r.terms.total, dist, choices[c].prior, choices[c].top);
        }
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
    sp_affine_invert(pose, out->to_caller);
    sp_frame_of_pose(out->to_caller, &out->frame);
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
    sp_affine_apply_points(pose, scan->xyz, scan->n, xyz);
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
    /* the retrieved shape's distance in the template's spacings: a four-engined airplane's
     * nearest collection shape lies about five times as far as a mug's, so the raw distance
     * said as much of the template as of the fit (in spacings, on the calibration half, unknown
     * objects flagged at 4% of the known rose from 22 to 33 of 60) */
    double spacings = rv.distance / sp_models_template_spacing(m, tp->name);
    judge(m, probs ? probs + (size_t)chosen * k_out : NULL, &best, spacings, log_scale, out);
    /* deformation: also when the mesh is not wanted but the family's labels come from it */
    if ((rc = stop_asked(opt, "deformation", err)))
        goto done;
    int fam = sp_models_family_index(m, family);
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
    int box_labels[SP_TEMPLATE_MAX_NODES], box_instance[SP_TEMPLATE_MAX_NODES];
    for (int i = 0; i < tp->n_nodes; i++) {
        box_labels[i] = label_index(out, tp->nodes[i].label);
        box_instance[i] = tp->nodes[i].instance;
    }
    sp_bounds lb = sp_bounds_of_points(xyz, scan->n); /* the chosen frame's points */
    if ((rc = label_points(out, box_labels, box_instance, xyz, scan->n,
                           sp_bounds_diagonal(&lb), err)))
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
