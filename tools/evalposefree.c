/* evalposefree - scans as robots send them (issue 13): held-out procedural scans handed
 * over in six conditions (tools/lib/posefree.h: canonical, random yaw, Z-up with yaw,
 * optical frame with yaw, millimetres, Z-up with yaw in millimetres) and parsed without a
 * pose (frame auto, units auto); per condition and family: family accuracy, part IoU,
 * Chamfer after undoing the true transform, up error, yaw error modulo the symmetry of
 * the shape's template instance (sp_pf_shape_fold; modulo the structure's alone beside it), scale error, seconds per scan. Beside them: today's canonical reading of (a)
 * (frame canonical), objects of no family (tools/gen "unknown": the share flagged none),
 * the share of known objects flagged none, and the calibration table with its expected
 * calibration error.
 *
 *   evalposefree [--models DIR] [--collection DIR] [--unknown DIR] [--out FILE]
 *                [--per-family N] [--unknown-count N] [--seed S]
 *
 * Shapes: the classifier's held-out shapes in posefree.h's measurement half (never the
 * calibration's), the first N of each family in database order. --unknown DIR holds
 * scanparse-gen --families unknown output (DIR/unknown/unknown_NNNN.ply), of which the first
 * --unknown-count (at most SP_PF_UNKNOWN_MEASURED, 60: tools/calibrate's come after) are measured.
 * --unknown-family F takes the collection's shapes of family F as the objects of no family
 * instead: for models built without F (make models COLLECTION=... MODELS=...), where
 * none of them was seen and the right answer for each is "none". */
#include <cJSON.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "args.h"
#include "clusterdb.h"
#include "dataset.h"
#include "fileio.h"
#include "meshio.h"
#include "pipeline.h"
#include "posefree.h"
#include "progress.h"
#include "shapelist.h"

#define BINS 10

typedef struct {
    int n;
    double family, iou, chamfer, seconds;
    int up_n, up_ok, yaw_n, yaw_ok, strict_n, strict_ok, scale_ok, flagged;
    double up_err, yaw_err, scale_err;
} acc;

static void add(acc *a, const sp_pf_outcome *o)
{
    a->n++;
    a->family += o->family_right;
    a->iou += o->part_iou;
    a->chamfer += o->chamfer;
    a->seconds += o->seconds;
    a->up_n++;
    a->up_ok += o->up_error_deg <= 5;
    a->up_err += o->up_error_deg;
    if (isfinite(o->yaw_error_deg)) {
        a->yaw_n++;
        a->yaw_ok += o->yaw_error_deg <= 20;
        a->yaw_err += o->yaw_error_deg;
    }
    if (isfinite(o->yaw_error_strict_deg)) {
        a->strict_n++;
        a->strict_ok += o->yaw_error_strict_deg <= 20;
    }
    a->scale_ok += o->scale_error <= 0.1;
    a->scale_err += o->scale_error;
    a->flagged += o->match_none;
}

static cJSON *acc_json(const acc *a)
{
    cJSON *o = cJSON_CreateObject();
    double n = a->n ? a->n : 1;
    cJSON_AddNumberToObject(o, "scans", a->n);
    cJSON_AddNumberToObject(o, "family_accuracy", a->family / n);
    cJSON_AddNumberToObject(o, "part_iou", 100 * a->iou / n);
    cJSON_AddNumberToObject(o, "chamfer", a->chamfer / n);
    cJSON_AddNumberToObject(o, "up_error_deg_mean", a->up_err / n);
    cJSON_AddNumberToObject(o, "up_within_5deg", a->up_ok / n);
    cJSON_AddNumberToObject(o, "yaw_scans", a->yaw_n);
    cJSON_AddNumberToObject(o, "yaw_error_deg_mean", a->yaw_n ? a->yaw_err / a->yaw_n : 0);
    cJSON_AddNumberToObject(o, "yaw_within_20deg", a->yaw_n ? (double)a->yaw_ok / a->yaw_n : 0);
    cJSON_AddNumberToObject(o, "yaw_within_20deg_structure_fold",
                            a->strict_n ? (double)a->strict_ok / a->strict_n : 0);
    cJSON_AddNumberToObject(o, "scale_error_mean", a->scale_err / n);
    cJSON_AddNumberToObject(o, "scale_within_10pct", a->scale_ok / n);
    cJSON_AddNumberToObject(o, "flagged_none", a->flagged / n);
    cJSON_AddNumberToObject(o, "seconds_per_scan", a->seconds / n);
    return o;
}

typedef struct {
    acc all, fam[SP_CATALOGUE_MAX_FAMILIES];
} table;

static cJSON *table_json(const table *t, const sp_catalogue *cat)
{
    cJSON *o = cJSON_CreateObject(), *f = cJSON_AddObjectToObject(o, "families");
    for (int i = 0; i < cat->n_families; i++)
        if (t->fam[i].n)
            cJSON_AddItemToObject(f, cat->families[i].name, acc_json(&t->fam[i]));
    cJSON_AddItemToObject(o, "overall", acc_json(&t->all));
    return o;
}

static void print_row(const char *cond, const char *fam, const acc *a)
{
    double n = a->n ? a->n : 1;
    printf("%-22s %-9s %4d %6.2f %6.1f %8.5f %6.2f %6.2f %6.2f %5.2f %6.2f\n", cond, fam, a->n,
           a->family / n, 100 * a->iou / n, a->chamfer / n, a->up_ok / n,
           a->yaw_n ? (double)a->yaw_ok / a->yaw_n : 0, a->scale_ok / n, a->flagged / n,
           a->seconds / n);
}

/* The mesh files (relative to the collection) of the first max shapes of family in the
 * collection (tools/lib/shapelist.h), into files (max entries of 300 bytes), their count in
 * *n. */
static int family_files(const char *collection, const char *family, int max, char (*files)[300],
                        int *n, sp_error *err)
{
    sp_shape_list list = {0};
    int rc = sp_shape_list_read(collection, &list, err);
    *n = 0;
    for (int i = 0; !rc && i < list.n && *n < max; i++)
        if (!strcmp(list.e[i].family, family))
            snprintf(files[(*n)++], 300, "%s", list.e[i].source);
    if (!rc && *n == 0)
        rc = sp_fail(err, SP_EINVAL, "%s: no shapes of family %s", collection, family);
    sp_shape_list_clear(&list);
    return rc;
}

/* One scan's outcome as a CSV row (--scans): what a person sorts to see which scans fail. */
static void write_row(FILE *f, const char *condition, const char *shape, const char *family,
                      const sp_pf_outcome *o)
{
    fprintf(f, "%s,%s,%s,%s,%d,%.2f,%.2f,%.2f,%.4f,%.2f,%.4f,%d\n", condition, shape, family,
            o->ok ? o->family : "", o->family_right, o->up_error_deg, o->yaw_error_deg,
            o->yaw_error_strict_deg, o->scale_error, 100 * o->part_iou, o->confidence,
            o->match_none);
}

int main(int argc, char **argv)
{
    const char *models_dir = "models", *collection = "build/collection", *unknown = NULL,
               *out = "reports/posefree.json", *scans_csv = NULL;
    const char *only_family = NULL, *only_condition = NULL, *unknown_family = NULL;
    int per_family = 3, n_unknown = 16, half = 1, full_resolution = 0;
    uint64_t seed = 1313;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            printf("usage: evalposefree [--models DIR] [--collection DIR] [--unknown DIR]\n"
                   "                    [--out FILE] [--per-family N] [--unknown-count N]\n"
                   "                    [--seed S] [--family F] [--condition NAME] [--half H]\n"
                   "                    [--resolution training|full]\n"
                   "  --family F        only that family's shapes\n"
                   "  --half H          the held-out half measured: 1 (default) or 0, the\n"
                   "                    calibration's half (for tuning the frame search)\n"
                   "  --condition NAME  only that condition (a_canonical, b_yaw, ...), and\n"
                   "                    neither the canonical reading nor unknown objects\n"
                   "  --unknown-family F  the collection's shapes of family F are the objects\n"
                   "                    of no family (for models built without F)\n"
                   "  --scans FILE      also write one CSV row per scan (condition, shape,\n"
                   "                    family given and found, errors, confidence, none)\n"
                   "  --resolution R    training (default): scans of 160 x 120 pixels, as the\n"
                   "                    classifier's (a few thousand points); full: the\n"
                   "                    sensor's 640 x 480, as a depth camera sends them\n");
            return 0;
        }
        if (!v) {
            fprintf(stderr, "evalposefree: %s needs a value\n", a);
            return 2;
        }
        i++;
        if (!strcmp(a, "--models")) models_dir = v;
        else if (!strcmp(a, "--collection")) collection = v;
        else if (!strcmp(a, "--unknown")) unknown = v;
        else if (!strcmp(a, "--unknown-family")) unknown_family = v;
        else if (!strcmp(a, "--family")) only_family = v;
        else if (!strcmp(a, "--half")) {
            if (sp_arg_int("evalposefree", a, v, 0, 1, &half))
                return 2;
        }
        else if (!strcmp(a, "--condition")) {
            int c = 0;
            while (c < PF_CONDITIONS && strcmp(v, sp_pf_condition_names[c]))
                c++;
            if (c == PF_CONDITIONS) {
                fprintf(stderr, "evalposefree: --condition %s: not a condition (a_canonical, "
                                "b_yaw, c_zup_yaw, d_optical_yaw, e_millimetres, "
                                "f_zup_yaw_millimetres)\n", v);
                return 2;
            }
            only_condition = v;
        }
        else if (!strcmp(a, "--out")) out = v;
        else if (!strcmp(a, "--scans")) scans_csv = v;
        else if (!strcmp(a, "--resolution")) {
            if (strcmp(v, "training") && strcmp(v, "full")) {
                fprintf(stderr, "evalposefree: --resolution %s: training or full\n", v);
                return 2;
            }
            full_resolution = !strcmp(v, "full");
        }
        else if (!strcmp(a, "--per-family")) {
            if (sp_arg_int("evalposefree", a, v, 0, 100000, &per_family))
                return 2;
        }
        else if (!strcmp(a, "--unknown-count")) {
            /* the objects after these are tools/calibrate's: never measured */
            if (sp_arg_int("evalposefree", a, v, 0, SP_PF_UNKNOWN_MEASURED, &n_unknown))
                return 2;
        }
        else if (!strcmp(a, "--seed")) {
            if (sp_arg_u64("evalposefree", a, v, &seed))
                return 2;
        }
        else {
            fprintf(stderr, "evalposefree: unknown option %s\n", a);
            return 2;
        }
    }
    sp_error err = {0};
    sp_models *m = sp_models_load(models_dir, collection, &err);
    char path[1400];
    snprintf(path, sizeof path, "%.1000s/clusters.db", models_dir);
    sp_cdb db;
    if (!m || sp_cdb_read(path, &db, &err)) {
        fprintf(stderr, "evalposefree: %s\n", err.msg);
        return 1;
    }
    const sp_catalogue *cat = sp_models_catalogue(m);
    char (*unknown_files)[300] = NULL;
    if (unknown_family) {
        int got = 0;
        unknown_files = malloc((size_t)(n_unknown + 1) * sizeof *unknown_files);
        if (!unknown_files || family_files(collection, unknown_family, n_unknown, unknown_files,
                                           &got, &err)) {
            fprintf(stderr, "evalposefree: %s\n", unknown_files ? err.msg : "no memory");
            return 1;
        }
        n_unknown = got;
        unknown = collection;
    }
    sp_cdb held;
    const sp_cdb *src;
    int exclude;
    if (sp_pf_held_out("evalposefree", models_dir, &db, path, &held, &src, &exclude))
        return 1;
    int *pick = malloc(((size_t)src->n_shapes + 1) * sizeof *pick), n_pick = 0;
    table *tables = calloc(PF_CONDITIONS + 1, sizeof *tables); /* + today's canonical */
    if (!pick || !tables)
        return 1;
    for (int i = 0; i < src->n_shapes; i++) {
        if (!sp_dataset_split_of(src->shapes[i].id) || sp_pf_half(src->shapes[i].id) != half ||
            (only_family && strcmp(only_family, src->shapes[i].family)))
            continue;
        int same = 0;
        for (int k = 0; k < n_pick; k++)
            same += !strcmp(src->shapes[pick[k]].family, src->shapes[i].family);
        if (same < per_family)
            pick[n_pick++] = i;
    }
    int bins_n[BINS] = {0};
    double bins_conf[BINS] = {0}, bins_right[BINS] = {0};
    int calibrated = sp_models_has_calibration(m), known_scans = 0;
    sp_progress pr;
    sp_progress_start(&pr, "posefree", n_pick * (only_condition ? 1 : PF_CONDITIONS + 1) +
                                           (unknown && !only_condition ? n_unknown : 0), 0);
    int done = 0, rc = 0;
    FILE *rows = scans_csv ? fopen(scans_csv, "w") : NULL;
    if (scans_csv && !rows) {
        fprintf(stderr, "evalposefree: cannot write %s: %s\n", scans_csv, strerror(errno));
        return 1;
    }
    if (rows)
        fprintf(rows, "condition,shape,family,found,family_right,up_error_deg,yaw_error_deg,"
                      "yaw_error_structure_deg,scale_error,part_iou,confidence,none\n");
    for (int k = 0; k < n_pick && !rc; k++) {
        const sp_cdb_shape *s = &src->shapes[pick[k]];
        const sp_family *fam = sp_catalogue_family(cat, s->family);
        int fi = (int)(fam - cat->families);
        sp_mesh mesh;
        snprintf(path, sizeof path, "%.1000s/%.300s", collection, s->source);
        if ((rc = sp_mesh_read(path, &mesh, &err)))
            break;
        for (int c = 0; c <= PF_CONDITIONS && !rc; c++) {
            if (only_condition && (c == PF_CONDITIONS || strcmp(only_condition, sp_pf_condition_names[c])))
                continue;
            sp_pf_transform t;
            uint64_t sd = seed + 31u * (uint64_t)pick[k];
            sp_pf_condition(c == PF_CONDITIONS ? PF_CANONICAL : c, sd + (uint64_t)c, &t);
            sp_parse_options po;
            sp_parse_options_default(&po);
            po.exclude_shape = exclude ? pick[k] : -1;
            po.frame = c == PF_CONDITIONS ? SP_FRAME_CANONICAL : SP_FRAME_AUTO;
            sp_pf_outcome o;
            if ((rc = sp_pf_run(m, &mesh, fam, s->family, sp_pf_shape_fold(cat, src, s),
                                sp_pf_yaw_fold(s->type), &t, &po, sd, full_resolution,
                                &o, &err)))
                break;
            add(&tables[c].all, &o);
            add(&tables[c].fam[fi], &o);
            if (rows)
                write_row(rows, c < PF_CONDITIONS ? sp_pf_condition_names[c] : "a_frame_canonical",
                          s->id, s->family, &o);
            if (c < PF_CONDITIONS && calibrated) {
                int b = (int)(o.confidence * BINS);
                b = b < 0 ? 0 : b >= BINS ? BINS - 1 : b;
                bins_n[b]++;
                bins_conf[b] += o.confidence;
                bins_right[b] += o.family_right;
                known_scans++;
            }
            sp_progress_update(&pr, ++done);
        }
        sp_mesh_clear(&mesh);
    }
    /* objects of no family: condition a and b alternately */
    acc unk = {0};
    for (int u = 0; unknown && !only_condition && u < n_unknown && !rc; u++) {
        sp_mesh mesh;
        if (unknown_files)
            snprintf(path, sizeof path, "%.1000s/%.299s", collection, unknown_files[u]);
        else
            snprintf(path, sizeof path, "%.1000s/unknown/unknown_%04d.ply", unknown, u);
        if ((rc = sp_mesh_read(path, &mesh, &err)))
            break;
        sp_pf_transform t;
        sp_pf_condition(u % 2 ? PF_YAW : PF_CANONICAL, seed + 7u * (uint64_t)u, &t);
        sp_parse_options po;
        sp_parse_options_default(&po);
        po.frame = SP_FRAME_AUTO;
        sp_pf_outcome o;
        rc = sp_pf_run(m, &mesh, NULL, NULL, 0, 0, &t, &po, seed + 7u * (uint64_t)u, full_resolution,
                       &o, &err);
        if (!rc)
            add(&unk, &o);
        if (!rc && rows) {
            char id[320];
            snprintf(id, sizeof id, "%s", unknown_files ? unknown_files[u] : "");
            if (!unknown_files)
                snprintf(id, sizeof id, "unknown_%04d", u);
            write_row(rows, u % 2 ? "unknown_b_yaw" : "unknown_a_canonical", id, "", &o);
        }
        sp_mesh_clear(&mesh);
        sp_progress_update(&pr, ++done);
    }
    if (rc) {
        fprintf(stderr, "evalposefree: %s\n", err.msg);
        return 1;
    }
    sp_progress_finish(&pr);
    if (rows && fclose(rows)) {
        fprintf(stderr, "evalposefree: cannot write %s\n", scans_csv);
        return 1;
    }
    printf("%-22s %-9s %4s %6s %6s %8s %6s %6s %6s %5s %6s\n", "condition", "family", "n",
           "family", "iou", "chamfer", "up5", "yaw20", "sc10", "none", "s/scan");
    for (int c = 0; c <= PF_CONDITIONS; c++) {
        const char *name = c < PF_CONDITIONS ? sp_pf_condition_names[c] : "a_frame_canonical";
        for (int f = 0; f < cat->n_families; f++)
            if (tables[c].fam[f].n)
                print_row(name, cat->families[f].name, &tables[c].fam[f]);
        print_row(name, "overall", &tables[c].all);
    }
    /* b-f together: the figures the goals are about */
    table moved = {0};
    for (int c = PF_YAW; c < PF_CONDITIONS; c++) {
        const acc *x = &tables[c].all;
#define SUM(fld) moved.all.fld += x->fld
        SUM(n); SUM(family); SUM(iou); SUM(chamfer); SUM(seconds); SUM(up_n); SUM(up_ok);
        SUM(yaw_n); SUM(yaw_ok); SUM(strict_n); SUM(strict_ok); SUM(scale_ok); SUM(flagged); SUM(up_err); SUM(yaw_err);
        SUM(scale_err);
        for (int f = 0; f < cat->n_families; f++) {
            const acc *y = &tables[c].fam[f];
            acc *z = &moved.fam[f];
            z->n += y->n, z->family += y->family, z->iou += y->iou, z->chamfer += y->chamfer;
            z->seconds += y->seconds, z->up_n += y->up_n, z->up_ok += y->up_ok;
            z->yaw_n += y->yaw_n, z->yaw_ok += y->yaw_ok, z->scale_ok += y->scale_ok;
            z->strict_n += y->strict_n, z->strict_ok += y->strict_ok;
            z->flagged += y->flagged, z->up_err += y->up_err, z->yaw_err += y->yaw_err;
            z->scale_err += y->scale_err;
        }
    }
    print_row("b-f", "overall", &moved.all);
    double ece = 0;
    cJSON *root = table_json(&moved, cat);
    cJSON_AddStringToObject(root, "overall_is", "conditions b to f together");
    cJSON *conds = cJSON_AddObjectToObject(root, "conditions");
    for (int c = 0; c <= PF_CONDITIONS; c++)
        cJSON_AddItemToObject(conds, c < PF_CONDITIONS ? sp_pf_condition_names[c]
                                                       : "a_frame_canonical",
                              table_json(&tables[c], cat));
    cJSON *ooc = cJSON_AddObjectToObject(root, "out_of_catalogue");
    cJSON_AddNumberToObject(ooc, "unknown_scans", unk.n);
    cJSON_AddNumberToObject(ooc, "unknown_flagged_none", unk.n ? (double)unk.flagged / unk.n : 0);
    int kn = 0, kf = 0;
    for (int c = 0; c < PF_CONDITIONS; c++)
        kn += tables[c].all.n, kf += tables[c].all.flagged;
    cJSON_AddNumberToObject(ooc, "known_scans", kn);
    cJSON_AddNumberToObject(ooc, "known_flagged_none", kn ? (double)kf / kn : 0);
    if (unknown_family)
        cJSON_AddStringToObject(ooc, "unknown_family", unknown_family);
    cJSON *cal = cJSON_AddObjectToObject(root, "calibration");
    cJSON_AddBoolToObject(cal, "calibrated", calibrated);
    cJSON *bins = cJSON_AddArrayToObject(cal, "bins");
    printf("calibration (known scans, a-f): bin  n  mean_confidence  accuracy\n");
    for (int b = 0; b < BINS; b++) {
        cJSON *o = cJSON_CreateObject();
        cJSON_AddNumberToObject(o, "lo", (double)b / BINS);
        cJSON_AddNumberToObject(o, "hi", (double)(b + 1) / BINS);
        cJSON_AddNumberToObject(o, "scans", bins_n[b]);
        double mc = bins_n[b] ? bins_conf[b] / bins_n[b] : 0, ac = bins_n[b] ? bins_right[b] / bins_n[b] : 0;
        cJSON_AddNumberToObject(o, "mean_confidence", mc);
        cJSON_AddNumberToObject(o, "accuracy", ac);
        cJSON_AddItemToArray(bins, o);
        if (known_scans)
            ece += (double)bins_n[b] / known_scans * fabs(mc - ac);
        if (bins_n[b])
            printf("  %.1f-%.1f %4d %6.3f %6.3f\n", (double)b / BINS, (double)(b + 1) / BINS,
                   bins_n[b], mc, ac);
    }
    cJSON_AddNumberToObject(cal, "expected_calibration_error", ece);
    printf("ECE %.4f; unknown flagged none %d/%d; known flagged none %d/%d\n", ece, unk.flagged,
           unk.n, kf, kn);
    cJSON_AddStringToObject(root, "held_out_from",
                            exclude ? "clusters.db (models older than the split: contaminated)"
                                    : "heldout.db (a clean split)");
    cJSON_AddNumberToObject(root, "shapes", n_pick);
    cJSON_AddNumberToObject(root, "per_family", per_family);
    cJSON_AddNumberToObject(root, "seed", (double)seed);
    sp_scan_options sensor;
    sp_scan_options_default(&sensor);
    char resolution[32];
    snprintf(resolution, sizeof resolution, "%dx%d",
             full_resolution ? sensor.width : SP_SCAN_TRAINING_WIDTH,
             full_resolution ? sensor.height : SP_SCAN_TRAINING_HEIGHT);
    cJSON_AddStringToObject(root, "scan_resolution", resolution);
    char *text = cJSON_Print(root);
    FILE *f = fopen(out, "w");
    if (!f || !text || fputs(text, f) < 0) {
        fprintf(stderr, "evalposefree: cannot write %s\n", out);
        rc = 1;
    }
    if (f)
        fclose(f);
    free(text);
    cJSON_Delete(root);
    free(pick);
    free(tables);
    free(unknown_files);
    sp_cdb_clear(&held);
    sp_cdb_clear(&db);
    sp_models_destroy(&m);
    return rc ? 1 : 0;
}
