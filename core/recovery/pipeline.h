/* pipeline.h - structure-aware recovery in one call (paper sections 4.1.2-4.2.1): from a
 * partial scan to the fitted template, a part label per point and a complete mesh
 * retrieved from the collection and deformed onto the fit.
 *
 * Owns: sp_parse_result (everything a parse returns, owned by the result); the model set
 * it reads is core/recovery/models.h's.
 * Promises: sp_parse reads the models and the scan, writes only the result and the error;
 * results are given in the caller's frame; no printing, no static state. */
#ifndef SP_PIPELINE_H
#define SP_PIPELINE_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "fit.h"
#include "frame.h"
#include "geometry.h"
#include "mesh.h"
#include "models.h"
#include "template.h"

#define SP_PARSE_MAX_TOPK 16
#define SP_PARSE_MAX_POINTS 5000000


/* A scan. pose (when has_pose) maps the caller's frame into the canonical object frame
 * (+Y up, front +Z, resting on y = 0): p_canonical = pose * p (4x4, row-major, affine).
 * sp_pose_from_box builds it from an oriented box (centre, size, yaw about +Y). Without a
 * pose the frame is estimated (core/recovery/frame.h; sp_parse_options.frame), about the caller's
 * up when has_up. */
typedef struct {
    const float *xyz;
    size_t n;
    int has_pose;
    float pose[16];
    int has_sensor;
    float sensor[3];       /* the sensor origin, caller's frame */
    const char *family;    /* a family hint, or NULL */
    int has_up;
    float up[3];           /* the caller's up (any length > 0), caller's frame */
} sp_scan_input;

/* The pose of an object box: centre and size in the caller's frame, yaw (radians) of the
 * box's front (+Z) about the caller's +Y. The box's bottom face lands on y = 0. */
void sp_pose_from_box(const float centre[3], const float size[3], float yaw, float pose[16]);

/* The pose of a rigid transform m (row-major 4x4, object frame -> caller's frame, as the
 * protocol's pose.matrix; the caller has checked it is rigid): its inverse. */
void sp_pose_from_matrix(const double m[16], float pose[16]);

typedef struct {
    int top_k;              /* clusters to fit, default 3 */
    int starts;             /* CMA-ES starts per fit, default 2 */
    size_t max_points;      /* fitting budget, default 2000 */
    uint64_t seed;
    int want_mesh;          /* retrieve and deform a mesh (default 1) */
    int exclude_shape;      /* a collection shape to leave out of retrieval, or -1 */
    int no_classifier;      /* fit every template instead of the top-k clusters (the
                               evaluation's all-templates baseline) */
    int unscaled;           /* the scan is not in metres (a normalised data set): size is
                               no evidence, so it neither gates nor ranks candidates */
    sp_frame_mode frame;    /* without a pose: estimate the frame (auto, the default) or
                               take the points as canonical */
    sp_units units;         /* the scan's unit; auto (default) chooses by size without a
                               pose, and means metres with one */
    int frame_fits;         /* frame hypotheses given the full fit after the quick fits'
                               ranking (framesearch.h), default 1 */
    const atomic_int *cancel; /* optional: non-zero stops the fits (SP_ECANCELED) */
    sp_energy_isa energy_isa; /* the energy kernel's variant; AUTO (default) picks the
                                 widest the CPU runs, the benchmark forces each in turn */
} sp_parse_options;

void sp_parse_options_default(sp_parse_options *o);

typedef struct {
    int cluster;
    float probability;      /* classifier's; 0 without a classifier */
    char template_name[SP_NAME_MAX];
    double energy;          /* of that cluster's template fit */
    double score;
} sp_parse_candidate;

typedef struct {
    double classify, fit, retrieve, deform, label, total; /* seconds */
} sp_parse_timings;

/* The frame a parse used and how sure it was of it. up_margin and yaw_margin: how much
 * worse the best turn with another up (more than 10 degrees away), or with another yaw
 * about the same up (more than 20 degrees away), scored than the chosen one in the frame
 * search's turn score (sp_frame_turn_score, a log scale); NAN when there was none.
 * scale_margin: the chosen unit's plausible classifier mass less the next unit's. */
typedef struct {
    int estimated;          /* 1: found here (no pose given, frame auto) */
    char up_source[16];     /* "given", "data", "pose" or "canonical" */
    float up[3];            /* unit, caller's frame */
    float yaw;              /* radians: the front's turn about up from the level frame's +z */
    float up_margin, yaw_margin, scale_margin;
    double scale;           /* metres per caller unit */
    char units[12];         /* "m", "cm", "mm", or "unscaled" */
    char units_source[8];   /* "given" or "auto" */
    int n_ups, n_hypotheses, n_fitted;
    float pose[16];         /* caller -> canonical, as a given pose would be */
} sp_parse_frame;

/* One of the answers that came next. score: the fit's selection score (lower is better;
 * NAN where the template was not fitted); probability: the classifier's for the family. */
typedef struct {
    char family[SP_NAME_MAX];
    char template_name[SP_NAME_MAX];
    double score;
    float probability;
} sp_parse_alternative;

typedef struct {
    /* identification */
    char template_name[SP_NAME_MAX];
    char family[SP_NAME_MAX];
    int n_boxes;
    sp_box boxes[SP_TEMPLATE_MAX_NODES];      /* canonical frame */
    char box_labels[SP_TEMPLATE_MAX_NODES][SP_NAME_MAX];
    char box_names[SP_TEMPLATE_MAX_NODES][SP_NAME_MAX]; /* the template's node names: the
                                                           part instances */
    float box_centre_caller[SP_TEMPLATE_MAX_NODES][3];
    float to_caller[16];                      /* canonical -> caller frame */
    int n_params;
    double params[SP_TEMPLATE_MAX_PARAMS];
    sp_energy_terms terms;
    double score;
    int n_candidates;
    sp_parse_candidate candidates[SP_PARSE_MAX_TOPK * 4];
    /* retrieval */
    int shape;                                /* index in the cluster database, -1: none */
    char shape_id[64];
    char shape_family[SP_NAME_MAX];
    /* labels: names, then one index per input point (-1 for none) */
    int n_labels;
    char label_names[16][SP_NAME_MAX];
    int *point_labels;                        /* n input points, owned */
    int *point_parts;                         /* n input points: the part instance, an
                                                 index into boxes (-1 for none): the
                                                 nearest box of the point's label, or the
                                                 box whose part it is a piece of
                                                 (sp_template_node.instance), owned */
    int label_source;                         /* sp_label_source point_labels came from */
    int *point_labels_by[3];                  /* n input points each, owned: the labels from
                                                 the boxes, the mesh and fused (label.h);
                                                 without a mesh all three are the boxes' */
    size_t n_points;
    /* the deformed mesh, caller's frame; face labels index label_names */
    sp_mesh mesh;
    sp_parse_timings seconds;
    /* the frame, and how much to trust the answer */
    sp_parse_frame frame;
    double confidence;      /* calibrated P(family right) for objects of the catalogue
                               (models/calibration.json); NAN when the models carry no
                               calibration */
    int match_none;         /* 1: nothing fits well enough: the confidence times the
                               calibration's in-catalogue probability is under its
                               threshold; the best guess is still given */
    int n_alternatives;
    sp_parse_alternative alternatives[2];
    /* what the confidence and match are computed from (tools/calibrate fits its maps on
       them): the classifier's top cluster probability, the answered family's probability
       less the next family's, log10 of the fit's energy, the fit's unsupported share, the
       retrieved shape's distance in the template's spacings (core/recovery/retrieve.h), how far (log)
       the scan's size lies outside the answered family's collection sizes, and the frame
       search's up margin (clipped to 0..3; where no up was searched the calibration's
       neutral up_margin_not_searched, NAN without a calibration) */
    double features[CAL_FEATURES];
} sp_parse_result;

void sp_parse_result_init(sp_parse_result *r);
void sp_parse_result_clear(sp_parse_result *r);

/* The whole method on one scan. On failure the result is cleared and err says why
 * (SP_EINVAL for a bad scan, naming the problem; SP_ECANCELED when canceled). */
int sp_parse(const sp_models *m, const sp_scan_input *scan, const sp_parse_options *opt,
             sp_parse_result *out, sp_error *err);

#endif
