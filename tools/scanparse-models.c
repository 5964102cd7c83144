/* scanparse-models - what a model folder holds.
 *
 *   scanparse-models info DIR [--json]
 *
 * Prints the folder's version (core/modelhash.h: the very string a daemon serving DIR
 * reports in status and in every reply's models.version), its families and their part
 * labels, its templates with the families they serve, their parameter and cluster counts
 * and the shapes each fits best (clusters.db), the database's seed and the collection
 * folders its shapes came from, and what the classifier's weights record (net.weights
 * metadata: the collection, data, split, training seed and held-out accuracy, each when
 * recorded). --json gives the same as one JSON object. Reads only; exit status 0, 1 when
 * a file does not load (the message names it), 2 bad usage. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cJSON.h>

#include "clusterdb.h"
#include "modelhash.h"
#include "net.h"
#include "template.h"

static void usage(FILE *f)
{
    fprintf(f, "usage: scanparse-models info DIR [--json]\n"
               "\n"
               "What the model folder DIR (templates/, clusters.db, net.weights) holds: its\n"
               "version (the string a daemon serving DIR reports in status and replies), the\n"
               "families and their part labels, the templates with their cluster counts, the\n"
               "cluster database's seed and collection, and what the classifier's weights\n"
               "record (collection, data, split, training seed, held-out accuracy).\n"
               "  --json    one JSON object instead of text\n"
               "  --help    this text\n"
               "Exit status: 0 done, 1 a model file does not load, 2 bad usage.\n");
}

/* The value of "key: value" in the metadata text, into out ("" when absent). */
static void meta_value(const char *meta, const char *key, char *out, size_t cap)
{
    out[0] = '\0';
    size_t klen = strlen(key);
    for (const char *line = meta; line && *line;) {
        const char *nl = strchr(line, '\n');
        size_t len = nl ? (size_t)(nl - line) : strlen(line);
        if (len > klen + 1 && !strncmp(line, key, klen) && line[klen] == ':') {
            const char *v = line + klen + 1;
            while (*v == ' ')
                v++;
            snprintf(out, cap, "%.*s", (int)(len - (size_t)(v - line)), v);
            return;
        }
        line = nl ? nl + 1 : NULL;
    }
}

/* The folder part of a shape's source ("chair/chair_0001.ply" -> "chair"). */
static void source_dir(const char *source, char *out, size_t cap)
{
    const char *slash = strrchr(source, '/');
    snprintf(out, cap, "%.*s", slash ? (int)(slash - source) : 1, slash ? source : ".");
}

int main(int argc, char **argv)
{
    if (argc >= 2 && !strcmp(argv[1], "--help")) {
        usage(stdout);
        return 0;
    }
    int json = 0;
    const char *dir = NULL;
    if (argc < 3 || strcmp(argv[1], "info")) {
        usage(stderr);
        return 2;
    }
    for (int i = 2; i < argc; i++) {
        if (!strcmp(argv[i], "--json"))
            json = 1;
        else if (!strcmp(argv[i], "--help")) {
            usage(stdout);
            return 0;
        } else if (argv[i][0] == '-' || dir) {
            fprintf(stderr, "scanparse-models: unexpected argument %s (see --help)\n", argv[i]);
            return 2;
        } else
            dir = argv[i];
    }
    if (!dir) {
        usage(stderr);
        return 2;
    }
    sp_error err = {0};
    char version[SP_MODEL_VERSION_MAX], path[1200];
    int n_files = 0, rc = 1;
    sp_catalogue cat = {0};
    sp_cdb db;
    memset(&db, 0, sizeof db);
    int have_db = 0;
    sp_net *net = NULL;
    cJSON *root = cJSON_CreateObject();
    if (!root) {
        fprintf(stderr, "scanparse-models: no memory\n");
        return 1;
    }
    if (sp_model_files_version(dir, version, &n_files, &err))
        goto fail;
    snprintf(path, sizeof path, "%.1000s/templates", dir);
    if (sp_catalogue_load(path, &cat, &err))
        goto fail;
    snprintf(path, sizeof path, "%.1000s/clusters.db", dir);
    FILE *probe = fopen(path, "rb");
    if (probe) {
        fclose(probe);
        if (sp_cdb_read(path, &db, &err))
            goto fail;
        have_db = 1;
    }
    snprintf(path, sizeof path, "%.1000s/net.weights", dir);
    probe = fopen(path, "rb");
    if (probe) {
        fclose(probe);
        if (!(net = sp_net_load(path, &err)))
            goto fail;
    }

    cJSON_AddStringToObject(root, "models", dir);
    cJSON_AddStringToObject(root, "version", version);
    cJSON_AddNumberToObject(root, "files", n_files);
    if (!json)
        printf("models: %s\nversion: %s (over %d files; the daemon's status and replies say "
               "the same)\n", dir, version, n_files);
    cJSON *fams = cJSON_AddObjectToObject(root, "families");
    if (!json)
        printf("families: %d\n", cat.n_families);
    for (int f = 0; f < cat.n_families; f++) {
        const sp_family *fa = &cat.families[f];
        cJSON *labels = cJSON_AddArrayToObject(fams, fa->name);
        if (!json)
            printf("  %-10s labels", fa->name);
        for (int l = 0; l < fa->n_labels; l++) {
            cJSON_AddItemToArray(labels, cJSON_CreateString(fa->labels[l]));
            if (!json)
                printf(" %s", fa->labels[l]);
        }
        if (!json)
            printf("\n");
    }
    cJSON *tmpls = cJSON_AddArrayToObject(root, "templates");
    if (!json)
        printf("templates: %d\n  %-28s %-22s %6s %8s %6s\n", cat.n_templates, "name", "families",
               "params", "clusters", "shapes");
    for (int t = 0; t < cat.n_templates; t++) {
        const sp_template *tp = &cat.templates[t];
        int clusters = 0, shapes = 0, ti = -1;
        for (int k = 0; have_db && k < db.n_templates; k++)
            if (!strcmp(db.template_names[k], tp->name))
                ti = k;
        for (int c = 0; ti >= 0 && c < db.n_clusters; c++)
            if (db.clusters[c].template_index == ti) {
                clusters++;
                shapes += db.clusters[c].n_members;
            }
        char famlist[256] = "";
        cJSON *o = cJSON_CreateObject();
        cJSON_AddStringToObject(o, "name", tp->name);
        cJSON *tf = cJSON_AddArrayToObject(o, "families");
        for (int f = 0; f < tp->n_families; f++) {
            size_t len = strlen(famlist);
            snprintf(famlist + len, sizeof famlist - len, "%s%s", f ? "," : "", tp->families[f]);
            cJSON_AddItemToArray(tf, cJSON_CreateString(tp->families[f]));
        }
        cJSON_AddNumberToObject(o, "params", tp->n_params);
        cJSON_AddNumberToObject(o, "clusters", clusters);
        cJSON_AddNumberToObject(o, "shapes", shapes);
        cJSON_AddItemToArray(tmpls, o);
        if (!json)
            printf("  %-28s %-22s %6d %8d %6d\n", tp->name, famlist, tp->n_params, clusters,
                   shapes);
    }
    if (have_db) {
        cJSON *d = cJSON_AddObjectToObject(root, "clusters_db");
        cJSON_AddNumberToObject(d, "seed", (double)db.seed);
        cJSON_AddNumberToObject(d, "shapes", db.n_shapes);
        cJSON_AddNumberToObject(d, "clusters", db.n_clusters);
        /* the collection's folders, as the shapes' sources name them (relative paths) */
        char dirs[8][128];
        int n_dirs = 0, more = 0;
        for (int s = 0; s < db.n_shapes; s++) {
            char sd[128];
            source_dir(db.shapes[s].source, sd, sizeof sd);
            int seen = 0;
            for (int k = 0; k < n_dirs; k++)
                seen |= !strcmp(dirs[k], sd);
            if (!seen && n_dirs < 8)
                snprintf(dirs[n_dirs++], sizeof dirs[0], "%s", sd);
            else if (!seen)
                more = 1;
        }
        cJSON *src = cJSON_AddArrayToObject(d, "source_folders");
        for (int k = 0; k < n_dirs; k++)
            cJSON_AddItemToArray(src, cJSON_CreateString(dirs[k]));
        if (!json) {
            printf("clusters.db: seed %llu, %d shapes, %d clusters; shapes from", 
                   (unsigned long long)db.seed, db.n_shapes, db.n_clusters);
            for (int k = 0; k < n_dirs; k++)
                printf(" %s/", dirs[k]);
            printf("%s of the collection\n", more ? " ..." : "");
        }
    } else if (!json)
        printf("clusters.db: none\n");
    if (net) {
        const char *meta = sp_net_meta(net);
        cJSON *n = cJSON_AddObjectToObject(root, "net");
        cJSON_AddNumberToObject(n, "classes", sp_net_n_outputs(net));
        static const char *const keys[] = {"collection", "data", "split", "seed", "epochs",
                                           "test_scans", "test_top1", "test_top3"};
        if (!json)
            printf("net.weights: %d classes\n", sp_net_n_outputs(net));
        for (size_t k = 0; k < sizeof keys / sizeof keys[0]; k++) {
            char v[600];
            meta_value(meta ? meta : "", keys[k], v, sizeof v);
            if (v[0])
                cJSON_AddStringToObject(n, keys[k], v);
            else
                cJSON_AddNullToObject(n, keys[k]);
            if (!json)
                printf("  %-11s %s\n", keys[k], v[0] ? v : "(not recorded)");
        }
    } else if (!json)
        printf("net.weights: none\n");
    if (json) {
        char *text = cJSON_Print(root);
        if (text)
            printf("%s\n", text);
        cJSON_free(text);
    }
    rc = 0;
    goto done;
fail:
    fprintf(stderr, "scanparse-models: %s\n", err.msg);
done:
    cJSON_Delete(root);
    sp_net_destroy(&net);
    if (have_db)
        sp_cdb_clear(&db);
    sp_catalogue_clear(&cat);
    return rc;
}
