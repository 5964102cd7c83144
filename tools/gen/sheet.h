/* sheet.h - the contact sheet of the procedural collection: one row per family, the first
 * shapes of each (index 0, 1, ...) rendered side by side and coloured by part label, the
 * family's name and its labels (in their colours) at the start of the row, each shape's
 * style under it.
 *
 * Owns: nothing. Promises: the same sheet from the same arguments; writes only path. */
#ifndef SP_GEN_SHEET_H
#define SP_GEN_SHEET_H

#include <stdint.h>

#include "error.h"

/* Renders `columns` shapes of each of the n_families families (indices into the gen
 * family table) at tile x tile pixels each and writes the PNG to path. */
int sp_gen_sheet_write(const char *path, const int *families, int n_families, int columns, int tile,
                       uint64_t seed, sp_error *err);

#endif
