/* shapelist.h - the list of a shape collection's shapes, as tools/buildmodels reads it: from
 * DIR/collection.json (as tools/gen writes it: {"shapes": [{id, family, type, style,
 * file}, ...]} or a bare array), or, for a user's own collection without one, from
 * DIR/<family>/<shape>.{obj,off,ply} (the family is the folder's name; sorted by family,
 * then file).
 *
 * Owns: the list's array (sp_shape_list.e, grown by sp_shape_list_read, freed by
 * sp_shape_list_clear). Promises: every entry has an id, a source and a family; a
 * manifest's shape that lacks one is an error naming the file and the shape's index. */
#ifndef SP_SHAPELIST_H
#define SP_SHAPELIST_H

#include "clusterdb.h"
#include "error.h"

typedef struct {
    char id[SP_CDB_ID_MAX];
    char source[SP_CDB_SOURCE_MAX]; /* relative to the collection folder */
    char family[SP_NAME_MAX];
    char type[SP_NAME_MAX];
    char style[SP_NAME_MAX];
} sp_shape_entry;

typedef struct {
    sp_shape_entry *e;
    int n, cap;
} sp_shape_list;

/* Appends DIR's shapes to out (collection.json when it is readable, else the folders).
 * 0, or an error code with err naming the file or folder. */
int sp_shape_list_read(const char *dir, sp_shape_list *out, sp_error *err);
/* Frees out's array and empties it. */
void sp_shape_list_clear(sp_shape_list *out);

#endif
