/* bench_posefree - what finding the frame costs (issue 13): the same virtual scans (20,000
 * points, held-out shapes spread over the database) parsed in the canonical frame (frame
 * canonical: today's reading) and without a pose (frame auto: up candidates, yaw turns
 * ranked by the classifier and quick fits, units auto), on one thread, side by side in one
 * run. Needs the committed models and the collection (make collection).
 * Prints `name: value` lines: energy_isa (the energy kernel's variant that ran, as
 * bench_parse prints it), parse_auto_median_ms and parse_auto_vs_canonical (the ratio of
 * the medians). */
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cblas.h>

#include "bvh.h"
#include "clusterdb.h"
#include "energy.h"
#include "meshio.h"
#include "pipeline.h"
#include "scan.h"

#define RUNS 8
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
    sp_error err = {0};
    sp_models *m = sp_models_load(models, collection, &err);
    char dbp[1200];
    snprintf(dbp, sizeof dbp, "%.1000s/clusters.db", models);
    sp_cdb db;
    if (!m || sp_cdb_read(dbp, &db, &err)) {
        fprintf(stderr, "bench_posefree: %s (make models, make collection)\n", err.msg);
        return 1;
    }
    double canon[RUNS], autom[RUNS];
    sp_energy_isa isa = SP_ENERGY_ISA_AUTO; /* what every parse here asks for (the default) */
    for (int r = 0; r < RUNS; r++) {
        int shape = (int)((long)r * db.n_shapes / RUNS) + 3;
        sp_scan sc;
        sp_scan_init(&sc);
        if (scan_of(&db, collection, shape, &sc, &err)) {
            fprintf(stderr, "bench_posefree: %s\n", err.msg);
            return 1;
        }
        sp_scan_input in = {.xyz = sc.xyz, .n = sc.n, .has_sensor = 1};
        memcpy(in.sensor, sc.origin, sizeof in.sensor);
        for (int k = 0; k < 2; k++) {
            sp_parse_options po;
            sp_parse_options_default(&po);
            po.exclude_shape = shape;
            po.frame = k ? SP_FRAME_AUTO : SP_FRAME_CANONICAL;
            po.energy_isa = isa;
            sp_parse_result res;
            if (sp_parse(m, &in, &po, &res, &err)) {
                fprintf(stderr, "bench_posefree: %s\n", err.msg);
                return 1;
            }
            (k ? autom : canon)[r] = 1e3 * res.seconds.total;
            sp_parse_result_clear(&res);
        }
        sp_scan_clear(&sc);
    }
    double a = pct(autom, RUNS, 0.5), c = pct(canon, RUNS, 0.5);
    /* the kernel variant that ran, named as bench_parse names it (energy.h) */
    printf("energy_isa: %s\n", sp_energy_isa_name(sp_energy_isa_resolve(isa)));
    printf("parse_auto_scans: %d\n", RUNS);
    printf("parse_canonical_median_ms: %.1f\n", c);
    printf("parse_auto_median_ms: %.1f\n", a);
    printf("parse_auto_vs_canonical: %.2f\n", a / c);
    sp_cdb_clear(&db);
    sp_models_destroy(&m);
    return 0;
}
