/* chamfer.h - the Chamfer distance the evaluators report (DESIGN.md section 9).
 *
 * Owns: nothing. Promises: the same figure wherever it is printed (evalrecovery,
 * evalscenes): the mean squared nearest-neighbour distance from a to b plus that from b to
 * a, by brute force (the evaluators compare a few thousand samples a side). */
#ifndef SP_CHAMFER_H
#define SP_CHAMFER_H

#include <stddef.h>

/* Symmetric Chamfer of two point sets (xyz triples); 0 for an empty side's term. */
double sp_chamfer_points(const float *a, size_t na, const float *b, size_t nb);

#endif
