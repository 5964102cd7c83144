/* synth.h - synthetic scans of box templates, for tests, benchmarks and the fitting
 * evaluator: points on the exposed faces of a union of boxes, Gaussian noise relative to
 * the object's size, and optionally part of the object cut away by a random plane (a crude
 * partial scan).
 *
 * Owns: nothing. Promises: deterministic from the seed; no state. */
#ifndef SP_SYNTH_H
#define SP_SYNTH_H

#include <stddef.h>
#include <stdint.h>

#include "geometry.h"

/* Writes up to k xyz triples to xyz and returns how many: k samples on the exposed
 * surface (fewer where faces are buried in other boxes), noise of noise_frac times the
 * boxes' bounding-box diagonal, then, when cut_frac > 0, the cut_frac share of the points
 * furthest along a random direction removed. Returns 0 when memory runs out. */
size_t sp_synth_box_scan(const sp_box *boxes, int n_boxes, size_t k, uint64_t seed,
                         double noise_frac, double cut_frac, float *xyz);

#endif
