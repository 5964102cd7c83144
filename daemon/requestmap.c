/* requestmap.c - a request as core's inputs and options (requestmap.h). */
#include "requestmap.h"

#include <stdio.h>
#include <string.h>

void sp_request_fit_options(const sp_proto_request *req, sp_fit_options *opt)
{
    sp_fit_options_default(opt);
    opt->seed = req->fit.seed;
    opt->starts = req->fit.starts;
    opt->restarts = req->fit.restarts;
    opt->max_evals = req->fit.max_evals;
    if (req->fit.max_points)
        opt->max_points = (size_t)req->fit.max_points;
}

void sp_request_parse_input(const sp_proto_request *req, sp_scan_input *scan,
                            sp_parse_options *po)
{
    *scan = (sp_scan_input){.xyz = req->xyz, .n = req->n_points,
                            .family = req->family[0] ? req->family : NULL};
    if (req->pose.kind == SP_PROTO_POSE_MATRIX) {
        sp_pose_from_matrix(req->pose.matrix, scan->pose); /* scan -> canonical */
        scan->has_pose = 1;
    } else if (req->pose.kind == SP_PROTO_POSE_BOX) {
        sp_pose_from_box(req->pose.centre, req->pose.size, req->pose.yaw, scan->pose);
        scan->has_pose = 1;
    }
    if (req->has_sensor_origin) {
        memcpy(scan->sensor, req->sensor_origin, sizeof scan->sensor);
        scan->has_sensor = 1;
    }
    sp_parse_options_default(po);
    if (req->parse.top_k)
        po->top_k = req->parse.top_k;
    po->seed = req->parse.seed;
    if (req->parse.max_points)
        po->max_points = (size_t)req->parse.max_points;
    po->want_mesh = req->parse.mesh;
    po->unscaled = req->parse.unscaled;
    /* issue 13: the frame and unit (an up asks for the rest of the frame to be found) */
    if (req->has_up) {
        memcpy(scan->up, req->up, sizeof scan->up);
        scan->has_up = 1;
        po->frame = SP_FRAME_AUTO;
    }
    if (req->parse.frame[0])
        sp_frame_mode_parse(req->parse.frame, &po->frame, NULL); /* checked by the decoder */
    if (req->parse.units[0])
        sp_units_parse(req->parse.units, &po->units, NULL);
}

void sp_request_scene_input(const sp_proto_request *req, sp_scene_box *boxes,
                            sp_scene_input *si, sp_scene_options *so)
{
    for (int k = 0; k < req->n_boxes; k++) {
        memcpy(boxes[k].centre, req->boxes[k].centre, sizeof boxes[k].centre);
        memcpy(boxes[k].size, req->boxes[k].size, sizeof boxes[k].size);
        boxes[k].yaw = req->boxes[k].yaw;
        snprintf(boxes[k].family, sizeof boxes[k].family, "%s", req->boxes[k].family);
    }
    *si = (sp_scene_input){.xyz = req->xyz, .n = req->n_points, .width = req->width,
                           .height = req->height, .has_up = req->has_up, .boxes = boxes,
                           .n_boxes = req->n_boxes};
    memcpy(si->up, req->up, sizeof si->up);
    sp_scene_options_default(so);
    so->parse.top_k = req->scene.top_k;
    so->parse.seed = req->scene.seed;
    if (req->scene.max_points)
        so->parse.max_points = (size_t)req->scene.max_points;
    so->parse.want_mesh = req->scene.mesh || req->scene.complete;
    so->yaw_unknown = req->scene.yaw_unknown;
    so->yaw_hypotheses = req->scene.yaw_hypotheses;
    so->complete = req->scene.complete;
}
