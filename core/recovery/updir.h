/* updir.h - the up direction of a sensor frame, from its dominant horizontal support plane
 * (a floor or a table top), by a robust (RANSAC) plane fit.
 *
 * Owns: sp_plane (a plane n . p + d = 0 with n the unit up normal) and the estimator's
 * options. Promises: a pure function of (points, options): the same seed gives the same
 * plane; NaN points (missing depth) are skipped; no allocation beyond a scratch sample
 * freed before return, no state, no I/O.
 *
 * The method. Up to max_samples valid points are drawn (by seed). RANSAC draws point
 * triples; a triple's plane is a candidate only when its normal, turned towards the
 * sensor, lies within max_tilt_deg of the prior up (a camera held roughly level sees the
 * floor below it: in a camera frame with y down, the prior is -Y). Among candidates, the
 * one with most points within tolerance wins, and is refitted to those inliers by least
 * squares (the normal is the smallest-eigenvalue eigenvector of their covariance). The
 * normal finally points towards the sensor: a support plane is seen from above. Walls are
 * refused by the tilt prior, not by size: an office frame's largest plane is often a
 * wall. A prior of (0, 0, 0) allows any orientation (the largest plane wins).
 *
 * Organised frames (width x height = n, row-major pixels): a point then counts for a plane
 * only where its own surface, from its pixel neighbours (normal_step pixels away each
 * side), faces the plane's way within normal_max_deg. Without it a tilted plane that cuts
 * a wall or two along a line can outscore a small, noisy floor (a Kinect's floor at 4 m
 * is a few per cent of the frame and 2 cm thick). */
#ifndef SP_UPDIR_H
#define SP_UPDIR_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"

#define SP_UPDIR_MIN_INLIERS 50   /* fewer points on the best plane: no plane found */

typedef struct {
    float normal[3];     /* unit, pointing up (towards the sensor's side) */
    float d;             /* normal . p + d = 0 on the plane */
    size_t inliers;      /* sampled points within tolerance of the final plane */
    size_t sampled;      /* valid points the estimate looked at */
    float tilt_deg;      /* angle between normal and the prior (0 without a prior) */
    float noise_k;       /* the plane's depth noise: sigma(r) = noise_k r^2 at range r from
                            the sensor, from the spread of the points near it (median of
                            |distance| / r^2, times 1.4826); 0 when not measured */
} sp_plane;

typedef struct {
    int iterations;      /* RANSAC triples, default 400 */
    float tolerance;     /* inlier distance (metres), default 0.025 */
    float prior[3];      /* expected up; default (0, -1, 0): a camera frame, y down */
    float max_tilt_deg;  /* default 45 */
    float sensor[3];     /* the sensor origin: the normal points towards it; default 0 */
    size_t max_samples;  /* default 20000 */
    uint64_t seed;       /* default 1 */
    uint32_t width, height;  /* organised layout, or 0 (see above) */
    int normal_step;     /* pixels, default 3 */
    float normal_max_deg; /* default 30 */
} sp_updir_options;

void sp_updir_options_default(sp_updir_options *o);

/* Fits the support plane of n points (xyz triples; NaN points skipped). SP_EINVAL when
 * fewer than SP_UPDIR_MIN_INLIERS valid points lie on any plane within the tilt prior
 * (the message says how many were valid and what the best plane held), or an option is
 * out of its domain; SP_ENOMEM. On failure *out is zeroed. */
int sp_updir_estimate(const float *xyz, size_t n, const sp_updir_options *o, sp_plane *out,
                      sp_error *err);

/* The unit surface normal at pixel i of an organised frame (w x h, row-major xyz), from
 * the points step pixels left, right, above and below; 0 when one is missing (NaN) or
 * off the image, 1 with out filled. */
int sp_updir_pixel_normal(const float *xyz, uint32_t w, uint32_t h, size_t i, int step,
                          float out[3]);

/* The angle in degrees between two directions (0 to 180; 180 for a zero vector). */
float sp_updir_angle_deg(const float a[3], const float b[3]);

#endif
