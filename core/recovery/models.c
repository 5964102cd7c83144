/* models.c - the model set: templates, cluster database, classifier, the families' sizes,
 * label sources and calibration, loaded once and read by parse, fit and the frame search
 * (models.h). */
#include "models.h"

#include <cJSON.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include "collection.h"
#include "field.h"
#include "fileio.h"
#include "label.h"
#include "modelhash.h"
#include "retrieve.h"

static int family_index(const sp_catalogue *c, const char *name)
{
    for (int i = 0; i < c->n_families; i++)
        if (strcmp(c->families[i].name, name) == 0)
            return i;
    return -1;
}

int sp_models_family_index(const sp_models *m, const char *name)
{
    return family_index(&m->catalogue, name);
}

static int check_db_against_catalogue(const sp_models *m, const char *path, sp_error *err)
{
    for (int t = 0; t < m->db.n_templates; t++) {
        const sp_template *tp = sp_catalogue_template(&m->catalogue, m->db.template_names[t]);
        if (!tp || tp->n_params != m->db.template_params[t])
            return sp_fail(err, SP_EFORMAT, "%s: template %s %s", path, m->db.template_names[t],
                           tp ? "has another parameter count than its file"
                              : "is not in the template folder");
    }
    return 0;
}

static int majority_families(sp_models *m, sp_error *err)
{
    m->cluster_family = calloc((size_t)m->db.n_clusters + 1, sizeof *m->cluster_family);
    if (!m->cluster_family)
        return sp_fail(err, SP_ENOMEM, "no memory for clusters");
    for (int c = 0; c < m->db.n_clusters; c++) {
        int votes[SP_CATALOGUE_MAX_FAMILIES] = {0}, best = 0;
        const sp_cdb_cluster *cl = &m->db.clusters[c];
        for (int k = 0; k < cl->n_members; k++) {
            int f = family_index(&m->catalogue, m->db.shapes[cl->members[k]].family);
            if (f >= 0 && ++votes[f] > votes[best])
                best = f;
        }
        m->cluster_family[c] = best;
    }
    m->cluster_log_scale = calloc((size_t)m->db.n_clusters + 1, sizeof *m->cluster_log_scale);
    if (!m->cluster_log_scale)
        return sp_fail(err, SP_ENOMEM, "no memory for clusters");
    for (int c = 0; c < m->db.n_clusters; c++) {
        const sp_cdb_cluster *cl = &m->db.clusters[c];
        double sum = 0;
        for (int k = 0; k < cl->n_members; k++)
            sum += log((double)m->db.shapes[cl->members[k]].frame_scale);
        m->cluster_log_scale[c] = cl->n_members ? sum / cl->n_members : 0;
    }
    return 0;
}

/* Each database template's spacing (core/recovery/retrieve.h), 1 where it has none (fewer
 * than two shapes, a template the catalogue lacks): measured at load, a few milliseconds. */
static int template_spacings(sp_models *m, sp_error *err)
{
    m->template_spacing = malloc(((size_t)m->db.n_templates + 1) * sizeof *m->template_spacing);
    if (!m->template_spacing)
        return sp_fail(err, SP_ENOMEM, "no memory for the templates' spacings");
    for (int k = 0; k < m->db.n_templates; k++) {
        const sp_template *t = sp_catalogue_template(&m->catalogue, m->db.template_names[k]);
        double spacing = NAN;
        if (t && sp_retrieve_spacing(&m->db, t, &spacing, err))
            return err->code;
        m->template_spacing[k] = isfinite(spacing) && spacing > 0 ? spacing : 1.0;
    }
    return 0;
}

double sp_models_template_spacing(const sp_models *m, const char *template_name)
{
    int k = sp_cdb_template_index(&m->db, template_name);
    return k >= 0 ? m->template_spacing[k] : 1.0;
}

/* dir/name, an optional file of the model folder: its path into path (cap bytes). *present
 * is 0 when it is not there (ENOENT: the folder goes without it), 1 when it is; what
 * cannot be told (a folder that cannot be searched) is an error naming the file, and so
 * is, in read_optional_json, a file that is there but cannot be read (EACCES, a
 * directory): never taken for an absent one. */
static int optional_file(const char *dir, const char *name, char *path, size_t cap,
                         int *present, sp_error *err)
{
    snprintf(path, cap, "%.1000s/%s", dir, name);
    struct stat st;
    *present = stat(path, &st) == 0;
    if (!*present && errno != ENOENT)
        return sp_fail(err, SP_EIO, "%s: %s", path, strerror(errno));
    return 0;
}

/* The optional JSON file dir/name, read and parsed: *root (owned by the caller, NULL when
 * the file is absent or its text is not JSON: the caller's checks then say what it
 * expected, naming path) and *present as optional_file says. */
static int read_optional_json(const char *dir, const char *name, char *path, size_t cap,
                              int *present, cJSON **root, sp_error *err)
{
    *root = NULL;
    int rc = optional_file(dir, name, path, cap, present, err);
    if (rc || !*present)
        return rc;
    size_t len = 0;
    char *text = sp_read_file(path, (size_t)1 << 20, &len, err);
    if (!text)
        return err->code;
    *root = cJSON_ParseWithLength(text, len);
    free(text);
    return 0;
}

/* Family size ranges: dir/sizes.json when present (tools/calibrate --sizes), else the
 * collection's own sizes as the cluster database records them (the same measure). */
static int load_sizes(sp_models *m, const char *dir, sp_error *err)
{
    for (int f = 0; f < m->catalogue.n_families; f++)
        m->family_size[f][0] = INFINITY, m->family_size[f][1] = 0;
    for (int i = 0; i < m->db.n_shapes; i++) {
        int f = family_index(&m->catalogue, m->db.shapes[i].family);
        double d = m->db.shapes[i].frame_scale;
        if (f >= 0 && d > 0) {
            m->family_size[f][0] = fmin(m->family_size[f][0], d);
            m->family_size[f][1] = fmax(m->family_size[f][1], d);
        }
    }
    char path[1200];
    int present;
    int rc = optional_file(dir, "sizes.json", path, sizeof path, &present, err);
    if (rc || !present)
        return rc;
    /* the one reader of sizes.json (core/collection/collection.h); a family it does not list keeps
     * the database's range */
    double lo[SP_CATALOGUE_MAX_FAMILIES], hi[SP_CATALOGUE_MAX_FAMILIES];
    if ((rc = sp_sizes_read(path, &m->catalogue, lo, hi, err)))
        return rc;
    for (int f = 0; f < m->catalogue.n_families; f++)
        if (hi[f] > 0)
            m->family_size[f][0] = lo[f], m->family_size[f][1] = hi[f];
    return 0;
}

/* One logistic map, root.name = {"weights": [CAL_FEATURES numbers], "bias": number}. */
static int read_map(const cJSON *root, const char *name, const char *path, sp_logistic_map *map,
                    sp_error *err)
{
    const cJSON *o = cJSON_GetObjectItemCaseSensitive(root, name);
    const cJSON *w = cJSON_GetObjectItemCaseSensitive(o, "weights"),
                *b = cJSON_GetObjectItemCaseSensitive(o, "bias");
    if (!cJSON_IsObject(o) || !cJSON_IsArray(w) || cJSON_GetArraySize(w) != CAL_FEATURES ||
        !cJSON_IsNumber(b) || !isfinite(b->valuedouble))
        return sp_fail(err, SP_EFORMAT, "%s: %s needs weights (%d numbers) and a finite bias",
                       path, name, CAL_FEATURES);
    for (int k = 0; k < CAL_FEATURES; k++) {
        const cJSON *x = cJSON_GetArrayItem(w, k);
        if (!cJSON_IsNumber(x) || !isfinite(x->valuedouble))
            return sp_fail(err, SP_EFORMAT, "%s: %s.weights[%d] is not a finite number", path,
                           name, k);
        map->weights[k] = x->valuedouble;
    }
    map->bias = b->valuedouble;
    return 0;
}

static int load_calibration(sp_models *m, const char *dir, sp_error *err)
{
    char path[1200];
    int present;
    cJSON *root;
    int rc = read_optional_json(dir, "calibration.json", path, sizeof path, &present, &root, err);
    if (rc || !present)
        return rc; /* no calibration: confidence NAN, never "none" */
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(root, "version"),
                *t = cJSON_GetObjectItemCaseSensitive(root, "none_threshold"),
                *u = cJSON_GetObjectItemCaseSensitive(root, "up_margin_not_searched");
    if (!cJSON_IsObject(root))
        rc = sp_fail(err, SP_EFORMAT, "%s: not a JSON object", path);
    else if (!cJSON_IsNumber(v) || v->valuedouble != 4)
        rc = sp_fail(err, SP_EFORMAT, "%s: version must be 4 (this one is from an older "
                     "tools/calibrate: run make calibration)", path);
    else if (!cJSON_IsNumber(t) || !(t->valuedouble >= 0 && t->valuedouble <= 1))
        rc = sp_fail(err, SP_EFORMAT, "%s: none_threshold must be a number in [0, 1]", path);
    else if (!cJSON_IsNumber(u) || !(u->valuedouble >= 0 && u->valuedouble <= 3))
        rc = sp_fail(err, SP_EFORMAT, "%s: up_margin_not_searched must be a number in [0, 3] "
                     "(the up margin feature's range)", path);
    if (!rc && !(rc = read_map(root, "confidence", path, &m->cal.confidence, err)) &&
        !(rc = read_map(root, "in_catalogue", path, &m->cal.in_catalogue, err))) {
        m->cal.none_threshold = t->valuedouble;
        m->cal.up_margin_not_searched = u->valuedouble;
        m->cal.loaded = 1;
    }
    cJSON_Delete(root);
    return rc;
}

double sp_models_logistic(const sp_logistic_map *map, const double *x)
{
    double z = map->bias;
    for (int k = 0; k < CAL_FEATURES; k++)
        z += map->weights[k] * x[k];
    return 1.0 / (1.0 + exp(-z));
}

/* dir/label_sources.json: {"families": {"<family>": "boxes" | "mesh" | "fused", ...}, and
 * optionally "chosen_on" (text) and "validation" (the figures the choice was made on, any
 * JSON)}. Absent: every family takes the boxes' labels. */
static int load_label_sources(sp_models *m, const char *dir, sp_error *err)
{
    for (int f = 0; f < SP_CATALOGUE_MAX_FAMILIES; f++)
        m->label_source[f] = SP_LABELS_BOXES;
    char path[1200];
    int present;
    cJSON *root;
    int rc = read_optional_json(dir, "label_sources.json", path, sizeof path, &present, &root,
                                err);
    if (rc || !present)
        return rc;
    const cJSON *fams = cJSON_GetObjectItemCaseSensitive(root, "families");
    if (!cJSON_IsObject(root) || !cJSON_IsObject(fams)) {
        rc = sp_fail(err, SP_EFORMAT, "%s: expected {\"families\": {family: source}}", path);
        goto done;
    }
    for (const cJSON *it = root->child; it; it = it->next)
        if (strcmp(it->string, "families") && strcmp(it->string, "chosen_on") &&
            strcmp(it->string, "validation")) {
            rc = sp_fail(err, SP_EFORMAT, "%s: unknown field '%s'", path, it->string);
            goto done;
        }
    for (const cJSON *it = fams->child; it; it = it->next) {
        int f = family_index(&m->catalogue, it->string);
        int s = cJSON_IsString(it) ? sp_label_source_parse(it->valuestring) : -1;
        if (f < 0 || s < 0) {
            rc = sp_fail(err, SP_EFORMAT, "%s: families.%s: %s", path, it->string,
                         f < 0 ? "not a family of the templates"
                               : "expected \"boxes\", \"mesh\" or \"fused\"");
            goto done;
        }
        m->label_source[f] = s;
    }
done:
    cJSON_Delete(root);
    return rc;
}

static sp_models *load(const char *dir, const char *collection, int calibrated, sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    sp_models *m = calloc(1, sizeof *m);
    if (!m) {
        sp_fail(err, SP_ENOMEM, "no memory for a model set");
        return NULL;
    }
    char path[1200];
    snprintf(m->collection, sizeof m->collection, "%s", collection ? collection : ".");
    if (collection && sp_labelmap_read(collection, &m->labelmap, err))
        goto fail;
    snprintf(path, sizeof path, "%.1000s/templates", dir);
    if (sp_catalogue_load(path, &m->catalogue, err))
        goto fail;
    snprintf(path, sizeof path, "%.1000s/clusters.db", dir);
    if (sp_cdb_read(path, &m->db, err) || check_db_against_catalogue(m, path, err))
        goto fail;
    /* Only a missing net.weights means "no classifier": one that is there and cannot be
     * read (not a regular file, no permission) fails the load. */
    int has_net;
    if (optional_file(dir, "net.weights", path, sizeof path, &has_net, err))
        goto fail;
    if (has_net) {
        if (!(m->net = sp_net_load(path, err)))
            goto fail;
        if (sp_net_n_outputs(m->net) != m->db.n_clusters) {
            sp_fail(err, SP_EFORMAT, "%s: %d classes, but the cluster database has %d clusters",
                    path, sp_net_n_outputs(m->net), m->db.n_clusters);
            goto fail;
        }
    }
    if (majority_families(m, err) || template_spacings(m, err) || load_label_sources(m, dir, err) ||
        load_sizes(m, dir, err) || (calibrated && load_calibration(m, dir, err)))
        goto fail;
    /* over the bytes as stored (modelhash.h): what status, replies and scanparse-models
     * info report */
    if (sp_model_files_version(dir, m->version, NULL, err))
        goto fail;
    return m;
fail:
    sp_models_destroy(&m);
    return NULL;
}

sp_models *sp_models_load(const char *dir, const char *collection, sp_error *err)
{
    return load(dir, collection, 1, err);
}

sp_models *sp_models_load_uncalibrated(const char *dir, const char *collection, sp_error *err)
{
    return load(dir, collection, 0, err);
}

void sp_models_destroy(sp_models **mp)
{
    sp_models *m = mp ? *mp : NULL;
    if (!m)
        return;
    sp_catalogue_clear(&m->catalogue);
    sp_cdb_clear(&m->db);
    sp_net_destroy(&m->net);
    free(m->cluster_family);
    free(m->cluster_log_scale);
    free(m->template_spacing);
    free(m);
    *mp = NULL;
}

const char *sp_models_version(const sp_models *m)
{
    return m->version;
}

const sp_catalogue *sp_models_catalogue(const sp_models *m)
{
    return &m->catalogue;
}

int sp_models_has_classifier(const sp_models *m)
{
    return m->net != NULL;
}

int sp_models_label_source(const sp_models *m, const char *family)
{
    int f = family_index(&m->catalogue, family);
    return f >= 0 ? m->label_source[f] : SP_LABELS_BOXES;
}

int sp_models_family_size(const sp_models *m, const char *family, double range[2])
{
    int f = family_index(&m->catalogue, family);
    if (f < 0 || !(m->family_size[f][1] > 0))
        return -1;
    range[0] = m->family_size[f][0];
    range[1] = m->family_size[f][1];
    return 0;
}

int sp_models_has_calibration(const sp_models *m)
{
    return m->cal.loaded;
}

double sp_models_size_gap(const sp_models *m, int cluster, double log_scale)
{
    return isfinite(log_scale) ? fabs(log_scale - m->cluster_log_scale[cluster]) : 0.0;
}

int sp_models_cluster_serves(const sp_models *m, int cluster, const char *family)
{
    if (!family)
        return 1;
    int f = family_index(&m->catalogue, family);
    if (f < 0)
        return 0;
    const sp_cdb_cluster *cl = &m->db.clusters[cluster];
    for (int k = 0; k < cl->n_members; k++)
        if (strcmp(m->db.shapes[cl->members[k]].family, family) == 0)
            return 1;
    return 0;
}

/* The network's input for n points, quantised as the training set's fields were. */
int sp_models_field(const sp_models *m, const float *xyz, size_t n, const float *sensor,
                       float *field, sp_error *err)
{
    const sp_net_arch *arch = sp_net_get_arch(m->net);
    sp_field_options fo;
    sp_field_options_default(&fo);
    fo.resolution = arch->in_size[0];
    int rc = sp_field_build(xyz, n, sensor, &fo, field, err);
    if (rc)
        return rc;
    size_t cells = (size_t)fo.resolution * fo.resolution * fo.resolution;
    for (size_t i = 0; i < cells; i++) {
        float v = fminf(fabsf(field[i]), 1.0f);
        int q = (int)lrintf(v * 127.0f);
        int known = field[cells + i] > 0.5f;
        field[i] = known ? q / 127.0f : -(float)(q > 0 ? q : 1) / 127.0f;
        field[cells + i] = known ? 1.0f : 0.0f;
    }
    return 0;
}

void sp_models_field_half_turn(const sp_models *m, const float *src, float *dst)
{
    sp_field_half_turn(src, sp_net_get_arch(m->net)->in_size[0], dst);
}

size_t sp_models_field_floats(const sp_models *m)
{
    const sp_net_arch *arch = sp_net_get_arch(m->net);
    sp_field_options fo;
    sp_field_options_default(&fo);
    fo.resolution = arch->in_size[0];
    return sp_field_size(&fo);
}

/* Whether a scan of log diagonal log_scale (metres) can be of cluster c's family. */
int sp_models_size_plausible(const sp_models *m, int cluster, double log_scale)
{
    if (!isfinite(log_scale))
        return 1;
    const double *r = m->family_size[m->cluster_family[cluster]];
    if (!(r[1] > 0))
        return 1;
    return log_scale >= log(r[0] * SP_MODELS_PARTIAL_SHARE) && log_scale <= log(r[1] * SP_MODELS_SIZE_SLACK);
}

/* Class probabilities of nb fields, a chunk at a time (bounded scratch). */
int sp_models_predict(const sp_models *m, const float *fields, int nb, float *prob,
                          sp_error *err)
{
    enum { CHUNK = 8 };
    size_t ff = sp_models_field_floats(m);
    int k = sp_net_n_outputs(m->net);
    sp_net_scratch *scratch = sp_net_scratch_new(m->net, nb < CHUNK ? nb : CHUNK, err);
    if (!scratch)
        return err->code;
    int rc = 0;
    for (int i = 0; i < nb && !rc; i += CHUNK) {
        int b = nb - i < CHUNK ? nb - i : CHUNK;
        rc = sp_net_predict(m->net, scratch, fields + (size_t)i * ff, b, prob + (size_t)i * k);
    }
    sp_net_scratch_destroy(&scratch);
    return rc;
}
