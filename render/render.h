/* render.h - a parse result as a picture: the scan's points coloured by part label, the
 * fitted template's boxes as outlines and the deformed mesh shaded, side by side (three
 * panels) or overlaid (one), with a title and a legend of the part colours.
 *
 * Owns: sp_render_scene (what one result folder holds, in the canonical object frame;
 * freed by sp_render_scene_clear). Promises: reads only the files named below, draws only
 * into the caller's picture; no printing, no state.
 *
 * A result folder is what `scanparse parse|fit --out DIR` or `scanparse-local parse --out
 * DIR` writes: the template JSON (`STEM.template.json`, the reply header, from the client;
 * `template.json` from scanparse-local), the labelled points (`STEM.labels.ply` or
 * `points.ply`) and the deformed mesh (`STEM.mesh.ply` or `mesh.ply`; optional). The
 * boxes come from the JSON (canonical boxes and their transform to the scan's frame), so
 * the view is object-relative: +Y up, the object's front (+Z) towards azimuth 0.
 *
 * Colours: label i of the result's label list gets sp_points_label_colour(i) in every
 * panel and in the legend (points and mesh files are matched to it by label name). */
#ifndef SP_RENDER_H
#define SP_RENDER_H

#include "image.h"
#include "mesh.h"

#define SP_RENDER_MAX_BOXES 64

typedef struct {
    int n_labels;
    char labels[SP_MESH_MAX_LABELS][SP_LABEL_NAME_MAX];
    size_t n_points;
    float *xyz;             /* n_points, canonical frame; owned */
    int32_t *point_label;   /* n_points indices into labels, -1 none; owned */
    int n_boxes;
    float box[SP_RENDER_MAX_BOXES][8][3]; /* corners (bit k of the index: +axis k) */
    int box_label[SP_RENDER_MAX_BOXES];
    sp_mesh mesh;           /* canonical frame, face labels index labels; owned */
    char title[160];        /* "chair_four_legs (chair), energy 0.0123" */
} sp_render_scene;

/* Reads the result in dir; stem selects one result when the folder holds several
 * (NULL: the only one). On failure *s is empty and err names the file and the problem. */
int sp_render_scene_load(const char *dir, const char *stem, sp_render_scene *s, sp_error *err);
void sp_render_scene_clear(sp_render_scene *s);
/* Replaces the scene's mesh by a copy of m moved by to_canonical (row-major 4x4; NULL:
 * m is in the canonical frame already), its labels matched to the scene's by name (new
 * names are added to the legend). On failure the scene has no mesh. */
int sp_render_scene_set_mesh(sp_render_scene *s, const sp_mesh *m, const float *to_canonical,
                             sp_error *err);

enum { SP_RENDER_SIDE_BY_SIDE = 0, SP_RENDER_OVERLAY = 1 };

typedef struct {
    float azimuth_deg;   /* about +Y from the front (+Z); 35 by default */
    float elevation_deg; /* above the horizon; 25 by default */
    int panel;           /* side of one square panel in pixels; 360 by default */
    int layout;          /* SP_RENDER_SIDE_BY_SIDE (default) or SP_RENDER_OVERLAY */
    int legend;          /* draw title and legend (default 1) */
} sp_render_options;

void sp_render_options_default(sp_render_options *o);
/* Parses a --view value: front, back, left, right, top, three-quarter (the default), or
 * "AZ,EL" in degrees. 0, or -1 for anything else. */
int sp_render_parse_view(const char *text, sp_render_options *o);

/* Where the object lands: an orthographic camera fitted to the scene's bounds. */
typedef struct {
    float centre[3], right[3], up[3], toward[3]; /* toward: from the object to the eye */
    float scale;                                 /* pixels per unit */
    float px, py;                                /* the picture point of centre */
} sp_camera;

/* The camera of panel `panel` (0 points, 1 boxes, 2 mesh; overlay: 0) in the picture that
 * sp_render_draw makes with options o. */
void sp_render_camera(const sp_render_scene *s, const sp_render_options *o, int panel,
                      sp_camera *cam);
/* p (canonical frame) to picture x, y and depth (smaller nearer). */
void sp_camera_project(const sp_camera *cam, const float p[3], float out[3]);

/* Draws the scene into *out (made here, owned by the caller). */
int sp_render_draw(const sp_render_scene *s, const sp_render_options *o, sp_image *out,
                   sp_error *err);

/* Where panel `panel` lies in the picture sp_render_draw makes: x, y, width, height. */
void sp_render_panel_rect(const sp_render_options *o, int panel, int rect[4]);

/* The colour of label i (-1: none), as everywhere in scanparse. */
void sp_render_label_colour(int label, uint8_t rgb[3]);

#endif
