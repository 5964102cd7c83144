/* replydecode.c - replies: decode leniently (unknown fields skipped, known ones checked)
 * (PROTOCOL.md section 4), and the decoded reply's init and clear. reply.c is the other
 * half (the encoders); the scene reply's decoder is scenereply.c's, called from here. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "proto.h"
#include "protojson.h"
#include "scenereply.h"

#define BIG 1e30 /* range of reply numbers: anything finite a float holds */

void sp_proto_reply_init(sp_proto_reply *r)
{
    memset(r, 0, sizeof *r);
    r->retry_after_ms = -1;
}

void sp_proto_reply_clear(sp_proto_reply *r)
{
    free(r->fit.point_labels);
    free(r->fit.point_boxes);
    free(r->parse.point_labels);
    free(r->parse.point_parts);
    free(r->parse.vertices);
    free(r->parse.faces);
    free(r->parse.face_labels);
    sp_proto_scene_reply_clear(&r->scene);
    sp_proto_reply_init(r);
}

static int get_d(const cJSON *o, const char *where, const char *name, double lo, double hi,
                 double *out, sp_proto_error *err)
{
    return pj_number(o, where, name, 1, lo, hi, out, NULL, err);
}

static int get_vec3f(const cJSON *o, const char *where, const char *name, float out[3],
                     sp_proto_error *err)
{
    double d[3];
    int rc = pj_numbers(o, where, name, 1, 3, -BIG, BIG, d, NULL, err);
    for (int i = 0; !rc && i < 3; i++)
        out[i] = (float)d[i];
    return rc;
}

static int get_obj(const cJSON *o, const char *where, const char *name, const cJSON **out,
                   sp_proto_error *err)
{
    return pj_object(o, where, name, 1, out, err);
}

static int decode_energy(const cJSON *root, sp_proto_energy *e, sp_proto_error *err)
{
    const cJSON *o;
    int rc;
    if ((rc = get_obj(root, "", "energy", &o, err)) || (rc = pj_get_float(o, "energy", "proj", &e->proj, err)) ||
        (rc = pj_get_float(o, "energy", "bbox", &e->bbox, err)) ||
        (rc = pj_get_float(o, "energy", "min", &e->min, err)) ||
        (rc = pj_get_float(o, "energy", "disent", &e->disent, err)) ||
        (rc = pj_get_float(o, "energy", "total", &e->total, err)))
        return rc;
    return 0;
}

static int decode_models(const cJSON *root, sp_proto_models_ref *m, sp_proto_error *err)
{
    const cJSON *o;
    int rc;
    if ((rc = get_obj(root, "", "models", &o, err)) ||
        (rc = pj_string(o, "models", "version", 1, m->version, sizeof m->version, NULL, NULL, err)))
        return rc;
    PJ_GET_INT(o, "models", "generation", 0, SP_PROTO_MAX_SEED, m->generation);
    return 0;
}

static int decode_boxes(const cJSON *t, sp_proto_box *boxes, int *n, sp_proto_error *err)
{
    const cJSON *a;
    int rc = pj_array(t, "template", "boxes", 1, SP_PROTO_MAX_BOXES, &a, n, err);
    if (rc)
        return rc;
    int i = 0;
    for (const cJSON *c = a->child; c; c = c->next, i++) {
        char where[32];
        snprintf(where, sizeof where, "template.boxes[%d]", i);
        if (!cJSON_IsObject(c))
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: expected an object", where);
        sp_proto_box *b = &boxes[i];
        if ((rc = pj_string(c, where, "node", 1, b->node, sizeof b->node, NULL, NULL, err)) ||
            (rc = pj_string(c, where, "label", 1, b->label, sizeof b->label, NULL, NULL, err)) ||
            (rc = get_vec3f(c, where, "centre", b->centre, err)) ||
            (rc = get_vec3f(c, where, "size", b->size, err)))
            return rc;
    }
    return 0;
}

static int decode_params(const cJSON *t, char names[][SP_PROTO_NAME_MAX + 16], double *params,
                         int *n, sp_proto_error *err)
{
    int rc = pj_get_strings(t, "template", "param_names", SP_PROTO_MAX_PARAMS, names[0],
                         SP_PROTO_NAME_MAX + 16, n, err);
    if (rc)
        return rc;
    return pj_numbers(t, "template", "params", 1, (size_t)*n, -BIG, BIG, params, NULL, err);
}

static int decode_timing(const cJSON *tm, const char *name, double *out, sp_proto_error *err)
{
    return get_d(tm, "timings_ms", name, 0, BIG, out, err);
}

static int decode_fit_reply(const cJSON *root, const sp_proto_frame *frames, int n,
                            sp_proto_fit_reply *r, sp_proto_error *err)
{
    int rc;
    PJ_GET_INT(root, "", "points", 0, SP_PROTO_MAX_SEED, r->n_points);
    const cJSON *t, *f, *tm;
    if ((rc = get_obj(root, "", "template", &t, err)) ||
        (rc = pj_string(t, "template", "name", 1, r->template_name, sizeof r->template_name, NULL,
                        NULL, err)) ||
        (rc = pj_get_strings(t, "template", "families", SP_PROTO_MAX_FAMILIES, r->families[0],
                          sizeof r->families[0], &r->n_families, err)) ||
        (rc = decode_params(t, r->param_names, r->params, &r->n_params, err)) ||
        (rc = decode_boxes(t, r->boxes, &r->n_boxes, err)) ||
        (rc = decode_energy(root, &r->energy, err)) ||
        (rc = pj_get_float(root, "", "support", &r->support, err)) ||
        (rc = get_d(root, "", "score", -BIG, BIG, &r->score, err)))
        return rc;
    PJ_GET_INT(root, "", "evaluations", 0, SP_PROTO_MAX_SEED, r->evaluations);
    PJ_GET_INT(root, "", "best_start", 0, SP_PROTO_MAX_FIT_STARTS, r->best_start);
    if ((rc = get_obj(root, "", "frame", &f, err)) ||
        (rc = get_vec3f(f, "frame", "centre", r->frame_centre, err)) ||
        (rc = pj_get_float(f, "frame", "scale", &r->frame_scale, err)) ||
        (rc = pj_get_strings(root, "", "labels", SP_PROTO_MAX_LABELS, r->labels[0],
                          sizeof r->labels[0], &r->n_labels, err)) ||
        (rc = decode_models(root, &r->models, err)) ||
        (rc = get_obj(root, "", "timings_ms", &tm, err)) ||
        (rc = decode_timing(tm, "queue", &r->queue_ms, err)) ||
        (rc = decode_timing(tm, "fit", &r->fit_ms, err)) ||
        (rc = decode_timing(tm, "label", &r->label_ms, err)) ||
        (rc = decode_timing(tm, "total", &r->total_ms, err)))
        return rc;
    pj_frame_desc d[2] = {{"point_labels", "int32", r->n_points},
                          {"point_boxes", "int32", r->n_points}};
    if ((rc = pj_check_frame_list(root, d, 2, frames, n, err)) ||
        (rc = pj_read_int_frame(&frames[1], r->n_points, "point_labels", -1, r->n_labels,
                             &r->point_labels, err)) ||
        (rc = pj_read_int_frame(&frames[2], r->n_points, "point_boxes", 0, r->n_boxes,
                             &r->point_boxes, err)))
        return rc;
    return 0;
}

/* Whether a frame-list entry is named `name` (NULL: no entry). */
static int listed_as(const cJSON *entry, const char *name)
{
    const cJSON *nm = entry ? cJSON_GetObjectItemCaseSensitive(entry, "name") : NULL;
    return cJSON_IsString(nm) && strcmp(nm->valuestring, name) == 0;
}

static int decode_parse_reply(const cJSON *root, const sp_proto_frame *frames, int n,
                              sp_proto_parse_reply *r, sp_proto_error *err)
{
    int rc;
    PJ_GET_INT(root, "", "points", 0, SP_PROTO_MAX_SEED, r->n_points);
    const cJSON *t, *rt, *tm, *cl, *m;
    if ((rc = get_obj(root, "", "template", &t, err)) ||
        (rc = pj_string(t, "template", "name", 1, r->template_name, sizeof r->template_name, NULL,
                        NULL, err)) ||
        (rc = pj_string(t, "template", "family", 1, r->family, sizeof r->family, NULL, NULL,
                        err)) ||
        (rc = decode_params(t, r->param_names, r->params, &r->n_params, err)) ||
        (rc = decode_boxes(t, r->boxes, &r->n_boxes, err)) ||
        (rc = pj_numbers(t, "template", "to_caller", 1, 16, -BIG, BIG, r->to_caller, NULL, err)) ||
        (rc = decode_energy(root, &r->energy, err)) ||
        (rc = pj_array(root, "", "clusters", 1, SP_PROTO_MAX_TOP_K, &cl, &r->n_clusters, err)))
        return rc;
    int i = 0;
    for (const cJSON *c = cl->child; c; c = c->next, i++) {
        char where[24];
        snprintf(where, sizeof where, "clusters[%d]", i);
        if (!cJSON_IsObject(c))
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: expected an object", where);
        sp_proto_cluster *k = &r->clusters[i];
        PJ_GET_INT(c, where, "rank", 1, SP_PROTO_MAX_TOP_K, k->rank);
        PJ_GET_INT(c, where, "id", 0, SP_PROTO_MAX_SEED, k->id);
        double p;
        if ((rc = pj_string(c, where, "template", 1, k->template_name, sizeof k->template_name,
                            NULL, NULL, err)) ||
            (rc = get_d(c, where, "probability", 0, 1, &p, err)))
            return rc;
        k->probability = (float)p;
        const cJSON *e = cJSON_GetObjectItemCaseSensitive(c, "energy");
        if (!e)
            return sp_proto_fail(err, SP_PROTO_MISSING_FIELD, "missing field %s.energy", where);
        if (!cJSON_IsNull(e)) {
            if ((rc = pj_get_float(c, where, "energy", &k->energy, err)))
                return rc;
            k->has_energy = 1;
        }
        if (k->rank != i + 1)
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s.rank: %d, expected %d", where,
                                 k->rank, i + 1);
    }
    rt = cJSON_GetObjectItemCaseSensitive(root, "retrieved");
    if (!rt)
        return sp_proto_fail(err, SP_PROTO_MISSING_FIELD, "missing field retrieved");
    if (!cJSON_IsNull(rt)) {
        if ((rc = get_obj(root, "", "retrieved", &rt, err)) ||
            (rc = pj_string(rt, "retrieved", "shape", 1, r->retrieved_shape,
                            sizeof r->retrieved_shape, NULL, NULL, err)) ||
            (rc = pj_string(rt, "retrieved", "family", 1, r->retrieved_family,
                            sizeof r->retrieved_family, NULL, NULL, err)))
            return rc;
        r->has_retrieved = 1;
        const cJSON *dist = cJSON_GetObjectItemCaseSensitive(rt, "distance");
        if (!dist)
            return sp_proto_fail(err, SP_PROTO_MISSING_FIELD, "missing field retrieved.distance");
        if (!cJSON_IsNull(dist)) {
            if ((rc = pj_get_float(rt, "retrieved", "distance", &r->retrieved_distance, err)))
                return rc;
            r->has_distance = 1;
        }
    }
    if ((rc = pj_object(root, "", "mesh", 0, &m, err)))
        return rc;
    if (m) {
        r->has_mesh = 1;
        PJ_GET_INT(m, "mesh", "vertices", 0, 4e9, r->n_vertices);
        PJ_GET_INT(m, "mesh", "faces", 0, 4e9, r->n_faces);
    }
    if ((rc = pj_get_strings(root, "", "labels", SP_PROTO_MAX_LABELS, r->labels[0],
                          sizeof r->labels[0], &r->n_labels, err)) ||
        (rc = decode_models(root, &r->models, err)) ||
        (rc = get_obj(root, "", "timings_ms", &tm, err)) ||
        (rc = decode_timing(tm, "queue", &r->queue_ms, err)) ||
        (rc = decode_timing(tm, "classify", &r->classify_ms, err)) ||
        (rc = decode_timing(tm, "fit", &r->fit_ms, err)) ||
        (rc = decode_timing(tm, "retrieve", &r->retrieve_ms, err)) ||
        (rc = decode_timing(tm, "deform", &r->deform_ms, err)) ||
        (rc = decode_timing(tm, "label", &r->label_ms, err)) ||
        (rc = decode_timing(tm, "total", &r->total_ms, err)))
        return rc;
    /* Which frames come depends on what was asked: the list says (point_labels, then
     * point_parts, each when asked for), and the mesh object must agree with it. */
    const cJSON *list = cJSON_GetObjectItemCaseSensitive(root, "frames");
    const cJSON *first = cJSON_IsArray(list) ? list->child : NULL;
    int has_labels = listed_as(first, "point_labels");
    int has_parts = listed_as(has_labels ? first->next : first, "point_parts");
    pj_frame_desc d[5];
    int nd = 0;
    if (has_labels)
        d[nd++] = (pj_frame_desc){"point_labels", "int32", r->n_points};
    if (has_parts)
        d[nd++] = (pj_frame_desc){"point_parts", "int32", r->n_points};
    if (r->has_mesh) {
        d[nd++] = (pj_frame_desc){"mesh_vertices", "float32", 3 * r->n_vertices};
        d[nd++] = (pj_frame_desc){"mesh_faces", "uint32", 3 * r->n_faces};
        d[nd++] = (pj_frame_desc){"mesh_face_labels", "int32", r->n_faces};
    }
    if ((rc = pj_check_frame_list(root, d, nd, frames, n, err)))
        return rc;
    int k = 1;
    if (has_labels && (rc = pj_read_int_frame(&frames[k++], r->n_points, "point_labels", -1,
                                           r->n_labels, &r->point_labels, err)))
        return rc;
    if (has_parts && (rc = pj_read_int_frame(&frames[k++], r->n_points, "point_parts", -1,
                                          r->n_boxes, &r->point_parts, err)))
        return rc;
    if (r->has_mesh) {
        r->vertices = malloc(12 * r->n_vertices + 4);
        r->faces = malloc(12 * r->n_faces + 4);
        if (!r->vertices || !r->faces)
            return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory for the mesh");
        pj_le32_read(r->vertices, frames[k++].data, 3 * r->n_vertices);
        for (size_t v = 0; v < 3 * r->n_vertices; v++)
            if (!isfinite(r->vertices[v]))
                return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "mesh_vertices[%zu]: not finite", v);
        pj_le32_read(r->faces, frames[k++].data, 3 * r->n_faces);
        for (size_t f = 0; f < 3 * r->n_faces; f++)
            if (r->faces[f] >= r->n_vertices)
                return sp_proto_fail(err, SP_PROTO_BAD_FIELD,
                                     "mesh_faces[%zu]: vertex %u, the mesh has %zu", f,
                                     (unsigned)r->faces[f], r->n_vertices);
        if ((rc = pj_read_int_frame(&frames[k++], r->n_faces, "mesh_face_labels", -1, r->n_labels,
                                 &r->face_labels, err)))
            return rc;
    }
    /* issue 13's fields: optional (older daemons leave them out) */
    const cJSON *fr = cJSON_GetObjectItemCaseSensitive(root, "frame");
    if (fr && !cJSON_IsNull(fr)) {
        if (!cJSON_IsObject(fr))
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "frame: expected an object");
        double up[3], sc;
        const cJSON *est = cJSON_GetObjectItemCaseSensitive(fr, "estimated");
        if ((rc = pj_numbers(fr, "frame", "up", 1, 3, -2, 2, up, NULL, err)) ||
            (rc = pj_string(fr, "frame", "up_source", 1, r->frame.up_source,
                            sizeof r->frame.up_source, NULL, NULL, err)) ||
            (rc = pj_get_float(fr, "frame", "yaw", &r->frame.yaw, err)) ||
            (rc = pj_string(fr, "frame", "units", 1, r->frame.units, sizeof r->frame.units, NULL,
                            NULL, err)) ||
            (rc = pj_string(fr, "frame", "units_source", 1, r->frame.units_source,
                            sizeof r->frame.units_source, NULL, NULL, err)) ||
            (rc = get_d(fr, "frame", "scale", 1e-9, 1e9, &sc, err)))
            return rc;
        for (int q = 0; q < 3; q++)
            r->frame.up[q] = (float)up[q];
        r->frame.scale = sc;
        r->frame.estimated = cJSON_IsTrue(est);
        const char *mn[3] = {"up_margin", "yaw_margin", "scale_margin"};
        float *mv[3] = {&r->frame.up_margin, &r->frame.yaw_margin, &r->frame.scale_margin};
        for (int q = 0; q < 3; q++) {
            const cJSON *x = cJSON_GetObjectItemCaseSensitive(fr, mn[q]);
            *mv[q] = NAN;
            if (x && !cJSON_IsNull(x) && (rc = pj_get_float(fr, "frame", mn[q], mv[q], err)))
                return rc;
        }
        r->has_frame = 1;
    }
    const cJSON *match = cJSON_GetObjectItemCaseSensitive(root, "match");
    if (match) {
        if (!cJSON_IsString(match) || (strcmp(match->valuestring, "none") &&
                                       strcmp(match->valuestring, "best")))
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "match: expected \"best\" or \"none\"");
        r->match_none = !strcmp(match->valuestring, "none");
        r->has_confidence = 1;
        const cJSON *cf = cJSON_GetObjectItemCaseSensitive(root, "confidence");
        r->confidence = NAN;
        if (cf && !cJSON_IsNull(cf) && (rc = get_d(root, "", "confidence", 0, 1, &r->confidence, err)))
            return rc;
        const cJSON *al;
        if ((rc = pj_array(root, "", "alternatives", 0, 2, &al, &r->n_alternatives, err)))
            return rc;
        int q = 0;
        for (const cJSON *a = al ? al->child : NULL; a; a = a->next, q++) {
            char where[32];
            snprintf(where, sizeof where, "alternatives[%d]", q);
            if (!cJSON_IsObject(a))
                return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: expected an object", where);
            const cJSON *sc = cJSON_GetObjectItemCaseSensitive(a, "score");
            double p = 0;
            if ((rc = pj_string(a, where, "family", 1, r->alternatives[q].family,
                                sizeof r->alternatives[q].family, NULL, NULL, err)) ||
                (rc = pj_string(a, where, "template", 1, r->alternatives[q].template_name,
                                sizeof r->alternatives[q].template_name, NULL, NULL, err)) ||
                (rc = get_d(a, where, "probability", 0, 1, &p, err)))
                return rc;
            r->alternatives[q].probability = (float)p;
            r->alternatives[q].has_score = sc && !cJSON_IsNull(sc);
            if (r->alternatives[q].has_score &&
                (rc = get_d(a, where, "score", -BIG, BIG, &r->alternatives[q].score, err)))
                return rc;
        }
    }
    return 0;
}

static int decode_status_reply(const cJSON *root, sp_proto_status_reply *s, sp_proto_error *err)
{
    int rc;
    const cJSON *q, *j, *l, *m, *lim, *c, *caps;
    if ((rc = pj_string(root, "", "server", 1, s->server, sizeof s->server, NULL, NULL, err)) ||
        (rc = pj_string(root, "", "version", 1, s->version, sizeof s->version, NULL, NULL, err)))
        return rc;
    PJ_GET_INT(root, "", "protocol", 0, 1e9, s->protocol);
    PJ_GET_INT(root, "", "pid", 0, 1e12, s->pid);
    if ((rc = get_d(root, "", "uptime_s", 0, BIG, &s->uptime_s, err)) ||
        (rc = pj_bool(root, "", "draining", 1, &s->draining, NULL, err)))
        return rc;
    PJ_GET_INT(root, "", "workers", 0, 1e6, s->workers);
    PJ_GET_INT(root, "", "omp_threads", 0, 1e6, s->omp_threads);
    if ((rc = get_obj(root, "", "queue", &q, err)))
        return rc;
    PJ_GET_INT(q, "queue", "capacity", 0, 1e9, s->queue_capacity);
    PJ_GET_INT(q, "queue", "queued", 0, 1e9, s->queued);
    PJ_GET_INT(q, "queue", "running", 0, 1e9, s->running);
    if ((rc = get_obj(root, "", "jobs", &j, err)))
        return rc;
    PJ_GET_INT(j, "jobs", "received", 0, SP_PROTO_MAX_SEED, s->received);
    PJ_GET_INT(j, "jobs", "accepted", 0, SP_PROTO_MAX_SEED, s->accepted);
    PJ_GET_INT(j, "jobs", "done", 0, SP_PROTO_MAX_SEED, s->done);
    PJ_GET_INT(j, "jobs", "failed", 0, SP_PROTO_MAX_SEED, s->failed);
    PJ_GET_INT(j, "jobs", "rejected", 0, SP_PROTO_MAX_SEED, s->rejected);
    PJ_GET_INT(j, "jobs", "busy", 0, SP_PROTO_MAX_SEED, s->busy);
    PJ_GET_INT(j, "jobs", "cached", 0, SP_PROTO_MAX_SEED, s->cached);
    PJ_GET_INT(j, "jobs", "canceled", 0, SP_PROTO_MAX_SEED, s->canceled);
    PJ_GET_OPT_INT(j, "jobs", "timed_out", 0, SP_PROTO_MAX_SEED, s->timed_out);
    PJ_GET_OPT_INT(j, "jobs", "replies_dropped", 0, SP_PROTO_MAX_SEED, s->replies_dropped);
    PJ_GET_OPT_INT(j, "jobs", "pending_reply_bytes", 0, SP_PROTO_MAX_SEED, s->pending_reply_bytes);
    if ((rc = get_obj(root, "", "latency_ms", &l, err)))
        return rc;
    PJ_GET_INT(l, "latency_ms", "count", 0, 1e9, s->latency_count);
    if ((rc = get_d(l, "latency_ms", "p50", 0, BIG, &s->p50_ms, err)) ||
        (rc = get_d(l, "latency_ms", "p90", 0, BIG, &s->p90_ms, err)) ||
        (rc = get_d(l, "latency_ms", "p99", 0, BIG, &s->p99_ms, err)) ||
        (rc = get_d(l, "latency_ms", "max", 0, BIG, &s->max_ms, err)) ||
        (rc = get_obj(root, "", "models", &m, err)) ||
        (rc = pj_string(m, "models", "dir", 1, s->models_dir, sizeof s->models_dir, NULL, NULL,
                        err)) ||
        (rc = pj_string(m, "models", "version", 1, s->models_version, sizeof s->models_version,
                        NULL, NULL, err)))
        return rc;
    PJ_GET_INT(m, "models", "generation", 0, SP_PROTO_MAX_SEED, s->models_generation);
    PJ_GET_INT(m, "models", "files", 0, 1e9, s->models_files);
    PJ_GET_INT(m, "models", "templates", 0, 1e9, s->models_templates);
    PJ_GET_INT(m, "models", "families", 0, 1e9, s->models_families);
    if ((rc = get_d(m, "models", "loaded_at", 0, BIG, &s->models_loaded_at, err)))
        return rc;
    const cJSON *lr = cJSON_GetObjectItemCaseSensitive(m, "last_reload");
    if (!lr)
        return sp_proto_fail(err, SP_PROTO_MISSING_FIELD, "missing field models.last_reload");
    if (!cJSON_IsNull(lr)) {
        if (!cJSON_IsObject(lr))
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "models.last_reload: expected an object");
        s->has_last_reload = 1;
        if ((rc = pj_bool(lr, "models.last_reload", "ok", 1, &s->last_reload.ok, NULL, err)) ||
            (rc = get_d(lr, "models.last_reload", "at", 0, BIG, &s->last_reload.at, err)))
            return rc;
        const cJSON *e = cJSON_GetObjectItemCaseSensitive(lr, "error");
        if (e && !cJSON_IsNull(e) &&
            (rc = pj_string(lr, "models.last_reload", "error", 1, s->last_reload.error,
                            sizeof s->last_reload.error, NULL, NULL, err)))
            return rc;
    }
    if ((rc = get_obj(root, "", "limits", &lim, err)))
        return rc;
    PJ_GET_INT(lim, "limits", "max_points", 0, SP_PROTO_MAX_SEED, s->max_points);
    PJ_GET_INT(lim, "limits", "max_message_bytes", 0, SP_PROTO_MAX_SEED, s->max_message_bytes);
    PJ_GET_INT(lim, "limits", "max_jobs_per_peer", 0, 1e9, s->max_jobs_per_peer);
    PJ_GET_OPT_INT(lim, "limits", "max_job_memory", 0, SP_PROTO_MAX_SEED, s->max_job_memory);
    if ((rc = get_d(lim, "limits", "reply_cache_s", 0, BIG, &s->reply_cache_s, err)) ||
        (rc = pj_number(lim, "limits", "job_deadline_s", 0, 0, BIG, &s->job_deadline_s, NULL,
                        err)) ||
        (rc = pj_number(lim, "limits", "max_deadline_s", 0, 0, BIG, &s->max_deadline_s, NULL,
                        err)) ||
        (rc = get_obj(root, "", "cache", &c, err)))
        return rc;
    PJ_GET_INT(c, "cache", "entries", 0, SP_PROTO_MAX_SEED, s->cache_entries);
    PJ_GET_INT(c, "cache", "bytes", 0, SP_PROTO_MAX_SEED, s->cache_bytes);
    int n_caps;
    if ((rc = pj_array(root, "", "capabilities", 1, 64, &caps, &n_caps, err)))
        return rc;
    for (const cJSON *e = caps->child; e; e = e->next) {
        /* A capability this client does not know is skipped, as unknown fields are. */
        int t = cJSON_IsString(e) ? sp_proto_type_parse(e->valuestring) : SP_PROTO_T_NONE;
        if (t != SP_PROTO_T_NONE && s->n_capabilities < 8)
            s->capabilities[s->n_capabilities++] = t;
    }
    return 0;
}

int sp_proto_peek_reply(const sp_proto_frame *header, char job[SP_PROTO_JOB_MAX + 1], int *type)
{
    cJSON *root;
    sp_proto_error err;
    job[0] = '\0';
    *type = SP_PROTO_T_NONE;
    if (pj_parse_header(header, &root, &err))
        return -1;
    const cJSON *j = cJSON_GetObjectItemCaseSensitive(root, "job");
    const cJSON *t = cJSON_GetObjectItemCaseSensitive(root, "type");
    int rc = -1;
    if (cJSON_IsString(t)) {
        *type = strcmp(t->valuestring, "error") == 0 ? SP_PROTO_T_ERROR
                                                      : sp_proto_type_parse(t->valuestring);
        if (cJSON_IsString(j) && sp_proto_job_valid(j->valuestring)) {
            snprintf(job, SP_PROTO_JOB_MAX + 1, "%s", j->valuestring);
            rc = 0;
        } else if (cJSON_IsNull(j)) {
            rc = 0;
        }
    }
    cJSON_Delete(root);
    return *type == SP_PROTO_T_NONE ? -1 : rc;
}

int sp_proto_decode_reply(const sp_proto_frame *frames, int n, sp_proto_reply *out,
                          sp_proto_error *err)
{
    sp_proto_reply_init(out);
    if (n < 1)
        return sp_proto_fail(err, SP_PROTO_MALFORMED, "reply: no header frame");
    cJSON *root;
    int rc = pj_parse_header(&frames[0], &root, err);
    if (rc)
        return rc;
    double v;
    char tname[16], status[8];
    if ((rc = pj_integer(root, "", "v", 1, -SP_PROTO_MAX_SEED, SP_PROTO_MAX_SEED, &v, NULL, err)))
        goto done;
    if (v != SP_PROTO_VERSION) {
        rc = sp_proto_fail(err, SP_PROTO_BAD_VERSION, "reply in protocol version %.0f; this side "
                           "speaks %d", v, SP_PROTO_VERSION);
        goto done;
    }
    if ((rc = pj_string(root, "", "type", 1, tname, sizeof tname, NULL, NULL, err)) ||
        (rc = pj_string(root, "", "status", 1, status, sizeof status, NULL, NULL, err)))
        goto done;
    out->type = strcmp(tname, "error") == 0 ? SP_PROTO_T_ERROR : sp_proto_type_parse(tname);
    if (out->type == SP_PROTO_T_NONE) {
        rc = sp_proto_fail(err, SP_PROTO_UNKNOWN_TYPE, "reply type \"%s\"", tname);
        goto done;
    }
    if (strcmp(status, out->type == SP_PROTO_T_ERROR ? "error" : "ok") != 0) {
        rc = sp_proto_fail(err, SP_PROTO_BAD_FIELD, "reply: status \"%s\" with type %s", status,
                           tname);
        goto done;
    }
    const cJSON *j = cJSON_GetObjectItemCaseSensitive(root, "job");
    if (!j) {
        rc = sp_proto_fail(err, SP_PROTO_MISSING_FIELD, "missing field job");
        goto done;
    }
    if (!cJSON_IsNull(j) &&
        (rc = pj_string(root, "", "job", 1, out->job, sizeof out->job, sp_proto_job_char, NULL, err)))
        goto done;
    int expect_frames = out->type == SP_PROTO_T_FIT || out->type == SP_PROTO_T_PARSE ||
                        out->type == SP_PROTO_T_SCENE;
    if (!expect_frames && n != 1) {
        rc = sp_proto_fail(err, SP_PROTO_BAD_FRAMES, "%s reply: %d payload frames, expected 0",
                           tname, n - 1);
        goto done;
    }
    switch (out->type) {
    case SP_PROTO_T_ERROR: {
        char code[32], req[16];
        int has_req, has_retry;
        double retry;
        if ((rc = pj_string(root, "", "code", 1, code, sizeof code, NULL, NULL, err)) ||
            (rc = pj_string(root, "", "message", 0, out->message, sizeof out->message, NULL, NULL,
                            err)) ||
            (rc = pj_string(root, "", "request", 0, req, sizeof req, NULL, &has_req, err)) ||
            (rc = pj_integer(root, "", "retry_after_ms", 0, 0, 1e9, &retry, &has_retry, err)))
            goto done;
        out->code = sp_proto_code_parse(code);
        if (out->code <= 0) {
            /* A code this side does not know: keep it readable in the message. */
            char msg[SP_PROTO_MESSAGE_MAX];
            snprintf(msg, sizeof msg, "[%.31s] %.200s", code, out->message);
            memcpy(out->message, msg, sizeof msg);
            out->code = SP_PROTO_INTERNAL;
        }
        out->request_type = has_req ? sp_proto_type_parse(req) : SP_PROTO_T_NONE;
        out->retry_after_ms = has_retry ? (int)retry : -1;
        break;
    }
    case SP_PROTO_T_PING:
        if ((rc = pj_string(root, "", "server", 1, out->ping.server, sizeof out->ping.server, NULL,
                            NULL, err)) ||
            (rc = pj_string(root, "", "version", 1, out->ping.version, sizeof out->ping.version,
                            NULL, NULL, err)))
            goto done;
        double p;
        if ((rc = pj_integer(root, "", "protocol", 1, 0, 1e9, &p, NULL, err)))
            goto done;
        out->ping.protocol = (int)p;
        break;
    case SP_PROTO_T_STATUS:
        rc = decode_status_reply(root, &out->status, err);
        break;
    case SP_PROTO_T_CANCEL: {
        char st[16];
        if ((rc = pj_string(root, "", "state", 1, st, sizeof st, NULL, NULL, err)))
            goto done;
        if (strcmp(st, "queued") == 0)
            out->cancel.state = SP_PROTO_CANCEL_QUEUED;
        else if (strcmp(st, "running") == 0)
            out->cancel.state = SP_PROTO_CANCEL_RUNNING;
        else if (strcmp(st, "not_found") == 0)
            out->cancel.state = SP_PROTO_CANCEL_NOT_FOUND;
        else
            rc = sp_proto_fail(err, SP_PROTO_BAD_FIELD, "state: \"%s\"", st);
        break;
    }
    case SP_PROTO_T_FIT:
        rc = decode_fit_reply(root, frames, n, &out->fit, err);
        break;
    case SP_PROTO_T_PARSE:
        rc = decode_parse_reply(root, frames, n, &out->parse, err);
        break;
    case SP_PROTO_T_SCENE:
        rc = sp_proto_scene_decode_reply(root, frames, n, &out->scene, err);
        break;
    default:
        break;
    }
done:
    cJSON_Delete(root);
    if (rc)
        sp_proto_reply_clear(out);
    return rc;
}
