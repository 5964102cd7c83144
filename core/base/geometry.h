/* geometry.h - axis-aligned boxes and the distances and volumes the fitting energy needs.
 *
 * Owns: the sp_box type (centre and full size; a box with a zero or negative size is
 * empty) and sp_bounds (min and max corners). Promises: pure functions of their
 * arguments, no allocation except where a function says so, no state. */
#ifndef SP_GEOMETRY_H
#define SP_GEOMETRY_H

#include <stddef.h>

typedef struct {
    float c[3]; /* centre */
    float s[3]; /* full size along x, y, z */
} sp_box;

typedef struct {
    float lo[3];
    float hi[3];
} sp_bounds;

/* Distance from p to the surface of b: outside, the Euclidean distance to the box;
 * inside, the distance to the nearest face (so a point is never "free" inside a box). */
float sp_box_surface_distance(const sp_box *b, const float p[3]);

/* Distance from p to the solid box: 0 inside, the Euclidean distance outside. */
float sp_box_solid_distance(const sp_box *b, const float p[3]);

/* Volume, 0 for a box with any non-positive size. */
float sp_box_volume(const sp_box *b);

/* Volume of the intersection of two boxes (0 when they only touch or are apart). */
float sp_box_intersection_volume(const sp_box *a, const sp_box *b);

/* Bounds of the box, and the box of some bounds. */
sp_bounds sp_box_bounds(const sp_box *b);
sp_box sp_bounds_box(const sp_bounds *r);

/* An empty bounds value (lo = +inf, hi = -inf) that any extend makes non-empty. */
sp_bounds sp_bounds_empty(void);
void sp_bounds_extend_point(sp_bounds *r, const float p[3]);
void sp_bounds_extend_box(sp_bounds *r, const sp_box *b);
int sp_bounds_is_empty(const sp_bounds *r);
float sp_bounds_volume(const sp_bounds *r);
float sp_bounds_diagonal(const sp_bounds *r);

/* Bounds of n points stored as xyz triples, and of n boxes. */
sp_bounds sp_bounds_of_points(const float *xyz, size_t n);
sp_bounds sp_bounds_of_boxes(const sp_box *boxes, size_t n);

/* Exact volume of the union of n boxes, and the intersection-over-union of two such unions,
 * by coordinate compression (cost grows as (2n)^3, meant for templates of tens of boxes).
 * Return -1 when scratch memory cannot be had. */
double sp_boxes_union_volume(const sp_box *boxes, size_t n);
double sp_boxes_iou(const sp_box *a, size_t na, const sp_box *b, size_t nb);

/* Samples up to k points uniformly (by area) on the exposed surface of a union of boxes:
 * points on one box's faces that lie strictly inside another box are dropped, so the
 * count may come out below k. Deterministic from seed. Writes xyz triples; returns the
 * count written. Used to make synthetic scans of instantiated templates. */
size_t sp_boxes_sample_surface(const sp_box *boxes, size_t n, size_t k, unsigned long long seed,
                               float *xyz);

/* --- 4x4 transforms ------------------------------------------------------------------ */

/* Transforms are row-major 4x4 matrices of affine maps (last row 0 0 0 1): the point p
 * goes to m[4r] p0 + m[4r+1] p1 + m[4r+2] p2 + m[4r+3] for rows r = 0, 1, 2. Poses
 * (scan -> canonical), to_caller (canonical -> scan) and the renderer's views are such
 * matrices. */

/* out = m p; out may be p. */
void sp_affine_apply(const float m[16], const float p[3], float out[3]);

/* n points of xyz (triples) through m into out; out may be xyz. */
void sp_affine_apply_points(const float m[16], const float *xyz, size_t n, float *out);

/* out = a b: the map that applies b first, then a; out may be a or b. */
void sp_affine_mul(const float a[16], const float b[16], float out[16]);

/* out = the inverse of the affine map m (rotation, scale, shear and translation), worked
 * in double. Returns -1, leaving out alone, when m's 3x3 part is singular relative to its
 * size (|det| <= 1e-9 s^3, s the sum of its nine magnitudes) or not finite; out may be m. */
int sp_affine_invert(const float m[16], float out[16]);

#endif
