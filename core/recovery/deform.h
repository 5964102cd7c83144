/* deform.h - template-based deformation (paper section 4.2.1): a shape fitted by template
 * boxes B1 is morphed so that its boxes land on the boxes B2 of another fit of the same
 * template, by box-wise skinning:
 *
 *   q -> sum_i w_i(q) A_i(q) / sum_i w_i(q),   A_i(q) = c2_i + diag(l2_i / l1_i) (q - c1_i),
 *   w_i(q) = exp(-(d(q, B1_i) / D)^2 / sigma^2)
 *
 * with d the distance to the solid source box and D the source boxes' bounding-box diagonal
 * (the normalised frame of DESIGN.md 7), followed by a global scale and shift per axis that
 * puts the result's bounding box onto the target boxes' bounding box, keeping the margins
 * the points had around the source boxes (scaled with them).
 *
 * Owns: nothing. Promises: connectivity is never touched (vertices move, faces stay); a
 * point inside one source box far from the others follows that box's affine map exactly
 * (up to the global fit, which is the identity when the boxes already agree); equal source
 * and target boxes leave every point where it was. */
#ifndef SP_DEFORM_H
#define SP_DEFORM_H

#include <stddef.h>

#include "geometry.h"

#define SP_DEFORM_SIGMA 0.05f /* weight fall-off, in units of the source diagonal */

/* Moves n points (xyz triples, in place). src and dst hold n_boxes corresponding boxes.
 * Degenerate source boxes (a size <= 0) map by translation on that axis. global_fit
 * enables the final bounding-box fit. */
void sp_deform_points(const sp_box *src, const sp_box *dst, int n_boxes, float *xyz, size_t n,
                      int global_fit);

#endif
