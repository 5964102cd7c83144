/* lebuf.h - a growable byte buffer that writes little-endian numbers, for the binary model
 * files (cluster database, network weights): the byte order is fixed on any host.
 *
 * Owns: the buffer's bytes (free(b->p) when done). Promises: after a failed allocation
 * every later put is a no-op and `failed` stays set, so a writer checks once at the end. */
#ifndef SP_LEBUF_H
#define SP_LEBUF_H

#include <stddef.h>
#include <stdint.h>

typedef struct {
    unsigned char *p;
    size_t n, cap;
    int failed;
} sp_lebuf;

void sp_lebuf_put(sp_lebuf *b, const void *data, size_t n);
void sp_lebuf_u32(sp_lebuf *b, uint32_t v);
void sp_lebuf_u64(sp_lebuf *b, uint64_t v);
void sp_lebuf_f32(sp_lebuf *b, float v);
void sp_lebuf_f64(sp_lebuf *b, double v);
void sp_lebuf_f32s(sp_lebuf *b, const float *v, size_t n);

#endif
