#include "job.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "field.h"
#include "fit.h"
#include "label.h"
#include "pipeline.h"
#include "scene.h"

static double now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return 1e3 * (double)ts.tv_sec + 1e-6 * (double)ts.tv_nsec;
}

void sp_job_scratch_clear(sp_job_scratch *s)
{
    free(s->ints);
    s->ints = NULL;
    s->cap_ints = 0;
}

static int *scratch_ints(sp_job_scratch *s, size_t n)
{
    if (n > s->cap_ints) {
        int *grown = realloc(s->ints, n * sizeof *grown);
        if (!grown)
            return NULL;
        s->ints = grown;
        s->cap_ints = n;
    }
    return s->ints;
}

void sp_job_cancel(sp_job *j)
{
    atomic_store_explicit(&j->cancel, 1, memory_order_relaxed);
}

/* Per point n of the request and per point m kept for fitting (see sp_job_memory_estimate):
 * fit holds xyz (12 n), the cloud preparation's index and scratch (12 n), labels, boxes
 * and nearest (12 n), the reply's frames and their encoding (16 n); the kept cloud with
 * its coarse copy (16 m) and up to SP_FIT_MAX_STARTS float scratch rows (256 m). parse
 * holds xyz and the recovery's copy (24 n), the preparation (12 n), labels three times
 * (12 n), the same fitting per candidate, the field and a mesh allowance. */
#define EST_FIT_PER_POINT 52u
#define EST_PARSE_PER_POINT 48u
#define EST_PER_KEPT_POINT (16u + 4u * SP_FIT_MAX_STARTS)
#define EST_FIXED ((size_t)256 << 10)        /* headers, template, result structs */
#define EST_PARSE_MESH ((size_t)16 << 20)    /* a deformed collection mesh and its frames */

size_t sp_job_memory_estimate(const sp_proto_request *req)
{
    size_t n = req->n_points;
    if (req->type == SP_PROTO_T_FIT) {
        size_t m = req->fit.max_points ? (size_t)req->fit.max_points : 2000;
        if (m > n)
            m = n;
        return EST_FIXED + EST_FIT_PER_POINT * n + EST_PER_KEPT_POINT * m;
    }
    size_t m = req->parse.max_points ? (size_t)req->parse.max_points : 2000;
    if (m > n)
        m = n;
    sp_field_options fo;
    sp_field_options_default(&fo);
    return EST_FIXED + EST_PARSE_PER_POINT * n + EST_PER_KEPT_POINT * m +
           sp_field_size(&fo) * sizeof(float) + (req->parse.mesh ? EST_PARSE_MESH : 0);
}

static void fail(sp_job_output *out, int code, const char *msg)
{
    out->code = code;
    snprintf(out->message, sizeof out->message, "%s", msg);
}

/* The core's error codes as the protocol's. Input the codec let through but the fitter
 * refuses (all points at one spot) is the points' fault. */
static int code_of(int sp_code, int input_stage)
{
    switch (sp_code) {
    case SP_ECANCELED: return SP_PROTO_CANCELED;
    case SP_ENOMEM: return SP_PROTO_INTERNAL;
    case SP_EINVAL: return input_stage ? SP_PROTO_BAD_POINTS : SP_PROTO_FIT_FAILED;
    default: return SP_PROTO_FIT_FAILED;
    }
}

/* fit: one named template by CMA-ES, then every input point labelled by its nearest box. */
static void run_fit(const sp_job_input *in, sp_job_scratch *scratch, sp_job_output *out)
{
    const sp_proto_request *req = in->req;
    const sp_template *t = in->tmpl;
    double t0 = now_ms();
    sp_fit_options opt;
    sp_fit_options_default(&opt);
    opt.seed = req->fit.seed;
    opt.starts = req->fit.starts;
    opt.restarts = req->fit.restarts;
    opt.max_evals = req->fit.max_evals;
    if (req->fit.max_points)
        opt.max_points = (size_t)req->fit.max_points;
    opt.cancel = in->cancel;

    sp_error err = {0};
    sp_cloud cloud;
    int rc = sp_cloud_prepare(req->xyz, req->n_points, opt.max_points, opt.seed, &cloud, &err);
    if (rc) {
        fail(out, code_of(rc, 1), err.msg);
        return;
    }
    sp_fit_result *res = malloc(sizeof *res);
    sp_proto_fit_reply *r = calloc(1, sizeof *r);
    int32_t *labels = malloc(4 * req->n_points + 4), *boxes = malloc(4 * req->n_points + 4);
    int *nearest = scratch_ints(scratch, req->n_points);
    if (!res || !r || !labels || !boxes || !nearest) {
        fail(out, SP_PROTO_INTERNAL, "no memory for the fit of a job");
        goto done;
    }
    rc = sp_fit_cloud(t, &cloud, &opt, res, &err);
    if (rc) {
        fail(out, code_of(rc, 0), err.msg);
        goto done;
    }
    double t1 = now_ms();

    /* Part labels: the distinct node labels in node order; each box's index among them. */
    int box_label[SP_TEMPLATE_MAX_NODES], box_index[SP_TEMPLATE_MAX_NODES];
    for (int i = 0; i < t->n_nodes; i++) {
        int k = 0;
        while (k < r->n_labels && strcmp(r->labels[k], t->nodes[i].label) != 0)
            k++;
        if (k == r->n_labels)
            snprintf(r->labels[r->n_labels++], sizeof r->labels[0], "%s", t->nodes[i].label);
        box_label[i] = k;
        box_index[i] = i;
    }
    sp_label_by_boxes(res->boxes, box_index, t->n_nodes, req->xyz, req->n_points, nearest);
    for (size_t p = 0; p < req->n_points; p++) {
        boxes[p] = nearest[p];
        labels[p] = nearest[p] >= 0 ? box_label[nearest[p]] : -1;
    }
    double t2 = now_ms();

    r->n_points = req->n_points;
    snprintf(r->template_name, sizeof r->template_name, "%s", t->name);
    r->n_families = t->n_families < SP_PROTO_MAX_FAMILIES ? t->n_families : SP_PROTO_MAX_FAMILIES;
    for (int i = 0; i < r->n_families; i++)
        snprintf(r->families[i], sizeof r->families[i], "%s", t->families[i]);
    r->n_params = res->n_params;
    for (int i = 0; i < res->n_params; i++) {
        snprintf(r->param_names[i], sizeof r->param_names[i], "%s", t->params[i].name);
        r->params[i] = res->params[i];
    }
    r->n_boxes = t->n_nodes;
    for (int i = 0; i < t->n_nodes; i++) {
        snprintf(r->boxes[i].node, sizeof r->boxes[i].node, "%s", t->nodes[i].name);
        snprintf(r->boxes[i].label, sizeof r->boxes[i].label, "%s", t->nodes[i].label);
        memcpy(r->boxes[i].centre, res->boxes[i].c, sizeof r->boxes[i].centre);
        memcpy(r->boxes[i].size, res->boxes[i].s, sizeof r->boxes[i].size);
    }
    r->energy = (sp_proto_energy){res->terms.proj, res->terms.bbox, res->terms.min,
                                  res->terms.disent, res->terms.total};
    r->support = res->support;
    r->score = res->score;
    r->evaluations = res->evaluations;
    r->best_start = res->best_start;
    memcpy(r->frame_centre, res->frame.centre, sizeof r->frame_centre);
    r->frame_scale = res->frame.scale;
    snprintf(r->models.version, sizeof r->models.version, "%s", in->models->version);
    r->models.generation = in->models->generation;
    r->queue_ms = in->queue_ms;
    r->fit_ms = t1 - t0;
    r->label_ms = t2 - t1;
    r->total_ms = in->queue_ms + (t2 - t0);
    r->point_labels = labels;
    r->point_boxes = boxes;
    sp_proto_error perr;
    if (sp_proto_encode_fit_reply(req->job, r, &out->reply, &perr)) {
        fail(out, SP_PROTO_INTERNAL, perr.msg);
        goto done;
    }
    out->code = SP_PROTO_OK;
done:
    sp_cloud_clear(&cloud);
    free(res);
    free(r);
    free(labels);
    free(boxes);
}

/* The protocol's pose maps the object frame to the scan's; the recovery call wants the
 * other way round (scan -> canonical). The codec has checked the matrix is rigid. */
static void invert_rigid(const double *m, float *inv)
{
    memset(inv, 0, 16 * sizeof *inv);
    for (int r = 0; r < 3; r++) {
        double t = 0;
        for (int c = 0; c < 3; c++) {
            inv[4 * r + c] = (float)m[4 * c + r]; /* the transpose of the rotation */
            t -= m[4 * c + r] * m[4 * c + 3];
        }
        inv[4 * r + 3] = (float)t;
    }
    inv[15] = 1;
}

static void parse_reply_from(const sp_job_input *in, const sp_parse_result *res,
                             const sp_template *t, sp_proto_parse_reply *r)
{
    r->n_points = in->req->n_points;
    snprintf(r->template_name, sizeof r->template_name, "%s", res->template_name);
    snprintf(r->family, sizeof r->family, "%s", res->family);
    r->n_params = res->n_params;
    for (int i = 0; i < res->n_params && i < SP_PROTO_MAX_PARAMS; i++) {
        snprintf(r->param_names[i], sizeof r->param_names[i], "%s", t->params[i].name);
        r->params[i] = res->params[i];
    }
    r->n_boxes = res->n_boxes;
    for (int i = 0; i < res->n_boxes && i < SP_PROTO_MAX_BOXES; i++) {
        snprintf(r->boxes[i].node, sizeof r->boxes[i].node, "%s", t->nodes[i].name);
        snprintf(r->boxes[i].label, sizeof r->boxes[i].label, "%s", res->box_labels[i]);
        memcpy(r->boxes[i].centre, res->boxes[i].c, sizeof r->boxes[i].centre);
        memcpy(r->boxes[i].size, res->boxes[i].s, sizeof r->boxes[i].size);
    }
    r->energy = (sp_proto_energy){res->terms.proj, res->terms.bbox, res->terms.min,
                                  res->terms.disent, res->terms.total};
    for (int i = 0; i < res->n_candidates && r->n_clusters < SP_PROTO_MAX_TOP_K; i++) {
        sp_proto_cluster *c = &r->clusters[r->n_clusters++];
        c->rank = i + 1;
        c->id = res->candidates[i].cluster;
        snprintf(c->template_name, sizeof c->template_name, "%s", res->candidates[i].template_name);
        c->probability = res->candidates[i].probability;
        c->has_energy = res->candidates[i].energy != 0;
        c->energy = (float)res->candidates[i].energy;
    }
    for (int k = 0; k < 16; k++)
        r->to_caller[k] = res->to_caller[k];
    r->has_retrieved = res->shape >= 0;
    snprintf(r->retrieved_shape, sizeof r->retrieved_shape, "%s", res->shape_id);
    snprintf(r->retrieved_family, sizeof r->retrieved_family, "%s", res->shape_family);
    r->n_labels = res->n_labels;
    for (int i = 0; i < res->n_labels && i < SP_PROTO_MAX_LABELS; i++)
        snprintf(r->labels[i], sizeof r->labels[i], "%s", res->label_names[i]);
    snprintf(r->models.version, sizeof r->models.version, "%s", in->models->version);
    r->models.generation = in->models->generation;
    r->queue_ms = in->queue_ms;
    r->classify_ms = 1e3 * res->seconds.classify;
    r->fit_ms = 1e3 * res->seconds.fit;
    r->retrieve_ms = 1e3 * res->seconds.retrieve;
    r->deform_ms = 1e3 * res->seconds.deform;
    r->label_ms = 1e3 * res->seconds.label;
    r->total_ms = in->queue_ms + 1e3 * res->seconds.total;
}

/* parse: the recovery call (core/pipeline.h) on the worker, its result as the reply. */
static void run_parse(const sp_job_input *in, sp_job_scratch *scratch, sp_job_output *out)
{
    (void)scratch;
    const sp_proto_request *req = in->req;
    const sp_models *models = in->models->recovery;
    sp_scan_input scan = {.xyz = req->xyz, .n = req->n_points,
                          .family = req->family[0] ? req->family : NULL};
    if (req->pose.kind == SP_PROTO_POSE_MATRIX) {
        invert_rigid(req->pose.matrix, scan.pose);
        scan.has_pose = 1;
    } else if (req->pose.kind == SP_PROTO_POSE_BOX) {
        sp_pose_from_box(req->pose.centre, req->pose.size, req->pose.yaw, scan.pose);
        scan.has_pose = 1;
    }
    if (req->has_sensor_origin) {
        memcpy(scan.sensor, req->sensor_origin, sizeof scan.sensor);
        scan.has_sensor = 1;
    }
    sp_parse_options po;
    sp_parse_options_default(&po);
    if (req->parse.top_k)
        po.top_k = req->parse.top_k;
    po.seed = req->parse.seed;
    if (req->parse.max_points)
        po.max_points = (size_t)req->parse.max_points;
    po.want_mesh = req->parse.mesh;
    po.unscaled = req->parse.unscaled;
    /* issue 13: the frame and unit (an up asks for the rest of the frame to be found) */
    if (req->has_up) {
        memcpy(scan.up, req->up, sizeof scan.up);
        scan.has_up = 1;
        po.frame = SP_FRAME_AUTO;
    }
    if (req->parse.frame[0])
        sp_frame_mode_parse(req->parse.frame, &po.frame, NULL); /* checked by the decoder */
    if (req->parse.units[0])
        sp_units_parse(req->parse.units, &po.units, NULL);
    po.cancel = in->cancel;
    sp_parse_result *res = malloc(sizeof *res);
    sp_proto_parse_reply *r = calloc(1, sizeof *r);
    sp_error err = {0};
    if (!res || !r) {
        fail(out, SP_PROTO_INTERNAL, "no memory for the parse of a job");
        goto done;
    }
    sp_parse_result_init(res);
    int rc = sp_parse(models, &scan, &po, res, &err);
    if (rc) {
        fail(out, rc == SP_ECANCELED ? SP_PROTO_CANCELED
                  : rc == SP_ENOMEM  ? SP_PROTO_INTERNAL
                  : rc == SP_EINVAL  ? SP_PROTO_BAD_POINTS
                                     : SP_PROTO_FIT_FAILED,
             err.msg);
        goto done;
    }
    const sp_template *t = sp_catalogue_template(sp_models_catalogue(models), res->template_name);
    parse_reply_from(in, res, t, r);
    r->has_frame = 1;
    r->frame.estimated = res->frame.estimated;
    snprintf(r->frame.up_source, sizeof r->frame.up_source, "%s", res->frame.up_source);
    memcpy(r->frame.up, res->frame.up, sizeof r->frame.up);
    r->frame.yaw = res->frame.yaw;
    snprintf(r->frame.units, sizeof r->frame.units, "%s", res->frame.units);
    snprintf(r->frame.units_source, sizeof r->frame.units_source, "%s", res->frame.units_source);
    r->frame.scale = res->frame.scale;
    r->frame.up_margin = res->frame.estimated ? res->frame.up_margin : NAN;
    r->frame.yaw_margin = res->frame.estimated ? res->frame.yaw_margin : NAN;
    r->frame.scale_margin = res->frame.estimated ? res->frame.scale_margin : NAN;
    r->has_confidence = 1;
    r->confidence = res->confidence;
    r->match_none = res->match_none;
    r->n_alternatives = res->n_alternatives;
    for (int i = 0; i < res->n_alternatives && i < 2; i++) {
        snprintf(r->alternatives[i].family, sizeof r->alternatives[i].family, "%s",
                 res->alternatives[i].family);
        snprintf(r->alternatives[i].template_name, sizeof r->alternatives[i].template_name, "%s",
                 res->alternatives[i].template_name);
        r->alternatives[i].has_score = isfinite(res->alternatives[i].score);
        r->alternatives[i].score = res->alternatives[i].score;
        r->alternatives[i].probability = res->alternatives[i].probability;
    }
    if (req->parse.labels) {
        r->point_labels = malloc(4 * req->n_points + 4);
        if (!r->point_labels) {
            fail(out, SP_PROTO_INTERNAL, "no memory for labels");
            goto done;
        }
        for (size_t i = 0; i < req->n_points; i++)
            r->point_labels[i] = res->point_labels[i];
    }
    if (po.want_mesh && res->mesh.n_faces) {
        /* The reply owns copies: the result's mesh goes with the result. */
        r->has_mesh = 1;
        r->n_vertices = res->mesh.n_vertices;
        r->n_faces = res->mesh.n_faces;
        r->vertices = malloc(12 * r->n_vertices + 4);
        r->faces = malloc(12 * r->n_faces + 4);
        r->face_labels = malloc(4 * r->n_faces + 4);
        if (!r->vertices || !r->faces || !r->face_labels) {
            fail(out, SP_PROTO_INTERNAL, "no memory for the mesh");
            goto done;
        }
        memcpy(r->vertices, res->mesh.v, 12 * r->n_vertices);
        memcpy(r->faces, res->mesh.f, 12 * r->n_faces);
        memcpy(r->face_labels, res->mesh.face_label, 4 * r->n_faces);
    }
    sp_proto_error perr;
    if (sp_proto_encode_parse_reply(req->job, r, &out->reply, &perr)) {
        fail(out, SP_PROTO_INTERNAL, perr.msg);
        goto done;
    }
    out->code = SP_PROTO_OK;
done:
    if (res)
        sp_parse_result_clear(res);
    free(res);
    if (r) {
        free(r->point_labels);
        free(r->vertices);
        free(r->faces);
        free(r->face_labels);
    }
    free(r);
}

/* scene: every box of a frame (core/scene.h), objects on this worker's OpenMP threads. */
static void run_scene(const sp_job_input *in, sp_job_scratch *scratch, sp_job_output *out)
{
    (void)scratch;
    const sp_proto_request *req = in->req;
    const sp_models *models = in->models->recovery;
    sp_scene_box *boxes = calloc((size_t)req->n_boxes + 1, sizeof *boxes);
    sp_scene_result *res = malloc(sizeof *res);
    sp_proto_scene_reply *r = calloc(1, sizeof *r);
    if (!boxes || !res || !r) {
        fail(out, SP_PROTO_INTERNAL, "no memory for the scene of a job");
        free(boxes);
        free(res);
        free(r);
        return;
    }
    sp_scene_result_init(res);
    for (int k = 0; k < req->n_boxes; k++) {
        memcpy(boxes[k].centre, req->boxes[k].centre, sizeof boxes[k].centre);
        memcpy(boxes[k].size, req->boxes[k].size, sizeof boxes[k].size);
        boxes[k].yaw = req->boxes[k].yaw;
        snprintf(boxes[k].family, sizeof boxes[k].family, "%s", req->boxes[k].family);
    }
    sp_scene_input si = {.xyz = req->xyz, .n = req->n_points, .width = req->width,
                         .height = req->height, .has_up = req->has_up, .boxes = boxes,
                         .n_boxes = req->n_boxes};
    memcpy(si.up, req->up, sizeof si.up);
    sp_scene_options so;
    sp_scene_options_default(&so);
    so.parse.top_k = req->scene.top_k;
    so.parse.seed = req->scene.seed;
    if (req->scene.max_points)
        so.parse.max_points = (size_t)req->scene.max_points;
    so.parse.want_mesh = req->scene.mesh || req->scene.complete;
    so.parse.cancel = in->cancel;
    so.yaw_unknown = req->scene.yaw_unknown;
    so.yaw_hypotheses = req->scene.yaw_hypotheses;
    so.complete = req->scene.complete;
    sp_error err = {0};
    double t0 = now_ms();
    int rc = sp_scene_parse(models, &si, &so, res, &err);
    if (rc) {
        fail(out, code_of(rc, rc == SP_EINVAL), err.msg);
        goto done;
    }
    r->n_points = req->n_points;
    memcpy(r->up, res->up, sizeof r->up);
    r->up_estimated = res->up_estimated;
    r->has_plane = res->has_plane;
    memcpy(r->plane_normal, res->plane.normal, sizeof r->plane_normal);
    r->plane_d = res->plane.d;
    r->plane_inliers = res->plane.inliers;
    r->has_disagreement = !isnan(res->up_disagreement_deg);
    r->up_disagreement_deg = r->has_disagreement ? res->up_disagreement_deg : 0;
    snprintf(r->warning, sizeof r->warning, "%s", res->warning);
    r->n_objects = res->n_objects;
    r->objects = calloc((size_t)res->n_objects + 1, sizeof *r->objects);
    if (!r->objects) {
        fail(out, SP_PROTO_INTERNAL, "no memory for the scene reply");
        goto done;
    }
    size_t face = 0;
    for (int k = 0; k < res->n_objects; k++) {
        const sp_scene_object *ob = &res->objects[k];
        sp_proto_scene_object *o = &r->objects[k];
        o->ok = ob->code == 0;
        snprintf(o->error, sizeof o->error, "%s", ob->message);
        o->n_points = ob->n_points;
        o->n_support = ob->n_support;
        o->yaw = ob->yaw;
        if (!o->ok)
            continue;
        snprintf(o->template_name, sizeof o->template_name, "%s", ob->result.template_name);
        snprintf(o->family, sizeof o->family, "%s", ob->result.family);
        snprintf(o->retrieved_shape, sizeof o->retrieved_shape, "%s", ob->result.shape_id);
        o->energy = (float)ob->result.terms.total;
        o->score = (float)ob->result.score;
        for (int i = 0; i < 16; i++)
            o->to_scene[i] = ob->result.to_caller[i];
        o->n_labels = ob->result.n_labels < SP_PROTO_MAX_OBJECT_LABELS ? ob->result.n_labels
                                                                       : SP_PROTO_MAX_OBJECT_LABELS;
        for (int i = 0; i < o->n_labels; i++)
            snprintf(o->labels[i], sizeof o->labels[i], "%s", ob->result.label_names[i]);
        o->first_face = face;
        o->n_faces = ob->result.mesh.n_faces;
        face += o->n_faces;
    }
    r->n_mesh_labels = res->mesh.n_labels < SP_PROTO_MAX_LABELS ? res->mesh.n_labels
                                                                : SP_PROTO_MAX_LABELS;
    for (int i = 0; i < r->n_mesh_labels; i++)
        snprintf(r->mesh_labels[i], sizeof r->mesh_labels[i], "%s", res->mesh.label_names[i]);
    r->point_objects = res->point_object;
    r->point_labels = res->point_label;
    r->has_mesh = req->scene.mesh;
    if (r->has_mesh) {
        r->n_vertices = res->mesh.n_vertices;
        r->n_faces = res->mesh.n_faces;
        r->vertices = res->mesh.v;
        r->faces = res->mesh.f;
        r->face_objects = res->face_object;
        r->face_labels = res->mesh.face_label;
    }
    r->n_inferred = res->n_inferred;
    r->inferred = res->inferred_xyz;
    r->inferred_objects = res->inferred_object;
    snprintf(r->models.version, sizeof r->models.version, "%s", in->models->version);
    r->models.generation = in->models->generation;
    r->queue_ms = in->queue_ms;
    r->total_ms = in->queue_ms + (now_ms() - t0);
    sp_proto_error perr;
    /* the reply borrows the result's arrays: encoded before the result is cleared */
    if (sp_proto_encode_scene_reply(req->job, r, &out->reply, &perr)) {
        fail(out, SP_PROTO_INTERNAL, perr.msg);
        goto done;
    }
    out->code = SP_PROTO_OK;
done:
    if (r)
        free(r->objects);
    free(r);
    sp_scene_result_clear(res);
    free(res);
    free(boxes);
}

sp_job_fn sp_job_function(int type)
{
    switch (type) {
    case SP_PROTO_T_FIT: return run_fit;
    case SP_PROTO_T_PARSE: return run_parse;
    case SP_PROTO_T_SCENE: return run_scene;
    default: return NULL;
    }
}
