/* fuzz_clusterdb - the cluster database loader (core/collection/clusterdb.c, the SPCDB format of
 * models/README.md) on arbitrary bytes. The file ends in a CRC-32 of what precedes it, so
 * almost every mutation would stop at the checksum: the harness rewrites the last four
 * bytes to the right checksum before reading, which sends the fuzzer into the decoder
 * itself (the checksum test is a single comparison). A database that loads must hold
 * indices in range; anything else aborts, as does any sanitizer report. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "clusterdb.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    unsigned char *buf = malloc(size ? size : 1);
    sp_cdb *db = malloc(sizeof *db);
    if (!buf || !db)
        goto done;
    memcpy(buf, data, size);
    if (size >= 4) {
        uint32_t crc = sp_crc32(0, buf, size - 4);
        for (int i = 0; i < 4; i++)
            buf[size - 4 + i] = (unsigned char)(crc >> (8 * i));
    }
    sp_error err;
    if (sp_cdb_read_mem("fuzz.db", buf, size, db, &err) == 0) {
        for (int i = 0; i < db->n_shapes; i++) {
            const sp_cdb_shape *s = &db->shapes[i];
            if (s->best_fit < 0 || s->best_fit >= s->n_fits || s->cluster >= db->n_clusters)
                abort();
            for (int f = 0; f < s->n_fits; f++)
                if (s->fits[f].template_index < 0 ||
                    s->fits[f].template_index >= db->n_templates)
                    abort();
        }
        for (int c = 0; c < db->n_clusters; c++)
            for (int m = 0; m < db->clusters[c].n_members; m++)
                if (db->clusters[c].members[m] < 0 ||
                    db->clusters[c].members[m] >= db->n_shapes)
                    abort();
        sp_cdb_clear(db);
    }
done:
    free(buf);
    free(db);
    return 0;
}
