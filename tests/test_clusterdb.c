/* The cluster database file: round trip bit for bit, and every kind of damage refused. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "clusterdb.h"
#include "fileio.h"
#include "test.h"

static void make_db(sp_cdb *db)
{
    sp_cdb_init(db);
    db->seed = 77;
    db->n_templates = 2;
    db->template_names = calloc(2, sizeof *db->template_names);
    db->template_params = calloc(2, sizeof *db->template_params);
    strcpy(db->template_names[0], "chair_four_legs");
    strcpy(db->template_names[1], "chair_arms");
    db->template_params[0] = 3;
    db->template_params[1] = 5;
    db->n_shapes = 3;
    db->shapes = calloc(3, sizeof *db->shapes);
    for (int i = 0; i < 3; i++) {
        sp_cdb_shape *s = &db->shapes[i];
        snprintf(s->id, sizeof s->id, "chair_%04d", i);
        snprintf(s->source, sizeof s->source, "chair/chair_%04d.ply", i);
        strcpy(s->family, "chair");
        strcpy(s->type, i == 2 ? "chair_arms" : "chair_four_legs");
        s->n_fits = 2;
        for (int f = 0; f < 2; f++) {
            s->fits[f].template_index = f;
            s->fits[f].energy = 0.01f * (float)(i + f + 1);
            s->fits[f].score = 0.011f * (float)(i + f + 1);
            s->fits[f].seconds = 0.05f;
            for (int p = 0; p < db->template_params[f]; p++)
                s->fits[f].params[p] = 0.1 * p + i;
        }
        s->best_fit = i == 2;
        s->frame_scale = 1.5f;
        s->frame_centre[1] = 0.4f;
        s->cluster = i == 2;
    }
    db->n_clusters = 2;
    db->clusters = calloc(2, sizeof *db->clusters);
    db->clusters[0].template_index = 0;
    db->clusters[0].n_members = 2;
    db->clusters[0].members = malloc(2 * sizeof(int));
    db->clusters[0].members[0] = 0;
    db->clusters[0].members[1] = 1;
    db->clusters[1].template_index = 1;
    db->clusters[1].n_members = 1;
    db->clusters[1].members = malloc(sizeof(int));
    db->clusters[1].members[0] = 2;
    for (int p = 0; p < 5; p++)
        db->clusters[1].mean[p] = 2 + 0.1 * p;
}

static char *tmp_path(char *buf, size_t n, const char *name)
{
    snprintf(buf, n, "/tmp/sp_cdb_%d_%s", (int)getpid(), name);
    return buf;
}

static int write_bytes(const char *path, const void *p, size_t n)
{
    FILE *f = fopen(path, "wb");
    if (!f)
        return -1;
    size_t w = fwrite(p, 1, n, f);
    fclose(f);
    return w == n ? 0 : -1;
}

TEST(cluster_database_round_trips_bit_for_bit)
{
    sp_cdb db, back;
    sp_error err = {0};
    char a[256], b[256];
    make_db(&db);
    REQUIRE(sp_cdb_write(&db, tmp_path(a, sizeof a, "a.db"), &err) == 0);
    REQUIRE(sp_cdb_read(a, &back, &err) == 0);
    CHECK_INT(back.n_shapes, 3);
    CHECK_INT(back.n_clusters, 2);
    CHECK(strcmp(back.shapes[2].type, "chair_arms") == 0);
    CHECK_NEAR(back.shapes[1].fits[1].params[4], 1.4, 1e-12);
    CHECK_INT(back.clusters[0].members[1], 1);
    REQUIRE(sp_cdb_write(&back, tmp_path(b, sizeof b, "b.db"), &err) == 0);
    size_t na, nb;
    char *x = sp_read_file(a, 1 << 20, &na, &err), *y = sp_read_file(b, 1 << 20, &nb, &err);
    REQUIRE(x && y);
    CHECK(na == nb && memcmp(x, y, na) == 0);
    free(x);
    free(y);
    remove(a);
    remove(b);
    sp_cdb_clear(&db);
    sp_cdb_clear(&back);
}

TEST(cluster_database_refuses_damage_truncation_and_other_versions)
{
    sp_cdb db, back;
    sp_error err = {0};
    char a[256], c[256];
    make_db(&db);
    REQUIRE(sp_cdb_write(&db, tmp_path(a, sizeof a, "good.db"), &err) == 0);
    size_t n;
    unsigned char *bytes = (unsigned char *)sp_read_file(a, 1 << 20, &n, &err);
    REQUIRE(bytes);
    /* a flipped byte */
    bytes[100] ^= 0x40;
    REQUIRE(write_bytes(tmp_path(c, sizeof c, "bad.db"), bytes, n) == 0);
    CHECK_INT(sp_cdb_read(c, &back, &err), SP_EFORMAT);
    CHECK(strstr(err.msg, "checksum") && strstr(err.msg, c));
    bytes[100] ^= 0x40;
    /* truncated */
    REQUIRE(write_bytes(c, bytes, n - 9) == 0);
    CHECK_INT(sp_cdb_read(c, &back, &err), SP_EFORMAT);
    CHECK(back.shapes == NULL);
    /* another version with a valid checksum */
    bytes[8] = 3;
    uint32_t crc = sp_crc32(0, bytes, n - 4);
    for (int k = 0; k < 4; k++)
        bytes[n - 4 + k] = (unsigned char)(crc >> (8 * k));
    REQUIRE(write_bytes(c, bytes, n) == 0);
    CHECK_INT(sp_cdb_read(c, &back, &err), SP_EFORMAT);
    CHECK(strstr(err.msg, "version 3") != NULL);
    /* not a database at all */
    REQUIRE(write_bytes(c, "hello, world, this is text", 26) == 0);
    CHECK_INT(sp_cdb_read(c, &back, &err), SP_EFORMAT);
    CHECK_INT(sp_cdb_read("/nonexistent/x.db", &back, &err), SP_EIO);
    CHECK_NEAR(sp_crc32(0, "123456789", 9), 0xcbf43926u, 0); /* the standard check value */
    free(bytes);
    remove(a);
    remove(c);
    sp_cdb_clear(&db);
}

TEST(cluster_database_keeps_its_metadata_and_still_reads_version_1)
{
    sp_cdb db, back;
    sp_error err = {0};
    char a[256], c[256];
    make_db(&db);
    db.metadata = strdup("{\"split\": {\"rule\": \"test\"}}");
    REQUIRE(db.metadata);
    REQUIRE(sp_cdb_write(&db, tmp_path(a, sizeof a, "meta.db"), &err) == 0);
    REQUIRE(sp_cdb_read(a, &back, &err) == 0);
    REQUIRE(back.metadata);
    CHECK(strcmp(back.metadata, db.metadata) == 0);
    CHECK_INT(back.n_shapes, 3);
    sp_cdb_clear(&back);
    /* the same database as version 1: no metadata length, no metadata */
    size_t n;
    unsigned char *bytes = (unsigned char *)sp_read_file(a, 1 << 20, &n, &err);
    REQUIRE(bytes);
    size_t at = 8 + 4 + 8 + 12, m = strlen(db.metadata);
    memmove(bytes + at, bytes + at + 4 + m, n - at - 4 - m);
    n -= 4 + m;
    bytes[8] = 1;
    uint32_t crc = sp_crc32(0, bytes, n - 4);
    for (int k = 0; k < 4; k++)
        bytes[n - 4 + k] = (unsigned char)(crc >> (8 * k));
    REQUIRE(write_bytes(tmp_path(c, sizeof c, "v1.db"), bytes, n) == 0);
    REQUIRE(sp_cdb_read(c, &back, &err) == 0);
    CHECK(back.metadata == NULL);
    CHECK_INT(back.n_shapes, 3);
    CHECK_INT(back.clusters[0].members[1], 1);
    sp_cdb_clear(&back);
    /* metadata with a NUL byte in it, or longer than the file, is refused */
    free(bytes);
    bytes = (unsigned char *)sp_read_file(a, 1 << 20, &n, &err);
    REQUIRE(bytes);
    bytes[at + 4 + 3] = 0;
    crc = sp_crc32(0, bytes, n - 4);
    for (int k = 0; k < 4; k++)
        bytes[n - 4 + k] = (unsigned char)(crc >> (8 * k));
    REQUIRE(write_bytes(c, bytes, n) == 0);
    CHECK_INT(sp_cdb_read(c, &back, &err), SP_EFORMAT);
    CHECK(strstr(err.msg, "NUL") && strstr(err.msg, "byte 36"));
    bytes[at] = 0xff;
    bytes[at + 1] = 0xff;
    bytes[at + 2] = 0x0f;
    crc = sp_crc32(0, bytes, n - 4);
    for (int k = 0; k < 4; k++)
        bytes[n - 4 + k] = (unsigned char)(crc >> (8 * k));
    REQUIRE(write_bytes(c, bytes, n) == 0);
    CHECK_INT(sp_cdb_read(c, &back, &err), SP_EFORMAT);
    CHECK(strstr(err.msg, "metadata length") != NULL);
    free(bytes);
    remove(a);
    remove(c);
    sp_cdb_clear(&db);
}
