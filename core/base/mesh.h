/* mesh.h - triangle meshes with a part label per face, and labelled point sets.
 *
 * Owns: sp_mesh (vertices, triangles, a label per face, the label names) and sp_labelled
 * points. Promises: a mesh's arrays are owned by the mesh and freed by sp_mesh_clear;
 * growth functions keep the mesh valid on failure (nothing half-added); no state. */
#ifndef SP_MESH_H
#define SP_MESH_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "geometry.h"

#define SP_MESH_MAX_LABELS 64
#define SP_LABEL_NAME_MAX 48
#define SP_LABEL_NONE (-1) /* a face or point without a part label */

typedef struct {
    size_t n_vertices, cap_vertices;
    float *v;             /* xyz triples */
    size_t n_faces, cap_faces;
    uint32_t *f;          /* vertex index triples (triangles) */
    int32_t *face_label;  /* one per face: an index into label_names, or SP_LABEL_NONE */
    int n_labels;
    char label_names[SP_MESH_MAX_LABELS][SP_LABEL_NAME_MAX];
} sp_mesh;

/* An empty mesh (all zero): valid to grow, query and clear. */
void sp_mesh_init(sp_mesh *m);
void sp_mesh_clear(sp_mesh *m);

/* Appends a vertex; returns its index through *index. */
int sp_mesh_add_vertex(sp_mesh *m, float x, float y, float z, uint32_t *index, sp_error *err);

/* Appends a triangle with a label (SP_LABEL_NONE or an index from sp_mesh_label). Vertex
 * indices must exist. */
int sp_mesh_add_face(sp_mesh *m, uint32_t a, uint32_t b, uint32_t c, int32_t label,
                     sp_error *err);

/* The index of a label name, added when new; -1 with err when the table is full or the
 * name is empty or too long. */
int sp_mesh_label(sp_mesh *m, const char *name, sp_error *err);

/* Appends all of src to dst, mapping src's labels by name. */
int sp_mesh_append(sp_mesh *dst, const sp_mesh *src, sp_error *err);

sp_bounds sp_mesh_bounds(const sp_mesh *m);
double sp_mesh_area(const sp_mesh *m);

#endif
