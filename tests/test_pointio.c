/* test_pointio.c - point files: real PCD scans (ascii and binary_compressed), own PCD
 * fixtures in every DATA form, LZF streams with back references, XYZ, OBJ vertices, PLY
 * points with colour and labels, the labelled-points writer, NaN handling, and broken
 * files of every kind, each failing with the file, the line or byte, and the problem. */
#include "test.h"

#include <dirent.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "pointio.h"
#include "rng.h"

/* ---- Scratch files: one folder per run, emptied and removed at exit ------------------- */

static char scratch_dir[64];

static void scratch_remove(void)
{
    DIR *d = opendir(scratch_dir);
    if (d) {
        struct dirent *e;
        char p[512];
        while ((e = readdir(d)))
            if (e->d_name[0] != '.') {
                snprintf(p, sizeof p, "%s/%s", scratch_dir, e->d_name);
                remove(p);
            }
        closedir(d);
    }
    rmdir(scratch_dir);
}

static const char *scratch(char *buf, size_t cap, const char *name)
{
    if (!scratch_dir[0]) {
        strcpy(scratch_dir, "/tmp/sp_pointio_XXXXXX");
        if (!mkdtemp(scratch_dir))
            strcpy(scratch_dir, ".");
        else
            atexit(scratch_remove);
    }
    snprintf(buf, cap, "%s/%s", scratch_dir, name);
    return buf;
}

static void put_file(const char *path, const void *data, size_t n)
{
    FILE *f = fopen(path, "wb");
    if (!f)
        return;
    fwrite(data, 1, n, f);
    fclose(f);
}

typedef struct {
    unsigned char b[16384];
    size_t n;
} bytes;

static void b_str(bytes *x, const char *s)
{
    size_t n = strlen(s);
    memcpy(x->b + x->n, s, n);
    x->n += n;
}

static void b_u32(bytes *x, uint32_t v)
{
    for (int i = 0; i < 4; i++)
        x->b[x->n++] = (unsigned char)(v >> (8 * i));
}

static void b_f32(bytes *x, float f)
{
    uint32_t u;
    memcpy(&u, &f, 4);
    b_u32(x, u);
}

static void b_mem(bytes *x, const void *p, size_t n)
{
    memcpy(x->b + x->n, p, n);
    x->n += n;
}

/* Every point finite and inside [lo, hi] on each axis. */
static int all_within(const sp_cloud_file *c, const float lo[3], const float hi[3])
{
    for (size_t i = 0; i < c->n; i++)
        for (int k = 0; k < 3; k++) {
            float v = c->xyz[3 * i + k];
            if (!isfinite(v) || v < lo[k] || v > hi[k])
                return 0;
        }
    return 1;
}

static int read_ok(const char *path, const sp_points_options *opt, sp_cloud_file *c)
{
    sp_error err = {0};
    int rc = sp_points_read(path, opt, c, &err);
    if (rc)
        printf("    %s\n", err.msg);
    return rc == 0;
}

/* ---- Real scans ------------------------------------------------------------------------- */

static int have(const char *path)
{
    if (access(path, R_OK) == 0)
        return 1;
    printf("    note: %s is missing; test skipped\n", path);
    return 0;
}

TEST(pointio_real_pcn_chair_ascii_pcd_has_1193_points)
{
    const char *path = "tests/data/pcn-partial/chair.pcd";
    if (!have(path))
        return;
    sp_cloud_file c;
    REQUIRE(read_ok(path, NULL, &c));
    CHECK_INT(c.n, 1193);
    CHECK_INT(c.n_file, 1193);
    CHECK_INT(c.n_nan, 0);
    CHECK_INT(c.width, 1193);
    CHECK_INT(c.height, 1);
    CHECK(c.rgb == NULL && c.label == NULL);
    const float lo[3] = {-1, -1, -1}, hi[3] = {1, 1, 1};
    CHECK(all_within(&c, lo, hi));
    /* the first point as printed in the file */
    CHECK_NEAR(c.xyz[0], -0.19015878, 1e-7);
    CHECK_NEAR(c.xyz[2], 0.22771084, 1e-7);
    sp_cloud_file_clear(&c);
}

TEST(pointio_real_milk_binary_compressed_pcd_is_consistent_with_header)
{
    const char *path = "tests/data/pcl-scans/milk.pcd";
    if (!have(path))
        return;
    sp_cloud_file c;
    REQUIRE(read_ok(path, NULL, &c));
    CHECK_INT(c.n_file, 13704);
    CHECK_INT((size_t)c.width * c.height, c.n_file);
    CHECK_INT(c.n + c.n_nan, c.n_file);
    CHECK(c.n > 10000);
    /* a milk carton about 0.7 to 0.9 m in front of the sensor, well under a metre wide */
    const float lo[3] = {-1, -1, 0.5f}, hi[3] = {1, 1, 6};
    CHECK(all_within(&c, lo, hi));
    sp_cloud_file_clear(&c);
}

TEST(pointio_real_organised_stereo_scan_drops_or_keeps_nan_pixels)
{
    const char *path = "tests/data/pcl-scans/table_scene_mug_stereo_textured.pcd";
    if (!have(path))
        return;
    sp_cloud_file c;
    REQUIRE(read_ok(path, NULL, &c));
    CHECK_INT(c.width, 640);
    CHECK_INT(c.height, 480);
    CHECK_INT(c.n_file, 640 * 480);
    /* 97920 pixels without depth, counted independently by decoding the LZF data in a
     * separate script during development */
    CHECK_INT(c.n_nan, 97920);
    CHECK_INT(c.n, 640 * 480 - 97920);
    CHECK(c.rgb != NULL);
    const float lo[3] = {-3, -3, 0.5f}, hi[3] = {3, 3, 6};
    CHECK(all_within(&c, lo, hi));
    /* not all one colour */
    int varied = 0;
    for (size_t i = 1; i < c.n && !varied; i++)
        varied = memcmp(c.rgb, c.rgb + 3 * i, 3) != 0;
    CHECK(varied);
    sp_cloud_file_clear(&c);

    sp_points_options keep = {.keep_nan = 1};
    REQUIRE(read_ok(path, &keep, &c));
    CHECK_INT(c.n, 640 * 480);
    CHECK_INT(c.n_nan, 97920);
    size_t nan = 0;
    for (size_t i = 0; i < c.n; i++)
        nan += isnan(c.xyz[3 * i]) || isnan(c.xyz[3 * i + 2]);
    CHECK_INT(nan, 97920);
    sp_cloud_file_clear(&c);
}

/* ---- Own fixtures --------------------------------------------------------------------- */

TEST(pointio_pcd_ascii_fixture_reads_rgb_labels_and_nan_pixels)
{
    sp_cloud_file c;
    REQUIRE(read_ok("tests/data/io/scan_nan.pcd", NULL, &c));
    CHECK_INT(c.n_file, 6);
    CHECK_INT(c.n_nan, 2);
    CHECK_INT(c.n, 4);
    CHECK_INT(c.width, 3);
    CHECK_INT(c.height, 2);
    REQUIRE(c.rgb && c.label);
    const float z[4] = {1.5f, 1.25f, 2.0f, 2.5f};
    const uint8_t rgb[4][3] = {{255, 0, 0}, {0, 255, 0}, {0, 0, 255}, {200, 100, 50}};
    const int32_t label[4] = {1, 2, 1, 3};
    for (int i = 0; i < 4; i++) {
        CHECK(c.xyz[3 * i + 2] == z[i]);
        CHECK(memcmp(c.rgb + 3 * i, rgb[i], 3) == 0);
        CHECK_INT(c.label[i], label[i]);
    }
    sp_cloud_file_clear(&c);
    sp_points_options keep = {.keep_nan = 1};
    REQUIRE(read_ok("tests/data/io/scan_nan.pcd", &keep, &c));
    CHECK_INT(c.n, 6);
    CHECK(isnan(c.xyz[3 * 1]) && isnan(c.xyz[3 * 4 + 2]) && c.xyz[3 * 4] == 0.2f);
    CHECK_INT(c.rgb[3 * 4 + 2], 30);
    sp_cloud_file_clear(&c);
}

/* n points of a small spiral, with colours, and a few NaN points. */
static void spiral(float *xyz, uint8_t *rgb, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        float t = 0.1f * (float)i;
        xyz[3 * i] = cosf(t);
        xyz[3 * i + 1] = sinf(t);
        xyz[3 * i + 2] = 1.0f + 0.01f * (float)i;
        rgb[3 * i] = (uint8_t)i;
        rgb[3 * i + 1] = (uint8_t)(255 - i);
        rgb[3 * i + 2] = (uint8_t)(7 * i);
    }
    xyz[3 * 5 + 2] = NAN;
    xyz[3 * 17] = NAN;
}

TEST(pointio_pcd_writer_round_trips_in_every_data_form)
{
    enum { N = 40 };
    float xyz[3 * N];
    uint8_t rgb[3 * N];
    spiral(xyz, rgb, N);
    const char *names[3] = {"ascii.pcd", "binary.pcd", "compressed.pcd"};
    for (int form = SP_PCD_ASCII; form <= SP_PCD_BINARY_COMPRESSED; form++) {
        char path[256];
        sp_error err = {0};
        scratch(path, sizeof path, names[form]);
        CHECK_INT(sp_points_write_pcd(path, xyz, rgb, N, form, &err), 0);
        sp_points_options keep = {.keep_nan = 1};
        sp_cloud_file c;
        REQUIRE(read_ok(path, &keep, &c));
        CHECK_INT(c.n, N);
        CHECK_INT(c.n_nan, 2);
        REQUIRE(c.rgb != NULL);
        for (size_t i = 0; i < 3 * N; i++)
            CHECK(c.xyz[i] == xyz[i] || (isnan(c.xyz[i]) && isnan(xyz[i])));
        CHECK(memcmp(c.rgb, rgb, sizeof rgb) == 0);
        sp_cloud_file_clear(&c);
        REQUIRE(read_ok(path, NULL, &c));
        CHECK_INT(c.n, N - 2);
        CHECK(c.xyz[3 * 5 + 2] == xyz[3 * 6 + 2]); /* point 6 moved up to 5 */
        CHECK(memcmp(c.rgb + 3 * 5, rgb + 3 * 6, 3) == 0);
        sp_cloud_file_clear(&c);
        remove(path);
    }
}

/* A small LZF compressor for the tests: greedy, the longest match at any distance,
 * so that the streams have short and long back references, overlapping runs included. */
static size_t lzf_compress(const uint8_t *in, size_t n, uint8_t *out)
{
    size_t ip = 0, op = 0, lit = 0;
    while (ip <= n) {
        size_t best = 0, dist = 0;
        for (size_t d = 1; ip < n && d <= ip && d <= 8192; d++) {
            size_t l = 0;
            while (ip + l < n && l < 264 && in[ip + l - d] == in[ip + l])
                l++;
            if (l > best) {
                best = l;
                dist = d;
            }
        }
        if (best >= 3 || ip == n) {
            while (lit < ip) { /* pending literals in runs of up to 32 */
                size_t run = ip - lit < 32 ? ip - lit : 32;
                out[op++] = (uint8_t)(run - 1);
                memcpy(out + op, in + lit, run);
                op += run;
                lit += run;
            }
            if (ip == n)
                break;
            size_t len = best - 2;
            if (len < 7) {
                out[op++] = (uint8_t)((len << 5) | ((dist - 1) >> 8));
            } else {
                out[op++] = (uint8_t)((7 << 5) | ((dist - 1) >> 8));
                out[op++] = (uint8_t)(len - 7);
            }
            out[op++] = (uint8_t)((dist - 1) & 0xff);
            ip += best;
            lit = ip;
        } else {
            ip++;
        }
    }
    return op;
}

TEST(pointio_lzf_decodes_literals_short_long_and_overlapping_references)
{
    /* "abc", then 9 bytes from 3 back (length 7 + 0 + 2, overlapping), then 3 from 12 back */
    const uint8_t s[] = {0x02, 'a', 'b', 'c', 0xE0, 0x00, 0x02, 0x20, 0x0B};
    uint8_t out[15];
    sp_error err = {0};
    REQUIRE(sp_lzf_decompress(s, sizeof s, out, sizeof out, &err) == 0);
    CHECK(memcmp(out, "abcabcabcabcabc", 15) == 0);
    /* random data with repeats, through the test compressor and back */
    sp_rng r;
    sp_rng_seed(&r, 7);
    static uint8_t data[6000], packed[7000], back[6000];
    for (size_t i = 0; i < sizeof data;) {
        if (i > 300 && sp_rng_below(&r, 2)) { /* repeat 3 to 300 bytes from up to 300 back */
            size_t len = 3 + sp_rng_below(&r, 298), d = 1 + sp_rng_below(&r, 300);
            for (size_t k = 0; k < len && i < sizeof data; k++, i++)
                data[i] = data[i - d];
        } else {
            data[i++] = (uint8_t)sp_rng_below(&r, 256);
        }
    }
    size_t n = lzf_compress(data, sizeof data, packed);
    CHECK(n < sizeof data);
    REQUIRE(sp_lzf_decompress(packed, n, back, sizeof back, &err) == 0);
    CHECK(memcmp(data, back, sizeof data) == 0);
}

/* The header of a PCD with x y z (and more fields when given) and three points. */
static void pcd_head(bytes *x, const char *fields, const char *data)
{
    x->n = 0;
    b_str(x, "# .PCD v0.7\nVERSION 0.7\n");
    b_str(x, fields ? fields : "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n");
    b_str(x, "WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS 3\nDATA ");
    b_str(x, data);
    b_str(x, "\n");
}

TEST(pointio_pcd_binary_compressed_with_back_references_and_padding_field)
{
    /* fields x y z, a 2-byte padding field, a label; organised 3x1, point 1 NaN */
    bytes x;
    pcd_head(&x, "FIELDS x y z _ label\nSIZE 4 4 4 2 4\nTYPE F F F U U\nCOUNT 1 1 1 1 1\n",
             "binary_compressed");
    const float p[3][3] = {{1, 2, 3}, {NAN, NAN, NAN}, {1, 2, 3.5f}};
    uint8_t raw[3 * 18];
    size_t k = 0;
    for (int f = 0; f < 3; f++)
        for (int i = 0; i < 3; i++, k += 4)
            memcpy(raw + k, &p[i][f], 4);
    memset(raw + k, 0xAB, 6);
    k += 6;
    for (uint32_t i = 0; i < 3; i++, k += 4) {
        uint32_t l = i == 2 ? 0xFFFFFFFFu >> 1 : i + 4;
        memcpy(raw + k, &l, 4);
    }
    uint8_t packed[256];
    size_t n = lzf_compress(raw, k, packed);
    b_u32(&x, (uint32_t)n);
    b_u32(&x, (uint32_t)k);
    b_mem(&x, packed, n);
    b_str(&x, "padding after the data, as PCL leaves it");
    char path[256];
    put_file(scratch(path, sizeof path, "backref.pcd"), x.b, x.n);
    sp_cloud_file c;
    REQUIRE(read_ok(path, NULL, &c));
    CHECK_INT(c.n, 2);
    CHECK_INT(c.n_nan, 1);
    REQUIRE(c.label != NULL);
    CHECK(c.xyz[3] == 1 && c.xyz[4] == 2 && c.xyz[5] == 3.5f);
    CHECK_INT(c.label[0], 4);
    CHECK_INT(c.label[1], INT32_MAX);
    sp_cloud_file_clear(&c);
    remove(path);
}

TEST(pointio_pcd_binary_reads_double_coordinates_integer_rgba_and_signed_labels)
{
    bytes x;
    pcd_head(&x, "FIELDS x y z rgba label\nSIZE 8 8 8 4 2\nTYPE F F F U I\nCOUNT 1 1 1 1 1\n",
             "binary");
    for (int i = 0; i < 3; i++) {
        double v[3] = {0.125 * i, -2.5, 1e-3 * i};
        for (int k = 0; k < 3; k++) {
            uint64_t u;
            memcpy(&u, &v[k], 8);
            b_u32(&x, (uint32_t)u);
            b_u32(&x, (uint32_t)(u >> 32));
        }
        b_u32(&x, 0xFF000000u | (uint32_t)(10 * i) << 16 | (uint32_t)(20 * i) << 8 | 5u);
        int16_t l = i == 1 ? -1 : (int16_t)(300 + i);
        x.b[x.n++] = (unsigned char)(uint16_t)l;
        x.b[x.n++] = (unsigned char)((uint16_t)l >> 8);
    }
    char path[256];
    put_file(scratch(path, sizeof path, "double.pcd"), x.b, x.n);
    sp_cloud_file c;
    REQUIRE(read_ok(path, NULL, &c));
    REQUIRE(c.n == 3 && c.rgb && c.label);
    CHECK(c.xyz[3] == 0.125f && c.xyz[4] == -2.5f && c.xyz[8] == (float)2e-3);
    const uint8_t want[3] = {20, 40, 5};
    CHECK(memcmp(c.rgb + 6, want, 3) == 0);
    CHECK_INT(c.label[0], 300);
    CHECK_INT(c.label[1], SP_LABEL_NONE);
    CHECK_INT(c.label[2], 302);
    sp_cloud_file_clear(&c);
    remove(path);
}

TEST(pointio_xyz_and_obj_vertices_read_with_separators_and_comments)
{
    sp_cloud_file c;
    REQUIRE(read_ok("tests/data/io/points.xyz", NULL, &c));
    CHECK_INT(c.n, 6);
    const float want[6][3] = {{0, 0, 0}, {1, 2, 3}, {1.5f, 2.5f, 3.5f},
                              {-1, -2, -3}, {400, 5, 6}, {7, 8, 9}};
    for (int i = 0; i < 6; i++)
        for (int k = 0; k < 3; k++)
            CHECK(c.xyz[3 * i + k] == want[i][k]);
    sp_cloud_file_clear(&c);
    REQUIRE(read_ok("tests/data/io/groups_polygons.obj", NULL, &c));
    CHECK_INT(c.n, 8);
    CHECK(c.xyz[3 * 7] == 0 && c.xyz[3 * 7 + 1] == 1 && c.xyz[3 * 7 + 2] == 1);
    sp_cloud_file_clear(&c);
    char path[256];
    const char *src = "v 1 2 3\nvn 0 0 1\nv nan 0 0\nf 1 2 3\nv 4 5 6\n";
    put_file(scratch(path, sizeof path, "nan.obj"), src, strlen(src));
    REQUIRE(read_ok(path, NULL, &c));
    CHECK_INT(c.n, 2);
    CHECK_INT(c.n_nan, 1);
    CHECK(c.xyz[3] == 4);
    sp_cloud_file_clear(&c);
    remove(path);
}

TEST(pointio_ply_points_with_colour_labels_names_and_nan)
{
    char path[256];
    const char *src = "ply\nformat ascii 1.0\ncomment label 1 seat\n"
                      "element vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
                      "property float nx\nproperty uchar red\nproperty uchar green\n"
                      "property uchar blue\nproperty uint label\n"
                      "element face 1\nproperty list uchar int vertex_indices\nend_header\n"
                      "0 0 0 1 10 20 30 1\nnan 0 0 1 0 0 0 0\n1 1 1 0 40 50 60 2\n"
                      "2 2 2 0 70 80 90 1\n3 0 2 3\n";
    put_file(scratch(path, sizeof path, "points.ply"), src, strlen(src));
    sp_cloud_file c;
    REQUIRE(read_ok(path, NULL, &c));
    CHECK_INT(c.n, 3);
    CHECK_INT(c.n_nan, 1);
    REQUIRE(c.rgb && c.label);
    CHECK_INT(c.rgb[3 * 1 + 1], 50);
    CHECK_INT(c.label[1], 2);
    CHECK_INT(c.n_label_names, 2);
    CHECK(strcmp(c.label_names[1], "seat") == 0 && c.label_names[0][0] == '\0');
    sp_cloud_file_clear(&c);
    remove(path);
}

TEST(pointio_labelled_points_ply_writer_round_trips_and_colours_by_label)
{
    enum { N = 30 };
    float xyz[3 * N];
    uint8_t rgb[3 * N];
    int32_t label[N];
    spiral(xyz, rgb, N);
    for (int i = 0; i < N; i++)
        label[i] = i % 4 == 3 ? SP_LABEL_NONE : i % 4;
    const char *names[3] = {"leg", "", "back"};
    char path[256];
    sp_error err = {0};
    scratch(path, sizeof path, "labelled.ply");
    REQUIRE(sp_points_write_ply(path, xyz, N, label, NULL, names, 3, &err) == 0);
    sp_points_options keep = {.keep_nan = 1};
    sp_cloud_file c;
    REQUIRE(read_ok(path, &keep, &c));
    CHECK_INT(c.n, N);
    REQUIRE(c.label && c.rgb);
    CHECK(memcmp(c.label, label, sizeof label) == 0);
    for (size_t i = 0; i < 3 * N; i++)
        CHECK(c.xyz[i] == xyz[i] || (isnan(c.xyz[i]) && isnan(xyz[i])));
    uint8_t want[3];
    sp_points_label_colour(2, want);
    CHECK(memcmp(c.rgb + 3 * 2, want, 3) == 0);
    sp_points_label_colour(0, want);
    CHECK(memcmp(c.rgb, want, 3) == 0 && memcmp(c.rgb + 3, c.rgb, 3) != 0);
    CHECK(c.rgb[3 * 3] == 128 && c.rgb[3 * 3 + 2] == 128); /* no label: grey */
    CHECK_INT(c.n_label_names, 3);
    CHECK(strcmp(c.label_names[0], "leg") == 0 && strcmp(c.label_names[2], "back") == 0);
    CHECK(c.label_names[1][0] == '\0');
    sp_cloud_file_clear(&c);
    /* given colours are kept */
    REQUIRE(sp_points_write_ply(path, xyz, N, NULL, rgb, NULL, 0, &err) == 0);
    REQUIRE(read_ok(path, &keep, &c));
    CHECK(memcmp(c.rgb, rgb, sizeof rgb) == 0);
    CHECK_INT(c.label[0], SP_LABEL_NONE);
    sp_cloud_file_clear(&c);
    remove(path);
}

TEST(pointio_points_ply_with_parts_names_them_and_still_reads_as_labelled_points)
{
    enum { N = 20 }; /* spiral() writes NaN into points 5 and 17 */
    float xyz[3 * N];
    uint8_t rgb[3 * N];
    int32_t label[N], part[N];
    spiral(xyz, rgb, N);
    for (int i = 0; i < N; i++) {
        label[i] = i % 2;
        part[i] = i % 3 == 2 ? -1 : i % 3;
    }
    const char *names[2] = {"seat", "leg"}, *parts[2] = {"seat", "leg_lb"};
    char path[256];
    sp_error err = {0};
    scratch(path, sizeof path, "parts.ply");
    REQUIRE(sp_points_write_ply_parts(path, xyz, N, label, part, names, 2, parts, 2, &err) == 0);
    /* readers that know only labels read it as before */
    sp_points_options keep = {.keep_nan = 1};
    sp_cloud_file c;
    REQUIRE(read_ok(path, &keep, &c));
    CHECK_INT(c.n, N);
    REQUIRE(c.label);
    CHECK(memcmp(c.label, label, sizeof label) == 0);
    sp_cloud_file_clear(&c);
    /* the header names the parts; each record ends with label then part */
    FILE *f = fopen(path, "rb");
    REQUIRE(f);
    static char data[4096];
    size_t got = fread(data, 1, sizeof data - 1, f);
    fclose(f);
    data[got] = '\0';
    char *end = strstr(data, "end_header\n");
    REQUIRE(end);
    CHECK(strstr(data, "comment part 0 seat\ncomment part 1 leg_lb\n") != NULL);
    CHECK(strstr(data, "property int label\nproperty int part\n") != NULL);
    const unsigned char *rec = (const unsigned char *)end + strlen("end_header\n");
    size_t size = 12 + 3 + 4 + 4;
    REQUIRE((size_t)(rec - (const unsigned char *)data) + N * size <= got);
    for (int i = 0; i < N; i++) {
        int32_t v;
        memcpy(&v, rec + i * size + 19, 4);
        CHECK_INT(v, part[i]);
    }
    /* without parts it is the plain labelled file */
    REQUIRE(sp_points_write_ply_parts(path, xyz, N, label, NULL, names, 2, parts, 2, &err) == 0);
    f = fopen(path, "rb");
    REQUIRE(f);
    got = fread(data, 1, sizeof data - 1, f);
    fclose(f);
    data[got] = '\0';
    CHECK(strstr(data, "part") == NULL);
    remove(path);
}

/* ---- Broken files ------------------------------------------------------------------- */

static void check_broken(const char *file, const void *data, size_t n, const char *what,
                         const char *where)
{
    char path[256];
    scratch(path, sizeof path, file);
    put_file(path, data, n);
    sp_cloud_file c;
    sp_error err = {0};
    int rc = sp_points_read(path, NULL, &c, &err);
    if (rc == 0) {
        sp_test_failf(__FILE__, __LINE__, "%s: read succeeded", file);
        sp_cloud_file_clear(&c);
    } else if (!strstr(err.msg, path) || !strstr(err.msg, what) ||
               (where && !strstr(err.msg, where))) {
        sp_test_failf(__FILE__, __LINE__, "%s: message \"%s\" lacks \"%s\" or \"%s\"", file,
                      err.msg, what, where ? where : "");
    }
    if (rc != 0 && (c.n || c.xyz || c.label || c.rgb || c.n_file))
        sp_test_failf(__FILE__, __LINE__, "%s: cloud not empty after failure", file);
    remove(path);
}

typedef struct {
    const char *file, *text, *what, *where;
} broken;

static void check_table(const broken *cases, size_t n)
{
    for (size_t i = 0; i < n; i++)
        check_broken(cases[i].file, cases[i].text, strlen(cases[i].text), cases[i].what,
                     cases[i].where);
}

#define PCD_XYZ "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
#define PCD_TAIL(points, data) \
    "WIDTH 3\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS " points "\nDATA " data "\n"
#define PCD_ASCII_HEAD "VERSION 0.7\n" PCD_XYZ PCD_TAIL("3", "ascii")

TEST(pointio_broken_ascii_pcd_files_fail_with_line_and_reason)
{
    const broken cases[] = {
        {"empty.pcd", "", "empty file", NULL},
        {"line.pcd", "VERSION 0.7\nFOO 1\n", "unknown line 'FOO' (not a PCD file?)", ":2:"},
        {"nodata.pcd", "VERSION 0.7\n" PCD_XYZ "WIDTH 3\nHEIGHT 1\nPOINTS 3\n",
         "truncated header: no DATA line", ":8:"},
        {"size.pcd", "FIELDS x y z\nSIZE 4 4\n", "SIZE has 2 entries, FIELDS has 3", ":2:"},
        {"type.pcd", "FIELDS x y z\nSIZE 4 4 4\nTYPE F F X\n",
         "TYPE of field 'z' is 'X', expected F, I or U", ":3:"},
        {"points.pcd", "VERSION 0.7\n" PCD_XYZ PCD_TAIL("5", "ascii"),
         "POINTS 5, but WIDTH x HEIGHT = 3 x 1", ":10:"},
        {"noz.pcd", "FIELDS x y\nSIZE 4 4\nTYPE F F\n" PCD_TAIL("3", "ascii"),
         "no field 'z'", ":8:"},
        {"short.pcd", PCD_ASCII_HEAD "0 0 0\n1 0 0\n",
         "truncated: 3 points need at least 18 bytes of ascii data, 12 follow", NULL},
        {"ends.pcd", PCD_ASCII_HEAD "0.000 0.000 0.000\n1.000 0.000 0.000\n",
         "truncated: file ends after 2 of 3 points", ":12:"},
        {"few.pcd", PCD_ASCII_HEAD "0.0 0.0 0.0\n1.0 0.0\n0.0 1.0 0.0\n",
         "point 1 has too few values (missing field 'z'", ":12:"},
        {"number.pcd", PCD_ASCII_HEAD "0 abc 0\n1 0 0\n0 1 0\n",
         "point 0: field 'y' value 'abc' is not a number", ":11:"},
        {"more.pcd", PCD_ASCII_HEAD "0 0 0 0\n1 0 0\n0 1 0\n",
         "point 0 has more than its 3 values", ":11:"},
        {"extra.pcd", PCD_ASCII_HEAD "0 0 0\n1 0 0\n0 1 0\n0 0 0\n",
         "extra data after 3 points", ":14:"},
        {"inf.pcd", PCD_ASCII_HEAD "0 0 0\n1 0 0\n0 inf 0\n",
         "point 2: coordinate 'inf' is not a finite float", ":13:"},
        {"data.pcd", "VERSION 0.7\n" PCD_XYZ PCD_TAIL("3", "zip"),
         "unknown DATA format 'zip'", ":10:"},
        {"version.pcd", "VERSION 0.9\n", "unsupported PCD version '0.9'", ":1:"},
        {"xtype.pcd", "FIELDS x y z\nSIZE 4 4 4\nTYPE U F F\nCOUNT 1 1 1\n"
                      PCD_TAIL("3", "ascii"), "field 'x' must be one float", ":9:"},
        {"zero.pcd", PCD_XYZ "WIDTH 0\nHEIGHT 1\nPOINTS 0\nDATA ascii\n",
         "no points (POINTS 0)", NULL},
        {"width.pcd", PCD_XYZ "WIDTH 60000000\n", "WIDTH 60000000, limit 50000000", ":5:"},
    };
    check_table(cases, sizeof cases / sizeof cases[0]);
    const char nul[] = PCD_ASCII_HEAD "0 0 0\n1 0\0 0\n0 1 0\n";
    check_broken("nul.pcd", nul, sizeof nul - 1, "NUL byte, not a text file", "byte ");
}

/* A binary PCD of three points with y1 as the y of point 1, cut to keep bytes of data. */
static size_t binary_pcd(bytes *x, const char *fields, float y1, size_t keep)
{
    pcd_head(x, fields, "binary");
    size_t data = x->n;
    for (int i = 0; i < 3; i++) {
        b_f32(x, (float)i);
        b_f32(x, i == 1 ? y1 : 0.5f);
        b_f32(x, 2);
    }
    if (keep < x->n - data)
        x->n = data + keep;
    return data;
}

TEST(pointio_broken_binary_pcd_files_fail_with_byte_offset_and_reason)
{
    bytes x;
    char at[96];
    size_t data = binary_pcd(&x, NULL, 0.5f, 30);
    snprintf(at, sizeof at, "byte %zu: truncated: 30 bytes of binary data, 3 points of 12 "
             "bytes need 36", data + 30);
    check_broken("short.pcd", x.b, x.n, at, NULL);
    data = binary_pcd(&x, NULL, 0.5f, 0);
    snprintf(at, sizeof at, "byte %zu: truncated: 0 bytes", data);
    check_broken("nodata.pcd", x.b, x.n, at, NULL);
    data = binary_pcd(&x, NULL, INFINITY, 99);
    snprintf(at, sizeof at, "byte %zu: point 1: coordinate y = inf", data + 16);
    check_broken("inf.pcd", x.b, x.n, at, NULL);
    binary_pcd(&x, "FIELDS x y z\nSIZE 4 4 3\nTYPE F F F\n", 0.5f, 99);
    check_broken("fsize.pcd", x.b, x.n, "field 'z' has TYPE F and SIZE 3", ":10:");
    binary_pcd(&x, "SIZE 4 4 4\n", 0.5f, 99);
    check_broken("order.pcd", x.b, x.n, "SIZE before FIELDS", ":3:");
    binary_pcd(&x, "FIELDS x y x\nSIZE 4 4 4\n", 0.5f, 99);
    check_broken("twice.pcd", x.b, x.n, "field 'x' given twice", ":3:");
    binary_pcd(&x, "FIELDS x y z\nSIZE 4 4 4\n", 0.5f, 99);
    check_broken("notype.pcd", x.b, x.n, "no TYPE line before DATA", ":9:");
    binary_pcd(&x, "FIELDS x y z label\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n", 0.5f,
               99);
    check_broken("flabel.pcd", x.b, x.n, "field 'label' must be one integer", ":11:");
    binary_pcd(&x, "FIELDS x y z rgb\nSIZE 4 4 4 2\nTYPE F F F U\nCOUNT 1 1 1 1\n", 0.5f,
               99);
    check_broken("rgb.pcd", x.b, x.n, "field 'rgb' must be 4 packed bytes", ":11:");
    binary_pcd(&x, "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 0 1\n", 0.5f, 99);
    check_broken("count.pcd", x.b, x.n, "COUNT of field 'y' is '0' (1 to 1000000 allowed)",
                 ":6:");
    binary_pcd(&x, "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 3\n", 0.5f, 99);
    check_broken("width.pcd", x.b, x.n, "second WIDTH line", ":8:");
    pcd_head(&x, "FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nVIEWPOINT 0 0 0 1 0 0\n",
             "binary");
    check_broken("viewpoint.pcd", x.b, x.n, "VIEWPOINT has 6 values, expected 7", ":7:");
    /* an unsigned label beyond int32 */
    pcd_head(&x, "FIELDS x y z label\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\n", "binary");
    data = x.n;
    for (int i = 0; i < 3; i++) {
        b_f32(&x, 0);
        b_f32(&x, 0);
        b_f32(&x, 0);
        b_u32(&x, i == 2 ? 0xFFFFFFFFu : 1);
    }
    snprintf(at, sizeof at, "byte %zu: point 2: label 4294967295 out of range", data + 44);
    check_broken("label.pcd", x.b, x.n, at, NULL);
}

/* A binary_compressed PCD of three xyz points with the given sizes and stream. */
static size_t compressed_pcd(bytes *x, uint32_t csize, uint32_t usize, const void *stream,
                             size_t n)
{
    pcd_head(x, NULL, "binary_compressed");
    size_t data = x->n;
    b_u32(x, csize);
    b_u32(x, usize);
    b_mem(x, stream, n);
    return data;
}

TEST(pointio_broken_compressed_pcd_files_fail_with_byte_offset_and_reason)
{
    bytes x;
    char at[128];
    uint8_t lit[64];
    float col[9] = {0, 1, 2, 0.5f, 0.5f, 0.5f, 2, 2, 2};
    lit[0] = 31; /* a literal run of 32 bytes, then one of 4: all 36 bytes */
    memcpy(lit + 1, col, 32);
    lit[33] = 3;
    memcpy(lit + 34, (uint8_t *)col + 32, 4);
    size_t data = compressed_pcd(&x, 38, 36, lit, 38);
    char path[256];
    sp_cloud_file c;
    put_file(scratch(path, sizeof path, "good.pcd"), x.b, x.n);
    REQUIRE(read_ok(path, NULL, &c)); /* the unbroken file reads */
    CHECK(c.n == 3 && c.xyz[3] == 1 && c.xyz[4] == 0.5f);
    sp_cloud_file_clear(&c);
    remove(path);

    pcd_head(&x, NULL, "binary_compressed");
    b_u32(&x, 38);
    snprintf(at, sizeof at, "byte %zu: truncated: no compressed and uncompressed sizes",
             x.n);
    check_broken("nosizes.pcd", x.b, x.n, at, NULL);
    data = compressed_pcd(&x, 38, 40, lit, 38);
    snprintf(at, sizeof at, "byte %zu: uncompressed size 40, but 3 points of 12 bytes need 36",
             data + 4);
    check_broken("usize.pcd", x.b, x.n, at, NULL);
    data = compressed_pcd(&x, 100, 36, lit, 38);
    snprintf(at, sizeof at, "byte %zu: truncated: compressed size 100, only 38 bytes follow",
             data);
    check_broken("csize.pcd", x.b, x.n, at, NULL);
    /* LZF corruption; the reported offset is where the stream starts, plus the item's */
    const uint8_t before[] = {0x20, 0x00};
    data = compressed_pcd(&x, 2, 36, before, 2);
    snprintf(at, sizeof at, "byte %zu: corrupt binary_compressed data: LZF byte 0: back "
             "reference 1 bytes before output byte 0", data + 8);
    check_broken("before.pcd", x.b, x.n, at, NULL);
    data = compressed_pcd(&x, 6, 36, lit, 6);
    check_broken("literal.pcd", x.b, x.n, "LZF byte 0: literal run of 32 bytes, the stream "
                 "holds 5 more", NULL);
    data = compressed_pcd(&x, 33, 36, lit, 33);
    check_broken("early.pcd", x.b, x.n, "LZF stream ends after 32 of 36 bytes", NULL);
    uint8_t longer[64];
    memcpy(longer, lit, 38);
    longer[38] = 0x00;
    longer[39] = 'x';
    data = compressed_pcd(&x, 40, 36, longer, 40);
    check_broken("longer.pcd", x.b, x.n, "LZF byte 38: output longer than 36 bytes", NULL);
    const uint8_t cut[] = {0x00, 'A', 0x20};
    compressed_pcd(&x, 3, 36, cut, 3);
    check_broken("cut.pcd", x.b, x.n, "LZF byte 2: stream ends inside a back reference", NULL);
    const uint8_t cut7[] = {0x00, 'A', 0xE0};
    compressed_pcd(&x, 3, 36, cut7, 3);
    check_broken("cut7.pcd", x.b, x.n, "LZF byte 2: stream ends inside a back reference",
                 NULL);
    compressed_pcd(&x, 0, 36, lit, 0);
    check_broken("zero.pcd", x.b, x.n, "LZF stream ends after 0 of 36 bytes", NULL);
    /* data that decompresses but holds an infinite coordinate (point 1's y) */
    uint8_t inf[64];
    memcpy(inf, lit, 38);
    float pinf = INFINITY;
    memcpy(inf + 1 + 16, &pinf, 4);
    compressed_pcd(&x, 38, 36, inf, 38);
    check_broken("inf.pcd", x.b, x.n, "point 1 (decompressed byte 16): coordinate y = inf",
                 NULL);
}

TEST(pointio_broken_xyz_files_fail_with_line_and_reason)
{
    const broken cases[] = {
        {"empty.xyz", "", "empty file", NULL},
        {"two.xyz", "1 2\n", "2 values, expected at least 3 (x y z)", ":1:"},
        {"csv.xyz", "1,2,3\n4,5\n", "2 values, expected at least 3", ":2:"},
        {"number.xyz", "1 abc 3\n", "coordinate 'abc' is not a number", ":1:"},
        {"inf.xyz", "# c\n1 inf 3\n", "coordinate 'inf' is not a finite float", ":2:"},
        {"huge.xyz", "1 2 3\n1 2 -1e39\n", "coordinate '-1e39' is not a finite float", ":2:"},
        {"comments.xyz", "# only\n\n   # comments\n", "no points", NULL},
        {"header.xyz", "x y z\n1 2 3\n", "coordinate 'x' is not a number", ":1:"},
        {"dashes.xyz", "1 2 3\n\n--1 2 3\n", "coordinate '--1' is not a number", ":3:"},
        {"hex.xyz", "1 2 3\n4 5 six\n", "coordinate 'six' is not a number", ":2:"},
        {"one.xyz", "7\n", "1 values, expected at least 3", ":1:"},
    };
    check_table(cases, sizeof cases / sizeof cases[0]);
    check_broken("nul.xyz", "1 2 3\n\0\0\0", 9, "byte 6: NUL byte, not a text file", NULL);
    /* a PLY with no vertices, and an unknown extension */
    const char *none = "ply\nformat ascii 1.0\nelement vertex 0\nproperty float x\n"
                       "property float y\nproperty float z\nend_header\n";
    check_broken("none.ply", none, strlen(none), "no points", NULL);
    check_broken("points.las", "LASF", 4, "unknown point file extension 'las'", NULL);
}
