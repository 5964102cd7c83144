/* scene.h - whole sensor frames: many objects per call (paper 5.5, scene completion).
 *
 * Owns: the scene input types (sp_scene_box, sp_scene_input), the options and
 * sp_scene_result (per-object parse results in the scene's frame, a label per frame point,
 * the merged mesh of the recovered objects, the inferred points of scan completion), all
 * of whose arrays belong to the result (sp_scene_result_clear). Promises: sp_scene_parse
 * reads the models and the input and writes only the result and the error; objects are
 * parsed in parallel on OpenMP threads (each with its own scratch: sp_parse is reentrant);
 * no printing, no static state. One object's failure (a box with no points) is reported
 * in that object and never fails the scene; bad input (a box of size 0, a frame of only
 * NaN) fails the call with a message naming the box or the frame.
 *
 * Frames. The scene frame is the sensor's: points as the sensor gave them (organised or
 * not, NaN for missing depth), the sensor at `sensor` (default the origin). up is a
 * direction in that frame; given, or estimated from the dominant horizontal support plane
 * (core/recovery/updir.h) and reported. The level frame has y = up, x = the scene's +X made level
 * (its +Z when +X is nearly vertical), z = x cross y: for a camera frame (x right, y down,
 * z forward) with up = -Y that is x right, y up, z towards the camera, and for a frame
 * whose up is +Y already it is the scene frame itself.
 *
 * Boxes. A box is what a detector hands over: its centre (scene frame), its size along
 * its own axes (width x, height along up, depth z; metres), its yaw (radians, the turn of
 * its front, +z, about up from the level frame's +z; the convention of sp_pose_from_box),
 * and optionally a family. An object's points are the valid frame points inside its box
 * (grown by box_margin on its sides and top),
 * less those within floor_margin of its bottom face (the floor or table it stands on) and
 * those on the support plane (the estimated one, or, with up given, the plane found within
 * 10 degrees of it) where that plane passes within 8 cm of the box's bottom; "on" the plane
 * is within the estimate's tolerance or 2.5 sigma of the plane's own measured depth noise
 * at the point's range (sp_plane.noise_k), whichever is larger, at most 8 cm. They are moved to the
 * canonical object frame (+Y up, front +Z, resting on y = 0) by the box's pose, parsed
 * (sp_parse), and the result comes back in the scene frame. Where boxes overlap, each
 * object is fitted to all the points of its box; a point's label goes to the object whose
 * fitted parts are nearest to it (the deeper box on a tie). The floor-level points left out
 * of a fit are labelled too where its fitted parts reach them (within 2 cm, or the floor's
 * noise there: leg tips).
 *
 * Unknown yaw (yaw_unknown). The box's orientation modulo 90 degrees is taken from its
 * points: on an organised frame, the circular mean (of four times the angle) of the
 * azimuths of its near-vertical surface normals, weighted by their horizontal part; else
 * (or with fewer than 50 such points) the yaw of the smallest-area rectangle around the
 * points seen from above. Then
 * yaw_hypotheses turns about up spaced evenly from it are each parsed; the lowest energy of
 * the chosen fit (sp_parse's terms.total) wins, and the chosen yaw is reported. Man-made objects stand square to their footprint, so 4 hypotheses find the
 * front up to the object's own symmetry.
 *
 * Scan completion (complete). Points are sampled on each recovered mesh (four per observed
 * point of the object, 2,000 to 50,000), and those farther than complete_distance from
 * every valid frame point are kept as inferred: the scan densified where it saw nothing.
 * The completed scan is the frame's valid points (observed) followed by the inferred ones. */
#ifndef SP_SCENE_H
#define SP_SCENE_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "mesh.h"
#include "pipeline.h"
#include "updir.h"

#define SP_SCENE_MAX_BOXES 128          /* boxes in one call */
#define SP_SCENE_MIN_OBJECT_POINTS 32   /* fewer points in a box: that object is not parsed */
#define SP_SCENE_MAX_HYPOTHESES 36
#define SP_SCENE_NO_DEPTH (-2)          /* point_object of a NaN point */
#define SP_SCENE_BACKGROUND (-1)        /* point_object of a point outside every object */

typedef struct {
    float centre[3];                    /* scene frame */
    float size[3];                      /* width, height (along up), depth: > 0 */
    float yaw;                          /* radians about up */
    char family[SP_NAME_MAX];           /* a family hint, or "" */
} sp_scene_box;

typedef struct {
    const float *xyz;                   /* n xyz triples, scene frame; NaN: no depth */
    size_t n;
    uint32_t width, height;             /* an organised frame's layout (width x height = n), or 0 */
    int has_up;
    float up[3];                        /* any length > 0 */
    float sensor[3];                    /* the sensor origin, scene frame */
    const sp_scene_box *boxes;
    int n_boxes;
} sp_scene_input;

typedef struct {
    sp_parse_options parse;             /* for every object (seed, top_k, mesh, cancel ...) */
    int threads;                        /* objects parsed at once; 0: OpenMP's default */
    int yaw_unknown;
    int yaw_hypotheses;                 /* 1 .. SP_SCENE_MAX_HYPOTHESES, default 4 */
    int complete;                       /* scan completion */
    float complete_distance;            /* metres, default 0.02 */
    float floor_margin;                 /* metres above a box's bottom face dropped, default 0.02 */
    float box_margin;                   /* metres a box is grown by on its sides and top when
                                           its points are chosen, default 0.03: a detector's
                                           box is tight, and half of a noisy face on it would
                                           fall outside */
    float up_warn_deg;                  /* a given up this far from the support plane's normal
                                           gets a warning, default 25 */
    sp_updir_options updir;             /* the up estimate (and the check of a given up) */
    const int *exclude_shapes;          /* per box, a collection shape to leave out of its
                                           retrieval (evaluations), or NULL */
} sp_scene_options;

void sp_scene_options_default(sp_scene_options *o);

typedef struct {
    int code;                           /* 0: parsed; else an sp_error code: not parsed */
    char message[256];                  /* why not, naming the box */
    size_t n_points;                    /* frame points given to the parse */
    size_t n_support;                   /* points in the box dropped as floor / support */
    float yaw;                          /* the yaw used: the box's, or the chosen one */
    int n_hypotheses;                   /* yaws tried (1 unless yaw_unknown) */
    float hypothesis_yaw[SP_SCENE_MAX_HYPOTHESES];
    double hypothesis_score[SP_SCENE_MAX_HYPOTHESES]; /* the fit's energy; INFINITY where
                                                         the parse failed */
    float pose[16];                     /* scene -> canonical object frame (row-major) */
    sp_parse_result result;             /* in the scene frame; point_labels index the
                                           object's own points (n_points of them) */
} sp_scene_object;

typedef struct {
    float up[3];                        /* unit, the one used */
    int up_estimated;                   /* 1: from the support plane; 0: given */
    int has_plane;
    sp_plane plane;                     /* the support plane found (estimated, or the check) */
    float up_disagreement_deg;          /* given up vs plane normal; NAN when not measured */
    char warning[256];                  /* "" or a note for the caller (a doubtful up) */
    float level[9];                     /* rows: the level frame's x, y (= up), z */
    int n_objects;
    sp_scene_object *objects;           /* n_objects, owned */
    size_t n_points;                    /* = input n */
    int32_t *point_object;              /* n: object index, SP_SCENE_BACKGROUND or _NO_DEPTH */
    int32_t *point_label;               /* n: index into that object's label_names, or -1 */
    sp_mesh mesh;                       /* the recovered objects' meshes, scene frame */
    int32_t *face_object;               /* mesh.n_faces: the object of each face */
    size_t n_inferred;                  /* scan completion */
    float *inferred_xyz;                /* 3 n_inferred */
    int32_t *inferred_object;           /* n_inferred */
    int32_t *inferred_label;            /* n_inferred: index into the object's label_names */
    double seconds;
} sp_scene_result;

void sp_scene_result_init(sp_scene_result *r);
void sp_scene_result_clear(sp_scene_result *r);

/* Parses every box of the scene. SP_EINVAL for bad input (no valid point, a bad box, a
 * zero up, an up that cannot be estimated), SP_ELIMIT over SP_SCENE_MAX_BOXES or
 * SP_PARSE_MAX_POINTS, SP_ENOMEM, SP_ECANCELED. On failure *out is cleared. */
int sp_scene_parse(const sp_models *m, const sp_scene_input *in, const sp_scene_options *opt,
                   sp_scene_result *out, sp_error *err);

/* The merged scene (the paper's Fig. 8): the objects' meshes in place of their points plus
 * every frame point whose point_object is SP_SCENE_BACKGROUND, written by extension: .ply
 * (binary, faces coloured by object, background points in rgb or grey) or .obj (faces
 * grouped by part label, background points as vertices). rgb (3 n) may be NULL. */
int sp_scene_write_merged(const char *path, const float *xyz, const uint8_t *rgb, size_t n,
                          const int32_t *point_object, const sp_mesh *mesh,
                          const int32_t *face_object, sp_error *err);

/* The completed scan as PLY: the valid frame points (label 0: observed) and the inferred
 * points (label 1: inferred), coloured by that flag. */
int sp_scene_write_completed(const char *path, const float *xyz, size_t n,
                             const float *inferred, size_t n_inferred, sp_error *err);

/* The pose of a box of the scene: scene -> canonical object frame, given the level frame
 * (rows x, up, z). Exposed for tools that build scenes. */
void sp_scene_box_pose(const float level[9], const sp_scene_box *b, float pose[16]);

/* The level frame of an up direction (unit), rows x, up, z, as described above. */
void sp_scene_level_frame(const float up[3], float level[9]);

#endif
