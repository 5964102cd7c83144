/* scanparse-local - the whole method on one scan file, without a daemon.
 *
 *   scanparse-local parse FILE [--out DIR] [--models DIR] [--collection DIR]
 *                   [--family F] [--pose-box cx,cy,cz,sx,sy,sz,yaw] [--pose-matrix M]
 *                   [--sensor-origin x,y,z] [--seed S] [--top-k K] [--max-points N]
 *                   [--no-mesh] [--unscaled]
 *                   [--up +y|+z|camera|x,y,z] [--units m|cm|mm|auto] [--frame auto|canonical]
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
 * A whole sensor frame (core/recovery/scene.h) with the boxes of core/io/scenefile.h, checked as the
 * daemon checks a scene request: writes DIR/scene.ply and scene.obj (the merged scene),
 * objects.json (per object), frame.ply (the frame's points coloured by object) and, with
 * --complete, completed.ply. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include <errno.h>
#include <math.h>



#include "datadir.h"
#include "pipeline.h"
#include "proto.h"
#include "scene.h"
#include "scenefile.h"
#include "pointio.h"
#include "numbers.h"
#include "resultdir.h"
#include "requestmap.h"
#include "resultreply.h"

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
    fprintf(f, "usage: scanparse-local parse FILE... [--out DIR] [--models DIR] [--collection DIR]\n"
               "         [--family F] [--pose-box cx,cy,cz,sx,sy,sz,yaw] [--pose-matrix M]\n"
               "         [--sensor-origin x,y,z] [--seed S] [--top-k K] [--max-points N]\n"
               "         [--no-mesh] [--unscaled]\n"
               "         [--up U] [--units U] [--frame auto|canonical]\n"
               "       scanparse-local scene FILE --boxes BOXES.json [--out DIR] [--models DIR]\n"
               "         [--collection DIR] [--up x,y,z] [--yaw-unknown] [--complete] [--seed S]\n"
               "         [--threads N]\n"
               "\n"
               "The whole method on one scan file, without a daemon, with the options, units and\n"
               "checks of `scanparse parse` (what the daemon refuses, this refuses).\n"
               "FILE: .ply, .pcd, .xyz, .obj; points with NaN coordinates are dropped. Several\n"
               "files or a folder (its point files): each to DIR/<stem>/, progress on a\n"
               "terminal, a summary table, exit status 1 when any failed.\n"
               "  --out DIR         result folder (default result)\n"
               "  --models DIR      templates/, clusters.db, net.weights (default ./models when\n"
               "                    there, else DATADIR/models: DATADIR is $SCANPARSE_DATADIR\n"
               "                    or the install prefix's share/scanparse, compiled in)\n"
               "  --collection DIR  the collection's meshes (default ./build/collection when\n"
               "                    there, else DATADIR/collection)\n"
               "  --family F        a family hint (chair, table, ...; case does not matter)\n"
               "  --pose-box B      the object's box in the file's frame, +Y up: centre and size\n"
               "                    in metres, yaw in RADIANS about +Y (-6.2832 .. 6.2832;\n"
               "                    90 degrees is 1.5708). Also spelt --box.\n"
               "                    Default: the frame is found (see --frame)\n"
               "  --pose-matrix M   16 numbers, row-major, a rigid object-to-file transform\n"
               "  --sensor-origin P the sensor's position x,y,z, for signed distance fields\n"
               "                    (also spelt --sensor)\n"
               "  --seed S          seed of the fits, 0 .. 2^53-1 (default 1)\n"
               "  --top-k K         clusters tried, 1 .. %d (default 3)\n"
               "  --max-points N    points fitted, 0 (the default budget) .. %d\n"
               "  --no-mesh         no retrieval and deformation\n"
               "  --unscaled        the file is not in metres: size is no evidence\n"
               "  --up U            the scan's up: +y, +z (ROS), camera (optical frame: +Y down),\n"
               "                    -y, -z, +x, -x or x,y,z (default: found from the data)\n"
               "  --units U         m, cm, mm or auto (default auto: chosen by the scan's size)\n"
               "  --frame F         auto (default: without a pose the up, yaw and unit are\n"
               "                    estimated) or canonical (the points are +Y up, front +Z)\n"
               "  --pose M          the pose as 12 numbers, the top three rows of the 4x4 that\n"
               "                    maps the file's frame to the canonical one (row-major)\n"
               "  --help            this text\n"
               "Writes DIR/template.json, points.ply, mesh.obj, mesh.ply and mesh.glb;\n"
               "`scanparse render DIR` draws them. Exit status: 0 done, 1 failed, 2 bad usage.\n"
               "\n"
               "scene: a whole sensor frame and its object boxes (core/recovery/scene.h, core/io/scenefile.h:\n"
               "\"yaw\" in radians or \"yaw_deg\" in degrees); writes DIR/objects.json, scene.ply,\n"
               "scene.obj, frame.ply [, completed.ply]. --threads N: objects at once, 0 (OpenMP's\n"
               "default) .. 1024.\n", SP_PROTO_MAX_TOP_K, SP_PROTO_MAX_FIT_POINTS);
}

static const char *models_version(const sp_models *m)
{
    return sp_models_version(m);
}

/* The scene as the daemon answers it (daemon/resultreply.h), through the codec, into the
 * one scene folder (client/resultdir.h). */
static int write_scene(const char *out, const sp_scene_result *r, const sp_cloud_file *cf,
                       const char *version, sp_error *err)
{
    sp_reply_origin from = {version, 1, 0};
    sp_proto_scene_reply *sr = malloc(sizeof *sr); /* owner: this function */
    sp_proto_reply *back = malloc(sizeof *back);   /* owner: this function */
    sp_proto_msg msg = {0};
    sp_proto_error perr;
    int rc = 0;
    if (!sr || !back) {
        free(sr);
        free(back);
        return sp_fail(err, SP_ENOMEM, "no memory for the scene reply");
    }
    sp_proto_reply_init(back);
    if ((rc = sp_scene_reply_fill(r, cf->n, 1, &from, 1e3 * r->seconds, sr, err)))
        goto done;
    if (sp_proto_encode_scene_reply("local", sr, &msg, &perr) ||
        sp_proto_decode_reply(msg.f, msg.n, back, &perr)) {
        rc = sp_fail(err, SP_EFORMAT, "the scene reply does not encode: %s", perr.msg);
        goto done;
    }
    char text[512];
    if (sp_scenedir_write(out, &msg.f[0], &back->scene, cf->xyz, cf->rgb, cf->n, text,
                          sizeof text))
        rc = sp_fail(err, SP_EIO, "%s", text);
done:
    sp_scene_reply_free(sr);
    free(sr);
    sp_proto_reply_clear(back);
    free(back);
    sp_proto_msg_clear(&msg);
    return rc;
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
    char dm[1100], dc[1100];
    sp_datadir_models(dm, sizeof dm); /* ./models, or the installed ones */
    sp_datadir_collection(dc, sizeof dc);
    const char *file = argv[2], *out = "scene", *models_dir = dm, *collection = dc,
               *boxes_path = NULL;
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
            if (sp_numbers_parse_float(v, up, 3)) {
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
    /* as the daemon answers a scene, written as `scanparse scene` writes it */
    if (write_scene(out, &r, &cf, models_version(m), &err)) {
        fprintf(stderr, "scanparse-local: %s\n", err.msg);
        goto done;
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
    rc = 0;
    for (int k = 0; k < r.n_objects; k++)
        if (r.objects[k].code)
            rc = 1; /* a box that could not be parsed: the scene is not all done */
    if (rc)
        fprintf(stderr, "scanparse-local: %s: not every box was parsed (exit 1)\n", file);
done:
    sp_scene_result_clear(&r);
    sp_models_destroy(&m);
    sp_cloud_file_clear(&cf);
    free(bx);
    return rc;
}

/* The result as the daemon would answer it (daemon/resultreply.h: the one mapping), encoded
 * and decoded by the protocol's codec, written as the one result folder
 * (client/resultdir.h): the same files, names and keys as `scanparse parse`. */
static int write_result(const char *out, const sp_parse_result *r, const sp_models *m,
                        const sp_proto_request *req, const float *xyz, size_t n, sp_error *err)
{
    const sp_template *t = sp_catalogue_template(sp_models_catalogue(m), r->template_name);
    sp_reply_origin from = {sp_models_version(m), 1, 0};
    sp_proto_parse_reply *pr = malloc(sizeof *pr); /* owner: this function */
    sp_proto_reply *back = malloc(sizeof *back);   /* owner: this function */
    sp_proto_msg msg = {0};
    sp_proto_error perr;
    int rc = 0;
    if (!pr || !back) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for the reply");
        goto done;
    }
    sp_proto_reply_init(back);
    /* the result folder's points.ply carries each point's part instance */
    if ((rc = sp_parse_reply_fill(r, t, n, req->parse.labels, req->parse.labels, req->parse.mesh,
                                  &from, pr, err)))
        goto done;
    if (sp_proto_encode_parse_reply(req->job, pr, &msg, &perr) ||
        sp_proto_decode_reply(msg.f, msg.n, back, &perr)) {
        rc = sp_fail(err, SP_EFORMAT, "the reply does not encode: %s", perr.msg);
        goto done;
    }
    char text[512];
    if (sp_resultdir_write(out, &msg.f[0], back, xyz, n, text, sizeof text))
        rc = sp_fail(err, SP_EIO, "%s", text);
done:
    if (pr)
        sp_parse_reply_free(pr);
    free(pr);
    if (back)
        sp_proto_reply_clear(back);
    free(back);
    sp_proto_msg_clear(&msg);
    return rc;
}

/* One file: read, check as the daemon checks, parse, write its result folder. what (may
 * be NULL) gets "template (family)" for a summary. 0, or 1 with the message printed. */
static int parse_one(const char *file, const char *out, const sp_models *m,
                     sp_proto_request *req, sp_scan_input *scan, const sp_parse_options *po,
                     char *what)
{
    sp_error err = {0};
    sp_cloud_file cf;
    if (sp_points_read(file, NULL, &cf, &err)) {
        fprintf(stderr, "scanparse-local: %s\n", err.msg);
        return 1;
    }
    sp_proto_error perr;
    req->xyz = cf.xyz; /* borrowed: the points' own checks (count, finite) */
    req->n_points = cf.n;
    int bad = sp_proto_request_check(req, &perr);
    req->xyz = NULL;
    if (bad) {
        fprintf(stderr, "scanparse-local: %s: %s: %s\n", file, sp_proto_code_name(perr.code),
                perr.msg);
        sp_cloud_file_clear(&cf);
        return 1;
    }
    scan->xyz = cf.xyz;
    scan->n = cf.n;
    sp_parse_result r;
    int rc = sp_parse(m, scan, po, &r, &err);
    if (rc == 0)
        rc = write_result(out, &r, m, req, cf.xyz, cf.n, &err);
    if (rc)
        fprintf(stderr, "scanparse-local: %s: %s\n", file, err.msg);
    else {
        printf("%s: %zu points (%zu NaN dropped) -> %s (%s), retrieved %s, energy %.5f\n", file,
               cf.n, cf.n_nan, r.template_name, r.family, r.shape_id[0] ? r.shape_id : "none",
               r.terms.total);
        if (r.match_none)
            printf("match: none (confidence %.2f under the threshold): the answer above is a guess\n",
                   r.confidence);
        else if (isfinite(r.confidence))
            printf("confidence %.2f\n", r.confidence);
        for (int i = 0; i < r.n_alternatives; i++)
            printf("alternative %d: %s (%s), score %.4f, p %.2f\n", i + 1,
                   r.alternatives[i].template_name, r.alternatives[i].family,
                   r.alternatives[i].score, r.alternatives[i].probability);
        printf("frame: up (%.3f %.3f %.3f) %s, yaw %.0f deg, units %s (%s, %g m per unit)",
               r.frame.up[0], r.frame.up[1], r.frame.up[2], r.frame.up_source,
               r.frame.yaw * 180 / 3.14159265358979, r.frame.units, r.frame.units_source,
               r.frame.scale);
        if (r.frame.estimated)
            printf(", margins up %.2f yaw %.2f scale %.2f, %d turns of %d ups screened, %d fitted",
                   r.frame.up_margin, r.frame.yaw_margin, r.frame.scale_margin,
                   r.frame.n_hypotheses, r.frame.n_ups, r.frame.n_fitted);
        printf("\npoints per label:");
        for (int l = 0; l < r.n_labels; l++) {
            size_t c = 0;
            for (size_t i = 0; i < r.n_points; i++)
                c += r.point_labels[i] == l;
            printf(" %s %zu", r.label_names[l], c);
        }
        printf("\nclusters:");
        for (int i = 0; i < r.n_candidates; i++)
            printf(" %d (%s, p %.2f)", r.candidates[i].cluster, r.candidates[i].template_name,
                   r.candidates[i].probability);
        printf("\nseconds: classify %.3f, fit %.3f, retrieve %.3f, deform %.3f, label %.3f, "
               "total %.3f\n", r.seconds.classify, r.seconds.fit, r.seconds.retrieve,
               r.seconds.deform, r.seconds.label, r.seconds.total);
        if (what)
            snprintf(what, 128, "%s (%s)", r.template_name, r.family);
    }
    scan->xyz = NULL;
    sp_parse_result_clear(&r);
    sp_cloud_file_clear(&cf);
    return rc ? 1 : 0;
}

int main(int argc, char **argv)
{
    if (argc >= 3 && !strcmp(argv[1], "scene"))
        return run_scene(argc, argv);
    if (argc < 3 || strcmp(argv[1], "parse") != 0) {
        usage(argc > 1 && !strcmp(argv[1], "--help") ? stdout : stderr);
        return argc > 1 && !strcmp(argv[1], "--help") ? 0 : 2;
    }
    char dm[1100], dc[1100];
    sp_datadir_models(dm, sizeof dm); /* ./models, or the installed ones */
    sp_datadir_collection(dc, sizeof dc);
    const char *out = "result", *models_dir = dm, *collection = dc;
    sp_scan_list files = {0}; /* owner: main (the point files named, folders expanded) */
    /* The request the client would send: the daemon's decoder checks it below. */
    sp_proto_request *req = malloc(sizeof *req); /* owner: main */
    if (!req) {
        fprintf(stderr, "scanparse-local: no memory\n");
        return 1;
    }
    sp_proto_request_init(req, SP_PROTO_T_PARSE, "local");
    for (int i = 2; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (a[0] != '-') {
            char msg[600];
            if (sp_scan_list_add(&files, a, msg, sizeof msg)) {
                fprintf(stderr, "scanparse-local: %s\n", msg);
                sp_scan_list_clear(&files);
                free(req);
                return 1;
            }
            continue;
        }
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
            if (sp_numbers_parse(v, d, 7)) {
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
            if (sp_numbers_parse(v, d, 16)) {
                fprintf(stderr, "scanparse-local: --pose-matrix wants 16 numbers separated "
                        "by commas\n");
                goto usage_fail;
            }
            req->pose.kind = SP_PROTO_POSE_MATRIX;
            memcpy(req->pose.matrix, d, sizeof req->pose.matrix);
        } else if (!strcmp(a, "--up")) {
            sp_error fe = {0};
            if (sp_frame_parse_up(v, req->up, &fe)) {
                fprintf(stderr, "scanparse-local: --up: %s\n", fe.msg);
                goto usage_fail;
            }
            req->has_up = 1;
        } else if (!strcmp(a, "--units") || !strcmp(a, "--frame")) {
            /* the decoder checks the names, as the daemon's does */
            char *dst = a[2] == 'u' ? req->parse.units : req->parse.frame;
            size_t cap = a[2] == 'u' ? sizeof req->parse.units : sizeof req->parse.frame;
            snprintf(dst, cap, "%s", v);
        } else if (!strcmp(a, "--sensor-origin") || !strcmp(a, "--sensor")) {
            if (sp_numbers_parse_float(v, req->sensor_origin, 3)) {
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
    if (!files.n) {
        fprintf(stderr, "scanparse-local: parse needs a point file or a folder of them\n");
        goto usage_fail;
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
    /* as the daemon's worker maps a request (daemon/requestmap.h: the one mapping); the
     * points come per file (parse_one) */
    sp_scan_input scan;
    sp_parse_options po;
    sp_request_parse_input(req, &scan, &po);
    sp_error err = {0};
    sp_models *m = sp_models_load(models_dir, collection, &err);
    if (!m) {
        fprintf(stderr, "scanparse-local: %s\n", err.msg);
        sp_scan_list_clear(&files);
        free(req);
        return 1;
    }
    int rc = 0;
    if (files.n == 1 && !files.from_folder) {
        rc = parse_one(files.paths[0], out, m, req, &scan, &po, NULL);
    } else {
        /* several: each to OUT/<stem>/, progress on a terminal, a summary table */
        int failed = 0;
        char (*what)[128] = calloc((size_t)files.n + 1, sizeof *what);
        if (!what || (mkdir(out, 0777) && errno != EEXIST)) {
            fprintf(stderr, "scanparse-local: %s: %s\n", out, what ? strerror(errno) : "no memory");
            rc = 1;
        }
        for (int i = 0; !rc && i < files.n; i++) {
            char dir[4096], stem[256];
            sp_scan_stem(files.paths[i], stem, sizeof stem);
            snprintf(dir, sizeof dir, "%s/%s", out, stem);
            snprintf(req->job, sizeof req->job, "local-%d", i + 1);
            sp_scan_progress(i + 1, files.n, files.paths[i]);
            if (parse_one(files.paths[i], dir, m, req, &scan, &po, what[i])) {
                failed++;
                snprintf(what[i], sizeof what[i], "failed");
            }
        }
        if (what && !rc) {
            printf("\n%-40s %s\n", "file", "result");
            for (int i = 0; i < files.n; i++)
                printf("%-40s %s\n", files.paths[i], what[i]);
            printf("%d of %d done, %d failed; results in %s/<stem>/\n", files.n - failed,
                   files.n, failed, out);
            rc = failed > 0;
        }
        free(what);
    }
    sp_models_destroy(&m);
    sp_scan_list_clear(&files);
    free(req);
    return rc ? 1 : 0;
usage_fail:
    sp_scan_list_clear(&files);
    free(req);
    return 2;
}
