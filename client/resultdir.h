/* resultdir.h - the one result folder of scanparse: what `scanparse fit|parse`, the
 * Python client's save() and scanparse-local write, and `scanparse render` draws.
 *
 *   template.json  the reply header as the daemon sends it (PROTOCOL.md section 4: template
 *                  {name, family, params, boxes in the canonical frame, to_caller}, labels,
 *                  clusters, retrieved, models, timings_ms, ...), its frame list left out
 *   points.ply     the points sent, with part label and colour (binary PLY), and
 *   points.pcd     the same as binary PCD (x y z rgb: the part colours) for PCL / ROS
 *   boxes.obj/.ply the fitted boxes in the scan's frame (to_caller applied), labelled
 *   mesh.obj/.ply  the deformed retrieved mesh in the scan's frame (parse), parts as
 *                  groups / face labels
 *   mesh.glb       the same as glTF 2.0 binary in the object's frame (parse)
 *
 * and for a scene (`scanparse scene`, `scanparse-local scene`) objects.json, scene.ply,
 * scene.obj, frame.ply [, completed.ply] (sp_scenedir_write). Several scans at once go to
 * DIR/<stem>/ each.
 *
 * Owns: nothing. Prints one "wrote: PATH" line per file on stdout. */
#ifndef SP_CLIENT_RESULTDIR_H
#define SP_CLIENT_RESULTDIR_H

#include <stddef.h>

#include "proto.h"

/* Writes a fit or parse reply (decoded r, its header frame) with the n points sent (xyz,
 * the caller's frame) into dir (created when missing). 0, or -1 with msg saying what. */
int sp_resultdir_write(const char *dir, const sp_proto_frame *header, const sp_proto_reply *r,
                       const float *xyz, size_t n, char *msg, size_t cap);

/* A scene (PROTOCOL.md, scene reply): objects.json (the reply header, each object with its
 * fitted boxes), scene.ply and scene.obj (the recovered meshes in place of their points,
 * the rest of the frame kept), frame.ply (the frame's points with depth, label = object
 * index, -1 background) and, when the reply has inferred points, completed.ply. xyz, rgb
 * (may be NULL) and n are the frame as sent. 0, or -1 with msg saying what. */
int sp_scenedir_write(const char *dir, const sp_proto_frame *header,
                      const sp_proto_scene_reply *s, const float *xyz, const uint8_t *rgb,
                      size_t n, char *msg, size_t cap);

/* Several scans at once (`parse A.ply B.pcd DIR/`): the point files named, a folder
 * standing for its .ply, .pcd, .xyz and .obj files (sorted by name). */
typedef struct {
    int n, cap;
    char **paths; /* owned */
    int from_folder; /* some entry came from a folder: results go to OUT/<stem>/ */
} sp_scan_list;

/* Adds arg (a file, or a folder's point files); -1 with msg when a folder cannot be read
 * or holds none. */
int sp_scan_list_add(sp_scan_list *l, const char *arg, char *msg, size_t cap);
void sp_scan_list_clear(sp_scan_list *l);
/* A file's name without folder and extension ("scans/chair.pcd" -> "chair"). */
void sp_scan_stem(const char *path, char *out, size_t cap);
/* "[3/40] scans/chair.pcd" on stderr when it is a terminal (nothing otherwise). */
void sp_scan_progress(int i, int n, const char *path);

#endif
