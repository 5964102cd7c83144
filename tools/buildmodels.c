/* buildmodels - organises a shape collection by templates (the first half of `make
 * models`): every template of each shape's family fitted to surface samples of the shape
 * (four starts, one of them the running family mean), the best template selected, then the
 * shapes of each template clustered by k-means++ (10 per template) into the cluster
 * database.
 *
 *   buildmodels --collection DIR [--templates DIR] [--out FILE] [--seed S] [--points N]
 *               [--clusters K] [--batch N] [--limit N] [--fresh]
 *
 * DIR holds collection.json (as the generator writes it) or, for a user's own
 * collection, one sub-folder per family of OBJ/OFF/PLY meshes in the canonical frame.
 * Shapes are fitted in batches; after each batch the database so far is written to
 * FILE.partial, and a run that finds it (same seed, templates and collection) continues
 * from there, so an interrupted build resumes where it stopped. The running family means
 * are taken over finished batches only, so the result does not depend on thread count
 * or on where a run was interrupted. */
#include <cJSON.h>
#include <dirent.h>
#include <errno.h>
#include <limits.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "args.h"
#include "clusterdb.h"
#include "collection.h"
#include "fileio.h"
#include "labelmap.h"
#include "mesh.h"
#include "meshio.h"
#include "progress.h"
#include "sample.h"

typedef struct {
    char id[SP_CDB_ID_MAX];
    char source[SP_CDB_SOURCE_MAX]; /* relative to the collection folder */
    char family[SP_NAME_MAX];
    char type[SP_NAME_MAX];
    char style[SP_NAME_MAX];
} entry;

typedef struct {
    entry *e;
    int n, cap;
} entry_list;

static int add_entry(entry_list *l, const entry *e)
{
    if (l->n == l->cap) {
        int c = l->cap ? 2 * l->cap : 256;
        entry *q = realloc(l->e, (size_t)c * sizeof *q);
        if (!q)
            return -1;
        l->e = q;
        l->cap = c;
    }
    l->e[l->n++] = *e;
    return 0;
}

static void copy_field(char *dst, size_t n, const cJSON *obj, const char *a, const char *b)
{
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(obj, a);
    if (!cJSON_IsString(v) && b)
        v = cJSON_GetObjectItemCaseSensitive(obj, b);
    dst[0] = '\0';
    if (cJSON_IsString(v))
        snprintf(dst, n, "%s", v->valuestring);
}

/* collection.json: {"shapes": [{id, family, type, style, file}, ...]} (or a bare array). */
static int read_manifest(const char *dir, entry_list *out, sp_error *err)
{
    char path[1024];
    snprintf(path, sizeof path, "%.1000s/collection.json", dir);
    char *text = sp_read_file(path, (size_t)1 << 28, NULL, err);
    if (!text)
        return err->code;
    cJSON *root = cJSON_Parse(text);
    free(text);
    const cJSON *shapes = cJSON_IsArray(root) ? root : cJSON_GetObjectItemCaseSensitive(root, "shapes");
    if (!cJSON_IsArray(shapes)) {
        cJSON_Delete(root);
        return sp_fail(err, SP_EFORMAT, "%s: expected an array of shapes (or {\"shapes\": [...]})",
                       path);
    }
    int i = 0;
    for (const cJSON *s = shapes->child; s; s = s->next, i++) {
        entry e;
        copy_field(e.id, sizeof e.id, s, "id", NULL);
        copy_field(e.source, sizeof e.source, s, "file", "path");
        copy_field(e.family, sizeof e.family, s, "family", NULL);
        copy_field(e.type, sizeof e.type, s, "type", "structural_type");
        copy_field(e.style, sizeof e.style, s, "style", NULL);
        if (!e.id[0] || !e.source[0] || !e.family[0]) {
            cJSON_Delete(root);
            return sp_fail(err, SP_EFORMAT, "%s: shape %d: needs id, file and family", path, i);
        }
        if (add_entry(out, &e)) {
            cJSON_Delete(root);
            return sp_fail(err, SP_ENOMEM, "no memory for %d shapes", i);
        }
    }
    cJSON_Delete(root);
    return 0;
}

static int mesh_extension(const char *name)
{
    const char *dot = strrchr(name, '.');
    return dot && (!strcasecmp(dot, ".obj") || !strcasecmp(dot, ".off") || !strcasecmp(dot, ".ply"));
}

static int cmp_entry(const void *a, const void *b)
{
    const entry *x = a, *y = b;
    int c = strcmp(x->family, y->family);
    return c ? c : strcmp(x->source, y->source);
}

/* A user's folder: DIR/<family>/<shape>.{obj,off,ply}; the family is the folder's name. */
static int scan_folders(const char *dir, entry_list *out, sp_error *err)
{
    DIR *d = opendir(dir);
    if (!d)
        return sp_fail(err, SP_EIO, "%s: %s", dir, strerror(errno));
    struct dirent *fe;
    while ((fe = readdir(d))) {
        if (fe->d_name[0] == '.')
            continue;
        char sub[1024];
        snprintf(sub, sizeof sub, "%.700s/%.200s", dir, fe->d_name);
        DIR *s = opendir(sub);
        if (!s)
            continue;
        struct dirent *me;
        while ((me = readdir(s))) {
            if (!mesh_extension(me->d_name))
                continue;
            entry e = {0};
            snprintf(e.family, sizeof e.family, "%.47s", fe->d_name);
            snprintf(e.source, sizeof e.source, "%.47s/%.200s", fe->d_name, me->d_name);
            snprintf(e.id, sizeof e.id, "%.20s/%.40s", fe->d_name, me->d_name);
            if (add_entry(out, &e)) {
                closedir(s);
                closedir(d);
                return sp_fail(err, SP_ENOMEM, "no memory for shapes");
            }
        }
        closedir(s);
    }
    closedir(d);
    qsort(out->e, (size_t)out->n, sizeof *out->e, cmp_entry);
    if (out->n == 0)
        return sp_fail(err, SP_EINVAL, "%s: no collection.json and no <family>/<mesh> files", dir);
    return 0;
}

static int list_collection(const char *dir, entry_list *out, sp_error *err)
{
    char path[1024];
    snprintf(path, sizeof path, "%.1000s/collection.json", dir);
    return access(path, R_OK) == 0 ? read_manifest(dir, out, err) : scan_folders(dir, out, err);
}

typedef struct {
    const char *collection, *templates, *out;
    uint64_t seed;
    int points, clusters, batch, limit, fresh;
} options;

static void usage(FILE *f)
{
    fprintf(f, "usage: buildmodels --collection DIR [--templates DIR] [--out FILE] [--seed S]\n"
               "                   [--points N] [--clusters K] [--batch N] [--limit N] [--fresh]\n"
               "  --points N    surface samples per shape (default 2000)\n"
               "  --clusters K  clusters per template (default 10)\n"
               "  --batch N     shapes per checkpoint (default 32)\n"
               "  --limit N     at most N shapes per family (default all)\n"
               "  --fresh       ignore a partial run and start again\n"
               "Before any fitting it checks that --out's folder is writable, that every\n"
               "shape's family is one of the templates' and that every part its mesh names\n"
               "(OBJ group, face label) is one of that family's labels\n"
               "(models/templates/families.json), after DIR/labels.json when there is one:\n"
               "{\"Back_LP\": \"back\", \"Cushion\": \"seat\", \"Screw\": null}.\n");
}

static int parse_args(int argc, char **argv, options *o)
{
    *o = (options){.templates = "models/templates", .out = "models/clusters.db", .seed = 2018,
                   .points = 2000, .clusters = SP_COLLECTION_CLUSTERS, .batch = 32};
    int bad = 0; /* a numeric value was refused (args.h said which) */
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            usage(stdout);
            exit(0);
        }
        if (!strcmp(a, "--fresh")) {
            o->fresh = 1;
            continue;
        }
        if (!v) {
            fprintf(stderr, "buildmodels: %s needs a value\n", a);
            return -1;
        }
        i++;
        if (!strcmp(a, "--collection")) o->collection = v;
        else if (!strcmp(a, "--templates")) o->templates = v;
        else if (!strcmp(a, "--out")) o->out = v;
        else if (!strcmp(a, "--seed"))
            bad |= sp_arg_u64("buildmodels", a, v, &o->seed);
        else if (!strcmp(a, "--points"))
            bad |= sp_arg_int("buildmodels", a, v, 0, INT_MAX, &o->points);
        else if (!strcmp(a, "--clusters"))
            bad |= sp_arg_int("buildmodels", a, v, 0, INT_MAX, &o->clusters);
        else if (!strcmp(a, "--batch"))
            bad |= sp_arg_int("buildmodels", a, v, 0, INT_MAX, &o->batch);
        else if (!strcmp(a, "--limit"))
            bad |= sp_arg_int("buildmodels", a, v, 0, INT_MAX, &o->limit);
        else {
            fprintf(stderr, "buildmodels: unknown option %s\n", a);
            usage(stderr);
            return -1;
        }
    }
    if (bad)
        return -1;
    if (!o->collection) {
        fprintf(stderr, "buildmodels: --collection DIR is required\n");
        return -1;
    }
    if (o->points < SP_FIT_MIN_POINTS || o->clusters < 1 || o->batch < 1 || o->limit < 0) {
        fprintf(stderr, "buildmodels: --points >= %d, --clusters >= 1, --batch >= 1, --limit >= 0\n",
                SP_FIT_MIN_POINTS);
        return -1;
    }
    return 0;
}

/* Keeps at most `limit` shapes per family, in listing order. */
static void apply_limit(entry_list *l, int limit)
{
    if (limit <= 0)
        return;
    int kept = 0;
    for (int i = 0; i < l->n; i++) {
        int same = 0;
        for (int j = 0; j < kept; j++)
            same += strcmp(l->e[j].family, l->e[i].family) == 0;
        if (same < limit)
            l->e[kept++] = l->e[i];
    }
    l->n = kept;
}

/* Before any fitting: the output's folder is there and writable (not found after an hour of
 * work). */
static int check_out(const char *out, sp_error *err)
{
    char dir[1024];
    snprintf(dir, sizeof dir, "%s", out);
    char *slash = strrchr(dir, '/');
    if (!slash)
        snprintf(dir, sizeof dir, ".");
    else if (slash == dir)
        dir[1] = '\0';
    else
        *slash = '\0';
    struct stat st;
    if (stat(dir, &st) != 0 || !S_ISDIR(st.st_mode))
        return sp_fail(err, SP_EIO, "--out %s: the folder %s does not exist (make models "
                       "MODELS=DIR creates it)", out, dir);
    if (access(dir, W_OK) != 0)
        return sp_fail(err, SP_EIO, "--out %s: the folder %s is not writable", out, dir);
    return 0;
}

/* Before any fitting: every shape's family is the catalogue's and every part its meshes
 * name is one of that family's labels (through the collection's labels.json), so a
 * collection whose OBJ groups say "Back_LP" is refused at once, naming the file and the
 * group, rather than served with labels outside the family's. */
static int check_labels(const options *o, const sp_catalogue *c, const entry_list *l,
                        sp_error *err)
{
    sp_labelmap *map = malloc(sizeof *map); /* owner: this function (28 KB) */
    if (!map)
        return sp_fail(err, SP_ENOMEM, "no memory for the label map");
    int rc = sp_labelmap_read(o->collection, map, err);
    if (!rc && map->n)
        fprintf(stderr, "buildmodels: %s/labels.json: %d part names mapped\n", o->collection,
                map->n);
    sp_progress pr;
    sp_progress_start(&pr, "check labels", l->n, 0);
    for (int i = 0; i < l->n && !rc; i++) {
        const sp_family *f = sp_catalogue_family(c, l->e[i].family);
        char path[1024];
        snprintf(path, sizeof path, "%.700s/%.300s", o->collection, l->e[i].source);
        if (!f) {
            char list[512] = "";
            for (int k = 0; k < c->n_families; k++) {
                size_t len = strlen(list);
                snprintf(list + len, sizeof list - len, "%s%s", k ? ", " : "",
                         c->families[k].name);
            }
            rc = sp_fail(err, SP_EINVAL, "%s: family \"%s\" is not one of the templates' "
                         "(%s)", path, l->e[i].family, list);
            break;
        }
        sp_mesh m;
        sp_mesh_init(&m);
        if (!(rc = sp_mesh_read(path, &m, err)))
            rc = sp_labelmap_check(map, &m, f, path, o->collection, err);
        sp_mesh_clear(&m);
        if (i % 64 == 0)
            sp_progress_update(&pr, i);
    }
    if (!rc)
        sp_progress_finish(&pr);
    free(map);
    return rc;
}

/* One shape: read, sample, fit. The seed is the shape's position, so it is fixed. */
static int fit_one(const options *o, const sp_catalogue *c, const entry *e, int index,
                   const double *const *means, const sp_cdb *db, sp_cdb_shape *out,
                   sp_error *err)
{
    char path[1024];
    snprintf(path, sizeof path, "%.700s/%.300s", o->collection, e->source);
    const sp_family *fam = sp_catalogue_family(c, e->family);
    if (!fam)
        return sp_fail(err, SP_EINVAL, "%s: family %s has no templates", e->id, e->family);
    sp_mesh m;
    sp_mesh_init(&m);
    int rc = sp_mesh_read(path, &m, err);
    if (rc)
        return rc;
    sp_samples s;
    rc = sp_sample_surface(&m, (size_t)o->points, o->seed + (uint64_t)index, &s, err);
    sp_mesh_clear(&m);
    if (rc)
        return rc;
    sp_fit_options fo;
    sp_fit_options_default(&fo);
    fo.seed = o->seed * 1000003u + (uint64_t)index;
    memset(out, 0, sizeof *out);
    snprintf(out->id, sizeof out->id, "%s", e->id);
    snprintf(out->source, sizeof out->source, "%s", e->source);
    snprintf(out->family, sizeof out->family, "%s", e->family);
    snprintf(out->type, sizeof out->type, "%s", e->type);
    snprintf(out->style, sizeof out->style, "%s", e->style);
    rc = sp_collection_fit_shape(c, fam, s.xyz, s.n, means, &fo, db, out, err);
    sp_samples_clear(&s);
    if (rc)
        sp_error_prefix(err, "%s: ", e->id);
    return rc;
}

/* A partial run is reused when it was made with the same seed and template table and
 * its shapes are the first ones of this listing. */
static int load_partial(const char *path, const sp_cdb *fresh, const entry_list *l, sp_cdb *db)
{
    sp_error err = {0};
    if (sp_cdb_read(path, db, &err) != 0)
        return 0;
    int ok = db->seed == fresh->seed && db->n_templates == fresh->n_templates &&
             db->n_shapes <= l->n;
    for (int t = 0; ok && t < db->n_templates; t++)
        ok = strcmp(db->template_names[t], fresh->template_names[t]) == 0 &&
             db->template_params[t] == fresh->template_params[t];
    for (int i = 0; ok && i < db->n_shapes; i++)
        ok = strcmp(db->shapes[i].id, l->e[i].id) == 0;
    if (!ok)
        sp_cdb_clear(db);
    return ok ? db->n_shapes : 0;
}

static int fit_batch(const options *o, const sp_catalogue *c, const entry_list *l, sp_cdb *db,
                     int start, int end, sp_error *err)
{
    /* Means over finished batches only: fixed before the batch, whatever the threads. */
    double (*store)[SP_CDB_MAX_FITS][SP_TEMPLATE_MAX_PARAMS] =
        malloc((size_t)(end - start) * sizeof *store);
    int *rcs = calloc((size_t)(end - start), sizeof *rcs);
    sp_error *errs = calloc((size_t)(end - start), sizeof *errs);
    int rc = 0;
    if (!store || !rcs || !errs) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for a batch");
        goto done;
    }
#pragma omp parallel for schedule(dynamic, 1)
    for (int i = start; i < end; i++) {
        const entry *e = &l->e[i];
        const sp_family *fam = sp_catalogue_family(c, e->family);
        const double *means[SP_CDB_MAX_FITS] = {0};
        for (int k = 0; fam && k < fam->n_templates && k < SP_CDB_MAX_FITS; k++) {
            int ti = sp_cdb_template_index(db, c->templates[fam->templates[k]].name);
            if (sp_collection_family_mean(db, e->family, ti, start, store[i - start][k]) > 0)
                means[k] = store[i - start][k];
        }
        rcs[i - start] = fit_one(o, c, e, i, means, db, &db->shapes[i], &errs[i - start]);
    }
    for (int i = start; i < end; i++)
        if (rcs[i - start]) {
            rc = sp_fail(err, rcs[i - start], "%s", errs[i - start].msg);
            break;
        }
done:
    free(store);
    free(rcs);
    free(errs);
    return rc;
}

int main(int argc, char **argv)
{
    options o;
    if (parse_args(argc, argv, &o))
        return 2;
    sp_error err = {0};
    sp_catalogue c;
    entry_list l = {0};
    sp_cdb db, fresh;
    sp_cdb_init(&db);
    sp_cdb_init(&fresh);
    int rc = 1;
    char partial[1024];
    snprintf(partial, sizeof partial, "%.1000s.partial", o.out);
    if (sp_catalogue_load(o.templates, &c, &err)) {
        fprintf(stderr, "buildmodels: %s\n", err.msg);
        return 1;
    }
    if (check_out(o.out, &err) || list_collection(o.collection, &l, &err) ||
        sp_collection_init_db(&fresh, &c, o.seed, &err))
        goto fail;
    apply_limit(&l, o.limit);
    if (check_labels(&o, &c, &l, &err))
        goto fail;
    int done = o.fresh ? 0 : load_partial(partial, &fresh, &l, &db);
    if (done == 0) {
        sp_cdb_clear(&db);
        db = fresh;
        sp_cdb_init(&fresh);
    }
    sp_cdb_shape *grown = realloc(db.shapes, (size_t)l.n * sizeof *grown);
    if (!grown) {
        sp_fail(&err, SP_ENOMEM, "no memory for %d shapes", l.n);
        goto fail;
    }
    db.shapes = grown;
    if (done)
        fprintf(stderr, "buildmodels: resuming %s: %d of %d shapes already fitted\n", partial,
                done, l.n);
    sp_progress pr;
    sp_progress_start(&pr, "fit", l.n, done);
    for (int start = done; start < l.n; start += o.batch) {
        int end = start + o.batch < l.n ? start + o.batch : l.n;
        if (fit_batch(&o, &c, &l, &db, start, end, &err))
            goto fail;
        db.n_shapes = end;
        if (sp_cdb_write(&db, partial, &err))
            goto fail;
        sp_progress_update(&pr, end);
    }
    sp_progress_finish(&pr);
    if (sp_collection_cluster(&db, &c, o.clusters, o.seed, &err) ||
        sp_cdb_write(&db, o.out, &err))
        goto fail;
    remove(partial);
    fprintf(stderr, "buildmodels: %d shapes, %d clusters -> %s\n", db.n_shapes, db.n_clusters,
            o.out);
    rc = 0;
fail:
    if (rc)
        fprintf(stderr, "buildmodels: %s\n", err.msg);
    free(l.e);
    sp_cdb_clear(&db);
    sp_cdb_clear(&fresh);
    sp_catalogue_clear(&c);
    return rc;
}
