/* resultreply.c - core results as protocol replies (resultreply.h). */
#include "resultreply.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* What the parse found of the scan's frame (core/recovery/frame.h) and how sure it is. */
static void copy_frame_and_confidence(const sp_parse_result *res, sp_proto_parse_reply *r)
{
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
}

int sp_parse_reply_fill(const sp_parse_result *res, const sp_template *t, size_t n_points,
                        int labels, int parts, int mesh, const sp_reply_origin *from,
                        sp_proto_parse_reply *r, sp_error *err)
{
    memset(r, 0, sizeof *r);
    r->n_points = n_points;
    snprintf(r->template_name, sizeof r->template_name, "%s", res->template_name);
    snprintf(r->family, sizeof r->family, "%s", res->family);
    r->n_params = res->n_params;
    for (int i = 0; t && i < res->n_params && i < SP_PROTO_MAX_PARAMS; i++) {
        snprintf(r->param_names[i], sizeof r->param_names[i], "%s", t->params[i].name);
        r->params[i] = res->params[i];
    }
    r->n_boxes = res->n_boxes;
    for (int i = 0; t && i < res->n_boxes && i < SP_PROTO_MAX_BOXES; i++) {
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
    snprintf(r->models.version, sizeof r->models.version, "%s", from->models_version);
    r->models.generation = from->models_generation;
    r->queue_ms = from->queue_ms;
    r->classify_ms = 1e3 * res->seconds.classify;
    r->fit_ms = 1e3 * res->seconds.fit;
    r->retrieve_ms = 1e3 * res->seconds.retrieve;
    r->deform_ms = 1e3 * res->seconds.deform;
    r->label_ms = 1e3 * res->seconds.label;
    r->total_ms = from->queue_ms + 1e3 * res->seconds.total;
    copy_frame_and_confidence(res, r);
    if (labels) {
        if (!(r->point_labels = malloc(4 * n_points + 4)))
            goto nomem;
        for (size_t i = 0; i < n_points; i++)
            r->point_labels[i] = res->point_labels[i];
    }
    if (parts) {
        if (!(r->point_parts = malloc(4 * n_points + 4)))
            goto nomem;
        for (size_t i = 0; i < n_points; i++)
            r->point_parts[i] = res->point_parts[i];
    }
    if (mesh && res->mesh.n_faces) {
        /* the reply owns copies: the result's mesh goes with the result */
        r->has_mesh = 1;
        r->n_vertices = res->mesh.n_vertices;
        r->n_faces = res->mesh.n_faces;
        r->vertices = malloc(12 * r->n_vertices + 4);
        r->faces = malloc(12 * r->n_faces + 4);
        r->face_labels = malloc(4 * r->n_faces + 4);
        if (!r->vertices || !r->faces || !r->face_labels)
            goto nomem;
        memcpy(r->vertices, res->mesh.v, 12 * r->n_vertices);
        memcpy(r->faces, res->mesh.f, 12 * r->n_faces);
        memcpy(r->face_labels, res->mesh.face_label, 4 * r->n_faces);
    }
    return 0;
nomem:
    sp_parse_reply_free(r);
    return sp_fail(err, SP_ENOMEM, "no memory for the reply's labels and mesh");
}

void sp_parse_reply_free(sp_proto_parse_reply *r)
{
    free(r->point_labels);
    free(r->point_parts);
    free(r->vertices);
    free(r->faces);
    free(r->face_labels);
    r->point_parts = NULL;
    r->point_labels = NULL;
    r->vertices = NULL;
    r->faces = NULL;
    r->face_labels = NULL;
}

int sp_scene_reply_fill(const sp_scene_result *res, size_t n_points, int mesh,
                        const sp_reply_origin *from, double total_ms, sp_proto_scene_reply *r,
                        sp_error *err)
{
    memset(r, 0, sizeof *r);
    r->n_points = n_points;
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
    if (!r->objects)
        return sp_fail(err, SP_ENOMEM, "no memory for the scene reply");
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
        /* the fitted boxes (canonical object frame; to_scene takes them into the frame) */
        o->n_boxes = ob->result.n_boxes < SP_PROTO_MAX_BOXES ? ob->result.n_boxes
                                                             : SP_PROTO_MAX_BOXES;
        for (int i = 0; i < o->n_boxes; i++) {
            snprintf(o->boxes[i].label, sizeof o->boxes[i].label, "%s",
                     ob->result.box_labels[i]);
            memcpy(o->boxes[i].centre, ob->result.boxes[i].c, sizeof o->boxes[i].centre);
            memcpy(o->boxes[i].size, ob->result.boxes[i].s, sizeof o->boxes[i].size);
        }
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
    r->has_mesh = mesh;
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
    snprintf(r->models.version, sizeof r->models.version, "%s", from->models_version);
    r->models.generation = from->models_generation;
    r->queue_ms = from->queue_ms;
    r->total_ms = total_ms;
    return 0;
}

void sp_scene_reply_free(sp_proto_scene_reply *r)
{
    free(r->objects);
    r->objects = NULL;
}
