/* gltf.h - a labelled mesh as glTF 2.0 binary (.glb), the format AR backends and 3D tools
 * load.
 *
 * Owns: nothing (the mesh is the caller's; buffers are freed before returning).
 * Promises: the file follows the glTF 2.0 specification (checked with Khronos'
 * gltf-validator where it can be had, tests/test_gltf.c): metres, +Y up, front +Z, as
 * glTF expects; no printing, no state; a failed write removes the partial file.
 *
 * Layout of what is written:
 *   scene 0 -> node 0 "scanparse" (the object; extras.canonical_to_caller holds the
 *   row-major 4x4 taking the file's frame to the scan's, when the caller gave one)
 *   -> one child node per part label that has faces, named after the part, each with its
 *   own mesh of exactly one triangle primitive (POSITION and NORMAL float32, uint32
 *   indices) and its own material (named after the part, base colour the part's colour,
 *   sp_points_label_colour, converted to linear). Faces without a label go to a node
 *   "unlabelled" (grey). A vertex used by several parts is written once per part, so each
 *   part's vertex count is the number of distinct vertices its faces use, in first-use
 *   order; normals are the area-weighted face normals around each vertex within the part.
 *   Nodes and meshes follow the mesh's label order (unlabelled last). */
#ifndef SP_GLTF_H
#define SP_GLTF_H

#include "error.h"
#include "mesh.h"

/* Writes m to path as .glb. When to_caller (row-major 4x4, affine, invertible) is not
 * NULL the mesh is taken to be in the caller's frame and is written in the canonical
 * object frame (+Y up), vertices mapped by the inverse of to_caller, which goes into the
 * root node's extras; NULL writes the vertices as they are. A mesh without faces, or with
 * coordinates that are not finite, is refused (SP_EINVAL). */
int sp_gltf_write(const char *path, const sp_mesh *m, const float *to_caller, sp_error *err);

#endif
