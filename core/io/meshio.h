/* meshio.h - reading and writing sp_mesh as OBJ, OFF and PLY, and the one PLY codec that
 * the point readers (pointio) share. meshio.c holds OBJ, OFF, the mesh side of PLY and the
 * choice by extension; ply.c the PLY codec; textscan.c the text scanner both use.
 *
 * Owns: nothing beyond the meshes and sp_ply buffers it fills, which belong to the caller.
 * Promises: every reader checks the whole file and, on the first thing wrong, fails with a
 * message naming the file, the line (text) or byte offset (binary) and the problem; the
 * output is then cleared, so nothing half-built is ever returned. No printing, no state.
 *
 * Conventions (what a file means here):
 *
 * OBJ  `v x y z [...]` (extra columns ignored); `f` with three or more corners, each `i`,
 *      `i/t`, `i//n` or `i/t/n`, 1-based or negative (relative to the vertices read so
 *      far); polygons become triangle fans (0,k,k+1). A face may only name vertices defined
 *      above it. Labels: `o name` and `g name` set the label of the faces that follow (the
 *      whole rest of the line, trimmed, is the name; `#` starts a comment anywhere). Once a
 *      file has had an `o` line, `g` lines no longer change the label: exporters such as
 *      Blender write the part as `o Back` and then `g Back_Back_Material`, and the part is
 *      what we want. Faces before any name, or after a bare `g`, get SP_LABEL_NONE. vt, vn,
 *      vp, usemtl, mtllib, s, l, p and the free-form geometry statements are ignored; any
 *      other statement is an error. The writer puts faces without a label first, then one
 *      `g <label>` line per label (every label of the mesh, in index order, so a round trip
 *      keeps label indices) followed by that label's faces.
 *
 * OFF  `OFF` (also COFF, NOFF, CNOFF: extra vertex columns ignored), counts on the header
 *      line or the next, `#` comments anywhere, faces `k i1 .. ik [colour]` (colour columns
 *      ignored), polygons as fans. OFF carries no labels: faces read get SP_LABEL_NONE and
 *      the writer drops labels.
 *
 * PLY  ascii, binary_little_endian and binary_big_endian. Element `vertex` needs x, y, z
 *      (any numeric type); other vertex properties are skipped by their declared types,
 *      except an integer `label`, and `red green blue` (also `diffuse_red` ...; uchar as is,
 *      other integers clamped to 0..255, floats scaled by 255) which the point readers use.
 *      Element `face` needs a list `vertex_indices` (or `vertex_index`) of any integer
 *      count and index types, and may carry an integer `label`. Other elements are skipped.
 *      Label values are integers, negative meaning "no label". A header line
 *      `comment label <value> <name>` (value 0..SP_MESH_MAX_LABELS-1, name the rest of
 *      the line) names a label value; unnamed values are named by their decimal digits
 *      ("0", "1", ...). A mesh gets the label names of every named value and every value
 *      used, in increasing value order, so a file written here reads back with the same
 *      label indices. When faces carry no label but vertices do, a face takes the label
 *      most of its corners carry, ties going to the earliest corner (for a triangle: the
 *      label shared by two corners, else the first corner's). The writers write one such
 *      comment per label and a face (or vertex) `int label` property with the label
 *      index, -1 for none.
 */
#ifndef SP_MESHIO_H
#define SP_MESHIO_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "mesh.h"

/* Limits of the readers, checked before anything is allocated for the counts a header
 * claims. Above them a reader fails with SP_ELIMIT. */
#define SP_MESHIO_MAX_FILE_BYTES ((size_t)4 << 30)   /* whole files are read into memory */
#define SP_MESHIO_MAX_VERTICES ((size_t)50000000)
#define SP_MESHIO_MAX_TRIANGLES ((size_t)100000000)  /* after polygons are triangulated */
#define SP_MESHIO_MAX_CORNERS 1024                   /* corners of one polygon */

/* Reads path into *out (which need not be initialised; any old content is not freed),
 * choosing the format by extension (.obj, .off, .ply, any case). On success *out is a
 * valid mesh owned by the caller (sp_mesh_clear) with at least one face; on failure it is
 * an empty mesh and err says what and where. */
int sp_mesh_read(const char *path, sp_mesh *out, sp_error *err);
/* The same readers over len bytes at data (not kept; no NUL needed), the format chosen by
 * name's extension as for a path; name stands for the path in messages. */
int sp_mesh_read_mem(const char *name, const void *data, size_t len, sp_mesh *out,
                     sp_error *err);
int sp_mesh_read_obj(const char *path, sp_mesh *out, sp_error *err);
int sp_mesh_read_off(const char *path, sp_mesh *out, sp_error *err);
int sp_mesh_read_ply(const char *path, sp_mesh *out, sp_error *err);

/* Writes m to path by extension (.obj, .off, .ply: binary little endian). A failed write
 * removes the partial file. */
int sp_mesh_write(const char *path, const sp_mesh *m, sp_error *err);
int sp_mesh_write_obj(const char *path, const sp_mesh *m, sp_error *err);
int sp_mesh_write_off(const char *path, const sp_mesh *m, sp_error *err);
int sp_mesh_write_ply(const char *path, const sp_mesh *m, int binary, sp_error *err);

/* ---- The PLY codec, shared with pointio ------------------------------------------- */

/* What a PLY file holds, as read: arrays owned by the struct (sp_ply_clear). */
typedef struct {
    size_t n_vertices;
    float *xyz;               /* n_vertices xyz triples */
    int32_t *vertex_label;    /* n_vertices labels, or NULL when vertices carry none */
    uint8_t *rgb;             /* n_vertices rgb triples, or NULL */
    size_t n_nan;             /* vertices with a NaN coordinate (kept in xyz) */
    size_t n_triangles;       /* faces as triangle fans; 0 unless faces were asked for */
    uint32_t *tri;            /* n_triangles index triples */
    int32_t *face_label;      /* n_triangles labels (the polygon's), or NULL */
    /* names[v] names label value v ("" when the file gave no name); n_names is one more
     * than the largest named value. */
    int n_names;
    char names[SP_MESH_MAX_LABELS][SP_LABEL_NAME_MAX];
} sp_ply;

enum {
    SP_PLY_FACES = 1,      /* read the face element too (else it is skipped) */
    SP_PLY_ALLOW_NAN = 2   /* accept NaN coordinates (missing depth) and count them */
};

/* Reads a PLY file. Infinite coordinates are always an error, NaN ones unless
 * SP_PLY_ALLOW_NAN. On failure *out is empty. */
int sp_ply_read(const char *path, int flags, sp_ply *out, sp_error *err);
int sp_ply_read_mem(const char *name, const void *data, size_t len, int flags, sp_ply *out,
                    sp_error *err);
void sp_ply_clear(sp_ply *p);

/* What to write: borrowed arrays; NULL ones are left out of the file (a NULL label array
 * is written as no property). names[i] (n_names of them) names label value i. */
typedef struct {
    const float *xyz;
    size_t n_vertices;
    const uint8_t *rgb;
    const int32_t *vertex_label;
    const uint32_t *tri;      /* NULL: no face element */
    size_t n_triangles;
    const int32_t *face_label;
    const char *const *names;
    int n_names;
    int binary;               /* 1: binary_little_endian, 0: ascii */
    /* optional: a part instance per vertex (`property int part`, after label), and the
     * name of each part value (`comment part <i> <name>` lines) */
    const int32_t *vertex_part;
    const char *const *part_names;
    int n_part_names;
} sp_ply_out;

int sp_ply_write(const char *path, const sp_ply_out *p, sp_error *err);

#endif
