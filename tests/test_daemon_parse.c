/* parse and scene over the wire on real scans, with the shipped models and the default
 * collection (generated once per run: harness_default_collection), against the library
 * call and through the client binary. Each test starts
 * the real BUILD/daemon/scanparsed (tests/harness.h: the build folder is the one this
 * runner lives in, so the ASan runner starts the ASan daemon) and talks to it with the
 * client library (tests/wire.h). Nothing waits on a guess: readiness, reloads and stopping
 * come over a NOTIFY_SOCKET the test owns, job states from `status`, and every reply is
 * awaited with a timeout that is only a failure bound. The daemon's log is printed when a
 * test fails. */
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <cJSON.h>

#include "client.h"
#include "fileio.h"
#include "fit.h"
#include "harness.h"
#include "label.h"
#include "meshio.h"
#include "pipeline.h"
#include "pointio.h"
#include "proto.h"
#include "synth.h"
#include "template.h"
#include "test.h"
#include "wire.h"

extern char **environ;

/* A daemon of one worker serving models/ with the default collection. 0 when it is ready,
 * 1 when a binary is not built, -1 on failure. */
static int start_parse_daemon(harness_daemon *d, char *collection, size_t cap)
{
    int rc = harness_default_collection(collection, cap);
    if (rc)
        return rc;
    const char *extra[] = {"--workers", "1", "--collection", collection, NULL};
    return harness_daemon_start(d, 0, "path:models", extra);
}

/* parse over the wire against the library call on the same scan and the same models: the
 * shipped model folder (models/) with the default collection (the cluster database names
 * its meshes). */
TEST(daemon_parse_matches_the_library_call_on_a_real_scan)
{
    char collection[PATH_MAX + 16];
    harness_daemon d;
    char dir[] = "/tmp/sp-parse-XXXXXX";
    REQUIRE(mkdtemp(dir));
    int rc = start_parse_daemon(&d, collection, sizeof collection);
    if (rc > 0) {
        harness_rm_tree(dir);
        return;
    }
    REQUIRE(rc == 0);
    sp_client *c = wire_connect(&d);
    REQUIRE(c);
    sp_cloud_file cf;
    sp_error err = {0};
    REQUIRE(sp_points_read("tests/data/pcn-partial/chair.pcd", NULL, &cf, &err) == 0);
    sp_proto_request req;
    sp_proto_request_init(&req, SP_PROTO_T_PARSE, "parse-chair");
    req.xyz = cf.xyz;
    req.n_points = cf.n;
    req.parse.seed = 7;
    sp_proto_reply *r = wire_ask(c, &req);
    sp_models *m = sp_models_load("models", collection, &err);
    REQUIRE(m);
    sp_scan_input in = {.xyz = cf.xyz, .n = cf.n};
    sp_parse_options po;
    sp_parse_options_default(&po);
    po.seed = 7;
    sp_parse_result lib;
    REQUIRE(sp_parse(m, &in, &po, &lib, &err) == 0);
    if (EXPECT_OK(r, SP_PROTO_T_PARSE)) {
        printf("    daemon: %s (%s), retrieved %s; library: %s (%s), retrieved %s\n",
               r->parse.template_name, r->parse.family, r->parse.retrieved_shape,
               lib.template_name, lib.family, lib.shape_id);
        CHECK(strcmp(r->parse.template_name, lib.template_name) == 0);
        CHECK(strcmp(r->parse.retrieved_shape, lib.shape_id) == 0);
        CHECK_NEAR(r->parse.energy.total, lib.terms.total, 1e-6 + 1e-4 * fabs(lib.terms.total));
        CHECK_INT(r->parse.n_faces, lib.mesh.n_faces);
        int same = 0;
        for (size_t i = 0; r->parse.point_labels && i < cf.n; i++)
            same += r->parse.point_labels[i] == lib.point_labels[i];
        CHECK_INT(same, cf.n);
    }
    wire_reply_free(r);
    sp_parse_result_clear(&lib);
    sp_cloud_file_clear(&cf);

    /* PCN's scans are normalised, not metres: `unscaled` reaches the library call. */
    REQUIRE(sp_points_read("tests/data/pcn-partial/airplane.pcd", NULL, &cf, &err) == 0);
    sp_proto_request_init(&req, SP_PROTO_T_PARSE, "parse-airplane");
    req.xyz = cf.xyz;
    req.n_points = cf.n;
    req.parse.seed = 7;
    req.parse.unscaled = 1;
    req.parse.mesh = 0;
    r = wire_ask(c, &req);
    po.unscaled = 1;
    po.want_mesh = 0;
    in = (sp_scan_input){.xyz = cf.xyz, .n = cf.n};
    REQUIRE(sp_parse(m, &in, &po, &lib, &err) == 0);
    if (EXPECT_OK(r, SP_PROTO_T_PARSE)) {
        printf("    unscaled airplane: daemon %s (%s), library %s (%s)\n", r->parse.template_name,
               r->parse.family, lib.template_name, lib.family);
        CHECK(strcmp(r->parse.template_name, lib.template_name) == 0);
        CHECK_NEAR(r->parse.energy.total, lib.terms.total, 1e-6 + 1e-4 * fabs(lib.terms.total));
    }
    wire_reply_free(r);
    sp_parse_result_clear(&lib);
    sp_models_destroy(&m);
    sp_cloud_file_clear(&cf);
    CHECK_INT(harness_daemon_stop(&d), 0);
    sp_client_destroy(&c);
    harness_daemon_cleanup(&d, 0);
    harness_rm_tree(dir);
}

static const char *scene_family(const char *json_path, int index)
{
    static char family[64];
    family[0] = '\0';
    size_t n = 0;
    sp_error err = {0};
    char *text = sp_read_file(json_path, (size_t)16 << 20, &n, &err);
    cJSON *root = text ? cJSON_Parse(text) : NULL;
    cJSON *objs = cJSON_GetObjectItemCaseSensitive(root, "objects");
    cJSON *o = cJSON_GetArrayItem(objs, index);
    cJSON *f = cJSON_GetObjectItemCaseSensitive(o, "family");
    if (cJSON_IsString(f))
        snprintf(family, sizeof family, "%s", f->valuestring);
    cJSON_Delete(root);
    free(text);
    return family;
}

TEST(daemon_scene_parses_real_frames_and_the_client_writes_the_merged_scene)
{
    const char *frames[2] = {"tests/data/pcl-scans/office1.pcd",
                             "tests/data/pcl-scans/table_scene_mug_stereo_textured.pcd"};
    const char *boxes[2] = {"tests/data/scenes/office1.boxes.nofamily.json",
                            "tests/data/scenes/table_scene_mug_stereo_textured.boxes.json"};
    REQUIRE(access(frames[0], R_OK) == 0 && access(frames[1], R_OK) == 0);
    char exe[PATH_MAX], cmd[PATH_MAX * 4], collection[PATH_MAX + 16];
    if (harness_binary("client/scanparse", exe, sizeof exe))
        return;
    harness_daemon d;
    char dir[] = "/tmp/sp-scene-d-XXXXXX";
    REQUIRE(mkdtemp(dir));
    int rc = start_parse_daemon(&d, collection, sizeof collection);
    if (rc > 0) {
        harness_rm_tree(dir);
        return;
    }
    REQUIRE(rc == 0);
    for (int s = 0; s < 2; s++) {
        char out[PATH_MAX + 16], path[PATH_MAX + 64];
        snprintf(out, sizeof out, "%s/scene%d", dir, s);
        snprintf(cmd, sizeof cmd, "%s scene %s --boxes %s --out %s --endpoint %s --timeout 120 "
                 "--complete", exe, frames[s], boxes[s], out, d.endpoint);
        CHECK(system(cmd) == 0);
        snprintf(path, sizeof path, "%s/scene.ply", out);
        sp_cloud_file cf;
        sp_error err = {0};
        CHECK(sp_points_read(path, NULL, &cf, &err) == 0);
        if (!err.code) {
            CHECK(cf.n > 100000); /* the background points and the objects' meshes */
            sp_cloud_file_clear(&cf);
        }
        snprintf(path, sizeof path, "%s/scene.obj", out);
        sp_mesh m;
        CHECK(sp_mesh_read(path, &m, &err) == 0);
        if (!err.code) {
            CHECK(m.n_faces > 100);
            sp_mesh_clear(&m);
        }
        snprintf(path, sizeof path, "%s/completed.ply", out);
        CHECK(access(path, R_OK) == 0);
        snprintf(path, sizeof path, "%s/objects.json", out);
        if (s == 0) {
            const char *want[6] = {"chair", "monitor", "lamp", "desk", "dresser", "dresser"};
            for (int k = 0; k < 6; k++)
                printf("    office1 box %d: %s (true %s)\n", k, scene_family(path, k), want[k]);
            CHECK(strcmp(scene_family(path, 1), "monitor") == 0);
            CHECK(strcmp(scene_family(path, 3), "desk") == 0);
        } else {
            printf("    mug scene box 0: %s\n", scene_family(path, 0));
            CHECK(strcmp(scene_family(path, 0), "mug") == 0);
        }
    }
    CHECK_INT(harness_daemon_stop(&d), 0);
    harness_daemon_cleanup(&d, 0);
    harness_rm_tree(dir);
}
