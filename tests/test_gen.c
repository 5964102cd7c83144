/* test_gen.c - the procedural collection generator (tools/gen), tested through its
 * program: the tests link only libscanparse, so they run BUILD/tools/scanparse-gen (the
 * build folder of this runner, or $SP_GEN_BIN; skipped when it is not built) into a
 * scratch folder and check what it wrote: collection.json against
 * models/templates (families, labels, template names), every mesh read back with
 * core/io/meshio (closed, labelled, on the floor, centred, of a realistic size), determinism,
 * the contact sheet's PNG header, and the argument errors. */
#include <cJSON.h>
#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "fileio.h"
#include "harness.h"
#include "meshio.h"
#include "template.h"
#include "test.h"

static char scratch_dir[64];

static void scratch_remove(void)
{
    if (scratch_dir[0] && strncmp(scratch_dir, "/tmp/sp_gen_", 12) == 0) {
        char cmd[128];
        snprintf(cmd, sizeof cmd, "rm -rf '%s'", scratch_dir);
        if (system(cmd) != 0)
            fprintf(stderr, "test_gen: could not remove %s\n", scratch_dir);
    }
}

static const char *scratch(void)
{
    if (!scratch_dir[0]) {
        strcpy(scratch_dir, "/tmp/sp_gen_XXXXXX");
        if (!mkdtemp(scratch_dir))
            scratch_dir[0] = '\0';
        else
            atexit(scratch_remove);
    }
    return scratch_dir[0] ? scratch_dir : NULL;
}

/* The generator beside this runner (BUILD/tools/scanparse-gen, so the ASan runner uses the
 * ASan generator), or $SP_GEN_BIN. NULL, after a note, when it is not built: the tests are
 * then skipped, as the daemon's are. */
static const char *gen_bin(void)
{
    static char path[PATH_MAX];
    const char *env = getenv("SP_GEN_BIN");
    if (env && *env) {
        snprintf(path, sizeof path, "%s", env);
        return path;
    }
    return harness_binary("tools/scanparse-gen", path, sizeof path) ? NULL : path;
}

/* Runs the generator with args, output and errors into log; returns its exit status, or
 * -1 when it could not run. */
static int run_gen(const char *args, const char *log)
{
    char cmd[2048];
    snprintf(cmd, sizeof cmd, "'%s' %s >'%s' 2>&1", gen_bin(), args, log);
    int st = system(cmd);
    return st == -1 || !WIFEXITED(st) ? -1 : WEXITSTATUS(st);
}

/* Runs the generator into the folder s/sub with the further arguments `more`, its output
 * to s/sub.log; returns run_gen's status. */
static int gen_into(const char *s, const char *sub, const char *more)
{
    char args[512], log[256];
    snprintf(log, sizeof log, "%s/%s.log", s, sub);
    snprintf(args, sizeof args, "--out %s/%s %s", s, sub, more);
    return run_gen(args, log);
}

static char *slurp(const char *path, size_t *n)
{
    sp_error err = {0};
    return sp_read_file(path, (size_t)1 << 26, n, &err);
}

/* One collection for the tests that only read: 3 shapes of every family, seed 5, with a
 * contact sheet of 3 columns at 48 pixels, made once per run (a fixture, tests/harness.h).
 * Returns its folder, or NULL. */
static const char *collection(void)
{
    static char dir[128];
    int state = harness_fixture("gen-collection", dir, sizeof dir);
    if (state != 0)
        return state > 0 ? dir : NULL;
    if (!gen_bin())
        return NULL;
    char args[512], log[160];
    snprintf(log, sizeof log, "%s.log", dir);
    snprintf(args, sizeof args,
             "--out %s --per-family 3 --seed 5 --contact-sheet %s/sheet.png "
             "--sheet-columns 3 --sheet-tile 48",
             dir, dir);
    if (run_gen(args, log) != 0 || harness_fixture_ready(dir) != 0)
        return NULL;
    return dir;
}

static cJSON *read_json(const char *path)
{
    char *text = slurp(path, NULL);
    cJSON *j = text ? cJSON_Parse(text) : NULL;
    free(text);
    return j;
}

static const char *jstr(const cJSON *o, const char *key)
{
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(o, key);
    return cJSON_IsString(v) ? v->valuestring : "";
}

static double jnum(const cJSON *o, const char *key)
{
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(o, key);
    return cJSON_IsNumber(v) ? v->valuedouble : NAN;
}

typedef struct {
    uint64_t key;
    int dir;
} edge;

static int cmp_edge(const void *a, const void *b)
{
    const edge *x = a, *y = b;
    return (x->key > y->key) - (x->key < y->key);
}

/* Every edge in exactly two faces, once in each direction: closed and consistently wound. */
static int closed_and_oriented(const sp_mesh *m)
{
    size_t n = 3 * m->n_faces;
    edge *e = malloc(n * sizeof *e);
    if (!e)
        return 0;
    for (size_t f = 0; f < m->n_faces; f++)
        for (int k = 0; k < 3; k++) {
            uint32_t a = m->f[3 * f + k], b = m->f[3 * f + (k + 1) % 3];
            e[3 * f + k].key = a < b ? (uint64_t)a << 32 | b : (uint64_t)b << 32 | a;
            e[3 * f + k].dir = a < b ? 1 : -1;
        }
    qsort(e, n, sizeof *e, cmp_edge);
    int ok = 1;
    for (size_t i = 0; i < n && ok;) {
        size_t j = i;
        int sum = 0;
        for (; j < n && e[j].key == e[i].key; j++)
            sum += e[j].dir;
        ok = j - i == 2 && sum == 0;
        i = j;
    }
    free(e);
    return ok;
}

/* Signed volume: positive when faces wind counter-clockwise seen from outside. */
static double signed_volume(const sp_mesh *m)
{
    double v = 0;
    for (size_t f = 0; f < m->n_faces; f++) {
        const float *a = m->v + 3 * m->f[3 * f], *b = m->v + 3 * m->f[3 * f + 1],
                    *c = m->v + 3 * m->f[3 * f + 2];
        v += (a[0] * ((double)b[1] * c[2] - (double)b[2] * c[1]) -
              a[1] * ((double)b[0] * c[2] - (double)b[2] * c[0]) +
              a[2] * ((double)b[0] * c[1] - (double)b[1] * c[0])) /
             6.0;
    }
    return v;
}

/* Realistic extents in metres: the height (y) of every family, and an airplane's length. */
static const struct {
    const char *family;
    double lo, hi;
} heights[] = {
    {"chair", 0.40, 1.30}, {"sofa", 0.60, 1.20},    {"bench", 0.35, 1.10},   {"table", 0.30, 1.00},
    {"desk", 0.60, 0.90},  {"dresser", 0.40, 1.80}, {"monitor", 0.20, 0.80}, {"mug", 0.04, 0.20},
    {"lamp", 0.20, 2.30},  {"airplane", 1.0, 25.0},
};

static int family_has_label(const sp_family *f, const char *label)
{
    for (int i = 0; i < f->n_labels; i++)
        if (strcmp(f->labels[i], label) == 0)
            return 1;
    return 0;
}

static int family_has_template(const sp_catalogue *c, const sp_family *f, const char *name)
{
    for (int i = 0; i < f->n_templates; i++)
        if (strcmp(c->templates[f->templates[i]].name, name) == 0)
            return 1;
    return 0;
}

TEST(gen_collection_has_every_family_with_template_types_and_family_labels)
{
    if (!gen_bin())
        return;
    const char *dir = collection();
    REQUIRE(dir != NULL);
    sp_catalogue cat;
    sp_error err = {0};
    REQUIRE(sp_catalogue_load("models/templates", &cat, &err) == 0);
    char path[512];
    snprintf(path, sizeof path, "%s/collection.json", dir);
    cJSON *root = read_json(path);
    REQUIRE(root != NULL);
    const cJSON *shapes = cJSON_GetObjectItemCaseSensitive(root, "shapes");
    REQUIRE(cJSON_IsArray(shapes));
    CHECK_INT(cJSON_GetArraySize(shapes), 3 * cat.n_families);
    int per_family[SP_CATALOGUE_MAX_FAMILIES] = {0};
    const cJSON *s;
    cJSON_ArrayForEach(s, shapes)
    {
        const char *fam_name = jstr(s, "family"), *type = jstr(s, "type");
        const sp_family *fam = sp_catalogue_family(&cat, fam_name);
        if (!fam) {
            sp_test_failf(__FILE__, __LINE__, "%s: family \"%s\" not in families.json",
                          jstr(s, "id"), fam_name);
            continue;
        }
        per_family[fam - cat.families]++;
        if (!family_has_template(&cat, fam, type))
            sp_test_failf(__FILE__, __LINE__, "%s: type \"%s\" is not a %s template", jstr(s, "id"),
                          type, fam_name);
        CHECK(jstr(s, "style")[0] != '\0');
        CHECK(cJSON_IsBool(cJSON_GetObjectItemCaseSensitive(s, "exact")));
        CHECK(cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(s, "closed")));
    }
    for (int i = 0; i < cat.n_families; i++)
        if (per_family[i] != 3)
            sp_test_failf(__FILE__, __LINE__, "%s: %d shapes, expected 3", cat.families[i].name,
                          per_family[i]);
    /* The style table: shares sum to one, every template of a family is some style's. */
    const cJSON *fams = cJSON_GetObjectItemCaseSensitive(root, "families"), *fj;
    CHECK_INT(cJSON_GetArraySize(fams), cat.n_families);
    cJSON_ArrayForEach(fj, fams)
    {
        const sp_family *fam = sp_catalogue_family(&cat, jstr(fj, "name"));
        REQUIRE(fam != NULL);
        const cJSON *labels = cJSON_GetObjectItemCaseSensitive(fj, "labels"), *l;
        CHECK_INT(cJSON_GetArraySize(labels), fam->n_labels);
        cJSON_ArrayForEach(l, labels) CHECK(family_has_label(fam, l->valuestring));
        double share = 0;
        int covered[SP_CATALOGUE_MAX_TEMPLATES] = {0};
        const cJSON *st;
        cJSON_ArrayForEach(st, cJSON_GetObjectItemCaseSensitive(fj, "styles"))
        {
            share += jnum(st, "share");
            for (int i = 0; i < fam->n_templates; i++)
                if (strcmp(cat.templates[fam->templates[i]].name, jstr(st, "type")) == 0 ||
                    strcmp(cat.templates[fam->templates[i]].name, jstr(st, "mirror_type")) == 0)
                    covered[i] = 1;
            CHECK(family_has_template(&cat, fam, jstr(st, "type")));
            if (cJSON_GetObjectItemCaseSensitive(st, "mirror_type"))
                CHECK(family_has_template(&cat, fam, jstr(st, "mirror_type")));
        }
        CHECK_NEAR(share, 1.0, 1e-9);
        for (int i = 0; i < fam->n_templates; i++)
            if (!covered[i])
                sp_test_failf(__FILE__, __LINE__, "%s: no style has template %s", fam->name,
                              cat.templates[fam->templates[i]].name);
    }
    cJSON_Delete(root);
    sp_catalogue_clear(&cat);
}

TEST(gen_meshes_are_closed_labelled_on_the_floor_centred_and_life_sized)
{
    if (!gen_bin())
        return;
    const char *dir = collection();
    REQUIRE(dir != NULL);
    sp_catalogue cat;
    sp_error err = {0};
    REQUIRE(sp_catalogue_load("models/templates", &cat, &err) == 0);
    char path[512];
    snprintf(path, sizeof path, "%s/collection.json", dir);
    cJSON *root = read_json(path);
    REQUIRE(root != NULL);
    const cJSON *s;
    cJSON_ArrayForEach(s, cJSON_GetObjectItemCaseSensitive(root, "shapes"))
    {
        const char *id = jstr(s, "id");
        const sp_family *fam = sp_catalogue_family(&cat, jstr(s, "family"));
        REQUIRE(fam != NULL);
        snprintf(path, sizeof path, "%s/%s", dir, jstr(s, "file"));
        sp_mesh m;
        if (sp_mesh_read(path, &m, &err) != 0) {
            sp_test_failf(__FILE__, __LINE__, "%s: %s", id, err.msg);
            continue;
        }
        CHECK_INT(m.n_faces, (long)jnum(s, "faces"));
        CHECK_INT(m.n_vertices, (long)jnum(s, "vertices"));
        if (!closed_and_oriented(&m))
            sp_test_failf(__FILE__, __LINE__, "%s: not closed or not consistently wound", id);
        if (!(signed_volume(&m) > 0))
            sp_test_failf(__FILE__, __LINE__, "%s: faces wind inwards", id);
        size_t unlabelled = 0, foreign = 0;
        for (size_t f = 0; f < m.n_faces; f++) {
            int32_t l = m.face_label[f];
            if (l < 0)
                unlabelled++;
            else if (!family_has_label(fam, m.label_names[l]))
                foreign++;
        }
        if (unlabelled || foreign)
            sp_test_failf(__FILE__, __LINE__,
                          "%s: %zu faces unlabelled, %zu with a label not "
                          "of %s",
                          id, unlabelled, foreign, fam->name);
        sp_bounds b = sp_mesh_bounds(&m);
        double size = sp_bounds_diagonal(&b);
        CHECK_NEAR(b.lo[1], 0.0, 1e-6 * size);
        CHECK_NEAR(0.5 * (b.lo[0] + b.hi[0]), 0.0, 1e-6 * size);
        CHECK_NEAR(0.5 * (b.lo[2] + b.hi[2]), 0.0, 1e-6 * size);
        double h = b.hi[1] - b.lo[1];
        for (size_t k = 0; k < sizeof heights / sizeof heights[0]; k++)
            if (strcmp(heights[k].family, fam->name) == 0 &&
                !(h >= heights[k].lo && h <= heights[k].hi))
                sp_test_failf(__FILE__, __LINE__, "%s: height %.3f m outside [%.2f, %.2f]", id, h,
                              heights[k].lo, heights[k].hi);
        if (strcmp(fam->name, "airplane") == 0) {
            double len = b.hi[2] - b.lo[2];
            if (!(len >= 5 && len <= 80))
                sp_test_failf(__FILE__, __LINE__, "%s: length %.1f m outside [5, 80]", id, len);
        }
        sp_mesh_clear(&m);
    }
    cJSON_Delete(root);
    sp_catalogue_clear(&cat);
}

static int same_file(const char *a, const char *b)
{
    size_t na = 0, nb = 0;
    char *x = slurp(a, &na), *y = slurp(b, &nb);
    int same = x && y && na == nb && memcmp(x, y, na) == 0;
    free(x);
    free(y);
    return same;
}

TEST(gen_shape_depends_only_on_family_index_and_seed)
{
    if (!gen_bin())
        return;
    const char *dir = collection(), *s = scratch();
    REQUIRE(dir != NULL && s != NULL);
    char a[256], b[256];
    /* Fewer shapes, other families first: the same meshes. */
    REQUIRE(gen_into(s, "b", "--per-family 2 --families lamp,mug,chair --seed 5") == 0);
    static const char *const files[] = {"mug/mug_0000.obj", "mug/mug_0001.obj",
                                        "chair/chair_0001.obj", "lamp/lamp_0000.obj"};
    for (int i = 0; i < 4; i++) {
        snprintf(a, sizeof a, "%s/%s", dir, files[i]);
        snprintf(b, sizeof b, "%s/b/%s", s, files[i]);
        if (!same_file(a, b))
            sp_test_failf(__FILE__, __LINE__, "%s differs between runs", files[i]);
    }
    snprintf(b, sizeof b, "%s/b/collection.json", s);
    cJSON *root = read_json(b);
    REQUIRE(root != NULL);
    const cJSON *shapes = cJSON_GetObjectItemCaseSensitive(root, "shapes");
    CHECK_INT(cJSON_GetArraySize(shapes), 6);
    CHECK(strcmp(jstr(cJSON_GetArrayItem(shapes, 0), "id"), "lamp_0000") == 0);
    CHECK(strcmp(jstr(cJSON_GetArrayItem(shapes, 5), "id"), "chair_0001") == 0);
    cJSON_Delete(root);
    /* Another seed: other shapes. */
    REQUIRE(gen_into(s, "c", "--per-family 1 --families chair,airplane --seed 6") == 0);
    snprintf(a, sizeof a, "%s/chair/chair_0000.obj", dir);
    snprintf(b, sizeof b, "%s/c/chair/chair_0000.obj", s);
    CHECK(!same_file(a, b));
    snprintf(a, sizeof a, "%s/airplane/airplane_0000.obj", dir);
    snprintf(b, sizeof b, "%s/c/airplane/airplane_0000.obj", s);
    CHECK(!same_file(a, b));
}

TEST(gen_writes_ply_with_face_labels)
{
    if (!gen_bin())
        return;
    const char *s = scratch();
    REQUIRE(s != NULL);
    char path[256];
    REQUIRE(gen_into(s, "d", "--per-family 1 --families mug --seed 5 --format ply") == 0);
    snprintf(path, sizeof path, "%s/d/mug/mug_0000.ply", s);
    sp_mesh m;
    sp_error err = {0};
    REQUIRE(sp_mesh_read(path, &m, &err) == 0);
    /* Labels are registered in families.json order, so index 0 is the body. */
    REQUIRE(m.n_labels >= 1);
    CHECK(strcmp(m.label_names[0], "body") == 0);
    size_t body = 0;
    for (size_t f = 0; f < m.n_faces; f++)
        body += m.face_label[f] == 0;
    CHECK(body > 0);
    CHECK(closed_and_oriented(&m));
    sp_mesh_clear(&m);
}

/* A desk's single pedestal is drawn on either end; the shape's type follows the side it came
 * out on (desk_side_cabinet or its mirror image desk_side_cabinet_left), as selection's
 * ground truth must. The side is read off the mesh: where its cabinet faces lie. */
TEST(gen_desk_type_follows_the_side_its_pedestal_came_out_on)
{
    if (!gen_bin())
        return;
    const char *s = scratch();
    REQUIRE(s != NULL);
    char path[512];
    REQUIRE(gen_into(s, "desk", "--per-family 40 --families desk --seed 2018 --format ply") == 0);
    snprintf(path, sizeof path, "%s/desk/collection.json", s);
    cJSON *root = read_json(path);
    REQUIRE(root != NULL);
    int left = 0, right = 0;
    const cJSON *sh;
    cJSON_ArrayForEach(sh, cJSON_GetObjectItemCaseSensitive(root, "shapes"))
    {
        const char *type = jstr(sh, "type"), *style = jstr(sh, "style");
        if (strcmp(style, "side_cabinet") != 0 && strcmp(style, "cabinet_two_legs") != 0)
            continue;
        snprintf(path, sizeof path, "%s/desk/%s", s, jstr(sh, "file"));
        sp_mesh m;
        sp_error err = {0};
        REQUIRE(sp_mesh_read(path, &m, &err) == 0);
        int cabinet = -1;
        for (int l = 0; l < m.n_labels; l++)
            if (strcmp(m.label_names[l], "cabinet") == 0)
                cabinet = l;
        double sum_x = 0;
        size_t faces = 0;
        for (size_t f = 0; f < m.n_faces; f++)
            if (m.face_label[f] == cabinet) {
                sum_x += m.v[3 * m.f[3 * f]];
                faces++;
            }
        REQUIRE(faces > 0);
        int on_left = sum_x / (double)faces < 0;
        left += on_left;
        right += !on_left;
        if (strcmp(type, on_left ? "desk_side_cabinet_left" : "desk_side_cabinet") != 0)
            sp_test_failf(__FILE__, __LINE__, "%s (%s): pedestal on the %s, type %s",
                          jstr(sh, "id"), style, on_left ? "left" : "right", type);
        sp_mesh_clear(&m);
    }
    CHECK(left > 0 && right > 0); /* both sides drawn, so the test saw both */
    cJSON_Delete(root);
}

static uint32_t crc32_of(const unsigned char *p, size_t n)
{
    uint32_t c = 0xffffffffu;
    for (size_t i = 0; i < n; i++) {
        c ^= p[i];
        for (int k = 0; k < 8; k++)
            c = (c >> 1) ^ (0xedb88320u & (0u - (c & 1u)));
    }
    return ~c;
}

static uint32_t be32(const unsigned char *p)
{
    return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
}

TEST(gen_contact_sheet_is_a_png_with_a_row_per_family)
{
    if (!gen_bin())
        return;
    const char *dir = collection();
    REQUIRE(dir != NULL);
    char path[256];
    snprintf(path, sizeof path, "%s/sheet.png", dir);
    size_t n = 0;
    unsigned char *p = (unsigned char *)slurp(path, &n);
    REQUIRE(p != NULL);
    static const unsigned char sig[8] = {137, 80, 78, 71, 13, 10, 26, 10};
    REQUIRE(n > 8 + 25 + 12);
    CHECK(memcmp(p, sig, 8) == 0);
    CHECK_INT(be32(p + 8), 13);
    CHECK(memcmp(p + 12, "IHDR", 4) == 0);
    CHECK_INT(be32(p + 16 + 4), 10 * 48); /* height: ten rows of 48-pixel tiles */
    CHECK(be32(p + 16) >= 3 * 48); /* width: three tiles and a label column */
    CHECK_INT(p[24], 8); /* bit depth */
    CHECK_INT(p[25], 2); /* truecolour */
    CHECK_INT(be32(p + 29), crc32_of(p + 12, 17));
    CHECK(memcmp(p + n - 8, "IEND", 4) == 0);
    free(p);
}

TEST(gen_rejects_bad_arguments_naming_the_option)
{
    if (!gen_bin())
        return;
    const char *s = scratch();
    REQUIRE(s != NULL);
    static const struct {
        const char *args, *says;
    } bad[] = {
        {"--per-family 0", "--per-family"},
        {"--per-family 12x", "--per-family"},
        {"--families chair,spoon", "spoon"},
        {"--families chair,chair", "twice"},
        {"--format stl", "stl"},
        {"--seed -1", "--seed"},
        {"--contact-sheet x.jpg", ".png"},
        {"--sheet-tile 8", "--sheet-tile"},
        {"--bogus", "unknown option"},
        {"--out", "needs a value"},
    };
    char log[160], args[256];
    snprintf(log, sizeof log, "%s/bad.log", s);
    for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
        snprintf(args, sizeof args, "%s", bad[i].args);
        int rc = run_gen(args, log);
        char *text = slurp(log, NULL);
        if (rc != 2 || !text || !strstr(text, bad[i].says))
            sp_test_failf(__FILE__, __LINE__,
                          "\"%s\": exit %d, said \"%s\" (expected 2 and "
                          "\"%s\")",
                          bad[i].args, rc, text ? text : "", bad[i].says);
        free(text);
    }
}
