/* scenefile.h - the boxes file of a scene: what a detector hands over, as JSON.
 *
 *   {"up": [0, -1, 0],                          optional: the frame's up direction
 *    "boxes": [{"centre": [x, y, z], "size": [w, h, d], "yaw": 0.3,   radians, or
 *               "yaw_deg": 17,  "family": "chair", "name": "the office chair"}, ...]}
 *
 * centre in the frame's coordinates, size and yaw as in scene.h; family, name and yaw are
 * optional (yaw 0); "yaw" and "yaw_deg" exclude each other; any other member is refused,
 * so a misspelt key never goes unnoticed. Owns: sp_scene_boxes (the boxes and their names,
 * fixed arrays). Promises: no state; errors name the box and the member. */
#ifndef SP_SCENEFILE_H
#define SP_SCENEFILE_H

#include "scene.h"

typedef struct {
    int n;
    sp_scene_box boxes[SP_SCENE_MAX_BOXES];
    char names[SP_SCENE_MAX_BOXES][64];
    int has_up;
    float up[3];
} sp_scene_boxes;

/* Parses JSON text (len bytes) into *out; SP_EFORMAT naming what is wrong, SP_ELIMIT over
 * SP_SCENE_MAX_BOXES boxes. */
int sp_scene_boxes_parse(const char *text, size_t len, sp_scene_boxes *out, sp_error *err);
/* The same from a file (SP_EIO when it cannot be read); messages start with the path. */
int sp_scene_boxes_read(const char *path, sp_scene_boxes *out, sp_error *err);

#endif
