/* field.h - the network's input: a truncated distance field of a scan on a fixed grid.
 *
 * Owns: nothing between calls. A build reads the points (and the sensor origin, when
 * known) and writes SP_FIELD_CHANNELS x R x R x R floats into the caller's buffer; its
 * scratch space is the caller's (sp_field_build_in) or allocated and freed inside the call
 * (sp_field_build). Promises: a pure function of its arguments, no static state, no I/O:
 * any number of threads may build at once, each with its own output and workspace.
 *
 * The grid (sp_field_grid_fit): R voxels a side (R = resolution, default 32), cubic. Let
 * lo, hi be the bounding box of the points and e = max over axes of (hi - lo), the box's
 * longest side. The cube has side L = e * R / (R - 2 * margin) (margin in voxels, default
 * 2), so a voxel is h = e / (R - 2 * margin) wide, and is centred on the box's centre
 * (lo + hi) / 2: the points span the central R - 4 = 28 voxels along their longest axis
 * and lie at least `margin` voxels from the cube's faces on every axis. Voxel (x, y, z)
 * has its centre at grid.lo + h * (x + 0.5, y + 0.5, z + 0.5) in the points' frame.
 *
 * Layout: out[c][z][y][x], that is C x D x H x W with D along the points' z, H along y, W
 * along x: index ((c * R + z) * R + y) * R + x.
 *
 * Channel 0, distance: min(d, tau) / tau, with d the Euclidean distance from the voxel's
 * centre to the nearest point and tau = truncation voxels (default 3) * h, so values lie
 * in [0, 1] and are exactly 1 from tau on. With a sensor origin it is signed: negative
 * (-min(d, tau) / tau) where the voxel is unknown, positive where it is known.
 * Channel 1, known mask: with a sensor origin, 1 where the voxel is known, 0 where it is
 * unknown. Known = seen empty (some point's ray from the sensor passes wholly through it
 * before reaching the point: free space) or holding a point (observed surface).
 * Unknown = everything else: behind the surface, occluded, or beside the object where no
 * point's ray passes (rays that hit nothing leave no point, so they carve nothing).
 * Without a sensor origin nothing can be carved: channel 0 is the unsigned distance and
 * channel 1 is 1 everywhere, as if every voxel were known; such a field equals the signed
 * one with its channel 0 made absolute and its mask set to 1.
 *
 * How: every point updates the exact distance of the 3 x 3 x 3 voxels around its own,
 * which makes every voxel within 1.5 h of a point exact; then, inside the band of voxels
 * that can come out below tau (those within ceil(tau / h + 0.5) - 1 voxels of a point's
 * voxel; all others are 1 outright), a forward and a backward raster sweep pass each
 * voxel's nearest point on to its 26 neighbours (vector propagation). That is exact for
 * most voxels and off by at most about a tenth of a voxel for a few (measured against
 * brute force in tests/test_field.c). Free space: a 3D DDA walk (Amanatides and Woo)
 * along the ray from the sensor to a point, marking each voxel the ray leaves before it
 * reaches the point. Rays are walked one per occupied half-voxel cell (the first point
 * in each cell of a grid twice as fine sends its ray, the others none): rays that close
 * together cross nearly the same voxels, and a dense scan has many to a voxel. For 20k
 * points on a ball this leaves under 1% of the known voxels uncarved compared with one
 * ray per point, at less than half the cost; carve_every_point = 1 walks every ray.
 * Cost: about 27 n + 26 * (band) distance evaluations and one DDA walk (at most 3 R
 * steps) per ray. */
#ifndef SP_FIELD_H
#define SP_FIELD_H

#include <stddef.h>

#include "error.h"

#define SP_FIELD_CHANNELS 2
#define SP_FIELD_MIN_RESOLUTION 4
#define SP_FIELD_MAX_RESOLUTION 256

typedef struct {
    int resolution;            /* R, default 32 */
    float margin_voxels;       /* default 2; 0 <= margin and R - 2 * margin >= 1 */
    float truncation_voxels;   /* tau / h, default 3; > 0 */
    int carve_every_point;     /* 0 (default): one ray per half-voxel cell (see above) */
} sp_field_options;

/* Where a field lies: voxel (x, y, z) spans lo + voxel * [x, x+1] x [y, y+1] x [z, z+1]. */
typedef struct {
    float lo[3];
    float voxel;
    int resolution;
} sp_field_grid;

void sp_field_options_default(sp_field_options *opt);
int sp_field_options_check(const sp_field_options *opt, sp_error *err);

/* Floats in a field's output (SP_FIELD_CHANNELS * R^3) and bytes of workspace it needs. */
size_t sp_field_size(const sp_field_options *opt);
size_t sp_field_work_size(const sp_field_options *opt);

/* The grid described above for n points. SP_EINVAL when n == 0, a coordinate is not
 * finite or all points coincide (no extent to scale by). */
int sp_field_grid_fit(const float *xyz, size_t n, const sp_field_options *opt,
                      sp_field_grid *grid, sp_error *err);

/* Builds the field of n points (xyz triples) into out (sp_field_size floats), on the grid
 * sp_field_grid_fit gives, signed when sensor_origin is not NULL. Allocates its workspace
 * and frees it before returning. On failure out is untouched: SP_EINVAL (as for
 * sp_field_grid_fit, or a non-finite origin), SP_ELIMIT (n over INT32_MAX), SP_ENOMEM. */
int sp_field_build(const float *xyz, size_t n, const float *sensor_origin,
                   const sp_field_options *opt, float *out, sp_error *err);

/* The same with the caller's grid (NULL: fit it; a given grid's resolution must equal the
 * options') and workspace (at least sp_field_work_size bytes, 4-byte aligned); no
 * allocation. Points outside a given grid still count as nearest points (their distances
 * are exact) but carve only inside the grid and mark no voxel. */
int sp_field_build_in(const float *xyz, size_t n, const float *sensor_origin,
                      const sp_field_options *opt, const sp_field_grid *grid, void *work,
                      size_t work_size, float *out, sp_error *err);

/* The field of the same points (and sensor) turned half a turn about the grid's y axis,
 * x -> -x and z -> -z, from src's (resolution R, SP_FIELD_CHANNELS channels) into dst,
 * which must not overlap it. The grid is centred on the points' box, so the turned
 * points' grid is src's mirrored, and each voxel's value is the mirrored voxel's: what
 * sp_field_build gives on the turned points, but for the few voxels whose distance the
 * raster sweeps (which run in one order on either grid) leave inexact, where it is as near
 * the true distance as a build (tests/test_field.c: 43 of 32,768 voxels, within 0.08
 * voxel). Costs a copy instead of a build. */
void sp_field_half_turn(const float *src, int resolution, float *dst);

#endif
