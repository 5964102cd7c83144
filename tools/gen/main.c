/* main.c - scanparse-gen: writes the procedural shape collection (DESIGN.md section 5).
 *
 *   scanparse-gen [--out DIR] [--per-family N] [--families a,b,...] [--seed S]
 *                 [--format obj|ply] [--contact-sheet FILE.png] [--sheet-columns N]
 *                 [--sheet-tile PX] [--list-styles]
 *
 * writes DIR/<family>/<family>_<index>.<ext> (part labels as OBJ groups or PLY face
 * labels, core/io/meshio) and DIR/collection.json, one entry per shape. A shape depends only
 * on (family, index, seed): the same whatever --per-family or --families say. Shapes are
 * built and written in parallel (OpenMP); collection.json lists them in family, then index
 * order. */
#include <cJSON.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>

#include "gen.h"
#include "meshio.h"
#include "progress.h"
#include "sheet.h"

#define MAX_PER_FAMILY 20000 /* 200,000 shapes: records and collection.json stay in memory */
#define MAX_SEED 9007199254740991ULL /* 2^53 - 1: exact as a JSON number */

typedef struct {
    const char *out;
    int per_family;
    int families[16];
    int n_families;
    uint64_t seed;
    const char *format;
    const char *sheet;
    int sheet_columns, sheet_tile;
    int list_styles;
} options;

/* What became of one shape. */
typedef struct {
    sp_gen_info info;
    size_t n_vertices, n_faces;
    uint32_t label_faces[SP_MESH_MAX_LABELS];
    float size[3];
    int closed;
    int rc;
    char msg[256];
} shape_rec;

static void usage(FILE *f)
{
    fprintf(f,
            "usage: scanparse-gen [options]\n"
            "Writes the procedural shape collection: labelled meshes of the ten families\n"
            "in metres (+Y up, front +Z, on y = 0) and DIR/collection.json.\n"
            "\n"
            "  --out DIR             output folder (default build/collection)\n"
            "  --per-family N        shapes per family, 1..%d (default 200)\n"
            "  --families a,b,...    families to generate (default all: ",
            MAX_PER_FAMILY);
    for (int i = 0; i < sp_gen_family_count(); i++)
        fprintf(f, "%s%s", i ? "," : "", sp_gen_family_name(i));
    fprintf(f, ")\n"
               "  --seed S              collection seed, 0..2^53-1 (default 2018)\n"
               "  --format obj|ply      mesh format (default obj; ply is binary)\n"
               "  --contact-sheet F.png also render the first shapes of each family\n"
               "  --sheet-columns N     shapes per sheet row, 1..64 (default 8)\n"
               "  --sheet-tile PX       tile size in pixels, 32..1024 (default 96)\n"
               "  --list-styles         print every family's styles and exit\n"
               "  -h, --help            this text\n");
}

/* Parses a whole decimal number in [lo, hi]; returns 0 on success. */
static int parse_u64(const char *s, uint64_t lo, uint64_t hi, uint64_t *out)
{
    if (!s || !*s || *s == '-' || *s == '+')
        return -1;
    char *end;
    errno = 0;
    unsigned long long v = strtoull(s, &end, 10);
    if (errno || *end || v < lo || v > hi)
        return -1;
    *out = v;
    return 0;
}

static int parse_families(const char *list, options *o)
{
    o->n_families = 0;
    const char *p = list;
    while (1) {
        const char *comma = strchr(p, ',');
        size_t n = comma ? (size_t)(comma - p) : strlen(p);
        char name[SP_GEN_NAME_MAX];
        if (n == 0 || n >= sizeof name) {
            fprintf(stderr, "scanparse-gen: --families: empty or overlong name in \"%s\"\n", list);
            return -1;
        }
        memcpy(name, p, n);
        name[n] = '\0';
        int f = sp_gen_family_find(name);
        if (f < 0) {
            fprintf(stderr, "scanparse-gen: --families: no family \"%s\" (families:", name);
            for (int i = 0; i < sp_gen_family_count(); i++)
                fprintf(stderr, " %s", sp_gen_family_name(i));
            fprintf(stderr, ")\n");
            return -1;
        }
        for (int i = 0; i < o->n_families; i++)
            if (o->families[i] == f) {
                fprintf(stderr, "scanparse-gen: --families: \"%s\" named twice\n", name);
                return -1;
            }
        o->families[o->n_families++] = f;
        if (!comma)
            return 0;
        p = comma + 1;
    }
}

static int parse_args(int argc, char **argv, options *o)
{
    *o = (options){.out = "build/collection",
                   .per_family = 200,
                   .seed = 2018, /* the Makefile's SEED */
                   .format = "obj",
                   .sheet_columns = 8,
                   .sheet_tile = 96};
    for (int i = 0; i < sp_gen_family_count(); i++)
        o->families[o->n_families++] = i;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i], *val = NULL;
        char name[32];
        const char *eq = strchr(a, '=');
        if (strncmp(a, "--", 2) == 0 && eq && (size_t)(eq - a) < sizeof name) {
            memcpy(name, a, (size_t)(eq - a));
            name[eq - a] = '\0';
            val = eq + 1;
        } else {
            snprintf(name, sizeof name, "%s", a);
        }
        if (!strcmp(name, "-h") || !strcmp(name, "--help")) {
            usage(stdout);
            exit(0);
        }
        if (!strcmp(name, "--list-styles")) {
            o->list_styles = 1;
            continue;
        }
        static const char *const takes_value[] = {
            "--out",    "--per-family",    "--families",      "--seed",
            "--format", "--contact-sheet", "--sheet-columns", "--sheet-tile"};
        int known = 0;
        for (size_t k = 0; k < sizeof takes_value / sizeof *takes_value; k++)
            known |= !strcmp(name, takes_value[k]);
        if (!known) {
            fprintf(stderr, "scanparse-gen: unknown option \"%s\" (see --help)\n", a);
            return -1;
        }
        if (!val) {
            if (i + 1 >= argc) {
                fprintf(stderr, "scanparse-gen: %s needs a value\n", name);
                return -1;
            }
            val = argv[++i];
        }
        uint64_t v;
        if (!strcmp(name, "--out")) {
            if (!*val) {
                fprintf(stderr, "scanparse-gen: --out: empty folder name\n");
                return -1;
            }
            o->out = val;
        } else if (!strcmp(name, "--per-family")) {
            if (parse_u64(val, 1, MAX_PER_FAMILY, &v)) {
                fprintf(stderr,
                        "scanparse-gen: --per-family: \"%s\" is not a whole number "
                        "from 1 to %d\n",
                        val, MAX_PER_FAMILY);
                return -1;
            }
            o->per_family = (int)v;
        } else if (!strcmp(name, "--families")) {
            if (parse_families(val, o))
                return -1;
        } else if (!strcmp(name, "--seed")) {
            if (parse_u64(val, 0, MAX_SEED, &v)) {
                fprintf(stderr,
                        "scanparse-gen: --seed: \"%s\" is not a whole number from 0 "
                        "to %llu\n",
                        val, (unsigned long long)MAX_SEED);
                return -1;
            }
            o->seed = v;
        } else if (!strcmp(name, "--format")) {
            if (strcmp(val, "obj") && strcmp(val, "ply")) {
                fprintf(stderr, "scanparse-gen: --format: \"%s\" is neither obj nor ply\n", val);
                return -1;
            }
            o->format = val;
        } else if (!strcmp(name, "--contact-sheet")) {
            size_t n = strlen(val);
            if (n < 5 || strcmp(val + n - 4, ".png")) {
                fprintf(stderr,
                        "scanparse-gen: --contact-sheet: \"%s\" does not end in "
                        ".png\n",
                        val);
                return -1;
            }
            o->sheet = val;
        } else if (!strcmp(name, "--sheet-columns")) {
            if (parse_u64(val, 1, 64, &v)) {
                fprintf(stderr, "scanparse-gen: --sheet-columns: \"%s\" is not from 1 to 64\n",
                        val);
                return -1;
            }
            o->sheet_columns = (int)v;
        } else {
            if (parse_u64(val, 32, 1024, &v)) {
                fprintf(stderr, "scanparse-gen: --sheet-tile: \"%s\" is not from 32 to 1024\n",
                        val);
                return -1;
            }
            o->sheet_tile = (int)v;
        }
    }
    return 0;
}

static void list_styles(void)
{
    printf("%-9s %-18s %-20s %-6s %s\n", "family", "style", "type", "share", "exact");
    for (int f = 0; f < sp_gen_family_count(); f++)
        for (int i = 0; i < sp_gen_style_count(f); i++) {
            const sp_gen_style *s = sp_gen_style_at(f, i);
            const char *mirror = sp_gen_style_mirror(f, i);
            printf("%-9s %-18s %-20s %5.0f%% %s  %s%s%s\n", sp_gen_family_name(f), s->name,
                   s->structure, 100 * s->weight, s->exact ? "yes" : "no ", s->note,
                   mirror ? "; mirrored: " : "", mirror ? mirror : "");
        }
}

/* mkdir -p: every missing folder along path. */
static int make_dirs(const char *path)
{
    char buf[4096];
    size_t n = strlen(path);
    if (n >= sizeof buf) {
        fprintf(stderr, "scanparse-gen: %s: path too long\n", path);
        return -1;
    }
    memcpy(buf, path, n + 1);
    for (size_t i = 1; i <= n; i++) {
        if (buf[i] != '/' && buf[i] != '\0')
            continue;
        char c = buf[i];
        buf[i] = '\0';
        struct stat st;
        if (mkdir(buf, 0777) != 0 &&
            (errno != EEXIST || stat(buf, &st) != 0 || !S_ISDIR(st.st_mode))) {
            fprintf(stderr, "scanparse-gen: cannot create folder %s: %s\n", buf,
                    errno == EEXIST ? "a file is in the way" : strerror(errno));
            return -1;
        }
        buf[i] = c;
    }
    return 0;
}

typedef struct {
    uint64_t key; /* smaller vertex index in the high half */
    int dir; /* +1 when the face runs from the smaller index to the larger */
} edge;

static int cmp_edge(const void *a, const void *b)
{
    const edge *x = a, *y = b;
    return (x->key > y->key) - (x->key < y->key);
}

/* Closed and consistently wound: every edge used by exactly two faces, once each way. */
static int is_closed(const sp_mesh *m)
{
    size_t n = 3 * m->n_faces;
    edge *e = malloc(n * sizeof *e);
    if (!e)
        return -1;
    for (size_t f = 0; f < m->n_faces; f++)
        for (int k = 0; k < 3; k++) {
            uint32_t a = m->f[3 * f + k], b = m->f[3 * f + (k + 1) % 3];
            e[3 * f + k].key = a < b ? (uint64_t)a << 32 | b : (uint64_t)b << 32 | a;
            e[3 * f + k].dir = a < b ? 1 : -1;
        }
    qsort(e, n, sizeof *e, cmp_edge);
    int ok = 1;
    for (size_t i = 0; i < n && ok;) {
        size_t j = i;
        int sum = 0;
        for (; j < n && e[j].key == e[i].key; j++)
            sum += e[j].dir;
        ok = j - i == 2 && sum == 0;
        i = j;
    }
    free(e);
    return ok;
}

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void build_one(const options *o, int fam, int index, shape_rec *r)
{
    sp_error err = {0};
    sp_mesh m;
    memset(r, 0, sizeof *r);
    r->rc = sp_gen_shape(fam, index, o->seed, NULL, &m, &r->info, &err);
    if (r->rc == 0) {
        char path[4096];
        const char *name = sp_gen_family_name(fam);
        snprintf(path, sizeof path, "%s/%s/%s_%04d.%s", o->out, name, name, index, o->format);
        r->rc = sp_mesh_write(path, &m, &err);
    }
    if (r->rc) {
        snprintf(r->msg, sizeof r->msg, "%s", err.msg);
        sp_mesh_clear(&m);
        return;
    }
    r->n_vertices = m.n_vertices;
    r->n_faces = m.n_faces;
    for (size_t f = 0; f < m.n_faces; f++)
        r->label_faces[m.face_label[f]]++;
    sp_bounds b = sp_mesh_bounds(&m);
    for (int k = 0; k < 3; k++)
        r->size[k] = b.hi[k] - b.lo[k];
    r->closed = is_closed(&m) == 1;
    sp_mesh_clear(&m);
}

static cJSON *shape_json(const options *o, int fam, const shape_rec *r)
{
    const char *name = sp_gen_family_name(fam);
    const char *const *labels;
    int n_labels = sp_gen_family_labels(fam, &labels);
    char id[64], file[128];
    snprintf(id, sizeof id, "%s_%04d", name, r->info.index);
    snprintf(file, sizeof file, "%s/%s.%s", name, id, o->format);
    cJSON *j = cJSON_CreateObject();
    cJSON_AddStringToObject(j, "id", id);
    cJSON_AddStringToObject(j, "family", name);
    cJSON_AddNumberToObject(j, "index", r->info.index);
    cJSON_AddStringToObject(j, "type", r->info.structure); /* as tools/buildmodels reads it */
    cJSON_AddStringToObject(j, "style", r->info.style);
    cJSON_AddBoolToObject(j, "exact", r->info.exact);
    cJSON_AddStringToObject(j, "file", file);
    cJSON_AddNumberToObject(j, "vertices", (double)r->n_vertices);
    cJSON_AddNumberToObject(j, "faces", (double)r->n_faces);
    cJSON_AddNumberToObject(j, "seed", (double)o->seed);
    double size[3];
    for (int k = 0; k < 3; k++) /* millimetres are plenty, and keep the file readable */
        size[k] = round(1000.0 * r->size[k]) / 1000.0;
    cJSON_AddItemToObject(j, "size", cJSON_CreateDoubleArray(size, 3));
    cJSON *lf = cJSON_AddObjectToObject(j, "label_faces");
    for (int k = 0; k < n_labels; k++)
        if (r->label_faces[k])
            cJSON_AddNumberToObject(lf, labels[k], (double)r->label_faces[k]);
    cJSON_AddBoolToObject(j, "closed", r->closed);
    return j;
}

static int write_index(const options *o, const shape_rec *recs, int n_recs)
{
    cJSON *root = cJSON_CreateObject();
    cJSON_AddStringToObject(root, "generator", "scanparse-gen");
    cJSON_AddNumberToObject(root, "version", 1);
    cJSON_AddNumberToObject(root, "seed", (double)o->seed);
    cJSON_AddNumberToObject(root, "per_family", o->per_family);
    cJSON_AddStringToObject(root, "format", o->format);
    cJSON_AddStringToObject(root, "units", "metres; +Y up, front +Z, on y = 0, centred in x and z");
    cJSON *fams = cJSON_AddArrayToObject(root, "families");
    for (int i = 0; i < o->n_families; i++) {
        int f = o->families[i];
        cJSON *fj = cJSON_CreateObject();
        cJSON_AddStringToObject(fj, "name", sp_gen_family_name(f));
        const char *const *labels;
        int n = sp_gen_family_labels(f, &labels);
        cJSON_AddItemToObject(fj, "labels", cJSON_CreateStringArray(labels, n));
        cJSON *st = cJSON_AddArrayToObject(fj, "styles");
        for (int k = 0; k < sp_gen_style_count(f); k++) {
            const sp_gen_style *s = sp_gen_style_at(f, k);
            cJSON *sj = cJSON_CreateObject();
            cJSON_AddStringToObject(sj, "name", s->name);
            cJSON_AddStringToObject(sj, "type", s->structure);
            cJSON_AddBoolToObject(sj, "exact", s->exact);
            cJSON_AddNumberToObject(sj, "share", s->weight);
            cJSON_AddStringToObject(sj, "note", s->note);
            if (sp_gen_style_mirror(f, k))
                cJSON_AddStringToObject(sj, "mirror_type", sp_gen_style_mirror(f, k));
            cJSON_AddItemToArray(st, sj);
        }
        cJSON_AddItemToArray(fams, fj);
    }
    cJSON *shapes = cJSON_AddArrayToObject(root, "shapes");
    for (int i = 0; i < n_recs; i++)
        cJSON_AddItemToArray(shapes, shape_json(o, o->families[i / o->per_family], &recs[i]));
    char *text = cJSON_Print(root);
    cJSON_Delete(root);
    if (!text) {
        fprintf(stderr, "scanparse-gen: no memory for collection.json\n");
        return -1;
    }
    char path[4096], tmp[4200];
    snprintf(path, sizeof path, "%s/collection.json", o->out);
    snprintf(tmp, sizeof tmp, "%s.tmp", path);
    FILE *f = fopen(tmp, "w");
    int ok = f && fputs(text, f) >= 0 && fputc('\n', f) != EOF;
    if (f && fclose(f) != 0)
        ok = 0;
    free(text);
    if (!ok || rename(tmp, path) != 0) {
        fprintf(stderr, "scanparse-gen: cannot write %s: %s\n", path, strerror(errno));
        remove(tmp);
        return -1;
    }
    return 0;
}

int main(int argc, char **argv)
{
    options o;
    if (parse_args(argc, argv, &o))
        return 2;
    if (o.list_styles) {
        list_styles();
        return 0;
    }
    if (make_dirs(o.out))
        return 1;
    for (int i = 0; i < o.n_families; i++) {
        char dir[4096];
        snprintf(dir, sizeof dir, "%s/%s", o.out, sp_gen_family_name(o.families[i]));
        if (make_dirs(dir))
            return 1;
    }
    int n = o.n_families * o.per_family;
    shape_rec *recs = calloc((size_t)n, sizeof *recs);
    if (!recs) {
        fprintf(stderr, "scanparse-gen: no memory for %d shape records\n", n);
        return 1;
    }
    double t0 = now();
    sp_progress prog;
    sp_progress_start(&prog, "shapes", n, 0);
    long done = 0;
#pragma omp parallel for schedule(dynamic, 2)
    for (int i = 0; i < n; i++) {
        build_one(&o, o.families[i / o.per_family], i % o.per_family, &recs[i]);
#pragma omp critical(progress)
        sp_progress_update(&prog, ++done);
    }
    sp_progress_finish(&prog);
    double t_gen = now() - t0;
    size_t nv = 0, nf = 0;
    int failed = 0, open = 0;
    for (int i = 0; i < n; i++) {
        if (recs[i].rc) {
            if (failed++ < 5)
                fprintf(stderr, "scanparse-gen: %s %d: %s\n",
                        sp_gen_family_name(o.families[i / o.per_family]), i % o.per_family,
                        recs[i].msg);
            continue;
        }
        nv += recs[i].n_vertices;
        nf += recs[i].n_faces;
        open += !recs[i].closed;
    }
    if (failed) {
        fprintf(stderr, "scanparse-gen: %d of %d shapes failed; collection.json not written\n",
                failed, n);
        free(recs);
        return 1;
    }
    int rc = write_index(&o, recs, n);
    free(recs);
    if (rc)
        return 1;
    fprintf(stderr,
            "scanparse-gen: %d shapes (%zu vertices, %zu faces) in %s in %.2f s, "
            "%.0f shapes/s%s\n",
            n, nv, nf, o.out, t_gen, n / (t_gen > 1e-9 ? t_gen : 1e-9),
            open ? " (some not closed: see collection.json)" : "");
    if (o.sheet) {
        sp_error err = {0};
        char dir[4096];
        snprintf(dir, sizeof dir, "%s", o.sheet);
        char *slash = strrchr(dir, '/');
        if (slash && slash != dir) {
            *slash = '\0';
            if (make_dirs(dir))
                return 1;
        }
        int cols = o.sheet_columns < o.per_family ? o.sheet_columns : o.per_family;
        if (sp_gen_sheet_write(o.sheet, o.families, o.n_families, cols, o.sheet_tile, o.seed,
                               &err)) {
            fprintf(stderr, "scanparse-gen: contact sheet: %s\n", err.msg);
            return 1;
        }
        fprintf(stderr, "scanparse-gen: contact sheet %s (%d x %d shapes)\n", o.sheet, o.n_families,
                cols);
    }
    return 0;
}
