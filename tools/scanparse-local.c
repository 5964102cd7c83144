/* scanparse-local - the whole method on one scan file, without a daemon.
 *
 *   scanparse-local parse FILE [--out DIR] [--models DIR] [--collection DIR]
 *                   [--family F] [--box cx,cy,cz,sx,sy,sz,yaw] [--sensor x,y,z]
 *                   [--seed S] [--top-k K] [--no-mesh] [--unscaled]
 *
 * FILE: PLY, PCD (ascii, binary, binary_compressed), XYZ or OBJ. --box gives the object's
 * box in the file's frame (centre, size, yaw about +Y in degrees): without it the points
 * are taken to be in the canonical frame already. --unscaled: the file is not in metres
 * (PCN's demo scans are normalised), so size is no evidence. Writes DIR/template.json, points.ply,
 * mesh.obj, mesh.ply and mesh.glb and prints a summary; `scanparse render DIR` draws them. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "pipeline.h"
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
               "         [--seed S] [--top-k K] [--no-mesh] [--unscaled]\n"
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
               "  --help            this text\n"
               "Writes DIR/template.json, points.ply, mesh.obj, mesh.ply and mesh.glb;\n"
               "`scanparse render DIR` draws them. Exit status: 0 done, 1 failed, 2 bad usage.\n");
}

int main(int argc, char **argv)
{
    if (argc < 3 || strcmp(argv[1], "parse") != 0) {
        usage(argc > 1 && !strcmp(argv[1], "--help") ? stdout : stderr);
        return argc > 1 && !strcmp(argv[1], "--help") ? 0 : 2;
    }
    const char *file = argv[2], *out = "result", *models_dir = "models",
               *collection = "build/collection", *family = NULL;
    sp_scan_input scan = {0};
    sp_parse_options po;
    sp_parse_options_default(&po);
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
        else if (!strcmp(a, "--seed")) po.seed = strtoull(v, NULL, 10);
        else if (!strcmp(a, "--top-k")) po.top_k = atoi(v);
        else if (!strcmp(a, "--box")) {
            float b[7];
            if (parse_floats(v, b, 7)) {
                fprintf(stderr, "scanparse-local: --box wants cx,cy,cz,sx,sy,sz,yaw_deg\n");
                return 2;
            }
            sp_pose_from_box(b, b + 3, b[6] * 3.14159265f / 180.0f, scan.pose);
            scan.has_pose = 1;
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
    return rc ? 1 : 0;
}
