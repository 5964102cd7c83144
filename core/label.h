/* label.h - part labels from fitted boxes, and how they are scored.
 *
 * Owns: nothing. Promises: pure functions; labels are small integers chosen by the caller
 * (for example the index of a part name in its family's label list). */
#ifndef SP_LABEL_H
#define SP_LABEL_H

#include <stddef.h>

#include "geometry.h"

/* Each point takes the label of its nearest box (paper 4.2: labels from the fitted
 * template). Nearest by distance to the solid box, so a point inside a box belongs to it;
 * where boxes overlap, the box whose surface is further (the point is deeper inside) wins.
 * out gets n labels. */
void sp_label_by_boxes(const sp_box *boxes, const int *box_labels, int n_boxes,
                       const float *xyz, size_t n, int *out);

/* ShapeNet-part IoU of one shape: the mean over the family's labels (0 .. n_labels-1) of
 * |pred = l and truth = l| / |pred = l or truth = l|, a label absent from both counting 1.
 * Points whose truth is negative (unlabelled) are left out. */
double sp_part_iou(const int *pred, const int *truth, size_t n, int n_labels);

#endif
