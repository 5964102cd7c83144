/* calibrate - the trust map of a parse's answer (issue 13), refitted by one command from
 * the committed models and a seed (make calibration):
 *
 *   calibrate [--models DIR] [--collection DIR] [--unknown DIR] [--per-family N]
 *             [--unknown-count N] [--seed S] [--out FILE] [--sizes FILE] [--samples FILE]
 *             [--conditions-per-shape N]
 *
 * --sizes FILE (models/sizes.json): each family's real-world size range, the smallest and
 * largest bounding-box diagonal (metres) of its collection shapes as the cluster database
 * records them; what `units: auto` compares a scan's extent with.
 *
 * --out FILE (models/calibration.json, version 4): two logistic maps from an answer's
 * features (sp_parse_result.features: top cluster probability, family margin, log10 fit
 * energy, unsupported share, retrieved shape distance in its template's spacings, size
 * outside the family's range,
 * the frame search's up margin),
 * fitted by Newton's method (L2 0.05) on held-out scans of the calibration half
 * (tools/lib/posefree.h: never the half evalposefree measures), each handed over in one
 * of the six conditions in turn and parsed without a pose, beside objects of no family
 * (scanparse-gen --families unknown, shapes 60 and on: evalposefree measures the first 60):
 * "confidence", P(family right) over the known scans; "in_catalogue", P(known) over all,
 * the two kinds weighed alike; and none_threshold, the value of their product under which
 * at most 4% of the known scans fall (so that "none" is said of few known objects),
 * reported with the share of unknown objects it flags; and up_margin_not_searched, the up
 * margin feature's neutral value for answers whose up was not searched (the mean of the
 * searched ones, known and unknown weighed alike). The models' own calibration.json is not read
 * (sp_models_load_uncalibrated): what it would say plays no part in the features. */
#include <cJSON.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "args.h"
#include "clusterdb.h"
#include "dataset.h"
#include "meshio.h"
#include "orderstats.h"
#include "pipeline.h"
#include "posefree.h"
#include "progress.h"

#define NF CAL_FEATURES /* sp_parse_result.features */
#define UP_MARGIN 6      /* its index of the frame search's up margin */
#define L2 0.05
#define KNOWN_FLAG_SHARE 0.04
#define UNKNOWN_FIRST SP_PF_UNKNOWN_MEASURED /* evalposefree measures the ones before */

typedef struct {
    double x[NF];
    int right, unknown;
    char shape[SP_CDB_ID_MAX], found[SP_NAME_MAX]; /* the scanned shape, the family answered */
} sample;

static double sigmoid(double z)
{
    return 1 / (1 + exp(-z));
}

/* Solves a (n x n, row-major, overwritten) x = b by Gaussian elimination with pivoting. */
static int solve(int n, double *a, double *b)
{
    for (int c = 0; c < n; c++) {
        int p = c;
        for (int r = c + 1; r < n; r++)
            if (fabs(a[r * n + c]) > fabs(a[p * n + c]))
                p = r;
        if (fabs(a[p * n + c]) < 1e-12)
            return -1;
        for (int k = 0; k < n; k++) {
            double t = a[c * n + k];
            a[c * n + k] = a[p * n + k];
            a[p * n + k] = t;
        }
        double t = b[c];
        b[c] = b[p];
        b[p] = t;
        for (int r = c + 1; r < n; r++) {
            double f = a[r * n + c] / a[c * n + c];
            for (int k = c; k < n; k++)
                a[r * n + k] -= f * a[c * n + k];
            b[r] -= f * b[c];
        }
    }
    for (int r = n - 1; r >= 0; r--) {
        for (int k = r + 1; k < n; k++)
            b[r] -= a[r * n + k] * b[k];
        b[r] /= a[r * n + r];
    }
    return 0;
}

/* Weighted logistic regression by Newton's method (weights w[0..NF), bias w[NF]; L2 on the
 * weights, not the bias). target 0: P(family right) over the known samples; target 1:
 * P(known) over all, each class weighed to count as much as the other, so that the map
 * separates rather than counts them. */
static void fit_logistic(const sample *s, int n, int target, double *w)
{
    enum { D = NF + 1 };
    int n_known = 0;
    for (int i = 0; i < n; i++)
        n_known += !s[i].unknown;
    double wk = target && n_known ? 0.5 * n / n_known : 1,
           wu = target && n > n_known ? 0.5 * n / (n - n_known) : 1;
    memset(w, 0, D * sizeof *w);
    for (int it = 0; it < 100; it++) {
        double h[D * D] = {0}, g[D] = {0};
        for (int i = 0; i < n; i++) {
            if (!target && s[i].unknown)
                continue;
            double x[D];
            memcpy(x, s[i].x, NF * sizeof *x);
            x[NF] = 1;
            double z = 0;
            for (int k = 0; k < D; k++)
                z += w[k] * x[k];
            double y = target ? !s[i].unknown : s[i].right, sw = s[i].unknown ? wu : wk;
            double p = sigmoid(z), r = sw * (p - y), q = sw * p * (1 - p);
            for (int a = 0; a < D; a++) {
                g[a] += r * x[a];
                for (int b = 0; b < D; b++)
                    h[a * D + b] += q * x[a] * x[b];
            }
        }
        for (int a = 0; a < NF; a++) {
            g[a] += L2 * w[a];
            h[a * D + a] += L2;
        }
        if (solve(D, h, g))
            break;
        double step = 0;
        for (int a = 0; a < D; a++) {
            w[a] -= g[a];
            step += fabs(g[a]);
        }
        if (step < 1e-8)
            break;
    }
}

static double map_value(const double *w, const double *x)
{
    double z = w[NF];
    for (int k = 0; k < NF; k++)
        z += w[k] * x[k];
    return sigmoid(z);
}

static int write_json(const char *path, cJSON *root)
{
    char *text = cJSON_Print(root);
    FILE *f = fopen(path, "w");
    int ok = f && text && fputs(text, f) >= 0 && fputc('\n', f) != EOF;
    if (f && fclose(f))
        ok = 0;
    free(text);
    return ok ? 0 : -1;
}

/* sp_parse_result.features, in order: the names calibration.json lists */
static const char *const feature_names[NF] = {"top_probability", "family_margin",
                                              "log10_energy", "unsupported", "shape_spacings",
                                              "size_outside", "up_margin"};

/* The up margin (feature UP_MARGIN) that says nothing, for answers whose up was not
 * searched (given by the caller, or a pose): the mean over the scans whose up was searched,
 * known and unknown objects weighed alike, so that it leans neither way in the in-catalogue
 * map. The scans without a searched up (NAN: a single up candidate) take it too. */
static double fill_unsearched_up_margin(sample *s, int n)
{
    double sum[2] = {0, 0};
    int count[2] = {0, 0};
    for (int i = 0; i < n; i++)
        if (isfinite(s[i].x[UP_MARGIN])) {
            sum[s[i].unknown] += s[i].x[UP_MARGIN];
            count[s[i].unknown]++;
        }
    double known = count[0] ? sum[0] / count[0] : NAN, unknown = count[1] ? sum[1] / count[1] : NAN;
    double neutral = isfinite(known) && isfinite(unknown) ? 0.5 * (known + unknown)
                     : isfinite(known) ? known : isfinite(unknown) ? unknown : 1.0;
    for (int i = 0; i < n; i++)
        if (!isfinite(s[i].x[UP_MARGIN]))
            s[i].x[UP_MARGIN] = neutral;
    return neutral;
}

static int write_samples(const char *path, const sample *s, int n)
{
    FILE *f = fopen(path, "w");
    if (!f)
        return -1;
    for (int k = 0; k < NF; k++)
        fprintf(f, "%s,", feature_names[k]);
    fprintf(f, "right,unknown,shape,found\n");
    for (int i = 0; i < n; i++) {
        for (int k = 0; k < NF; k++)
            fprintf(f, "%.6g,", s[i].x[k]);
        fprintf(f, "%d,%d,%s,%s\n", s[i].right, s[i].unknown, s[i].shape, s[i].found);
    }
    return fclose(f) ? -1 : 0;
}

int main(int argc, char **argv)
{
    const char *models_dir = "models", *collection = "build/collection", *unknown = NULL,
               *out = NULL, *sizes = NULL, *samples_out = NULL;
    int per_family = 4, n_unknown = 16, per_shape = 1;
    uint64_t seed = 2018;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            printf("usage: calibrate [--models DIR] [--collection DIR] [--unknown DIR]\n"
                   "                 [--per-family N] [--unknown-count N] [--seed S]\n"
                   "                 [--out FILE] [--sizes FILE] [--samples FILE]\n"
                   "                 [--conditions-per-shape N]\n"
                   "  --conditions-per-shape N  each shape (known or of no family) scanned\n"
                   "                  N times (1 .. 6), each in another condition and from\n"
                   "                  another seed\n"
                   "  --samples FILE  also write every scan's features, family and whether it\n"
                   "                  was right or of no family, as CSV (to study the maps)\n");
            return 0;
        }
        if (!v) {
            fprintf(stderr, "calibrate: %s needs a value\n", a);
            return 2;
        }
        i++;
        if (!strcmp(a, "--models")) models_dir = v;
        else if (!strcmp(a, "--collection")) collection = v;
        else if (!strcmp(a, "--unknown")) unknown = v;
        else if (!strcmp(a, "--per-family")) {
            if (sp_arg_int("calibrate", a, v, 0, 100000, &per_family))
                return 2;
        }
        else if (!strcmp(a, "--unknown-count")) {
            if (sp_arg_int("calibrate", a, v, 0, 10000, &n_unknown))
                return 2;
        }
        else if (!strcmp(a, "--seed")) {
            if (sp_arg_u64("calibrate", a, v, &seed))
                return 2;
        }
        else if (!strcmp(a, "--out")) out = v;
        else if (!strcmp(a, "--sizes")) sizes = v;
        else if (!strcmp(a, "--samples")) samples_out = v;
        else if (!strcmp(a, "--conditions-per-shape")) {
            if (sp_arg_int("calibrate", a, v, 1, PF_CONDITIONS, &per_shape))
                return 2;
        }
        else {
            fprintf(stderr, "calibrate: unknown option %s\n", a);
            return 2;
        }
    }
    sp_error err = {0};
    char path[1400];
    snprintf(path, sizeof path, "%.1000s/clusters.db", models_dir);
    sp_cdb db;
    if (sp_cdb_read(path, &db, &err)) {
        fprintf(stderr, "calibrate: %s\n", err.msg);
        return 1;
    }
    if (sizes) {
        cJSON *root = cJSON_CreateObject(), *fams = cJSON_AddObjectToObject(root, "families");
        cJSON_AddStringToObject(root, "measure", "bounding-box diagonal of the collection "
                                "shapes (metres), from clusters.db (tools/calibrate --sizes)");
        for (int i = 0; i < db.n_shapes; i++) {
            const char *f = db.shapes[i].family;
            double d = db.shapes[i].frame_scale;
            cJSON *o = cJSON_GetObjectItemCaseSensitive(fams, f);
            if (!o) {
                o = cJSON_AddObjectToObject(fams, f);
                cJSON_AddNumberToObject(o, "min_m", d);
                cJSON_AddNumberToObject(o, "max_m", d);
                cJSON_AddNumberToObject(o, "shapes", 0);
            }
            cJSON *lo = cJSON_GetObjectItem(o, "min_m"), *hi = cJSON_GetObjectItem(o, "max_m"),
                  *n = cJSON_GetObjectItem(o, "shapes");
            cJSON_SetNumberValue(lo, fmin(lo->valuedouble, d));
            cJSON_SetNumberValue(hi, fmax(hi->valuedouble, d));
            cJSON_SetNumberValue(n, n->valuedouble + 1);
        }
        int bad = write_json(sizes, root);
        cJSON_Delete(root);
        if (bad) {
            fprintf(stderr, "calibrate: cannot write %s\n", sizes);
            return 1;
        }
        printf("wrote %s\n", sizes);
    }
    if (!out) {
        sp_cdb_clear(&db);
        return 0;
    }
    sp_models *m = sp_models_load_uncalibrated(models_dir, collection, &err);
    if (!m) {
        fprintf(stderr, "calibrate: %s\n", err.msg);
        return 1;
    }
    const sp_catalogue *cat = sp_models_catalogue(m);
    sp_cdb held;
    const sp_cdb *src;
    int exclude;
    if (sp_pf_held_out("calibrate", models_dir, &db, path, &held, &src, &exclude))
        return 1;
    int *pick = malloc(((size_t)src->n_shapes + 1) * sizeof *pick), n_pick = 0;
    sample *smp = calloc(((size_t)src->n_shapes + (size_t)n_unknown) * (size_t)per_shape + 1,
                         sizeof *smp);
    if (!pick || !smp)
        return 1;
    for (int i = 0; i < src->n_shapes; i++) {
        if (!sp_dataset_split_of(src->shapes[i].id) || sp_pf_half(src->shapes[i].id) != 0)
            continue;
        int same = 0;
        for (int k = 0; k < n_pick; k++)
            same += !strcmp(src->shapes[pick[k]].family, src->shapes[i].family);
        if (same < per_family)
            pick[n_pick++] = i;
    }
    int ns = 0, rc = 0;
    sp_progress pr;
    sp_progress_start(&pr, "calibrate", (n_pick + (unknown ? n_unknown : 0)) * per_shape, 0);
    for (int k = 0; k < n_pick * per_shape && !rc; k++) {
        /* shape k % n_pick, under conditions spread over the six as k grows */
        int shape = pick[k % n_pick], cond = (k % n_pick + 2 * (k / n_pick)) % PF_CONDITIONS;
        const sp_cdb_shape *s = &src->shapes[shape];
        sp_mesh mesh;
        snprintf(path, sizeof path, "%.1000s/%.300s", collection, s->source);
        if ((rc = sp_mesh_read(path, &mesh, &err)))
            break;
        sp_pf_transform t;
        uint64_t sd = seed + 131u * (uint64_t)shape + 7919u * (uint64_t)(k / n_pick);
        sp_pf_condition(cond, sd, &t);
        sp_parse_options po;
        sp_parse_options_default(&po);
        po.exclude_shape = exclude ? shape : -1;
        po.frame = SP_FRAME_AUTO;
        po.want_mesh = 0;
        sp_pf_outcome o;
        rc = sp_pf_run(m, &mesh, sp_catalogue_family(cat, s->family), s->family,
                       sp_pf_shape_fold(cat, src, s), sp_pf_yaw_fold(s->type), &t, &po, sd, 0,
                       &o, &err);
        if (!rc) {
            memcpy(smp[ns].x, o.features, sizeof smp[ns].x);
            snprintf(smp[ns].shape, sizeof smp[ns].shape, "%s", s->id);
            snprintf(smp[ns].found, sizeof smp[ns].found, "%s", o.family);
            smp[ns++].right = o.family_right;
        }
        sp_mesh_clear(&mesh);
        sp_progress_update(&pr, k + 1);
    }
    /* objects of no family as many times each as the known shapes, under conditions spread
     * the same way: the in-catalogue map is fitted on both kinds alike */
    for (int j = 0; unknown && j < n_unknown * per_shape && !rc; j++) {
        int u = j % n_unknown, round = j / n_unknown;
        sp_mesh mesh;
        snprintf(path, sizeof path, "%.1000s/unknown/unknown_%04d.ply", unknown, UNKNOWN_FIRST + u);
        if ((rc = sp_mesh_read(path, &mesh, &err)))
            break;
        sp_pf_transform t;
        uint64_t sd = seed + 17u * (uint64_t)u + 7919u * (uint64_t)round;
        sp_pf_condition((u + 2 * round) % PF_CONDITIONS, sd, &t);
        sp_parse_options po;
        sp_parse_options_default(&po);
        po.frame = SP_FRAME_AUTO;
        po.want_mesh = 0;
        sp_pf_outcome o;
        rc = sp_pf_run(m, &mesh, NULL, NULL, 0, 0, &t, &po, sd, 0, &o, &err);
        if (!rc) {
            memcpy(smp[ns].x, o.features, sizeof smp[ns].x);
            snprintf(smp[ns].shape, sizeof smp[ns].shape, "unknown_%04d", UNKNOWN_FIRST + u);
            snprintf(smp[ns].found, sizeof smp[ns].found, "%s", o.family);
            smp[ns++].unknown = 1;
        }
        sp_mesh_clear(&mesh);
        sp_progress_update(&pr, n_pick * per_shape + j + 1);
    }
    if (rc) {
        fprintf(stderr, "calibrate: %s\n", err.msg);
        return 1;
    }
    sp_progress_finish(&pr);
    if (samples_out && write_samples(samples_out, smp, ns)) {
        fprintf(stderr, "calibrate: cannot write %s\n", samples_out);
        return 1;
    }
    double neutral_up = fill_unsearched_up_margin(smp, ns);
    double w[NF + 1], wc[NF + 1];
    fit_logistic(smp, ns, 0, w);
    fit_logistic(smp, ns, 1, wc);
    /* the threshold: at most KNOWN_FLAG_SHARE of the known scans under it, on the product
     * of the two maps (an answer is "none" when it is likely wrong or likely of no family) */
    int nk = 0, nu = 0, right = 0;
    double *ck = malloc(((size_t)ns + 1) * sizeof *ck);
    for (int i = 0; ck && i < ns; i++)
        if (!smp[i].unknown) {
            ck[nk++] = map_value(w, smp[i].x) * map_value(wc, smp[i].x);
            right += smp[i].right;
        } else
            nu++;
    sp_sort_doubles(ck, (size_t)nk);
    int allowed = (int)floor(KNOWN_FLAG_SHARE * nk);
    double thr = nk ? (allowed > 0 ? 0.5 * (ck[allowed - 1] + ck[allowed]) : 0.5 * ck[0]) : 0;
    int kf = 0, uf = 0;
    for (int i = 0; i < ns; i++) {
        int flag = map_value(w, smp[i].x) * map_value(wc, smp[i].x) < thr;
        if (smp[i].unknown)
            uf += flag;
        else
            kf += flag;
    }
    free(ck);
    cJSON *root = cJSON_CreateObject();
    cJSON_AddNumberToObject(root, "version", 4);
    cJSON_AddItemToObject(root, "features", cJSON_CreateStringArray(feature_names, NF));
    cJSON *conf = cJSON_AddObjectToObject(root, "confidence");
    cJSON_AddStringToObject(conf, "means", "P(family right), objects of the catalogue");
    cJSON_AddItemToObject(conf, "weights", cJSON_CreateDoubleArray(w, NF));
    cJSON_AddNumberToObject(conf, "bias", w[NF]);
    cJSON *inc = cJSON_AddObjectToObject(root, "in_catalogue");
    cJSON_AddStringToObject(inc, "means", "P(the object is of a known family), known and "
                            "unknown scans weighed alike");
    cJSON_AddItemToObject(inc, "weights", cJSON_CreateDoubleArray(wc, NF));
    cJSON_AddNumberToObject(inc, "bias", wc[NF]);
    cJSON_AddNumberToObject(root, "none_threshold", thr);
    cJSON_AddNumberToObject(root, "up_margin_not_searched", neutral_up);
    cJSON *fit = cJSON_AddObjectToObject(root, "fitted_on");
    cJSON_AddStringToObject(fit, "tool", "tools/calibrate (make calibration)");
    cJSON_AddNumberToObject(fit, "seed", (double)seed);
    cJSON_AddNumberToObject(fit, "known_scans", nk);
    cJSON_AddNumberToObject(fit, "known_accuracy", nk ? (double)right / nk : 0);
    cJSON_AddNumberToObject(fit, "known_flagged_none", nk ? (double)kf / nk : 0);
    cJSON_AddNumberToObject(fit, "unknown_scans", nu);
    cJSON_AddNumberToObject(fit, "unknown_flagged_none", nu ? (double)uf / nu : 0);
    cJSON_AddStringToObject(fit, "scans", "held-out shapes, calibration half (tools/lib/posefree.h), "
                            "conditions a-f in turn, frame auto");
    if (write_json(out, root)) {
        fprintf(stderr, "calibrate: cannot write %s\n", out);
        return 1;
    }
    cJSON_Delete(root);
    printf("calibrate: %d known scans (accuracy %.2f), %d unknown; none under %.3f flags "
           "%d/%d known, %d/%d unknown; wrote %s\n", nk, nk ? (double)right / nk : 0, nu, thr,
           kf, nk, uf, nu, out);
    free(pick);
    free(smp);
    sp_models_destroy(&m);
    sp_cdb_clear(&held);
    sp_cdb_clear(&db);
    return 0;
}
