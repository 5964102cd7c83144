/* scan.h - a virtual depth camera: partial scans of a mesh, as an RGB-D sensor sees it.
 *
 * Owns: the scan options, the camera view (pose and pinhole intrinsics) and sp_scan, the
 * result: back-projected points in the object's frame, each with the label and index of
 * the face it came from, the sensor origin and the view. Promises: a scan is a pure
 * function of (hierarchy, mesh, options, seed): the same seed gives the same scan bit for
 * bit, on any thread; no static state, no I/O; any number of threads may render at once,
 * from one shared hierarchy and mesh, each into its own sp_scan.
 *
 * The sensor model, per pixel, in this order:
 *   1. A ray through the pixel centre is cast through the hierarchy (the nearest face,
 *      either side). No floor or background is rendered: a real pipeline removes the
 *      support plane before the object reaches us, and rays that miss give no point.
 *   2. Hits beyond the range limits (when set) are lost.
 *   3. Grazing hits, where the ray meets the face more than grazing_max_deg from its
 *      normal, are lost (a structured-light pattern does not come back from them).
 *   4. Depth discontinuities: a hit pixel whose 4-neighbour is a miss or lies more than
 *      edge_jump * (the nearer depth) away in depth is an edge pixel. An edge pixel is
 *      lost with probability edge_drop, or, with probability edge_smear, becomes a
 *      "flying pixel": its depth is moved a uniform fraction of the way to the depth of
 *      its neighbour across the largest jump (only where that neighbour is a hit). Edges
 *      are found on the noise-free depths.
 *   5. Random dropout: any remaining pixel is lost with probability dropout.
 *   6. Axial noise: depth z (along the optical axis) becomes z + N(0, sigma(z)^2) with
 *      sigma(z) = noise_sigma0 + noise_k * z^2, the quadratic growth of structured-light
 *      sensors (Khoshelham and Elberink 2012: a few mm at 1 m, about 4 cm at 5 m for the
 *      Kinect; Nguyen et al. 2012 fit 1.2 mm + 1.9 mm/m^2 (z - 0.4)^2). The point moves
 *      along its pixel's ray. Units are the mesh's (metres in the canonical frame).
 *
 * Random viewpoints (sp_scan_view_random): around and above the object's bounding box
 * centre c, with azimuth uniform in [0, 360) degrees about +Y, elevation uniform in
 * [elev_min_deg, elev_max_deg] above the horizontal plane through c, distance from c
 * uniform in [dist_min, dist_max] bounding-box diagonals; the camera looks at c plus a
 * Gaussian jitter of look_jitter diagonals per axis, with image rows "down" towards -Y
 * (no roll). At 1.5 diagonals the object's bounding sphere spans 39 degrees, inside the
 * 45 degree vertical field of view; jitter may crop it a little, as real scans are.
 *
 * Camera frame: x right, y down, z forward (the optical axis), right-handed; pixel (col,
 * row) has its centre at (col + 0.5, row + 0.5). A camera-frame point q maps to the object
 * frame as eye + rot * q (rot row-major, its columns the camera axes). */
#ifndef SP_SCAN_H
#define SP_SCAN_H

#include <stddef.h>
#include <stdint.h>

#include "bvh.h"
#include "error.h"
#include "geometry.h"
#include "mesh.h"
#include "rng.h"

#define SP_SCAN_ID_MAX 64        /* shape id, terminating NUL included */
#define SP_SCAN_MAX_PIXELS (4096u * 4096u)

/* The resolution for making training data: a quarter of the sensor's in each direction
 * (1/16 of the rays). At the far end of the default distances the object still spans
 * about 50 rows, more than one point per column of a 32^3 distance field, and a scan of
 * a 10k-face mesh takes about a millisecond instead of tens. */
#define SP_SCAN_TRAINING_WIDTH 160
#define SP_SCAN_TRAINING_HEIGHT 120

typedef struct {
    /* Image and optics. Default 640 x 480 pixels, 58 x 45 degrees: the Kinect v1 /
     * PrimeSense Carmine / Xtion depth camera (fx = 577, fy = 579 pixels). */
    int width, height;
    float fov_x_deg, fov_y_deg;

    /* Random viewpoints (see above). Defaults: elevation 10 to 50 degrees, distance 1.5
     * to 3 diagonals, jitter 0.05 diagonals. */
    float elev_min_deg, elev_max_deg;
    float dist_min, dist_max;
    float look_jitter;

    /* Range limits along the optical axis, in mesh units; 0 means none (the default:
     * the collection's objects are scanned at distances relative to their size). */
    float range_min, range_max;

    /* Sensor artefacts (see above). Defaults: noise_k 1.5e-3 per unit (sigma 1.5 mm at
     * 1 m, 13.5 mm at 3 m), noise_sigma0 0, dropout 0.05, grazing_max_deg 80, edge_jump
     * 0.05, edge_drop 0.5, edge_smear 0.3. All zero gives a perfect sensor. */
    float noise_k, noise_sigma0;
    float dropout;
    float grazing_max_deg;       /* 90 or more keeps every hit */
    float edge_jump;             /* 0: no edge artefacts */
    float edge_drop, edge_smear; /* probabilities, edge_drop + edge_smear <= 1 */

    /* Copied into each scan (NULL: empty); at most SP_SCAN_ID_MAX - 1 characters. */
    const char *shape_id;
} sp_scan_options;

/* Where the camera is and how it projects. */
typedef struct {
    float eye[3];           /* sensor origin (the optical centre), object frame */
    float target[3];        /* the point looked at (on the optical axis) */
    float rot[9];           /* camera-to-object rotation, row-major */
    int width, height;
    float fx, fy, cx, cy;   /* pinhole intrinsics in pixels */
} sp_scan_view;

typedef struct {
    size_t n;               /* points */
    float *xyz;             /* n xyz triples, object frame */
    int32_t *label;         /* n: the hit face's label (SP_LABEL_NONE where it has none) */
    uint32_t *face;         /* n: the hit face's index in the mesh */
    uint32_t *pixel;        /* n: row * width + col of the pixel the point came from */
    float origin[3];        /* the sensor origin, = view.eye */
    sp_scan_view view;
    char shape_id[SP_SCAN_ID_MAX];
    uint64_t seed;          /* the seed that made it */
} sp_scan;

/* The defaults above (the full sensor resolution). For training data, set width and
 * height to SP_SCAN_TRAINING_WIDTH and SP_SCAN_TRAINING_HEIGHT. */
void sp_scan_options_default(sp_scan_options *opt);

/* Checks every option against its domain; SP_EINVAL naming the first one that is not. */
int sp_scan_options_check(const sp_scan_options *opt, sp_error *err);

/* A view from eye looking at target, with the options' resolution and field of view and
 * no roll (image "up" as close to +Y as the direction allows; looking straight up or
 * down, towards -Z). SP_EINVAL when eye == target or a value is not finite. */
int sp_scan_view_look_at(const float eye[3], const float target[3],
                         const sp_scan_options *opt, sp_scan_view *view, sp_error *err);

/* A random view of an object with the given bounds, drawn from r as described above. */
int sp_scan_view_random(const sp_bounds *object, const sp_scan_options *opt, sp_rng *r,
                        sp_scan_view *view, sp_error *err);

/* An empty scan (all zero), valid to clear; sp_scan_clear frees and empties it. */
void sp_scan_init(sp_scan *s);
void sp_scan_clear(sp_scan *s);

/* Renders a scan of mesh m (bvh built from it) from a random view drawn from seed (the
 * bounds are the hierarchy's), into *out, which is cleared first. The view and the
 * artefacts draw from two unrelated streams of the seed; the artefacts' is the one
 * sp_scan_render_view uses for the same seed. On failure *out is left empty. SP_EINVAL when
 * bvh and m disagree on the face count or an option is out of its domain; SP_ENOMEM. A
 * scan may have no points (an empty mesh, say); that is not an error. */
int sp_scan_render(const sp_bvh *bvh, const sp_mesh *m, const sp_scan_options *opt,
                   uint64_t seed, sp_scan *out, sp_error *err);

/* The same from a given view (its resolution and intrinsics win over the options');
 * seed drives only the artefacts. */
int sp_scan_render_view(const sp_bvh *bvh, const sp_mesh *m, const sp_scan_options *opt,
                        const sp_scan_view *view, uint64_t seed, sp_scan *out,
                        sp_error *err);

/* The noise standard deviation the options give at depth z. */
float sp_scan_noise_sigma(const sp_scan_options *opt, float z);

#endif
