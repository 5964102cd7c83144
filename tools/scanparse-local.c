/* scanparse-local - the whole method on one scan file, without a daemon.
 *
 *   scanparse-local parse FILE [--out DIR] [--models DIR] [--collection DIR]
 *                   [--family F] [--box cx,cy,cz,sx,sy,sz,yaw] [--sensor x,y,z]
 *                   [--seed S] [--top-k K] [--no-mesh] [--unscaled]
 *                   [--up +y|+z|camera|x,y,z] [--units m|cm|mm|auto] [--frame auto|canonical]
 *                   [--pose m00,m01,...,m23]
 *
 * FILE: PLY, PCD (ascii, binary, binary_compressed), XYZ or OBJ. --box gives the object's
 * box in the file's frame (centre, size, yaw about +Y in degrees): without it the points
 * are taken to be in the canonical frame already. --unscaled: the file is not in metres
 * (PCN's demo scans are normalised), so size is no evidence. Writes DIR/template.json, points.ply,
 * mesh.obj, mesh.ply and mesh.glb and prints a summary; `scanparse render DIR` draws them.
 *
 *   scanparse-local scene FILE --boxes BOXES.json [--out DIR] [--models DIR]
 *                   [--collection DIR] [--up x,y,z] [--yaw-unknown] [--complete]
 *                   [--seed S] [--threads N]
 *
 * A whole sensor frame (core/scene.h) with the boxes of core/scenefile.h: writes
 * DIR/scene.ply and scene.obj (the merged scene), objects.json (per object), frame.ply (the
 * frame's points coloured by object) and, with --complete, completed.ply. */
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <errno.h>
#include <math.h>
#include <sys/stat.h>

#include <cJSON.h>

#include "args.h"
#include "pipeline.h"
#include "scene.h"
#include "scenefile.h"
#include "pointio.h"
#include "results.h"

static int parse_floats(const char *s, float *out, int n)
{
    char *end;
    for (int i = 0; i < n; i++) {
        out[i] = strtof(s, &end);
        if (end == s || (i < n - 1 && *end != ','))
            return -1;
        s = end + 1;
    }
    return *end == '\0' ? 0 : -1;
}

static void usage(FILE *f)
{
    fprintf(f, "usage: scanparse-local parse FILE [--out DIR] [--models DIR] [--collection DIR]\n"
               "         [--family F] [--box cx,cy,cz,sx,sy,sz,yaw_deg] [--sensor x,y,z]\n"
               "         [--seed S] [--top-k K] [--no-mesh] [--unscaled] [--up U] [--units U]\n"
               "         [--frame auto|canonical] [--pose m00,...,m23]\n"
               "       scanparse-local scene FILE --boxes BOXES.json [--out DIR] [--models DIR]\n"
               "         [--collection DIR] [--up x,y,z] [--yaw-unknown] [--complete] [--seed S]\n"
               "         [--threads N]\n"
               "\n"
               "The whole method on one scan file, without a daemon. FILE: .ply, .pcd, .xyz, .obj.\n"
               "  --out DIR         result folder (default result)\n"
               "  --models DIR      templates/, clusters.db, net.weights (default models)\n"
               "  --collection DIR  the collection's meshes (default build/collection)\n"
               "  --family F        a family hint (chair, table, ...)\n"
               "  --box B           the object's box in the file's frame: centre, size, yaw in\n"
               "                    degrees about +Y (default: the points are in the canonical frame)\n"
               "  --sensor x,y,z    the sensor's position, for signed distance fields\n"
               "  --seed S          seed of the fits (default 1)\n"
               "  --top-k K         clusters tried (default 3)\n"
               "  --no-mesh         no retrieval and deformation\n"
               "  --unscaled        the file is not in metres: size is no evidence\n"
               "  --up U            the scan's up: +y, +z (ROS), camera (optical frame: +Y down),\n"
               "                    -y, -z, +x, -x or x,y,z (default: found from the data)\n"
               "  --units U         m, cm, mm or auto (default auto: chosen by the scan's size)\n"
               "  --frame F         auto (without a pose the frame is estimated; implied by --up)\n"
               "                    or canonical (default: the points are +Y up, front +Z)\n"
               "  --pose M          the pose as 12 numbers, the top three rows of the 4x4 that\n"
               "                    maps the file's frame to the canonical one (row-major)\n"
               "  --help            this text\n"
               "Writes DIR/template.json, points.ply, mesh.obj, mesh.ply and mesh.glb;\n"
               "`scanparse render DIR` draws them. Exit status: 0 done, 1 failed, 2 bad usage.\n"
               "\n"
               "scene: a whole sensor frame and its object boxes (core/scene.h, core/scenefile.h);\n"
               "writes DIR/objects.json, scene.ply, scene.obj, frame.ply [, completed.ply].\n");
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

static int run_scene(int argc, char **argv)
{
    const char *file = argv[2], *out = "scene", *models_dir = "models",
               *collection = "build/collection", *boxes_path = NULL;
    sp_scene_options so;
    sp_scene_options_default(&so);
    float up[3];
    int has_up = 0;
    int bad = 0; /* a numeric value was refused (args.h said which) */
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
        else if (!strcmp(a, "--seed"))
            bad |= sp_arg_u64("scanparse-local", a, v, &so.parse.seed);
        else if (!strcmp(a, "--threads"))
            bad |= sp_arg_int("scanparse-local", a, v, 0, INT_MAX, &so.threads);
        else if (!strcmp(a, "--up")) {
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
    if (bad)
        return 2;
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
    if (sp_scene_boxes_read(boxes_path, bx, &err) || sp_points_read(file, &po, &cf, &err) ||
        !(m = sp_models_load(models_dir, collection, &err))) {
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
               *collection = "build/collection", *family = NULL;
    sp_scan_input scan = {0};
    sp_parse_options po;
    sp_parse_options_default(&po);
    int bad = 0; /* a numeric value was refused (args.h said which) */
    for (int i = 3; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--no-mesh")) {
            po.want_mesh = 0;
            continue;
        }
        if (!strcmp(a, "--unscaled")) {
            po.unscaled = 1;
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
        else if (!strcmp(a, "--family")) family = v;
        else if (!strcmp(a, "--seed"))
            bad |= sp_arg_u64("scanparse-local", a, v, &po.seed);
        else if (!strcmp(a, "--top-k"))
            bad |= sp_arg_int("scanparse-local", a, v, 0, INT_MAX, &po.top_k);
        else if (!strcmp(a, "--box")) {
            float b[7];
            if (parse_floats(v, b, 7)) {
                fprintf(stderr, "scanparse-local: --box wants cx,cy,cz,sx,sy,sz,yaw_deg\n");
                return 2;
            }
            sp_pose_from_box(b, b + 3, b[6] * 3.14159265f / 180.0f, scan.pose);
            scan.has_pose = 1;
        } else if (!strcmp(a, "--pose")) {
            if (parse_floats(v, scan.pose, 12)) {
                fprintf(stderr, "scanparse-local: --pose wants 12 numbers (3 rows of 4)\n");
                return 2;
            }
            scan.pose[12] = scan.pose[13] = scan.pose[14] = 0;
            scan.pose[15] = 1;
            scan.has_pose = 1;
        } else if (!strcmp(a, "--up") || !strcmp(a, "--units") || !strcmp(a, "--frame")) {
            sp_error e = {0};
            int wrong = !strcmp(a, "--up")      ? sp_frame_parse_up(v, scan.up, &e)
                        : !strcmp(a, "--units") ? sp_units_parse(v, &po.units, &e)
                                                : sp_frame_mode_parse(v, &po.frame, &e);
            if (wrong) {
                fprintf(stderr, "scanparse-local: %s: %s\n", a, e.msg);
                return 2;
            }
            if (!strcmp(a, "--up")) {
                scan.has_up = 1;
                po.frame = SP_FRAME_AUTO; /* an up asks for the rest of the frame */
            }
        } else if (!strcmp(a, "--sensor")) {
            if (parse_floats(v, scan.sensor, 3)) {
                fprintf(stderr, "scanparse-local: --sensor wants x,y,z\n");
                return 2;
            }
            scan.has_sensor = 1;
        } else {
            fprintf(stderr, "scanparse-local: unknown option %s\n", a);
            usage(stderr);
            return 2;
        }
    }
    if (bad)
        return 2;
    sp_error err = {0};
    sp_cloud_file cf;
    if (sp_points_read(file, NULL, &cf, &err)) {
        fprintf(stderr, "scanparse-local: %s\n", err.msg);
        return 1;
    }
    sp_models *m = sp_models_load(models_dir, collection, &err);
    if (!m) {
        fprintf(stderr, "scanparse-local: %s\n", err.msg);
        sp_cloud_file_clear(&cf);
        return 1;
    }
    scan.xyz = cf.xyz;
    scan.n = cf.n;
    scan.family = family;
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
            printf(", margins up %.2f yaw %.2f scale %.2f, %d turns of %d ups classified, %d fitted",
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
               "total %.3f\nwrote %s/template.json, points.ply%s\n", r.seconds.classify,
               r.seconds.fit, r.seconds.retrieve, r.seconds.deform, r.seconds.label,
               r.seconds.total, out, r.mesh.n_faces ? ", mesh.obj, mesh.ply, mesh.glb" : "");
    }
    sp_parse_result_clear(&r);
    sp_models_destroy(&m);
    sp_cloud_file_clear(&cf);
    return rc ? 1 : 0;
}
