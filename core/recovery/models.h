/* models.h - the model set (DESIGN.md 4): the templates, the cluster database, the
 * classifier's weights, where the collection's meshes are, the families' real-world size
 * ranges, where each family's point labels come from, and the confidence calibration.
 *
 * Owns: sp_models, loaded in one call and then immutable: any number of threads read it
 * side by side (the daemon's workers, a scene's boxes). Promises: a model set that loaded
 * is consistent (every cluster's template is in the catalogue with its parameter count;
 * the classifier has one output per cluster); the version string is the content hash of
 * the folder's files as stored (core/io/modelhash.h), so two daemons report the same version
 * exactly when they serve the same bytes.
 *
 * The first part is the public interface. The second, the struct and the model queries,
 * is core's own: sp_parse (core/recovery/pipeline.c) and the frame search (core/recovery/framesearch.c)
 * read them; other layers use the functions of the first part only. */
#ifndef SP_MODELS_H
#define SP_MODELS_H

#include <stddef.h>

#include "clusterdb.h"
#include "error.h"
#include "labelmap.h"
#include "net.h"
#include "template.h"

typedef struct sp_models sp_models;

/* Loads models from dir: dir/templates, dir/clusters.db and, when present, dir/net.weights
 * (without it identification fits every template of the family hint, or of every family)
 * and dir/label_sources.json (where each family's point labels come from, sp_label_source: see
 * models/README.md; without it every family takes the boxes' labels).
 * collection is the folder of the collection's meshes (the shapes' sources). The caller
 * owns the result (sp_models_destroy). */
sp_models *sp_models_load(const char *dir, const char *collection, sp_error *err);
/* The same without dir/calibration.json (confidence NAN, never "none"): what tools/calibrate
 * fits that file from. */
sp_models *sp_models_load_uncalibrated(const char *dir, const char *collection, sp_error *err);
void sp_models_destroy(sp_models **m);

/* The folder's content hash, "fnv1a64:" and 16 hex digits (core/io/modelhash.h): what a
 * daemon reports as its models' version. */
const char *sp_models_version(const sp_models *m);
const sp_catalogue *sp_models_catalogue(const sp_models *m);
int sp_models_has_classifier(const sp_models *m);
/* The sp_label_source a family's point labels come from (label_sources.json; boxes by default). */
int sp_models_label_source(const sp_models *m, const char *family);
/* A family's real-world size range (bounding-box diagonal, metres, over the collection;
 * dir/sizes.json when present, else measured from the cluster database at load). */
int sp_models_family_size(const sp_models *m, const char *family, double range[2]);
/* 1 when dir/calibration.json was loaded (confidence and match none are given). */
int sp_models_has_calibration(const sp_models *m);

/* ---- core's own: the set's contents and the queries parse and the frame search share -- */

/* The calibration (models/calibration.json, version 4, written by tools/calibrate): two
 * logistic maps over the answer's features (sp_parse_result.features). The confidence map
 * gives P(family right) for objects of the catalogue; the catalogue map gives P(the object
 * is of a family the models know); an answer whose two values multiply to less than
 * none_threshold is "none": likely wrong, or likely of no family. */
#define CAL_FEATURES 7
typedef struct {
    double weights[CAL_FEATURES], bias;
} sp_logistic_map;

typedef struct {
    int loaded;
    sp_logistic_map confidence, in_catalogue;
    double none_threshold;
    double up_margin_not_searched; /* the up margin feature where no up was searched */
} sp_calibration;

struct sp_models {
    sp_catalogue catalogue;
    sp_cdb db;
    sp_net *net;            /* NULL: no classifier */
    char collection[1024];
    sp_labelmap labelmap;   /* the collection's labels.json (empty without one) */
    char version[160];
    int *cluster_family;    /* per cluster: index of its members' majority family */
    int label_source[SP_CATALOGUE_MAX_FAMILIES]; /* per catalogue family (label_sources.json) */
    double *cluster_log_scale; /* per cluster: mean log of its members' sizes (metres) */
    double *template_spacing;  /* per database template: sp_retrieve_spacing, 1 where none */
    double family_size[SP_CATALOGUE_MAX_FAMILIES][2]; /* min, max diagonal (metres) */
    sp_calibration cal;
};


/* Size as evidence. Scans are in metres, and after normalisation a cup and a cabinet of
 * the same proportions look alike, so clusters whose size is more than this factor from
 * the scan's are no candidates (a partial scan is smaller than its object: hence the wide
 * gate). */
#define SP_MODELS_SIZE_GATE 3.0

/* A scan's extent is plausible for a family between SP_MODELS_PARTIAL_SHARE of its smallest
 * member's size (a partial scan sees part of the object) and SP_MODELS_SIZE_SLACK times its
 * largest's (sp_models_size_plausible). */
#define SP_MODELS_PARTIAL_SHARE 0.3
#define SP_MODELS_SIZE_SLACK 1.25

/* The collection's spacing in a template's parameter space (sp_retrieve_spacing), 1 for a
 * template the database has no spacing of: distances divided by it are in spacings. */
double sp_models_template_spacing(const sp_models *m, const char *template_name);

/* The catalogue index of a family, -1 when it has none of that name. */
int sp_models_family_index(const sp_models *m, const char *name);

/* |log scan size - cluster's mean log size|; 0 when log_scale is NAN (size unknown). */
double sp_models_size_gap(const sp_models *m, int cluster, double log_scale);

/* Whether a cluster has a member of the family (any cluster when family is NULL). */
int sp_models_cluster_serves(const sp_models *m, int cluster, const char *family);

/* Whether a scan of log diagonal log_scale (metres) can be of cluster's family: between a
 * share of its smallest member's size (a partial scan sees part of it) and a little over
 * its largest's; always when log_scale is NAN or the family has no size range. */
int sp_models_size_plausible(const sp_models *m, int cluster, double log_scale);

/* Floats of one classifier input (sp_models_field). */
size_t sp_models_field_floats(const sp_models *m);

/* The classifier's input for n points (canonical frame; sensor or NULL), quantised as the
 * training set's fields were, into field (sp_models_field_floats floats). */
int sp_models_field(const sp_models *m, const float *xyz, size_t n, const float *sensor,
                    float *field, sp_error *err);

/* The field of the same points turned half a turn about their up (+Y), from src's
 * (sp_models_field's) into dst: a mirror copy (sp_field_half_turn), not a build. */
void sp_models_field_half_turn(const sp_models *m, const float *src, float *dst);

/* Class probabilities (one per cluster) of nb fields into prob (nb times K floats). */
int sp_models_predict(const sp_models *m, const float *fields, int nb, float *prob,
                      sp_error *err);

/* A logistic map's probability for features x (CAL_FEATURES values). */
double sp_models_logistic(const sp_logistic_map *map, const double *x);

#endif
