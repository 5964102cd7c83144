/* The whole recovery call on a small model set made in the test: box meshes of template
 * instances as the collection, fitted and clustered like `make models` does, no classifier
 * (every template of the family is fitted). */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "collection.h"
#include "harness.h"
#include "label.h"
#include "meshio.h"
#include "pipeline.h"
#include "rng.h"
#include "sample.h"
#include "synth.h"
#include "test.h"

/* A closed box mesh per template box, faces labelled with the box's part. */
static int boxes_mesh(const sp_template *t, const sp_box *b, sp_mesh *m, sp_error *err)
{
    static const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                                    {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
    sp_mesh_init(m);
    for (int i = 0; i < t->n_nodes; i++) {
        int label = sp_mesh_label(m, t->nodes[i].label, err);
        if (label < 0)
            return err->code;
        uint32_t base = (uint32_t)m->n_vertices;
        for (int c = 0; c < 8; c++) {
            float p[3];
            for (int k = 0; k < 3; k++)
                p[k] = b[i].c[k] + ((c >> k) & 1 ? 0.5f : -0.5f) * b[i].s[k];
            if (sp_mesh_add_vertex(m, p[0], p[1], p[2], NULL, err))
                return err->code;
        }
        for (int q = 0; q < 6; q++)
            if (sp_mesh_add_face(m, base + quads[q][0], base + quads[q][1], base + quads[q][2], label, err) ||
                sp_mesh_add_face(m, base + quads[q][0], base + quads[q][2], base + quads[q][3], label, err))
                return err->code;
    }
    return 0;
}

/* A random instance in metres: the normalised instance scaled by 1.2 and set on y = 0. */
static void instance(const sp_template *t, sp_rng *r, sp_box *b)
{
    double raw[SP_TEMPLATE_MAX_PARAMS], p[SP_TEMPLATE_MAX_PARAMS];
    do {
        for (int k = 0; k < t->n_params; k++)
            raw[k] = t->params[k].lo + (t->params[k].hi - t->params[k].lo) * sp_rng_uniform(r);
    } while (sp_template_normalise_params(t, raw, p) != 1);
    sp_template_instantiate(t, p, b);
    sp_bounds bb = sp_bounds_of_boxes(b, (size_t)t->n_nodes);
    for (int i = 0; i < t->n_nodes; i++)
        for (int k = 0; k < 3; k++) {
            b[i].c[k] = 1.2f * (b[i].c[k] - (k == 1 ? bb.lo[1] : 0.0f));
            b[i].s[k] *= 1.2f;
        }
}

static char model_dir[PATH_MAX], collection_dir[PATH_MAX + 16];

/* Builds dir/templates -> models/templates, dir/clusters.db and the meshes: once per run
 * (a fixture of the run, tests/harness.h), for every test of this file. */
static int build_models(void)
{
    int state = harness_fixture("pipeline-models", model_dir, sizeof model_dir);
    snprintf(collection_dir, sizeof collection_dir, "%s/collection", model_dir);
    if (state != 0)
        return state > 0 ? 0 : -1;
    sp_error err = {0};
    char path[PATH_MAX + 700], cwd[256];
    mkdir(collection_dir, 0755);
    if (!getcwd(cwd, sizeof cwd))
        return -1;
    snprintf(path, sizeof path, "%s/templates", model_dir);
    char target[400];
    snprintf(target, sizeof target, "%s/models/templates", cwd);
    if (symlink(target, path) != 0)
        return -1;
    sp_catalogue c;
    if (sp_catalogue_load("models/templates", &c, &err))
        return -1;
    sp_cdb db;
    sp_collection_init_db(&db, &c, 3, &err);
    const char *families[] = {"mug", "table"};
    int per_template = sp_test_quick() ? 2 : 4, n = 0;
    db.shapes = calloc(64, sizeof *db.shapes);
    sp_rng r;
    sp_rng_seed(&r, 99);
    for (int f = 0; f < 2; f++) {
        const sp_family *fam = sp_catalogue_family(&c, families[f]);
        for (int k = 0; k < fam->n_templates; k++)
            for (int j = 0; j < per_template; j++) {
                const sp_template *t = &c.templates[fam->templates[k]];
                sp_box b[SP_TEMPLATE_MAX_NODES];
                instance(t, &r, b);
                sp_mesh m;
                if (boxes_mesh(t, b, &m, &err))
                    return -1;
                sp_cdb_shape *s = &db.shapes[n];
                snprintf(s->id, sizeof s->id, "%s_%d", t->name, j);
                snprintf(s->source, sizeof s->source, "%s_%d.ply", t->name, j);
                snprintf(s->family, sizeof s->family, "%s", families[f]);
                snprintf(s->type, sizeof s->type, "%s", t->name);
                snprintf(path, sizeof path, "%s/%s", collection_dir, s->source);
                sp_samples smp;
                if (sp_mesh_write(path, &m, &err) || sp_sample_surface(&m, 2000, (uint64_t)n, &smp, &err))
                    return -1;
                sp_fit_options o;
                sp_fit_options_default(&o);
                int rc = sp_collection_fit_shape(&c, fam, smp.xyz, smp.n, NULL, &o, &db, s, &err);
                sp_samples_clear(&smp);
                sp_mesh_clear(&m);
                if (rc)
                    return -1;
                db.n_shapes = ++n;
            }
    }
    snprintf(path, sizeof path, "%s/clusters.db", model_dir);
    int rc = sp_collection_cluster(&db, &c, 2, 0, 3, &err) || sp_cdb_write(&db, path, &err);
    sp_cdb_clear(&db);
    sp_catalogue_clear(&c);
    return rc ? rc : harness_fixture_ready(model_dir);
}

/* A scan of a fresh mug-with-handle instance: points on its exposed box faces. */
static size_t mug_scan(float *xyz, size_t k, sp_box *truth, const sp_template **tp,
                       const sp_catalogue *c)
{
    const sp_template *t = sp_catalogue_template(c, "mug_handle");
    sp_rng r;
    sp_rng_seed(&r, 1234);
    instance(t, &r, truth);
    *tp = t;
    return sp_synth_box_scan(truth, t->n_nodes, k, 77, 0.004, 0.2, xyz);
}

TEST(parse_recovers_template_labels_and_a_deformed_mesh)
{
    REQUIRE(build_models() == 0);
    sp_error err = {0};
    sp_models *m = sp_models_load(model_dir, collection_dir, &err);
    if (!m)
        printf("    %s\n", err.msg);
    REQUIRE(m);
    CHECK(!sp_models_has_classifier(m));
    CHECK(strncmp(sp_models_version(m), "fnv1a64:", 8) == 0); /* content hash, no net */
    float *xyz = malloc(3 * 3000 * sizeof *xyz);
    REQUIRE(xyz);
    sp_box truth[SP_TEMPLATE_MAX_NODES];
    const sp_template *t;
    size_t n = mug_scan(xyz, 3000, truth, &t, sp_models_catalogue(m));
    sp_scan_input scan = {.xyz = xyz, .n = n};
    sp_parse_result r;
    REQUIRE(sp_parse(m, &scan, NULL, &r, &err) == 0);
    printf("    %s (%s), retrieved %s, %zu mesh faces, %.1f ms\n", r.template_name, r.family,
           r.shape_id, r.mesh.n_faces, 1e3 * r.seconds.total);
    CHECK(strcmp(r.template_name, "mug_handle") == 0);
    CHECK(strcmp(r.family, "mug") == 0);
    CHECK(r.shape >= 0 && r.mesh.n_faces > 0);
    CHECK(sp_boxes_iou(r.boxes, (size_t)r.n_boxes, truth, (size_t)t->n_nodes) > 0.7);
    /* the deformed mesh sits where the fitted boxes are */
    sp_bounds mb = sp_mesh_bounds(&r.mesh), fb = sp_bounds_of_boxes(r.boxes, (size_t)r.n_boxes);
    for (int k = 0; k < 3; k++)
        CHECK(fabsf(mb.lo[k] - fb.lo[k]) < 0.05f && fabsf(mb.hi[k] - fb.hi[k]) < 0.05f);
    /* labels: the handle's points are labelled handle, the body's body */
    int right = 0, ids[SP_TEMPLATE_MAX_NODES], *truth_labels = malloc(n * sizeof(int));
    REQUIRE(truth_labels);
    for (int i = 0; i < t->n_nodes; i++)
        ids[i] = i;
    sp_label_by_boxes(truth, ids, t->n_nodes, xyz, n, truth_labels);
    for (size_t i = 0; i < n; i++) {
        const char *want = t->nodes[truth_labels[i]].label;
        right += r.point_labels[i] >= 0 && !strcmp(r.label_names[r.point_labels[i]], want);
    }
    printf("    %d of %zu points labelled right\n", right, n);
    free(truth_labels);
    CHECK(right > (int)(0.9 * n));
    /* part instances: every point's box is a node of the template, its label the point's */
    int consistent = 0;
    for (size_t i = 0; i < n; i++) {
        int b = r.point_parts[i];
        consistent += b >= 0 && b < r.n_boxes && r.point_labels[i] >= 0 &&
                      !strcmp(r.box_labels[b], r.label_names[r.point_labels[i]]);
    }
    CHECK_INT(consistent, (int)n);
    const sp_template *won = sp_catalogue_template(sp_models_catalogue(m), r.template_name);
    REQUIRE(won);
    for (int b = 0; b < r.n_boxes; b++)
        CHECK(strcmp(r.box_names[b], won->nodes[b].name) == 0);
    sp_parse_result_clear(&r);
    sp_models_destroy(&m);
    free(xyz);
}

TEST(parse_returns_results_in_the_callers_frame)
{
    REQUIRE(build_models() == 0);
    sp_error err = {0};
    sp_models *m = sp_models_load(model_dir, collection_dir, &err);
    REQUIRE(m);
    float *xyz = malloc(3 * 3000 * sizeof *xyz), *moved = malloc(3 * 3000 * sizeof *moved);
    REQUIRE(xyz && moved);
    sp_box truth[SP_TEMPLATE_MAX_NODES];
    const sp_template *t;
    size_t n = mug_scan(xyz, 3000, truth, &t, sp_models_catalogue(m));
    /* the scan as a sensor sees it: turned 30 degrees about +Y and moved */
    float yaw = 0.5236f, c = cosf(yaw), s = sinf(yaw), off[3] = {2.0f, -0.5f, 1.5f};
    for (size_t i = 0; i < n; i++) {
        const float *p = xyz + 3 * i;
        moved[3 * i] = c * p[0] + s * p[2] + off[0];
        moved[3 * i + 1] = p[1] + off[1];
        moved[3 * i + 2] = -s * p[0] + c * p[2] + off[2];
    }
    sp_bounds b = sp_bounds_of_boxes(truth, (size_t)t->n_nodes);
    float centre[3] = {0.5f * (b.lo[0] + b.hi[0]), 0.5f * (b.lo[1] + b.hi[1]), 0.5f * (b.lo[2] + b.hi[2])};
    float size[3] = {b.hi[0] - b.lo[0], b.hi[1] - b.lo[1], b.hi[2] - b.lo[2]};
    float box_centre[3] = {c * centre[0] + s * centre[2] + off[0], centre[1] + off[1],
                           -s * centre[0] + c * centre[2] + off[2]};
    sp_scan_input plain = {.xyz = xyz, .n = n}, posed = {.xyz = moved, .n = n, .has_pose = 1};
    sp_pose_from_box(box_centre, size, yaw, posed.pose);
    sp_parse_result a, r;
    REQUIRE(sp_parse(m, &plain, NULL, &a, &err) == 0);
    REQUIRE(sp_parse(m, &posed, NULL, &r, &err) == 0);
    CHECK(strcmp(a.template_name, r.template_name) == 0);
    /* box centres come back where the moved scan has them */
    for (int i = 0; i < a.n_boxes && i < r.n_boxes; i++) {
        const float *p = a.box_centre_caller[i];
        float want[3] = {c * p[0] + s * p[2] + off[0], p[1] + off[1], -s * p[0] + c * p[2] + off[2]};
        for (int k = 0; k < 3; k++)
            CHECK_NEAR(r.box_centre_caller[i][k], want[k], 0.03);
    }
    sp_bounds ma = sp_mesh_bounds(&r.mesh), sb = sp_bounds_of_points(moved, n);
    CHECK(ma.lo[0] > sb.lo[0] - 0.1f && ma.hi[0] < sb.hi[0] + 0.1f);
    sp_parse_result_clear(&a);
    sp_parse_result_clear(&r);
    sp_models_destroy(&m);
    free(xyz);
    free(moved);
}

TEST(parse_family_hint_restricts_the_answer)
{
    REQUIRE(build_models() == 0);
    sp_error err = {0};
    sp_models *m = sp_models_load(model_dir, collection_dir, &err);
    REQUIRE(m);
    float *xyz = malloc(3 * 3000 * sizeof *xyz);
    REQUIRE(xyz);
    sp_box truth[SP_TEMPLATE_MAX_NODES];
    const sp_template *t;
    size_t n = mug_scan(xyz, 3000, truth, &t, sp_models_catalogue(m));
    sp_scan_input scan = {.xyz = xyz, .n = n, .family = "table"};
    sp_parse_result r;
    REQUIRE(sp_parse(m, &scan, NULL, &r, &err) == 0);
    CHECK(strcmp(r.family, "table") == 0);
    CHECK(strcmp(r.shape_family, "table") == 0);
    CHECK(strncmp(r.template_name, "table", 5) == 0 || strncmp(r.template_name, "desk", 4) == 0);
    sp_parse_result_clear(&r);
    scan.family = "spaceship";
    CHECK_INT(sp_parse(m, &scan, NULL, &r, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "spaceship") != NULL);
    sp_models_destroy(&m);
    free(xyz);
}

TEST(parse_rejects_bad_scans_with_messages)
{
    REQUIRE(build_models() == 0);
    sp_error err = {0};
    sp_models *m = sp_models_load(model_dir, collection_dir, &err);
    REQUIRE(m);
    float pts[3 * 64];
    for (int i = 0; i < 3 * 64; i++)
        pts[i] = (float)((i * 31) % 17) * 0.05f;
    sp_parse_result r;
    struct { sp_scan_input in; const char *frag; } cases[] = {
        {{.xyz = NULL, .n = 0}, "empty"},
        {{.xyz = pts, .n = 1}, "1 point"},
        {{.xyz = pts, .n = 64}, NULL}, /* filled below: NaN everywhere */
        {{.xyz = pts, .n = 64}, NULL}, /* huge */
        {{.xyz = pts, .n = 64, .has_pose = 1}, "degenerate"},
    };
    float nan_pts[3 * 64], huge[3 * 64];
    for (int i = 0; i < 3 * 64; i++) {
        nan_pts[i] = NAN;
        huge[i] = pts[i];
    }
    huge[7] = 3e9f;
    cases[2].in.xyz = nan_pts;
    cases[2].frag = "NaN";
    cases[3].in.xyz = huge;
    cases[3].frag = "beyond";
    cases[4].in.pose[15] = 1; /* all-zero 3x3 */
    for (size_t k = 0; k < sizeof cases / sizeof cases[0]; k++) {
        int rc = sp_parse(m, &cases[k].in, NULL, &r, &err);
        if (rc == 0 || !strstr(err.msg, cases[k].frag))
            sp_test_failf(__FILE__, __LINE__, "case %zu: rc %d, message '%s', expected '%s'", k,
                          rc, err.msg, cases[k].frag);
    }
    sp_models_destroy(&m);
}

TEST(models_load_refuses_a_missing_or_damaged_set)
{
    sp_error err = {0};
    CHECK(sp_models_load("/nonexistent", ".", &err) == NULL);
    CHECK(strstr(err.msg, "/nonexistent") != NULL);
}

static int put_text(const char *path, const char *text)
{
    FILE *f = fopen(path, "w");
    if (!f)
        return -1;
    int ok = fputs(text, f) >= 0;
    return fclose(f) == 0 && ok ? 0 : -1;
}

/* An optional file of the model folder (sizes.json, calibration.json, label_sources.json,
 * net.weights) that is there but cannot be read fails the load with a message naming it;
 * only a missing one is skipped. The read errors: a directory in the file's place (one
 * even root cannot read as a file), a link to itself (ELOOP, which the loaders' old
 * fopen probe took for an absent file) and a file of mode 000 (EACCES; not checked when
 * running as root, whose reads the mode does not stop). */
TEST(models_load_refuses_an_optional_file_it_cannot_read_and_skips_a_missing_one)
{
    REQUIRE(build_models() == 0);
    char dir[] = "/tmp/sp-optional-XXXXXX";
    REQUIRE(mkdtemp(dir));
    char cmd[3 * PATH_MAX];
    snprintf(cmd, sizeof cmd, "for f in templates clusters.db; do ln -s '%s/'$f '%s/'$f || "
             "exit 1; done", model_dir, dir);
    REQUIRE(system(cmd) == 0);
    sp_error err = {0};
    sp_models *m = sp_models_load(dir, collection_dir, &err);
    if (!m)
        printf("    %s\n", err.msg);
    CHECK(m != NULL); /* none of the optional files: each skipped */
    sp_models_destroy(&m);
    int root = geteuid() == 0;
    if (root)
        printf("    running as root: mode 000 does not stop root's reads, so a directory and "
               "a link to itself are checked, not a file of mode 000\n");
    static const char *const names[] = {"sizes.json", "calibration.json", "label_sources.json",
                                        "net.weights"};
    for (size_t k = 0; k < sizeof names / sizeof names[0]; k++) {
        char path[PATH_MAX];
        snprintf(path, sizeof path, "%s/%s", dir, names[k]);
        static const char *const ways[][2] = {{"a directory", "a directory"},
                                              {"a link to itself", "Too many levels"},
                                              {"a file of mode 000", "Permission denied"}};
        for (int way = 0; way < 3 - root; way++) {
            int made = way == 0   ? mkdir(path, 0755)
                       : way == 1 ? symlink(path, path)
                                  : (put_text(path, "{}") || chmod(path, 0));
            CHECK_INT(made, 0);
            m = sp_models_load(dir, collection_dir, &err);
            CHECK(m == NULL);
            if (m || !strstr(err.msg, path) || !strstr(err.msg, ways[way][1]))
                sp_test_failf(__FILE__, __LINE__, "%s as %s: '%s'", names[k], ways[way][0],
                              m ? "loaded" : err.msg);
            sp_models_destroy(&m);
            CHECK_INT(way == 0 ? rmdir(path) : remove(path), 0);
        }
    }
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", dir);
    CHECK_INT(system(cmd), 0);
}

TEST(parse_takes_each_familys_labels_from_the_source_labels_json_names)
{
    REQUIRE(build_models() == 0);
    char path[PATH_MAX + 32], last_version[64];
    snprintf(path, sizeof path, "%s/label_sources.json", model_dir);
    sp_error err = {0};
    float *xyz = malloc(3 * 3000 * sizeof *xyz);
    REQUIRE(xyz);
    sp_box truth[SP_TEMPLATE_MAX_NODES];
    const sp_template *t;
    sp_models *m = sp_models_load(model_dir, collection_dir, &err);
    REQUIRE(m);
    CHECK_INT(sp_models_label_source(m, "mug"), SP_LABELS_BOXES); /* no label_sources.json */
    snprintf(last_version, sizeof last_version, "%s", sp_models_version(m));
    size_t n = mug_scan(xyz, 3000, truth, &t, sp_models_catalogue(m));
    sp_models_destroy(&m);
    static const char *const names[SP_LABEL_SOURCES] = {"boxes", "mesh", "fused"};
    for (int s = 0; s < SP_LABEL_SOURCES; s++) {
        char text[200];
        snprintf(text, sizeof text, "{\"chosen_on\": \"a test\", \"families\": {\"mug\": \"%s\"}}",
                 names[s]);
        REQUIRE(put_text(path, text) == 0);
        m = sp_models_load(model_dir, collection_dir, &err);
        REQUIRE(m);
        CHECK_INT(sp_models_label_source(m, "mug"), s);
        /* the labels file is part of the models' version */
        CHECK(strcmp(sp_models_version(m), last_version) != 0);
        snprintf(last_version, sizeof last_version, "%s", sp_models_version(m));
        CHECK_INT(sp_models_label_source(m, "table"), SP_LABELS_BOXES);
        sp_scan_input scan = {.xyz = xyz, .n = n};
        sp_parse_options o;
        sp_parse_options_default(&o);
        o.want_mesh = 0; /* the mesh labels need the mesh all the same */
        sp_parse_result r;
        REQUIRE(sp_parse(m, &scan, &o, &r, &err) == 0);
        CHECK_INT(r.label_source, s);
        CHECK_INT(r.mesh.n_faces, 0);
        REQUIRE(r.point_labels_by[0] && r.point_labels_by[1] && r.point_labels_by[2]);
        int same = 0, mesh_agrees = 0, consistent = 0;
        for (size_t i = 0; i < n; i++) {
            same += r.point_labels[i] == r.point_labels_by[s][i];
            mesh_agrees += r.point_labels_by[1][i] == r.point_labels_by[0][i];
            int b = r.point_parts[i];
            consistent += b >= 0 && r.point_labels[i] >= 0 &&
                          !strcmp(r.box_labels[b], r.label_names[r.point_labels[i]]);
        }
        CHECK_INT(same, (int)n);
        CHECK_INT(consistent, (int)n); /* a point's part carries the point's label */
        /* the retrieved mug is made of boxes like the scan: the sources mostly agree */
        printf("    %s: the mesh agrees with the boxes on %d of %zu points\n", names[s],
               mesh_agrees, n);
        CHECK(mesh_agrees > (int)(0.8 * n));
        sp_parse_result_clear(&r);
        sp_models_destroy(&m);
    }
    /* what label_sources.json may not say */
    static const char *const bad[][2] = {
        {"{\"families\": {\"mug\": \"nearest\"}}", "expected \"boxes\""},
        {"{\"families\": {\"spaceship\": \"mesh\"}}", "not a family"},
        {"{\"families\": {}, \"colour\": 1}", "unknown field 'colour'"},
        {"[1, 2]", "expected {\"families\""}};
    for (size_t k = 0; k < sizeof bad / sizeof bad[0]; k++) {
        REQUIRE(put_text(path, bad[k][0]) == 0);
        m = sp_models_load(model_dir, collection_dir, &err);
        CHECK(m == NULL);
        if (!strstr(err.msg, bad[k][1]) || !strstr(err.msg, "label_sources.json"))
            sp_test_failf(__FILE__, __LINE__, "case %zu: '%s'", k, err.msg);
        sp_models_destroy(&m);
    }
    remove(path);
    free(xyz);
}
