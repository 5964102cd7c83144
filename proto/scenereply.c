/* scenereply.c - the scene reply: encode, and decode leniently (PROTOCOL.md section 4,
 * `scene` reply). Its frames are always the same six, plus two with completion. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "proto.h"
#include "protojson.h"
#include "scenereply.h"

#define BIG 1e30
#define ADD(obj, name, item) (bad |= pj_add((obj), (name), (item)))
#define NUM(x) pj_num((double)(x))

static cJSON *encode_object(const sp_proto_scene_object *o, int index)
{
    cJSON *j = cJSON_CreateObject();
    int bad = !j;
    ADD(j, "index", NUM(index));
    ADD(j, "status", cJSON_CreateString(o->ok ? "ok" : "error"));
    if (!o->ok)
        ADD(j, "error", cJSON_CreateString(o->error));
    ADD(j, "points", NUM(o->n_points));
    ADD(j, "support_points", NUM(o->n_support));
    ADD(j, "yaw", pj_float(o->yaw));
    if (o->ok) {
        ADD(j, "template", cJSON_CreateString(o->template_name));
        ADD(j, "family", cJSON_CreateString(o->family));
        ADD(j, "retrieved", o->retrieved_shape[0] ? cJSON_CreateString(o->retrieved_shape)
                                                  : cJSON_CreateNull());
        ADD(j, "energy", pj_float(o->energy));
        ADD(j, "score", pj_float(o->score));
        ADD(j, "to_scene", pj_doubles(o->to_scene, 16));
        ADD(j, "labels", pj_strings(o->labels[0], sizeof o->labels[0], o->n_labels));
        /* the fitted boxes, canonical object frame, as a parse reply's template.boxes */
        cJSON *bs = cJSON_CreateArray();
        for (int i = 0; bs && i < o->n_boxes; i++) {
            cJSON *b = cJSON_CreateObject();
            ADD(b, "label", cJSON_CreateString(o->boxes[i].label));
            ADD(b, "centre", pj_floats(o->boxes[i].centre, 3));
            ADD(b, "size", pj_floats(o->boxes[i].size, 3));
            if (!b || !cJSON_AddItemToArray(bs, b)) {
                cJSON_Delete(b);
                bad = 1;
            }
        }
        ADD(j, "boxes", bs);
        cJSON *f = cJSON_CreateObject();
        ADD(f, "first", NUM(o->first_face));
        ADD(f, "count", NUM(o->n_faces));
        ADD(j, "faces", f);
    }
    if (bad) {
        cJSON_Delete(j);
        return NULL;
    }
    return j;
}

static int n_frames_of(const sp_proto_scene_reply *r, pj_frame_desc *d)
{
    int nd = 0;
    d[nd++] = (pj_frame_desc){"point_objects", "int32", r->n_points};
    d[nd++] = (pj_frame_desc){"point_labels", "int32", r->n_points};
    if (r->has_mesh) {
        d[nd++] = (pj_frame_desc){"mesh_vertices", "float32", 3 * r->n_vertices};
        d[nd++] = (pj_frame_desc){"mesh_faces", "uint32", 3 * r->n_faces};
        d[nd++] = (pj_frame_desc){"mesh_face_objects", "int32", r->n_faces};
        d[nd++] = (pj_frame_desc){"mesh_face_labels", "int32", r->n_faces};
    }
    if (r->n_inferred) {
        d[nd++] = (pj_frame_desc){"inferred_points", "float32", 3 * r->n_inferred};
        d[nd++] = (pj_frame_desc){"inferred_objects", "int32", r->n_inferred};
    }
    return nd;
}

int sp_proto_encode_scene_reply(const char *job, const sp_proto_scene_reply *r,
                                sp_proto_msg *out, sp_proto_error *err)
{
    sp_proto_msg_clear(out);
    if (r->n_objects < 0 || r->n_objects > SP_PROTO_MAX_SCENE_BOXES || r->n_mesh_labels < 0 ||
        r->n_mesh_labels > SP_PROTO_MAX_LABELS)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "reply: %d objects, %d mesh labels",
                             r->n_objects, r->n_mesh_labels);
    if ((r->n_points && (!r->point_objects || !r->point_labels)) ||
        (r->has_mesh && ((r->n_vertices && !r->vertices) ||
                         (r->n_faces && (!r->faces || !r->face_objects || !r->face_labels)))) ||
        (r->n_inferred && (!r->inferred || !r->inferred_objects)))
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "reply: scene arrays missing");
    cJSON *root = pj_reply_header(SP_PROTO_T_SCENE, job, 1);
    int bad = !root;
    ADD(root, "points", NUM(r->n_points));
    cJSON *up = cJSON_CreateObject();
    ADD(up, "vector", pj_floats(r->up, 3));
    ADD(up, "estimated", cJSON_CreateBool(r->up_estimated));
    if (r->has_plane) {
        cJSON *pl = cJSON_CreateObject();
        ADD(pl, "normal", pj_floats(r->plane_normal, 3));
        ADD(pl, "d", pj_float(r->plane_d));
        ADD(pl, "inliers", NUM(r->plane_inliers));
        ADD(up, "plane", pl);
    } else {
        ADD(up, "plane", cJSON_CreateNull());
    }
    ADD(up, "disagreement_deg", r->has_disagreement ? pj_float(r->up_disagreement_deg)
                                                    : cJSON_CreateNull());
    ADD(root, "up", up);
    if (r->warning[0])
        ADD(root, "warning", cJSON_CreateString(r->warning));
    cJSON *objs = cJSON_CreateArray();
    bad |= !objs;
    for (int i = 0; objs && i < r->n_objects; i++) {
        cJSON *o = encode_object(&r->objects[i], i);
        if (!o || !cJSON_AddItemToArray(objs, o)) {
            cJSON_Delete(o);
            bad = 1;
        }
    }
    ADD(root, "objects", objs);
    if (r->has_mesh) {
        cJSON *m = cJSON_CreateObject();
        ADD(m, "vertices", NUM(r->n_vertices));
        ADD(m, "faces", NUM(r->n_faces));
        ADD(root, "mesh", m);
    }
    ADD(root, "mesh_labels", pj_strings(r->mesh_labels[0], sizeof r->mesh_labels[0], r->n_mesh_labels));
    ADD(root, "inferred", NUM(r->n_inferred));
    cJSON *models = cJSON_CreateObject();
    ADD(models, "version", cJSON_CreateString(r->models.version));
    ADD(models, "generation", NUM(r->models.generation));
    ADD(root, "models", models);
    cJSON *tm = cJSON_CreateObject();
    ADD(tm, "queue", NUM(r->queue_ms));
    ADD(tm, "total", NUM(r->total_ms));
    ADD(root, "timings_ms", tm);
    pj_frame_desc d[8];
    int nd = n_frames_of(r, d);
    ADD(root, "frames", pj_frame_list(d, nd));
    if (bad) {
        cJSON_Delete(root);
        root = NULL;
    }
    int rc = 0;
    if ((r->has_mesh && (rc = pj_frame_finite(r->vertices, 3 * r->n_vertices, "mesh_vertices",
                                              err))) ||
        (r->n_inferred && (rc = pj_frame_finite(r->inferred, 3 * r->n_inferred,
                                                "inferred_points", err)))) {
        cJSON_Delete(root);
        return rc;
    }
    rc = pj_finish(root, out, err);
    if (rc)
        return rc;
    int fail = pj_add_le32_frame(out, r->point_objects, r->n_points) ||
               pj_add_le32_frame(out, r->point_labels, r->n_points);
    if (r->has_mesh)
        fail = fail || pj_add_le32_frame(out, r->vertices, 3 * r->n_vertices) ||
               pj_add_le32_frame(out, r->faces, 3 * r->n_faces) ||
               pj_add_le32_frame(out, r->face_objects, r->n_faces) ||
               pj_add_le32_frame(out, r->face_labels, r->n_faces);
    if (r->n_inferred)
        fail = fail || pj_add_le32_frame(out, r->inferred, 3 * r->n_inferred) ||
               pj_add_le32_frame(out, r->inferred_objects, r->n_inferred);
    if (fail) {
        sp_proto_msg_clear(out);
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory for the reply frames");
    }
    return 0;
}

/* ------------------------------------------------------------------ decoding */

static int decode_object(const cJSON *c, int i, sp_proto_scene_object *o, sp_proto_error *err)
{
    char where[24], status[8];
    snprintf(where, sizeof where, "objects[%d]", i);
    if (!cJSON_IsObject(c))
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: expected an object", where);
    int rc = pj_string(c, where, "status", 1, status, sizeof status, NULL, NULL, err);
    if (rc)
        return rc;
    o->ok = strcmp(status, "ok") == 0;
    PJ_GET_INT(c, where, "points", 0, SP_PROTO_MAX_SEED, o->n_points);
    PJ_GET_INT(c, where, "support_points", 0, SP_PROTO_MAX_SEED, o->n_support);
    if ((rc = pj_get_float(c, where, "yaw", &o->yaw, err)))
        return rc;
    if (!o->ok)
        return pj_string(c, where, "error", 1, o->error, sizeof o->error, NULL, NULL, err);
    double d[3];
    const cJSON *f, *rt;
    if ((rc = pj_string(c, where, "template", 1, o->template_name, sizeof o->template_name, NULL,
                        NULL, err)) ||
        (rc = pj_string(c, where, "family", 1, o->family, sizeof o->family, NULL, NULL, err)) ||
        (rc = pj_get_float(c, where, "energy", &o->energy, err)) ||
        (rc = pj_get_float(c, where, "score", &o->score, err)) ||
        (rc = pj_numbers(c, where, "to_scene", 1, 16, -BIG, BIG, o->to_scene, NULL, err)) ||
        (rc = pj_get_strings(c, where, "labels", SP_PROTO_MAX_OBJECT_LABELS, o->labels[0],
                          sizeof o->labels[0], &o->n_labels, err)) ||
        (rc = pj_object(c, where, "faces", 1, &f, err)))
        return rc;
    (void)d;
    rt = cJSON_GetObjectItemCaseSensitive(c, "retrieved");
    if (cJSON_IsString(rt))
        snprintf(o->retrieved_shape, sizeof o->retrieved_shape, "%s", rt->valuestring);
    PJ_GET_INT(f, "faces", "first", 0, 4e9, o->first_face);
    PJ_GET_INT(f, "faces", "count", 0, 4e9, o->n_faces);
    /* boxes: optional (daemons before issue 16 leave them out) */
    const cJSON *bs;
    if ((rc = pj_array(c, where, "boxes", 0, SP_PROTO_MAX_BOXES, &bs, &o->n_boxes, err)))
        return rc;
    int k = 0;
    for (const cJSON *b = bs ? bs->child : NULL; b; b = b->next, k++) {
        char bw[48];
        snprintf(bw, sizeof bw, "%s.boxes[%d]", where, k);
        if (!cJSON_IsObject(b))
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: expected an object", bw);
        double cc[3], ss[3];
        if ((rc = pj_string(b, bw, "label", 1, o->boxes[k].label, sizeof o->boxes[k].label,
                            NULL, NULL, err)) ||
            (rc = pj_numbers(b, bw, "centre", 1, 3, -BIG, BIG, cc, NULL, err)) ||
            (rc = pj_numbers(b, bw, "size", 1, 3, 0, BIG, ss, NULL, err)))
            return rc;
        for (int a = 0; a < 3; a++) {
            o->boxes[k].centre[a] = (float)cc[a];
            o->boxes[k].size[a] = (float)ss[a];
        }
    }
    return 0;
}

int sp_proto_scene_decode_reply(const cJSON *root, const sp_proto_frame *frames, int n,
                                sp_proto_scene_reply *r, sp_proto_error *err)
{
    int rc;
    PJ_GET_INT(root, "", "points", 0, SP_PROTO_MAX_SEED, r->n_points);
    const cJSON *up, *objs, *m, *tm, *mo, *pl, *dis;
    if ((rc = pj_object(root, "", "up", 1, &up, err)))
        return rc;
    double v[3];
    if ((rc = pj_numbers(up, "up", "vector", 1, 3, -BIG, BIG, v, NULL, err)) ||
        (rc = pj_bool(up, "up", "estimated", 1, &r->up_estimated, NULL, err)))
        return rc;
    for (int k = 0; k < 3; k++)
        r->up[k] = (float)v[k];
    pl = cJSON_GetObjectItemCaseSensitive(up, "plane");
    if (cJSON_IsObject(pl)) {
        r->has_plane = 1;
        if ((rc = pj_numbers(pl, "up.plane", "normal", 1, 3, -BIG, BIG, v, NULL, err)) ||
            (rc = pj_get_float(pl, "up.plane", "d", &r->plane_d, err)))
            return rc;
        for (int k = 0; k < 3; k++)
            r->plane_normal[k] = (float)v[k];
        PJ_GET_INT(pl, "up.plane", "inliers", 0, SP_PROTO_MAX_SEED, r->plane_inliers);
    }
    dis = cJSON_GetObjectItemCaseSensitive(up, "disagreement_deg");
    if (cJSON_IsNumber(dis)) {
        r->has_disagreement = 1;
        r->up_disagreement_deg = (float)dis->valuedouble;
    }
    const cJSON *w = cJSON_GetObjectItemCaseSensitive(root, "warning");
    if (cJSON_IsString(w))
        snprintf(r->warning, sizeof r->warning, "%s", w->valuestring);
    if ((rc = pj_array(root, "", "objects", 1, SP_PROTO_MAX_SCENE_BOXES, &objs, &r->n_objects, err)))
        return rc;
    r->objects = calloc((size_t)r->n_objects + 1, sizeof *r->objects);
    if (!r->objects)
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory for %d objects", r->n_objects);
    int i = 0;
    for (const cJSON *c = objs->child; c; c = c->next, i++)
        if ((rc = decode_object(c, i, &r->objects[i], err)))
            return rc;
    if ((rc = pj_object(root, "", "mesh", 0, &m, err)))
        return rc;
    if (m) {
        r->has_mesh = 1;
        PJ_GET_INT(m, "mesh", "vertices", 0, 4e9, r->n_vertices);
        PJ_GET_INT(m, "mesh", "faces", 0, 4e9, r->n_faces);
    }
    PJ_GET_INT(root, "", "inferred", 0, 4e9, r->n_inferred);
    if ((rc = pj_get_strings(root, "", "mesh_labels", SP_PROTO_MAX_LABELS, r->mesh_labels[0],
                          sizeof r->mesh_labels[0], &r->n_mesh_labels, err)) ||
        (rc = pj_object(root, "", "models", 1, &mo, err)) ||
        (rc = pj_string(mo, "models", "version", 1, r->models.version, sizeof r->models.version,
                        NULL, NULL, err)))
        return rc;
    PJ_GET_INT(mo, "models", "generation", 0, SP_PROTO_MAX_SEED, r->models.generation);
    if ((rc = pj_object(root, "", "timings_ms", 1, &tm, err)) ||
        (rc = pj_number(tm, "timings_ms", "queue", 1, 0, BIG, &r->queue_ms, NULL, err)) ||
        (rc = pj_number(tm, "timings_ms", "total", 1, 0, BIG, &r->total_ms, NULL, err)))
        return rc;
    pj_frame_desc d[8];
    int nd = n_frames_of(r, d), k = 1;
    if ((rc = pj_check_frame_list(root, d, nd, frames, n, err)) ||
        (rc = pj_read_int_frame(&frames[k++], r->n_points, "point_objects", -2, r->n_objects,
                        &r->point_objects, err)) ||
        (rc = pj_read_int_frame(&frames[k++], r->n_points, "point_labels", -1, SP_PROTO_MAX_OBJECT_LABELS,
                        &r->point_labels, err)))
        return rc;
    if (r->has_mesh) {
        if ((rc = pj_read_float_frame(&frames[k++], 3 * r->n_vertices, "mesh_vertices", &r->vertices, err)))
            return rc;
        r->faces = malloc(12 * r->n_faces + 4);
        if (!r->faces)
            return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory for the mesh");
        pj_le32_read(r->faces, frames[k++].data, 3 * r->n_faces);
        for (size_t f = 0; f < 3 * r->n_faces; f++)
            if (r->faces[f] >= r->n_vertices)
                return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "mesh_faces[%zu]: vertex %u, the "
                                     "mesh has %zu", f, (unsigned)r->faces[f], r->n_vertices);
        if ((rc = pj_read_int_frame(&frames[k++], r->n_faces, "mesh_face_objects", 0, r->n_objects,
                            &r->face_objects, err)) ||
            (rc = pj_read_int_frame(&frames[k++], r->n_faces, "mesh_face_labels", -1, r->n_mesh_labels,
                            &r->face_labels, err)))
            return rc;
    }
    if (r->n_inferred &&
        ((rc = pj_read_float_frame(&frames[k++], 3 * r->n_inferred, "inferred_points", &r->inferred, err)) ||
         (rc = pj_read_int_frame(&frames[k++], r->n_inferred, "inferred_objects", 0, r->n_objects,
                         &r->inferred_objects, err))))
        return rc;
    return 0;
}

void sp_proto_scene_reply_clear(sp_proto_scene_reply *r)
{
    free(r->objects);
    free(r->point_objects);
    free(r->point_labels);
    free(r->vertices);
    free(r->faces);
    free(r->face_objects);
    free(r->face_labels);
    free(r->inferred);
    free(r->inferred_objects);
    memset(r, 0, sizeof *r);
}
