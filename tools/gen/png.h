/* png.h - a small PNG writer for 8-bit RGB images (contact sheets), with its own deflate:
 * LZ77 over a 32 KiB window, coded with the fixed Huffman codes of RFC 1951, in a zlib
 * stream (RFC 1950) with Adler-32, in chunks with CRC-32 (PNG spec). Rendered sheets are
 * mostly flat colour and shrink to a few percent of their raw size.
 *
 * Owns: nothing. Promises: no state; a failed write removes the partial file. */
#ifndef SP_GEN_PNG_H
#define SP_GEN_PNG_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"

/* Writes w x h pixels, rows top to bottom, rgb triples, to path. */
int sp_png_write(const char *path, const uint8_t *rgb, int w, int h, sp_error *err);

/* The zlib stream of n bytes into a new buffer (*out, *out_len), owned by the caller
 * (free). Exposed for tests: any inflate must give back the input. */
int sp_png_zlib(const uint8_t *data, size_t n, uint8_t **out, size_t *out_len, sp_error *err);

uint32_t sp_png_crc32(const uint8_t *p, size_t n, uint32_t crc);
uint32_t sp_png_adler32(const uint8_t *p, size_t n);

#endif
