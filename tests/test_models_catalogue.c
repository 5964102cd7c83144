/* The template catalogue may hold more templates than the cluster database has clusters for:
 * a template added to models/templates/ before the models are rebuilt (issue 15's missing
 * structures). Such a template must not break loading, and must not change what the shipped
 * models answer: parse's candidates come from the database's clusters, so a template
 * without clusters is never fitted. Checked against the committed models: the same scans
 * parsed with the full catalogue and with one cut down to the database's own templates. */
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

/* dir/templates: the database's templates only, and a families.json naming just those. */
static int cut_catalogue(const sp_cdb *db, const char *dir)
{
    char path[512], to[512];
    snprintf(path, sizeof path, "%s/templates", dir);
    if (mkdir(path, 0755))
        return -1;
    for (int t = 0; t < db->n_templates; t++) {
        snprintf(path, sizeof path, "models/templates/%s.json", db->template_names[t]);
        snprintf(to, sizeof to, "%s/templates/%s.json", dir, db->template_names[t]);
        if (copy_file(path, to))
            return -1;
    }
    sp_error err = {0};
    size_t len = 0;
    char *text = sp_read_file("models/templates/families.json", 1 << 20, &len, &err);
    cJSON *root = text ? cJSON_Parse(text) : NULL;
    free(text);
    if (!root)
        return -1;
    cJSON *fam;
    cJSON_ArrayForEach(fam, cJSON_GetObjectItemCaseSensitive(root, "families"))
    {
        cJSON *list = cJSON_GetObjectItemCaseSensitive(fam, "templates");
        for (int i = cJSON_GetArraySize(list) - 1; i >= 0; i--) {
            const cJSON *name = cJSON_GetArrayItem(list, i);
            if (!cJSON_IsString(name) || !in_db(db, name->valuestring))
                cJSON_DeleteItemFromArray(list, i);
        }
    }
    char *out = cJSON_Print(root);
    cJSON_Delete(root);
    snprintf(path, sizeof path, "%s/templates/families.json", dir);
    FILE *f = fopen(path, "w");
    int rc = out && f && fputs(out, f) >= 0 ? 0 : -1;
    if (f && fclose(f))
        rc = -1;
    free(out);
    return rc;
}

TEST_TIMEOUT(models_load_and_parse_alike_with_templates_that_have_no_clusters, 900)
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
    printf("    catalogue %d templates, database %d (%d without clusters)\n", cat.n_templates,
           db.n_templates, extra);
    if (extra == 0)
        printf("    (every template has clusters: the cut catalogue equals the full one)\n");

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
    REQUIRE(cut_catalogue(&db, dir) == 0);

    sp_models *full = sp_models_load("models", "/nonexistent", &err);
    if (!full)
        printf("    %s\n", err.msg);
    REQUIRE(full);
    sp_models *cut = sp_models_load(dir, "/nonexistent", &err);
    if (!cut)
        printf("    %s\n", err.msg);
    REQUIRE(cut);
    CHECK_INT(sp_models_catalogue(full)->n_templates, cat.n_templates);
    CHECK_INT(sp_models_catalogue(cut)->n_templates, db.n_templates);
    /* the version names the content, so the extra files give another one */
    if (extra)
        CHECK(strcmp(sp_models_version(full), sp_models_version(cut)) != 0);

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
        REQUIRE(sp_parse(cut, &in, &po, &b, &err) == 0);
        printf("    %s: %s (%s), energy %.6f; cut catalogue %s (%s), energy %.6f\n", scans[s],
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
    sp_models_destroy(&cut);
    sp_catalogue_clear(&cat);
    sp_cdb_clear(&db);
    harness_rm_tree(dir);
}
