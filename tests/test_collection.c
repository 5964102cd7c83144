/* Organising a collection: fits per shape, running means as starts, clusters. Shapes are
 * synthetic scans of template instances, so the right answer is known. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "collection.h"
#include "rng.h"
#include "synth.h"
#include "test.h"

TEST(collection_fits_select_the_generating_template_and_cluster_every_shape)
{
    sp_catalogue c;
    sp_error err = {0};
    REQUIRE(sp_catalogue_load("models/templates", &c, &err) == 0);
    const sp_family *fam = sp_catalogue_family(&c, "mug");
    REQUIRE(fam && fam->n_templates >= 2);
    sp_cdb db;
    REQUIRE(sp_collection_init_db(&db, &c, 5, &err) == 0);
    int n = sp_test_quick() ? 8 : 24;
    db.shapes = calloc((size_t)n, sizeof *db.shapes);
    REQUIRE(db.shapes);
    float *xyz = malloc(3 * 3000 * sizeof *xyz);
    REQUIRE(xyz);
    sp_rng r;
    sp_rng_seed(&r, 17);
    int right = 0;
    for (int i = 0; i < n; i++) {
        const sp_template *t = &c.templates[fam->templates[i % fam->n_templates]];
        double raw[SP_TEMPLATE_MAX_PARAMS], p[SP_TEMPLATE_MAX_PARAMS];
        do {
            for (int k = 0; k < t->n_params; k++)
                raw[k] = t->params[k].lo + (t->params[k].hi - t->params[k].lo) * sp_rng_uniform(&r);
        } while (sp_template_normalise_params(t, raw, p) != 1);
        sp_box boxes[SP_TEMPLATE_MAX_NODES];
        sp_template_instantiate(t, p, boxes);
        size_t m = sp_synth_box_scan(boxes, t->n_nodes, 3000, (uint64_t)i + 1, 0.005, 0, xyz);
        /* running means from the shapes before this one */
        double mean_store[SP_CDB_MAX_FITS][SP_TEMPLATE_MAX_PARAMS];
        const double *means[SP_CDB_MAX_FITS] = {0};
        for (int k = 0; k < fam->n_templates; k++) {
            int ti = sp_cdb_template_index(&db, c.templates[fam->templates[k]].name);
            if (sp_collection_family_mean(&db, "mug", ti, i, mean_store[k]) > 0)
                means[k] = mean_store[k];
        }
        sp_cdb_shape *s = &db.shapes[i];
        snprintf(s->id, sizeof s->id, "mug_%d", i);
        strcpy(s->family, "mug");
        strcpy(s->type, t->name);
        sp_fit_options o;
        sp_fit_options_default(&o);
        o.seed = (uint64_t)i + 100;
        REQUIRE(sp_collection_fit_shape(&c, fam, xyz, m, means, &o, &db, s, &err) == 0);
        db.n_shapes = i + 1;
        CHECK_INT(s->n_fits, fam->n_templates);
        right += strcmp(db.template_names[s->fits[s->best_fit].template_index], s->type) == 0;
    }
    printf("    best template right for %d of %d shapes\n", right, n);
    CHECK(right >= n * 9 / 10);
    REQUIRE(sp_collection_cluster(&db, &c, 3, 0, 5, &err) == 0);
    CHECK(db.n_clusters >= fam->n_templates);
    int members = 0;
    for (int j = 0; j < db.n_clusters; j++) {
        CHECK(db.clusters[j].n_members > 0);
        members += db.clusters[j].n_members;
        for (int m = 0; m < db.clusters[j].n_members; m++) {
            const sp_cdb_shape *s = &db.shapes[db.clusters[j].members[m]];
            CHECK_INT(s->cluster, j);
            CHECK_INT(s->fits[s->best_fit].template_index, db.clusters[j].template_index);
        }
    }
    CHECK_INT(members, n);
    /* one cluster per 4 shapes of a template, at most 3: each template's count follows
     * how many shapes chose it */
    REQUIRE(sp_collection_cluster(&db, &c, 3, 4, 5, &err) == 0);
    for (int ti = 0; ti < db.n_templates; ti++) {
        int chose = 0, clusters = 0;
        for (int i = 0; i < db.n_shapes; i++)
            chose += db.shapes[i].fits[db.shapes[i].best_fit].template_index == ti;
        for (int j = 0; j < db.n_clusters; j++)
            clusters += db.clusters[j].template_index == ti;
        CHECK_INT(clusters, chose ? sp_collection_cluster_count(chose, 3, 4) : 0);
    }
    char path[128];
    snprintf(path, sizeof path, "/tmp/sp_collection_%d.db", (int)getpid());
    sp_cdb back;
    REQUIRE(sp_cdb_write(&db, path, &err) == 0);
    REQUIRE(sp_cdb_read(path, &back, &err) == 0);
    CHECK_INT(back.n_clusters, db.n_clusters);
    remove(path);
    sp_cdb_clear(&back);
    sp_cdb_clear(&db);
    sp_catalogue_clear(&c);
    free(xyz);
}

/* n shapes of the given width, height and depth (metres), varied a little, times `scale`,
 * with height and depth stored along axes `up` and `front`. */
static void frame_shapes(float *ext, int n, const double whd[3], double scale, int up, int front)
{
    for (int i = 0; i < n; i++) {
        double jitter = 1 + 0.05 * ((i % 5) - 2);
        int width = 3 - up - front;
        ext[3 * i + width] = (float)(whd[0] * jitter * scale);
        ext[3 * i + up] = (float)(whd[1] * scale);
        ext[3 * i + front] = (float)(whd[2] / jitter * scale);
    }
}

TEST(collection_cluster_count_follows_the_template_s_shapes)
{
    CHECK_INT(sp_collection_cluster_count(16, 10, 20), 1);  /* 0.8 rounds to 1 */
    CHECK_INT(sp_collection_cluster_count(35, 10, 20), 2);  /* 1.75 */
    CHECK_INT(sp_collection_cluster_count(121, 10, 20), 6);
    CHECK_INT(sp_collection_cluster_count(400, 10, 20), 10); /* capped at k */
    CHECK_INT(sp_collection_cluster_count(3, 10, 20), 1);   /* never none */
    CHECK_INT(sp_collection_cluster_count(3, 10, 0), 10);   /* the paper's rule: k */
}

TEST(collection_judge_names_the_unit_and_the_up_axis_of_a_family_s_meshes)
{
    sp_catalogue c;
    sp_error err = {0};
    REQUIRE(sp_catalogue_load("models/templates", &c, &err) == 0);
    double lo[SP_CATALOGUE_MAX_FAMILIES], hi[SP_CATALOGUE_MAX_FAMILIES];
    REQUIRE(sp_sizes_read("models/sizes.json", &c, lo, hi, &err) == 0);
    const sp_family *chair = sp_catalogue_family(&c, "chair"), *mug = sp_catalogue_family(&c, "mug"),
                    *sofa = sp_catalogue_family(&c, "sofa");
    REQUIRE(chair && mug && sofa);
    int fc = (int)(chair - c.families), fm = (int)(mug - c.families), fs = (int)(sofa - c.families);
    CHECK(lo[fc] > 0.5 && hi[fc] < 2 && lo[fm] > 0.05 && hi[fm] < 0.5);
    const double chair_whd[3] = {0.5, 0.9, 0.5}, mug_whd[3] = {0.12, 0.11, 0.09},
                 sofa_whd[3] = {2.0, 0.85, 0.9};
    float ext[3 * 9];
    sp_collection_verdict v;
    /* metres, +Y up: nothing to say */
    frame_shapes(ext, 9, chair_whd, 1, 1, 2);
    REQUIRE(sp_collection_judge(&c, chair, lo[fc], hi[fc], ext, 9, &v, &err) == 0);
    CHECK(v.n == 9 && !strcmp(v.unit, "m") && v.scale == 1 && v.placed && v.up == 1 &&
          v.n_outside == 0);
    CHECK(v.diagonal > 1.0 && v.diagonal < 1.2);
    /* millimetres, centimetres and inches are told apart by the range */
    frame_shapes(ext, 9, chair_whd, 1000, 1, 2);
    REQUIRE(sp_collection_judge(&c, chair, lo[fc], hi[fc], ext, 9, &v, &err) == 0);
    CHECK(v.unit && !strcmp(v.unit, "mm") && v.scale == 0.001 && v.n_outside == 9 && v.placed);
    frame_shapes(ext, 9, chair_whd, 100, 1, 2);
    REQUIRE(sp_collection_judge(&c, chair, lo[fc], hi[fc], ext, 9, &v, &err) == 0);
    CHECK(v.unit && !strcmp(v.unit, "cm"));
    frame_shapes(ext, 9, chair_whd, 1 / 0.0254, 1, 2);
    REQUIRE(sp_collection_judge(&c, chair, lo[fc], hi[fc], ext, 9, &v, &err) == 0);
    CHECK(v.unit && !strcmp(v.unit, "in"));
    /* mugs in millimetres read as millimetres, not as chairs in centimetres */
    frame_shapes(ext, 9, mug_whd, 1000, 1, 2);
    REQUIRE(sp_collection_judge(&c, mug, lo[fm], hi[fm], ext, 9, &v, &err) == 0);
    CHECK(v.unit && !strcmp(v.unit, "mm"));
    /* a size no common unit explains: no unit, and sizes not judged without a range */
    frame_shapes(ext, 9, chair_whd, 1e6, 1, 2);
    REQUIRE(sp_collection_judge(&c, chair, lo[fc], hi[fc], ext, 9, &v, &err) == 0);
    CHECK(v.unit == NULL && v.scale == 0);
    REQUIRE(sp_collection_judge(&c, chair, 0, 0, ext, 9, &v, &err) == 0);
    CHECK(v.unit && !strcmp(v.unit, "m") && v.n_outside == 0);
    /* Z-up chairs: height along z; width and depth alike, so the front is not told */
    frame_shapes(ext, 9, chair_whd, 1, 2, 1);
    REQUIRE(sp_collection_judge(&c, chair, lo[fc], hi[fc], ext, 9, &v, &err) == 0);
    CHECK(!v.placed && v.up == 2 && v.front == -1 && v.width == -1 && !strcmp(v.unit, "m"));
    CHECK(v.proportions[2] > v.proportions[1] + 0.2);
    /* a sofa facing +X (turned about +Y): misplaced, its width along z; a sofa is about as
     * tall as it is deep, so which of x and y is up is left open */
    frame_shapes(ext, 9, sofa_whd, 1, 1, 0);
    REQUIRE(sp_collection_judge(&c, sofa, lo[fs], hi[fs], ext, 9, &v, &err) == 0);
    CHECK(!v.placed && v.width == 2 && v.up == -1 && v.front == -1);
    /* a mug is about as tall as it is wide: Z-up mugs cannot be told, and are not called */
    frame_shapes(ext, 9, mug_whd, 1, 2, 1);
    REQUIRE(sp_collection_judge(&c, mug, lo[fm], hi[fm], ext, 9, &v, &err) == 0);
    CHECK(v.placed && v.up == 1);
    sp_catalogue_clear(&c);
}

TEST(collection_sizes_file_is_validated_and_names_the_family)
{
    sp_catalogue c;
    sp_error err = {0};
    REQUIRE(sp_catalogue_load("models/templates", &c, &err) == 0);
    double lo[SP_CATALOGUE_MAX_FAMILIES], hi[SP_CATALOGUE_MAX_FAMILIES];
    char path[] = "/tmp/sp-sizes-XXXXXX";
    int fd = mkstemp(path);
    REQUIRE(fd >= 0);
    FILE *f = fdopen(fd, "w");
    REQUIRE(f);
    fputs("{\"families\": {\"mug\": {\"min_m\": 0.3, \"max_m\": 0.1}}}", f);
    fclose(f);
    CHECK(sp_sizes_read(path, &c, lo, hi, &err) == SP_EFORMAT);
    CHECK(strstr(err.msg, path) && strstr(err.msg, "families.mug"));
    f = fopen(path, "w");
    REQUIRE(f);
    fputs("{\"families\": {\"mug\": {\"min_m\": 0.1, \"max_m\": 0.3}}}", f);
    fclose(f);
    REQUIRE(sp_sizes_read(path, &c, lo, hi, &err) == 0);
    int fm = (int)(sp_catalogue_family(&c, "mug") - c.families),
        fc = (int)(sp_catalogue_family(&c, "chair") - c.families);
    CHECK(lo[fm] == 0.1 && hi[fm] == 0.3 && lo[fc] == 0 && hi[fc] == 0);
    unlink(path);
    CHECK(sp_sizes_read(path, &c, lo, hi, &err) != 0);
    sp_catalogue_clear(&c);
}
