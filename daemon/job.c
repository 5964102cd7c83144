#include "job.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "field.h"
#include "fitscan.h"
#include "pipeline.h"
#include "requestmap.h"
#include "resultreply.h"
#include "scene.h"

static double now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return 1e3 * (double)ts.tv_sec + 1e-6 * (double)ts.tv_nsec;
}

void sp_job_cancel(sp_job *j)
{
    atomic_store_explicit(&j->cancel, 1, memory_order_relaxed);
}

/* Per point n of the request and per point m kept for fitting (see sp_job_memory_estimate):
 * fit holds xyz (12 n), the cloud preparation's index and scratch (12 n), labels, boxes
 * and nearest (12 n), the reply's frames and their encoding (16 n); the kept cloud with
 * its coarse copy (16 m) and up to SP_FIT_MAX_STARTS float scratch rows (256 m). parse
 * holds the request's frame while it is decoded, xyz and the recovery's copy (36 n), the
 * preparation (8 n), labels three times (12 n), the same fitting per candidate, the field
 * and its workspace, the classifier's allowance and a mesh allowance. */
#define EST_FIT_PER_POINT 52u
#define EST_PARSE_PER_POINT 56u
#define EST_PER_KEPT_POINT (16u + 4u * SP_FIT_MAX_STARTS)
#define EST_FIXED ((size_t)256 << 10)        /* headers, template, result structs */
#define EST_PARSE_MESH ((size_t)16 << 20)    /* a deformed collection mesh and its frames */

/* scene: the frame's own arrays per frame point (see sp_job_memory_estimate): xyz and the
 * per-box copies with their indices (36 n), point objects, labels and the labelling's
 * distances (12 n), the reply's two int32 frames and their encoding (16 n); per object
 * parsed at once (one per OpenMP thread) a parse without its per-point part; per object
 * kept until the merge its labels and, with the mesh, its deformed mesh and its share of
 * the merged copy. */
#define EST_SCENE_PER_POINT 64u
#define EST_SCENE_MESH ((size_t)4 << 20)     /* an object's mesh and its merged copy */
/* Measured, not derived (tests/test_daemon_tenancy.c prints both): what one parse holds
 * besides its points, its kept cloud and its field - the classifier's activations, the
 * fitter's per-thread scratch and the allocator's rounding of them - about 3 MiB for a
 * parse and 7 MiB per object of a scene parsed beside others (each OpenMP thread's own
 * arena). */
#define EST_PARSE_CLASSIFY ((size_t)4 << 20)
/* A parse without a pose searches its frame first (core/recovery/framesearch.h): four dozen
 * fields (four turns of up to 12 ups, 12 MiB) and the classifier's activations for them a
 * batch at a time; measured as above (34 MiB peak for a 200,000-point parse with two dozen
 * fields, 18 MiB of it the search's; 40.1 MiB with four dozen, against an estimate of 40.0
 * MiB at 24 MiB here). */
#define EST_FRAME_SEARCH ((size_t)32 << 20)
#define EST_SCENE_OBJECT ((size_t)8 << 20)

size_t sp_job_memory_estimate(const sp_proto_request *req, int threads)
{
    size_t n = req->n_points;
    if (req->type == SP_PROTO_T_SCENE) {
        size_t m = req->scene.max_points ? (size_t)req->scene.max_points : 2000;
        if (m > n)
            m = n;
        size_t boxes = (size_t)req->n_boxes;
        size_t at_once = threads < 1 ? 1 : (size_t)threads;
        if (at_once > boxes)
            at_once = boxes;
        size_t hyp = req->scene.yaw_unknown ? (size_t)req->scene.yaw_hypotheses : 1;
        sp_field_options fo;
        sp_field_options_default(&fo);
        size_t object = EST_SCENE_OBJECT + EST_PER_KEPT_POINT * m +
                        sp_field_size(&fo) * sizeof(float) + sp_field_work_size(&fo);
        int mesh = req->scene.mesh || req->scene.complete;
        return EST_FIXED + (EST_SCENE_PER_POINT + EST_PARSE_PER_POINT) * n + at_once * object +
               boxes * hyp * EST_FIXED + (mesh ? boxes * EST_SCENE_MESH : 0);
    }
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
    int searches = req->pose.kind == SP_PROTO_POSE_NONE && strcmp(req->parse.frame, "canonical");
    return EST_FIXED + EST_PARSE_CLASSIFY + EST_PARSE_PER_POINT * n + EST_PER_KEPT_POINT * m +
           sp_field_size(&fo) * sizeof(float) + sp_field_work_size(&fo) +
           (req->parse.mesh ? EST_PARSE_MESH : 0) + (searches ? EST_FRAME_SEARCH : 0);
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

/* fit: one named template by CMA-ES, every input point labelled by its nearest box
 * (core/fitting/fitscan.h), its result as the reply. */
static void run_fit(const sp_job_input *in, sp_job_output *out)
{
    const sp_proto_request *req = in->req;
    const sp_template *t = in->tmpl;
    sp_fit_options opt;
    sp_request_fit_options(req, &opt);
    opt.cancel = in->cancel;

    sp_error err = {0};
    sp_fit_scan_result *res = malloc(sizeof *res);
    sp_proto_fit_reply *r = calloc(1, sizeof *r);
    if (!res || !r) {
        fail(out, SP_PROTO_INTERNAL, "no memory for the fit of a job");
        goto done;
    }
    int rc = sp_fit_scan(t, req->xyz, req->n_points, &opt, res, &err);
    if (rc) {
        fail(out, code_of(rc, res->points_refused), err.msg);
        goto done;
    }
    const sp_fit_result *fit = &res->fit;
    r->n_points = req->n_points;
    snprintf(r->template_name, sizeof r->template_name, "%s", t->name);
    r->n_families = t->n_families < SP_PROTO_MAX_FAMILIES ? t->n_families : SP_PROTO_MAX_FAMILIES;
    for (int i = 0; i < r->n_families; i++)
        snprintf(r->families[i], sizeof r->families[i], "%s", t->families[i]);
    r->n_labels = res->n_labels;
    for (int i = 0; i < res->n_labels; i++)
        snprintf(r->labels[i], sizeof r->labels[i], "%s", res->labels[i]);
    r->n_params = fit->n_params;
    for (int i = 0; i < fit->n_params; i++) {
        snprintf(r->param_names[i], sizeof r->param_names[i], "%s", t->params[i].name);
        r->params[i] = fit->params[i];
    }
    r->n_boxes = t->n_nodes;
    for (int i = 0; i < t->n_nodes; i++) {
        snprintf(r->boxes[i].node, sizeof r->boxes[i].node, "%s", t->nodes[i].name);
        snprintf(r->boxes[i].label, sizeof r->boxes[i].label, "%s", t->nodes[i].label);
        memcpy(r->boxes[i].centre, fit->boxes[i].c, sizeof r->boxes[i].centre);
        memcpy(r->boxes[i].size, fit->boxes[i].s, sizeof r->boxes[i].size);
    }
    r->energy = (sp_proto_energy){fit->terms.proj, fit->terms.bbox, fit->terms.min,
                                  fit->terms.disent, fit->terms.total};
    r->support = fit->support;
    r->score = fit->score;
    r->evaluations = fit->evaluations;
    r->best_start = fit->best_start;
    memcpy(r->frame_centre, fit->frame.centre, sizeof r->frame_centre);
    r->frame_scale = fit->frame.scale;
    snprintf(r->models.version, sizeof r->models.version, "%s", in->models->version);
    r->models.generation = in->models->generation;
    r->queue_ms = in->queue_ms;
    r->fit_ms = 1e3 * res->fit_s;
    r->label_ms = 1e3 * res->label_s;
    r->total_ms = in->queue_ms + r->fit_ms + r->label_ms;
    r->point_labels = res->point_labels;   /* borrowed until the reply is encoded */
    r->point_boxes = res->point_boxes;
    sp_proto_error perr;
    if (sp_proto_encode_fit_reply(req->job, r, &out->reply, &perr)) {
        fail(out, SP_PROTO_INTERNAL, perr.msg);
        goto done;
    }
    out->code = SP_PROTO_OK;
done:
    if (res)
        sp_fit_scan_result_clear(res);
    free(res);
    free(r);
}

/* parse: the recovery call (core/recovery/pipeline.h) on the worker, its result as the reply. */
static void run_parse(const sp_job_input *in, sp_job_output *out)
{
    const sp_proto_request *req = in->req;
    const sp_models *models = in->models->recovery;
    sp_scan_input scan;
    sp_parse_options po;
    sp_request_parse_input(req, &scan, &po);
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
        fail(out, code_of(rc, 1), err.msg);
        goto done;
    }
    const sp_template *t = sp_catalogue_template(sp_models_catalogue(models), res->template_name);
    sp_reply_origin from = {in->models->version, in->models->generation, in->queue_ms};
    if (sp_parse_reply_fill(res, t, req->n_points, req->parse.labels, req->parse.parts,
                            po.want_mesh, &from, r, &err)) {
        fail(out, SP_PROTO_INTERNAL, err.msg);
        goto done;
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
    if (r)
        sp_parse_reply_free(r);
    free(r);
}

/* scene: every box of a frame (core/recovery/scene.h), objects on this worker's OpenMP threads. */
static void run_scene(const sp_job_input *in, sp_job_output *out)
{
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
    sp_scene_input si;
    sp_scene_options so;
    sp_request_scene_input(req, boxes, &si, &so);
    so.parse.cancel = in->cancel;
    sp_error err = {0};
    double t0 = now_ms();
    int rc = sp_scene_parse(models, &si, &so, res, &err);
    if (rc) {
        fail(out, code_of(rc, rc == SP_EINVAL), err.msg);
        goto done;
    }
    sp_reply_origin from = {in->models->version, in->models->generation, in->queue_ms};
    if (sp_scene_reply_fill(res, req->n_points, req->scene.mesh, &from,
                            in->queue_ms + (now_ms() - t0), r, &err)) {
        fail(out, SP_PROTO_INTERNAL, err.msg);
        goto done;
    }
    sp_proto_error perr;
    /* the reply borrows the result's arrays: encoded before the result is cleared */
    if (sp_proto_encode_scene_reply(req->job, r, &out->reply, &perr)) {
        fail(out, SP_PROTO_INTERNAL, perr.msg);
        goto done;
    }
    out->code = SP_PROTO_OK;
done:
    if (r)
        sp_scene_reply_free(r);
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
