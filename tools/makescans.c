/* makescans - the classifier's training data (the second half of `make models`, paper
 * section 4.1): virtual partial scans of every collection shape, augmented (a small turn
 * about +Y, a per-axis scale, jitter, and now and then an extra occlusion), turned into
 * signed distance fields (a quarter of them unsigned, as for a scan without a known sensor
 * origin) and labelled with the shape's cluster.
 *
 *   makescans [--db FILE] [--collection DIR] [--out FILE] [--scans N] [--seed S]
 *             [--resolution R]
 *
 * Deterministic from the seed: scan j of shape i always comes from the same view and the
 * same artefacts, whatever the thread count. */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "args.h"
#include "bvh.h"
#include "clusterdb.h"
#include "dataset.h"
#include "field.h"
#include "mesh.h"
#include "meshio.h"
#include "progress.h"
#include "rng.h"
#include "scan.h"

typedef struct {
    const char *db, *collection, *out;
    int scans, resolution;
    uint64_t seed;
} options;

/* The augmentation of DESIGN.md 6, applied to the points and the sensor origin alike. */
static void augment(float *xyz, size_t *n, float origin[3], sp_rng *r)
{
    sp_bounds b = sp_bounds_of_points(xyz, *n);
    float c[3], diag = sp_bounds_diagonal(&b);
    for (int k = 0; k < 3; k++)
        c[k] = 0.5f * (b.lo[k] + b.hi[k]);
    float a = (float)((sp_rng_uniform(r) * 2.0 - 1.0) * 10.0 * 3.14159265358979 / 180.0);
    float ca = cosf(a), sa = sinf(a), s[3];
    for (int k = 0; k < 3; k++)
        s[k] = 0.9f + 0.2f * (float)sp_rng_uniform(r);
    float jitter = 0.004f * diag;
    /* an extra occluder: a slab of the object on a random side, now and then */
    int occlude = sp_rng_uniform(r) < 0.3;
    float od[3] = {(float)sp_rng_gauss(r), 0.3f * (float)sp_rng_gauss(r), (float)sp_rng_gauss(r)};
    float olen = sqrtf(od[0] * od[0] + od[1] * od[1] + od[2] * od[2]) + 1e-9f;
    float ocut = (0.15f + 0.2f * (float)sp_rng_uniform(r)) * diag;
    size_t kept = 0;
    for (size_t i = 0; i < *n; i++) {
        float p[3];
        for (int k = 0; k < 3; k++)
            p[k] = xyz[3 * i + k] - c[k];
        if (occlude && (p[0] * od[0] + p[1] * od[1] + p[2] * od[2]) / olen > ocut)
            continue;
        float x = ca * p[0] + sa * p[2], z = -sa * p[0] + ca * p[2];
        xyz[3 * kept + 0] = c[0] + s[0] * x + jitter * (float)sp_rng_gauss(r);
        xyz[3 * kept + 1] = c[1] + s[1] * p[1] + jitter * (float)sp_rng_gauss(r);
        xyz[3 * kept + 2] = c[2] + s[2] * z + jitter * (float)sp_rng_gauss(r);
        kept++;
    }
    float p[3] = {origin[0] - c[0], origin[1] - c[1], origin[2] - c[2]};
    origin[0] = c[0] + s[0] * (ca * p[0] + sa * p[2]);
    origin[1] = c[1] + s[1] * p[1];
    origin[2] = c[2] + s[2] * (-sa * p[0] + ca * p[2]);
    *n = kept;
}

/* All scans of one shape into samples [first, first + o->scans). */
static int scan_shape(const options *o, const sp_cdb *db, int shape, sp_dataset *ds, int first,
                      float *field, sp_error *err)
{
    char path[1024];
    snprintf(path, sizeof path, "%.700s/%.300s", o->collection, db->shapes[shape].source);
    sp_mesh m;
    sp_mesh_init(&m);
    sp_bvh *bvh = NULL;
    sp_scan sc;
    sp_scan_init(&sc);
    int rc = sp_mesh_read(path, &m, err);
    if (rc)
        return rc;
    if (!(bvh = sp_bvh_new(&m, err))) {
        sp_mesh_clear(&m);
        return err->code;
    }
    sp_scan_options so;
    sp_bounds object = sp_mesh_bounds(&m);
    sp_dataset_scan_options(&object, &so);
    sp_field_options fo;
    sp_field_options_default(&fo);
    fo.resolution = o->resolution;
    int split = sp_dataset_split_of(db->shapes[shape].id);
    for (int j = 0; j < o->scans && rc == 0; j++) {
        uint64_t seed = o->seed * 0x9e3779b97f4a7c15ull + (uint64_t)shape * 1000u + (uint64_t)j;
        /* a scan that sees too little (cropped, grazing) is drawn again with the next seed */
        for (int attempt = 0; attempt < 8; attempt++) {
            rc = sp_scan_render(bvh, &m, &so, seed + 7919u * (uint64_t)attempt, &sc, err);
            if (rc || sc.n >= 64)
                break;
        }
        if (rc)
            break;
        sp_rng r;
        sp_rng_seed(&r, seed ^ 0xa5a5a5a5ull);
        size_t n = sc.n;
        float origin[3] = {sc.origin[0], sc.origin[1], sc.origin[2]};
        augment(sc.xyz, &n, origin, &r);
        if (n < 16)
            n = sc.n; /* the occluder took nearly everything: keep the plain scan */
        /* A quarter of the fields is built as for a scan whose sensor origin is unknown
         * (unsigned distance, every voxel "known"): real files often lack it (PCN's demo
         * scans say VIEWPOINT 0 0 0), and the network must have seen such inputs. */
        int unknown_origin = (sp_rng_next(&r) & 3) == 0;
        rc = sp_field_build(sc.xyz, n, unknown_origin ? NULL : origin, &fo, field, err);
        if (rc) {
            sp_error_prefix(err, "%s scan %d: ", db->shapes[shape].id, j);
            break;
        }
        int i = first + j;
        ds->shape[i] = (uint32_t)shape;
        ds->scan[i] = (uint32_t)j;
        ds->label[i] = (uint32_t)db->shapes[shape].cluster;
        ds->split[i] = (uint8_t)split;
        sp_dataset_put_field(ds, i, field);
    }
    sp_scan_clear(&sc);
    sp_bvh_destroy(&bvh);
    sp_mesh_clear(&m);
    return rc;
}

int main(int argc, char **argv)
{
    options o = {.db = "models/clusters.db", .collection = "build/collection",
                 .out = "build/scans/dataset.bin", .scans = 8, .resolution = 32, .seed = 2018};
    int bad = 0; /* a numeric value was refused (args.h said which) */
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            printf("usage: makescans [--db FILE] [--collection DIR] [--out FILE] [--scans N]\n"
                   "                 [--seed S] [--resolution R]\n");
            return 0;
        }
        if (!v) {
            fprintf(stderr, "makescans: %s needs a value\n", a);
            return 2;
        }
        i++;
        if (!strcmp(a, "--db")) o.db = v;
        else if (!strcmp(a, "--collection")) o.collection = v;
        else if (!strcmp(a, "--out")) o.out = v;
        else if (!strcmp(a, "--scans"))
            bad |= sp_arg_int("makescans", a, v, 0, INT_MAX, &o.scans);
        else if (!strcmp(a, "--seed"))
            bad |= sp_arg_u64("makescans", a, v, &o.seed);
        else if (!strcmp(a, "--resolution"))
            bad |= sp_arg_int("makescans", a, v, 0, INT_MAX, &o.resolution);
        else {
            fprintf(stderr, "makescans: unknown option %s\n", a);
            return 2;
        }
    }
    if (bad)
        return 2;
    if (o.scans < 1 || o.resolution < 8) {
        fprintf(stderr, "makescans: --scans >= 1 and --resolution >= 8\n");
        return 2;
    }
    sp_error err = {0};
    sp_cdb db;
    sp_dataset ds;
    sp_dataset_init(&ds);
    if (sp_cdb_read(o.db, &db, &err)) {
        fprintf(stderr, "makescans: %s\n", err.msg);
        return 1;
    }
    int rc = sp_dataset_alloc(&ds, o.resolution, db.n_shapes * o.scans,
                              db.n_clusters > 0 ? db.n_clusters : 1, o.seed, &err);
    for (int i = 0; rc == 0 && i < db.n_shapes; i++)
        if (db.shapes[i].cluster < 0)
            rc = sp_fail(&err, SP_EINVAL, "%s: shape %s has no cluster (database not clustered)",
                         o.db, db.shapes[i].id);
    sp_field_options fo;
    sp_field_options_default(&fo);
    fo.resolution = o.resolution;
    size_t field_floats = sp_field_size(&fo);
    sp_progress pr;
    sp_progress_start(&pr, "scan", db.n_shapes, 0);
    long done = 0;
#pragma omp parallel
    {
        float *field = malloc(field_floats * sizeof *field);
#pragma omp for schedule(dynamic, 2)
        for (int i = 0; i < db.n_shapes; i++) {
            if (rc)
                continue;
            sp_error e = {0};
            int r = field ? scan_shape(&o, &db, i, &ds, i * o.scans, field, &e)
                          : sp_fail(&e, SP_ENOMEM, "no memory for a field");
#pragma omp critical
            {
                if (r && !rc) {
                    rc = r;
                    err = e;
                }
                sp_progress_update(&pr, ++done);
            }
        }
        free(field);
    }
    if (rc == 0) {
        sp_progress_finish(&pr);
        rc = sp_dataset_write(&ds, o.out, &err);
    }
    if (rc)
        fprintf(stderr, "makescans: %s\n", err.msg);
    else {
        int test = 0;
        for (int i = 0; i < ds.n; i++)
            test += ds.split[i];
        fprintf(stderr, "makescans: %d scans of %d shapes (%d held out), %d classes -> %s\n",
                ds.n, db.n_shapes, test, ds.n_classes, o.out);
    }
    sp_dataset_clear(&ds);
    sp_cdb_clear(&db);
    return rc ? 1 : 0;
}
