/* bvh.h - a bounding-volume hierarchy over a mesh's triangles, for ray casting.
 *
 * Owns: a copy of the triangles in leaf order (first vertex and two edges, ready for the
 * Moller-Trumbore test), the tree nodes, and the map from leaf order back to the mesh's
 * face indices. The mesh is read once, at build time, and not kept: the caller may change
 * or free it afterwards (though a scan of it then needs a new hierarchy).
 *
 * Promises: built once by sp_bvh_new, never changed after; every query is a pure function
 * of the hierarchy and its arguments, with its traversal stack on the caller's stack, so
 * any number of threads may query one hierarchy at once without locks. No I/O, no static
 * state.
 *
 * The tree is split by the surface area heuristic over 16 centroid bins per axis (all
 * three axes tried), with leaves of at most 8 triangles; below depth 56 it falls back to
 * halving, which bounds the depth (and the traversal stack) for any input. */
#ifndef SP_BVH_H
#define SP_BVH_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "geometry.h"
#include "mesh.h"

typedef struct sp_bvh sp_bvh;

/* The nearest hit along a ray: origin + t * dir is the hit point (t in units of dir's
 * length, so with an unnormalised dir t is not a distance); u, v are the barycentric
 * coordinates of the hit on the face (weights of its second and third vertex); face is
 * the index of the face in the mesh the hierarchy was built from. */
typedef struct {
    float t;
    float u, v;
    uint32_t face;
} sp_bvh_hit;

/* Builds the hierarchy of m's triangles. Returns it, owned by the caller (free with
 * sp_bvh_destroy), or NULL with err filled in: SP_EINVAL when a face names a missing
 * vertex or a vertex is not finite, SP_ENOMEM. A mesh without faces gives a valid, empty
 * hierarchy that no ray hits. Degenerate (zero-area) faces are kept and never hit. */
sp_bvh *sp_bvh_new(const sp_mesh *m, sp_error *err);
void sp_bvh_destroy(sp_bvh **self);                 /* frees and sets *self = NULL */

/* The nearest hit with t_min < t < t_max of the ray origin + t * dir; returns 1 and fills
 * *hit when there is one, 0 (hit untouched) when not. Faces are hit from either side.
 * dir need not be normalised but must not be zero. */
int sp_bvh_intersect(const sp_bvh *b, const float origin[3], const float dir[3], float t_min,
                     float t_max, sp_bvh_hit *hit);

/* The ray-triangle test the hierarchy uses (Moller-Trumbore, both sides, barycentric
 * tests widened by 1e-6 so that a ray through a shared edge or vertex hits at least one of
 * the faces there). Returns 1 and fills *t, *u, *v when t_min < t < t_max. */
int sp_ray_triangle(const float origin[3], const float dir[3], const float a[3],
                    const float b[3], const float c[3], float t_min, float t_max, float *t,
                    float *u, float *v);

/* The face nearest to p within max_dist (a distance in mesh units; INFINITY for no limit):
 * returns 1 and sets *face (the mesh's face index) and *dist (the Euclidean distance from p
 * to the face), 0 when no face is that close. Degenerate faces count as their points. */
int sp_bvh_nearest(const sp_bvh *b, const float p[3], float max_dist, uint32_t *face,
                   float *dist);

size_t sp_bvh_face_count(const sp_bvh *b);
size_t sp_bvh_node_count(const sp_bvh *b);
int sp_bvh_depth(const sp_bvh *b);                  /* levels below the root, 0 for a leaf */
sp_bounds sp_bvh_bounds(const sp_bvh *b);           /* of all faces; empty when none */

#endif
