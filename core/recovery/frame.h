/* frame.h - the object frame of a scan that came without a pose: which way is up, where the
 * front faces, and what unit the numbers are in (DESIGN.md 7b).
 *
 * Owns: the names of ups and units (sp_frame_parse_up, sp_units_parse), the up candidates
 * of a scan (sp_frame_candidates) and the poses built from an (up, yaw, scale) hypothesis.
 * Promises: pure functions of their arguments; no allocation beyond scratch freed before
 * return, no static mutable state, no I/O. Choosing among the hypotheses needs the
 * classifier and the fitter and is sp_parse's (core/recovery/pipeline.c): this module proposes,
 * the method decides.
 *
 * Up candidates. A given up (a vector, or a name: `+y`, `+z` for ROS REP-103 frames,
 * `camera` for an optical frame, +Y down and +Z forward, that is up = -Y) is the only
 * candidate. Otherwise the six signed axes of the caller's frame, then the scan's own axes
 * where they differ from those by more than 10 degrees: the normal of its dominant plane (RANSAC,
 * core/recovery/updir, any orientation: a seat, a top, a side, a floor), then, in the plane at
 * right angles to it, the sides of the smallest rectangle around the points seen along
 * that normal; these three axes, both ways, are six candidates. The principal axes of the
 * points' covariance add theirs where they differ from those by more than 15 degrees (a
 * bottle or a lamp has no dominant plane but a long axis). A candidate within
 * SP_FRAME_SNAP_DEG of an axis of the caller's frame is snapped onto it: robots and
 * cameras give frames whose axes are the world's, and the data's estimate is a degree or
 * two off. With a sensor origin, candidates that would put the sensor more than 30
 * degrees below the object's horizon are dropped: sensors look down at objects far more
 * often than up (and one that is under an object sees only its bottom).
 *
 * Priors. The classifier was trained on upright scans only and is often as sure of an
 * upside-down or lying turn as of the upright one, so each candidate carries a prior, by
 * which its classifier probability is multiplied: the caller's +Y (mesh files, PCN,
 * ShapeNet) 1, +Z (ROS) 0.95, any other 0.6 (a given up: 1). With a sensor origin the
 * prior is the sensor's times a milder one of the frame (1 for +Y, +Z and the optical
 * frame's -Y, else 0.8): 1 where the sensor sees the object from 5 to 60 degrees above
 * the up's horizon, 0.6 from higher, 0.3 from lower. Optical frames (-Y up) need
 * `up: camera` or a sensor origin to win over +Y reliably.
 *
 * Yaw. About each up, the level frame (sp_frame_level) and the yaw that squares the points
 * seen from above with its axes (sp_frame_footprint_yaw, mod 90 degrees: man-made objects
 * stand square to their footprint) give yaw0; hypotheses are yaw0 + k 45 degrees, k = 0..7 (the
 * 45s serve round objects, which have no footprint direction). A round footprint with one
 * protrusion (a mug's handle) gives yaw_protrusion, which the frame search tries instead
 * of the 45s. The pose of a hypothesis,
 * sp_frame_pose, maps the caller's frame to the canonical object frame (+Y up, front +Z,
 * metres, resting on y = 0, centred in x and z) with the convention of sp_pose_from_box:
 * the object's front points along yaw about up from the level frame's +z. */
#ifndef SP_FRAME_H
#define SP_FRAME_H

#include <stddef.h>

#include "error.h"

#define SP_FRAME_MAX_UPS 12
#define SP_FRAME_YAWS 8          /* coarse yaw hypotheses about each up */
#define SP_FRAME_SNAP_DEG 4.0f   /* a data up this close to a frame axis becomes that axis */

/* How a scan without a pose is read: its frame is estimated (auto, the default) or it is
 * taken to be canonical already (today's behaviour for callers who know their frame). */
typedef enum { SP_FRAME_AUTO = 0, SP_FRAME_CANONICAL = 1 } sp_frame_mode;

/* The unit of a scan's coordinates; auto compares the scan's size with the families'. */
typedef enum { SP_UNITS_AUTO = 0, SP_UNITS_M, SP_UNITS_CM, SP_UNITS_MM } sp_units;

/* "auto", "canonical" -> mode; SP_EINVAL naming the word otherwise. */
int sp_frame_mode_parse(const char *s, sp_frame_mode *out, sp_error *err);
const char *sp_frame_mode_name(sp_frame_mode m);

/* "m", "cm", "mm", "auto"; SP_EINVAL naming the word otherwise. */
int sp_units_parse(const char *s, sp_units *out, sp_error *err);
const char *sp_units_name(sp_units u);
/* Metres per unit (1, 0.01, 0.001); 1 for auto. */
double sp_units_scale(sp_units u);
/* The unit whose scale this is (within 1%), or SP_UNITS_AUTO when none. */
sp_units sp_units_of_scale(double metres_per_unit);

/* An up given by name or vector: "+y", "-y", "+z", "-z", "+x", "-x", "camera" (= -y),
 * "ros" (= +z), or "x,y,z" (any non-zero length; made unit). SP_EINVAL with the reason. */
int sp_frame_parse_up(const char *s, float up[3], sp_error *err);

/* The level frame of a unit up: rows x, up, z (right-handed), x the caller's +X made
 * level (+Z where +X is nearly vertical); for up = +Y the identity. */
void sp_frame_level(const float up[3], float level[9]);

/* The yaw (radians, mod pi/2, in [0, pi/2)) that squares the points seen along up with
 * the axes of up's level frame (at most 4000 points looked at): the turn whose
 * projections on the two level axes have the least entropy, i.e. where the points gather
 * on the fewest lines across and along. A filled rectangle's edges, a box's visible faces
 * seen from a corner (an L) and an airplane's fuselage and wings (a cross) all come out
 * square; the smallest-area rectangle, used before, put a cross at 45 degrees. */
float sp_frame_footprint_yaw(const float level[9], const float *xyz, size_t n);

/* The yaw (radians, mod pi/2, in [0, pi/2)) that puts what sticks out of a round footprint
 * (a mug's handle, a kettle's spout) on an axis of up's level frame: 1 with *yaw set, 0
 * when the points seen along up are not a circle with one protrusion, neither all of them
 * nor those above the lowest quarter of the height (a teacup's handle lies inside its
 * saucer's circle). The footprint's entropy gives a round body no direction; its handle
 * is the one there is. */
int sp_frame_protrusion_yaw(const float level[9], const float *xyz, size_t n, float *yaw);

typedef struct {
    int n;
    float up[SP_FRAME_MAX_UPS][3];     /* unit, caller's frame */
    float yaw0[SP_FRAME_MAX_UPS];      /* footprint yaw about each considered up
                                          (sp_frame_footprint_yaw; 0 for the others) */
    float yaw_protrusion[SP_FRAME_MAX_UPS]; /* sp_frame_protrusion_yaw's, where has_protrusion */
    unsigned char has_protrusion[SP_FRAME_MAX_UPS];
    float prior[SP_FRAME_MAX_UPS];     /* how often scans come with this up, in (0, 1] */
    int from_plane;                    /* 1: the first axes came from a dominant plane */
} sp_frame_candidates;

/* An up whose prior is below this share of the best up's is not considered further (its
 * yaws are not computed, the frame search neither classifies nor fits it): its prior alone
 * costs it 3 log(1 / share) (3.2) in the frame search's turn score, more than the fits of
 * distinct turns differ by on evalposefree's calibration half, so its fits were time spent
 * for nothing (in practice the ups that put the sensor below the object's horizon). */
#define SP_FRAME_CONSIDER_SHARE 0.35f

/* Whether candidate u of fc is considered (SP_FRAME_CONSIDER_SHARE). */
int sp_frame_up_considered(const sp_frame_candidates *fc, int u);

/* The up candidates of n points (see above); given_up (unit) or NULL, sensor (caller's
 * frame) or NULL. SP_EINVAL for fewer than 8 points or points all at one spot; SP_ENOMEM. */
int sp_frame_candidates_find(const float *xyz, size_t n, const float *given_up,
                             const float *sensor, sp_frame_candidates *out, sp_error *err);

/* The pose (caller -> canonical, row-major 4x4) of a hypothesis: canonical =
 * scale * Ry(-yaw) * level * p, then moved so the points' bounds rest on y = 0 and are
 * centred in x and z. */
void sp_frame_pose(const float level[9], float yaw, double scale, const float *xyz, size_t n,
                   float pose[16]);

/* The angle between two directions in degrees (0 to 180). */
float sp_frame_angle_deg(const float a[3], const float b[3]);

/* The smallest angle (degrees, 0 to 180) between yaws a and b modulo 2 pi / fold
 * (fold 1: no symmetry; 2: front and back alike; 4: square). */
float sp_frame_yaw_error_deg(float a, float b, int fold);

#endif
