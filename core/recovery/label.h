/* label.h - part labels and part instances from fitted boxes, and how they are scored.
 *
 * Owns: nothing beyond the buffers a function says it allocates and frees itself.
 * Promises: pure functions; labels are small integers chosen by the caller (for example
 * the index of a part name in its family's label list), part instances are box (template
 * node) indices. */
#ifndef SP_LABEL_H
#define SP_LABEL_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "geometry.h"
#include "mesh.h"

/* Each point's nearest box (its part instance, paper 4.2: labels from the fitted template).
 * Nearest by distance to the solid box, so a point inside a box belongs to it; where boxes
 * overlap, the box whose surface is further (the point is deeper inside) wins. out gets n
 * box indices (-1 only when n_boxes is 0). */
void sp_label_nearest_box(const sp_box *boxes, int n_boxes, const float *xyz, size_t n,
                          int *out);

/* Each point takes the label of its nearest box (sp_label_nearest_box). out gets n labels. */
void sp_label_by_boxes(const sp_box *boxes, const int *box_labels, int n_boxes,
                       const float *xyz, size_t n, int *out);

/* Where a point's label comes from (models/label_sources.json chooses one per family). */
typedef enum {
    SP_LABELS_BOXES = 0, /* the nearest fitted box (sp_label_by_boxes) */
    SP_LABELS_MESH,      /* the nearest face of the deformed retrieved mesh (sp_label_by_mesh),
                            the box where no face is near enough */
    SP_LABELS_FUSED,     /* sp_label_fuse */
    SP_LABEL_SOURCES
} sp_label_source;

/* "boxes", "mesh", "fused"; and back (-1 for an unknown name). */
const char *sp_label_source_name(sp_label_source s);
int sp_label_source_parse(const char *name);

/* Each point takes the label of the nearest face of m (face labels as they are) when that
 * face lies within max_dist of it, else -1. */
int sp_label_by_mesh(const sp_mesh *m, const float *xyz, size_t n, float max_dist, int *out,
                     sp_error *err);

/* The fusion rule: a point keeps its box label, except where the mesh gives another label
 * (mesh[i] >= 0) and a box of that label lies within `near` of the point (solid distance):
 * then the mesh's label wins. So the mesh moves the borders between neighbouring boxes (a
 * round mug body's points inside the handle's box, a lamp shade's rim), but cannot give a
 * point a part that no fitted box puts near it. */
void sp_label_fuse(const int *box, const int *mesh, const sp_box *boxes, const int *box_labels,
                   int n_boxes, const float *xyz, size_t n, float near, int *out);

/* ShapeNet-part IoU of one shape: the mean over the family's labels (0 .. n_labels-1) of
 * |pred = l and truth = l| / |pred = l or truth = l|, a label absent from both counting 1.
 * Points whose truth is negative (unlabelled) are left out. */
double sp_part_iou(const int *pred, const int *truth, size_t n, int n_labels);

/* The same, also writing each label's own IoU to per_label (n_labels values; -1 for a
 * label absent from both sides, which counts 1 in the mean), so that a report can say
 * which part loses. */
double sp_part_iou_by_label(const int *pred, const int *truth, size_t n, int n_labels,
                            double *per_label);

/* Part-instance IoU of one shape. truth[i] is point i's true instance (any non-negative id;
 * negative: left out), pred[i] its predicted instance (a box index; negative: none).
 * Predicted and true instances are matched one to one, greedily by IoU (the pair of
 * highest IoU first, ties to the lower true id, then the lower predicted id; pairs of IoU
 * 0 never match), and the score is the sum of the matched IoUs over the number of true
 * instances plus the number of unmatched predicted instances that hold a point: a missed
 * instance and a spurious one each count 0. The match ignores labels (it scores the split
 * into instances; sp_part_iou scores the names). 1 when neither side has an instance.
 * Writes *iou; fails only for want of memory. */
int sp_part_instance_iou(const int *pred, const int *truth, size_t n, double *iou,
                         sp_error *err);

/* The part instances of a labelled mesh, for meshes that record none (the procedural
 * collection and most user collections): its pieces (sets of faces joined by shared
 * vertices: the generator never shares a vertex between two primitives) are joined into
 * one instance when they have the same label and their bounding boxes overlap or come
 * within `gap` (mesh units) of each other, so a leg of two pieces is one instance and
 * four separate legs are four. Faces without a label get -1. face_instance gets
 * m->n_faces ids 0 .. *n_instances - 1. */
int sp_mesh_part_instances(const sp_mesh *m, float gap, int32_t *face_instance,
                           int *n_instances, sp_error *err);

#endif
