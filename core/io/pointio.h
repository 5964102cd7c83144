/* pointio.h - point clouds in the files scanners and point-cloud tools write: PLY, PCD,
 * XYZ text and OBJ vertices; and labelled points written as PLY for people to open.
 *
 * Owns: sp_cloud_file (points as read from a file: its arrays belong to it and are freed
 * by sp_cloud_file_clear) and the LZF decompressor that PCD's binary_compressed needs.
 * Promises: a reader checks the whole file and fails on the first thing wrong with a
 * message naming the file, the line (text) or byte offset (binary) and the problem, and
 * then leaves *out empty; no printing, no state.
 *
 * What the readers take from a file:
 *   PLY  the vertex element (see meshio.h): x y z, an integer `label`, `red green blue`;
 *        faces and other elements are skipped, so a mesh PLY gives its vertices.
 *        `comment label <value> <name>` lines name label values (label_names).
 *   PCD  v0.5 to 0.7, header VERSION FIELDS SIZE TYPE COUNT WIDTH HEIGHT VIEWPOINT POINTS
 *        DATA (VERSION, COUNT, VIEWPOINT, POINTS optional; POINTS must be WIDTH x HEIGHT),
 *        DATA ascii, binary (point by point, little endian) or binary_compressed (two
 *        little-endian uint32, compressed and uncompressed size, then LZF data holding the
 *        fields column by column). Fields x y z (TYPE F, SIZE 4 or 8) are needed; rgb or
 *        rgba (SIZE 4, a packed 0x00RRGGBB as float bits or as an integer) and label (I or
 *        U) are read; any other field is skipped. Bytes after the data are ignored (PCL
 *        pads its files).
 *   XYZ  one point per line: x y z, then any columns (ignored); separated by blanks,
 *        commas or semicolons; `#` starts a comment.
 *   OBJ  the `v` lines (x y z; colour columns ignored); everything else is skipped.
 * Missing depth: a point with a NaN coordinate is dropped unless opt->keep_nan, and
 * counted in n_nan either way (organised PCD scans hold one per pixel without depth). An
 * infinite coordinate is an error. A file that holds no points at all is an error; one
 * whose points are all NaN gives n = 0. */
#ifndef SP_POINTIO_H
#define SP_POINTIO_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "mesh.h"

#define SP_POINTIO_MAX_POINTS ((size_t)50000000)
#define SP_POINTIO_MAX_FILE_BYTES ((size_t)4 << 30)
#define SP_PCD_MAX_FIELDS 64

typedef struct {
    size_t n;                /* points held */
    float *xyz;              /* n xyz triples */
    int32_t *label;          /* n labels (SP_LABEL_NONE: none), or NULL when the file has none */
    uint8_t *rgb;            /* n rgb triples, or NULL when the file has no colour */
    size_t n_file;           /* points in the file */
    size_t n_nan;            /* of those, points with a NaN coordinate */
    uint32_t width, height;  /* PCD's organised layout; otherwise n_file x 1 */
    /* label_names[v] names label value v ("" where the file gave no name); n_label_names
     * is one more than the largest named value (PLY label comments only). */
    int n_label_names;
    char label_names[SP_MESH_MAX_LABELS][SP_LABEL_NAME_MAX];
} sp_cloud_file;

typedef struct {
    int keep_nan;            /* keep points with NaN coordinates (default: drop them) */
} sp_points_options;

/* Reads path by extension (.ply, .pcd, .xyz, .obj; any case) into *out
 * (need not be initialised; old content is not freed). opt may be NULL (defaults). On
 * success the caller owns *out (sp_cloud_file_clear); on failure *out is empty. */
int sp_points_read(const char *path, const sp_points_options *opt, sp_cloud_file *out,
                   sp_error *err);
/* The same readers over len bytes at data (not kept; no NUL needed), the format chosen by
 * name's extension as for a path; name stands for the path in messages. */
int sp_points_read_mem(const char *name, const void *data, size_t len,
                       const sp_points_options *opt, sp_cloud_file *out, sp_error *err);
int sp_points_read_ply(const char *path, const sp_points_options *opt, sp_cloud_file *out,
                       sp_error *err);
int sp_points_read_pcd(const char *path, const sp_points_options *opt, sp_cloud_file *out,
                       sp_error *err);
int sp_points_read_xyz(const char *path, const sp_points_options *opt, sp_cloud_file *out,
                       sp_error *err);
int sp_points_read_obj(const char *path, const sp_points_options *opt, sp_cloud_file *out,
                       sp_error *err);

void sp_cloud_file_clear(sp_cloud_file *c); /* frees the arrays, leaves an empty struct */

/* Writes n points as binary little-endian PLY with x y z (float), red green blue (uchar)
 * and label (int) per vertex, plus a `comment label <i> <name>` line per non-empty
 * names[i]. label may be NULL (all -1); rgb may be NULL, and the colour then comes from
 * the label (sp_points_label_colour). A failed write removes the partial file. */
int sp_points_write_ply(const char *path, const float *xyz, size_t n, const int32_t *label,
                        const uint8_t *rgb, const char *const *names, int n_names,
                        sp_error *err);

/* The same with each point's part instance: `property int part` after label (part may be
 * NULL: then it is the plain file above) and a `comment part <i> <name>` line per non-empty
 * part_names[i] (the template's node names, which part values index). */
int sp_points_write_ply_parts(const char *path, const float *xyz, size_t n,
                              const int32_t *label, const int32_t *part,
                              const char *const *names, int n_names,
                              const char *const *part_names, int n_parts, sp_error *err);

/* A distinct, readable colour for each small label value (repeating after 16); grey for
 * SP_LABEL_NONE. */
void sp_points_label_colour(int32_t label, uint8_t rgb[3]);

enum { SP_PCD_ASCII, SP_PCD_BINARY, SP_PCD_BINARY_COMPRESSED };

/* Writes n points as PCD 0.7 (fields x y z, and rgb as packed float when rgb is not NULL),
 * unorganised (WIDTH n, HEIGHT 1), in the given DATA form. binary_compressed is written as
 * LZF literal runs only (valid LZF that any reader takes, not smaller than the data). */
int sp_points_write_pcd(const char *path, const float *xyz, const uint8_t *rgb, size_t n,
                        int data, sp_error *err);

/* Decompresses an LZF stream (liblzf's format, as PCL writes it) of n_in bytes into
 * exactly n_out bytes at out. Fails (SP_EFORMAT) on a stream that runs out mid-item,
 * refers back before the start of the output, would write past n_out bytes, or ends
 * before n_out bytes; the message gives the stream offset of the bad item. */
int sp_lzf_decompress(const uint8_t *in, size_t n_in, uint8_t *out, size_t n_out,
                      sp_error *err);

#endif
