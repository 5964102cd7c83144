/* tools/evalposefree as make eval runs it, on a few scans: --unknown-family takes a
 * family's collection shapes as the objects of no family (for models built without it),
 * and --scans writes one CSV row per scan. Needs the shipped models; the default
 * collection is generated once per run of the runner. */
#include <cJSON.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fileio.h"
#include "harness.h"
#include "test.h"

static int count_lines_starting(const char *text, const char *prefix)
{
    int n = 0;
    for (const char *l = text; l && *l; l = strchr(l, '\n') ? strchr(l, '\n') + 1 : NULL)
        n += !strncmp(l, prefix, strlen(prefix));
    return n;
}

TEST_TIMEOUT(evalposefree_unknown_family_counts_its_shapes_as_objects_of_no_family, 600)
{
    if (access("models/net.weights", R_OK) || access("models/clusters.db", R_OK))
        return;
    char collection[PATH_MAX + 16];
    int rc = harness_default_collection(collection, sizeof collection);
    if (rc == 1)
        return;
    REQUIRE(rc == 0);
    char dir[] = "/tmp/sp-evalposefree-XXXXXX";
    REQUIRE(mkdtemp(dir));
    char report[256], rows[256], out[4096];
    snprintf(report, sizeof report, "%s/posefree.json", dir);
    snprintf(rows, sizeof rows, "%s/scans.csv", dir);
    const char *args[] = {"--models", "models", "--collection", collection, "--per-family", "0",
                          "--unknown-family", "lamp", "--unknown-count", "2", "--out", report,
                          "--scans", rows, NULL};
    rc = harness_run_built("tools/evalposefree", args, out, sizeof out);
    if (rc == -2)
        goto done;
    if (rc)
        printf("%s\n", out);
    CHECK_INT(rc, 0);
    char *text = sp_read_file(report, 1 << 22, NULL, NULL);
    cJSON *root = text ? cJSON_Parse(text) : NULL;
    const cJSON *ooc = cJSON_GetObjectItemCaseSensitive(root, "out_of_catalogue");
    const cJSON *n = cJSON_GetObjectItemCaseSensitive(ooc, "unknown_scans"),
                *fam = cJSON_GetObjectItemCaseSensitive(ooc, "unknown_family");
    CHECK(cJSON_IsNumber(n) && n->valueint == 2);
    CHECK(cJSON_IsString(fam) && !strcmp(fam->valuestring, "lamp"));
    cJSON_Delete(root);
    free(text);
    char *csv = sp_read_file(rows, 1 << 20, NULL, NULL);
    REQUIRE(csv);
    CHECK_INT(count_lines_starting(csv, "condition,shape,"), 1);
    CHECK_INT(count_lines_starting(csv, "unknown_a_canonical,lamp/") +
                  count_lines_starting(csv, "unknown_b_yaw,lamp/"), 2);
    free(csv);
    /* a family the collection does not have is named */
    const char *bad[] = {"--models", "models", "--collection", collection, "--per-family", "0",
                         "--unknown-family", "teapot", "--out", report, NULL};
    CHECK_INT(harness_run_built("tools/evalposefree", bad, out, sizeof out), 1);
    CHECK(strstr(out, "teapot") != NULL);
done:
    harness_rm_tree(dir);
}
