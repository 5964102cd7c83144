#include "lebuf.h"

#include <stdlib.h>
#include <string.h>

void sp_lebuf_put(sp_lebuf *b, const void *data, size_t n)
{
    if (b->failed)
        return;
    if (b->n + n > b->cap) {
        size_t cap = b->cap ? b->cap : 4096;
        while (cap < b->n + n)
            cap *= 2;
        unsigned char *p = realloc(b->p, cap);
        if (!p) {
            b->failed = 1;
            return;
        }
        b->p = p;
        b->cap = cap;
    }
    memcpy(b->p + b->n, data, n);
    b->n += n;
}

void sp_lebuf_u32(sp_lebuf *b, uint32_t v)
{
    unsigned char c[4] = {(unsigned char)v, (unsigned char)(v >> 8), (unsigned char)(v >> 16),
                          (unsigned char)(v >> 24)};
    sp_lebuf_put(b, c, 4);
}

void sp_lebuf_u64(sp_lebuf *b, uint64_t v)
{
    sp_lebuf_u32(b, (uint32_t)v);
    sp_lebuf_u32(b, (uint32_t)(v >> 32));
}

void sp_lebuf_f32(sp_lebuf *b, float v)
{
    uint32_t u;
    memcpy(&u, &v, 4);
    sp_lebuf_u32(b, u);
}

void sp_lebuf_f64(sp_lebuf *b, double v)
{
    uint64_t u;
    memcpy(&u, &v, 8);
    sp_lebuf_u64(b, u);
}

void sp_lebuf_f32s(sp_lebuf *b, const float *v, size_t n)
{
    for (size_t i = 0; i < n; i++)
        sp_lebuf_f32(b, v[i]);
}
