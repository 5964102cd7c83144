#include "split.h"

#include <stdio.h>
#include <string.h>

#include "dataset.h"

void sp_split_check(const sp_cdb *db, const char *path, sp_split_status *st)
{
    memset(st, 0, sizeof *st);
    st->db_shapes = db->n_shapes;
    for (int i = 0; i < db->n_shapes; i++)
        if (sp_dataset_split_of(db->shapes[i].id)) {
            if (!st->held_out_in_db++)
                snprintf(st->example, sizeof st->example, "%s", db->shapes[i].id);
        }
    cJSON *m = db->metadata ? cJSON_Parse(db->metadata) : NULL;
    const cJSON *split = cJSON_GetObjectItemCaseSensitive(m, "split");
    if (!db->metadata) {
        st->state = SP_SPLIT_UNKNOWN;
        snprintf(st->message, sizeof st->message,
                 "%s predates split metadata: %d of its %d shapes are ones the evaluation holds "
                 "out, so held-out figures are contaminated (optimistic); rebuild with make "
                 "models", path, st->held_out_in_db, st->db_shapes);
    } else if (!cJSON_IsObject(split) || st->held_out_in_db) {
        st->state = SP_SPLIT_BROKEN;
        snprintf(st->message, sizeof st->message,
                 "%s was built with the evaluation's test shapes (%s; %d of %d shapes held out "
                 "by the rule%s%s)", path, cJSON_IsObject(split) ? "its split disagrees with the "
                 "evaluation's rule" : "no split: buildmodels --no-split", st->held_out_in_db,
                 st->db_shapes, st->example[0] ? ", e.g. " : "", st->example);
    } else {
        st->state = SP_SPLIT_CLEAN;
        snprintf(st->message, sizeof st->message, "%s: clean split (%d training shapes, none "
                 "held out by the rule)", path, st->db_shapes);
    }
    cJSON_Delete(m);
}

cJSON *sp_split_json(const sp_split_status *st)
{
    static const char *const names[] = {"clean", "unknown: contaminated",
                                        "built with its test shapes"};
    cJSON *o = cJSON_CreateObject();
    cJSON_AddStringToObject(o, "state", names[st->state]);
    cJSON_AddNumberToObject(o, "held_out_in_database", st->held_out_in_db);
    cJSON_AddNumberToObject(o, "database_shapes", st->db_shapes);
    cJSON_AddStringToObject(o, "message", st->message);
    return o;
}
