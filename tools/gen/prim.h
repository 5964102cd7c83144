/* prim.h - parametric primitives that append closed, labelled triangle surfaces to an
 * sp_mesh: the kit every family of the procedural collection is built from.
 *
 * Owns: nothing; faces and vertices go into the caller's mesh. Promises: every primitive
 * is a closed, edge-manifold surface with consistent outward winding (counter-clockwise
 * seen from outside), also under a mirroring placement (a transform with negative
 * determinant flips the winding back); no state, no I/O, no randomness.
 *
 * Each primitive is built in its own local frame, welded (coincident grid points, such as
 * the poles of a lathe or the collapsed corners of a box, become one vertex and the faces
 * they flatten are dropped) and only then placed by an affine map, so its vertices are
 * shared inside the primitive but never with another primitive: a shape is a union of
 * closed parts that may overlap, as in most man-made mesh collections.
 *
 * Errors are sticky: the builder keeps the first failure (out of memory, a bad argument)
 * in rc and err, and every later call does nothing, so a family can emit a whole shape
 * and check once at the end. */
#ifndef SP_GEN_PRIM_H
#define SP_GEN_PRIM_H

#include <stdint.h>

#include "error.h"
#include "mesh.h"

/* An affine map p -> a p + t (a row-major 3x3). */
typedef struct {
    double a[9];
    double t[3];
} sp_xform;

sp_xform sp_xform_identity(void);
sp_xform sp_xform_translate(double x, double y, double z);
sp_xform sp_xform_scale(double x, double y, double z);
/* Right-handed rotation by angle (radians) about axis 0 (x), 1 (y) or 2 (z). */
sp_xform sp_xform_rotate(int axis, double angle);
/* The map that applies b first, then a. */
sp_xform sp_xform_mul(sp_xform a, sp_xform b);
/* A rotation taking +Y to the direction d (need not be unit), then a move to origin. */
sp_xform sp_xform_along(const double origin[3], const double d[3]);
/* A rotation taking +Z to the direction z and +Y to the part of y_hint square to it (the
 * roll of a wing or a spoke), then a move to origin. */
sp_xform sp_xform_frame(const double origin[3], const double z[3], const double y_hint[3]);
void sp_xform_apply(const sp_xform *x, const double p[3], double out[3]);

/* The builder: where faces go, with which label, and the sticky error. */
typedef struct {
    sp_mesh *mesh;
    int32_t label; /* label of the faces emitted next (set it between parts) */
    int rc; /* 0, or the code of the first failure */
    sp_error *err; /* may be NULL */
} sp_prim;

void sp_prim_init(sp_prim *p, sp_mesh *mesh, sp_error *err);
/* Records a failure of the caller's own (a part it cannot build) unless one is kept. */
void sp_prim_fail(sp_prim *p, int code, const char *what);

/* A box of size sx, sy, sz centred on the local origin, its edges and corners rounded
 * with radius (clamped to the smallest half-size; 0 gives a sharp box of 12 faces) in
 * `segments` steps per quarter circle (1 gives a chamfer). */
void sp_prim_box(sp_prim *p, sp_xform xf, double sx, double sy, double sz, double radius,
                 int segments);

/* The surface of revolution of a profile about local +Y: n (r, y) pairs, r >= 0. The
 * profile runs from the axis (r = 0) back to the axis, the solid on its left when r points
 * right and y up (counter-clockwise for a solid cylinder: bottom centre, bottom rim, top
 * rim, top centre); points on the axis become poles. A cup is one profile: outside up,
 * over the rim, inside down to the inner floor. `segments` around the axis. */
void sp_prim_lathe(sp_prim *p, sp_xform xf, const double *ry, int n, int segments);

/* The same for a profile loop that never touches the axis (a lamp shade's wall, a ring):
 * n (r, y) pairs of a closed polygon, counter-clockwise (solid on the left), r > 0. */
void sp_prim_lathe_loop(sp_prim *p, sp_xform xf, const double *ry, int n, int segments);

/* A cylinder along local +Y from y = 0 to y = h, radius r0 at the bottom and r1 at the
 * top (a truncated cone when they differ; r1 = 0 is a cone). */
void sp_prim_cylinder(sp_prim *p, sp_xform xf, double r0, double r1, double h, int segments);

/* A cone along local +Y: base radius r at y = 0, apex at y = h. */
void sp_prim_cone(sp_prim *p, sp_xform xf, double r, double h, int segments);

/* A (tapered) cylinder from point a (radius ra) to point b (radius rb), in the frame xf. */
void sp_prim_rod(sp_prim *p, sp_xform xf, const double a[3], const double b[3], double ra,
                 double rb, int segments);

/* An ellipsoid centred on the local origin with semi-axes rx, ry, rz. */
void sp_prim_ellipsoid(sp_prim *p, sp_xform xf, double rx, double ry, double rz, int segments);

/* A torus about local +Z in the XY plane: tube radius r around a circle of radius R,
 * from angle a0 to a1 (radians, measured from +X towards +Y). A full turn (a1 - a0 >= 2 pi)
 * is a closed ring; an arc is capped flat at both ends (a mug handle). */
void sp_prim_torus(sp_prim *p, sp_xform xf, double R, double r, double a0, double a1, int seg_major,
                   int seg_minor);

/* A round tube of radius r swept along a polyline of n >= 2 points (xyz triples), the
 * cross-section carried along by parallel transport, capped flat at both ends. */
void sp_prim_tube(sp_prim *p, sp_xform xf, const double *pts, int n, double r, int segments);

/* One cross-section of a loft: at local z, the profile scaled by (sx, sy) and moved by
 * (dx, dy). */
typedef struct {
    double z, sx, sy, dx, dy;
} sp_section;

/* A simple polygon profile (n (x, y) pairs in the local XY plane, either orientation,
 * concave allowed) lofted along local +Z through n_sec sections of increasing z, capped
 * at both ends: extrusions (two equal sections), tapered and swept wings (the tip section
 * smaller and moved back), L-shaped tops, bent backs (sections moved along y). */
void sp_prim_loft(sp_prim *p, sp_xform xf, const double *xy, int n, const sp_section *sec,
                  int n_sec);

/* A straight extrusion of the profile from z = 0 to z = depth. */
void sp_prim_extrude(sp_prim *p, sp_xform xf, const double *xy, int n, double depth);

#endif
