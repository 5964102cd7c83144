/* scanparse-models - what a model folder holds, and a collection put into the canonical
 * frame.
 *
 *   scanparse-models info DIR [--json]
 *   scanparse-models convert SRC OUT [--units m|cm|mm|in] [--up AXIS] [--front AXIS]
 *
 * Prints the folder's version (core/io/modelhash.h: the very string a daemon serving DIR
 * reports in status and in every reply's models.version), its families and their part
 * labels, its templates with the families they serve, their parameter and cluster counts
 * and the shapes each fits best (clusters.db), the database's seed and the collection
 * folders its shapes came from, and what the classifier's weights record (net.weights
 * metadata: the collection, data, split, training seed and held-out accuracy, each when
 * recorded). --json gives the same as one JSON object. Reads only; exit status 0, 1 when
 * a file does not load (the message names it), 2 bad usage.
 *
 * convert writes a copy of the collection SRC into the new folder OUT with every mesh
 * (.obj, .off, .ply, part labels kept) scaled from --units to metres and turned so that
 * the axis --up names becomes +Y and --front's +Z: what buildmodels' warning about a
 * family's units or facing says to run. Every other file (collection.json, labels.json)
 * is copied as it is, so the copy lists and maps the same shapes. */
#include <dirent.h>
#include <errno.h>
#include <sys/stat.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>

#include <cJSON.h>

#include "clusterdb.h"
#include "meshio.h"
#include "modelhash.h"
#include "net.h"
#include "template.h"

static void usage(FILE *f)
{
    fprintf(f, "usage: scanparse-models info DIR [--json]\n"
               "       scanparse-models convert SRC OUT [--units U] [--up AXIS] [--front AXIS]\n"
               "\n"
               "What the model folder DIR (templates/, clusters.db, net.weights) holds: its\n"
               "version (the string a daemon serving DIR reports in status and replies), the\n"
               "families and their part labels, the templates with their cluster counts, the\n"
               "cluster database's seed and collection, and what the classifier's weights\n"
               "record (collection, data, split, training seed, held-out accuracy).\n"
               "  --json    one JSON object instead of text\n"
               "\n"
               "convert: a copy of the collection SRC in the new folder OUT, every mesh\n"
               "(.obj, .off, .ply; part labels kept) in the canonical frame (metres, +Y up,\n"
               "front +Z), every other file as it is; what buildmodels' warning about units\n"
               "or facing says to run.\n"
               "  --units U     the meshes' unit: m (default), cm, mm or in\n"
               "  --up AXIS     the axis that is up in the meshes: x, y (default), z, -x, -y, -z\n"
               "  --front AXIS  the axis the fronts face (default +z; -y when --up is z, +y\n"
               "                when it is -z)\n"
               "  --help    this text\n"
               "Exit status: 0 done, 1 a model or mesh file does not load or write, 2 bad usage.\n");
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

/* --- convert --------------------------------------------------------------------- */

/* "x", "-y", "+z" as a signed axis: axis 0..2, sign +1 or -1; -1 when not one. */
static int parse_axis(const char *s, int *axis, int *sign)
{
    *sign = *s == '-' ? -1 : 1;
    s += *s == '-' || *s == '+';
    if (!s[0] || s[1] || s[0] < 'x' || s[0] > 'z')
        return -1;
    *axis = s[0] - 'x';
    return 0;
}

typedef struct {
    double scale;
    double rows[3][3]; /* canonical x, y, z as combinations of the stored axes (times scale) */
    int meshes, files;
} conversion;

static int is_mesh(const char *name)
{
    const char *dot = strrchr(name, '.');
    return dot && (!strcasecmp(dot, ".obj") || !strcasecmp(dot, ".off") || !strcasecmp(dot, ".ply"));
}

static int convert_mesh(const conversion *cv, const char *src, const char *dst, sp_error *err)
{
    sp_mesh m;
    int rc = sp_mesh_read(src, &m, err); /* owner: this function */
    for (size_t i = 0; !rc && i < m.n_vertices; i++) {
        float *p = m.v + 3 * i;
        double q[3];
        for (int a = 0; a < 3; a++)
            q[a] = cv->rows[a][0] * p[0] + cv->rows[a][1] * p[1] + cv->rows[a][2] * p[2];
        for (int a = 0; a < 3; a++)
            p[a] = (float)q[a];
    }
    if (!rc)
        rc = sp_mesh_write(dst, &m, err);
    sp_mesh_clear(&m);
    return rc;
}

static int copy_file(const char *src, const char *dst, sp_error *err)
{
    FILE *in = fopen(src, "rb"), *out = in ? fopen(dst, "wb") : NULL;
    int rc = 0;
    if (!in || !out)
        rc = sp_fail(err, SP_EIO, "%s: %s", in ? dst : src, strerror(errno));
    char buf[1 << 16];
    size_t n;
    while (!rc && (n = fread(buf, 1, sizeof buf, in)) > 0)
        if (fwrite(buf, 1, n, out) != n)
            rc = sp_fail(err, SP_EIO, "%s: %s", dst, strerror(errno));
    if (!rc && ferror(in))
        rc = sp_fail(err, SP_EIO, "%s: read error", src);
    if (in)
        fclose(in);
    if (out && fclose(out) && !rc)
        rc = sp_fail(err, SP_EIO, "%s: %s", dst, strerror(errno));
    return rc;
}

/* src's entries into the existing folder dst, folders down to `depth` more levels. */
static int convert_dir(conversion *cv, const char *src, const char *dst, int depth,
                       sp_error *err)
{
    DIR *d = opendir(src); /* owner: this function */
    if (!d)
        return sp_fail(err, SP_EIO, "%s: %s", src, strerror(errno));
    int rc = 0;
    struct dirent *e;
    while (!rc && (e = readdir(d))) {
        if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, ".."))
            continue;
        char from[2048], to[2048];
        snprintf(from, sizeof from, "%.1000s/%.1000s", src, e->d_name);
        snprintf(to, sizeof to, "%.1000s/%.1000s", dst, e->d_name);
        struct stat st;
        if (stat(from, &st))
            rc = sp_fail(err, SP_EIO, "%s: %s", from, strerror(errno));
        else if (S_ISDIR(st.st_mode)) {
            if (depth <= 0)
                rc = sp_fail(err, SP_ELIMIT, "%s: folders nested too deep", from);
            else if (mkdir(to, 0755))
                rc = sp_fail(err, SP_EIO, "%s: %s", to, strerror(errno));
            else
                rc = convert_dir(cv, from, to, depth - 1, err);
        } else if (is_mesh(e->d_name)) {
            rc = convert_mesh(cv, from, to, err);
            cv->meshes += !rc;
        } else {
            rc = copy_file(from, to, err);
            cv->files += !rc;
        }
    }
    closedir(d);
    return rc;
}

static int convert_main(int argc, char **argv)
{
    const char *src = NULL, *out = NULL, *units = "m", *up = "y", *front = NULL;
    for (int i = 2; i < argc; i++) {
        const char *a = argv[i];
        if (!strcmp(a, "--help")) {
            usage(stdout);
            return 0;
        }
        if (!strcmp(a, "--units") || !strcmp(a, "--up") || !strcmp(a, "--front")) {
            if (i + 1 >= argc) {
                fprintf(stderr, "scanparse-models: %s needs a value\n", a);
                return 2;
            }
            *(!strcmp(a, "--units") ? &units : !strcmp(a, "--up") ? &up : &front) = argv[++i];
        } else if (a[0] == '-' || (src && out)) {
            fprintf(stderr, "scanparse-models: unexpected argument %s (see --help)\n", a);
            return 2;
        } else
            *(src ? &out : &src) = a;
    }
    static const struct { const char *name; double metres; } known[] = {
        {"m", 1}, {"cm", 0.01}, {"mm", 0.001}, {"in", 0.0254}};
    conversion cv = {0};
    for (size_t k = 0; k < sizeof known / sizeof known[0]; k++)
        if (!strcmp(units, known[k].name))
            cv.scale = known[k].metres;
    int ua, us, fa, fs;
    if (!src || !out) {
        usage(stderr);
        return 2;
    }
    if (cv.scale == 0) {
        fprintf(stderr, "scanparse-models: --units %s: one of m, cm, mm, in\n", units);
        return 2;
    }
    if (parse_axis(up, &ua, &us)) {
        fprintf(stderr, "scanparse-models: --up %s: one of x, y, z, -x, -y, -z\n", up);
        return 2;
    }
    if (front && parse_axis(front, &fa, &fs)) {
        fprintf(stderr, "scanparse-models: --front %s: one of x, y, z, -x, -y, -z\n", front);
        return 2;
    }
    if (!front) /* +z; for a Z-up mesh the front that keeps +x where it is */
        fa = ua == 2 ? 1 : 2, fs = ua == 2 ? -us : 1;
    if (fa == ua) {
        fprintf(stderr, "scanparse-models: --up %s and --front %s are the same axis\n", up,
                front ? front : "z");
        return 2;
    }
    /* canonical y = the up axis, z = the front axis, x = y cross z (right-handed) */
    double y[3] = {0}, z[3] = {0};
    y[ua] = us, z[fa] = fs;
    double x[3] = {y[1] * z[2] - y[2] * z[1], y[2] * z[0] - y[0] * z[2], y[0] * z[1] - y[1] * z[0]};
    for (int a = 0; a < 3; a++) {
        cv.rows[0][a] = cv.scale * x[a];
        cv.rows[1][a] = cv.scale * y[a];
        cv.rows[2][a] = cv.scale * z[a];
    }
    sp_error err = {0};
    struct stat st;
    int rc = 0;
    if (stat(src, &st) || !S_ISDIR(st.st_mode))
        rc = sp_fail(&err, SP_EIO, "%s: not a folder", src);
    else if (mkdir(out, 0755))
        rc = sp_fail(&err, SP_EIO, "%s: %s (convert writes a new folder)", out, strerror(errno));
    else
        rc = convert_dir(&cv, src, out, 8, &err);
    if (rc) {
        fprintf(stderr, "scanparse-models: %s\n", err.msg);
        return 1;
    }
    printf("scanparse-models: %s -> %s: %d meshes from %s to metres, %s%c up and %s%c front "
           "to +y and +z; %d other files copied\n", src, out, cv.meshes, units,
           us < 0 ? "-" : "+", 'x' + ua, fs < 0 ? "-" : "+", 'x' + fa, cv.files);
    return 0;
}

/* --- info ------------------------------------------------------------------------ */

static int info_main(int argc, char **argv)
{
    int json = 0;
    const char *dir = NULL;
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

int main(int argc, char **argv)
{
    if (argc >= 2 && !strcmp(argv[1], "--help")) {
        usage(stdout);
        return 0;
    }
    if (argc >= 2 && !strcmp(argv[1], "convert"))
        return convert_main(argc, argv);
    if (argc < 3 || strcmp(argv[1], "info")) {
        usage(stderr);
        return 2;
    }
    return info_main(argc, argv);
}
