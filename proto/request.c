/* request.c - requests: decode and validate (strict), encode (PROTOCOL.md section 3). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "proto.h"
#include "protojson.h"

#define TWO_PI 6.283185307179586

void sp_proto_request_init(sp_proto_request *r, int type, const char *job)
{
    memset(r, 0, sizeof *r);
    r->type = type;
    if (job)
        snprintf(r->job, sizeof r->job, "%s", job);
    r->fit.seed = 1;
    r->fit.starts = 4;
    r->parse.top_k = 3;
    r->parse.seed = 1;
    r->parse.mesh = 1;
    r->parse.labels = 1;
    r->scene.seed = 1;
    r->scene.top_k = 3;
    r->scene.mesh = 1;
    r->scene.yaw_hypotheses = 4;
}

void sp_proto_request_clear(sp_proto_request *r)
{
    free(r->xyz);
    r->xyz = NULL;
    r->n_points = 0;
}

/* ------------------------------------------------------------------ decoding */

static const char *const fields_ping[] = {"v", "type", "job", NULL};
static const char *const fields_cancel[] = {"v", "type", "job", "target", NULL};
static const char *const fields_fit[] = {"v",       "type",        "job", "template", "points",
                                         "options", "deadline_ms", NULL};
static const char *const fields_parse[] = {"v",    "type",          "job",     "points", "family",
                                           "pose", "sensor_origin", "options", "deadline_ms",
                                           "up", NULL};
static const char *const fields_fit_options[] = {"seed", "starts", "restarts", "max_evals",
                                                 "max_points", NULL};
static const char *const fields_parse_options[] = {"top_k", "seed",   "max_points", "mesh",
                                                   "labels", "unscaled", "parts", "units", "frame",
                                                   NULL};
static const char *const fields_pose[] = {"matrix", "box", NULL};
static const char *const fields_scene[] = {"v", "type", "job", "points", "width", "height",
                                           "boxes", "up", "options", "deadline_ms", NULL};
static const char *const fields_scene_box[] = {"centre", "size", "yaw", "family", NULL};
static const char *const fields_scene_options[] = {"yaw_unknown", "yaw_hypotheses", "complete",
                                                   "seed", "top_k", "max_points", "mesh", NULL};
static const char *const fields_box[] = {"centre", "size", "yaw", NULL};

static int decode_points_count(const cJSON *root, const sp_proto_limits *lim, size_t *n,
                               sp_proto_error *err)
{
    size_t max = lim && lim->max_points ? lim->max_points : SP_PROTO_DEFAULT_MAX_POINTS;
    double d;
    int rc = pj_integer(root, "", "points", 1, -SP_PROTO_MAX_SEED, SP_PROTO_MAX_SEED, &d, NULL, err);
    if (rc)
        return rc;
    if (d < SP_PROTO_MIN_POINTS)
        return sp_proto_fail(err, SP_PROTO_TOO_FEW_POINTS, "points: %.0f, at least %d needed", d,
                             SP_PROTO_MIN_POINTS);
    if (d > (double)max)
        return sp_proto_fail(err, SP_PROTO_TOO_MANY_POINTS, "points: %.0f, limit %zu", d, max);
    *n = (size_t)d;
    return 0;
}

/* deadline_ms (fit, parse and scene): 1 .. the daemon's maximum. */
static int decode_deadline(const cJSON *root, const sp_proto_limits *lim, sp_proto_request *r,
                           sp_proto_error *err)
{
    long max = lim && lim->max_deadline_ms > 0 ? lim->max_deadline_ms : SP_PROTO_MAX_DEADLINE_MS;
    double d = 0;
    int has = 0;
    int rc = pj_integer(root, "", "deadline_ms", 0, 1, (double)SP_PROTO_MAX_DEADLINE_MS, &d, &has,
                        err);
    if (rc)
        return rc;
    if (has && d > (double)max)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "deadline_ms: %.0f, over this daemon's "
                             "limit of %ld ms (max_deadline_s)", d, max);
    r->deadline_ms = has ? (long)d : 0;
    return 0;
}

static int decode_fit(const cJSON *root, const sp_proto_limits *lim, sp_proto_request *r,
                      sp_proto_error *err)
{
    int rc;
    if ((rc = pj_string(root, "", "template", 1, r->template_name, sizeof r->template_name,
                        pj_name_char, NULL, err)) ||
        (rc = decode_points_count(root, lim, &r->n_points, err)))
        return rc;
    const cJSON *o;
    if ((rc = pj_object(root, "", "options", 0, &o, err)))
        return rc;
    if (!o)
        return 0;
    if ((rc = pj_fields(o, "options", fields_fit_options, 0, err)))
        return rc;
    double seed = (double)r->fit.seed, starts = r->fit.starts, restarts = r->fit.restarts;
    double evals = (double)r->fit.max_evals, mp = r->fit.max_points;
    if ((rc = pj_integer(o, "options", "seed", 0, 0, SP_PROTO_MAX_SEED, &seed, NULL, err)) ||
        (rc = pj_integer(o, "options", "starts", 0, 1, SP_PROTO_MAX_FIT_STARTS, &starts, NULL,
                         err)) ||
        (rc = pj_integer(o, "options", "restarts", 0, 0, SP_PROTO_MAX_FIT_RESTARTS, &restarts,
                         NULL, err)) ||
        (rc = pj_integer(o, "options", "max_evals", 0, 0, (double)SP_PROTO_MAX_FIT_EVALS, &evals,
                         NULL, err)) ||
        (rc = pj_integer(o, "options", "max_points", 0, 0, SP_PROTO_MAX_FIT_POINTS, &mp, NULL,
                         err)))
        return rc;
    r->fit.seed = (uint64_t)seed;
    r->fit.starts = (int)starts;
    r->fit.restarts = (int)restarts;
    r->fit.max_evals = (long)evals;
    r->fit.max_points = (int)mp;
    return 0;
}

/* A rigid transform: R^T R within 1e-3 of I, det R > 0, last row 0 0 0 1. */
static int check_rigid(const double *m, sp_proto_error *err)
{
    if (m[12] != 0 || m[13] != 0 || m[14] != 0 || m[15] != 1)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD,
                             "pose.matrix: last row is %g %g %g %g, expected 0 0 0 1", m[12],
                             m[13], m[14], m[15]);
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++) {
            double dot = 0;
            for (int k = 0; k < 3; k++)
                dot += m[4 * k + i] * m[4 * k + j];
            if (fabs(dot - (i == j)) > 1e-3)
                return sp_proto_fail(err, SP_PROTO_BAD_FIELD,
                                     "pose.matrix: rotation is not orthonormal (column %d . "
                                     "column %d = %g)", i, j, dot);
        }
    double det = m[0] * (m[5] * m[10] - m[6] * m[9]) - m[1] * (m[4] * m[10] - m[6] * m[8]) +
                 m[2] * (m[4] * m[9] - m[5] * m[8]);
    if (det <= 0)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD,
                             "pose.matrix: determinant %g, a rotation has +1 (a mirror is not a pose)",
                             det);
    return 0;
}

/* A yaw (radians, PROTOCOL.md section 3): read over a wide range, then checked against one
 * turn either way, so that a value in degrees is refused with the unit and its radians. */
static int yaw_field(const cJSON *obj, const char *where, int required, double *yaw,
                     sp_proto_error *err)
{
    int rc = pj_number(obj, where, "yaw", required, -1e9, 1e9, yaw, NULL, err);
    if (rc)
        return rc;
    if (*yaw < -TWO_PI || *yaw > TWO_PI)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s.yaw: %g is outside -6.2832 .. 6.2832 "
                             "(radians; %g degrees would be %.4f)", where, *yaw, *yaw,
                             *yaw * TWO_PI / 360.0);
    return 0;
}

static int decode_pose(const cJSON *root, sp_proto_request *r, sp_proto_error *err)
{
    const cJSON *p;
    int rc = pj_object(root, "", "pose", 0, &p, err);
    if (rc || !p)
        return rc;
    if ((rc = pj_fields(p, "pose", fields_pose, 0, err)))
        return rc;
    int has_m = cJSON_GetObjectItemCaseSensitive(p, "matrix") != NULL;
    int has_b = cJSON_GetObjectItemCaseSensitive(p, "box") != NULL;
    if (has_m && has_b)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "pose: give matrix or box, not both");
    if (!has_m && !has_b)
        return sp_proto_fail(err, SP_PROTO_MISSING_FIELD, "missing field pose.matrix or pose.box");
    if (has_m) {
        if ((rc = pj_numbers(p, "pose", "matrix", 1, 16, -1e9, 1e9, r->pose.matrix, NULL, err)) ||
            (rc = check_rigid(r->pose.matrix, err)))
            return rc;
        r->pose.kind = SP_PROTO_POSE_MATRIX;
        return 0;
    }
    const cJSON *b;
    if ((rc = pj_object(p, "pose", "box", 1, &b, err)) ||
        (rc = pj_fields(b, "pose.box", fields_box, 0, err)))
        return rc;
    double c[3], s[3], yaw;
    if ((rc = pj_numbers(b, "pose.box", "centre", 1, 3, -1e9, 1e9, c, NULL, err)) ||
        (rc = pj_numbers(b, "pose.box", "size", 1, 3, 0, 1e9, s, NULL, err)) ||
        (rc = yaw_field(b, "pose.box", 1, &yaw, err)))
        return rc;
    for (int i = 0; i < 3; i++) {
        if (!(s[i] > 0))
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "pose.box.size[%d]: %g, must be > 0", i,
                                 s[i]);
        r->pose.centre[i] = (float)c[i];
        r->pose.size[i] = (float)s[i];
    }
    r->pose.yaw = (float)yaw;
    r->pose.kind = SP_PROTO_POSE_BOX;
    return 0;
}

static int decode_parse(const cJSON *root, const sp_proto_limits *lim, sp_proto_request *r,
                        sp_proto_error *err)
{
    int rc;
    if ((rc = decode_points_count(root, lim, &r->n_points, err)) ||
        (rc = pj_string(root, "", "family", 0, r->family, sizeof r->family, pj_name_char, NULL,
                        err)) ||
        (rc = decode_pose(root, r, err)))
        return rc;
    double o3[3];
    int has;
    if ((rc = pj_numbers(root, "", "sensor_origin", 0, 3, -1e9, 1e9, o3, &has, err)))
        return rc;
    if (has) {
        r->has_sensor_origin = 1;
        for (int i = 0; i < 3; i++)
            r->sensor_origin[i] = (float)o3[i];
    }
    /* the scan's up (issue 13): a direction, any length but not zero */
    if ((rc = pj_numbers(root, "", "up", 0, 3, -1e9, 1e9, o3, &has, err)))
        return rc;
    if (has) {
        if (!(o3[0] * o3[0] + o3[1] * o3[1] + o3[2] * o3[2] > 1e-12))
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "up: a zero vector has no direction");
        r->has_up = 1;
        for (int i = 0; i < 3; i++)
            r->up[i] = (float)o3[i];
    }
    const cJSON *o;
    if ((rc = pj_object(root, "", "options", 0, &o, err)))
        return rc;
    if (!o)
        return 0;
    if ((rc = pj_fields(o, "options", fields_parse_options, 0, err)))
        return rc;
    double top_k = r->parse.top_k, seed = (double)r->parse.seed, mp = r->parse.max_points;
    if ((rc = pj_integer(o, "options", "top_k", 0, 1, SP_PROTO_MAX_TOP_K, &top_k, NULL, err)) ||
        (rc = pj_integer(o, "options", "seed", 0, 0, SP_PROTO_MAX_SEED, &seed, NULL, err)) ||
        (rc = pj_integer(o, "options", "max_points", 0, 0, SP_PROTO_MAX_FIT_POINTS, &mp, NULL,
                         err)) ||
        (rc = pj_bool(o, "options", "mesh", 0, &r->parse.mesh, NULL, err)) ||
        (rc = pj_bool(o, "options", "labels", 0, &r->parse.labels, NULL, err)) ||
        (rc = pj_bool(o, "options", "unscaled", 0, &r->parse.unscaled, NULL, err)) ||
        (rc = pj_bool(o, "options", "parts", 0, &r->parse.parts, NULL, err)) ||
        (rc = pj_string(o, "options", "units", 0, r->parse.units, sizeof r->parse.units, NULL,
                        NULL, err)) ||
        (rc = pj_string(o, "options", "frame", 0, r->parse.frame, sizeof r->parse.frame, NULL,
                        NULL, err)))
        return rc;
    if (r->parse.units[0] && strcmp(r->parse.units, "m") && strcmp(r->parse.units, "cm") &&
        strcmp(r->parse.units, "mm") && strcmp(r->parse.units, "auto"))
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD,
                             "options.units: \"%s\", must be m, cm, mm or auto", r->parse.units);
    if (r->parse.frame[0] && strcmp(r->parse.frame, "auto") && strcmp(r->parse.frame, "canonical"))
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD,
                             "options.frame: \"%s\", must be auto or canonical", r->parse.frame);
    r->parse.top_k = (int)top_k;
    r->parse.seed = (uint64_t)seed;
    r->parse.max_points = (int)mp;
    return 0;
}

/* scene: a frame and its boxes (PROTOCOL.md, scene). */
static int decode_scene(const cJSON *root, const sp_proto_limits *lim, sp_proto_request *r,
                        sp_proto_error *err)
{
    int rc;
    if ((rc = decode_points_count(root, lim, &r->n_points, err)))
        return rc;
    double w = 0, h = 0;
    int has_w, has_h;
    if ((rc = pj_integer(root, "", "width", 0, 1, 1e6, &w, &has_w, err)) ||
        (rc = pj_integer(root, "", "height", 0, 1, 1e6, &h, &has_h, err)))
        return rc;
    if (has_w != has_h)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "width and height: give both or neither");
    if (has_w && w * h != (double)r->n_points)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "width x height: %.0f x %.0f is not the %zu "
                             "points", w, h, r->n_points);
    r->width = (uint32_t)w;
    r->height = (uint32_t)h;
    const cJSON *boxes;
    if ((rc = pj_array(root, "", "boxes", 1, 1 << 20, &boxes, &r->n_boxes, err)))
        return rc;
    if (r->n_boxes > SP_PROTO_MAX_SCENE_BOXES)
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "boxes: %d boxes, limit %d per scene "
                             "(send the rest as another scene)", r->n_boxes,
                             SP_PROTO_MAX_SCENE_BOXES);
    int i = 0;
    for (const cJSON *b = boxes->child; b; b = b->next, i++) {
        char where[24];
        snprintf(where, sizeof where, "boxes[%d]", i);
        if (!cJSON_IsObject(b))
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s: expected an object", where);
        if ((rc = pj_fields(b, where, fields_scene_box, 0, err)))
            return rc;
        double c[3], sz[3], yaw = 0;
        sp_proto_scene_box *x = &r->boxes[i];
        if ((rc = pj_numbers(b, where, "centre", 1, 3, -1e9, 1e9, c, NULL, err)) ||
            (rc = pj_numbers(b, where, "size", 1, 3, 0, 1e9, sz, NULL, err)) ||
            (rc = yaw_field(b, where, 0, &yaw, err)) ||
            (rc = pj_string(b, where, "family", 0, x->family, sizeof x->family, pj_name_char, NULL,
                            err)))
            return rc;
        for (int k = 0; k < 3; k++) {
            if (!(sz[k] > 0))
                return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "%s.size[%d]: %g, must be > 0", where,
                                     k, sz[k]);
            x->centre[k] = (float)c[k];
            x->size[k] = (float)sz[k];
        }
        x->yaw = (float)yaw;
    }
    double up[3];
    if ((rc = pj_numbers(root, "", "up", 0, 3, -1e9, 1e9, up, &r->has_up, err)))
        return rc;
    if (r->has_up) {
        if (up[0] * up[0] + up[1] * up[1] + up[2] * up[2] < 1e-12)
            return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "up: the zero vector is not a direction");
        for (int k = 0; k < 3; k++)
            r->up[k] = (float)up[k];
    }
    const cJSON *o;
    if ((rc = pj_object(root, "", "options", 0, &o, err)))
        return rc;
    if (!o)
        return 0;
    if ((rc = pj_fields(o, "options", fields_scene_options, 0, err)))
        return rc;
    double hyp = r->scene.yaw_hypotheses, seed = (double)r->scene.seed, top_k = r->scene.top_k,
           mp = r->scene.max_points;
    if ((rc = pj_bool(o, "options", "yaw_unknown", 0, &r->scene.yaw_unknown, NULL, err)) ||
        (rc = pj_integer(o, "options", "yaw_hypotheses", 0, 1, SP_PROTO_MAX_SCENE_HYPOTHESES, &hyp,
                         NULL, err)) ||
        (rc = pj_bool(o, "options", "complete", 0, &r->scene.complete, NULL, err)) ||
        (rc = pj_integer(o, "options", "seed", 0, 0, SP_PROTO_MAX_SEED, &seed, NULL, err)) ||
        (rc = pj_integer(o, "options", "top_k", 0, 1, SP_PROTO_MAX_TOP_K, &top_k, NULL, err)) ||
        (rc = pj_integer(o, "options", "max_points", 0, 0, SP_PROTO_MAX_FIT_POINTS, &mp, NULL,
                         err)) ||
        (rc = pj_bool(o, "options", "mesh", 0, &r->scene.mesh, NULL, err)))
        return rc;
    r->scene.yaw_hypotheses = (int)hyp;
    r->scene.seed = (uint64_t)seed;
    r->scene.top_k = (int)top_k;
    r->scene.max_points = (int)mp;
    return 0;
}

static int decode_payload(const sp_proto_frame *frames, int n, sp_proto_request *r,
                          sp_proto_error *err)
{
    int want = (r->type == SP_PROTO_T_FIT || r->type == SP_PROTO_T_PARSE ||
                r->type == SP_PROTO_T_SCENE) ? 1 : 0;
    if (n - 1 != want)
        return sp_proto_fail(err, SP_PROTO_BAD_FRAMES, "%s: %d payload frame%s, expected %d",
                             sp_proto_type_name(r->type), n - 1, n - 1 == 1 ? "" : "s", want);
    if (!want)
        return 0;
    size_t expect = 12 * r->n_points;
    if (frames[1].size != expect)
        return sp_proto_fail(err, SP_PROTO_SIZE_MISMATCH,
                             "frame 1: %zu bytes, expected %zu (%zu points x 12)", frames[1].size,
                             expect, r->n_points);
    r->xyz = malloc(expect);
    if (!r->xyz)
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory for %zu points", r->n_points);
    pj_le32_read(r->xyz, frames[1].data, 3 * r->n_points);
    /* a scene's frame says "no depth" with NaN; infinity is never a coordinate */
    int nan_ok = r->type == SP_PROTO_T_SCENE;
    for (size_t i = 0; i < 3 * r->n_points; i++) {
        if (nan_ok ? isinf(r->xyz[i]) : !isfinite(r->xyz[i]))
            return sp_proto_fail(err, SP_PROTO_BAD_POINTS, "point %zu: coordinate %c is %s", i / 3,
                                 "xyz"[i % 3], isnan(r->xyz[i]) ? "NaN" : "infinite");
        if (fabs((double)r->xyz[i]) > SP_PROTO_MAX_COORD)
            return sp_proto_fail(err, SP_PROTO_BAD_POINTS, "point %zu: coordinate %c is %g, "
                                 "beyond +-%g m: the cloud's extent could not be represented in "
                                 "float after normalisation (its squared diagonal would "
                                 "overflow)", i / 3, "xyz"[i % 3], (double)r->xyz[i],
                                 SP_PROTO_MAX_COORD);
    }
    return 0;
}

int sp_proto_decode_request(const sp_proto_frame *frames, int n, const sp_proto_limits *lim,
                            sp_proto_request *out, sp_proto_error *err)
{
    sp_proto_request_init(out, SP_PROTO_T_NONE, NULL);
    if (n < 1)
        return sp_proto_fail(err, SP_PROTO_MALFORMED, "no header frame");
    if (n > SP_PROTO_MAX_FRAMES + 1)
        return sp_proto_fail(err, SP_PROTO_BAD_FRAMES, "%d frames, at most %d", n,
                             SP_PROTO_MAX_FRAMES + 1);
    cJSON *root;
    int rc = pj_parse_header(&frames[0], &root, err);
    if (rc)
        return rc;

    /* Read job and type first, quietly, so that any error reply can echo them. */
    const cJSON *j = cJSON_GetObjectItemCaseSensitive(root, "job");
    if (cJSON_IsString(j) && sp_proto_job_valid(j->valuestring))
        snprintf(out->job, sizeof out->job, "%s", j->valuestring);
    const cJSON *t = cJSON_GetObjectItemCaseSensitive(root, "type");
    int type = cJSON_IsString(t) ? sp_proto_type_parse(t->valuestring) : SP_PROTO_T_NONE;

    double v;
    char tname[16], job[SP_PROTO_JOB_MAX + 1];
    if ((rc = pj_integer(root, "", "v", 1, -SP_PROTO_MAX_SEED, SP_PROTO_MAX_SEED, &v, NULL, err)))
        goto fail;
    if (v != SP_PROTO_VERSION) {
        rc = sp_proto_fail(err, SP_PROTO_BAD_VERSION, "protocol version %.0f; this side speaks %d",
                           v, SP_PROTO_VERSION);
        goto fail;
    }
    out->type = type;
    if ((rc = pj_string(root, "", "type", 1, tname, sizeof tname, NULL, NULL, err)))
        goto fail;
    if (type == SP_PROTO_T_NONE) {
        rc = sp_proto_fail(err, SP_PROTO_UNKNOWN_TYPE,
                           "type \"%.15s\": expected ping, status, cancel, fit, parse or scene", tname);
        goto fail;
    }
    if ((rc = pj_string(root, "", "job", 1, job, sizeof job, sp_proto_job_char, NULL, err)))
        goto fail;
    const char *const *allowed = type == SP_PROTO_T_CANCEL ? fields_cancel
                                 : type == SP_PROTO_T_FIT  ? fields_fit
                                 : type == SP_PROTO_T_PARSE ? fields_parse
                                 : type == SP_PROTO_T_SCENE ? fields_scene
                                                            : fields_ping;
    if ((rc = pj_fields(root, "", allowed, 0, err)))
        goto fail;
    switch (type) {
    case SP_PROTO_T_CANCEL:
        rc = pj_string(root, "", "target", 1, out->target, sizeof out->target, sp_proto_job_char, NULL,
                       err);
        break;
    case SP_PROTO_T_FIT:
        if (!(rc = decode_fit(root, lim, out, err)))
            rc = decode_deadline(root, lim, out, err);
        break;
    case SP_PROTO_T_PARSE:
        if (!(rc = decode_parse(root, lim, out, err)))
            rc = decode_deadline(root, lim, out, err);
        break;
    case SP_PROTO_T_SCENE:
        if (!(rc = decode_scene(root, lim, out, err)))
            rc = decode_deadline(root, lim, out, err);
        break;
    default:
        break;
    }
    if (rc)
        goto fail;
    cJSON_Delete(root);
    root = NULL;
    if ((rc = decode_payload(frames, n, out, err)))
        goto fail;
    return 0;
fail:
    cJSON_Delete(root);
    sp_proto_request_clear(out);
    return rc;
}

void sp_proto_peek_request(const sp_proto_frame *header, char job[SP_PROTO_JOB_MAX + 1],
                           int *type)
{
    job[0] = '\0';
    *type = SP_PROTO_T_NONE;
    cJSON *root;
    sp_proto_error err;
    if (pj_parse_header(header, &root, &err))
        return;
    const cJSON *j = cJSON_GetObjectItemCaseSensitive(root, "job");
    if (cJSON_IsString(j) && sp_proto_job_valid(j->valuestring))
        snprintf(job, SP_PROTO_JOB_MAX + 1, "%s", j->valuestring);
    const cJSON *t = cJSON_GetObjectItemCaseSensitive(root, "type");
    if (cJSON_IsString(t))
        *type = sp_proto_type_parse(t->valuestring);
    cJSON_Delete(root);
}

/* ------------------------------------------------------------------ encoding */

static cJSON *encode_fit_options(const sp_proto_fit_options *o)
{
    cJSON *obj = cJSON_CreateObject();
    int bad = !obj;
    if (o->seed != 1)
        bad |= pj_add(obj, "seed", pj_num((double)o->seed));
    if (o->starts != 4)
        bad |= pj_add(obj, "starts", pj_num(o->starts));
    if (o->restarts)
        bad |= pj_add(obj, "restarts", pj_num(o->restarts));
    if (o->max_evals)
        bad |= pj_add(obj, "max_evals", pj_num((double)o->max_evals));
    if (o->max_points)
        bad |= pj_add(obj, "max_points", pj_num(o->max_points));
    if (bad) {
        cJSON_Delete(obj);
        return NULL;
    }
    return obj;
}

static cJSON *encode_parse_options(const sp_proto_parse_options *o)
{
    cJSON *obj = cJSON_CreateObject();
    int bad = !obj;
    if (o->top_k != 3)
        bad |= pj_add(obj, "top_k", pj_num(o->top_k));
    if (o->seed != 1)
        bad |= pj_add(obj, "seed", pj_num((double)o->seed));
    if (o->max_points)
        bad |= pj_add(obj, "max_points", pj_num(o->max_points));
    if (!o->mesh)
        bad |= pj_add(obj, "mesh", cJSON_CreateFalse());
    if (!o->labels)
        bad |= pj_add(obj, "labels", cJSON_CreateFalse());
    if (o->unscaled)
        bad |= pj_add(obj, "unscaled", cJSON_CreateTrue());
    if (o->parts)
        bad |= pj_add(obj, "parts", cJSON_CreateTrue());
    if (o->units[0])
        bad |= pj_add(obj, "units", cJSON_CreateString(o->units));
    if (o->frame[0])
        bad |= pj_add(obj, "frame", cJSON_CreateString(o->frame));
    if (bad) {
        cJSON_Delete(obj);
        return NULL;
    }
    return obj;
}

static cJSON *encode_pose(const sp_proto_pose *p)
{
    cJSON *obj = cJSON_CreateObject();
    int bad = !obj;
    if (p->kind == SP_PROTO_POSE_MATRIX) {
        bad |= pj_add(obj, "matrix", pj_doubles(p->matrix, 16));
    } else {
        cJSON *b = cJSON_CreateObject();
        bad |= !b;
        bad |= pj_add(b, "centre", pj_floats(p->centre, 3));
        bad |= pj_add(b, "size", pj_floats(p->size, 3));
        bad |= pj_add(b, "yaw", pj_float(p->yaw));
        bad |= pj_add(obj, "box", b);
    }
    if (bad) {
        cJSON_Delete(obj);
        return NULL;
    }
    return obj;
}

static cJSON *encode_scene_boxes(const sp_proto_request *r)
{
    cJSON *a = cJSON_CreateArray();
    for (int i = 0; a && i < r->n_boxes && i < SP_PROTO_MAX_SCENE_BOXES; i++) {
        const sp_proto_scene_box *b = &r->boxes[i];
        cJSON *o = cJSON_CreateObject();
        int bad = !o;
        bad |= pj_add(o, "centre", pj_floats(b->centre, 3));
        bad |= pj_add(o, "size", pj_floats(b->size, 3));
        if (b->yaw != 0)
            bad |= pj_add(o, "yaw", pj_float(b->yaw));
        if (b->family[0])
            bad |= pj_add(o, "family", cJSON_CreateString(b->family));
        if (bad || !cJSON_AddItemToArray(a, o)) {
            cJSON_Delete(o);
            cJSON_Delete(a);
            return NULL;
        }
    }
    return a;
}

static cJSON *encode_scene_options(const sp_proto_scene_options *o)
{
    cJSON *obj = cJSON_CreateObject();
    int bad = !obj;
    if (o->yaw_unknown)
        bad |= pj_add(obj, "yaw_unknown", cJSON_CreateTrue());
    if (o->yaw_hypotheses != 4)
        bad |= pj_add(obj, "yaw_hypotheses", pj_num(o->yaw_hypotheses));
    if (o->complete)
        bad |= pj_add(obj, "complete", cJSON_CreateTrue());
    if (o->seed != 1)
        bad |= pj_add(obj, "seed", pj_num((double)o->seed));
    if (o->top_k != 3)
        bad |= pj_add(obj, "top_k", pj_num(o->top_k));
    if (o->max_points)
        bad |= pj_add(obj, "max_points", pj_num(o->max_points));
    if (!o->mesh)
        bad |= pj_add(obj, "mesh", cJSON_CreateFalse());
    if (bad) {
        cJSON_Delete(obj);
        return NULL;
    }
    return obj;
}

/* Adds an object member only when it has members (so that defaults stay out). */
static int add_nonempty(cJSON *root, const char *name, cJSON *obj)
{
    if (!obj)
        return -1;
    if (!obj->child) {
        cJSON_Delete(obj);
        return 0;
    }
    return pj_add(root, name, obj);
}

int sp_proto_encode_request(const sp_proto_request *r, sp_proto_msg *out, sp_proto_error *err)
{
    sp_proto_msg_clear(out);
    if (r->type < SP_PROTO_T_PING || r->type > SP_PROTO_T_SCENE)
        return sp_proto_fail(err, SP_PROTO_UNKNOWN_TYPE, "request type %d", r->type);
    if (!sp_proto_job_valid(r->job))
        return sp_proto_fail(err, SP_PROTO_BAD_FIELD, "job: \"%.70s\" is not a job id (1 to %d of "
                             "A-Z a-z 0-9 . _ : -)", r->job, SP_PROTO_JOB_MAX);
    int points = r->type == SP_PROTO_T_FIT || r->type == SP_PROTO_T_PARSE ||
                 r->type == SP_PROTO_T_SCENE;
    if (points && !r->xyz && r->n_points)
        return sp_proto_fail(err, SP_PROTO_BAD_POINTS, "no point array for %zu points",
                             r->n_points);
    cJSON *root = cJSON_CreateObject();
    int bad = !root;
    bad |= pj_add(root, "v", pj_num(SP_PROTO_VERSION));
    bad |= pj_add(root, "type", cJSON_CreateString(sp_proto_type_name(r->type)));
    bad |= pj_add(root, "job", cJSON_CreateString(r->job));
    switch (r->type) {
    case SP_PROTO_T_CANCEL:
        bad |= pj_add(root, "target", cJSON_CreateString(r->target));
        break;
    case SP_PROTO_T_FIT:
        bad |= pj_add(root, "template", cJSON_CreateString(r->template_name));
        bad |= pj_add(root, "points", pj_num((double)r->n_points));
        bad |= add_nonempty(root, "options", encode_fit_options(&r->fit));
        if (r->deadline_ms)
            bad |= pj_add(root, "deadline_ms", pj_num((double)r->deadline_ms));
        break;
    case SP_PROTO_T_PARSE:
        bad |= pj_add(root, "points", pj_num((double)r->n_points));
        if (r->family[0])
            bad |= pj_add(root, "family", cJSON_CreateString(r->family));
        if (r->pose.kind != SP_PROTO_POSE_NONE)
            bad |= pj_add(root, "pose", encode_pose(&r->pose));
        if (r->has_sensor_origin)
            bad |= pj_add(root, "sensor_origin", pj_floats(r->sensor_origin, 3));
        if (r->has_up)
            bad |= pj_add(root, "up", pj_floats(r->up, 3));
        bad |= add_nonempty(root, "options", encode_parse_options(&r->parse));
        if (r->deadline_ms)
            bad |= pj_add(root, "deadline_ms", pj_num((double)r->deadline_ms));
        break;
    case SP_PROTO_T_SCENE:
        bad |= pj_add(root, "points", pj_num((double)r->n_points));
        if (r->width) {
            bad |= pj_add(root, "width", pj_num(r->width));
            bad |= pj_add(root, "height", pj_num(r->height));
        }
        bad |= pj_add(root, "boxes", encode_scene_boxes(r));
        if (r->has_up)
            bad |= pj_add(root, "up", pj_floats(r->up, 3));
        bad |= add_nonempty(root, "options", encode_scene_options(&r->scene));
        if (r->deadline_ms)
            bad |= pj_add(root, "deadline_ms", pj_num((double)r->deadline_ms));
        break;
    default:
        break;
    }
    if (bad) {
        cJSON_Delete(root);
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory to encode the request");
    }
    int rc = pj_finish(root, out, err);
    if (rc)
        return rc;
    if (points) {
        void *payload = malloc(12 * r->n_points + 1);
        if (!payload || sp_proto_msg_take(out, payload, 12 * r->n_points)) {
            sp_proto_msg_clear(out);
            return sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory for %zu points", r->n_points);
        }
        pj_le32_write(payload, r->xyz, 3 * r->n_points);
    }
    /* The decoder is the one statement of the rules: what it refuses is not sent. */
    sp_proto_limits lim = {.max_points = (size_t)1 << 40};
    sp_proto_request check;
    rc = sp_proto_decode_request(out->f, out->n, &lim, &check, err);
    sp_proto_request_clear(&check);
    if (rc)
        sp_proto_msg_clear(out);
    return rc;
}

int sp_proto_request_check(const sp_proto_request *r, sp_proto_error *err)
{
    sp_proto_msg m = {0};
    int rc = sp_proto_encode_request(r, &m, err); /* decodes what it encoded */
    sp_proto_msg_clear(&m);
    return rc;
}
