/* split.h - whether a model set keeps its evaluation shapes out: what the evaluators check
 * before they measure anything (DESIGN.md 9, issue 15).
 *
 * A cluster database written by tools/buildmodels carries metadata (core/collection/clusterdb.h) with
 * the split: the rule (tools/lib/dataset.c sp_dataset_split_of), the ratio, the held-out
 * count and a digest of the held-out ids; its shapes are the training side only, and the
 * held-out ones are in a file beside it (heldout.db). Older databases (version 1, the
 * models shipped before the split) have no metadata and hold every shape.
 *
 * Owns: nothing. */
#ifndef SP_SPLIT_H
#define SP_SPLIT_H

#include <cJSON.h>

#include "clusterdb.h"
#include "error.h"

typedef enum {
    SP_SPLIT_CLEAN = 0,   /* a split is recorded and no database shape is held out by it */
    SP_SPLIT_UNKNOWN,     /* no metadata (version 1): the split was not kept, the held-out
                             shapes are in the database (contaminated) */
    SP_SPLIT_BROKEN       /* metadata without a split (--no-split) or with database shapes
                             the rule holds out: built with the test shapes */
} sp_split_state;

typedef struct {
    sp_split_state state;
    int held_out_in_db;   /* database shapes the rule holds out */
    int db_shapes;
    char example[64];     /* one such shape's id, "" when none */
    char message[400];    /* one line for people */
} sp_split_status;

/* Looks at db (read from path): fills *st; never fails. */
void sp_split_check(const sp_cdb *db, const char *path, sp_split_status *st);

/* The status as a JSON object {state, held_out_in_database, database_shapes, message}
 * (state: "clean", "unknown: contaminated", "built with its test shapes"). */
cJSON *sp_split_json(const sp_split_status *st);

#endif
