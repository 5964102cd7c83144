/* buildmodels - organises a shape collection by templates (the first half of `make
 * models`): every template of each shape's family fitted to surface samples of the shape
 * (four starts, one of them the family mean), the best template selected, then the
 * shapes of each template clustered by k-means++ (10 per template, or one per M of its
 * shapes with --cluster-members M) into the cluster database.
 *
 *   buildmodels --collection DIR [--templates DIR] [--out FILE] [--held-out FILE]
 *               [--seed S] [--points N] [--clusters K] [--cluster-members M]
 *               [--batch N] [--limit N] [--bootstrap B] [--no-split] [--zero-seconds] [--fresh]
 *               [--shard I/N | --merge SHARD...]
 *
 * DIR holds collection.json (as the generator writes it) or, for a user's own
 * collection, one sub-folder per family of OBJ/OFF/PLY meshes in the canonical frame.
 *
 * The split: shapes that tools/lib/dataset.c's rule holds out for evaluation (about a fifth,
 * by a hash of the id) never enter the cluster database: they are fitted into FILE of
 * --held-out (default heldout.db beside --out) with the same starts, so the evaluators know
 * their true structure, but they are no cluster's member, no start's mean and never
 * retrieved. Both files carry metadata (JSON, core/collection/clusterdb.h) naming the rule, the ratio,
 * the held-out count and a digest of the held-out ids, so `make eval` can refuse a
 * database that holds its test shapes. --no-split puts every shape in the database (the
 * metadata then says so, and the evaluators call such models contaminated).
 *
 * The family means: per family, the first B training shapes (--bootstrap, default 16, in
 * listing order) are fitted without a mean start; every other shape gets the mean of their
 * best fits (per template) as its extra start. So every shape's fit depends only on the
 * shape, the seed and those B, never on thread count, batch or shard.
 *
 * Shards: --shard I/N (0 <= I < N) fits the bootstrap shapes and the I-th of N contiguous
 * parts of the others, and writes them, unclustered, to FILE of --out (default
 * OUT.shard-I-of-N); --merge SHARD... (all N of them, any order, with the same --collection,
 * --limit, --seed and settings) checks that they belong together and agree on the
 * bootstrap, and writes the database and the held-out file a single run would: byte for
 * byte, given --zero-seconds (a fit's seconds are a measurement, not a result: without it
 * two single runs differ there too). tools/buildmodels-slurm.sbatch and the README run
 * shards with Slurm or GNU parallel.
 *
 * Shapes are fitted in batches; after each batch the work so far is written to
 * FILE.partial, and a run that finds it (same seed, templates, collection, shard and
 * settings) continues from there, so an interrupted build resumes where it stopped. */
#include <cJSON.h>
#include <limits.h>
#include <math.h>
#include <omp.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "args.h"
#include "clusterdb.h"
#include "collection.h"
#include "datadir.h"
#include "fileio.h"
#include "labelmap.h"
#include "mesh.h"
#include "meshio.h"
#include "dataset.h"
#include "progress.h"
#include "sample.h"
#include "shapelist.h"


typedef struct {
    const char *collection, *templates, *out, *held_out;
    const char *sizes;         /* NULL: the default models folder's sizes.json, if any */
    uint64_t seed;
    int points, clusters, cluster_members, batch, limit, fresh, bootstrap, split, zero_seconds;
    int check_only;            /* --check: stop after the checks */
    int shard_i, shard_n;      /* shard_n 0: not a shard run */
    const char **merge;        /* shard files (argv), n_merge of them; NULL: no merge */
    int n_merge;
    char out_buf[1100], held_buf[1100];
} options;

static void usage(FILE *f)
{
    fprintf(f, "usage: buildmodels --collection DIR [--templates DIR] [--out FILE] [--held-out FILE]\n"
               "                   [--seed S] [--points N] [--clusters K] [--cluster-members M]\n"
               "                   [--batch N] [--limit N] [--bootstrap B] [--no-split] [--zero-seconds] [--fresh]\n"
               "                   [--sizes FILE] [--check] [--shard I/N | --merge SHARD...]\n"
               "  --points N      surface samples per shape (default 2000)\n"
               "  --clusters K    clusters per template at most (default 10)\n"
               "  --cluster-members M  a template gets one cluster per M of its shapes\n"
               "                  (rounded, at least one, at most K); default 0: K for every\n"
               "                  template, the paper's rule and the shipped models'\n"
               "  --batch N       shapes per checkpoint (default 32)\n"
               "  --limit N       at most N shapes per family (default all)\n"
               "  --held-out FILE the held-out shapes' fits (default heldout.db beside --out)\n"
               "  --bootstrap B   shapes per family fitted first, whose means start the rest (16)\n"
               "  --no-split      every shape in the database, none held out (contaminated)\n"
               "  --zero-seconds  write 0 for every fit's seconds (byte-comparable builds)\n"
               "  --fresh         ignore a partial run and start again\n"
               "  --sizes FILE    the families' real size ranges (default: sizes.json of the\n"
               "                  default models folder, models/ in a checkout)\n"
               "  --check         run the checks below, then stop (nothing is fitted)\n"
               "  --shard I/N     fit the I-th of N parts only, into --out (OUT.shard-I-of-N)\n"
               "  --merge SHARD.. join the N shard files into --out and --held-out\n"
               "Before any fitting it checks that --out's folder is writable, that every\n"
               "shape's family is one of the templates' and that every part its mesh names\n"
               "(OBJ group, face label) is one of that family's labels\n"
               "(models/templates/families.json), after DIR/labels.json when there is one:\n"
               "{\"Back_LP\": \"back\", \"Cushion\": \"seat\", \"Screw\": null}.\n"
               "It warns (and goes on) when a family's meshes are not in the canonical frame\n"
               "(metres, +Y up, front +Z): their median bounding-box diagonal outside the\n"
               "family's range (--sizes), or their proportions those of the family's\n"
               "templates lying along other axes; `scanparse-models convert` fixes either.\n");
}

static int parse_args(int argc, char **argv, options *o)
{
    *o = (options){.templates = "models/templates", .out = NULL, .seed = 2018, .points = 2000,
                   .clusters = SP_COLLECTION_CLUSTERS,
                   .cluster_members = 0, .batch = 32, .bootstrap = 16, .split = 1};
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
        if (!strcmp(a, "--no-split")) {
            o->split = 0;
            continue;
        }
        if (!strcmp(a, "--zero-seconds")) {
            o->zero_seconds = 1;
            continue;
        }
        if (!strcmp(a, "--check")) {
            o->check_only = 1;
            continue;
        }
        if (!strcmp(a, "--merge")) {
            o->merge = (const char **)(argv + i + 1);
            while (i + 1 < argc && argv[i + 1][0] != '-') {
                i++;
                o->n_merge++;
            }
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
        else if (!strcmp(a, "--held-out")) o->held_out = v;
        else if (!strcmp(a, "--sizes")) o->sizes = v;
        else if (!strcmp(a, "--seed"))
            bad |= sp_arg_u64("buildmodels", a, v, &o->seed);
        else if (!strcmp(a, "--points"))
            bad |= sp_arg_int("buildmodels", a, v, 0, INT_MAX, &o->points);
        else if (!strcmp(a, "--clusters"))
            bad |= sp_arg_int("buildmodels", a, v, 0, INT_MAX, &o->clusters);
        else if (!strcmp(a, "--cluster-members"))
            bad |= sp_arg_int("buildmodels", a, v, 0, INT_MAX, &o->cluster_members);
        else if (!strcmp(a, "--batch"))
            bad |= sp_arg_int("buildmodels", a, v, 0, INT_MAX, &o->batch);
        else if (!strcmp(a, "--limit"))
            bad |= sp_arg_int("buildmodels", a, v, 0, INT_MAX, &o->limit);
        else if (!strcmp(a, "--bootstrap"))
            bad |= sp_arg_int("buildmodels", a, v, 0, INT_MAX, &o->bootstrap);
        else if (!strcmp(a, "--shard")) {
            char *end;
            o->shard_i = (int)strtol(v, &end, 10);
            o->shard_n = *end == '/' ? (int)strtol(end + 1, &end, 10) : 0;
            if (*end || o->shard_n < 1 || o->shard_i < 0 || o->shard_i >= o->shard_n) {
                fprintf(stderr, "buildmodels: --shard I/N with 0 <= I < N, not %s\n", v);
                return -1;
            }
        } else {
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
    if (o->points < SP_FIT_MIN_POINTS || o->clusters < 1 || o->batch < 1 || o->limit < 0 ||
        o->bootstrap < 1) {
        fprintf(stderr, "buildmodels: --points >= %d, --clusters >= 1, --batch >= 1, "
                "--limit >= 0, --bootstrap >= 1\n", SP_FIT_MIN_POINTS);
        return -1;
    }
    if (o->merge && (o->shard_n || o->n_merge == 0)) {
        fprintf(stderr, "buildmodels: --merge takes one or more shard files, and no --shard\n");
        return -1;
    }
    if (!o->out) {
        if (o->shard_n)
            snprintf(o->out_buf, sizeof o->out_buf, "models/clusters.db.shard-%d-of-%d",
                     o->shard_i, o->shard_n);
        else
            snprintf(o->out_buf, sizeof o->out_buf, "models/clusters.db");
        o->out = o->out_buf;
    }
    if (!o->held_out) {
        const char *slash = strrchr(o->out, '/');
        int dir = slash ? (int)(slash - o->out) + 1 : 0;
        snprintf(o->held_buf, sizeof o->held_buf, "%.*sheldout.db", dir, o->out);
        o->held_out = o->held_buf;
    }
    return 0;
}

/* Keeps at most `limit` shapes per family, in listing order. */
static void apply_limit(sp_shape_list *l, int limit)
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

static const char *unit_words(const char *unit)
{
    return !strcmp(unit, "mm") ? "millimetres" : !strcmp(unit, "cm") ? "centimetres" : "inches";
}

/* The family's range from --sizes (or the default models folder's sizes.json): 0 and a
 * note when the default is absent, so the sizes are not judged; an error when a named
 * file is absent or malformed. */
static int read_sizes(const options *o, const sp_catalogue *c, double *lo, double *hi,
                      char *path, size_t cap, sp_error *err)
{
    if (o->sizes)
        snprintf(path, cap, "%s", o->sizes);
    else {
        char dir[1024];
        sp_datadir_models(dir, sizeof dir);
        snprintf(path, cap, "%.1000s/sizes.json", dir);
        if (access(path, R_OK) != 0) {
            fprintf(stderr, "buildmodels: no %s: the meshes' sizes are not checked "
                    "(--sizes FILE names one)\n", path);
            for (int f = 0; f < c->n_families; f++)
                lo[f] = hi[f] = 0;
            return 0;
        }
    }
    return sp_sizes_read(path, c, lo, hi, err);
}

/* Warns, per family, when its meshes are not in metres or not +Y up and front +Z (core's
 * sp_collection_judge), naming the collection, the family, an example file, what was
 * measured, what was expected and the command that converts them. Never fails the build:
 * a family of unusual objects may be right where the measure is not. */
static int warn_frame(const options *o, const sp_catalogue *c, const sp_shape_list *l,
                      const float *extents, sp_error *err)
{
    double lo[SP_CATALOGUE_MAX_FAMILIES], hi[SP_CATALOGUE_MAX_FAMILIES];
    char sizes[1100];
    int rc = read_sizes(o, c, lo, hi, sizes, sizeof sizes, err);
    float *mine = malloc(((size_t)l->n + 1) * 3 * sizeof *mine); /* owner: this function */
    if (!rc && !mine)
        rc = sp_fail(err, SP_ENOMEM, "no memory for %d shapes' sizes", l->n);
    static const char axis[] = "xyz";
    for (int f = 0; !rc && f < c->n_families; f++) {
        const sp_family *fam = &c->families[f];
        int n = 0, first = -1, outside = -1; /* the example named: the first outside */
        for (int i = 0; i < l->n; i++) {
            if (strcmp(l->e[i].family, fam->name))
                continue;
            const float *e = extents + 3 * (size_t)i;
            double d = sqrt((double)e[0] * e[0] + (double)e[1] * e[1] + (double)e[2] * e[2]);
            if (first < 0)
                first = i;
            if (outside < 0 && lo[f] > 0 && (d < lo[f] || d > hi[f]))
                outside = i;
            memcpy(mine + 3 * (size_t)n++, e, 3 * sizeof *e);
        }
        if (n == 0)
            continue;
        int example = outside >= 0 ? outside : first;
        sp_collection_verdict v;
        if ((rc = sp_collection_judge(c, fam, lo[f], hi[f], mine, n, &v, err)))
            break;
        char where[1400];
        snprintf(where, sizeof where, "%.600s (family %s, %d shape%s, e.g. %.600s/%.150s)",
                 o->collection, fam->name, n, n == 1 ? "" : "s", o->collection,
                 l->e[example].source);
        if (!v.unit || strcmp(v.unit, "m"))
            fprintf(stderr, "buildmodels: warning: %s: the meshes' median bounding-box "
                    "diagonal is %.4g (%d of %d outside the range), where a %s measures "
                    "%.2f .. %.2f m (%s): %s%s%s. The collection must be in metres: "
                    "convert it with `scanparse-models convert %s OUT --units %s` and build "
                    "from OUT.\n", where, v.diagonal, v.n_outside, n, fam->name, lo[f], hi[f],
                    sizes, v.unit ? "they look like " : "no common unit (cm, mm, in) brings "
                    "them into it", v.unit ? unit_words(v.unit) : "", v.unit ? "" : "; check "
                    "their scale", o->collection, v.unit ? v.unit : "UNIT");
        if (!v.placed) {
            char seen[160] = "", fix[1400];
            static const char *what[3] = {"width", "height", "depth"};
            int along[3] = {v.width, v.up, v.front};
            for (int k = 0; k < 3; k++)
                if (along[k] >= 0) {
                    size_t len = strlen(seen);
                    snprintf(seen + len, sizeof seen - len, "%s%s along %c", len ? ", " : "",
                             what[k], axis[along[k]]);
                }
            char front[16] = "";
            if (v.front >= 0)
                snprintf(front, sizeof front, " --front %c", axis[v.front]);
            if (v.up >= 0)
                snprintf(fix, sizeof fix, "`scanparse-models convert %.600s OUT --up %c%s` "
                         "(proportions show no sign: look at one converted mesh, and give -%c "
                         "or another --front if it is upside down or turned)", o->collection,
                         axis[v.up], front, axis[v.up]);
            else
                snprintf(fix, sizeof fix, "`scanparse-models convert %.600s OUT --up AXIS "
                         "--front AXIS`, the axes read off one mesh (its proportions leave up "
                         "open)", o->collection);
            fprintf(stderr, "buildmodels: warning: %s: the meshes' median proportions "
                    "(x %.2f, y %.2f, z %.2f of the diagonal) are those of a %s with %s, where "
                    "the canonical frame has width along x, height along y and depth along z "
                    "(the %s templates: %.2f, %.2f, %.2f): the meshes look %s. The collection "
                    "must be +Y up, front +Z: convert it with %s and build from OUT.\n", where,
                    v.proportions[0], v.proportions[1], v.proportions[2], fam->name,
                    seen[0] ? seen : "no clear placement", fam->name, v.expected[0],
                    v.expected[1], v.expected[2],
                    v.up == 2 ? "Z-up" : v.up == 0 ? "X-up" : v.up == 1 ? "turned about +Y"
                    : "turned off +Y up, front +Z", fix);
        }
    }
    free(mine);
    return rc;
}

/* Before any fitting: every shape's family is the catalogue's and every part its meshes
 * name is one of that family's labels (through the collection's labels.json), so a
 * collection whose OBJ groups say "Back_LP" is refused at once, naming the file and the
 * group, rather than served with labels outside the family's. The same pass measures
 * every mesh for warn_frame. */
static int check_collection(const options *o, const sp_catalogue *c, const sp_shape_list *l,
                            sp_error *err)
{
    sp_labelmap *map = malloc(sizeof *map); /* owner: this function (28 KB) */
    float *extents = malloc(((size_t)l->n + 1) * 3 * sizeof *extents); /* owner: here */
    if (!map || !extents) {
        free(map);
        free(extents);
        return sp_fail(err, SP_ENOMEM, "no memory for the label map");
    }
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
        sp_mesh_extent(&m, extents + 3 * (size_t)i);
        sp_mesh_clear(&m);
        if (i % 64 == 0)
            sp_progress_update(&pr, i);
    }
    if (!rc)
        sp_progress_finish(&pr);
    if (!rc)
        rc = warn_frame(o, c, l, extents, err);
    free(map);
    free(extents);
    return rc;
}

/* One shape: read, sample, fit. The seeds come from the shape's listing position, so they
 * are the same in any run, shard or batch. */
static int fit_one(const options *o, const sp_catalogue *c, const sp_shape_entry *e, int index,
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
    if (o->zero_seconds)
        for (int k = 0; k < out->n_fits; k++)
            out->fits[k].seconds = 0;
    return rc;
}

/* --- the plan: which shapes, in which order, on which side of the split ------------- */

typedef struct {
    int n;            /* listed shapes (after --limit) */
    int *held;        /* per listed shape: 1 held out for evaluation */
    int *order;       /* the work order: the bootstrap shapes, then the others */
    int n_boot;       /* bootstrap shapes: order[0 .. n_boot) */
    int n_others;     /* order[n_boot .. n_boot + n_others): every other shape */
    int n_held;
    uint64_t ids_digest, held_digest;
} plan;

static uint64_t fnv(uint64_t h, const char *s)
{
    for (const unsigned char *p = (const unsigned char *)s; *p; p++)
        h = (h ^ *p) * 1099511628211ull;
    return (h ^ 0xffu) * 1099511628211ull; /* a separator, so "ab","c" differs from "a","bc" */
}

static int make_plan(const options *o, const sp_shape_list *l, plan *p, sp_error *err)
{
    memset(p, 0, sizeof *p);
    p->n = l->n;
    p->held = calloc((size_t)l->n + 1, sizeof *p->held);
    p->order = calloc((size_t)l->n + 1, sizeof *p->order);
    int *boot = calloc((size_t)l->n + 1, sizeof *boot);
    if (!p->held || !p->order || !boot) {
        free(boot);
        return sp_fail(err, SP_ENOMEM, "no memory for %d shapes", l->n);
    }
    p->ids_digest = p->held_digest = 1469598103934665603ull;
    for (int i = 0; i < l->n; i++) {
        p->held[i] = o->split && sp_dataset_split_of(l->e[i].id);
        p->n_held += p->held[i];
        p->ids_digest = fnv(p->ids_digest, l->e[i].id);
        if (p->held[i])
            p->held_digest = fnv(p->held_digest, l->e[i].id);
        if (p->held[i])
            continue;
        int same = 0;
        for (int j = 0; j < i; j++)
            same += boot[j] && !strcmp(l->e[j].family, l->e[i].family);
        boot[i] = same < o->bootstrap;
    }
    for (int i = 0; i < l->n; i++)
        if (boot[i])
            p->order[p->n_boot++] = i;
    for (int i = 0; i < l->n; i++)
        if (!boot[i])
            p->order[p->n_boot + p->n_others++] = i;
    free(boot);
    return 0;
}

static void plan_clear(plan *p)
{
    free(p->held);
    free(p->order);
    memset(p, 0, sizeof *p);
}

/* The others' part of shard i of n: [lo, hi) of order[n_boot ..]. */
static void shard_range(const plan *p, int i, int n, int *lo, int *hi)
{
    *lo = (int)((int64_t)p->n_others * i / n);
    *hi = (int)((int64_t)p->n_others * (i + 1) / n);
}

/* What a run was made with, as metadata text; the same text for a single run and a merge.
 * kind: "clusters", "held_out", or "shard" (then i, n). */
static char *metadata(const options *o, const plan *p, const char *kind, int i, int n)
{
    cJSON *root = cJSON_CreateObject();
    char hex[32];
    cJSON_AddStringToObject(root, "made_by", "tools/buildmodels");
    cJSON_AddStringToObject(root, "kind", kind);
    cJSON_AddNumberToObject(root, "seed", (double)o->seed);
    cJSON_AddNumberToObject(root, "points", o->points);
    cJSON_AddNumberToObject(root, "clusters_per_template", o->clusters);
    if (o->cluster_members) /* absent for the paper's rule, as in models built before it */
        cJSON_AddNumberToObject(root, "shapes_per_cluster", o->cluster_members);
    cJSON_AddNumberToObject(root, "bootstrap", o->bootstrap);
    cJSON_AddNumberToObject(root, "limit", o->limit);
    cJSON_AddBoolToObject(root, "zero_seconds", o->zero_seconds);
    cJSON *col = cJSON_AddObjectToObject(root, "collection");
    cJSON_AddNumberToObject(col, "shapes", p->n);
    snprintf(hex, sizeof hex, "%016llx", (unsigned long long)p->ids_digest);
    cJSON_AddStringToObject(col, "ids_fnv1a64", hex);
    if (o->split) {
        cJSON *sp = cJSON_AddObjectToObject(root, "split");
        cJSON_AddStringToObject(sp, "rule", SP_DATASET_SPLIT_RULE);
        cJSON_AddNumberToObject(sp, "ratio", 0.2);
        cJSON_AddNumberToObject(sp, "held_out", p->n_held);
        snprintf(hex, sizeof hex, "%016llx", (unsigned long long)p->held_digest);
        cJSON_AddStringToObject(sp, "held_out_ids_fnv1a64", hex);
    } else {
        cJSON_AddNullToObject(root, "split");
    }
    if (n) {
        cJSON *sh = cJSON_AddObjectToObject(root, "shard");
        cJSON_AddNumberToObject(sh, "index", i);
        cJSON_AddNumberToObject(sh, "of", n);
    }
    char *text = cJSON_PrintUnformatted(root);
    cJSON_Delete(root);
    return text;
}

/* A partial run is reused when its metadata (seed, settings, collection, shard) is this
 * run's and its shapes are the first ones of this run's work order. */
static int load_partial(const char *path, const sp_cdb *fresh, const char *meta,
                        const sp_shape_list *l, const int *work, int n_work, sp_cdb *db)
{
    sp_error err = {0};
    if (sp_cdb_read(path, db, &err) != 0)
        return 0;
    int ok = db->seed == fresh->seed && db->n_templates == fresh->n_templates &&
             db->n_shapes <= n_work && db->metadata && !strcmp(db->metadata, meta);
    for (int t = 0; ok && t < db->n_templates; t++)
        ok = strcmp(db->template_names[t], fresh->template_names[t]) == 0 &&
             db->template_params[t] == fresh->template_params[t];
    for (int i = 0; ok && i < db->n_shapes; i++)
        ok = strcmp(db->shapes[i].id, l->e[work[i]].id) == 0;
    if (!ok)
        sp_cdb_clear(db);
    return ok ? db->n_shapes : 0;
}

/* Fits work shapes [start, end) into db->shapes[start, end). Shapes at or past n_boot get
 * the family means of the bootstrap shapes db->shapes[0, n_boot) as their extra start. */
static int fit_batch(const options *o, const sp_catalogue *c, const sp_shape_list *l,
                     const int *work, int n_boot, sp_cdb *db, int start, int end, sp_error *err)
{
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
        const sp_shape_entry *e = &l->e[work[i]];
        const sp_family *fam = sp_catalogue_family(c, e->family);
        const double *means[SP_CDB_MAX_FITS] = {0};
        for (int k = 0; i >= n_boot && fam && k < fam->n_templates && k < SP_CDB_MAX_FITS; k++) {
            int ti = sp_cdb_template_index(db, c->templates[fam->templates[k]].name);
            if (sp_collection_family_mean(db, e->family, ti, n_boot, store[i - start][k]) > 0)
                means[k] = store[i - start][k];
        }
        rcs[i - start] = fit_one(o, c, e, work[i], means, db, &db->shapes[i], &errs[i - start]);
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

/* Fits the work list (resuming from OUT.partial) into *db, shapes in work order. */
static int fit_work(const options *o, const sp_catalogue *c, const sp_shape_list *l,
                    const int *work, int n_work, int n_boot, const char *meta, sp_cdb *db,
                    sp_error *err)
{
    char partial[1200];
    snprintf(partial, sizeof partial, "%.1100s.partial", o->out);
    sp_cdb fresh;
    int rc = sp_collection_init_db(&fresh, c, o->seed, err);
    if (rc)
        return rc;
    int done = o->fresh ? 0 : load_partial(partial, &fresh, meta, l, work, n_work, db);
    if (done == 0) {
        sp_cdb_clear(db);
        *db = fresh;
    } else {
        sp_cdb_clear(&fresh);
        fprintf(stderr, "buildmodels: resuming %s: %d of %d shapes already fitted\n", partial,
                done, n_work);
    }
    free(db->metadata);
    db->metadata = strdup(meta);
    sp_cdb_shape *grown = realloc(db->shapes, ((size_t)n_work + 1) * sizeof *grown);
    if (!db->metadata || !grown)
        return sp_fail(err, SP_ENOMEM, "no memory for %d shapes", n_work);
    db->shapes = grown;
    sp_progress pr;
    sp_progress_start(&pr, "fit", n_work, done);
    for (int start = done; start < n_work;) {
        /* the bootstrap ends a batch: the others need all of it */
        int end = start + o->batch < n_work ? start + o->batch : n_work;
        if (start < n_boot && end > n_boot)
            end = n_boot;
        if ((rc = fit_batch(o, c, l, work, n_boot, db, start, end, err)))
            return rc;
        db->n_shapes = end;
        if ((rc = sp_cdb_write(db, partial, err)))
            return rc;
        sp_progress_update(&pr, end);
        start = end;
    }
    sp_progress_finish(&pr);
    remove(partial);
    return 0;
}

static int same_fit(const sp_cdb *a, const sp_cdb_shape *x, const sp_cdb_shape *y)
{
    if (strcmp(x->id, y->id) || x->n_fits != y->n_fits || x->best_fit != y->best_fit ||
        memcmp(x->frame_centre, y->frame_centre, sizeof x->frame_centre) ||
        x->frame_scale != y->frame_scale)
        return 0;
    for (int k = 0; k < x->n_fits; k++) {
        const sp_cdb_fit *f = &x->fits[k], *g = &y->fits[k];
        if (f->template_index != g->template_index || f->energy != g->energy ||
            f->score != g->score ||
            memcmp(f->params, g->params, (size_t)a->template_params[f->template_index] * 8))
            return 0;
    }
    return 1;
}

/* From the fitted work (the shards, in shard order; a single run is shard 0 of 1): the
 * database of the training shapes in listing order, clustered, and the held-out file. */
static int assemble(const options *o, const sp_catalogue *c, const sp_shape_list *l,
                    const plan *p, sp_cdb *shards, int n_shards, sp_error *err)
{
    sp_cdb train, held;
    sp_cdb_init(&train);
    sp_cdb_init(&held);
    const sp_cdb_shape **at = calloc((size_t)p->n + 1, sizeof *at); /* by listing position */
    int rc = 0;
    if (!at)
        return sp_fail(err, SP_ENOMEM, "no memory for %d shapes", p->n);
    for (int s = 0; s < n_shards && rc == 0; s++) {
        int lo, hi;
        shard_range(p, s, n_shards, &lo, &hi);
        const sp_cdb *d = &shards[s];
        if (d->n_shapes != p->n_boot + hi - lo) {
            rc = sp_fail(err, SP_EINVAL, "shard %d of %d: %d shapes, expected %d", s, n_shards,
                         d->n_shapes, p->n_boot + hi - lo);
            break;
        }
        for (int k = 0; k < p->n_boot && rc == 0; k++) {
            if (s == 0)
                at[p->order[k]] = &d->shapes[k];
            else if (!same_fit(d, &d->shapes[k], at[p->order[k]]))
                rc = sp_fail(err, SP_EINVAL, "shard %d of %d: bootstrap shape %s differs from "
                             "shard 0's (another build, collection or setting)", s, n_shards,
                             d->shapes[k].id);
        }
        for (int k = lo; k < hi && rc == 0; k++) {
            const sp_cdb_shape *x = &d->shapes[p->n_boot + k - lo];
            int pos = p->order[p->n_boot + k];
            if (strcmp(x->id, l->e[pos].id))
                rc = sp_fail(err, SP_EINVAL, "shard %d of %d: shape %s where the listing has %s",
                             s, n_shards, x->id, l->e[pos].id);
            at[pos] = x;
        }
    }
    if (rc)
        goto done;
    if ((rc = sp_collection_init_db(&train, c, o->seed, err)) ||
        (rc = sp_collection_init_db(&held, c, o->seed, err)))
        goto done;
    train.shapes = calloc((size_t)(p->n - p->n_held) + 1, sizeof *train.shapes);
    held.shapes = calloc((size_t)p->n_held + 1, sizeof *held.shapes);
    train.metadata = metadata(o, p, "clusters", 0, 0);
    held.metadata = metadata(o, p, "held_out", 0, 0);
    if (!train.shapes || !held.shapes || !train.metadata || !held.metadata) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for %d shapes", p->n);
        goto done;
    }
    for (int i = 0; i < p->n; i++) {
        sp_cdb *d = p->held[i] ? &held : &train;
        d->shapes[d->n_shapes] = *at[i];
        d->shapes[d->n_shapes++].cluster = -1;
    }
    if ((rc = sp_collection_cluster(&train, c, o->clusters, o->cluster_members, o->seed,
                                    err)) ||
        (rc = sp_cdb_write(&train, o->out, err)) ||
        (o->split && (rc = sp_cdb_write(&held, o->held_out, err))))
        goto done;
    fprintf(stderr, "buildmodels: %d shapes, %d clusters -> %s", train.n_shapes,
            train.n_clusters, o->out);
    if (o->split)
        fprintf(stderr, "; %d held out -> %s", held.n_shapes, o->held_out);
    fprintf(stderr, "\n");
done:
    free(at);
    sp_cdb_clear(&train);
    sp_cdb_clear(&held);
    return rc;
}

/* --merge: reads the shard files, puts them in shard order, checks they belong together. */
static int merge(const options *o, const sp_catalogue *c, const sp_shape_list *l, const plan *p,
                 sp_error *err)
{
    int n = o->n_merge, rc = 0;
    sp_cdb *shards = calloc((size_t)n, sizeof *shards);
    sp_cdb *sorted = calloc((size_t)n, sizeof *sorted);
    if (!shards || !sorted) {
        free(shards);
        free(sorted);
        return sp_fail(err, SP_ENOMEM, "no memory for %d shards", n);
    }
    for (int k = 0; k < n && rc == 0; k++) {
        if ((rc = sp_cdb_read(o->merge[k], &shards[k], err)))
            break;
        cJSON *m = shards[k].metadata ? cJSON_Parse(shards[k].metadata) : NULL;
        const cJSON *sh = cJSON_GetObjectItemCaseSensitive(m, "shard");
        const cJSON *si = cJSON_GetObjectItemCaseSensitive(sh, "index");
        const cJSON *sn = cJSON_GetObjectItemCaseSensitive(sh, "of");
        int i = cJSON_IsNumber(si) ? si->valueint : -1, of = cJSON_IsNumber(sn) ? sn->valueint : -1;
        char *want = i >= 0 && of == n ? metadata(o, p, "shard", i, n) : NULL;
        if (of != n || i < 0 || i >= n)
            rc = sp_fail(err, SP_EINVAL, "%s: not shard I of %d (its metadata says %s)",
                         o->merge[k], n, shards[k].metadata ? shards[k].metadata : "nothing");
        else if (!want || strcmp(want, shards[k].metadata))
            rc = sp_fail(err, SP_EINVAL, "%s: made with other settings or another collection "
                         "than this merge (%s; this merge: %s)", o->merge[k],
                         shards[k].metadata, want ? want : "?");
        else if (sorted[i].template_names)
            rc = sp_fail(err, SP_EINVAL, "%s: shard %d of %d given twice", o->merge[k], i, n);
        else {
            sorted[i] = shards[k];
            sp_cdb_init(&shards[k]);
        }
        free(want);
        cJSON_Delete(m);
    }
    if (rc == 0)
        rc = assemble(o, c, l, p, sorted, n, err);
    for (int k = 0; k < n; k++) {
        sp_cdb_clear(&shards[k]);
        sp_cdb_clear(&sorted[k]);
    }
    free(shards);
    free(sorted);
    return rc;
}

int main(int argc, char **argv)
{
    options o;
    if (parse_args(argc, argv, &o))
        return 2;
    sp_error err = {0};
    sp_catalogue c;
    sp_shape_list l = {0};
    plan p = {0};
    sp_cdb db;
    sp_cdb_init(&db);
    int rc = 1, *work = NULL;
    char *meta = NULL;
    if (sp_catalogue_load(o.templates, &c, &err)) {
        fprintf(stderr, "buildmodels: %s\n", err.msg);
        return 1;
    }
    if (check_out(o.out, &err) || sp_shape_list_read(o.collection, &l, &err))
        goto fail;
    apply_limit(&l, o.limit);
    if (check_collection(&o, &c, &l, &err))
        goto fail;
    if (o.check_only) {
        fprintf(stderr, "buildmodels: %s: %d shapes checked; nothing fitted (--check)\n",
                o.collection, l.n);
        rc = 0;
        goto fail;
    }
    if (make_plan(&o, &l, &p, &err))
        goto fail;
    if (o.merge) {
        if (merge(&o, &c, &l, &p, &err))
            goto fail;
        rc = 0;
        goto fail;
    }
    int n_shards = o.shard_n ? o.shard_n : 1, lo, hi;
    shard_range(&p, o.shard_n ? o.shard_i : 0, n_shards, &lo, &hi);
    int n_work = p.n_boot + hi - lo;
    work = malloc(((size_t)n_work + 1) * sizeof *work);
    meta = metadata(&o, &p, o.shard_n ? "shard" : "work", o.shard_i, o.shard_n);
    if (!work || !meta) {
        sp_fail(&err, SP_ENOMEM, "no memory for %d shapes", n_work);
        goto fail;
    }
    memcpy(work, p.order, (size_t)p.n_boot * sizeof *work);
    memcpy(work + p.n_boot, p.order + p.n_boot + lo, (size_t)(hi - lo) * sizeof *work);
    if (fit_work(&o, &c, &l, work, n_work, p.n_boot, meta, &db, &err))
        goto fail;
    if (o.shard_n) {
        if (sp_cdb_write(&db, o.out, &err))
            goto fail;
        fprintf(stderr, "buildmodels: shard %d of %d: %d bootstrap and %d other shapes -> %s\n",
                o.shard_i, o.shard_n, p.n_boot, hi - lo, o.out);
    } else if (assemble(&o, &c, &l, &p, &db, 1, &err)) {
        goto fail;
    }
    rc = 0;
fail:
    if (rc)
        fprintf(stderr, "buildmodels: %s\n", err.msg);
    sp_shape_list_clear(&l);
    free(work);
    free(meta);
    plan_clear(&p);
    sp_cdb_clear(&db);
    sp_catalogue_clear(&c);
    return rc;
}
