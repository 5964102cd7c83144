/* The template catalogue may hold more templates than the cluster database has clusters for:
 * a template added to models/templates/ before the models are rebuilt (issue 15's missing
 * structures). Such a template must not break loading, and must not change what the shipped
 * models answer: parse's candidates come from the database's clusters, so a template
 * without clusters is never fitted. Checked against the committed models: the same scans
 * parsed with the shipped catalogue and with one template more (a renamed copy of one the
 * database has clusters for, so that it would fit as well if it were ever a candidate). */
#include <cJSON.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "clusterdb.h"
#include "fileio.h"
#include "harness.h"
#include "pipeline.h"
#include "pointio.h"
#include "template.h"
#include "test.h"

static int have_models(void)
{
    return access("models/net.weights", R_OK) == 0 && access("models/clusters.db", R_OK) == 0;
}

static int copy_file(const char *from, const char *to)
{
    sp_error err = {0};
    size_t len = 0;
    char *bytes = sp_read_file(from, (size_t)1 << 30, &len, &err);
    if (!bytes)
        return -1;
    FILE *f = fopen(to, "wb");
    int rc = f && fwrite(bytes, 1, len, f) == len ? 0 : -1;
    if (f && fclose(f))
        rc = -1;
    free(bytes);
    return rc;
}

static int in_db(const sp_cdb *db, const char *name)
{
    for (int t = 0; t < db->n_templates; t++)
        if (!strcmp(db->template_names[t], name))
            return 1;
    return 0;
}

static int write_json(const char *path, cJSON *root)
{
    char *out = cJSON_Print(root);
    FILE *f = fopen(path, "w");
    int rc = out && f && fputs(out, f) >= 0 ? 0 : -1;
    if (f && fclose(f))
        rc = -1;
    free(out);
    return rc;
}

static cJSON *read_json(const char *path)
{
    sp_error err = {0};
    size_t len = 0;
    char *text = sp_read_file(path, 1 << 20, &len, &err);
    cJSON *root = text ? cJSON_Parse(text) : NULL;
    free(text);
    return root;
}

/* dir/templates: the shipped catalogue (every template families.json names, and
 * families.json) plus EXTRA_TEMPLATE, a copy of chair_four_legs under another name that
 * families.json lists for chairs: a template the database has no clusters for. */
#define EXTRA_TEMPLATE "chair_four_legs_unclustered"
static int extended_catalogue(const sp_catalogue *cat, const char *dir)
{
    char path[512], to[512];
    snprintf(path, sizeof path, "%s/templates", dir);
    if (mkdir(path, 0755))
        return -1;
    for (int t = 0; t < cat->n_templates; t++) {
        snprintf(path, sizeof path, "models/templates/%s.json", cat->templates[t].name);
        snprintf(to, sizeof to, "%s/templates/%s.json", dir, cat->templates[t].name);
        if (copy_file(path, to))
            return -1;
    }
    cJSON *extra = read_json("models/templates/chair_four_legs.json");
    if (!extra)
        return -1;
    cJSON_ReplaceItemInObjectCaseSensitive(extra, "name", cJSON_CreateString(EXTRA_TEMPLATE));
    snprintf(path, sizeof path, "%s/templates/%s.json", dir, EXTRA_TEMPLATE);
    int rc = write_json(path, extra);
    cJSON_Delete(extra);
    cJSON *root = read_json("models/templates/families.json");
    cJSON *chair = cJSON_GetObjectItemCaseSensitive(
        cJSON_GetObjectItemCaseSensitive(root, "families"), "chair");
    cJSON *list = cJSON_GetObjectItemCaseSensitive(chair, "templates");
    if (rc || !cJSON_IsArray(list)) {
        cJSON_Delete(root);
        return -1;
    }
    cJSON_AddItemToArray(list, cJSON_CreateString(EXTRA_TEMPLATE));
    snprintf(path, sizeof path, "%s/templates/families.json", dir);
    rc = write_json(path, root);
    cJSON_Delete(root);
    return rc;
}

TEST_TIMEOUT(models_load_and_parse_alike_with_a_template_that_has_no_clusters, 900)
{
    if (!have_models())
        return;
    sp_error err = {0};
    sp_cdb db;
    REQUIRE(sp_cdb_read("models/clusters.db", &db, &err) == 0);
    sp_catalogue cat;
    REQUIRE(sp_catalogue_load("models/templates", &cat, &err) == 0);
    int extra = 0;
    for (int t = 0; t < cat.n_templates; t++)
        extra += !in_db(&db, cat.templates[t].name);
    printf("    shipped catalogue %d templates, database %d (%d without clusters); one more added\n",
           cat.n_templates, db.n_templates, extra);

    char dir[] = "/tmp/sp-catalogue-XXXXXX";
    REQUIRE(mkdtemp(dir));
    static const char *const files[] = {"clusters.db", "net.weights", "label_sources.json",
                                        "sizes.json", "calibration.json"};
    char from[256], to[512];
    for (size_t i = 0; i < sizeof files / sizeof files[0]; i++) {
        snprintf(from, sizeof from, "models/%s", files[i]);
        snprintf(to, sizeof to, "%s/%s", dir, files[i]);
        if (access(from, R_OK) == 0)
            REQUIRE(copy_file(from, to) == 0);
    }
    REQUIRE(extended_catalogue(&cat, dir) == 0);

    sp_models *full = sp_models_load("models", "/nonexistent", &err);
    if (!full)
        printf("    %s\n", err.msg);
    REQUIRE(full);
    sp_models *plus = sp_models_load(dir, "/nonexistent", &err);
    if (!plus)
        printf("    %s\n", err.msg);
    REQUIRE(plus);
    CHECK_INT(sp_models_catalogue(full)->n_templates, cat.n_templates);
    CHECK_INT(sp_models_catalogue(plus)->n_templates, cat.n_templates + 1);
    CHECK(!in_db(&db, EXTRA_TEMPLATE));
    /* the version names the content, so the extra file gives another one */
    CHECK(strcmp(sp_models_version(full), sp_models_version(plus)) != 0);

    static const char *const scans[] = {"tests/data/pcn-partial/chair.pcd",
                                        "tests/data/pcn-partial/airplane.pcd"};
    for (size_t s = 0; s < sizeof scans / sizeof scans[0]; s++) {
        sp_cloud_file cf;
        REQUIRE(sp_points_read(scans[s], NULL, &cf, &err) == 0);
        sp_scan_input in = {.xyz = cf.xyz, .n = cf.n};
        sp_parse_options po;
        sp_parse_options_default(&po);
        po.seed = 7;
        po.unscaled = 1; /* PCN's scans are normalised */
        po.want_mesh = 0;
        sp_parse_result a, b;
        REQUIRE(sp_parse(full, &in, &po, &a, &err) == 0);
        REQUIRE(sp_parse(plus, &in, &po, &b, &err) == 0);
        printf("    %s: %s (%s), energy %.6f; one template more %s (%s), energy %.6f\n", scans[s],
               a.template_name, a.family, a.terms.total, b.template_name, b.family,
               b.terms.total);
        CHECK(strcmp(a.template_name, b.template_name) == 0);
        CHECK(strcmp(a.family, b.family) == 0);
        CHECK(a.terms.total == b.terms.total);
        CHECK_INT(a.n_candidates, b.n_candidates);
        for (int k = 0; k < a.n_candidates; k++)
            if (!in_db(&db, a.candidates[k].template_name))
                sp_test_failf(__FILE__, __LINE__, "candidate %s has no clusters",
                              a.candidates[k].template_name);
        int same = 0;
        for (size_t i = 0; i < cf.n && a.n_points == b.n_points; i++)
            same += a.point_labels[i] == b.point_labels[i] && a.point_parts[i] == b.point_parts[i];
        CHECK_INT(same, (int)cf.n);
        sp_parse_result_clear(&a);
        sp_parse_result_clear(&b);
        sp_cloud_file_clear(&cf);
    }
    sp_models_destroy(&full);
    sp_models_destroy(&plus);
    sp_catalogue_clear(&cat);
    sp_cdb_clear(&db);
    harness_rm_tree(dir);
}
