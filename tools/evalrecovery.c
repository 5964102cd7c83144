/* evalrecovery - the recovery figures of DESIGN.md 9 on held-out shapes' virtual scans:
 * part IoU of the scan's points, Chamfer distance of the recovered mesh to the scanned
 * shape's complete mesh, Scan2CAD-style alignment, family accuracy of the retrieved shape
 * and seconds per scan by stage; beside them, on the same scans, the two baselines:
 * no_deform (the retrieved shape only scaled into the fitted box) and all_templates (no
 * classifier: every template of every family fitted, then the same retrieval).
 *
 *   evalrecovery [--models DIR] [--collection DIR] [--out FILE] [--per-family N] [--seed S]
 *                [--results DIR]
 *
 * --results DIR keeps the main method's result of every scan as a result folder
 * (tools/lib/results.h) in DIR/<family>/<shape>/, with eval.json beside it (chamfer, part
 * IoU, alignment): what tools/contactsheet draws (make eval: reports/contact/).
 *
 * Held-out shapes are those the classifier did not train on (tools/lib/dataset.h's split);
 * retrieval leaves the scanned shape itself out. */
#include <cJSON.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "args.h"
#include "bvh.h"
#include "label.h"
#include "clusterdb.h"
#include "dataset.h"
#include "meshio.h"
#include "pipeline.h"
#include "chamfer.h"
#include "progress.h"
#include "results.h"
#include "sample.h"
#include "scan.h"

#define CHAMFER_POINTS 2000

enum { MAIN, NO_DEFORM, ALL_TEMPLATES, N_METHODS };
static const char *const method_names[N_METHODS] = {"scanparse", "no_deform", "all_templates"};

typedef struct {
    char family[SP_NAME_MAX];
    int scans;
    double iou, chamfer, aligned, family_right;
    double classify, fit, retrieve, deform, label, total;
} figures;

typedef struct {
    figures fam[SP_CATALOGUE_MAX_FAMILIES], all;
    int n_fam;
} table;

static figures *row(table *t, const char *family)
{
    for (int i = 0; i < t->n_fam; i++)
        if (!strcmp(t->fam[i].family, family))
            return &t->fam[i];
    figures *f = &t->fam[t->n_fam++];
    memset(f, 0, sizeof *f);
    snprintf(f->family, sizeof f->family, "%s", family);
    return f;
}

/* Symmetric Chamfer on the true shape normalised to unit bounding-box diagonal. */
static double chamfer(const sp_mesh *recovered, const sp_samples *truth, double diag, sp_error *err)
{
    sp_samples s;
    if (recovered->n_faces == 0 || sp_sample_surface(recovered, CHAMFER_POINTS, 5, &s, err))
        return NAN;
    double c = sp_chamfer_points(s.xyz, s.n, truth->xyz, truth->n) / (diag * diag);
    sp_samples_clear(&s);
    return c;
}

/* Scan2CAD: centre within 0.2 m and extent within 20% on every axis. */
static int aligned(const sp_mesh *recovered, const sp_bounds *truth)
{
    if (recovered->n_vertices == 0)
        return 0;
    sp_bounds b = sp_mesh_bounds(recovered);
    double d2 = 0;
    int ok = 1;
    for (int k = 0; k < 3; k++) {
        double c = 0.5 * (b.lo[k] + b.hi[k]) - 0.5 * (truth->lo[k] + truth->hi[k]);
        d2 += c * c;
        double e = b.hi[k] - b.lo[k], t = truth->hi[k] - truth->lo[k];
        ok &= t > 0 ? fabs(e - t) <= 0.2 * t : e < 0.01;
    }
    return ok && sqrt(d2) <= 0.2;
}

static int label_in(const sp_family *f, const char *name)
{
    for (int i = 0; i < f->n_labels; i++)
        if (!strcmp(f->labels[i], name))
            return i;
    return -1;
}

/* The scan's points labelled by the result, as indices into the true family's labels. */
static double scan_iou(const sp_parse_result *r, const sp_scan *sc, const sp_mesh *truth,
                       const sp_family *fam)
{
    int *pred = malloc(sc->n * sizeof *pred), *gt = malloc(sc->n * sizeof *gt);
    double iou = 0;
    if (pred && gt) {
        for (size_t i = 0; i < sc->n; i++) {
            int p = r->point_labels[i];
            pred[i] = p >= 0 ? label_in(fam, r->label_names[p]) : -1;
            int l = sc->label[i];
            gt[i] = l >= 0 && l < truth->n_labels ? label_in(fam, truth->label_names[l]) : -1;
        }
        iou = sp_part_iou(pred, gt, sc->n, fam->n_labels);
    }
    free(pred);
    free(gt);
    return iou;
}

/* The retrieved shape's own mesh, scaled and moved per axis into the fitted boxes' box. */
static int no_deform_mesh(const char *collection, const sp_cdb *db, const sp_parse_result *r,
                          sp_mesh *out, sp_error *err)
{
    char path[1400];
    snprintf(path, sizeof path, "%.1000s/%.300s", collection, db->shapes[r->shape].source);
    if (sp_mesh_read(path, out, err))
        return err->code;
    sp_bounds from = sp_mesh_bounds(out), to = sp_bounds_of_boxes(r->boxes, (size_t)r->n_boxes);
    for (size_t i = 0; i < out->n_vertices; i++)
        for (int k = 0; k < 3; k++) {
            float span = from.hi[k] - from.lo[k];
            float u = span > 0 ? (out->v[3 * i + k] - from.lo[k]) / span : 0.5f;
            out->v[3 * i + k] = to.lo[k] + u * (to.hi[k] - to.lo[k]);
        }
    return 0;
}

static void add(figures *f, double iou, double ch, int al, int fam_ok, const sp_parse_result *r)
{
    f->scans++;
    f->iou += iou;
    f->chamfer += ch;
    f->aligned += al;
    f->family_right += fam_ok;
    f->classify += r->seconds.classify;
    f->fit += r->seconds.fit;
    f->retrieve += r->seconds.retrieve;
    f->deform += r->seconds.deform;
    f->label += r->seconds.label;
    f->total += r->seconds.total;
}

static cJSON *figures_json(const figures *f)
{
    cJSON *o = cJSON_CreateObject();
    double n = f->scans ? f->scans : 1;
    cJSON_AddNumberToObject(o, "scans", f->scans);
    cJSON_AddNumberToObject(o, "part_iou_partial", 100 * f->iou / n);
    cJSON_AddNumberToObject(o, "chamfer", f->chamfer / n);
    cJSON_AddNumberToObject(o, "alignment_accuracy", f->aligned / n);
    cJSON_AddNumberToObject(o, "family_accuracy", f->family_right / n);
    cJSON *s = cJSON_AddObjectToObject(o, "seconds_per_scan");
    cJSON_AddNumberToObject(s, "classify", f->classify / n);
    cJSON_AddNumberToObject(s, "fit", f->fit / n);
    cJSON_AddNumberToObject(s, "retrieve", f->retrieve / n);
    cJSON_AddNumberToObject(s, "deform", f->deform / n);
    cJSON_AddNumberToObject(s, "label", f->label / n);
    cJSON_AddNumberToObject(s, "total", f->total / n);
    return o;
}

static cJSON *table_json(const table *t)
{
    cJSON *o = cJSON_CreateObject(), *fams = cJSON_AddObjectToObject(o, "families");
    for (int i = 0; i < t->n_fam; i++)
        cJSON_AddItemToObject(fams, t->fam[i].family, figures_json(&t->fam[i]));
    cJSON_AddItemToObject(o, "overall", figures_json(&t->all));
    return o;
}

/* DIR/<family>/<shape>/: the result files and eval.json with the scan's figures. */
static int keep_result(const char *dir, const sp_cdb_shape *s, const sp_parse_result *r,
                       const sp_scan *sc, double chamfer_v, double iou, int al, sp_error *err)
{
    char path[1400];
    snprintf(path, sizeof path, "%.1000s/%.60s", dir, s->family);
    if ((mkdir(dir, 0755) && errno != EEXIST) || (mkdir(path, 0755) && errno != EEXIST))
        return sp_fail(err, SP_EIO, "%s: %s", path, strerror(errno));
    snprintf(path, sizeof path, "%.1000s/%.60s/%.100s", dir, s->family, s->id);
    int rc = sp_results_write(path, r, sc->xyz, sc->n, err);
    if (rc)
        return rc;
    cJSON *o = cJSON_CreateObject();
    cJSON_AddStringToObject(o, "shape", s->id);
    cJSON_AddStringToObject(o, "family", s->family);
    cJSON_AddNumberToObject(o, "chamfer", chamfer_v);
    cJSON_AddNumberToObject(o, "part_iou_partial", 100 * iou);
    cJSON_AddBoolToObject(o, "aligned", al);
    cJSON_AddNumberToObject(o, "scan_points", (double)sc->n);
    char *text = cJSON_Print(o);
    cJSON_Delete(o);
    snprintf(path, sizeof path, "%.1000s/%.60s/%.100s/eval.json", dir, s->family, s->id);
    FILE *f = fopen(path, "w");
    int ok = f && text && fputs(text, f) >= 0;
    if (f && fclose(f))
        ok = 0;
    free(text);
    return ok ? 0 : sp_fail(err, SP_EIO, "%s: cannot write", path);
}

/* One held-out scan through the three methods. */
static int evaluate_scan(const sp_models *m, const sp_cdb *db, const char *collection, int shape,
                         uint64_t seed, table *tables, const char *results, sp_error *err)
{
    const sp_cdb_shape *s = &db->shapes[shape];
    const sp_family *fam = sp_catalogue_family(sp_models_catalogue(m), s->family);
    char path[1400];
    snprintf(path, sizeof path, "%.1000s/%.300s", collection, s->source);
    sp_mesh truth, nd;
    sp_mesh_init(&truth);
    sp_mesh_init(&nd);
    sp_bvh *bvh = NULL;
    sp_scan sc;
    sp_scan_init(&sc);
    sp_samples ts = {0};
    sp_parse_result r[2];
    sp_parse_result_init(&r[0]);
    sp_parse_result_init(&r[1]);
    int rc = sp_mesh_read(path, &truth, err);
    if (rc || !(bvh = sp_bvh_new(&truth, err)))
        goto done;
    sp_scan_options so;
    sp_bounds object = sp_mesh_bounds(&truth);
    sp_dataset_scan_options(&object, &so);
    for (int attempt = 0; attempt < 8; attempt++)
        if ((rc = sp_scan_render(bvh, &truth, &so, seed + 7919u * (uint64_t)attempt, &sc, err)) ||
            sc.n >= 64)
            break;
    if (rc || (rc = sp_sample_surface(&truth, CHAMFER_POINTS, 3, &ts, err)))
        goto done;
    if (sc.n < 64) {
        rc = sp_fail(err, SP_EINVAL, "%s: no scan with 64 points in 8 tries", s->id);
        goto done;
    }
    sp_bounds tb = sp_mesh_bounds(&truth);
    double diag = sp_bounds_diagonal(&tb);
    sp_scan_input in = {.xyz = sc.xyz, .n = sc.n, .has_sensor = 1};
    memcpy(in.sensor, sc.origin, sizeof in.sensor);
    for (int k = 0; k < 2; k++) {
        sp_parse_options po;
        sp_parse_options_default(&po);
        po.exclude_shape = shape;
        po.no_classifier = k == 1;
        if ((rc = sp_parse(m, &in, &po, &r[k], err)))
            goto done;
    }
    const sp_parse_result *main_r = &r[0], *all_r = &r[1];
    double iou = scan_iou(main_r, &sc, &truth, fam);
    double iou_all = scan_iou(all_r, &sc, &truth, fam);
    if (main_r->shape >= 0 && (rc = no_deform_mesh(collection, db, main_r, &nd, err)))
        goto done;
    struct { const sp_parse_result *r; const sp_mesh *mesh; double iou; } runs[N_METHODS] = {
        {main_r, &main_r->mesh, iou}, {main_r, &nd, iou}, {all_r, &all_r->mesh, iou_all}};
    for (int k = 0; k < N_METHODS; k++) {
        double ch = chamfer(runs[k].mesh, &ts, diag, err);
        if (isnan(ch))
            ch = 1.0; /* nothing recovered: the worst a unit-diagonal shape can score */
        int al = aligned(runs[k].mesh, &tb);
        int fam_ok = runs[k].r->shape >= 0 && !strcmp(db->shapes[runs[k].r->shape].family, s->family);
        add(row(&tables[k], s->family), runs[k].iou, ch, al, fam_ok, runs[k].r);
        add(&tables[k].all, runs[k].iou, ch, al, fam_ok, runs[k].r);
        if (k == MAIN && results && (rc = keep_result(results, s, main_r, &sc, ch, iou, al, err)))
            goto done;
    }
done:
    sp_parse_result_clear(&r[0]);
    sp_parse_result_clear(&r[1]);
    sp_samples_clear(&ts);
    sp_scan_clear(&sc);
    sp_bvh_destroy(&bvh);
    sp_mesh_clear(&truth);
    sp_mesh_clear(&nd);
    return rc;
}

int main(int argc, char **argv)
{
    const char *models_dir = "models", *collection = "build/collection",
               *out = "reports/recovery.json", *results = NULL;
    int per_family = 20;
    uint64_t seed = 4242;
    int bad = 0; /* a numeric value was refused (args.h said which) */
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            printf("usage: evalrecovery [--models DIR] [--collection DIR] [--out FILE]\n"
                   "                    [--per-family N] [--seed S] [--results DIR]\n");
            return 0;
        }
        if (!v) {
            fprintf(stderr, "evalrecovery: %s needs a value\n", a);
            return 2;
        }
        i++;
        if (!strcmp(a, "--models")) models_dir = v;
        else if (!strcmp(a, "--collection")) collection = v;
        else if (!strcmp(a, "--out")) out = v;
        else if (!strcmp(a, "--per-family"))
            bad |= sp_arg_int("evalrecovery", a, v, 0, INT_MAX, &per_family);
        else if (!strcmp(a, "--seed"))
            bad |= sp_arg_u64("evalrecovery", a, v, &seed);
        else if (!strcmp(a, "--results")) results = v;
        else {
            fprintf(stderr, "evalrecovery: unknown option %s\n", a);
            return 2;
        }
    }
    if (bad)
        return 2;
    sp_error err = {0};
    sp_models *m = sp_models_load(models_dir, collection, &err);
    char db_path[1200];
    snprintf(db_path, sizeof db_path, "%.1000s/clusters.db", models_dir);
    sp_cdb db;
    if (!m || sp_cdb_read(db_path, &db, &err)) {
        fprintf(stderr, "evalrecovery: %s\n", err.msg);
        return 1;
    }
    if (!sp_models_has_classifier(m))
        fprintf(stderr, "evalrecovery: no net.weights in %s: the main method fits every template "
                "too\n", models_dir);
    /* the held-out shapes, at most per_family of each family, in database order */
    int *pick = malloc(((size_t)db.n_shapes + 1) * sizeof *pick), n_pick = 0;
    table *tables = calloc(N_METHODS, sizeof *tables);
    if (!pick || !tables) {
        fprintf(stderr, "evalrecovery: no memory\n");
        return 1;
    }
    for (int i = 0; i < db.n_shapes; i++) {
        if (!sp_dataset_split_of(db.shapes[i].id))
            continue;
        int same = 0;
        for (int k = 0; k < n_pick; k++)
            same += !strcmp(db.shapes[pick[k]].family, db.shapes[i].family);
        if (same < per_family)
            pick[n_pick++] = i;
    }
    sp_progress pr;
    sp_progress_start(&pr, "recover", n_pick, 0);
    int rc = 0;
    for (int k = 0; k < n_pick && rc == 0; k++) {
        rc = evaluate_scan(m, &db, collection, pick[k], seed + (uint64_t)pick[k] * 31u, tables,
                            results, &err);
        sp_progress_update(&pr, k + 1);
    }
    if (rc) {
        fprintf(stderr, "evalrecovery: %s\n", err.msg);
        return 1;
    }
    sp_progress_finish(&pr);
    printf("%-10s %-14s %6s %9s %9s %7s %7s %8s\n", "family", "method", "scans", "part_iou",
           "chamfer", "align", "family", "s/scan");
    for (int f = 0; f <= tables[0].n_fam; f++)
        for (int k = 0; k < N_METHODS; k++) {
            const figures *x = f < tables[0].n_fam ? row(&tables[k], tables[0].fam[f].family)
                                                   : &tables[k].all;
            double n = x->scans ? x->scans : 1;
            printf("%-10s %-14s %6d %9.2f %9.5f %7.3f %7.3f %8.3f\n",
                   f < tables[0].n_fam ? x->family : "overall", method_names[k], x->scans,
                   100 * x->iou / n, x->chamfer / n, x->aligned / n, x->family_right / n,
                   x->total / n);
        }
    cJSON *root = table_json(&tables[MAIN]);
    cJSON *base = cJSON_AddObjectToObject(root, "baselines");
    cJSON_AddItemToObject(base, "no_deform", table_json(&tables[NO_DEFORM]));
    cJSON_AddItemToObject(base, "all_templates", table_json(&tables[ALL_TEMPLATES]));
    cJSON_AddNumberToObject(root, "held_out_scans", n_pick);
    cJSON_AddNumberToObject(root, "seed", (double)seed);
    cJSON_AddBoolToObject(root, "classifier", sp_models_has_classifier(m));
    char *text = cJSON_Print(root);
    FILE *f = fopen(out, "w");
    if (!f || !text || fputs(text, f) < 0) {
        fprintf(stderr, "evalrecovery: cannot write %s\n", out);
        rc = 1;
    }
    if (f)
        fclose(f);
    free(text);
    cJSON_Delete(root);
    free(pick);
    free(tables);
    sp_cdb_clear(&db);
    sp_models_destroy(&m);
    return rc ? 1 : 0;
}
