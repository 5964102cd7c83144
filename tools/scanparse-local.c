/* scanparse-local - the whole method on one scan file, without a daemon.
 *
 *   scanparse-local parse FILE [--out DIR] [--models DIR] [--collection DIR]
 *                   [--family F] [--pose-box cx,cy,cz,sx,sy,sz,yaw] [--pose-matrix M]
 *                   [--sensor-origin x,y,z] [--seed S] [--top-k K] [--max-points N]
 *                   [--no-mesh] [--unscaled]
 *
 * The options are the client's (scanparse parse), with the same units (metres, yaw in
 * radians about +Y) and the same checks: they are gathered into the protocol request the
 * client would send and checked by the protocol's own decoder (sp_proto_request_check),
 * so this tool refuses exactly what the daemon refuses. --box and --sensor are the older
 * spellings of --pose-box and --sensor-origin. Without a pose the points are taken to be
 * in the canonical frame already. --unscaled: the file is not in metres (PCN's demo scans
 * are normalised), so size is no evidence. Writes DIR/template.json, points.ply, mesh.obj,
 * mesh.ply and mesh.glb and prints a summary; `scanparse render DIR` draws them.
 *
 *   scanparse-local scene FILE --boxes BOXES.json [--out DIR] [--models DIR]
 *                   [--collection DIR] [--up x,y,z] [--yaw-unknown] [--complete]
 *                   [--seed S] [--threads N]
 *
 * A whole sensor frame (core/scene.h) with the boxes of core/scenefile.h, checked as the
 * daemon checks a scene request: writes DIR/scene.ply and scene.obj (the merged scene),
 * objects.json (per object), frame.ply (the frame's points coloured by object) and, with
 * --complete, completed.ply. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <errno.h>
#include <math.h>
#include <sys/stat.h>

#include <cJSON.h>

#include "pipeline.h"
#include "proto.h"
#include "scene.h"
#include "scenefile.h"
#include "pointio.h"
#include "results.h"

/* n finite numbers separated by commas, nothing else. */
static int parse_doubles(const char *s, double *out, int n)
{
    for (int i = 0; i < n; i++) {
        char *end;
        errno = 0;
        out[i] = strtod(s, &end);
        if (errno || end == s || !isfinite(out[i]))
            return -1;
        s = end;
        if (i + 1 < n) {
            if (*s != ',')
                return -1;
            s++;
        }
    }
    return *s ? -1 : 0;
}

static int parse_floats(const char *s, float *out, int n)
{
    double d[16];
    if (n > 16 || parse_doubles(s, d, n))
        return -1;
    for (int i = 0; i < n; i++)
        out[i] = (float)d[i];
    return 0;
}

/* An integer flag: the whole text, lo .. hi; prints why not. */
static int parse_int(const char *flag, const char *s, long long lo, long long hi, long long *out)
{
    char *end;
    errno = 0;
    long long v = strtoll(s, &end, 10);
    if (errno || end == s || *end || v < lo || v > hi) {
        fprintf(stderr, "scanparse-local: %s %s: expected an integer %lld .. %lld\n", flag, s, lo,
                hi);
        return -1;
    }
    *out = v;
    return 0;
}

/* A family name as the catalogue spells it (lower case): "Chair" is chair. */
static void family_name(const char *s, char *out, size_t cap)
{
    size_t i = 0;
    for (; s[i] && i + 1 < cap; i++)
        out[i] = (char)(s[i] >= 'A' && s[i] <= 'Z' ? s[i] - 'A' + 'a' : s[i]);
    out[i] = '\0';
}

static void usage(FILE *f)
{
    fprintf(f, "usage: scanparse-local parse FILE [--out DIR] [--models DIR] [--collection DIR]\n"
               "         [--family F] [--pose-box cx,cy,cz,sx,sy,sz,yaw] [--pose-matrix M]\n"
               "         [--sensor-origin x,y,z] [--seed S] [--top-k K] [--max-points N]\n"
               "         [--no-mesh] [--unscaled]\n"
               "       scanparse-local scene FILE --boxes BOXES.json [--out DIR] [--models DIR]\n"
               "         [--collection DIR] [--up x,y,z] [--yaw-unknown] [--complete] [--seed S]\n"
               "         [--threads N]\n"
               "\n"
               "The whole method on one scan file, without a daemon, with the options, units and\n"
               "checks of `scanparse parse` (what the daemon refuses, this refuses).\n"
               "FILE: .ply, .pcd, .xyz, .obj; points with NaN coordinates are dropped.\n"
               "  --out DIR         result folder (default result)\n"
               "  --models DIR      templates/, clusters.db, net.weights (default models)\n"
               "  --collection DIR  the collection's meshes (default build/collection)\n"
               "  --family F        a family hint (chair, table, ...; case does not matter)\n"
               "  --pose-box B      the object's box in the file's frame, +Y up: centre and size\n"
               "                    in metres, yaw in RADIANS about +Y (-6.2832 .. 6.2832;\n"
               "                    90 degrees is 1.5708). Also spelt --box.\n"
               "                    Default: the points are in the canonical frame\n"
               "  --pose-matrix M   16 numbers, row-major, a rigid object-to-file transform\n"
               "  --sensor-origin P the sensor's position x,y,z, for signed distance fields\n"
               "                    (also spelt --sensor)\n"
               "  --seed S          seed of the fits, 0 .. 2^53-1 (default 1)\n"
               "  --top-k K         clusters tried, 1 .. %d (default 3)\n"
               "  --max-points N    points fitted, 0 (the default budget) .. %d\n"
               "  --no-mesh         no retrieval and deformation\n"
               "  --unscaled        the file is not in metres: size is no evidence\n"
               "  --help            this text\n"
               "Writes DIR/template.json, points.ply, mesh.obj, mesh.ply and mesh.glb;\n"
               "`scanparse render DIR` draws them. Exit status: 0 done, 1 failed, 2 bad usage.\n"
               "\n"
               "scene: a whole sensor frame and its object boxes (core/scene.h, core/scenefile.h:\n"
               "\"yaw\" in radians or \"yaw_deg\" in degrees); writes DIR/objects.json, scene.ply,\n"
               "scene.obj, frame.ply [, completed.ply]. --threads N: objects at once, 0 (OpenMP's\n"
               "default) .. 1024.\n", SP_PROTO_MAX_TOP_K, SP_PROTO_MAX_FIT_POINTS);
}

static cJSON *vec3(const float *v)
{
    double d[3] = {v[0], v[1], v[2]};
    return cJSON_CreateDoubleArray(d, 3);
}

/* The scene's summary and each object's result as one JSON document (caller frees). */
static char *scene_json(const sp_scene_result *r, const sp_scene_boxes *bx)
{
    cJSON *root = cJSON_CreateObject();
    cJSON *up = cJSON_AddObjectToObject(root, "up");
    cJSON_AddItemToObject(up, "vector", vec3(r->up));
    cJSON_AddBoolToObject(up, "estimated", r->up_estimated);
    if (r->has_plane) {
        cJSON *pl = cJSON_AddObjectToObject(up, "support_plane");
        cJSON_AddItemToObject(pl, "normal", vec3(r->plane.normal));
        cJSON_AddNumberToObject(pl, "d", r->plane.d);
        cJSON_AddNumberToObject(pl, "inliers", (double)r->plane.inliers);
        cJSON_AddNumberToObject(pl, "sampled", (double)r->plane.sampled);
    }
    if (!isnan(r->up_disagreement_deg))
        cJSON_AddNumberToObject(up, "disagreement_deg", r->up_disagreement_deg);
    if (r->warning[0])
        cJSON_AddStringToObject(root, "warning", r->warning);
    cJSON_AddNumberToObject(root, "seconds", r->seconds);
    cJSON *objs = cJSON_AddArrayToObject(root, "objects");
    for (int k = 0; k < r->n_objects; k++) {
        const sp_scene_object *ob = &r->objects[k];
        cJSON *o = cJSON_CreateObject();
        cJSON_AddNumberToObject(o, "index", k);
        cJSON_AddStringToObject(o, "name", bx->names[k]);
        cJSON_AddStringToObject(o, "status", ob->code ? "error" : "ok");
        if (ob->code)
            cJSON_AddStringToObject(o, "error", ob->message);
        cJSON_AddNumberToObject(o, "points", (double)ob->n_points);
        cJSON_AddNumberToObject(o, "support_points", (double)ob->n_support);
        cJSON_AddNumberToObject(o, "yaw", ob->yaw);
        cJSON_AddNumberToObject(o, "yaw_deg", ob->yaw * 180 / 3.14159265358979);
        if (ob->n_hypotheses > 1) {
            cJSON *h = cJSON_AddArrayToObject(o, "yaw_hypotheses");
            for (int i = 0; i < ob->n_hypotheses; i++) {
                cJSON *x = cJSON_CreateObject();
                cJSON_AddNumberToObject(x, "yaw_deg", ob->hypothesis_yaw[i] * 180 / 3.14159265358979);
                if (isfinite(ob->hypothesis_score[i]))
                    cJSON_AddNumberToObject(x, "score", ob->hypothesis_score[i]);
                else
                    cJSON_AddNullToObject(x, "score");
                cJSON_AddItemToArray(h, x);
            }
        }
        if (!ob->code) {
            char *text = sp_results_json(&ob->result);
            cJSON *res = text ? cJSON_Parse(text) : NULL;
            free(text);
            if (res)
                cJSON_AddItemToObject(o, "result", res);
        }
        cJSON_AddItemToArray(objs, o);
    }
    char *text = cJSON_Print(root);
    cJSON_Delete(root);
    return text;
}

/* The scene as the client would send it, checked by the daemon's decoder: the same
 * refusals (a yaw of 90 radians, a negative size, too many boxes, a zero up). */
static int check_scene(const char *file, const char *boxes_path, const sp_scene_boxes *bx,
                       const sp_cloud_file *cf, int has_up, const float *up,
                       const sp_scene_options *so)
{
    sp_proto_request *req = malloc(sizeof *req);
    if (!req) {
        fprintf(stderr, "scanparse-local: no memory\n");
        return -1;
    }
    sp_proto_request_init(req, SP_PROTO_T_SCENE, "local");
    req->n_points = cf->n;
    req->xyz = cf->xyz; /* borrowed */
    if (cf->height > 1) {
        req->width = cf->width;
        req->height = cf->height;
    }
    req->n_boxes = bx->n;
    for (int k = 0; k < bx->n && k < SP_PROTO_MAX_SCENE_BOXES; k++) {
        memcpy(req->boxes[k].centre, bx->boxes[k].centre, sizeof req->boxes[k].centre);
        memcpy(req->boxes[k].size, bx->boxes[k].size, sizeof req->boxes[k].size);
        req->boxes[k].yaw = bx->boxes[k].yaw;
        snprintf(req->boxes[k].family, sizeof req->boxes[k].family, "%s", bx->boxes[k].family);
    }
    req->has_up = has_up || bx->has_up;
    memcpy(req->up, has_up ? up : bx->up, sizeof req->up);
    req->scene.yaw_unknown = so->yaw_unknown;
    req->scene.complete = so->complete;
    req->scene.seed = so->parse.seed;
    sp_proto_error perr;
    int rc = bx->n > SP_PROTO_MAX_SCENE_BOXES
                 ? sp_proto_fail(&perr, SP_PROTO_BAD_FIELD, "%d boxes, a scene takes at most %d",
                                 bx->n, SP_PROTO_MAX_SCENE_BOXES)
                 : sp_proto_request_check(req, &perr);
    req->xyz = NULL;
    free(req);
    if (rc)
        fprintf(stderr, "scanparse-local: %s with %s: %s: %s\n", file, boxes_path,
                sp_proto_code_name(perr.code), perr.msg);
    return rc ? -1 : 0;
}

static int run_scene(int argc, char **argv)
{
    const char *file = argv[2], *out = "scene", *models_dir = "models",
               *collection = "build/collection", *boxes_path = NULL;
    sp_scene_options so;
    sp_scene_options_default(&so);
    float up[3];
    int has_up = 0;
    for (int i = 3; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--yaw-unknown")) {
            so.yaw_unknown = 1;
            continue;
        }
        if (!strcmp(a, "--complete")) {
            so.complete = 1;
            continue;
        }
        if (!v) {
            fprintf(stderr, "scanparse-local: %s needs a value\n", a);
            return 2;
        }
        i++;
        if (!strcmp(a, "--out")) out = v;
        else if (!strcmp(a, "--models")) models_dir = v;
        else if (!strcmp(a, "--collection")) collection = v;
        else if (!strcmp(a, "--boxes")) boxes_path = v;
        else if (!strcmp(a, "--seed")) {
            long long n;
            if (parse_int(a, v, 0, (long long)SP_PROTO_MAX_SEED, &n))
                return 2;
            so.parse.seed = (uint64_t)n;
        } else if (!strcmp(a, "--threads")) {
            long long n;
            if (parse_int(a, v, 0, 1024, &n))
                return 2;
            so.threads = (int)n;
        } else if (!strcmp(a, "--up")) {
            if (parse_floats(v, up, 3)) {
                fprintf(stderr, "scanparse-local: --up wants x,y,z\n");
                return 2;
            }
            has_up = 1;
        } else {
            fprintf(stderr, "scanparse-local: unknown option %s\n", a);
            usage(stderr);
            return 2;
        }
    }
    if (!boxes_path) {
        fprintf(stderr, "scanparse-local: scene needs --boxes FILE\n");
        return 2;
    }
    sp_error err = {0};
    sp_scene_boxes *bx = malloc(sizeof *bx);
    sp_cloud_file cf = {0};
    sp_points_options po = {.keep_nan = 1};
    sp_models *m = NULL;
    sp_scene_result r;
    sp_scene_result_init(&r);
    int rc = 1;
    if (!bx) {
        fprintf(stderr, "scanparse-local: no memory\n");
        return 1;
    }
    if (sp_scene_boxes_read(boxes_path, bx, &err) || sp_points_read(file, &po, &cf, &err)) {
        fprintf(stderr, "scanparse-local: %s\n", err.msg);
        goto done;
    }
    if (check_scene(file, boxes_path, bx, &cf, has_up, up, &so)) {
        rc = 2;
        goto done;
    }
    if (!(m = sp_models_load(models_dir, collection, &err))) {
        fprintf(stderr, "scanparse-local: %s\n", err.msg);
        goto done;
    }
    sp_scene_input in = {.xyz = cf.xyz, .n = cf.n, .boxes = bx->boxes, .n_boxes = bx->n,
                         .has_up = has_up || bx->has_up};
    if (cf.height > 1) {
        in.width = cf.width;
        in.height = cf.height;
    }
    memcpy(in.up, has_up ? up : bx->up, sizeof in.up);
    if (sp_scene_parse(m, &in, &so, &r, &err)) {
        fprintf(stderr, "scanparse-local: %s: %s\n", file, err.msg);
        goto done;
    }
    if (mkdir(out, 0755) != 0 && errno != EEXIST) {
        fprintf(stderr, "scanparse-local: %s: %s\n", out, strerror(errno));
        goto done;
    }
    char path[1200];
    char *text = scene_json(&r, bx);
    snprintf(path, sizeof path, "%.1000s/objects.json", out);
    FILE *f = fopen(path, "w");
    if (!f || !text || fputs(text, f) < 0 || fclose(f) != 0) {
        fprintf(stderr, "scanparse-local: cannot write %s\n", path);
        free(text);
        goto done;
    }
    free(text);
    snprintf(path, sizeof path, "%.1000s/scene.ply", out);
    if (sp_scene_write_merged(path, cf.xyz, cf.rgb, cf.n, r.point_object, &r.mesh, r.face_object, &err))
        goto fail_write;
    snprintf(path, sizeof path, "%.1000s/scene.obj", out);
    if (sp_scene_write_merged(path, cf.xyz, cf.rgb, cf.n, r.point_object, &r.mesh, r.face_object, &err))
        goto fail_write;
    snprintf(path, sizeof path, "%.1000s/frame.ply", out);
    {
        /* the valid frame points, labelled by object (-1 background) */
        size_t nv = 0;
        float *v = malloc(3 * cf.n * sizeof *v + 12);
        int32_t *l = malloc(cf.n * sizeof *l + 4);
        for (size_t i = 0; v && l && i < cf.n; i++)
            if (r.point_object[i] != SP_SCENE_NO_DEPTH) {
                memcpy(v + 3 * nv, cf.xyz + 3 * i, 12);
                l[nv++] = r.point_object[i];
            }
        int wrc = v && l ? sp_points_write_ply(path, v, nv, l, NULL, NULL, 0, &err)
                         : sp_fail(&err, SP_ENOMEM, "no memory");
        free(v);
        free(l);
        if (wrc)
            goto fail_write;
    }
    if (so.complete) {
        snprintf(path, sizeof path, "%.1000s/completed.ply", out);
        if (sp_scene_write_completed(path, cf.xyz, cf.n, r.inferred_xyz, r.n_inferred, &err))
            goto fail_write;
    }
    printf("%s: %zu points (%zu without depth), up (%.3f %.3f %.3f) %s, %.2f s\n", file, cf.n,
           cf.n_nan, r.up[0], r.up[1], r.up[2], r.up_estimated ? "estimated" : "given", r.seconds);
    if (r.warning[0])
        printf("warning: %s\n", r.warning);
    for (int k = 0; k < r.n_objects; k++) {
        const sp_scene_object *ob = &r.objects[k];
        if (ob->code)
            printf("  box %d %-24s %6zu points: %s\n", k, bx->names[k], ob->n_points, ob->message);
        else
            printf("  box %d %-24s %6zu points: %s (%s), yaw %.0f deg, score %.4f\n", k,
                   bx->names[k], ob->n_points, ob->result.template_name, ob->result.family,
                   ob->yaw * 180 / 3.14159265358979, ob->result.score);
    }
    if (so.complete)
        printf("completion: %zu inferred points\n", r.n_inferred);
    printf("wrote %s/objects.json, scene.ply, scene.obj, frame.ply%s\n", out,
           so.complete ? ", completed.ply" : "");
    rc = 0;
    goto done;
fail_write:
    fprintf(stderr, "scanparse-local: %s\n", err.msg);
done:
    sp_scene_result_clear(&r);
    sp_models_destroy(&m);
    sp_cloud_file_clear(&cf);
    free(bx);
    return rc;
}

int main(int argc, char **argv)
{
    if (argc >= 3 && !strcmp(argv[1], "scene"))
        return run_scene(argc, argv);
    if (argc < 3 || strcmp(argv[1], "parse") != 0) {
        usage(argc > 1 && !strcmp(argv[1], "--help") ? stdout : stderr);
        return argc > 1 && !strcmp(argv[1], "--help") ? 0 : 2;
    }
    const char *file = argv[2], *out = "result", *models_dir = "models",
               *collection = "build/collection";
    /* The request the client would send: the daemon's decoder checks it below. */
    sp_proto_request *req = malloc(sizeof *req); /* owner: main */
    if (!req) {
        fprintf(stderr, "scanparse-local: no memory\n");
        return 1;
    }
    sp_proto_request_init(req, SP_PROTO_T_PARSE, "local");
    for (int i = 3; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--no-mesh")) {
            req->parse.mesh = 0;
            continue;
        }
        if (!strcmp(a, "--unscaled")) {
            req->parse.unscaled = 1;
            continue;
        }
        if (!v) {
            fprintf(stderr, "scanparse-local: %s needs a value\n", a);
            goto usage_fail;
        }
        i++;
        long long n;
        double d[16];
        if (!strcmp(a, "--out")) out = v;
        else if (!strcmp(a, "--models")) models_dir = v;
        else if (!strcmp(a, "--collection")) collection = v;
        else if (!strcmp(a, "--family")) family_name(v, req->family, sizeof req->family);
        else if (!strcmp(a, "--seed")) {
            if (parse_int(a, v, 0, (long long)SP_PROTO_MAX_SEED, &n))
                goto usage_fail;
            req->parse.seed = (uint64_t)n;
        } else if (!strcmp(a, "--top-k")) {
            if (parse_int(a, v, -1000000, 1000000, &n))
                goto usage_fail;
            req->parse.top_k = (int)n; /* the range is the protocol's to check */
        } else if (!strcmp(a, "--max-points")) {
            if (parse_int(a, v, -1000000000, 1000000000, &n))
                goto usage_fail;
            req->parse.max_points = (int)n;
        } else if (!strcmp(a, "--pose-box") || !strcmp(a, "--box")) {
            if (parse_doubles(v, d, 7)) {
                fprintf(stderr, "scanparse-local: %s wants cx,cy,cz,sx,sy,sz,yaw (yaw in "
                        "radians)\n", a);
                goto usage_fail;
            }
            req->pose.kind = SP_PROTO_POSE_BOX;
            for (int k = 0; k < 3; k++) {
                req->pose.centre[k] = (float)d[k];
                req->pose.size[k] = (float)d[3 + k];
            }
            req->pose.yaw = (float)d[6];
        } else if (!strcmp(a, "--pose-matrix")) {
            if (parse_doubles(v, d, 16)) {
                fprintf(stderr, "scanparse-local: --pose-matrix wants 16 numbers separated "
                        "by commas\n");
                goto usage_fail;
            }
            req->pose.kind = SP_PROTO_POSE_MATRIX;
            memcpy(req->pose.matrix, d, sizeof req->pose.matrix);
        } else if (!strcmp(a, "--sensor-origin") || !strcmp(a, "--sensor")) {
            if (parse_floats(v, req->sensor_origin, 3)) {
                fprintf(stderr, "scanparse-local: %s wants x,y,z\n", a);
                goto usage_fail;
            }
            req->has_sensor_origin = 1;
        } else {
            fprintf(stderr, "scanparse-local: unknown option %s\n", a);
            usage(stderr);
            goto usage_fail;
        }
    }
    /* The options first, on an empty scan (the decoder's point checks come with the file) */
    sp_proto_error perr;
    static const float probe[3 * SP_PROTO_MIN_POINTS];
    req->xyz = (float *)probe;
    req->n_points = SP_PROTO_MIN_POINTS;
    int bad = sp_proto_request_check(req, &perr);
    req->xyz = NULL;
    req->n_points = 0;
    if (bad) {
        fprintf(stderr, "scanparse-local: %s: %s\n", sp_proto_code_name(perr.code), perr.msg);
        goto usage_fail;
    }
    sp_scan_input scan = {.family = req->family[0] ? req->family : NULL};
    if (req->pose.kind == SP_PROTO_POSE_MATRIX) {
        sp_pose_from_matrix(req->pose.matrix, scan.pose);
        scan.has_pose = 1;
    } else if (req->pose.kind == SP_PROTO_POSE_BOX) {
        sp_pose_from_box(req->pose.centre, req->pose.size, req->pose.yaw, scan.pose);
        scan.has_pose = 1;
    }
    if (req->has_sensor_origin) {
        memcpy(scan.sensor, req->sensor_origin, sizeof scan.sensor);
        scan.has_sensor = 1;
    }
    /* as the daemon's worker maps a request (daemon/job.c) */
    sp_parse_options po;
    sp_parse_options_default(&po);
    if (req->parse.top_k)
        po.top_k = req->parse.top_k;
    po.seed = req->parse.seed;
    if (req->parse.max_points)
        po.max_points = (size_t)req->parse.max_points;
    po.want_mesh = req->parse.mesh;
    po.unscaled = req->parse.unscaled;
    sp_error err = {0};
    sp_cloud_file cf;
    if (sp_points_read(file, NULL, &cf, &err)) {
        fprintf(stderr, "scanparse-local: %s\n", err.msg);
        free(req);
        return 1;
    }
    req->xyz = cf.xyz; /* borrowed: the points' own checks (count, finite) */
    req->n_points = cf.n;
    bad = sp_proto_request_check(req, &perr);
    req->xyz = NULL;
    if (bad) {
        fprintf(stderr, "scanparse-local: %s: %s: %s\n", file, sp_proto_code_name(perr.code),
                perr.msg);
        sp_cloud_file_clear(&cf);
        free(req);
        return 1;
    }
    sp_models *m = sp_models_load(models_dir, collection, &err);
    if (!m) {
        fprintf(stderr, "scanparse-local: %s\n", err.msg);
        sp_cloud_file_clear(&cf);
        free(req);
        return 1;
    }
    scan.xyz = cf.xyz;
    scan.n = cf.n;
    sp_parse_result r;
    int rc = sp_parse(m, &scan, &po, &r, &err);
    if (rc == 0)
        rc = sp_results_write(out, &r, cf.xyz, cf.n, &err);
    if (rc)
        fprintf(stderr, "scanparse-local: %s: %s\n", file, err.msg);
    else {
        printf("%s: %zu points (%zu NaN dropped) -> %s (%s), retrieved %s, energy %.5f\n", file,
               cf.n, cf.n_nan, r.template_name, r.family, r.shape_id[0] ? r.shape_id : "none",
               r.terms.total);
        printf("clusters:");
        for (int i = 0; i < r.n_candidates; i++)
            printf(" %d (%s, p %.2f)", r.candidates[i].cluster, r.candidates[i].template_name,
                   r.candidates[i].probability);
        printf("\nseconds: classify %.3f, fit %.3f, retrieve %.3f, deform %.3f, label %.3f, "
               "total %.3f\nwrote %s/template.json, points.ply%s\n", r.seconds.classify,
               r.seconds.fit, r.seconds.retrieve, r.seconds.deform, r.seconds.label,
               r.seconds.total, out, r.mesh.n_faces ? ", mesh.obj, mesh.ply, mesh.glb" : "");
    }
    sp_parse_result_clear(&r);
    sp_models_destroy(&m);
    sp_cloud_file_clear(&cf);
    free(req);
    return rc ? 1 : 0;
usage_fail:
    free(req);
    return 2;
}
