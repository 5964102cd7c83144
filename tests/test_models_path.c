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
#include "dataset.h"
#include "split.h"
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
    /* the split: the held-out shapes are in heldout.db beside it, never in the database */
    char held_path[160];
    snprintf(held_path, sizeof held_path, "%s/heldout.db", dir);
    sp_cdb held;
    REQUIRE(sp_cdb_read(held_path, &held, &err) == 0);
    CHECK_INT(db.n_shapes + held.n_shapes, per_family * c.n_families);
    for (int i = 0; i < db.n_shapes; i++)
        CHECK_INT(sp_dataset_split_of(db.shapes[i].id), 0);
    for (int i = 0; i < held.n_shapes; i++) {
        CHECK_INT(sp_dataset_split_of(held.shapes[i].id), 1);
        CHECK_INT(held.shapes[i].cluster, -1);
        for (int j = 0; j < db.n_shapes; j++)
            CHECK(strcmp(held.shapes[i].id, db.shapes[j].id) != 0);
    }
    REQUIRE(db.metadata && held.metadata);
    CHECK(strstr(db.metadata, "\"split\":{\"rule\"") != NULL);
    CHECK(strstr(held.metadata, "\"kind\":\"held_out\"") != NULL);
    sp_split_status st;
    sp_split_check(&db, db_path, &st);
    CHECK_INT(st.state, SP_SPLIT_CLEAN);
    sp_cdb_clear(&held);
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

static int files_equal(const char *a, const char *b)
{
    sp_error err = {0};
    size_t na = 0, nb = 0;
    char *x = sp_read_file(a, 1 << 28, &na, &err), *y = sp_read_file(b, 1 << 28, &nb, &err);
    int same = x && y && na == nb && memcmp(x, y, na) == 0;
    free(x);
    free(y);
    return same;
}

TEST(models_path_shards_merge_into_the_single_runs_files_byte_for_byte)
{
    char build[2048], cmd[16384], dir[64], path[256];
    if (harness_binary("tools/buildmodels", cmd, sizeof cmd) || harness_binary("tools/makescans", cmd, sizeof cmd) ||
        harness_build_dir(build, sizeof build))
        return;
    snprintf(dir, sizeof dir, "/tmp/sp_shards_%d", (int)getpid());
    int per_family = sp_test_quick() ? 1 : 2;
    /* one collection; a single run; three shards in another order, merged */
    const char *opts = "--batch 3 --bootstrap 1 --points 300 --zero-seconds";
    snprintf(cmd, sizeof cmd,
             "rm -rf %s && %s/tools/scanparse-gen --out %s/collection --per-family %d --format ply "
             ">/dev/null 2>&1 && B='%s/tools/buildmodels --collection %s/collection %s' && "
             "$B --out %s/single.db --held-out %s/single_held.db >/dev/null 2>&1 && "
             "for i in 2 0 1; do $B --shard $i/3 --out %s/part$i.db >/dev/null 2>&1 || exit 1; done && "
             "$B --out %s/merged.db --held-out %s/merged_held.db --merge %s/part1.db %s/part2.db "
             "%s/part0.db >/dev/null 2>&1",
             dir, build, dir, per_family, build, dir, opts, dir, dir, dir, dir, dir, dir, dir, dir);
    REQUIRE(system(cmd) == 0);
    char a[256], b[256];
    snprintf(a, sizeof a, "%s/single.db", dir);
    snprintf(b, sizeof b, "%s/merged.db", dir);
    CHECK(files_equal(a, b));
    snprintf(a, sizeof a, "%s/single_held.db", dir);
    snprintf(b, sizeof b, "%s/merged_held.db", dir);
    CHECK(files_equal(a, b));
    /* a shard file is a database of the bootstrap and its part, unclustered */
    sp_cdb part;
    sp_error err = {0};
    snprintf(path, sizeof path, "%s/part1.db", dir);
    REQUIRE(sp_cdb_read(path, &part, &err) == 0);
    CHECK_INT(part.n_clusters, 0);
    CHECK(part.metadata && strstr(part.metadata, "\"shard\":{\"index\":1,\"of\":3}"));
    sp_cdb_clear(&part);
    /* merges that must fail: a shard missing, one given twice, one of other settings */
    static const char *const bad[] = {"--merge %s/part0.db %s/part1.db",
                                      "--merge %s/part0.db %s/part1.db %s/part1.db",
                                      "--points 400 --merge %s/part0.db %s/part1.db %s/part2.db"};
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; k++) {
        char tail[512];
        snprintf(tail, sizeof tail, bad[k], dir, dir, dir);
        /* the tail comes after opts, so its --points overrides theirs */
        snprintf(cmd, sizeof cmd, "%s/tools/buildmodels --collection %s/collection %s --out "
                 "%s/bad.db %s >/dev/null 2>&1", build, dir, opts, dir, tail);
        CHECK(system(cmd) != 0);
    }
    snprintf(path, sizeof path, "%s/bad.db", dir);
    CHECK(access(path, F_OK) != 0);
    /* makescans likewise: one run, or three parts merged */
    snprintf(cmd, sizeof cmd,
             "M='%s/tools/makescans --db %s/single.db --held-out %s/single_held.db --collection "
             "%s/collection --scans 2 --resolution 16' && $M --out %s/ds.bin >/dev/null 2>&1 && "
             "for i in 0 1 2; do $M --shard $i/3 --out %s/ds$i.bin >/dev/null 2>&1 || exit 1; done && "
             "$M --out %s/dsm.bin --merge %s/ds2.bin %s/ds0.bin %s/ds1.bin >/dev/null 2>&1 && "
             "! $M --out %s/dsx.bin --merge %s/ds2.bin %s/ds0.bin >/dev/null 2>&1",
             build, dir, dir, dir, dir, dir, dir, dir, dir, dir, dir, dir, dir);
    CHECK(system(cmd) == 0);
    snprintf(a, sizeof a, "%s/ds.bin", dir);
    snprintf(b, sizeof b, "%s/dsm.bin", dir);
    CHECK(files_equal(a, b));
    snprintf(cmd, sizeof cmd, "rm -rf %s", dir);
    CHECK(system(cmd) == 0);
}

TEST(models_path_evaluation_refuses_a_database_built_with_its_test_shapes)
{
    char build[2048], cmd[8192], dir[64], path[256];
    if (harness_binary("tools/evalrecovery", cmd, sizeof cmd) ||
        harness_binary("tools/buildmodels", cmd, sizeof cmd) || harness_build_dir(build, sizeof build))
        return;
    snprintf(dir, sizeof dir, "/tmp/sp_split_%d", (int)getpid());
    char cwd[1024];
    REQUIRE(getcwd(cwd, sizeof cwd));
    snprintf(cmd, sizeof cmd,
             "rm -rf %s && mkdir -p %s/models && ln -s %s/models/templates %s/models/templates && "
             "%s/tools/scanparse-gen --out %s/collection --per-family 2 --format ply >/dev/null 2>&1 "
             "&& %s/tools/buildmodels --collection %s/collection --out %s/models/clusters.db "
             "--no-split --bootstrap 1 --points 300 >/dev/null 2>&1",
             dir, dir, cwd, dir, build, dir, build, dir, dir);
    REQUIRE(system(cmd) == 0);
    sp_cdb db;
    sp_error err = {0};
    snprintf(path, sizeof path, "%s/models/clusters.db", dir);
    REQUIRE(sp_cdb_read(path, &db, &err) == 0);
    sp_split_status st;
    sp_split_check(&db, path, &st);
    CHECK_INT(st.state, SP_SPLIT_BROKEN);
    CHECK(strstr(st.message, "--no-split") != NULL);
    /* the same shapes without metadata (a version 1 file): unknown, contaminated, not refused */
    free(db.metadata);
    db.metadata = NULL;
    sp_split_check(&db, path, &st);
    CHECK_INT(st.state, SP_SPLIT_UNKNOWN);
    CHECK(st.held_out_in_db > 0 && strstr(st.message, "contaminated"));
    sp_cdb_clear(&db);
    snprintf(cmd, sizeof cmd, "%s/tools/evalrecovery --models %s/models --collection "
             "%s/collection --out %s/r.json --per-family 1 2>%s/err.txt", build, dir, dir, dir,
             dir);
    CHECK(system(cmd) != 0);
    snprintf(path, sizeof path, "%s/err.txt", dir);
    char *text = sp_read_file(path, 1 << 16, NULL, &err);
    CHECK(text && strstr(text, "refusing to evaluate"));
    free(text);
    snprintf(cmd, sizeof cmd, "rm -rf %s", dir);
    CHECK(system(cmd) == 0);
}
