#include "clusterdb.h"

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <zlib.h>

#include "fileio.h"
#include "lebuf.h"

#define CDB_FILE_MAX ((size_t)1 << 31)
/* The fewest bytes each record takes in the file (models/README.md): a template's name and
 * parameter count; a shape's five strings, best fit, cluster, frame and fit count, and one
 * fit without parameters; a cluster's template and size. */
#define CDB_TEMPLATE_MIN ((size_t)SP_NAME_MAX + 4)
#define CDB_SHAPE_MIN ((size_t)SP_CDB_ID_MAX + SP_CDB_SOURCE_MAX + 3 * SP_NAME_MAX + 4 + 4 + 16 + \
                       4 + 16)
#define CDB_CLUSTER_MIN ((size_t)8)

void sp_cdb_init(sp_cdb *db)
{
    memset(db, 0, sizeof *db);
}

void sp_cdb_clear(sp_cdb *db)
{
    for (int i = 0; i < db->n_clusters; i++)
        free(db->clusters[i].members);
    free(db->clusters);
    free(db->shapes);
    free(db->template_names);
    free(db->template_params);
    free(db->metadata);
    sp_cdb_init(db);
}

uint32_t sp_crc32(uint32_t crc, const void *data, size_t n)
{
    /* zlib's, which is table-driven and folds several bytes a step: model files are
     * checked on every load, and a bitwise loop over 5 MB was 7% of a one-scan run.
     * zlib takes the length as uInt, so a buffer past 4 GiB goes in pieces. */
    const unsigned char *p = data;
    uLong c = crc;
    while (n > 0) {
        uInt k = n > (size_t)UINT_MAX ? UINT_MAX : (uInt)n;
        c = crc32(c, p, k);
        p += k;
        n -= k;
    }
    return (uint32_t)c;
}

/* --- writing ---------------------------------------------------------------------- */

static void put_str(sp_lebuf *b, const char *s, size_t width)
{
    char tmp[SP_CDB_SOURCE_MAX] = {0};
    snprintf(tmp, width, "%s", s);
    sp_lebuf_put(b, tmp, width);
}

static void encode(const sp_cdb *db, sp_lebuf *b)
{
    sp_lebuf_put(b, SP_CDB_MAGIC, 8);
    sp_lebuf_u32(b, SP_CDB_VERSION);
    sp_lebuf_u64(b, db->seed);
    sp_lebuf_u32(b, (uint32_t)db->n_templates);
    sp_lebuf_u32(b, (uint32_t)db->n_shapes);
    sp_lebuf_u32(b, (uint32_t)db->n_clusters);
    size_t meta_len = db->metadata ? strlen(db->metadata) : 0;
    sp_lebuf_u32(b, (uint32_t)meta_len);
    sp_lebuf_put(b, db->metadata ? db->metadata : "", meta_len);
    for (int t = 0; t < db->n_templates; t++) {
        put_str(b, db->template_names[t], SP_NAME_MAX);
        sp_lebuf_u32(b, (uint32_t)db->template_params[t]);
    }
    for (int i = 0; i < db->n_shapes; i++) {
        const sp_cdb_shape *s = &db->shapes[i];
        put_str(b, s->id, SP_CDB_ID_MAX);
        put_str(b, s->source, SP_CDB_SOURCE_MAX);
        put_str(b, s->family, SP_NAME_MAX);
        put_str(b, s->type, SP_NAME_MAX);
        put_str(b, s->style, SP_NAME_MAX);
        sp_lebuf_u32(b, (uint32_t)s->best_fit);
        sp_lebuf_u32(b, (uint32_t)s->cluster);
        for (int k = 0; k < 3; k++)
            sp_lebuf_f32(b, s->frame_centre[k]);
        sp_lebuf_f32(b, s->frame_scale);
        sp_lebuf_u32(b, (uint32_t)s->n_fits);
        for (int f = 0; f < s->n_fits; f++) {
            const sp_cdb_fit *fit = &s->fits[f];
            sp_lebuf_u32(b, (uint32_t)fit->template_index);
            sp_lebuf_f32(b, fit->energy);
            sp_lebuf_f32(b, fit->score);
            sp_lebuf_f32(b, fit->seconds);
            for (int p = 0; p < db->template_params[fit->template_index]; p++)
                sp_lebuf_f64(b, fit->params[p]);
        }
    }
    for (int c = 0; c < db->n_clusters; c++) {
        const sp_cdb_cluster *cl = &db->clusters[c];
        sp_lebuf_u32(b, (uint32_t)cl->template_index);
        sp_lebuf_u32(b, (uint32_t)cl->n_members);
        for (int p = 0; p < db->template_params[cl->template_index]; p++)
            sp_lebuf_f64(b, cl->mean[p]);
        for (int m = 0; m < cl->n_members; m++)
            sp_lebuf_u32(b, (uint32_t)cl->members[m]);
    }
    sp_lebuf_u32(b, sp_crc32(0, b->p, b->n));
}

int sp_cdb_write(const sp_cdb *db, const char *path, sp_error *err)
{
    sp_lebuf b = {0};
    char tmp[1024];
    encode(db, &b);
    if (b.failed) {
        free(b.p);
        return sp_fail(err, SP_ENOMEM, "%s: no memory to encode the database", path);
    }
    snprintf(tmp, sizeof tmp, "%.1000s.tmp", path);
    FILE *f = fopen(tmp, "wb");
    if (!f) {
        free(b.p);
        return sp_fail(err, SP_EIO, "%s: %s", tmp, strerror(errno));
    }
    int ok = fwrite(b.p, 1, b.n, f) == b.n;
    ok &= fclose(f) == 0;
    free(b.p);
    if (!ok || rename(tmp, path) != 0) {
        remove(tmp);
        return sp_fail(err, SP_EIO, "%s: cannot write: %s", path, strerror(errno));
    }
    return 0;
}

/* --- reading: a cursor that fails at the first short read ------------------------ */

typedef struct {
    const unsigned char *p;
    size_t n, at;
    const char *path;
    sp_error *err;
    int failed;
} rbuf;

static int take(rbuf *r, void *out, size_t n, const char *what)
{
    if (r->failed)
        return -1;
    if (r->n - r->at < n) {
        sp_fail(r->err, SP_EFORMAT, "%s: truncated at byte %zu reading %s", r->path, r->at,
                what);
        r->failed = 1;
        return -1;
    }
    memcpy(out, r->p + r->at, n);
    r->at += n;
    return 0;
}

static uint32_t get_u32(rbuf *r, const char *what)
{
    unsigned char x[4] = {0};
    take(r, x, 4, what);
    return (uint32_t)x[0] | (uint32_t)x[1] << 8 | (uint32_t)x[2] << 16 | (uint32_t)x[3] << 24;
}

static uint64_t get_u64(rbuf *r, const char *what)
{
    uint64_t lo = get_u32(r, what);
    return lo | (uint64_t)get_u32(r, what) << 32;
}

static float get_f32(rbuf *r, const char *what)
{
    uint32_t v = get_u32(r, what);
    float f;
    memcpy(&f, &v, 4);
    return f;
}

static double get_f64(rbuf *r, const char *what)
{
    uint64_t v = get_u64(r, what);
    double d;
    memcpy(&d, &v, 8);
    return d;
}

static void get_str(rbuf *r, char *dst, size_t width, const char *what)
{
    if (take(r, dst, width, what) == 0 && memchr(dst, 0, width) == NULL) {
        sp_fail(r->err, SP_EFORMAT, "%s: byte %zu: %s is not NUL-terminated", r->path,
                r->at - width, what);
        r->failed = 1;
    }
}

static int bad(rbuf *r, const char *fmt, const char *what, long value)
{
    sp_fail(r->err, SP_EFORMAT, fmt, r->path, r->at, what, value);
    r->failed = 1;
    return -1;
}

/* A count or index read from the file must lie in [0, limit). */
static int get_index(rbuf *r, long limit, const char *what)
{
    uint32_t v = get_u32(r, what);
    if (r->failed)
        return -1;
    if ((long)v >= limit)
        return bad(r, "%s: byte %zu: %s %ld out of range", what, (long)v);
    return (int)v;
}

static int finite_or_fail(rbuf *r, double v, const char *what)
{
    if (!r->failed && !isfinite(v))
        return bad(r, "%s: byte %zu: %s is not finite (%ld)", what, 0);
    return 0;
}

static void decode_shape(rbuf *r, sp_cdb *db, sp_cdb_shape *s)
{
    get_str(r, s->id, SP_CDB_ID_MAX, "shape id");
    get_str(r, s->source, SP_CDB_SOURCE_MAX, "shape source");
    get_str(r, s->family, SP_NAME_MAX, "shape family");
    get_str(r, s->type, SP_NAME_MAX, "shape type");
    get_str(r, s->style, SP_NAME_MAX, "shape style");
    uint32_t best = get_u32(r, "best fit");
    uint32_t cluster = get_u32(r, "cluster");
    for (int k = 0; k < 3; k++) {
        s->frame_centre[k] = get_f32(r, "frame centre");
        finite_or_fail(r, s->frame_centre[k], "frame centre");
    }
    s->frame_scale = get_f32(r, "frame scale");
    if (!r->failed && !(s->frame_scale > 0.0f && isfinite(s->frame_scale))) {
        bad(r, "%s: byte %zu: %s must be positive and finite (%ld)", "frame scale", 0);
        return;
    }
    s->n_fits = get_index(r, SP_CDB_MAX_FITS + 1, "fit count");
    if (r->failed)
        return;
    /* Compared unsigned: read as int, 2^31 and above became negative and passed. */
    if (s->n_fits < 1 || best >= (uint32_t)s->n_fits) {
        bad(r, "%s: byte %zu: %s %ld is not one of the shape's fits", "best fit", (long)best);
        return;
    }
    s->best_fit = (int)best;
    if (cluster != UINT32_MAX && cluster >= (uint32_t)db->n_clusters) {
        bad(r, "%s: byte %zu: %s %ld out of range", "cluster", (long)cluster);
        return;
    }
    s->cluster = cluster == UINT32_MAX ? -1 : (int)cluster;
    for (int f = 0; f < s->n_fits && !r->failed; f++) {
        sp_cdb_fit *fit = &s->fits[f];
        fit->template_index = get_index(r, db->n_templates, "fit template");
        if (r->failed)
            return;
        fit->energy = get_f32(r, "fit energy");
        fit->score = get_f32(r, "fit score");
        fit->seconds = get_f32(r, "fit seconds");
        finite_or_fail(r, fit->energy, "fit energy");
        finite_or_fail(r, fit->score, "fit score");
        for (int p = 0; p < db->template_params[fit->template_index] && !r->failed; p++) {
            fit->params[p] = get_f64(r, "fit parameter");
            finite_or_fail(r, fit->params[p], "fit parameter");
        }
    }
}

static void decode_cluster(rbuf *r, sp_cdb *db, sp_cdb_cluster *cl)
{
    cl->template_index = get_index(r, db->n_templates, "cluster template");
    cl->n_members = get_index(r, (long)db->n_shapes + 1, "cluster size");
    if (r->failed)
        return;
    for (int p = 0; p < db->template_params[cl->template_index] && !r->failed; p++) {
        cl->mean[p] = get_f64(r, "cluster mean");
        finite_or_fail(r, cl->mean[p], "cluster mean");
    }
    cl->members = malloc(((size_t)cl->n_members + 1) * sizeof *cl->members);
    if (!cl->members) {
        sp_fail(r->err, SP_ENOMEM, "%s: no memory for %d members", r->path, cl->n_members);
        r->failed = 1;
        return;
    }
    for (int m = 0; m < cl->n_members && !r->failed; m++)
        cl->members[m] = get_index(r, db->n_shapes, "cluster member");
}

static void decode(rbuf *r, sp_cdb *db)
{
    char magic[8];
    if (take(r, magic, 8, "magic") == 0 && memcmp(magic, SP_CDB_MAGIC, 8) != 0) {
        sp_fail(r->err, SP_EFORMAT, "%s: not a scanparse cluster database (bad magic)", r->path);
        r->failed = 1;
        return;
    }
    uint32_t version = get_u32(r, "version");
    if (!r->failed && version != 1 && version != SP_CDB_VERSION) {
        bad(r, "%s: byte %zu: %s %ld is not supported (this build reads versions 1 and 2)",
            "version", (long)version);
        return;
    }
    db->seed = get_u64(r, "seed");
    db->n_templates = get_index(r, SP_CATALOGUE_MAX_TEMPLATES + 1, "template count");
    db->n_shapes = get_index(r, SP_CDB_MAX_SHAPES + 1, "shape count");
    db->n_clusters = get_index(r, SP_CDB_MAX_CLUSTERS + 1, "cluster count");
    if (r->failed)
        return;
    /* nothing is sized by the counts yet: clear must not walk them if the metadata fails */
    int counts[3] = {db->n_templates, db->n_shapes, db->n_clusters};
    db->n_templates = db->n_shapes = db->n_clusters = 0;
    if (version >= 2) {
        int m = get_index(r, (long)SP_CDB_METADATA_MAX + 1, "metadata length");
        if (r->failed)
            return;
        if ((size_t)m > r->n - r->at) {
            bad(r, "%s: byte %zu: %s %ld runs past the end of the file", "metadata length", m);
            return;
        }
        db->metadata = malloc((size_t)m + 1);
        if (!db->metadata) {
            sp_fail(r->err, SP_ENOMEM, "%s: no memory for %d bytes of metadata", r->path, m);
            r->failed = 1;
            return;
        }
        take(r, db->metadata, (size_t)m, "metadata");
        db->metadata[m] = '\0';
        if (!r->failed && memchr(db->metadata, 0, (size_t)m)) {
            r->at -= (size_t)m;
            bad(r, "%s: byte %zu: %s holds a NUL byte (%ld bytes long)", "metadata", m);
            return;
        }
    }
    db->n_templates = counts[0];
    db->n_shapes = counts[1];
    db->n_clusters = counts[2];
    /* The counts must fit in the bytes left before anything is sized by them: a damaged
     * header could otherwise ask for gigabytes (a million shapes of 13 kB each) from a
     * file of a few hundred bytes. */
    size_t need = (size_t)db->n_templates * CDB_TEMPLATE_MIN + (size_t)db->n_shapes * CDB_SHAPE_MIN +
                  (size_t)db->n_clusters * CDB_CLUSTER_MIN;
    if (need > r->n - r->at) {
        sp_fail(r->err, SP_EFORMAT, "%s: byte %zu: %d templates, %d shapes and %d clusters "
                "need at least %zu bytes, %zu are left: truncated or damaged", r->path, r->at,
                db->n_templates, db->n_shapes, db->n_clusters, need, r->n - r->at);
        r->failed = 1;
        db->n_templates = db->n_shapes = db->n_clusters = 0;
        return;
    }
    db->template_names = calloc((size_t)db->n_templates + 1, sizeof *db->template_names);
    db->template_params = calloc((size_t)db->n_templates + 1, sizeof *db->template_params);
    db->shapes = calloc((size_t)db->n_shapes + 1, sizeof *db->shapes);
    db->clusters = calloc((size_t)db->n_clusters + 1, sizeof *db->clusters);
    if (!db->template_names || !db->template_params || !db->shapes || !db->clusters) {
        sp_fail(r->err, SP_ENOMEM, "%s: no memory for %d shapes", r->path, db->n_shapes);
        r->failed = 1;
        return;
    }
    for (int t = 0; t < db->n_templates && !r->failed; t++) {
        get_str(r, db->template_names[t], SP_NAME_MAX, "template name");
        db->template_params[t] = get_index(r, SP_TEMPLATE_MAX_PARAMS + 1, "parameter count");
    }
    for (int i = 0; i < db->n_shapes && !r->failed; i++)
        decode_shape(r, db, &db->shapes[i]);
    int n_clusters = db->n_clusters;
    db->n_clusters = 0; /* count only decoded clusters, so clear frees what exists */
    for (int c = 0; c < n_clusters && !r->failed; c++, db->n_clusters++)
        decode_cluster(r, db, &db->clusters[c]);
}

static int read_db(const char *path, const sp_bytes *mem, sp_cdb *db, sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    sp_cdb_init(db);
    size_t len = 0;
    unsigned char *data = (unsigned char *)sp_read_input(path, mem, CDB_FILE_MAX, &len, err);
    if (!data)
        return err->code;
    if (len < 12) {
        free(data);
        return sp_fail(err, SP_EFORMAT, "%s: %zu bytes, too short for a database", path, len);
    }
    uint32_t stored = (uint32_t)data[len - 4] | (uint32_t)data[len - 3] << 8 |
                      (uint32_t)data[len - 2] << 16 | (uint32_t)data[len - 1] << 24;
    uint32_t actual = sp_crc32(0, data, len - 4);
    if (stored != actual) {
        free(data);
        return sp_fail(err, SP_EFORMAT, "%s: checksum mismatch (stored %08x, computed %08x): "
                       "the file is damaged or truncated", path, stored, actual);
    }
    rbuf r = {.p = data, .n = len - 4, .path = path, .err = err};
    decode(&r, db);
    if (!r.failed && r.at != r.n)
        bad(&r, "%s: byte %zu: %s (%ld bytes left over)", "trailing data", (long)(r.n - r.at));
    free(data);
    if (r.failed) {
        sp_cdb_clear(db);
        return err->code;
    }
    return 0;
}

int sp_cdb_read(const char *path, sp_cdb *db, sp_error *err)
{
    return read_db(path, NULL, db, err);
}

int sp_cdb_read_mem(const char *name, const void *data, size_t len, sp_cdb *db, sp_error *err)
{
    sp_bytes mem = {.data = data, .len = len};
    return read_db(name, &mem, db, err);
}
