/* fileio.h - small whole-file helpers shared by the readers of core/.
 *
 * Owns nothing beyond the buffers it returns. Promises: every failure names the path and
 * the reason; no partial results. */
#ifndef SP_FILEIO_H
#define SP_FILEIO_H

#include <stddef.h>
#include <stdio.h>

#include "error.h"

/* Reads a whole file into a NUL-terminated buffer owned by the caller (free); *len gets
 * the byte count when len is not NULL. Files over max_bytes are refused (SP_ELIMIT);
 * anything but a regular file (a FIFO, a device, a directory) is refused (SP_EIO) without
 * blocking. */
char *sp_read_file(const char *path, size_t max_bytes, size_t *len, sp_error *err);

/* Bytes in memory that stand in for a file (a message body, a fuzzer's input): the
 * readers' *_mem entry points take them, with a name that messages use as the path. */
typedef struct {
    const void *data;
    size_t len;
} sp_bytes;

/* sp_read_file(path) when mem is NULL; otherwise a NUL-terminated copy of mem's bytes
 * (owned by the caller), refused like a file when over max_bytes, and path only names
 * them in messages. So one reader serves files and memory with the same checks. */
char *sp_read_input(const char *path, const sp_bytes *mem, size_t max_bytes, size_t *len,
                    sp_error *err);

/* The writers' two ends. sp_file_create opens path for writing ("wb"), or NULL with err
 * naming the path and the reason. sp_file_close closes f and, when rc (the writer's own
 * result) is not 0 or any write to f failed, removes the partial file; it returns rc, or
 * SP_EIO for a failed write. */
FILE *sp_file_create(const char *path, sp_error *err);
int sp_file_close(FILE *f, const char *path, int rc, sp_error *err);

#endif
