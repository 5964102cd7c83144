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
    REQUIRE(sp_collection_cluster(&db, &c, 3, 5, &err) == 0);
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
