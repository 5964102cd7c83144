/* clusterdb.h - the cluster database: the shape collection organised by templates (paper
 * sections 3.2-3.3). Per shape: its id, source file, family, structural type (the
 * generator's ground truth, empty for user collections), style, the fit of every template
 * of its family (parameters in the normalised frame, energy, selection score), its best
 * template and its cluster. Per cluster: its template, members and mean parameters.
 *
 * Owns: sp_cdb and everything it points to. Promises: the file layout of models/README.md
 * (little-endian, versioned header, CRC-32 trailer); a file that loaded passed every check
 * (magic, version, counts, indices in range, finite values, checksum); writing then reading
 * gives the same database bit for bit. Version 2 adds the metadata text after the header;
 * version 1 files (no metadata) are still read. */
#ifndef SP_CLUSTERDB_H
#define SP_CLUSTERDB_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "template.h"

#define SP_CDB_MAGIC "SPCDB\r\n\032"   /* 8 bytes: catches text-mode mangling */
#define SP_CDB_VERSION 2               /* written; 1 (no metadata) is still read */
#define SP_CDB_METADATA_MAX (1u << 20)  /* bytes of metadata text */
#define SP_CDB_ID_MAX 64
#define SP_CDB_SOURCE_MAX 256
#define SP_CDB_MAX_FITS 16             /* templates per family */
#define SP_CDB_MAX_SHAPES 1000000
#define SP_CDB_MAX_CLUSTERS 100000

typedef struct {
    int template_index;                     /* into sp_cdb.template_names */
    float energy, score, seconds;
    double params[SP_TEMPLATE_MAX_PARAMS];  /* n_params of that template */
} sp_cdb_fit;

typedef struct {
    char id[SP_CDB_ID_MAX];
    char source[SP_CDB_SOURCE_MAX];
    char family[SP_NAME_MAX];
    char type[SP_NAME_MAX];   /* structural type (ground truth), "" when unknown */
    char style[SP_NAME_MAX];  /* generator style, "" when unknown */
    int n_fits;
    sp_cdb_fit fits[SP_CDB_MAX_FITS];
    int best_fit;             /* index into fits */
    float frame_centre[3];    /* the normalised frame the parameters live in: the shape's */
    float frame_scale;        /* samples centred here and divided by this (fit.h) */
    int cluster;              /* index into sp_cdb.clusters, -1 before clustering */
} sp_cdb_shape;

typedef struct {
    int template_index;
    int n_members;
    int *members;                          /* shape indices, owned by the database */
    double mean[SP_TEMPLATE_MAX_PARAMS];   /* mean parameters of the members' fits */
} sp_cdb_cluster;

typedef struct {
    uint64_t seed;
    int n_templates;
    char (*template_names)[SP_NAME_MAX];
    int *template_params;                  /* parameter count of each template */
    int n_shapes;
    sp_cdb_shape *shapes;
    int n_clusters;
    sp_cdb_cluster *clusters;
    char *metadata;     /* free text (JSON by convention: how the database was built, the
                           split; tools/buildmodels.c), NUL-terminated, owned; NULL when
                           none (every version 1 file) */
} sp_cdb;

void sp_cdb_init(sp_cdb *db);
void sp_cdb_clear(sp_cdb *db);

/* Writes db to path (through a temporary file renamed into place, so a reader never sees
 * half a file). */
int sp_cdb_write(const sp_cdb *db, const char *path, sp_error *err);

/* Reads and validates a database; on failure *db is empty and err names the file, the
 * byte offset and the problem. The caller owns *db on success. */
int sp_cdb_read(const char *path, sp_cdb *db, sp_error *err);
/* The same over len bytes at data (not kept); name stands for the path in messages. */
int sp_cdb_read_mem(const char *name, const void *data, size_t len, sp_cdb *db, sp_error *err);

/* CRC-32 (IEEE 802.3) of a buffer, continuing from crc (0 to start): zlib's crc32, so core
 * links -lz. */
uint32_t sp_crc32(uint32_t crc, const void *data, size_t n);

#endif
