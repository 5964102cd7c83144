/* reply.c - replies: encode (PROTOCOL.md section 4): error, ping, status, cancel, fit and
 * parse (the scene reply's encoder is scenereply.c's). Each encoder checks the counts it
 * is given against the protocol's limits and builds the header and its binary frames;
 * replydecode.c is the other half. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "proto.h"
#include "protojson.h"

#define BIG 1e30 /* range of reply numbers: anything finite a float holds */

#define ADD(obj, name, item) (bad |= pj_add((obj), (name), (item)))
#define NUM(x) pj_num((double)(x))

int sp_proto_encode_error(const char *job, int request_type, int code, const char *message,
                          int retry_after_ms, sp_proto_msg *out, sp_proto_error *err)
{
    cJSON *root = pj_reply_header(SP_PROTO_T_ERROR, job, 0);
    int bad = !root;
    ADD(root, "code", cJSON_CreateString(sp_proto_code_name(code)));
    ADD(root, "message", cJSON_CreateString(message ? message : ""));
    if (request_type >= SP_PROTO_T_PING && request_type <= SP_PROTO_T_SCENE)
        ADD(root, "request", cJSON_CreateString(sp_proto_type_name(request_type)));
    if (code == SP_PROTO_BUSY && retry_after_ms >= 0)
        ADD(root, "retry_after_ms", NUM(retry_after_ms));
    if (code == SP_PROTO_BAD_VERSION) {
        int v = SP_PROTO_VERSION;
        ADD(root, "supported", cJSON_CreateIntArray(&v, 1));
    }
    if (bad) {
        cJSON_Delete(root);
        root = NULL;
    }
    return pj_finish(root, out, err);
}

int sp_proto_encode_ping_reply(const char *job, const sp_proto_ping_reply *r, sp_proto_msg *out,
                               sp_proto_error *err)
{
    cJSON *root = pj_reply_header(SP_PROTO_T_PING, job, 1);
    int bad = !root;
    ADD(root, "server", cJSON_CreateString(r->server));
    ADD(root, "version", cJSON_CreateString(r->version));
    ADD(root, "protocol", NUM(r->protocol));
    if (bad) {
        cJSON_Delete(root);
        root = NULL;
    }
    return pj_finish(root, out, err);
}

int sp_proto_encode_status_reply(const char *job, const sp_proto_status_reply *r,
                                 sp_proto_msg *out, sp_proto_error *err)
{
    cJSON *root = pj_reply_header(SP_PROTO_T_STATUS, job, 1);
    int bad = !root;
    ADD(root, "server", cJSON_CreateString(r->server));
    ADD(root, "version", cJSON_CreateString(r->version));
    ADD(root, "protocol", NUM(r->protocol));
    ADD(root, "pid", NUM(r->pid));
    ADD(root, "uptime_s", NUM(r->uptime_s));
    ADD(root, "draining", cJSON_CreateBool(r->draining));
    ADD(root, "workers", NUM(r->workers));
    ADD(root, "omp_threads", NUM(r->omp_threads));
    cJSON *q = cJSON_CreateObject();
    ADD(q, "capacity", NUM(r->queue_capacity));
    ADD(q, "queued", NUM(r->queued));
    ADD(q, "running", NUM(r->running));
    ADD(root, "queue", q);
    cJSON *j = cJSON_CreateObject();
    ADD(j, "received", NUM(r->received));
    ADD(j, "accepted", NUM(r->accepted));
    ADD(j, "done", NUM(r->done));
    ADD(j, "failed", NUM(r->failed));
    ADD(j, "rejected", NUM(r->rejected));
    ADD(j, "busy", NUM(r->busy));
    ADD(j, "cached", NUM(r->cached));
    ADD(j, "canceled", NUM(r->canceled));
    ADD(j, "timed_out", NUM(r->timed_out));
    ADD(j, "replies_dropped", NUM(r->replies_dropped));
    ADD(j, "pending_reply_bytes", NUM(r->pending_reply_bytes));
    ADD(root, "jobs", j);
    cJSON *l = cJSON_CreateObject();
    ADD(l, "count", NUM(r->latency_count));
    ADD(l, "p50", NUM(r->p50_ms));
    ADD(l, "p90", NUM(r->p90_ms));
    ADD(l, "p99", NUM(r->p99_ms));
    ADD(l, "max", NUM(r->max_ms));
    ADD(root, "latency_ms", l);
    cJSON *m = cJSON_CreateObject();
    ADD(m, "dir", cJSON_CreateString(r->models_dir));
    ADD(m, "version", cJSON_CreateString(r->models_version));
    ADD(m, "generation", NUM(r->models_generation));
    ADD(m, "files", NUM(r->models_files));
    ADD(m, "templates", NUM(r->models_templates));
    ADD(m, "families", NUM(r->models_families));
    ADD(m, "loaded_at", NUM(r->models_loaded_at));
    if (r->has_last_reload) {
        cJSON *lr = cJSON_CreateObject();
        ADD(lr, "ok", cJSON_CreateBool(r->last_reload.ok));
        ADD(lr, "at", NUM(r->last_reload.at));
        ADD(lr, "error", r->last_reload.ok ? cJSON_CreateNull()
                                           : cJSON_CreateString(r->last_reload.error));
        ADD(m, "last_reload", lr);
    } else {
        ADD(m, "last_reload", cJSON_CreateNull());
    }
    ADD(root, "models", m);
    cJSON *lim = cJSON_CreateObject();
    ADD(lim, "max_points", NUM(r->max_points));
    ADD(lim, "max_message_bytes", NUM(r->max_message_bytes));
    ADD(lim, "max_jobs_per_peer", NUM(r->max_jobs_per_peer));
    ADD(lim, "reply_cache_s", NUM(r->reply_cache_s));
    ADD(lim, "job_deadline_s", NUM(r->job_deadline_s));
    ADD(lim, "max_deadline_s", NUM(r->max_deadline_s));
    ADD(lim, "max_job_memory", NUM(r->max_job_memory));
    ADD(root, "limits", lim);
    cJSON *c = cJSON_CreateObject();
    ADD(c, "entries", NUM(r->cache_entries));
    ADD(c, "bytes", NUM(r->cache_bytes));
    ADD(root, "cache", c);
    cJSON *caps = cJSON_CreateArray();
    bad |= !caps;
    for (int i = 0; caps && i < r->n_capabilities && i < 8; i++) {
        cJSON *s = cJSON_CreateString(sp_proto_type_name(r->capabilities[i]));
        if (!s || !cJSON_AddItemToArray(caps, s)) {
            cJSON_Delete(s);
            bad = 1;
        }
    }
    ADD(root, "capabilities", caps);
    if (bad) {
        cJSON_Delete(root);
        root = NULL;
    }
    return pj_finish(root, out, err);
}

int sp_proto_encode_cancel_reply(const char *job, const sp_proto_cancel_reply *r,
                                 sp_proto_msg *out, sp_proto_error *err)
{
    static const char *const states[] = {"not_found", "queued", "running"};
    cJSON *root = pj_reply_header(SP_PROTO_T_CANCEL, job, 1);
    int bad = !root;
    int s = r->state >= 0 && r->state <= 2 ? r->state : 0;
    ADD(root, "state", cJSON_CreateString(states[s]));
    if (bad) {
        cJSON_Delete(root);
        root = NULL;
    }
    return pj_finish(root, out, err);
}

static cJSON *encode_boxes(const sp_proto_box *b, int n)
{
    cJSON *a = cJSON_CreateArray();
    for (int i = 0; a && i < n; i++) {
        cJSON *o = cJSON_CreateObject();
        int bad = !o;
        ADD(o, "node", cJSON_CreateString(b[i].node));
        ADD(o, "label", cJSON_CreateString(b[i].label));
        ADD(o, "centre", pj_floats(b[i].centre, 3));
        ADD(o, "size", pj_floats(b[i].size, 3));
        if (bad || !cJSON_AddItemToArray(a, o)) {
            cJSON_Delete(o);
            cJSON_Delete(a);
            return NULL;
        }
    }
    return a;
}

static cJSON *encode_energy(const sp_proto_energy *e)
{
    cJSON *o = cJSON_CreateObject();
    int bad = !o;
    ADD(o, "proj", pj_float(e->proj));
    ADD(o, "bbox", pj_float(e->bbox));
    ADD(o, "min", pj_float(e->min));
    ADD(o, "disent", pj_float(e->disent));
    ADD(o, "total", pj_float(e->total));
    if (bad) {
        cJSON_Delete(o);
        return NULL;
    }
    return o;
}

static cJSON *encode_models(const sp_proto_models_ref *m)
{
    cJSON *o = cJSON_CreateObject();
    int bad = !o;
    ADD(o, "version", cJSON_CreateString(m->version));
    ADD(o, "generation", NUM(m->generation));
    if (bad) {
        cJSON_Delete(o);
        return NULL;
    }
    return o;
}

/* Checks counts that the JSON arrays cannot hold; the fixed arrays set the limits. */
static int check_counts(int n_boxes, int n_params, int n_labels, sp_proto_error *err)
{
    if (n_boxes < 0 || n_boxes > SP_PROTO_MAX_BOXES || n_params < 0 ||
        n_params > SP_PROTO_MAX_PARAMS || n_labels < 0 || n_labels > SP_PROTO_MAX_LABELS)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "reply: %d boxes, %d params, %d labels "
                             "(limits %d, %d, %d)", n_boxes, n_params, n_labels,
                             SP_PROTO_MAX_BOXES, SP_PROTO_MAX_PARAMS, SP_PROTO_MAX_LABELS);
    return 0;
}

int sp_proto_encode_fit_reply(const char *job, const sp_proto_fit_reply *r, sp_proto_msg *out,
                              sp_proto_error *err)
{
    sp_proto_msg_clear(out);
    int rc = check_counts(r->n_boxes, r->n_params, r->n_labels, err);
    if (rc)
        return rc;
    if (r->n_families < 0 || r->n_families > SP_PROTO_MAX_FAMILIES)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "reply: %d families", r->n_families);
    if (r->n_points && (!r->point_labels || !r->point_boxes))
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "reply: no label arrays");
    cJSON *root = pj_reply_header(SP_PROTO_T_FIT, job, 1);
    int bad = !root;
    ADD(root, "points", NUM(r->n_points));
    cJSON *t = cJSON_CreateObject();
    ADD(t, "name", cJSON_CreateString(r->template_name));
    ADD(t, "families", pj_strings(r->families[0], sizeof r->families[0], r->n_families));
    ADD(t, "param_names", pj_strings(r->param_names[0], sizeof r->param_names[0], r->n_params));
    ADD(t, "params", pj_doubles(r->params, r->n_params));
    ADD(t, "boxes", encode_boxes(r->boxes, r->n_boxes));
    ADD(root, "template", t);
    ADD(root, "energy", encode_energy(&r->energy));
    ADD(root, "support", pj_float(r->support));
    ADD(root, "score", NUM(r->score));
    ADD(root, "evaluations", NUM(r->evaluations));
    ADD(root, "best_start", NUM(r->best_start));
    cJSON *f = cJSON_CreateObject();
    ADD(f, "centre", pj_floats(r->frame_centre, 3));
    ADD(f, "scale", pj_float(r->frame_scale));
    ADD(root, "frame", f);
    ADD(root, "labels", pj_strings(r->labels[0], sizeof r->labels[0], r->n_labels));
    ADD(root, "models", encode_models(&r->models));
    cJSON *tm = cJSON_CreateObject();
    ADD(tm, "queue", NUM(r->queue_ms));
    ADD(tm, "fit", NUM(r->fit_ms));
    ADD(tm, "label", NUM(r->label_ms));
    ADD(tm, "total", NUM(r->total_ms));
    ADD(root, "timings_ms", tm);
    pj_frame_desc d[2] = {{"point_labels", "int32", r->n_points},
                          {"point_boxes", "int32", r->n_points}};
    ADD(root, "frames", pj_frame_list(d, 2));
    if (bad) {
        cJSON_Delete(root);
        root = NULL;
    }
    if ((rc = pj_finish(root, out, err)))
        return rc;
    if (pj_add_le32_frame(out, r->point_labels, r->n_points) ||
        pj_add_le32_frame(out, r->point_boxes, r->n_points)) {
        sp_proto_msg_clear(out);
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory for the label frames");
    }
    return 0;
}

int sp_proto_encode_parse_reply(const char *job, const sp_proto_parse_reply *r,
                                sp_proto_msg *out, sp_proto_error *err)
{
    sp_proto_msg_clear(out);
    int rc = check_counts(r->n_boxes, r->n_params, r->n_labels, err);
    if (rc)
        return rc;
    if (r->n_clusters < 0 || r->n_clusters > SP_PROTO_MAX_TOP_K)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "reply: %d clusters, limit %d",
                             r->n_clusters, SP_PROTO_MAX_TOP_K);
    if (r->has_mesh && ((r->n_vertices && !r->vertices) || (r->n_faces && (!r->faces ||
                                                                          !r->face_labels))))
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "reply: mesh arrays missing");
    cJSON *root = pj_reply_header(SP_PROTO_T_PARSE, job, 1);
    int bad = !root;
    ADD(root, "points", NUM(r->n_points));
    cJSON *t = cJSON_CreateObject();
    ADD(t, "name", cJSON_CreateString(r->template_name));
    ADD(t, "family", cJSON_CreateString(r->family));
    ADD(t, "param_names", pj_strings(r->param_names[0], sizeof r->param_names[0], r->n_params));
    ADD(t, "params", pj_doubles(r->params, r->n_params));
    ADD(t, "boxes", encode_boxes(r->boxes, r->n_boxes));
    ADD(t, "to_caller", pj_doubles(r->to_caller, 16));
    ADD(root, "template", t);
    ADD(root, "energy", encode_energy(&r->energy));
    cJSON *cl = cJSON_CreateArray();
    bad |= !cl;
    for (int i = 0; cl && i < r->n_clusters; i++) {
        const sp_proto_cluster *c = &r->clusters[i];
        cJSON *o = cJSON_CreateObject();
        int b2 = !o;
        b2 |= pj_add(o, "rank", NUM(c->rank));
        b2 |= pj_add(o, "id", NUM(c->id));
        b2 |= pj_add(o, "template", cJSON_CreateString(c->template_name));
        b2 |= pj_add(o, "probability", pj_float(c->probability));
        b2 |= pj_add(o, "energy", c->has_energy ? pj_float(c->energy) : cJSON_CreateNull());
        if (b2 || !cJSON_AddItemToArray(cl, o)) {
            cJSON_Delete(o);
            bad = 1;
        }
    }
    ADD(root, "clusters", cl);
    if (r->has_retrieved) {
        cJSON *rt = cJSON_CreateObject();
        ADD(rt, "shape", cJSON_CreateString(r->retrieved_shape));
        ADD(rt, "family", cJSON_CreateString(r->retrieved_family));
        ADD(rt, "distance", r->has_distance ? pj_float(r->retrieved_distance) : cJSON_CreateNull());
        ADD(root, "retrieved", rt);
    } else {
        ADD(root, "retrieved", cJSON_CreateNull());
    }
    if (r->has_mesh) {
        cJSON *m = cJSON_CreateObject();
        ADD(m, "vertices", NUM(r->n_vertices));
        ADD(m, "faces", NUM(r->n_faces));
        ADD(root, "mesh", m);
    }
    ADD(root, "labels", pj_strings(r->labels[0], sizeof r->labels[0], r->n_labels));
    if (r->has_frame) {
        cJSON *fr = cJSON_CreateObject();
        ADD(fr, "estimated", cJSON_CreateBool(r->frame.estimated));
        ADD(fr, "up", pj_floats(r->frame.up, 3));
        ADD(fr, "up_source", cJSON_CreateString(r->frame.up_source));
        ADD(fr, "yaw", pj_float(r->frame.yaw));
        ADD(fr, "units", cJSON_CreateString(r->frame.units));
        ADD(fr, "units_source", cJSON_CreateString(r->frame.units_source));
        ADD(fr, "scale", NUM(r->frame.scale));
        ADD(fr, "up_margin", isfinite(r->frame.up_margin) ? pj_float(r->frame.up_margin) : cJSON_CreateNull());
        ADD(fr, "yaw_margin", isfinite(r->frame.yaw_margin) ? pj_float(r->frame.yaw_margin) : cJSON_CreateNull());
        ADD(fr, "scale_margin", isfinite(r->frame.scale_margin) ? pj_float(r->frame.scale_margin) : cJSON_CreateNull());
        ADD(root, "frame", fr);
    }
    if (r->has_confidence) {
        ADD(root, "confidence", isfinite(r->confidence) ? NUM(r->confidence) : cJSON_CreateNull());
        ADD(root, "match", cJSON_CreateString(r->match_none ? "none" : "best"));
        cJSON *al = cJSON_CreateArray();
        bad |= !al;
        for (int i = 0; al && i < r->n_alternatives && i < 2; i++) {
            cJSON *o = cJSON_CreateObject();
            int b2 = !o;
            b2 |= pj_add(o, "family", cJSON_CreateString(r->alternatives[i].family));
            b2 |= pj_add(o, "template", cJSON_CreateString(r->alternatives[i].template_name));
            b2 |= pj_add(o, "score", r->alternatives[i].has_score ? NUM(r->alternatives[i].score)
                                                                  : cJSON_CreateNull());
            b2 |= pj_add(o, "probability", pj_float(r->alternatives[i].probability));
            if (b2 || !cJSON_AddItemToArray(al, o)) {
                cJSON_Delete(o);
                bad = 1;
            }
        }
        ADD(root, "alternatives", al);
    }
    ADD(root, "models", encode_models(&r->models));
    cJSON *tm = cJSON_CreateObject();
    ADD(tm, "queue", NUM(r->queue_ms));
    ADD(tm, "classify", NUM(r->classify_ms));
    ADD(tm, "fit", NUM(r->fit_ms));
    ADD(tm, "retrieve", NUM(r->retrieve_ms));
    ADD(tm, "deform", NUM(r->deform_ms));
    ADD(tm, "label", NUM(r->label_ms));
    ADD(tm, "total", NUM(r->total_ms));
    ADD(root, "timings_ms", tm);
    pj_frame_desc d[5];
    int nd = 0;
    if (r->point_labels)
        d[nd++] = (pj_frame_desc){"point_labels", "int32", r->n_points};
    if (r->point_parts)
        d[nd++] = (pj_frame_desc){"point_parts", "int32", r->n_points};
    if (r->has_mesh) {
        d[nd++] = (pj_frame_desc){"mesh_vertices", "float32", 3 * r->n_vertices};
        d[nd++] = (pj_frame_desc){"mesh_faces", "uint32", 3 * r->n_faces};
        d[nd++] = (pj_frame_desc){"mesh_face_labels", "int32", r->n_faces};
    }
    ADD(root, "frames", pj_frame_list(d, nd));
    if (bad) {
        cJSON_Delete(root);
        root = NULL;
    }
    if (r->has_mesh && (rc = pj_frame_finite(r->vertices, 3 * r->n_vertices, "mesh_vertices",
                                             err))) {
        cJSON_Delete(root);
        return rc;
    }
    if ((rc = pj_finish(root, out, err)))
        return rc;
    int fail = 0;
    if (r->point_labels)
        fail |= pj_add_le32_frame(out, r->point_labels, r->n_points);
    if (r->point_parts)
        fail |= pj_add_le32_frame(out, r->point_parts, r->n_points);
    if (r->has_mesh) {
        fail |= pj_add_le32_frame(out, r->vertices, 3 * r->n_vertices);
        fail |= pj_add_le32_frame(out, r->faces, 3 * r->n_faces);
        fail |= pj_add_le32_frame(out, r->face_labels, r->n_faces);
    }
    if (fail) {
        sp_proto_msg_clear(out);
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory for the reply frames");
    }
    return 0;
}

/* ================================================================== decoding */
