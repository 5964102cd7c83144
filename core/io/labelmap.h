/* labelmap.h - a user's part names and the family's: the collection's labels.json.
 *
 * A collection's meshes name their parts (OBJ groups, PLY/OFF face labels) as their
 * authors did ("Back_LP"); the templates know each family's part labels
 * (models/templates/families.json: chair {back, seat, leg, arm}). DIR/labels.json maps the
 * one to the other, {"Back_LP": "back", "Cushion": "seat", ...}; a name mapped to "" (or
 * null) is no part. buildmodels checks every mesh against its family with the map (and
 * refuses a mesh whose parts are not the family's, naming the file and the group), the
 * recovery code applies the same map to the mesh it retrieves and keeps only the family's
 * labels, so no reply carries a label outside the family's.
 *
 * Owns: sp_labelmap (fixed arrays). Promises: no state; errors name the file and entry. */
#ifndef SP_LABELMAP_H
#define SP_LABELMAP_H

#include "error.h"
#include "mesh.h"
#include "template.h"

#define SP_LABELMAP_MAX 256

typedef struct {
    int n;
    char from[SP_LABELMAP_MAX][SP_LABEL_NAME_MAX];
    char to[SP_LABELMAP_MAX][SP_LABEL_NAME_MAX];   /* "" : no part */
} sp_labelmap;

/* Reads collection_dir/labels.json into *out; no such file is an empty map (0). SP_EFORMAT
 * naming the file and the entry for anything but an object of strings (or nulls). */
int sp_labelmap_read(const char *collection_dir, sp_labelmap *out, sp_error *err);

/* Renames m's labels by the map; a label mapped to "" becomes a name no family has
 * (its faces then count as no part). */
void sp_labelmap_apply(const sp_labelmap *map, sp_mesh *m);

/* Whether every label that a face of m carries (after the map) is one of family f's.
 * SP_EINVAL otherwise: "PATH: group "Back_LP" (120 faces) is not a part label of chair
 * (back, seat, leg, arm): rename it, or map it in DIR/labels.json ({"Back_LP": "back"})". */
int sp_labelmap_check(const sp_labelmap *map, const sp_mesh *m, const sp_family *f,
                      const char *path, const char *collection_dir, sp_error *err);

/* Keeps only the family's labels: m's label table becomes f's labels in f's order and
 * every face whose label is not one of them gets SP_LABEL_NONE. */
int sp_labelmap_restrict(sp_mesh *m, const sp_family *f, sp_error *err);

#endif
