/* evalrecovery - the recovery figures of DESIGN.md 9 on held-out shapes' virtual scans:
 * part IoU of the scan's points, Chamfer distance of the recovered mesh to the scanned
 * shape's complete mesh, Scan2CAD-style alignment, family accuracy of the retrieved shape
 * and seconds per scan by stage; beside them, on the same scans, the two baselines:
 * no_deform (the retrieved shape only scaled into the fitted box) and all_templates (no
 * classifier: every template of every family fitted, then the same retrieval).
 *
 *   evalrecovery [--models DIR] [--collection DIR] [--out FILE] [--per-family N] [--seed S]
 *                [--results DIR] [--choose-labels FILE]
 *
 * Labels from the retrieved mesh: every scan's points are scored with the labels of each
 * source (boxes, mesh, fused; core/recovery/label.h), split by sp_dataset_eval_half into a validation
 * half and a test half of the held-out shapes; "label_sources" in the report has the part
 * IoU of each source per family on each half and the source that wins each family on the
 * validation half (ties to the simpler: boxes, then mesh, then fused). --choose-labels FILE
 * writes that choice as models/label_sources.json (core/recovery/pipeline.h) with the validation figures.
 *
 * --results DIR keeps the main method's result of every scan as a result folder
 * (tools/lib/results.h) in DIR/<family>/<shape>/, with eval.json beside it (chamfer, part
 * IoU, alignment): what tools/contactsheet draws (make eval: reports/contact/).
 *
 * Part-instance IoU (part_instance_iou) scores the split of the scan's points into part
 * instances: each point's part (the result's point_parts, a template node) against the
 * true instance of the face it hit (sp_mesh_part_instances with a gap of INSTANCE_GAP of the
 * shape's diagonal), matched one to one as sp_part_instance_iou says.
 *
 * The split (tools/lib/split.h): models whose database records a clean split are measured
 * on the shapes of DIR/heldout.db, which the database never saw; models that predate the
 * split metadata are measured on the shapes of their own database that the rule holds out
 * (left out of retrieval), and the report says "split": "unknown: contaminated"; models
 * built with the test shapes (--no-split, or a split that disagrees) are refused.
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
#include "posefree.h"
#include "split.h"

#define CHAMFER_POINTS 2000
#define INSTANCE_GAP 0.01f /* as tools/evalcollection.c */

enum { MAIN, NO_DEFORM, ALL_TEMPLATES, N_METHODS };
static const char *const method_names[N_METHODS] = {"scanparse", "no_deform", "all_templates"};

typedef struct {
    char family[SP_NAME_MAX];
    int scans;
    double iou, inst, chamfer, aligned, family_right;
    double classify, fit, retrieve, deform, label, total;
} figures;

typedef struct {
    figures fam[SP_CATALOGUE_MAX_FAMILIES], all;
    int n_fam;
} table;

/* Part IoU by label source, per family and half (0 validation, 1 test). */
typedef struct {
    char family[SP_NAME_MAX];
    int scans[2];
    double iou[2][SP_LABEL_SOURCES];
} source_row;

typedef struct {
    source_row fam[SP_CATALOGUE_MAX_FAMILIES];
    int n_fam;
} source_table;

static source_row *source_row_of(source_table *t, const char *family)
{
    for (int i = 0; i < t->n_fam; i++)
        if (!strcmp(t->fam[i].family, family))
            return &t->fam[i];
    source_row *r = &t->fam[t->n_fam++];
    memset(r, 0, sizeof *r);
    snprintf(r->family, sizeof r->family, "%s", family);
    return r;
}

/* The validation winner; ties to the lower source (the simpler). */
static int chosen_source(const source_row *r)
{
    int best = SP_LABELS_BOXES;
    for (int k = 1; k < SP_LABEL_SOURCES; k++)
        if (r->iou[0][k] > r->iou[0][best] + 1e-12)
            best = k;
    return best;
}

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

/* The scan's points labelled by the result (labels: its point_labels or one of its
 * point_labels_by), as indices into the true family's labels. */
static double scan_iou_of(const sp_parse_result *r, const int *labels, const sp_scan *sc,
                          const sp_mesh *truth, const sp_family *fam)
{
    int *pred = malloc(sc->n * sizeof *pred), *gt = malloc(sc->n * sizeof *gt);
    double iou = 0;
    if (pred && gt) {
        for (size_t i = 0; i < sc->n; i++) {
            int p = labels[i];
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

static double scan_iou(const sp_parse_result *r, const sp_scan *sc, const sp_mesh *truth,
                       const sp_family *fam)
{
    return scan_iou_of(r, r->point_labels, sc, truth, fam);
}

/* Part-instance IoU of the scan's points (face_inst: the true mesh's face instances). */
static int scan_instance_iou(const sp_parse_result *r, const sp_scan *sc, const sp_mesh *truth,
                             const int32_t *face_inst, double *iou, sp_error *err)
{
    int *gt = malloc((sc->n + 1) * sizeof *gt);
    if (!gt)
        return sp_fail(err, SP_ENOMEM, "no memory for %zu points", sc->n);
    for (size_t i = 0; i < sc->n; i++) {
        int l = sc->label[i];
        gt[i] = l >= 0 && l < truth->n_labels ? face_inst[sc->face[i]] : -1;
    }
    int rc = sp_part_instance_iou(r->point_parts, gt, sc->n, iou, err);
    free(gt);
    return rc;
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

static void add(figures *f, double iou, double inst, double ch, int al, int fam_ok,
                const sp_parse_result *r)
{
    f->scans++;
    f->iou += iou;
    f->inst += inst;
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
    cJSON_AddNumberToObject(o, "part_instance_iou", 100 * f->inst / n);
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
/* One held-out shape, src->shapes[shape]: src is the models' database itself when the
 * split is unknown (the shape is then left out of retrieval), else the held-out file. */
static int evaluate_scan(const sp_models *m, const sp_cdb *db, const sp_cdb *src,
                         const char *collection, int shape, uint64_t seed, table *tables,
                         source_table *sources, const char *results, sp_error *err)
{
    const sp_cdb_shape *s = &src->shapes[shape];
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
    int32_t *face_inst = NULL;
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
    int n_inst;
    if (!(face_inst = malloc((truth.n_faces + 1) * sizeof *face_inst))) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for %zu faces", truth.n_faces);
        goto done;
    }
    if ((rc = sp_mesh_part_instances(&truth, INSTANCE_GAP * (float)diag, face_inst, &n_inst, err)))
        goto done;
    sp_scan_input in = {.xyz = sc.xyz, .n = sc.n, .has_sensor = 1};
    memcpy(in.sensor, sc.origin, sizeof in.sensor);
    for (int k = 0; k < 2; k++) {
        sp_parse_options po;
        sp_parse_options_default(&po);
        po.exclude_shape = src == db ? shape : -1;
        po.no_classifier = k == 1;
        if ((rc = sp_parse(m, &in, &po, &r[k], err)))
            goto done;
    }
    const sp_parse_result *main_r = &r[0], *all_r = &r[1];
    double iou = scan_iou(main_r, &sc, &truth, fam);
    double iou_all = scan_iou(all_r, &sc, &truth, fam), inst, inst_all;
    source_row *sr = source_row_of(sources, s->family);
    int half = sp_dataset_eval_half(s->id);
    sr->scans[half]++;
    for (int k = 0; k < SP_LABEL_SOURCES; k++)
        sr->iou[half][k] += scan_iou_of(main_r, main_r->point_labels_by[k], &sc, &truth, fam);
    if ((rc = scan_instance_iou(main_r, &sc, &truth, face_inst, &inst, err)) ||
        (rc = scan_instance_iou(all_r, &sc, &truth, face_inst, &inst_all, err)))
        goto done;
    if (main_r->shape >= 0 && (rc = no_deform_mesh(collection, db, main_r, &nd, err)))
        goto done;
    struct { const sp_parse_result *r; const sp_mesh *mesh; double iou, inst; } runs[N_METHODS] = {
        {main_r, &main_r->mesh, iou, inst}, {main_r, &nd, iou, inst},
        {all_r, &all_r->mesh, iou_all, inst_all}};
    for (int k = 0; k < N_METHODS; k++) {
        double ch = chamfer(runs[k].mesh, &ts, diag, err);
        if (isnan(ch))
            ch = 1.0; /* nothing recovered: the worst a unit-diagonal shape can score */
        int al = aligned(runs[k].mesh, &tb);
        int fam_ok = runs[k].r->shape >= 0 && !strcmp(db->shapes[runs[k].r->shape].family, s->family);
        add(row(&tables[k], s->family), runs[k].iou, runs[k].inst, ch, al, fam_ok, runs[k].r);
        add(&tables[k].all, runs[k].iou, runs[k].inst, ch, al, fam_ok, runs[k].r);
        if (k == MAIN && results && (rc = keep_result(results, s, main_r, &sc, ch, iou, al, err)))
            goto done;
    }
done:
    sp_parse_result_clear(&r[0]);
    sp_parse_result_clear(&r[1]);
    sp_samples_clear(&ts);
    free(face_inst);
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
    const char *choose = NULL;
    int per_family = 20;
    uint64_t seed = 4242;
    int bad = 0; /* a numeric value was refused (args.h said which) */
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            printf("usage: evalrecovery [--models DIR] [--collection DIR] [--out FILE]\n"
                   "                    [--per-family N] [--seed S] [--results DIR]\n"
                   "                    [--choose-labels FILE]\n");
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
        else if (!strcmp(a, "--choose-labels")) choose = v;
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
    /* the held-out shapes as calibrate and evalposefree draw them (tools/lib/posefree.h):
     * heldout.db under a clean split, else the database's own (src == &db: each is left
     * out of retrieval in evaluate_scan) */
    sp_cdb held;
    const sp_cdb *src;
    int exclude;
    if (sp_pf_held_out("evalrecovery", models_dir, &db, db_path, &held, &src, &exclude))
        return 1;
    sp_split_status split; /* for the report's "split" (the helper checked the same) */
    sp_split_check(&db, db_path, &split);
    /* the held-out shapes, at most per_family of each family, in database order */
    int *pick = malloc(((size_t)src->n_shapes + 1) * sizeof *pick), n_pick = 0;
    table *tables = calloc(N_METHODS, sizeof *tables);
    if (!pick || !tables) {
        fprintf(stderr, "evalrecovery: no memory\n");
        return 1;
    }
    for (int i = 0; i < src->n_shapes; i++) {
        if (!sp_dataset_split_of(src->shapes[i].id))
            continue;
        int same = 0;
        for (int k = 0; k < n_pick; k++)
            same += !strcmp(src->shapes[pick[k]].family, src->shapes[i].family);
        if (same < per_family)
            pick[n_pick++] = i;
    }
    static source_table sources;
    sp_progress pr;
    sp_progress_start(&pr, "recover", n_pick, 0);
    int rc = 0;
    for (int k = 0; k < n_pick && rc == 0; k++) {
        rc = evaluate_scan(m, &db, src, collection, pick[k], seed + (uint64_t)pick[k] * 31u,
                           tables, &sources, results, &err);
        sp_progress_update(&pr, k + 1);
    }
    if (rc) {
        fprintf(stderr, "evalrecovery: %s\n", err.msg);
        return 1;
    }
    sp_progress_finish(&pr);
    printf("%-10s %-14s %6s %9s %9s %9s %7s %7s %8s\n", "family", "method", "scans", "part_iou",
           "inst_iou", "chamfer", "align", "family", "s/scan");
    for (int f = 0; f <= tables[0].n_fam; f++)
        for (int k = 0; k < N_METHODS; k++) {
            const figures *x = f < tables[0].n_fam ? row(&tables[k], tables[0].fam[f].family)
                                                   : &tables[k].all;
            double n = x->scans ? x->scans : 1;
            printf("%-10s %-14s %6d %9.2f %9.2f %9.5f %7.3f %7.3f %8.3f\n",
                   f < tables[0].n_fam ? x->family : "overall", method_names[k], x->scans,
                   100 * x->iou / n, 100 * x->inst / n, x->chamfer / n, x->aligned / n, x->family_right / n,
                   x->total / n);
        }
    cJSON *root = table_json(&tables[MAIN]);
    cJSON *base = cJSON_AddObjectToObject(root, "baselines");
    cJSON_AddItemToObject(base, "no_deform", table_json(&tables[NO_DEFORM]));
    cJSON_AddItemToObject(base, "all_templates", table_json(&tables[ALL_TEMPLATES]));
    cJSON *ls = cJSON_AddObjectToObject(root, "label_sources");
    cJSON_AddStringToObject(ls, "rule", "per family, the source of the highest part IoU on the "
                            "validation half of the held-out scans (ties to boxes, then mesh); "
                            "the test half reports it");
    cJSON *halves[2] = {cJSON_AddObjectToObject(ls, "validation"),
                        cJSON_AddObjectToObject(ls, "test")};
    cJSON *chosen = cJSON_AddObjectToObject(ls, "chosen");
    cJSON *in_use = cJSON_AddObjectToObject(ls, "in_use");
    printf("\nlabel sources (part IoU on partial scans; validation | test half)\n");
    printf("%-10s %5s %7s %7s %7s | %5s %7s %7s %7s  chosen  in use\n", "family", "scans",
           "boxes", "mesh", "fused", "scans", "boxes", "mesh", "fused");
    for (int f = 0; f < sources.n_fam; f++) {
        const source_row *r = &sources.fam[f];
        double mean[2][SP_LABEL_SOURCES];
        for (int h = 0; h < 2; h++) {
            cJSON *o = cJSON_AddObjectToObject(halves[h], r->family);
            cJSON_AddNumberToObject(o, "scans", r->scans[h]);
            for (int k = 0; k < SP_LABEL_SOURCES; k++) {
                mean[h][k] = r->scans[h] ? 100 * r->iou[h][k] / r->scans[h] : 0;
                cJSON_AddNumberToObject(o, sp_label_source_name(k), mean[h][k]);
            }
        }
        source_row avg = *r;
        for (int k = 0; k < SP_LABEL_SOURCES; k++)
            avg.iou[0][k] = mean[0][k];
        int c = chosen_source(&avg);
        cJSON_AddStringToObject(chosen, r->family, sp_label_source_name(c));
        cJSON_AddStringToObject(in_use, r->family,
                                sp_label_source_name(sp_models_label_source(m, r->family)));
        printf("%-10s %5d %7.2f %7.2f %7.2f | %5d %7.2f %7.2f %7.2f  %-6s  %s\n", r->family,
               r->scans[0], mean[0][0], mean[0][1], mean[0][2], r->scans[1], mean[1][0],
               mean[1][1], mean[1][2], sp_label_source_name(c),
               sp_label_source_name(sp_models_label_source(m, r->family)));
    }
    if (choose) {
        cJSON *lj = cJSON_CreateObject();
        cJSON_AddStringToObject(lj, "chosen_on", "tools/evalrecovery --choose-labels: the "
                                "validation half of the held-out scans (sp_dataset_eval_half)");
        cJSON_AddItemReferenceToObject(lj, "families", chosen);
        cJSON_AddItemReferenceToObject(lj, "validation", halves[0]);
        char *lt = cJSON_Print(lj);
        FILE *lf = fopen(choose, "w");
        if (!lf || !lt || fputs(lt, lf) < 0 || fputc('\n', lf) == EOF) {
            fprintf(stderr, "evalrecovery: cannot write %s\n", choose);
            rc = 1;
        }
        if (lf && fclose(lf))
            rc = 1;
        free(lt);
        cJSON_Delete(lj);
        if (!rc)
            fprintf(stderr, "evalrecovery: wrote the label sources chosen to %s\n", choose);
    }
    cJSON_AddItemToObject(root, "split", sp_split_json(&split));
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
    sp_cdb_clear(&held);
    sp_models_destroy(&m);
    return rc ? 1 : 0;
}
