/* evalcollection - how well the cluster database organises its collection (issue 3's
 * figures): per family and overall, template selection accuracy against the generator's
 * structural type, ShapeNet-part IoU of each shape's surface samples labelled by the
 * nearest box of its best fit against the mesh's face labels, part-instance IoU of the same
 * samples (each sample's nearest box against the mesh's part instances, sp_mesh_part_instances
 * with a gap of INSTANCE_GAP of the shape's diagonal; matched as sp_part_instance_iou says),
 * the shape count and the fitting time per shape. Prints a table beside the paper's figures
 * and writes JSON.
 *
 * With a clean split (tools/lib/split.h) the shapes are the database's and those of the
 * held-out file beside it (heldout.db, fitted the same way), so every shape of the
 * collection is measured as before; "split" in the report says which case it was.
 *
 *   evalcollection [--db FILE] [--collection DIR] [--templates DIR] [--out FILE]
 *                  [--points N] [--seed S] [--verbose]
 * --verbose also prints one line per shape: style, type, best template, IoU and each label's
 * IoU. The report gives per family each label's mean IoU over the shapes that have it
 * (label_iou, label_shapes), to show which part loses. */
#include <cJSON.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "args.h"
#include "clusterdb.h"
#include "fit.h"
#include "label.h"
#include "mesh.h"
#include "meshio.h"
#include "sample.h"
#include "split.h"
#include "template.h"

/* Pieces of one label closer than this (a fraction of the shape's diagonal) are one true
 * part instance: a leg and its foot glide are one leg, two legs a chair-width apart two. */
#define INSTANCE_GAP 0.01f

typedef struct {
    char name[SP_NAME_MAX];
    int shapes, typed, right;
    double iou_sum, inst_sum, seconds;
    int iou_count;
    /* per label of the family: the sum of its IoU over the shapes where either side has
     * it, and their number */
    double label_sum[SP_FAMILY_MAX_LABELS];
    int label_shapes[SP_FAMILY_MAX_LABELS];
} family_stats;

/* ShapeNet-part figures of the paper's Table 1 (its method), for the table. */
static double paper_iou(const char *family)
{
    static const struct { const char *f; double v; } t[] = {
        {"chair", 87.37}, {"table", 88.62}, {"mug", 94.06}, {"lamp", 78.03}, {"airplane", 76.71}};
    for (size_t i = 0; i < sizeof t / sizeof t[0]; i++)
        if (!strcmp(t[i].f, family))
            return t[i].v;
    return -1;
}

static int label_index(const sp_family *f, const char *name)
{
    for (int i = 0; i < f->n_labels; i++)
        if (!strcmp(f->labels[i], name))
            return i;
    return -1;
}

/* IoU of one shape, or -1 when it cannot be measured (no labelled faces); its part-instance
 * IoU through *inst and each of its family's labels' IoU through per_label
 * (sp_part_iou_by_label). */
static double shape_iou(const sp_catalogue *c, const sp_cdb *db, const sp_cdb_shape *s,
                        const char *dir, int points, uint64_t seed, double *inst,
                        double *per_label, sp_error *err)
{
    const sp_family *fam = sp_catalogue_family(c, s->family);
    const sp_cdb_fit *fit = &s->fits[s->best_fit];
    const sp_template *t = sp_catalogue_template(c, db->template_names[fit->template_index]);
    if (!fam || !t) {
        sp_fail(err, SP_EINVAL, "%s: family or template missing from the catalogue", s->id);
        return -2;
    }
    char path[1024];
    snprintf(path, sizeof path, "%.700s/%.300s", dir, s->source);
    sp_mesh m;
    sp_mesh_init(&m);
    if (sp_mesh_read(path, &m, err))
        return -2;
    sp_samples smp;
    int rc = sp_sample_surface(&m, (size_t)points, seed, &smp, err);
    if (rc) {
        sp_mesh_clear(&m);
        return -2;
    }
    int *truth = malloc(smp.n * sizeof *truth), *pred = malloc(smp.n * sizeof *pred);
    int32_t *face_inst = malloc((m.n_faces + 1) * sizeof *face_inst);
    double iou = -1;
    if (!truth || !pred || !face_inst) {
        sp_fail(err, SP_ENOMEM, "no memory");
        iou = -2;
        goto done;
    }
    int labelled = 0;
    for (size_t i = 0; i < smp.n; i++) {
        int l = smp.label[i];
        truth[i] = l >= 0 && l < m.n_labels ? label_index(fam, m.label_names[l]) : -1;
        labelled += truth[i] >= 0;
    }
    if (!labelled)
        goto done;
    sp_box nb[SP_TEMPLATE_MAX_NODES], boxes[SP_TEMPLATE_MAX_NODES];
    int box_labels[SP_TEMPLATE_MAX_NODES];
    sp_frame fr = {{s->frame_centre[0], s->frame_centre[1], s->frame_centre[2]}, s->frame_scale};
    sp_template_instantiate(t, fit->params, nb);
    for (int k = 0; k < t->n_nodes; k++) {
        sp_frame_box_to_caller(&fr, &nb[k], &boxes[k]);
        box_labels[k] = label_index(fam, t->nodes[k].label);
    }
    sp_label_by_boxes(boxes, box_labels, t->n_nodes, smp.xyz, smp.n, pred);
    iou = sp_part_iou_by_label(pred, truth, smp.n, fam->n_labels, per_label);
    /* instances: the samples' true pieces against their nearest boxes */
    sp_bounds mb = sp_mesh_bounds(&m);
    int n_inst;
    if (sp_mesh_part_instances(&m, INSTANCE_GAP * sp_bounds_diagonal(&mb), face_inst, &n_inst,
                               err)) {
        iou = -2;
        goto done;
    }
    for (size_t i = 0; i < smp.n; i++)
        truth[i] = truth[i] >= 0 ? face_inst[smp.face[i]] : -1;
    sp_label_nearest_box(boxes, t->n_nodes, smp.xyz, smp.n, pred);
    for (size_t i = 0; i < smp.n; i++) /* a box that is a piece of another's part is that part */
        pred[i] = pred[i] >= 0 ? t->nodes[pred[i]].instance : -1;
    if (sp_part_instance_iou(pred, truth, smp.n, inst, err))
        iou = -2;
done:
    free(truth);
    free(pred);
    free(face_inst);
    sp_samples_clear(&smp);
    sp_mesh_clear(&m);
    return iou;
}

static void add_figures(cJSON *obj, const family_stats *f)
{
    cJSON_AddNumberToObject(obj, "shapes", f->shapes);
    cJSON_AddNumberToObject(obj, "typed_shapes", f->typed);
    if (f->typed)
        cJSON_AddNumberToObject(obj, "selection_accuracy", (double)f->right / f->typed);
    else
        cJSON_AddNullToObject(obj, "selection_accuracy");
    if (f->iou_count) {
        cJSON_AddNumberToObject(obj, "part_iou", 100.0 * f->iou_sum / f->iou_count);
        cJSON_AddNumberToObject(obj, "part_instance_iou", 100.0 * f->inst_sum / f->iou_count);
    } else {
        cJSON_AddNullToObject(obj, "part_iou");
        cJSON_AddNullToObject(obj, "part_instance_iou");
    }
    cJSON_AddNumberToObject(obj, "seconds_per_shape", f->shapes ? f->seconds / f->shapes : 0);
}

/* Per label, its mean IoU over the shapes where the truth or the boxes have it (so a label
 * few shapes have reads as those shapes saw it, not as a 1 for every other shape), and
 * their number. */
static void add_label_figures(cJSON *obj, const family_stats *f, const sp_family *fam)
{
    cJSON *iou = cJSON_AddObjectToObject(obj, "label_iou");
    cJSON *count = cJSON_AddObjectToObject(obj, "label_shapes");
    for (int l = 0; fam && l < fam->n_labels; l++) {
        if (f->label_shapes[l])
            cJSON_AddNumberToObject(iou, fam->labels[l], 100.0 * f->label_sum[l] / f->label_shapes[l]);
        else
            cJSON_AddNullToObject(iou, fam->labels[l]);
        cJSON_AddNumberToObject(count, fam->labels[l], f->label_shapes[l]);
    }
}

/* --verbose: one shape's style, type, best template, IoU and its labels' IoUs ("-" for a
 * label neither side has). */
static void print_shape_line(const sp_cdb_shape *s, const char *best, double iou,
                             const double *per_label, const sp_family *fam)
{
    printf("%-16s %-10s type %-20s best %-20s iou %.3f", s->id, s->style, s->type, best, iou);
    for (int l = 0; fam && iou >= 0 && l < fam->n_labels; l++) {
        if (per_label[l] >= 0)
            printf(" %s %.2f", fam->labels[l], per_label[l]);
        else
            printf(" %s -", fam->labels[l]);
    }
    printf("\n");
}

static void print_row(const family_stats *f)
{
    double p = paper_iou(f->name);
    char paper[16] = "-", sel[16] = "-", iou[16] = "-", inst[16] = "-";
    if (p > 0)
        snprintf(paper, sizeof paper, "%.2f", p);
    if (f->typed)
        snprintf(sel, sizeof sel, "%.3f", (double)f->right / f->typed);
    if (f->iou_count) {
        snprintf(iou, sizeof iou, "%.2f", 100.0 * f->iou_sum / f->iou_count);
        snprintf(inst, sizeof inst, "%.2f", 100.0 * f->inst_sum / f->iou_count);
    }
    printf("%-10s %7d %10s %9s %9s %11s %9.3f\n", f->name, f->shapes, sel, iou, inst, paper,
           f->shapes ? f->seconds / f->shapes : 0);
}

int main(int argc, char **argv)
{
    const char *db_path = "models/clusters.db", *dir = "build/collection",
               *tdir = "models/templates", *out = "reports/collection.json";
    int points = 2000, verbose = 0;
    uint64_t seed = 7;
    int bad = 0; /* a numeric value was refused (args.h said which) */
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            printf("usage: evalcollection [--db FILE] [--collection DIR] [--templates DIR]\n"
                   "                      [--out FILE] [--points N] [--seed S] [--verbose]\n");
            return 0;
        }
        if (!strcmp(a, "--verbose")) {
            verbose = 1;
            continue;
        }
        if (!v) {
            fprintf(stderr, "evalcollection: %s needs a value\n", a);
            return 2;
        }
        i++;
        if (!strcmp(a, "--db")) db_path = v;
        else if (!strcmp(a, "--collection")) dir = v;
        else if (!strcmp(a, "--templates")) tdir = v;
        else if (!strcmp(a, "--out")) out = v;
        else if (!strcmp(a, "--points"))
            bad |= sp_arg_int("evalcollection", a, v, 0, INT_MAX, &points);
        else if (!strcmp(a, "--seed"))
            bad |= sp_arg_u64("evalcollection", a, v, &seed);
        else {
            fprintf(stderr, "evalcollection: unknown option %s\n", a);
            return 2;
        }
    }
    if (bad)
        return 2;
    sp_error err = {0};
    sp_catalogue c;
    sp_cdb db;
    if (sp_catalogue_load(tdir, &c, &err)) {
        fprintf(stderr, "evalcollection: %s\n", err.msg);
        return 1;
    }
    if (sp_cdb_read(db_path, &db, &err)) {
        fprintf(stderr, "evalcollection: %s\n", err.msg);
        sp_catalogue_clear(&c);
        return 1;
    }
    sp_split_status split;
    sp_split_check(&db, db_path, &split);
    if (split.state != SP_SPLIT_CLEAN)
        fprintf(stderr, "evalcollection: note: %s\n", split.message);
    if (split.state == SP_SPLIT_CLEAN) {
        /* the held-out shapes join the measured ones (same template table, appended) */
        char held_path[1200];
        const char *slash = strrchr(db_path, '/');
        snprintf(held_path, sizeof held_path, "%.*sheldout.db",
                 slash ? (int)(slash - db_path) + 1 : 0, db_path);
        sp_cdb held;
        if (sp_cdb_read(held_path, &held, &err)) {
            fprintf(stderr, "evalcollection: %s\n", err.msg);
            return 1;
        }
        sp_cdb_shape *grown = realloc(db.shapes, ((size_t)db.n_shapes + held.n_shapes + 1) *
                                                     sizeof *grown);
        if (!grown || held.n_templates != db.n_templates) {
            fprintf(stderr, "evalcollection: %s: %s\n", held_path,
                    grown ? "another template table than the database's" : "no memory");
            return 1;
        }
        db.shapes = grown;
        memcpy(db.shapes + db.n_shapes, held.shapes, (size_t)held.n_shapes * sizeof *grown);
        db.n_shapes += held.n_shapes;
        sp_cdb_clear(&held);
    }
    family_stats fams[SP_CATALOGUE_MAX_FAMILIES + 1];
    memset(fams, 0, sizeof fams);
    int n_fams = 0, rc = 0;
    family_stats *all = &fams[SP_CATALOGUE_MAX_FAMILIES];
    snprintf(all->name, sizeof all->name, "overall");
    double *ious = malloc(((size_t)db.n_shapes + 1) * sizeof *ious);
    double *insts = calloc((size_t)db.n_shapes + 1, sizeof *insts);
    double *label_ious = malloc(((size_t)db.n_shapes + 1) * SP_FAMILY_MAX_LABELS *
                                sizeof *label_ious);
    if (!ious || !insts || !label_ious) {
        fprintf(stderr, "evalcollection: no memory\n");
        return 1;
    }
#pragma omp parallel for schedule(dynamic, 4)
    for (int i = 0; i < db.n_shapes; i++) {
        sp_error e = {0};
        ious[i] = shape_iou(&c, &db, &db.shapes[i], dir, points, seed + (uint64_t)i, &insts[i],
                            &label_ious[(size_t)i * SP_FAMILY_MAX_LABELS], &e);
        if (ious[i] < -1.5) {
#pragma omp critical
            {
                fprintf(stderr, "evalcollection: %s\n", e.msg);
                rc = 1;
            }
        }
    }
    for (int i = 0; i < db.n_shapes && rc == 0; i++) {
        const sp_cdb_shape *s = &db.shapes[i];
        family_stats *f = NULL;
        for (int k = 0; k < n_fams; k++)
            if (!strcmp(fams[k].name, s->family))
                f = &fams[k];
        if (!f) {
            f = &fams[n_fams++];
            snprintf(f->name, sizeof f->name, "%s", s->family);
        }
        if (verbose)
            print_shape_line(s, db.template_names[s->fits[s->best_fit].template_index], ious[i],
                             &label_ious[(size_t)i * SP_FAMILY_MAX_LABELS],
                             sp_catalogue_family(&c, s->family));
        double secs = 0;
        for (int k = 0; k < s->n_fits; k++)
            secs += s->fits[k].seconds;
        family_stats *both[2] = {f, all};
        for (int k = 0; k < 2; k++) {
            both[k]->shapes++;
            both[k]->seconds += secs;
            if (s->type[0]) {
                both[k]->typed++;
                both[k]->right += !strcmp(db.template_names[s->fits[s->best_fit].template_index], s->type);
            }
            if (ious[i] >= 0) {
                both[k]->iou_sum += ious[i];
                both[k]->inst_sum += insts[i];
                both[k]->iou_count++;
            }
        }
        const sp_family *fam = sp_catalogue_family(&c, s->family);
        for (int l = 0; ious[i] >= 0 && fam && l < fam->n_labels; l++) {
            double v = label_ious[(size_t)i * SP_FAMILY_MAX_LABELS + l];
            if (v >= 0) {
                f->label_sum[l] += v;
                f->label_shapes[l]++;
            }
        }
    }
    if (rc == 0) {
        printf("%-10s %7s %10s %9s %9s %11s %9s\n", "family", "shapes", "selection", "part_iou",
               "inst_iou", "paper_iou", "s/shape");
        cJSON *root = cJSON_CreateObject(), *jf = cJSON_AddObjectToObject(root, "families");
        for (int k = 0; k < n_fams; k++) {
            print_row(&fams[k]);
            cJSON *jfam = cJSON_AddObjectToObject(jf, fams[k].name);
            add_figures(jfam, &fams[k]);
            add_label_figures(jfam, &fams[k], sp_catalogue_family(&c, fams[k].name));
        }
        print_row(all);
        add_figures(cJSON_AddObjectToObject(root, "overall"), all);
        cJSON *paper = cJSON_AddObjectToObject(root, "paper_part_iou");
        for (int k = 0; k < n_fams; k++)
            if (paper_iou(fams[k].name) > 0)
                cJSON_AddNumberToObject(paper, fams[k].name, paper_iou(fams[k].name));
        cJSON_AddStringToObject(root, "database", db_path);
        cJSON_AddItemToObject(root, "split", sp_split_json(&split));
        cJSON_AddNumberToObject(root, "points_per_shape", points);
        char *text = cJSON_Print(root);
        FILE *f = fopen(out, "w");
        if (!f || !text || fputs(text, f) < 0) {
            fprintf(stderr, "evalcollection: cannot write %s\n", out);
            rc = 1;
        }
        if (f)
            fclose(f);
        free(text);
        cJSON_Delete(root);
    }
    free(ious);
    free(insts);
    free(label_ious);
    sp_cdb_clear(&db);
    sp_catalogue_clear(&c);
    return rc;
}
