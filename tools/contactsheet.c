/* contactsheet - one picture per family of where recovery works and where it fails: the
 * best, median and worst held-out scans by Chamfer distance, each drawn as scanparse
 * render draws a result (points by part | fitted boxes | deformed mesh) beside the true
 * shape's mesh, with the scan's figures above it.
 *
 *   contactsheet --results DIR [--out DIR] [--collection DIR] [--db FILE] [--size N]
 *
 * DIR is what `evalrecovery --results DIR` writes: DIR/<family>/<shape>/ result folders
 * with eval.json (chamfer, part IoU, alignment). The true meshes are the collection's
 * (the shape's source in the cluster database). Writes OUT/<family>.png (default
 * reports/contact) and prints one `wrote:` line per sheet. */
#include <cJSON.h>
#include <dirent.h>
#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "args.h"
#include "clusterdb.h"
#include "fileio.h"
#include "image.h"
#include "meshio.h"
#include "render.h"

typedef struct {
    char shape[SP_CDB_ID_MAX];
    double chamfer, iou;
    int aligned;
} entry;

static int by_chamfer(const void *a, const void *b)
{
    const entry *x = a, *y = b;
    if (x->chamfer != y->chamfer)
        return x->chamfer < y->chamfer ? -1 : 1;
    return strcmp(x->shape, y->shape);
}

static int by_name(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

/* The folder names in dir, sorted (caller frees each and the array). */
static char **subdirs(const char *dir, int *n)
{
    *n = 0;
    DIR *d = opendir(dir);
    if (!d)
        return NULL;
    char **names = NULL;
    int cap = 0;
    for (struct dirent *e; (e = readdir(d));) {
        if (e->d_name[0] == '.')
            continue;
        char path[4096];
        struct stat st;
        snprintf(path, sizeof path, "%s/%s", dir, e->d_name);
        if (stat(path, &st) || !S_ISDIR(st.st_mode))
            continue;
        if (*n == cap) {
            cap = cap ? 2 * cap : 32;
            char **p = realloc(names, (size_t)cap * sizeof *p);
            if (!p)
                break;
            names = p;
        }
        names[(*n)++] = strdup(e->d_name);
    }
    closedir(d);
    if (names)
        qsort(names, (size_t)*n, sizeof *names, by_name);
    return names;
}

static int read_entry(const char *dir, entry *e, sp_error *err)
{
    char path[4400];
    snprintf(path, sizeof path, "%.4200s/eval.json", dir);
    char *text = sp_read_file(path, 1 << 20, NULL, err);
    if (!text)
        return err->code;
    cJSON *o = cJSON_Parse(text);
    free(text);
    const cJSON *shape = cJSON_GetObjectItemCaseSensitive(o, "shape");
    const cJSON *ch = cJSON_GetObjectItemCaseSensitive(o, "chamfer");
    const cJSON *iou = cJSON_GetObjectItemCaseSensitive(o, "part_iou_partial");
    int ok = cJSON_IsString(shape) && cJSON_IsNumber(ch) && cJSON_IsNumber(iou);
    if (ok) {
        snprintf(e->shape, sizeof e->shape, "%s", shape->valuestring);
        e->chamfer = ch->valuedouble;
        e->iou = iou->valuedouble;
        e->aligned = cJSON_IsTrue(cJSON_GetObjectItemCaseSensitive(o, "aligned"));
    }
    cJSON_Delete(o);
    return ok ? 0 : sp_fail(err, SP_EFORMAT, "%s: needs shape, chamfer and part_iou_partial", path);
}

enum { ROW_HEAD = 18, SHEET_HEAD = 30 };

/* One row: the result's picture (title, three panels, legend) with the true mesh drawn as
 * a fourth panel from the same camera. */
static int draw_row(const char *dir, const char *truth_path, const sp_render_options *o,
                    sp_image *out, sp_error *err)
{
    sp_render_scene *s = malloc(sizeof *s), *t = malloc(sizeof *t); /* owner: this function */
    sp_image res = {0}, tru = {0};
    sp_mesh truth;
    sp_mesh_init(&truth);
    int rc = 0;
    if (!s || !t) {
        free(s);
        free(t);
        return sp_fail(err, SP_ENOMEM, "no memory for a scene");
    }
    memset(s, 0, sizeof *s);
    memset(t, 0, sizeof *t);
    if ((rc = sp_render_scene_load(dir, NULL, s, err)) || (rc = sp_mesh_read(truth_path, &truth, err)))
        goto done;
    /* the truth scene: the result's points and boxes (so the camera is the same), the true
     * mesh; label names matched to the result's */
    *t = *s;
    t->xyz = NULL;
    t->point_label = NULL;
    sp_mesh_init(&t->mesh);
    if ((rc = sp_render_scene_set_mesh(t, &truth, NULL, err)))
        goto done;
    t->xyz = s->xyz; /* borrowed for the bounds; given back before clearing t */
    t->point_label = s->point_label;
    for (size_t v = 0; v < s->mesh.n_vertices; v++) { /* same bounds as the result's */
        uint32_t idx;
        if ((rc = sp_mesh_add_vertex(&t->mesh, s->mesh.v[3 * v], s->mesh.v[3 * v + 1],
                                     s->mesh.v[3 * v + 2], &idx, err)))
            goto done;
    }
    /* t's labels are s's and then the truth's own: s's legend shows them all */
    s->n_labels = t->n_labels;
    memcpy(s->labels, t->labels, sizeof s->labels);
    if ((rc = sp_render_draw(s, o, &res, err)) || (rc = sp_render_draw(t, o, &tru, err)))
        goto done;
    static const uint8_t white[3] = {255, 255, 255}, ink[3] = {40, 40, 40};
    if ((rc = sp_image_init(out, res.w + o->panel, res.h, white, err)))
        goto done;
    sp_image_blit(out, &res, 0, 0);
    int r[4];
    sp_render_panel_rect(o, 2, r);
    sp_image panel = {0};
    if ((rc = sp_image_init(&panel, r[2], r[3], white, err)))
        goto done;
    for (int y = 0; y < r[3]; y++)
        memcpy(panel.rgb + 3 * (size_t)y * (size_t)r[2],
               tru.rgb + 3 * ((size_t)(r[1] + y) * (size_t)tru.w + (size_t)r[0]), 3 * (size_t)r[2]);
    sp_image_rect(&panel, 0, 0, r[2], 18, white);
    sp_image_text(&panel, 8, 4, 1, "truth: the scanned shape", ink);
    static const uint8_t rule[3] = {210, 210, 210};
    sp_image_rect(&panel, 0, 0, 1, r[3], rule);
    sp_image_blit(out, &panel, res.w, r[1]);
    sp_image_clear(&panel);
done:
    t->xyz = NULL; /* borrowed from s */
    t->point_label = NULL;
    sp_mesh_clear(&t->mesh);
    sp_render_scene_clear(s);
    free(s);
    free(t);
    sp_image_clear(&res);
    sp_image_clear(&tru);
    sp_mesh_clear(&truth);
    return rc;
}

/* The mesh of shape id: in the cluster database, or (a clean split) among the held-out
 * shapes of heldout.db beside it, which is where evalrecovery's shapes come from. */
static const char *truth_source(const sp_cdb *db, const sp_cdb *held, const char *id)
{
    for (int i = 0; i < db->n_shapes; i++)
        if (!strcmp(db->shapes[i].id, id))
            return db->shapes[i].source;
    for (int i = 0; i < held->n_shapes; i++)
        if (!strcmp(held->shapes[i].id, id))
            return held->shapes[i].source;
    return NULL;
}

static int family_sheet(const char *results, const char *family, const char *collection,
                        const sp_cdb *db, const sp_cdb *held, const char *out_dir, int size,
                        sp_error *err)
{
    char dir[4096];
    snprintf(dir, sizeof dir, "%s/%s", results, family);
    int n = 0;
    char **shapes = subdirs(dir, &n);
    entry *es = calloc((size_t)(n ? n : 1), sizeof *es);
    int rc = 0, m = 0;
    for (int i = 0; i < n && es && !rc; i++) {
        char d[4200];
        snprintf(d, sizeof d, "%s/%s", dir, shapes[i]);
        rc = read_entry(d, &es[m], err);
        m += rc == 0;
    }
    for (int i = 0; i < n; i++)
        free(shapes[i]);
    free(shapes);
    if (!es)
        return sp_fail(err, SP_ENOMEM, "no memory");
    if (rc || m == 0) {
        free(es);
        return rc ? rc : sp_fail(err, SP_EINVAL, "%s: no results with eval.json", dir);
    }
    qsort(es, (size_t)m, sizeof *es, by_chamfer);
    const int pick[3] = {0, m / 2, m - 1};
    static const char *const what[3] = {"best", "median", "worst"};
    sp_image rows[3] = {{0}};
    sp_render_options o;
    sp_render_options_default(&o);
    o.panel = size;
    int width = 0, height = SHEET_HEAD;
    for (int k = 0; k < 3 && !rc; k++) {
        char d[4200], truth[4400];
        snprintf(d, sizeof d, "%s/%s", dir, es[pick[k]].shape);
        const char *src = truth_source(db, held, es[pick[k]].shape);
        if (!src) {
            rc = sp_fail(err, SP_EINVAL, "%s: not in the cluster database nor heldout.db beside it",
                         es[pick[k]].shape);
            break;
        }
        snprintf(truth, sizeof truth, "%s/%s", collection, src);
        if ((rc = draw_row(d, truth, &o, &rows[k], err)))
            break;
        width = rows[k].w > width ? rows[k].w : width;
        height += ROW_HEAD + rows[k].h;
    }
    sp_image sheet = {0};
    static const uint8_t white[3] = {255, 255, 255}, ink[3] = {40, 40, 40},
                         band[3] = {236, 236, 236};
    if (!rc && !(rc = sp_image_init(&sheet, width, height, white, err))) {
        char text[256];
        snprintf(text, sizeof text, "%s: %d held-out scans, best / median / worst by chamfer",
                 family, m);
        sp_image_text(&sheet, 8, 6, 2, text, ink);
        int y = SHEET_HEAD;
        for (int k = 0; k < 3; k++) {
            const entry *e = &es[pick[k]];
            sp_image_rect(&sheet, 0, y, width, ROW_HEAD, band);
            snprintf(text, sizeof text, "%s: %s, chamfer %.5f, part iou %.1f%%, %s", what[k],
                     e->shape, e->chamfer, e->iou, e->aligned ? "aligned" : "not aligned");
            sp_image_text(&sheet, 8, y + 4, 1, text, ink);
            sp_image_blit(&sheet, &rows[k], 0, y + ROW_HEAD);
            y += ROW_HEAD + rows[k].h;
        }
        char path[4200];
        snprintf(path, sizeof path, "%s/%s.png", out_dir, family);
        if (!(rc = sp_image_write_png(&sheet, path, err)))
            printf("wrote: %s (best %s %.5f, median %s %.5f, worst %s %.5f)\n", path,
                   es[pick[0]].shape, es[pick[0]].chamfer, es[pick[1]].shape, es[pick[1]].chamfer,
                   es[pick[2]].shape, es[pick[2]].chamfer);
    }
    sp_image_clear(&sheet);
    for (int k = 0; k < 3; k++)
        sp_image_clear(&rows[k]);
    free(es);
    return rc;
}

int main(int argc, char **argv)
{
    const char *results = NULL, *out = "reports/contact", *collection = "build/collection",
               *db_path = "models/clusters.db";
    int size = 220;
    int bad = 0; /* a numeric value was refused (args.h said which) */
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *v = i + 1 < argc ? argv[i + 1] : NULL;
        if (!strcmp(a, "--help")) {
            printf("usage: contactsheet --results DIR [--out DIR] [--collection DIR] [--db FILE]\n"
                   "                    [--size N]\n"
                   "Per family of DIR (evalrecovery --results): the best, median and worst\n"
                   "scans by chamfer, as OUT/<family>.png (default reports/contact).\n");
            return 0;
        }
        if (!v) {
            fprintf(stderr, "contactsheet: %s needs a value\n", a);
            return 2;
        }
        i++;
        if (!strcmp(a, "--results")) results = v;
        else if (!strcmp(a, "--out")) out = v;
        else if (!strcmp(a, "--collection")) collection = v;
        else if (!strcmp(a, "--db")) db_path = v;
        else if (!strcmp(a, "--size"))
            bad |= sp_arg_int("contactsheet", a, v, 0, INT_MAX, &size);
        else {
            fprintf(stderr, "contactsheet: unknown option %s\n", a);
            return 2;
        }
    }
    if (bad)
        return 2;
    if (!results) {
        fprintf(stderr, "contactsheet: --results DIR is needed (see --help)\n");
        return 2;
    }
    if (size < 64 || size > 1024) {
        fprintf(stderr, "contactsheet: --size %d: 64 .. 1024\n", size);
        return 2;
    }
    sp_error err = {0};
    sp_cdb db, held;
    sp_cdb_init(&held);
    if (sp_cdb_read(db_path, &db, &err)) {
        fprintf(stderr, "contactsheet: %s\n", err.msg);
        return 1;
    }
    char held_path[1200];
    const char *slash = strrchr(db_path, '/');
    snprintf(held_path, sizeof held_path, "%.*sheldout.db",
             slash ? (int)(slash - db_path + 1) : 0, db_path);
    if (access(held_path, F_OK) == 0 && sp_cdb_read(held_path, &held, &err)) {
        fprintf(stderr, "contactsheet: %s\n", err.msg);
        sp_cdb_clear(&db);
        return 1;
    }
    if (mkdir(out, 0755) && errno != EEXIST) {
        fprintf(stderr, "contactsheet: %s: %s\n", out, strerror(errno));
        sp_cdb_clear(&held);
        sp_cdb_clear(&db);
        return 1;
    }
    int n = 0, rc = 0;
    char **fams = subdirs(results, &n);
    if (!fams || n == 0) {
        fprintf(stderr, "contactsheet: %s: no family folders (run evalrecovery --results)\n",
                results);
        rc = 1;
    }
    for (int i = 0; i < n; i++) {
        if (!rc && family_sheet(results, fams[i], collection, &db, &held, out, size, &err)) {
            fprintf(stderr, "contactsheet: %s: %s\n", fams[i], err.msg);
            rc = 1;
        }
        free(fams[i]);
    }
    free(fams);
    sp_cdb_clear(&held);
    sp_cdb_clear(&db);
    return rc;
}
