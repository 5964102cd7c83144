/* fileio.h - small whole-file helpers shared by the readers of core/.
 *
 * Owns nothing beyond the buffers it returns. Promises: every failure names the path and
 * the reason; no partial results. */
#ifndef SP_FILEIO_H
#define SP_FILEIO_H

#include <stddef.h>

#include "error.h"

/* Reads a whole file into a NUL-terminated buffer owned by the caller (free); *len gets
 * the byte count when len is not NULL. Files over max_bytes are refused (SP_ELIMIT). */
char *sp_read_file(const char *path, size_t max_bytes, size_t *len, sp_error *err);

#endif
