/* posefree.h - what the pose-free evaluation (tools/evalposefree) and the confidence
 * calibration (tools/calibrate) share: the conditions a scan is handed over in, the
 * held-out halves they draw from, and one scan parsed under a condition with its figures.
 *
 * Conditions (issue 13): a canonical; b turned by a random yaw about up; c Z-up (ROS
 * REP-103) with a random yaw; d the sensor's optical frame (+Y down, +Z forward: canonical
 * turned 180 degrees about X) with a random yaw; e millimetres; f c and e together. A
 * condition is a similarity transform T: caller = s R canonical; the scan's points and its
 * sensor origin go through T, the result is mapped back through T^-1 for the Chamfer.
 *
 * Halves. The classifier's held-out shapes (sp_dataset_split_of = 1) are split again by
 * another hash of the id: half 0 calibrates (tools/calibrate), half 1 is measured
 * (tools/evalposefree). Thresholds are never chosen on what is measured.
 *
 * Owns: nothing beyond the call. */
#ifndef SP_POSEFREE_H
#define SP_POSEFREE_H

#include <stdint.h>

#include "clusterdb.h"
#include "mesh.h"
#include "pipeline.h"

enum { PF_CANONICAL, PF_YAW, PF_ZUP, PF_OPTICAL, PF_MM, PF_ZUP_MM, PF_CONDITIONS };
extern const char *const sp_pf_condition_names[PF_CONDITIONS];

/* Objects of no family (scanparse-gen --families unknown) are split by index as the known
 * shapes are by half: evalposefree measures unknown_0000 to unknown_0059, tools/calibrate
 * fits its maps on those from SP_PF_UNKNOWN_MEASURED on. */
#define SP_PF_UNKNOWN_MEASURED 60

/* The half (0 calibration, 1 measurement) of a held-out shape id. */
int sp_pf_half(const char *shape_id);

typedef struct {
    float rot[9];      /* row-major, canonical -> caller */
    double scale;      /* caller units per metre */
    float up[3];       /* R (0, 1, 0) */
    float front[3];    /* R (0, 0, 1) */
} sp_pf_transform;

/* The transform of a condition, its random yaw drawn from seed. */
void sp_pf_condition(int condition, uint64_t seed, sp_pf_transform *t);

/* The yaw symmetry of a structural type: 1 none, 2 front and back alike, 0 any turn. */
int sp_pf_yaw_fold(const char *structure);

/* The yaw symmetry of a collection shape's own template instance (its best fit in the
 * cluster database, the parameters buildmodels fitted to the whole shape): 0 where its
 * structure is round (sp_pf_yaw_fold); else 4 when a quarter turn about the instance's
 * vertical axis puts every box onto a box of the same size (within 3% of the instance's
 * diagonal), 2 when a half turn does, and otherwise the structure's fold. A dresser on
 * four legs is one box on a symmetric base: nothing in the template tells its front from
 * its back, and a yaw error of half a turn is then the template's symmetry, not the
 * frame search's mistake (the evaluation reports both). */
int sp_pf_shape_fold(const sp_catalogue *cat, const sp_cdb *db, const sp_cdb_shape *s);

/* The held-out shapes to draw from, for the models in models_dir whose cluster database db
 * was read from db_path: with a clean split (tools/lib/split.h) they are not in db but in
 * models_dir/heldout.db, read into held (initialised here; the caller clears it) and
 * *src = held, *exclude = 0: no database shape is to be left out of retrieval. Models older
 * than the split hold them in db itself: *src = db, *exclude = 1 (leave each one's own index
 * out), with a warning on stderr under the tool's name. 0; -1 after saying on stderr why
 * (a database built with its test shapes, an unreadable heldout.db). */
int sp_pf_held_out(const char *tool, const char *models_dir, const sp_cdb *db,
                   const char *db_path, sp_cdb *held, const sp_cdb **src, int *exclude);

typedef struct {
    int ok;                 /* parsed */
    int family_right;
    double part_iou;        /* 0..1 */
    double chamfer;         /* on the unit-diagonal truth, after T^-1 */
    double up_error_deg, yaw_error_deg, scale_error; /* yaw NAN where fold is 0 */
    double yaw_error_strict_deg;  /* the same modulo the structure's fold only */
    double seconds;
    double confidence;      /* NAN without calibration */
    int match_none;
    double features[CAL_FEATURES];
    char family[SP_NAME_MAX];
} sp_pf_outcome;

/* Scans mesh (its labels the family's) from seed, hands it over under t, parses with po
 * (frame auto unless po says otherwise) and measures. fam: the true family's label set,
 * NULL for objects of no family (then only the flags are meaningful); fold as above.
 * full_resolution: the sensor's own 640 x 480 pixels (a depth camera's cloud, about 16
 * times the points) instead of the training scans' 160 x 120 (scan.h). */
int sp_pf_run(const sp_models *m, const sp_mesh *mesh, const sp_family *fam, const char *family,
              int fold, int strict_fold, const sp_pf_transform *t, const sp_parse_options *po, uint64_t seed,
              int full_resolution, sp_pf_outcome *out, sp_error *err);

#endif
