/* test_fuzz_regress - every input the fuzz targets (fuzz/) found that crashed, hung,
 * leaked or blew up memory, fed back through the same public readers a user calls (the
 * file path API on the committed bytes in tests/fuzz-regress/, or inline bytes), with the
 * clear error each must now give. Each test fails without its fix. */
#include <fcntl.h>
#include <limits.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "clusterdb.h"
#include "fileio.h"
#include "harness.h"
#include "pointio.h"
#include "template.h"
#include "meshio.h"
#include "test.h"

#define REGRESS "tests/fuzz-regress/"

/* A cluster database whose header claims a million shapes and 100,000 clusters in a
 * 1.2 kB file (checksum valid): the loader allocated 13 GB before reading a shape. It must
 * refuse the counts against the bytes left, naming the offset. */
TEST(fuzz_clusterdb_counts_are_checked_against_the_file_before_allocating)
{
    sp_cdb db;
    sp_error e = {0};
    CHECK_INT(sp_cdb_read(REGRESS "clusterdb_huge_counts.db", &db, &e), SP_EFORMAT);
    CHECK(strstr(e.msg, "byte 32: 2 templates, 1000000 shapes and 100000 clusters need at "
                        "least") != NULL);
    CHECK_INT(db.n_shapes, 0);
    CHECK(db.shapes == NULL);
}

/* A template file with text after its JSON object (a stray brace) loaded as if the text
 * were not there: cJSON stops after the first value. It must be refused, with the line. */
TEST(fuzz_template_text_after_the_json_value_is_refused)
{
    size_t len;
    char *good = sp_read_file("models/templates/mug_plain.json", 1 << 20, &len, NULL);
    REQUIRE(good != NULL);
    sp_template t;
    sp_error e = {0};
    REQUIRE(sp_template_parse(good, "mug_plain.json", &t, &e) == 0);
    char *bad = malloc(len + 16);
    REQUIRE(bad != NULL);
    snprintf(bad, len + 16, "%s}\n", good);
    CHECK_INT(sp_template_parse(bad, "mug_plain.json", &t, &e), SP_EFORMAT);
    int line = 1; /* the stray brace's: the line after the file's last newline */
    for (size_t i = 0; i < len; i++)
        line += good[i] == '\n';
    char want[96];
    snprintf(want, sizeof want, "mug_plain.json: text after the JSON value (line %d)", line);
    CHECK(strstr(e.msg, want) != NULL);
    snprintf(bad, len + 16, "%s \n\t\r\n", good);   /* white space after it is fine */
    CHECK_INT(sp_template_parse(bad, "mug_plain.json", &t, &e), 0);
    free(bad);
    free(good);
}

/* A key given twice: cJSON keeps both and the loader saw only the first. */
TEST(fuzz_template_key_given_twice_is_refused)
{
    const char *json =
        "{\"name\": \"cup\", \"families\": [\"mug\"], \"nodes\": [\n"
        "  {\"name\": \"body\", \"label\": \"body\",\n"
        "   \"size\": {\"x\": [0.3, 0.7, 0.5], \"y\": [0.3, 0.8, 0.6], \"z\": [0.3, 0.7, 0.5],"
        " \"y\": [0.1, 0.2, 0.15]},\n"
        "   \"centre\": {\"x\": [-0.1, 0.1, 0], \"y\": [-0.1, 0.1, 0], \"z\": [-0.1, 0.1, 0]}}]}";
    sp_template t;
    sp_error e = {0};
    CHECK_INT(sp_template_parse(json, "cup.json", &t, &e), SP_EFORMAT);
    CHECK(strstr(e.msg, "cup.json: template cup: node body: field y: given twice") != NULL);
    /* the same without the second y loads */
    char once[1024];
    snprintf(once, sizeof once, "%s", json);
    char *dup = strstr(once, ", \"y\": [0.1, 0.2, 0.15]");
    REQUIRE(dup != NULL);
    memmove(dup, dup + strlen(", \"y\": [0.1, 0.2, 0.15]"), strlen(dup) - 23 + 1);
    CHECK_INT(sp_template_parse(once, "cup.json", &t, &e), 0);
}

/* A template file with a NUL byte: the JSON parser stopped there, so the loader saw a
 * truncated text (or, as here, a valid object with the rest ignored). */
TEST(fuzz_template_file_with_a_nul_byte_is_refused)
{
    sp_template t;
    sp_error e = {0};
    CHECK_INT(sp_template_load(REGRESS "template_nul.json", &t, &e), SP_EFORMAT);
    CHECK(strstr(e.msg, "template_nul.json: byte 360: NUL byte, not a text file") != NULL);
}

/* A config file with a NUL byte: the parser stopped at it and dropped the lines after it
 * (here a bad max_points) unseen. The daemon must refuse the file at start (exit 2) and
 * say where. The config parser lives in the daemon, so the test runs the real one. */
TEST(fuzz_config_file_with_a_nul_byte_is_refused)
{
    char exe[PATH_MAX + 32];
    if (harness_binary("daemon/scanparsed", exe, sizeof exe))
        return;
    static char out[16384];
    const char *args[] = {"--config", REGRESS "config_nul.conf", "--models", "/nonexistent",
                          "--check", NULL};
    CHECK_INT(harness_run(exe, args, out, sizeof out), 2);
    CHECK(strstr(out, "config_nul.conf:2: NUL byte at byte 12: not a text file") != NULL);
}

/* A 158-byte binary_compressed PCD claiming 50 million points and 600 MB uncompressed: the
 * reader allocated the 600 MB before finding the 4-byte stream short. LZF expands at most
 * 88 times, so the size is refused first (found by review; the pcd target reports the
 * input as out-of-memory under run.sh's -malloc_limit_mb=256). */
TEST(fuzz_pcd_uncompressed_size_beyond_what_the_lzf_stream_can_hold_is_refused)
{
    sp_cloud_file c;
    sp_error e = {0};
    CHECK_INT(sp_points_read(REGRESS "pcd_lzf_size_beyond_stream.pcd", NULL, &c, &e),
              SP_EFORMAT);
    CHECK(strstr(e.msg, "pcd_lzf_size_beyond_stream.pcd: byte 150: uncompressed size "
                        "600000000 cannot come from 4 bytes of LZF data") != NULL);
    CHECK(c.xyz == NULL && c.n == 0);
}

/* A template whose offset range reaches 2.2e111: finite as a double, infinite once stored
 * as a float, so an instance at the top of the range had an infinite box (fuzz target
 * template's oracle). Bounds beyond +-1000 (the unit is the object's diagonal) are refused,
 * and so are bounds a float cannot tell apart. */
TEST(fuzz_template_range_bounds_must_be_sane_floats)
{
    sp_template t;
    sp_error e = {0};
    CHECK_INT(sp_template_load(REGRESS "template_range_beyond_float.json", &t, &e), SP_EFORMAT);
    CHECK(strstr(e.msg, "template chair_arms: node leg_lb: field offset.x: range value "
                        "2.22222e+111 beyond +-1000") != NULL);
    const char *tight =
        "{\"name\": \"cup\", \"families\": [\"mug\"], \"nodes\": [\n"
        "  {\"name\": \"body\", \"label\": \"body\",\n"
        "   \"size\": {\"x\": [0.3, 0.7, 0.5], \"y\": [0.3, 0.30000000001], \"z\": [0.3, 0.7]},\n"
        "   \"centre\": {\"x\": [-0.1, 0.1], \"y\": [-0.1, 0.1], \"z\": [-0.1, 0.1]}}]}";
    CHECK_INT(sp_template_parse(tight, "cup.json", &t, &e), SP_EFORMAT);
    CHECK(strstr(e.msg, "node body: field size.y: empty range") != NULL);
}

/* Cluster database shapes whose best fit (0xff000000) or cluster (2^31) index was read as
 * an int, became negative, and passed the range check (fuzz target clusterdb's oracle):
 * the loader promised indices in range and returned a negative one. */
TEST(fuzz_clusterdb_indices_of_2_to_the_31_and_above_are_out_of_range)
{
    sp_cdb db;
    sp_error e = {0};
    CHECK_INT(sp_cdb_read(REGRESS "clusterdb_best_fit_2e31.db", &db, &e), SP_EFORMAT);
    CHECK(strstr(e.msg, "byte 628: best fit 4278190080 is not one of the shape's fits") != NULL);
    CHECK_INT(sp_cdb_read(REGRESS "clusterdb_cluster_2e31.db", &db, &e), SP_EFORMAT);
    CHECK(strstr(e.msg, "byte 628: cluster 2147483648 out of range") != NULL);
    CHECK(db.shapes == NULL);
}

/* A PLY naming two label values alike (`comment label 1 leg`, `comment label 6 leg`): the
 * mesh got one label "leg" but a face label index per value, past the mesh's labels. If it
 * reads, every face label must be one of the mesh's (fuzz-ci, ply). */
TEST(fuzz_ply_label_values_of_one_name_give_valid_face_labels)
{
    sp_mesh m;
    sp_error e = {0};
    if (sp_mesh_read(REGRESS "ply_two_label_values_one_name.ply", &m, &e) != 0) {
        printf("    refused: %s\n", e.msg);
        return;
    }
    for (size_t i = 0; i < 3 * m.n_faces; i++)
        CHECK(m.f[i] < m.n_vertices);
    for (size_t i = 0; i < m.n_faces; i++)
        CHECK(m.face_label[i] == SP_LABEL_NONE ||
              (m.face_label[i] >= 0 && m.face_label[i] < m.n_labels));
    sp_mesh_clear(&m);
}
