/* sample.h - points drawn uniformly over the surface of a labelled mesh.
 *
 * Owns: sp_samples (the points, each with its face's label and the face's index; arrays
 * belong to the struct and are freed by sp_samples_clear). Promises: area-weighted and
 * uniform within each triangle (a face is picked with probability proportional to its
 * area, then a point by the square-root trick, p = (1 - sqrt(r1)) a + sqrt(r1) (1 - r2) b
 * + sqrt(r1) r2 c); one seed gives the same points, bit for bit, on every run; faces of
 * zero area are never picked; no state, no I/O. */
#ifndef SP_SAMPLE_H
#define SP_SAMPLE_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "mesh.h"

#define SP_SAMPLE_MAX_POINTS ((size_t)50000000)

typedef struct {
    size_t n;
    float *xyz;      /* n xyz triples */
    int32_t *label;  /* n labels: the label of the face each point lies on */
    uint32_t *face;  /* n face indices */
} sp_samples;

/* Draws n points (1 to SP_SAMPLE_MAX_POINTS) on m into *out (need not be initialised; old
 * content is not freed). Fails when m has no face of positive, finite area or n is out of
 * range. On success the caller owns *out (sp_samples_clear); on failure *out is empty. */
int sp_sample_surface(const sp_mesh *m, size_t n, uint64_t seed, sp_samples *out,
                      sp_error *err);
void sp_samples_clear(sp_samples *s); /* frees the arrays, leaves an empty struct */

#endif
