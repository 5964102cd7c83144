/* test_gltf.c - the glTF binary writer (core/io/gltf.h) read back by an independent reader
 * here: the GLB header and chunks, the JSON (cJSON), and per part the node name, the
 * vertex and triangle counts, the positions (mapped back by the stored transform) and the
 * accessor bounds. Where Khronos' glTF validator is installed (`make gltf-validator` puts
 * it in build/npm; needs node), the file must also pass it with no error or warning. */
#include "test.h"

#include <cJSON.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "geometry.h"
#include "gltf.h"
#include "mesh.h"

typedef struct {
    uint8_t *bytes;  /* the whole file; owned */
    size_t n;
    cJSON *json;     /* owned */
    const uint8_t *bin;
    size_t bin_n;
} glb;

static uint32_t le32(const uint8_t *p)
{
    return (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 | (uint32_t)p[3] << 24;
}

static void glb_free(glb *g)
{
    free(g->bytes);
    cJSON_Delete(g->json);
    memset(g, 0, sizeof *g);
}

/* Reads path and checks the container: 0, or a message through sp_test_failf. */
static int glb_read(const char *path, glb *g)
{
    memset(g, 0, sizeof *g);
    FILE *f = fopen(path, "rb");
    if (!f)
        return -1;
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    g->bytes = malloc((size_t)n);
    g->n = (size_t)n;
    int ok = g->bytes && fread(g->bytes, 1, g->n, f) == g->n;
    fclose(f);
    if (!ok || g->n < 28)
        return -1;
    const uint8_t *b = g->bytes;
    CHECK_INT(le32(b), 0x46546C67);
    CHECK_INT(le32(b + 4), 2);
    CHECK_INT(le32(b + 8), g->n);
    uint32_t json_n = le32(b + 12);
    CHECK_INT(le32(b + 16), 0x4E4F534A);
    CHECK_INT(json_n % 4, 0);
    if (20 + (size_t)json_n + 8 > g->n)
        return -1;
    g->json = cJSON_ParseWithLength((const char *)b + 20, json_n);
    const uint8_t *c = b + 20 + json_n;
    g->bin_n = le32(c);
    CHECK_INT(le32(c + 4), 0x004E4942);
    CHECK_INT(g->bin_n % 4, 0);
    CHECK_INT(20 + json_n + 8 + g->bin_n, g->n);
    g->bin = c + 8;
    return g->json ? 0 : -1;
}

static const cJSON *item(const cJSON *o, const char *key)
{
    return cJSON_GetObjectItemCaseSensitive(o, key);
}

static int num(const cJSON *o, const char *key)
{
    const cJSON *v = item(o, key);
    return cJSON_IsNumber(v) ? v->valueint : -1;
}

/* The bytes of accessor a (checked against its buffer view and the BIN chunk). */
static const uint8_t *accessor_data(const glb *g, int a, int *count, const char **type)
{
    const cJSON *acc = cJSON_GetArrayItem(item(g->json, "accessors"), a);
    const cJSON *view = cJSON_GetArrayItem(item(g->json, "bufferViews"), num(acc, "bufferView"));
    if (!acc || !view)
        return NULL;
    *count = num(acc, "count");
    const cJSON *t = item(acc, "type");
    *type = cJSON_IsString(t) ? t->valuestring : "";
    size_t off = (size_t)num(view, "byteOffset"), len = (size_t)num(view, "byteLength");
    size_t elem = !strcmp(*type, "VEC3") ? 12 : 4;
    CHECK_INT(len, (size_t)*count * elem);
    if (off + len > g->bin_n)
        return NULL;
    return g->bin + off;
}

static float f32(const uint8_t *p)
{
    uint32_t u = le32(p);
    float f;
    memcpy(&f, &u, 4);
    return f;
}

/* A two-part mesh plus unlabelled faces; vertex 2 is shared by the seat and the leg. */
static void build(sp_mesh *m)
{
    sp_error err = {0};
    sp_mesh_init(m);
    int seat = sp_mesh_label(m, "seat", &err), leg = sp_mesh_label(m, "leg", &err);
    sp_mesh_label(m, "arm", &err); /* a label without faces: no node */
    static const float v[][3] = {{0, 0, 0}, {1, 0, 0}, {1, 0, 1}, {0, 0, 1},
                                 {1, -1, 1}, {1.5f, -1, 1}, {2, 2, 2}, {3, 2, 2}, {2, 3, 2}};
    for (size_t i = 0; i < sizeof v / sizeof v[0]; i++) {
        uint32_t idx;
        sp_mesh_add_vertex(m, v[i][0], v[i][1], v[i][2], &idx, &err);
    }
    sp_mesh_add_face(m, 0, 2, 1, seat, &err);
    sp_mesh_add_face(m, 0, 3, 2, seat, &err);
    sp_mesh_add_face(m, 2, 4, 5, leg, &err);
    sp_mesh_add_face(m, 6, 7, 8, SP_LABEL_NONE, &err);
    CHECK_INT(err.code, 0);
}

static int validator_present(char *script, size_t cap)
{
    snprintf(script, cap, "build/npm/node_modules/gltf-validator/index.js");
    struct stat st;
    return stat(script, &st) == 0 && system("node --version >/dev/null 2>&1") == 0;
}

TEST(gltf_glb_reads_back_with_one_node_primitive_and_material_per_part)
{
    char dir[] = "/tmp/sp-gltf-XXXXXX", path[64];
    REQUIRE(mkdtemp(dir));
    snprintf(path, sizeof path, "%s/mesh.glb", dir);
    sp_mesh m;
    build(&m);
    /* to_caller: a quarter turn about +Y and a shift; the file holds the canonical frame */
    const float to_caller[16] = {0, 0, 1, 10, 0, 1, 0, 20, -1, 0, 0, 30, 0, 0, 0, 1};
    sp_error err = {0};
    REQUIRE(sp_gltf_write(path, &m, to_caller, &err) == 0);
    glb g;
    REQUIRE(glb_read(path, &g) == 0);
    const cJSON *asset = item(g.json, "asset");
    CHECK(cJSON_IsString(item(asset, "version")) &&
          !strcmp(item(asset, "version")->valuestring, "2.0"));
    const cJSON *nodes = item(g.json, "nodes");
    REQUIRE(cJSON_GetArraySize(nodes) == 4); /* root, seat, leg, unlabelled */
    const cJSON *root = cJSON_GetArrayItem(nodes, 0);
    CHECK(!strcmp(item(root, "name")->valuestring, "scanparse"));
    const cJSON *extra = item(item(root, "extras"), "canonical_to_caller");
    CHECK_INT(cJSON_GetArraySize(extra), 16);
    const cJSON *children = item(root, "children");
    REQUIRE(cJSON_GetArraySize(children) == 3);
    CHECK_INT(cJSON_GetArraySize(item(g.json, "meshes")), 3);
    CHECK_INT(cJSON_GetArraySize(item(g.json, "materials")), 3);
    static const char *names[3] = {"seat", "leg", "unlabelled"};
    static const int verts[3] = {4, 3, 3}, tris[3] = {2, 1, 1};
    /* the first vertex of each part, in first-use order: 0 (seat), 2 (leg), 6 (none) */
    static const int first[3] = {0, 2, 6};
    for (int p = 0; p < 3; p++) {
        const cJSON *node = cJSON_GetArrayItem(nodes, cJSON_GetArrayItem(children, p)->valueint);
        CHECK(!strcmp(item(node, "name")->valuestring, names[p]));
        const cJSON *mesh = cJSON_GetArrayItem(item(g.json, "meshes"), num(node, "mesh"));
        const cJSON *prims = item(mesh, "primitives");
        REQUIRE(cJSON_GetArraySize(prims) == 1);
        const cJSON *prim = cJSON_GetArrayItem(prims, 0);
        const cJSON *mat = cJSON_GetArrayItem(item(g.json, "materials"), num(prim, "material"));
        CHECK(!strcmp(item(mat, "name")->valuestring, names[p]));
        CHECK_INT(num(prim, "mode"), 4);
        int nv, ni, nn;
        const char *tv, *ti, *tn;
        const uint8_t *pos = accessor_data(&g, num(item(prim, "attributes"), "POSITION"), &nv, &tv);
        const uint8_t *nrm = accessor_data(&g, num(item(prim, "attributes"), "NORMAL"), &nn, &tn);
        const uint8_t *idx = accessor_data(&g, num(prim, "indices"), &ni, &ti);
        REQUIRE(pos && nrm && idx);
        CHECK_INT(nv, verts[p]);
        CHECK_INT(nn, verts[p]);
        CHECK_INT(ni, 3 * tris[p]);
        CHECK(!strcmp(tv, "VEC3") && !strcmp(ti, "SCALAR"));
        for (int i = 0; i < ni; i++)
            CHECK(le32(idx + 4 * i) < (uint32_t)nv);
        /* back to the caller's frame through the stored transform: the original vertex */
        float q[3] = {f32(pos), f32(pos + 4), f32(pos + 8)}, back[3];
        sp_affine_apply(to_caller, q, back);
        for (int r = 0; r < 3; r++)
            CHECK_NEAR(back[r], m.v[3 * first[p] + r], 1e-5);
        /* normals are unit length */
        float nx = f32(nrm), ny = f32(nrm + 4), nz = f32(nrm + 8);
        CHECK_NEAR(nx * nx + ny * ny + nz * nz, 1.0, 1e-5);
        const cJSON *acc = cJSON_GetArrayItem(item(g.json, "accessors"),
                                              num(item(prim, "attributes"), "POSITION"));
        for (int i = 0; i < nv; i++)
            for (int r = 0; r < 3; r++) {
                float c = f32(pos + 12 * i + 4 * r);
                CHECK(c >= cJSON_GetArrayItem(item(acc, "min"), r)->valuedouble - 1e-6);
                CHECK(c <= cJSON_GetArrayItem(item(acc, "max"), r)->valuedouble + 1e-6);
            }
    }
    glb_free(&g);
    char script[256], cmd[512];
    if (validator_present(script, sizeof script)) {
        snprintf(cmd, sizeof cmd, "node tests/gltf_validate.js %s >%s/report.txt 2>&1", path, dir);
        int rc = system(cmd);
        if (rc) {
            snprintf(cmd, sizeof cmd, "cat %s/report.txt", dir);
            CHECK(system(cmd) == 0);
        }
        CHECK_INT(rc, 0);
        printf("    gltf-validator: no errors, no warnings\n");
    } else {
        printf("    gltf-validator not installed (make gltf-validator): container checks only\n");
    }
    char report[128];
    snprintf(report, sizeof report, "%s/report.txt", dir);
    remove(report);
    remove(path);
    rmdir(dir);
    sp_mesh_clear(&m);
}

TEST(gltf_refuses_a_mesh_without_faces_and_a_singular_transform)
{
    sp_mesh m;
    sp_mesh_init(&m);
    sp_error err = {0};
    CHECK(sp_gltf_write("/tmp/never-written.glb", &m, NULL, &err) == SP_EINVAL);
    CHECK(strstr(err.msg, "without faces") != NULL);
    build(&m);
    const float flat[16] = {1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    err.code = 0;
    CHECK(sp_gltf_write("/tmp/never-written.glb", &m, flat, &err) == SP_EINVAL);
    CHECK(strstr(err.msg, "singular") != NULL);
    CHECK(access("/tmp/never-written.glb", F_OK) != 0);
    sp_mesh_clear(&m);
}
