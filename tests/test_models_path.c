/* The whole `make models` path on a small collection, as CI runs it: the generator, then
 * buildmodels (fitting every template of each family, clustering), checked for sanity:
 * every shape fitted with every template of its family, every cluster non-empty, every
 * shape in a cluster, and the database reloading bit for bit. Runs the tools of the
 * runner's own build folder (make test builds them first). */
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "clusterdb.h"
#include "fileio.h"
#include "harness.h"
#include "template.h"
#include "test.h"

TEST(models_path_on_a_small_collection_gives_a_sane_database)
{
    char build[2048], cmd[8192], dir[64], db_path[128], again[128];
    if (harness_binary("tools/buildmodels", cmd, sizeof cmd) || harness_build_dir(build, sizeof build))
        return;
    snprintf(dir, sizeof dir, "/tmp/sp_models_path_%d", (int)getpid());
    snprintf(db_path, sizeof db_path, "%s/clusters.db", dir);
    snprintf(again, sizeof again, "%s/again.db", dir);
    int per_family = sp_test_quick() ? 1 : 2;
    snprintf(cmd, sizeof cmd,
             "rm -rf %s && %s/tools/scanparse-gen --out %s/collection --per-family %d --format ply "
             ">/dev/null 2>&1 && %s/tools/buildmodels --collection %s/collection --out %s "
             "--batch 4 >/dev/null 2>&1", dir, build, dir, per_family, build, dir, db_path);
    REQUIRE(system(cmd) == 0);
    sp_catalogue c;
    sp_cdb db, back;
    sp_error err = {0};
    REQUIRE(sp_catalogue_load("models/templates", &c, &err) == 0);
    REQUIRE(sp_cdb_read(db_path, &db, &err) == 0);
    CHECK_INT(db.n_shapes, per_family * c.n_families);
    int in_cluster = 0;
    for (int i = 0; i < db.n_shapes; i++) {
        const sp_cdb_shape *s = &db.shapes[i];
        const sp_family *f = sp_catalogue_family(&c, s->family);
        REQUIRE(f);
        CHECK_INT(s->n_fits, f->n_templates);
        CHECK(s->cluster >= 0 && s->cluster < db.n_clusters);
        in_cluster += s->cluster >= 0;
    }
    int members = 0;
    for (int k = 0; k < db.n_clusters; k++) {
        CHECK(db.clusters[k].n_members > 0);
        members += db.clusters[k].n_members;
    }
    CHECK_INT(members, db.n_shapes);
    CHECK_INT(in_cluster, db.n_shapes);
    REQUIRE(sp_cdb_write(&db, again, &err) == 0);
    size_t na = 0, nb = 0;
    char *a = sp_read_file(db_path, 1 << 26, &na, &err), *b = sp_read_file(again, 1 << 26, &nb, &err);
    REQUIRE(a && b);
    CHECK(na == nb && memcmp(a, b, na) == 0);
    REQUIRE(sp_cdb_read(again, &back, &err) == 0);
    sp_cdb_clear(&back);
    free(a);
    free(b);
    sp_cdb_clear(&db);
    sp_catalogue_clear(&c);
    snprintf(cmd, sizeof cmd, "rm -rf %s", dir);
    CHECK(system(cmd) == 0);
}
