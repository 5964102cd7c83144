/* makescans - the classifier's training data (the second half of `make models`, paper
 * section 4.1): virtual partial scans of every collection shape, augmented (a small turn
 * about +Y, a per-axis scale, jitter, and now and then an extra occlusion), turned into
 * signed distance fields (a quarter of them unsigned, as for a scan without a known sensor
 * origin) and labelled with the shape's cluster.
 *
 *   makescans [--db FILE] [--held-out FILE] [--templates DIR] [--collection DIR] [--out FILE] [--scans N]
 *             [--seed S] [--resolution R] [--shard I/N | --merge PART...]
 *
 * Deterministic from the seed: scan j of shape i always comes from the same view and the
 * same artefacts, whatever the thread count.
 *
 * The split: a database with split metadata (tools/buildmodels.c) holds the training shapes
 * only; their scans are the training side (split 0), and the test side (split 1) is the
 * scans of the shapes in --held-out (default heldout.db beside --db), numbered after the
 * database's shapes, each labelled with the cluster its best fit is nearest
 * (sp_collection_nearest_cluster). A database without it (version 1 files: the held-out
 * shapes are inside) is split by sp_dataset_split_of among its own shapes, as before, with
 * a warning that the test side is contaminated.
 *
 * Shards: --shard I/N scans the I-th of N contiguous parts of the shapes into --out;
 * --merge PART... (all N, any order) joins them into --out, byte for byte the file a
 * single run writes. */
#include <cJSON.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "args.h"
#include "bvh.h"
#include "clusterdb.h"
#include "collection.h"
#include "dataset.h"
#include "field.h"
#include "mesh.h"
#include "meshio.h"
#include "progress.h"
#include "template.h"
#include "rng.h"
#include "scan.h"

typedef struct {
    const char *db, *held_out, *collection, *out, *templates;
    int scans, resolution;
    uint64_t seed;
    int shard_i, shard_n;   /* shard_n 0: not a shard */
    const char **merge;
    int n_merge;
    char held_buf[1100];
} options;

/* The shapes to scan: the database's, then (with a split) the held-out file's. */
typedef struct {
    int n;
    const sp_cdb_shape **shape;
    int *label, *split;
} shape_list;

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
static int scan_shape(const options *o, const shape_list *sl, int shape, sp_dataset *ds,
                      int first, float *field, sp_error *err)
{
    const sp_cdb_shape *sh = sl->shape[shape];
    char path[1024];
    snprintf(path, sizeof path, "%.700s/%.300s", o->collection, sh->source);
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
    int split = sl->split[shape];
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
            sp_error_prefix(err, "%s scan %d: ", sh->id, j);
            break;
        }
        int i = first + j;
        ds->shape[i] = (uint32_t)shape;
        ds->scan[i] = (uint32_t)j;
        ds->label[i] = (uint32_t)sl->label[shape];
        ds->split[i] = (uint8_t)split;
        sp_dataset_put_field(ds, i, field);
    }
    sp_scan_clear(&sc);
    sp_bvh_destroy(&bvh);
    sp_mesh_clear(&m);
    return rc;
}

/* Whether a database's metadata names a split (buildmodels without --no-split). */
static int has_split(const sp_cdb *db)
{
    cJSON *m = db->metadata ? cJSON_Parse(db->metadata) : NULL;
    int yes = cJSON_IsObject(cJSON_GetObjectItemCaseSensitive(m, "split"));
    cJSON_Delete(m);
    return yes;
}

static int list_shapes(const options *o, const sp_cdb *db, sp_cdb *held, shape_list *sl,
                       sp_error *err)
{
    int split = has_split(db);
    if (split) {
        if (sp_cdb_read(o->held_out, held, err)) {
            char why[sizeof err->msg];
            snprintf(why, sizeof why, "%s", err->msg);
            return sp_fail(err, err->code, "%s (the database names a split, and its held-out "
                           "shapes are there)", why);
        }
        int same = held->n_templates == db->n_templates;
        for (int t = 0; same && t < db->n_templates; t++)
            same = !strcmp(held->template_names[t], db->template_names[t]);
        if (!same)
            return sp_fail(err, SP_EINVAL, "%s and %s have different template tables", o->held_out,
                           o->db);
    } else {
        fprintf(stderr, "makescans: %s has no split metadata: the test side is its own shapes "
                "split by id, which the database was built with (contaminated)\n", o->db);
    }
    sp_catalogue c;
    if (split && sp_catalogue_load(o->templates, &c, err))
        return err->code;
    int n = db->n_shapes + (split ? held->n_shapes : 0), rc = 0;
    sl->n = n;
    sl->shape = calloc((size_t)n + 1, sizeof *sl->shape);
    sl->label = calloc((size_t)n + 1, sizeof *sl->label);
    sl->split = calloc((size_t)n + 1, sizeof *sl->split);
    if (!sl->shape || !sl->label || !sl->split) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for %d shapes", n);
        goto done;
    }
    for (int i = 0; i < db->n_shapes && rc == 0; i++) {
        sl->shape[i] = &db->shapes[i];
        sl->label[i] = db->shapes[i].cluster;
        sl->split[i] = split ? 0 : sp_dataset_split_of(db->shapes[i].id);
        if (sl->label[i] < 0)
            rc = sp_fail(err, SP_EINVAL, "%s: shape %s has no cluster (database not clustered)",
                         o->db, db->shapes[i].id);
    }
    for (int i = 0; split && i < held->n_shapes && rc == 0; i++) {
        int k = db->n_shapes + i;
        sl->shape[k] = &held->shapes[i];
        sl->label[k] = sp_collection_nearest_cluster(db, &c, &held->shapes[i]);
        sl->split[k] = 1;
        if (sl->label[k] < 0)
            rc = sp_fail(err, SP_EINVAL, "%s: held-out shape %s: its template has no cluster "
                         "in %s", o->held_out, held->shapes[i].id, o->db);
    }
done:
    if (split)
        sp_catalogue_clear(&c);
    return rc;
}

/* --merge: the parts in shape order, checked to cover every shape once, written as one. */
static int merge_parts(const options *o, int n_shapes, sp_error *err)
{
    int n = o->n_merge, rc = 0, total = 0;
    sp_dataset *parts = calloc((size_t)n, sizeof *parts);
    int *order = calloc((size_t)n, sizeof *order);
    sp_dataset all;
    sp_dataset_init(&all);
    if (!parts || !order) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for %d parts", n);
        goto done;
    }
    for (int k = 0; k < n && rc == 0; k++) {
        sp_dataset_init(&parts[k]);
        if ((rc = sp_dataset_read(o->merge[k], &parts[k], err)))
            break;
        if (k && (parts[k].resolution != parts[0].resolution ||
                  parts[k].n_classes != parts[0].n_classes || parts[k].seed != parts[0].seed))
            rc = sp_fail(err, SP_EINVAL, "%s: resolution, classes or seed differ from %s",
                         o->merge[k], o->merge[0]);
        total += parts[k].n;
    }
    /* in order of their first shape (an empty part anywhere) */
    for (int k = 0; k < n; k++)
        order[k] = k;
    for (int a = 1; rc == 0 && a < n; a++)
        for (int b = a; b > 0; b--) {
            const sp_dataset *x = &parts[order[b - 1]], *y = &parts[order[b]];
            uint32_t fx = x->n ? x->shape[0] : UINT32_MAX, fy = y->n ? y->shape[0] : UINT32_MAX;
            if (fx <= fy)
                break;
            int t = order[b];
            order[b] = order[b - 1];
            order[b - 1] = t;
        }
    if (rc == 0 && total != n_shapes * o->scans)
        rc = sp_fail(err, SP_EINVAL, "the parts hold %d scans, %d shapes x %d scans expected "
                     "(a part missing, or made with other --scans)", total, n_shapes, o->scans);
    if (rc == 0)
        rc = sp_dataset_alloc(&all, parts[0].resolution, total, parts[0].n_classes,
                              parts[0].seed, err);
    size_t cells = (size_t)all.resolution * all.resolution * all.resolution;
    int at = 0;
    for (int k = 0; k < n && rc == 0; k++) {
        const sp_dataset *p = &parts[order[k]];
        for (int i = 0; i < p->n; i++, at++) {
            /* every shape's scans in order, every shape once */
            if (p->shape[i] != (uint32_t)(at / o->scans) || p->scan[i] != (uint32_t)(at % o->scans)) {
                rc = sp_fail(err, SP_EINVAL, "%s: sample %d is scan %u of shape %u, expected "
                             "scan %d of shape %d (parts overlap or one is missing)",
                             o->merge[order[k]], i, p->scan[i], p->shape[i], at % o->scans,
                             at / o->scans);
                break;
            }
            all.shape[at] = p->shape[i];
            all.scan[at] = p->scan[i];
            all.label[at] = p->label[i];
            all.split[at] = p->split[i];
            memcpy(all.field + (size_t)at * cells, p->field + (size_t)i * cells, cells);
        }
    }
    if (rc == 0)
        rc = sp_dataset_write(&all, o->out, err);
    if (rc == 0)
        fprintf(stderr, "makescans: %d parts, %d scans of %d shapes -> %s\n", n, all.n, n_shapes,
                o->out);
done:
    for (int k = 0; parts && k < n; k++)
        sp_dataset_clear(&parts[k]);
    free(parts);
    free(order);
    sp_dataset_clear(&all);
    return rc;
}

int main(int argc, char **argv)
{
    options o = {.db = "models/clusters.db", .collection = "build/collection",
                 .out = "build/scans/dataset.bin", .scans = 24, .resolution = 32, .seed = 2018,
                 .templates = "models/templates"};
    int bad = 0; /* a numeric value was refused (args.h said which) */
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            printf("usage: makescans [--db FILE] [--held-out FILE] [--templates DIR]\n"
                   "                 [--collection DIR] [--out FILE]\n"
                   "                 [--scans N] [--seed S] [--resolution R]\n"
                   "                 [--shard I/N | --merge PART...]\n");
            return 0;
        }
        if (!strcmp(a, "--merge")) {
            o.merge = (const char **)(argv + i + 1);
            while (i + 1 < argc && argv[i + 1][0] != '-') {
                i++;
                o.n_merge++;
            }
            continue;
        }
        if (!v) {
            fprintf(stderr, "makescans: %s needs a value\n", a);
            return 2;
        }
        i++;
        if (!strcmp(a, "--db")) o.db = v;
        else if (!strcmp(a, "--held-out")) o.held_out = v;
        else if (!strcmp(a, "--templates")) o.templates = v;
        else if (!strcmp(a, "--collection")) o.collection = v;
        else if (!strcmp(a, "--out")) o.out = v;
        else if (!strcmp(a, "--scans"))
            bad |= sp_arg_int("makescans", a, v, 0, INT_MAX, &o.scans);
        else if (!strcmp(a, "--seed"))
            bad |= sp_arg_u64("makescans", a, v, &o.seed);
        else if (!strcmp(a, "--resolution"))
            bad |= sp_arg_int("makescans", a, v, 0, INT_MAX, &o.resolution);
        else if (!strcmp(a, "--shard")) {
            char *end;
            o.shard_i = (int)strtol(v, &end, 10);
            o.shard_n = *end == '/' ? (int)strtol(end + 1, &end, 10) : 0;
            if (*end || o.shard_n < 1 || o.shard_i < 0 || o.shard_i >= o.shard_n) {
                fprintf(stderr, "makescans: --shard I/N with 0 <= I < N, not %s\n", v);
                return 2;
            }
        } else {
            fprintf(stderr, "makescans: unknown option %s\n", a);
            return 2;
        }
    }
    if (bad)
        return 2;
    if (o.scans < 1 || o.resolution < 8 || (o.merge && (o.n_merge == 0 || o.shard_n))) {
        fprintf(stderr, "makescans: --scans >= 1, --resolution >= 8, and --merge takes part "
                "files and no --shard\n");
        return 2;
    }
    if (!o.held_out) {
        const char *slash = strrchr(o.db, '/');
        int dir = slash ? (int)(slash - o.db) + 1 : 0;
        snprintf(o.held_buf, sizeof o.held_buf, "%.*sheldout.db", dir, o.db);
        o.held_out = o.held_buf;
    }
    sp_error err = {0};
    sp_cdb db, held;
    sp_cdb_init(&held);
    sp_dataset ds;
    sp_dataset_init(&ds);
    shape_list sl = {0};
    if (sp_cdb_read(o.db, &db, &err)) {
        fprintf(stderr, "makescans: %s\n", err.msg);
        return 1;
    }
    int rc = list_shapes(&o, &db, &held, &sl, &err);
    if (rc == 0 && o.merge) {
        rc = merge_parts(&o, sl.n, &err);
        goto out;
    }
    int lo = 0, hi = sl.n;
    if (o.shard_n) {
        lo = (int)((int64_t)sl.n * o.shard_i / o.shard_n);
        hi = (int)((int64_t)sl.n * (o.shard_i + 1) / o.shard_n);
    }
    if (rc == 0)
        rc = sp_dataset_alloc(&ds, o.resolution, (hi - lo) * o.scans,
                              db.n_clusters > 0 ? db.n_clusters : 1, o.seed, &err);
    sp_field_options fo;
    sp_field_options_default(&fo);
    fo.resolution = o.resolution;
    size_t field_floats = sp_field_size(&fo);
    sp_progress pr;
    sp_progress_start(&pr, "scan", hi - lo, 0);
    long done = 0;
#pragma omp parallel
    {
        float *field = malloc(field_floats * sizeof *field);
#pragma omp for schedule(dynamic, 2)
        for (int i = lo; i < hi; i++) {
            if (rc)
                continue;
            sp_error e = {0};
            int r = field ? scan_shape(&o, &sl, i, &ds, (i - lo) * o.scans, field, &e)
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
    if (rc == 0) {
        int test = 0;
        for (int i = 0; i < ds.n; i++)
            test += ds.split[i];
        fprintf(stderr, "makescans: %d scans of %d shapes (%d held out), %d classes -> %s\n",
                ds.n, hi - lo, test, ds.n_classes, o.out);
    }
out:
    if (rc)
        fprintf(stderr, "makescans: %s\n", err.msg);
    free(sl.shape);
    free(sl.label);
    free(sl.split);
    sp_dataset_clear(&ds);
    sp_cdb_clear(&db);
    sp_cdb_clear(&held);
    return rc ? 1 : 0;
}
