/* bench_parse - one whole parse (classify, fit the top-k clusters, retrieve, deform, label)
 * of a 20,000-point virtual scan, on one thread, over several held-out shapes: median and
 * 90th percentile, and the median of each stage. Beside it, in the same run, the same
 * scans parsed without the classifier (every template fitted): the speed-up the network
 * buys. Also the time to load the models (median of 3 loads: templates, cluster database,
 * network, collection index, each checked by its CRC). SP_ENERGY_ISA forces the energy
 * kernel's variant as in bench_core. Needs the committed models and the collection (make
 * collection). Prints `name: value` lines. */
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <cblas.h>

#include "bvh.h"
#include "clusterdb.h"
#include "meshio.h"
#include "pipeline.h"
#include "scan.h"

#define RUNS 15
#define POINTS 20000

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double pct(double *v, int n, double p)
{
    qsort(v, (size_t)n, sizeof *v, cmp);
    int i = (int)ceil(p * n) - 1;
    return v[i < 0 ? 0 : i >= n ? n - 1 : i];
}

static double now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return 1e3 * (double)ts.tv_sec + 1e-6 * (double)ts.tv_nsec;
}

/* A scan of about POINTS points of shape i: full sensor resolution, thinned evenly. */
static int scan_of(const sp_cdb *db, const char *collection, int i, sp_scan *sc, sp_error *err)
{
    char path[1400];
    snprintf(path, sizeof path, "%.1000s/%.300s", collection, db->shapes[i].source);
    sp_mesh m;
    sp_mesh_init(&m);
    if (sp_mesh_read(path, &m, err))
        return err->code;
    sp_bvh *b = sp_bvh_new(&m, err);
    int rc = b ? 0 : err->code;
    sp_scan_options so;
    sp_scan_options_default(&so);
    so.dist_min = so.dist_max = 1.2f; /* close: the object fills the frame */
    if (!rc)
        rc = sp_scan_render(b, &m, &so, 1000u + (uint64_t)i, sc, err);
    if (!rc && sc->n > POINTS) {
        double step = (double)sc->n / POINTS;
        for (size_t k = 0; k < POINTS; k++)
            memcpy(sc->xyz + 3 * k, sc->xyz + 3 * (size_t)(k * step), 3 * sizeof(float));
        sc->n = POINTS;
    }
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
    return rc;
}

int main(int argc, char **argv)
{
    const char *models = argc > 1 ? argv[1] : "models";
    const char *collection = argc > 2 ? argv[2] : "build/collection";
    omp_set_num_threads(1);
    openblas_set_num_threads(1);
    sp_energy_isa isa = SP_ENERGY_ISA_AUTO;
    const char *forced = getenv("SP_ENERGY_ISA");
    if (forced && *forced && (sp_energy_isa_parse(forced, &isa) || !sp_energy_isa_supported(isa))) {
        fprintf(stderr, "bench_parse: SP_ENERGY_ISA=%s: no such variant on this build or CPU\n",
                forced);
        return 2;
    }
    sp_error err = {0};
    double load_ms[3];
    sp_models *m = NULL;
    for (int k = 0; k < 3; k++) {
        sp_models_destroy(&m);
        double t0 = now_ms();
        m = sp_models_load(models, collection, &err);
        load_ms[k] = now_ms() - t0;
        if (!m)
            break;
    }
    char dbp[1200];
    snprintf(dbp, sizeof dbp, "%.1000s/clusters.db", models);
    sp_cdb db;
    if (!m || sp_cdb_read(dbp, &db, &err)) {
        fprintf(stderr, "bench_parse: %s (make models, make collection)\n", err.msg);
        return 1;
    }
    double total[RUNS], all[RUNS], st[5][RUNS];
    size_t points = 0;
    for (int r = 0; r < RUNS; r++) {
        int shape = (int)((long)r * db.n_shapes / RUNS);
        sp_scan sc;
        sp_scan_init(&sc);
        if (scan_of(&db, collection, shape, &sc, &err)) {
            fprintf(stderr, "bench_parse: %s\n", err.msg);
            return 1;
        }
        points += sc.n;
        sp_scan_input in = {.xyz = sc.xyz, .n = sc.n, .has_sensor = 1};
        memcpy(in.sensor, sc.origin, sizeof in.sensor);
        for (int k = 0; k < 2; k++) {
            sp_parse_options po;
            sp_parse_options_default(&po);
            po.exclude_shape = shape;
            po.no_classifier = k;
            po.energy_isa = isa;
            sp_parse_result res;
            if (sp_parse(m, &in, &po, &res, &err)) {
                fprintf(stderr, "bench_parse: %s\n", err.msg);
                return 1;
            }
            if (k == 0) {
                total[r] = 1e3 * res.seconds.total;
                st[0][r] = 1e3 * res.seconds.classify;
                st[1][r] = 1e3 * res.seconds.fit;
                st[2][r] = 1e3 * res.seconds.retrieve;
                st[3][r] = 1e3 * res.seconds.deform;
                st[4][r] = 1e3 * res.seconds.label;
            } else
                all[r] = 1e3 * res.seconds.total;
            sp_parse_result_clear(&res);
        }
        sp_scan_clear(&sc);
    }
    printf("energy_isa: %s\n", sp_energy_isa_name(sp_energy_isa_resolve(isa)));
    printf("models_load_ms: %.1f\n", pct(load_ms, 3, 0.5));
    printf("parse_scans: %d\n", RUNS);
    printf("parse_mean_points: %zu\n", points / RUNS);
    printf("parse_classifier: %s\n", sp_models_has_classifier(m) ? "yes" : "no");
    static const char *const names[5] = {"classify", "fit", "retrieve", "deform", "label"};
    for (int k = 0; k < 5; k++)
        printf("parse_20k_%s_median_ms: %.2f\n", names[k], pct(st[k], RUNS, 0.5));
    double med = pct(total, RUNS, 0.5), p90 = pct(total, RUNS, 0.9);
    double all_med = pct(all, RUNS, 0.5);
    printf("parse_20k_median_ms: %.1f\n", med);
    printf("parse_20k_p90_ms: %.1f\n", p90);
    printf("parse_20k_all_templates_median_ms: %.1f\n", all_med);
    printf("parse_speedup_vs_all_templates: %.2f\n", all_med / med);
    sp_cdb_clear(&db);
    sp_models_destroy(&m);
    return 0;
}
