/* test_meshio.c - mesh files: round trips through OBJ, OFF and PLY (ascii and binary), the
 * conventions of meshio.h (groups, polygons, relative indices, PLY label comments and
 * vertex labels), a real mesh, and broken files of every kind, each of which must fail
 * with a message naming the file, the line or byte, and the problem. */
#include "test.h"

#include <dirent.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "meshio.h"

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
        strcpy(scratch_dir, "/tmp/sp_meshio_XXXXXX");
        if (!mkdtemp(scratch_dir)) {
            strcpy(scratch_dir, ".");
        } else {
            atexit(scratch_remove);
        }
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

/* Bytes for binary fixtures. */
typedef struct {
    unsigned char b[8192];
    size_t n;
} bytes;

static void b_str(bytes *x, const char *s)
{
    size_t n = strlen(s);
    memcpy(x->b + x->n, s, n);
    x->n += n;
}

static void b_raw(bytes *x, uint64_t v, int size, int big)
{
    for (int i = 0; i < size; i++)
        x->b[x->n++] = (unsigned char)(v >> (8 * (big ? size - 1 - i : i)));
}

static void b_f32(bytes *x, float f, int big)
{
    uint32_t u;
    memcpy(&u, &f, 4);
    b_raw(x, u, 4, big);
}

static void b_f64(bytes *x, double d, int big)
{
    uint64_t u;
    memcpy(&u, &d, 8);
    b_raw(x, u, 8, big);
}

/* ---- Meshes to compare ------------------------------------------------------------------ */

/* A unit cube, two triangles per side, labels interleaved, two faces without a label,
 * a label with a space in its name and one label no face uses. */
static void make_cube(sp_mesh *m)
{
    static const float v[8][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0},
                                  {0, 0, 1}, {1, 0, 1}, {1, 1, 1}, {0.1f, 1.0f / 3, 1e-7f}};
    static const uint32_t f[12][3] = {{0, 2, 1}, {0, 3, 2}, {4, 5, 6}, {4, 6, 7},
                                      {0, 1, 5}, {0, 5, 4}, {1, 2, 6}, {1, 6, 5},
                                      {2, 3, 7}, {2, 7, 6}, {3, 0, 4}, {3, 4, 7}};
    sp_mesh_init(m);
    int bottom = sp_mesh_label(m, "bottom", NULL);
    int top = sp_mesh_label(m, "top", NULL);
    int side = sp_mesh_label(m, "front panel", NULL);
    sp_mesh_label(m, "unused", NULL);
    const int lab[12] = {bottom, bottom, top, top, side, SP_LABEL_NONE, side, top, side,
                         side, SP_LABEL_NONE, bottom};
    for (int i = 0; i < 8; i++)
        sp_mesh_add_vertex(m, v[i][0], v[i][1], v[i][2], NULL, NULL);
    for (int i = 0; i < 12; i++)
        sp_mesh_add_face(m, f[i][0], f[i][1], f[i][2], lab[i], NULL);
}

/* A face as text ("label a b c") for comparing meshes whose face order may differ. */
static int face_cmp(const void *a, const void *b)
{
    return strcmp(a, b);
}

static char (*face_keys(const sp_mesh *m))[80]
{
    char (*k)[80] = calloc(m->n_faces ? m->n_faces : 1, sizeof *k);
    for (size_t i = 0; k && i < m->n_faces; i++) {
        int32_t l = m->face_label[i];
        snprintf(k[i], sizeof k[i], "%s %u %u %u", l < 0 ? "-" : m->label_names[l],
                 m->f[3 * i], m->f[3 * i + 1], m->f[3 * i + 2]);
    }
    if (k)
        qsort(k, m->n_faces, sizeof *k, face_cmp);
    return k;
}

/* Same vertices (bit for bit), same faces with the same label names (as a multiset when
 * the order may change), same label table when labels are kept. */
static void check_same(const sp_mesh *a, const sp_mesh *b, int keeps_labels, int same_order)
{
    CHECK_INT(b->n_vertices, a->n_vertices);
    CHECK_INT(b->n_faces, a->n_faces);
    if (b->n_vertices != a->n_vertices || b->n_faces != a->n_faces)
        return;
    CHECK(memcmp(a->v, b->v, a->n_vertices * 3 * sizeof(float)) == 0);
    if (keeps_labels) {
        CHECK_INT(b->n_labels, a->n_labels);
        for (int i = 0; i < a->n_labels && i < b->n_labels; i++)
            CHECK(strcmp(a->label_names[i], b->label_names[i]) == 0);
        if (same_order) {
            CHECK(memcmp(a->f, b->f, a->n_faces * 3 * sizeof(uint32_t)) == 0);
            CHECK(memcmp(a->face_label, b->face_label, a->n_faces * sizeof(int32_t)) == 0);
        }
        char (*ka)[80] = face_keys(a), (*kb)[80] = face_keys(b);
        REQUIRE(ka && kb);
        for (size_t i = 0; i < a->n_faces; i++)
            CHECK(strcmp(ka[i], kb[i]) == 0);
        free(ka);
        free(kb);
    } else {
        CHECK_INT(b->n_labels, 0);
        CHECK(memcmp(a->f, b->f, a->n_faces * 3 * sizeof(uint32_t)) == 0);
        for (size_t i = 0; i < b->n_faces; i++)
            CHECK_INT(b->face_label[i], SP_LABEL_NONE);
    }
}

static void round_trip(const char *name, int ply_binary, int keeps_labels, int same_order)
{
    char path[256];
    sp_mesh a, b;
    sp_error err = {0};
    make_cube(&a);
    scratch(path, sizeof path, name);
    int rc = ply_binary >= 0 ? sp_mesh_write_ply(path, &a, ply_binary, &err)
                             : sp_mesh_write(path, &a, &err);
    CHECK_INT(rc, 0);
    rc = sp_mesh_read(path, &b, &err);
    if (rc)
        printf("    %s\n", err.msg);
    CHECK_INT(rc, 0);
    if (!rc)
        check_same(&a, &b, keeps_labels, same_order);
    sp_mesh_clear(&a);
    sp_mesh_clear(&b);
    remove(path);
}

TEST(meshio_obj_round_trip_keeps_vertices_faces_and_labels)
{
    round_trip("cube.obj", -1, 1, 0);
}

TEST(meshio_off_round_trip_keeps_vertices_and_faces_and_drops_labels)
{
    round_trip("cube.off", -1, 0, 1);
}

TEST(meshio_ply_ascii_round_trip_keeps_everything_in_order)
{
    round_trip("cube_ascii.ply", 0, 1, 1);
}

TEST(meshio_ply_binary_round_trip_keeps_everything_in_order)
{
    round_trip("cube_binary.ply", 1, 1, 1);
}

TEST(meshio_write_refuses_unknown_extension_and_non_finite_vertices)
{
    char path[256];
    sp_mesh m;
    sp_error err = {0};
    make_cube(&m);
    CHECK(sp_mesh_write(scratch(path, sizeof path, "cube.stl"), &m, &err) != 0);
    CHECK(strstr(err.msg, "cube.stl") && strstr(err.msg, "unknown mesh file extension"));
    m.v[4] = NAN;
    CHECK(sp_mesh_write(scratch(path, sizeof path, "nan.obj"), &m, &err) == SP_EINVAL);
    CHECK(strstr(err.msg, "vertex 1 has a non-finite coordinate") != NULL);
    CHECK(access(path, F_OK) != 0);
    sp_mesh_clear(&m);
}

/* ---- Conventions -------------------------------------------------------------------- */

TEST(meshio_obj_reads_polygons_corner_forms_relative_indices_and_groups)
{
    sp_mesh m;
    sp_error err = {0};
    int rc = sp_mesh_read("tests/data/io/groups_polygons.obj", &m, &err);
    if (rc)
        printf("    %s\n", err.msg);
    REQUIRE(rc == 0);
    CHECK_INT(m.n_vertices, 8);
    /* one triangle before any group, a quad (2), a pentagon (3), a quad (2), a triangle */
    CHECK_INT(m.n_faces, 9);
    CHECK_INT(m.n_labels, 2);
    CHECK(strcmp(m.label_names[0], "seat") == 0);
    CHECK(strcmp(m.label_names[1], "back rest") == 0);
    const int32_t want_label[9] = {SP_LABEL_NONE, 0, 0, 1, 1, 1, 0, 0, SP_LABEL_NONE};
    for (int i = 0; i < 9; i++)
        CHECK_INT(m.face_label[i], want_label[i]);
    /* the quad `f 1/1 2/2 3/3 4/4` fans to (0,1,2) (0,2,3); the pentagon given with
     * negative indices -5..-1 after 8 vertices is 3 4 5 6 7 (0-based) */
    const uint32_t want[9][3] = {{0, 1, 4}, {0, 1, 2}, {0, 2, 3}, {3, 4, 5}, {3, 5, 6},
                                 {3, 6, 7}, {4, 5, 6}, {4, 6, 7}, {1, 2, 7}};
    for (int i = 0; i < 9; i++)
        for (int k = 0; k < 3; k++)
            CHECK_INT(m.f[3 * i + k], want[i][k]);
    sp_mesh_clear(&m);
}

TEST(meshio_obj_o_names_win_over_g_names_once_seen)
{
    char path[256];
    const char *src = "v 0 0 0\nv 1 0 0\nv 0 1 0\n"
                      "g early\nf 1 2 3\n"
                      "o Part\ng Part_Part_Material\nf 1 2 3\n"
                      "g other\nf 1 2 3\n";
    scratch(path, sizeof path, "og.obj");
    put_file(path, src, strlen(src));
    sp_mesh m;
    sp_error err = {0};
    REQUIRE(sp_mesh_read(path, &m, &err) == 0);
    CHECK_INT(m.n_labels, 2);
    CHECK(strcmp(m.label_names[0], "early") == 0 && strcmp(m.label_names[1], "Part") == 0);
    CHECK_INT(m.face_label[0], 0);
    CHECK_INT(m.face_label[1], 1);
    CHECK_INT(m.face_label[2], 1);
    sp_mesh_clear(&m);
    remove(path);
}

TEST(meshio_real_armchair_obj_has_counts_and_three_parts)
{
    const char *path = "tests/data/kaolin/armchair.obj";
    if (access(path, R_OK) != 0) {
        printf("    note: %s is missing; test skipped\n", path);
        return;
    }
    sp_mesh m;
    sp_error err = {0};
    int rc = sp_mesh_read(path, &m, &err);
    if (rc)
        printf("    %s\n", err.msg);
    REQUIRE(rc == 0);
    /* grep -c '^v ' gives 9204; grep -c '^f ' gives 9200, all quads: 18400 triangles */
    CHECK_INT(m.n_vertices, 9204);
    CHECK_INT(m.n_faces, 18400);
    CHECK_INT(m.n_labels, 3);
    const char *parts[3] = {"Back_LP", "Seat_LP", "Sides_LP"};
    const size_t quads[3] = {4144, 4144, 912}; /* faces per `o` block, counted with awk */
    for (int p = 0; p < 3; p++) {
        int l = -1;
        for (int i = 0; i < m.n_labels; i++)
            if (strcmp(m.label_names[i], parts[p]) == 0)
                l = i;
        CHECK(l >= 0);
        size_t n = 0;
        for (size_t i = 0; i < m.n_faces; i++)
            n += m.face_label[i] == l;
        CHECK_INT(n, 2 * quads[p]);
    }
    sp_mesh_clear(&m);
}

TEST(meshio_ply_names_labels_from_comments_and_digits)
{
    char path[256];
    const char *src = "ply\nformat ascii 1.0\ncomment label 2 arm rest\n"
                      "comment label: not our convention\n"
                      "element vertex 4\nproperty double x\nproperty double y\n"
                      "property double z\nproperty float confidence\n"
                      "element face 3\nproperty list uchar uint vertex_indices\n"
                      "property ushort label\n"
                      "element edge 1\nproperty int vertex1\nproperty int vertex2\n"
                      "end_header\n"
                      "0 0 0 1\n1 0 0 1\n0 1 0 1\n0 0 1 0.5\n"
                      "3 0 1 2 5\n3 0 1 3 2\n4 0 1 2 3 65535\n"
                      "0 1\n";
    scratch(path, sizeof path, "names.ply");
    put_file(path, src, strlen(src));
    sp_mesh m;
    sp_error err = {0};
    int rc = sp_mesh_read(path, &m, &err);
    if (rc)
        printf("    %s\n", err.msg);
    REQUIRE(rc == 0);
    /* values 2 (named), 5 and 65535 (unnamed) in increasing order */
    CHECK_INT(m.n_labels, 3);
    CHECK(strcmp(m.label_names[0], "arm rest") == 0);
    CHECK(strcmp(m.label_names[1], "5") == 0);
    CHECK(strcmp(m.label_names[2], "65535") == 0);
    CHECK_INT(m.n_faces, 4);
    const int32_t want[4] = {1, 0, 2, 2};
    for (int i = 0; i < 4; i++)
        CHECK_INT(m.face_label[i], want[i]);
    sp_mesh_clear(&m);
    remove(path);
}

/* Found by fuzz-ci: two values with one name made two face label indices for one mesh
 * label, and the second pointed past the mesh's labels. */
TEST(meshio_ply_two_label_values_of_one_name_are_one_label)
{
    char path[256];
    const char *src = "ply\nformat ascii 1.0\ncomment label 1 leg\ncomment label 6 leg\n"
                      "comment label 7 seat\n"
                      "element vertex 4\nproperty float x\nproperty float y\nproperty float z\n"
                      "element face 3\nproperty list uchar uint vertex_indices\n"
                      "property int label\nend_header\n"
                      "0 0 0\n1 0 0\n0 1 0\n0 0 1\n"
                      "3 0 1 2 6\n3 0 1 3 1\n3 0 2 3 7\n";
    scratch(path, sizeof path, "samename.ply");
    put_file(path, src, strlen(src));
    sp_mesh m;
    sp_error err = {0};
    int rc = sp_mesh_read(path, &m, &err);
    if (rc)
        printf("    %s\n", err.msg);
    REQUIRE(rc == 0);
    CHECK_INT(m.n_labels, 2);
    CHECK(strcmp(m.label_names[0], "leg") == 0);
    CHECK(strcmp(m.label_names[1], "seat") == 0);
    const int32_t want[3] = {0, 0, 1};
    for (int i = 0; i < 3; i++)
        CHECK_INT(m.face_label[i], want[i]);
    sp_mesh_clear(&m);
    remove(path);
}

TEST(meshio_ply_face_takes_majority_of_vertex_labels)
{
    char path[256];
    const char *src = "ply\nformat ascii 1.0\nelement vertex 5\nproperty float x\n"
                      "property float y\nproperty float z\nproperty int label\n"
                      "element face 3\nproperty list uchar int vertex_index\nend_header\n"
                      "0 0 0 7\n1 0 0 3\n0 1 0 3\n1 1 0 -1\n2 2 0 9\n"
                      "3 0 1 2\n3 0 3 4\n4 0 1 3 4\n";
    scratch(path, sizeof path, "vlabels.ply");
    put_file(path, src, strlen(src));
    sp_mesh m;
    sp_error err = {0};
    int rc = sp_mesh_read(path, &m, &err);
    if (rc)
        printf("    %s\n", err.msg);
    REQUIRE(rc == 0);
    CHECK_INT(m.n_labels, 2); /* "3", "7": the values faces get */
    CHECK(strcmp(m.label_names[0], "3") == 0 && strcmp(m.label_names[1], "7") == 0);
    REQUIRE(m.n_faces == 4);
    CHECK_INT(m.face_label[0], 0);  /* 7 3 3: majority 3 */
    CHECK_INT(m.face_label[1], 1);  /* 7 none 9: a tie, the first corner's 7 */
    CHECK_INT(m.face_label[2], 1);  /* quad 7 3 none 9: tie, first corner: both triangles */
    CHECK_INT(m.face_label[3], 1);
    sp_mesh_clear(&m);
    remove(path);
}

TEST(meshio_ply_reads_big_endian_doubles_and_short_indices)
{
    char path[256];
    bytes x = {.n = 0};
    b_str(&x, "ply\r\nformat binary_big_endian 1.0\r\nelement vertex 3\r\n"
              "property double x\r\nproperty double y\r\nproperty double z\r\n"
              "property uchar red\r\nelement face 1\r\n"
              "property list ushort short vertex_indices\r\nproperty char label\r\n"
              "end_header\r\n");
    const double v[3][3] = {{0.5, -1.25, 3}, {1e-3, 2, 4}, {7, 8, 9.75}};
    for (int i = 0; i < 3; i++) {
        for (int k = 0; k < 3; k++)
            b_f64(&x, v[i][k], 1);
        b_raw(&x, 200, 1, 1);
    }
    b_raw(&x, 3, 2, 1);
    for (int k = 0; k < 3; k++)
        b_raw(&x, (uint64_t)(2 - k), 2, 1);
    b_raw(&x, 0, 1, 1);
    scratch(path, sizeof path, "big.ply");
    put_file(path, x.b, x.n);
    sp_mesh m;
    sp_error err = {0};
    int rc = sp_mesh_read(path, &m, &err);
    if (rc)
        printf("    %s\n", err.msg);
    REQUIRE(rc == 0);
    REQUIRE(m.n_vertices == 3 && m.n_faces == 1);
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < 3; k++)
            CHECK(m.v[3 * i + k] == (float)v[i][k]);
    CHECK_INT(m.f[0], 2);
    CHECK_INT(m.f[1], 1);
    CHECK_INT(m.f[2], 0);
    CHECK_INT(m.n_labels, 1);
    CHECK(strcmp(m.label_names[0], "0") == 0);
    CHECK_INT(m.face_label[0], 0);
    sp_mesh_clear(&m);
    remove(path);
}

TEST(meshio_off_reads_comments_colours_polygons_and_counts_on_header_line)
{
    char path[256];
    const char *src = "# a square and a triangle\r\nCOFF 5 2 0\n"
                      "0 0 0 255 0 0 255\n1 0 0 255 0 0 255 # colour\n1 1 0 0 0 0 0\n"
                      "\n0 1 0 1 1 1 1\n2 2 2 1 1 1 1\n"
                      "4 0 1 2 3 0.5 0.5 0.5\n3 1 4 2   7\n# end\n";
    scratch(path, sizeof path, "colours.off");
    put_file(path, src, strlen(src));
    sp_mesh m;
    sp_error err = {0};
    int rc = sp_mesh_read(path, &m, &err);
    if (rc)
        printf("    %s\n", err.msg);
    REQUIRE(rc == 0);
    CHECK_INT(m.n_vertices, 5);
    CHECK_INT(m.n_faces, 3);
    CHECK_INT(m.f[3 * 2 + 1], 4);
    CHECK(m.v[3 * 4 + 2] == 2.0f);
    sp_mesh_clear(&m);
    remove(path);
}

/* ---- Broken files ------------------------------------------------------------------- */

typedef struct {
    const char *file;   /* name, whose extension picks the reader */
    const char *text;   /* content (NULL: see bin) */
    const char *what;   /* fragment the message must hold */
    const char *where;  /* the line or byte fragment the message must hold */
} broken;

/* Writes the case, reads it and checks the failure: a non-zero code, a message with the
 * path, the place and the problem, and a mesh left empty. */
static void check_broken(const char *file, const void *data, size_t n, const char *what,
                         const char *where)
{
    char path[256];
    scratch(path, sizeof path, file);
    put_file(path, data, n);
    sp_mesh m;
    sp_error err = {0};
    int rc = sp_mesh_read(path, &m, &err);
    if (rc == 0) {
        sp_test_failf(__FILE__, __LINE__, "%s: read succeeded", file);
        sp_mesh_clear(&m);
    } else if (!strstr(err.msg, path) || !strstr(err.msg, what) ||
               (where && !strstr(err.msg, where))) {
        sp_test_failf(__FILE__, __LINE__, "%s: message \"%s\" lacks \"%s\" or \"%s\"", file,
                      err.msg, what, where ? where : "");
    }
    if (rc != 0 && (m.n_vertices || m.n_faces || m.v || m.f || m.n_labels))
        sp_test_failf(__FILE__, __LINE__, "%s: mesh not empty after failure", file);
    remove(path);
}

static void check_table(const broken *cases, size_t n)
{
    for (size_t i = 0; i < n; i++)
        check_broken(cases[i].file, cases[i].text, strlen(cases[i].text), cases[i].what,
                     cases[i].where);
}

#define TRI "v 0 0 0\nv 1 0 0\nv 0 1 0\n"

TEST(meshio_broken_obj_files_fail_with_line_and_reason)
{
    static char long_name[128], many[4096];
    snprintf(long_name, sizeof long_name, TRI "o %060d\nf 1 2 3\n", 7);
    size_t k = (size_t)snprintf(many, sizeof many, TRI);
    for (int i = 0; i <= SP_MESH_MAX_LABELS; i++)
        k += (size_t)snprintf(many + k, sizeof many - k, "g part%d\nf 1 2 3\n", i);
    const broken cases[] = {
        {"empty.obj", "", "empty file", NULL},
        {"range.obj", TRI "f 1 2 4\n", "face index 4 out of range", ":4:"},
        {"zero.obj", TRI "\nf 0 1 2\n", "face index 0 out of range", ":5:"},
        {"negative.obj", TRI "f -1 -2 -4\n", "face index -4 out of range", ":4:"},
        {"forward.obj", "v 0 0 0\nf 1 2 3\nv 1 0 0\nv 0 1 0\n", "out of range", ":2:"},
        {"two.obj", TRI "f 1 2\n", "face with 2 corners, at least 3", ":4:"},
        {"corner.obj", TRI "f 1 2 x\n", "bad face corner 'x'", ":4:"},
        {"slashes.obj", TRI "f 1/1/1 2/x/2 3\n", "bad face corner '2/x/2'", ":4:"},
        {"coordinate.obj", "v 1 abc 0\n", "coordinate 'abc' is not a number", ":1:"},
        {"short.obj", "v 0 0 0\nv 1 2\n", "vertex has 2 coordinates, expected 3", ":2:"},
        {"inf.obj", TRI "v 1 inf 0\n", "non-finite coordinate 'inf'", ":4:"},
        {"nan.obj", "# c\nv nan 0 0\n", "non-finite coordinate 'nan'", ":2:"},
        {"huge.obj", "v 1e39 0 0\n", "non-finite coordinate '1e39'", ":1:"},
        {"statement.obj", TRI "frobnicate 1 2\n", "unknown statement 'frobnicate'", ":4:"},
        {"nofaces.obj", TRI "vn 0 0 1\n", "no faces (3 vertices", NULL},
        {"longname.obj", long_name, "name of 60 characters, limit 47", ":4:"},
        {"labels.obj", many, "more than 64 labels", ":132:"},
    };
    check_table(cases, sizeof cases / sizeof cases[0]);
    check_broken("nul.obj", "v 0 0 0\nv 1\0 0 0\n", 17, "byte 11: NUL byte, not a text file",
                 NULL);
}

TEST(meshio_broken_off_files_fail_with_line_and_reason)
{
    const broken cases[] = {
        {"empty.off", "", "empty file", NULL},
        {"comments.off", "# nothing\n\n", "no OFF header", NULL},
        {"header.off", "OFX\n3 1 0\n", "bad header 'OFX'", ":1:"},
        {"nocounts.off", "OFF\n# only a comment\n", "truncated: no vertex and face counts",
         ":2:"},
        {"count.off", "OFF\n3 x 0\n", "face count 'x' is not a count", ":2:"},
        {"limit.off", "OFF\n60000000 1 0\n", "vertex count 60000000 over the limit 50000000", ":2:"},
        {"vertices.off", "OFF\n4 1 0\n0 0 0\n1 0 0\n",
         "truncated: file ends after 2 of 4 vertices", ":4:"},
        {"faces.off", "OFF\n3 2 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n",
         "truncated: file ends after 1 of 2 faces", ":6:"},
        {"range.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 3\n",
         "face 0: index 3 out of range (3 vertices)", ":6:"},
        {"corners.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n2 0 1\n",
         "face 0 has 2 corners (3 to 1024 allowed)", ":6:"},
        {"missing.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1\n",
         "face 0 has 2 of its 3 indices", ":6:"},
        {"extra.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3 0 1 2\n3 0 1 2\n",
         "extra data after 3 vertices and 1 faces", ":7:"},
        {"inf.off", "OFF\n3 1 0\n0 0 0\n1 -inf 0\n0 1 0\n3 0 1 2\n",
         "non-finite coordinate '-inf'", ":4:"},
        {"binary.off", "OFF BINARY\n", "binary OFF is not supported", ":1:"},
        {"nofaces.off", "OFF\n3 0 0\n0 0 0\n1 0 0\n0 1 0\n", "no faces", NULL},
        {"float.off", "OFF\n3 1 0\n0 0 0\n1 0 0\n0 1 0\n3.0 0 1 2\n",
         "corner count '3.0' is not an integer", ":6:"},
    };
    check_table(cases, sizeof cases / sizeof cases[0]);
}

#define PLY_HEAD "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n" \
                 "property float y\nproperty float z\nelement face 1\n"            \
                 "property list uchar int vertex_indices\nend_header\n"
#define PLY_VERTS "0 0 0\n1 0 0\n0 1 0\n"

TEST(meshio_broken_ascii_ply_files_fail_with_line_and_reason)
{
    const broken cases[] = {
        {"empty.ply", "", "empty file", NULL},
        {"magic.ply", "plx\nformat ascii 1.0\n", "not a PLY file", ":1:"},
        {"format.ply", "ply\nformat binary_middle_endian 1.0\nend_header\n",
         "unknown format 'binary_middle_endian'", ":2:"},
        {"version.ply", "ply\nformat ascii 2.0\nend_header\n", "PLY version is not 1.0", ":2:"},
        {"type.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float128 x\n",
         "unknown property type 'float128'", ":4:"},
        {"noend.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n",
         "truncated header: no end_header", ":4:"},
        {"orphan.ply", "ply\nformat ascii 1.0\nproperty float x\nend_header\n",
         "property before any element", ":3:"},
        {"headerline.ply", "ply\nformat ascii 1.0\nelements vertex 1\nend_header\n",
         "unknown line 'elements'", ":3:"},
        {"noz.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
                    "property float y\nend_header\n0 0\n", "vertex element has no 'z'", NULL},
        {"noformat.ply", "ply\nelement vertex 0\nend_header\n", "no format line", ":3:"},
        {"short.ply", PLY_HEAD "0 0 0\n1 0 0\n0 1 0\n",
         "truncated: element 'face' of 1 items needs at least 2 bytes", ":9:"},
        {"cut.ply", PLY_HEAD "0 0 0\n1 0 0\n0 1 0\n\n\n\n", "truncated: file ends before face 0",
         ":15:"},
        {"fewer.ply", PLY_HEAD "0 0 0\n1 0\n0 1 0\n3 0 1 2\n",
         "vertex 1 has too few values (missing 'z')", ":11:"},
        {"more.ply", PLY_HEAD "0 0 0\n1 0 0 9\n0 1 0\n3 0 1 2\n",
         "vertex 1 has more values than its 3 properties", ":11:"},
        {"number.ply", PLY_HEAD "0 0 0\n1 0 abc\n0 1 0\n3 0 1 2\n",
         "vertex 1: 'z' value 'abc' is not a number", ":11:"},
        {"range.ply", PLY_HEAD PLY_VERTS "3 0 1 3\n", "face 0: index 3 out of range", ":13:"},
        {"corners.ply", PLY_HEAD PLY_VERTS "2 0 1\n", "list 'vertex_indices' has 2 items",
         ":13:"},
        {"uchar.ply", PLY_HEAD PLY_VERTS "300 0 1 2\n", "value 300 out of range for uchar",
         ":13:"},
        {"extra.ply", PLY_HEAD PLY_VERTS "3 0 1 2\n3 0 1 2\n", "extra data after the last",
         ":14:"},
        {"inf.ply", PLY_HEAD "0 0 0\n1 0 0\n0 inf 0\n3 0 1 2\n",
         "vertex 2 has a non-finite coordinate (y = inf)", ":12:"},
        {"limit.ply", "ply\nformat ascii 1.0\nelement vertex 50000001\nend_header\n",
         "element 'vertex' has 50000001 items, limit 50000000", ":3:"},
        {"claims.ply", "ply\nformat ascii 1.0\nelement vertex 1000\nproperty float x\n"
                       "property float y\nproperty float z\nend_header\n0 0 0\n",
         "truncated: element 'vertex' of 1000 items needs at least 6000 bytes", ":7:"},
        {"label.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
                      "property float label\n", "property 'label' has type float", ":5:"},
        {"nofaces.ply", "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\n"
                        "property float y\nproperty float z\nend_header\n0 0 0\n",
         "no faces (1 vertices)", NULL},
        {"comment.ply", "ply\nformat ascii 1.0\ncomment label 64 legs\nend_header\n",
         "label comment: value 64 out of range 0..63", ":3:"},
    };
    check_table(cases, sizeof cases / sizeof cases[0]);
}

/* A binary triangle PLY: header, then three float vertices and one face, with hooks for
 * breaking it. */
static size_t tri_ply(bytes *x, int big, const char *face_decl, int corners, int64_t index2,
                      float y1)
{
    x->n = 0;
    b_str(x, big ? "ply\nformat binary_big_endian 1.0\n" : "ply\nformat binary_little_endian 1.0\n");
    b_str(x, "element vertex 3\nproperty float x\nproperty float y\nproperty float z\n"
             "element face 1\n");
    b_str(x, face_decl);
    b_str(x, "end_header\n");
    size_t body = x->n;
    const float v[3][3] = {{0, 0, 0}, {1, y1, 0}, {0, 1, 0}};
    for (int i = 0; i < 3; i++)
        for (int k = 0; k < 3; k++)
            b_f32(x, v[i][k], big);
    b_raw(x, (uint64_t)corners, 1, big);
    b_raw(x, 0, 4, big);
    b_raw(x, 1, 4, big);
    b_raw(x, (uint64_t)index2, 4, big);
    return body;
}

#define LIST_INT "property list uchar int vertex_indices\n"

TEST(meshio_broken_binary_ply_files_fail_with_byte_offset_and_reason)
{
    bytes x;
    char at[64];
    size_t body;

    /* the unbroken file reads */
    char path[256];
    sp_mesh m;
    sp_error err = {0};
    tri_ply(&x, 0, LIST_INT, 3, 2, 0);
    put_file(scratch(path, sizeof path, "good.ply"), x.b, x.n);
    CHECK_INT(sp_mesh_read(path, &m, &err), 0);
    CHECK_INT(m.n_faces, 1);
    sp_mesh_clear(&m);
    remove(path);
    /* cut in the vertex data: the size check before reading says where the element starts */
    body = tri_ply(&x, 0, LIST_INT, 3, 2, 0);
    snprintf(at, sizeof at, "byte %zu: truncated: element 'vertex'", body);
    check_broken("cutvertex.ply", x.b, body + 30, at, NULL);
    /* cut inside the face's index list */
    snprintf(at, sizeof at, "byte %zu: truncated: file ends in face 0", body + 36 + 1 + 8);
    check_broken("cutface.ply", x.b, body + 36 + 1 + 9, at, "'vertex_indices'");
    /* index out of range, and a negative one */
    body = tri_ply(&x, 0, LIST_INT, 3, 3, 0);
    snprintf(at, sizeof at, "byte %zu: face 0: index 3 out of range", body + 36 + 1 + 8);
    check_broken("range.ply", x.b, x.n, at, NULL);
    body = tri_ply(&x, 1, LIST_INT, 3, -1, 0);
    snprintf(at, sizeof at, "byte %zu: face 0: index -1 out of range", body + 36 + 1 + 8);
    check_broken("negative_be.ply", x.b, x.n, at, NULL);
    /* a face with two corners */
    body = tri_ply(&x, 0, LIST_INT, 2, 2, 0);
    snprintf(at, sizeof at, "byte %zu: face 0: list 'vertex_indices' has 2 items", body + 36);
    check_broken("corners.ply", x.b, x.n, at, NULL);
    /* a NaN and an infinite coordinate */
    body = tri_ply(&x, 0, LIST_INT, 3, 2, NAN);
    snprintf(at, sizeof at, "byte %zu: vertex 1 has a non-finite coordinate", body + 12);
    check_broken("nan.ply", x.b, x.n, at, NULL);
    body = tri_ply(&x, 1, LIST_INT, 3, 2, INFINITY);
    snprintf(at, sizeof at, "byte %zu: vertex 1 has a non-finite coordinate", body + 12);
    check_broken("inf_be.ply", x.b, x.n, at, NULL);
    /* bytes after the last element: the counts do not match the data */
    body = tri_ply(&x, 0, LIST_INT, 3, 2, 0);
    b_raw(&x, 0, 4, 0);
    snprintf(at, sizeof at, "byte %zu: extra data after the last element (4 bytes",
             body + 36 + 13);
    check_broken("extra.ply", x.b, x.n, at, NULL);
    /* index and count types that are not integers */
    tri_ply(&x, 0, "property list uchar float vertex_indices\n", 3, 2, 0);
    check_broken("floatindex.ply", x.b, x.n, "has float indices, expected an integer", ":8:");
    tri_ply(&x, 0, "property list float int vertex_indices\n", 3, 2, 0);
    check_broken("floatcount.ply", x.b, x.n, "list count type 'float' is not an integer",
                 ":8:");
    /* a face element without its index list */
    tri_ply(&x, 0, "property int vertex_indices\n", 3, 2, 0);
    check_broken("scalar.ply", x.b, x.n, "face property 'vertex_indices' is not a list", ":8:");
    /* a header that claims far more faces than the file holds */
    x.n = 0;
    b_str(&x, "ply\nformat binary_little_endian 1.0\nelement vertex 1\nproperty float x\n"
              "property float y\nproperty float z\nelement face 99000000\n" LIST_INT
              "end_header\n");
    body = x.n;
    for (int k = 0; k < 3; k++)
        b_f32(&x, 0, 0);
    snprintf(at, sizeof at, "byte %zu: truncated: element 'face' of 99000000", body + 12);
    check_broken("claims.ply", x.b, x.n, at, NULL);
    /* a body that is not there at all */
    body = tri_ply(&x, 0, LIST_INT, 3, 2, 0);
    snprintf(at, sizeof at, "byte %zu: truncated", body);
    check_broken("nobody.ply", x.b, body, at, NULL);
}

TEST(meshio_read_refuses_unknown_extension_and_missing_file)
{
    sp_mesh m;
    sp_error err = {0};
    CHECK_INT(sp_mesh_read("tests/data/io/README.md", &m, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "README.md") && strstr(err.msg, "unknown mesh file extension 'md'"));
    CHECK_INT(sp_mesh_read("tests/data/io/no_such_file.obj", &m, &err), SP_EIO);
    CHECK(strstr(err.msg, "no_such_file.obj") != NULL);
    CHECK(m.n_vertices == 0 && m.v == NULL);
}
