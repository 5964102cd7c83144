#include "png.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "clusterdb.h" /* sp_crc32 */

uint32_t sp_png_crc32(const uint8_t *p, size_t n, uint32_t crc)
{
    /* zlib's CRC (the one PNG specifies); the library links zlib for its own CRCs anyway. */
    return sp_crc32(crc, p, n);
}

uint32_t sp_png_adler32(const uint8_t *p, size_t n)
{
    uint32_t a = 1, b = 0;
    while (n > 0) {
        size_t k = n < 5552 ? n : 5552; /* the most sums that cannot overflow 32 bits */
        n -= k;
        while (k--) {
            a += *p++;
            b += a;
        }
        a %= 65521;
        b %= 65521;
    }
    return (b << 16) | a;
}

/* ---- Deflate with the fixed codes ---------------------------------------------------- */

typedef struct {
    uint8_t *buf;
    size_t len, cap;
    uint64_t acc; /* bits not yet written, least significant first */
    int n_acc;
    int oom;
} bit_writer;

static void put_byte(bit_writer *w, uint8_t b)
{
    if (w->len == w->cap) {
        size_t cap = w->cap ? 2 * w->cap : 4096;
        uint8_t *q = realloc(w->buf, cap);
        if (!q) {
            w->oom = 1;
            return;
        }
        w->buf = q;
        w->cap = cap;
    }
    w->buf[w->len++] = b;
}

static void put_bits(bit_writer *w, uint32_t v, int n)
{
    w->acc |= (uint64_t)v << w->n_acc;
    w->n_acc += n;
    while (w->n_acc >= 8) {
        put_byte(w, (uint8_t)w->acc);
        w->acc >>= 8;
        w->n_acc -= 8;
    }
}

/* Huffman codes are defined most significant bit first: reverse them into the stream. */
static void put_code(bit_writer *w, uint32_t code, int len)
{
    uint32_t r = 0;
    for (int i = 0; i < len; i++)
        r |= ((code >> i) & 1u) << (len - 1 - i);
    put_bits(w, r, len);
}

static void put_symbol(bit_writer *w, int s)
{
    if (s < 144)
        put_code(w, 0x30u + (uint32_t)s, 8);
    else if (s < 256)
        put_code(w, 0x190u + (uint32_t)(s - 144), 9);
    else if (s < 280)
        put_code(w, (uint32_t)(s - 256), 7);
    else
        put_code(w, 0xC0u + (uint32_t)(s - 280), 8);
}

static const uint16_t len_base[29] = {3,  4,  5,  6,   7,   8,   9,   10,  11, 13,
                                      15, 17, 19, 23,  27,  31,  35,  43,  51, 59,
                                      67, 83, 99, 115, 131, 163, 195, 227, 258};
static const uint8_t len_extra[29] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2,
                                      2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0};
static const uint16_t dist_base[30] = {
    1,   2,   3,   4,   5,   7,    9,    13,   17,   25,   33,   49,   65,    97,    129,
    193, 257, 385, 513, 769, 1025, 1537, 2049, 3073, 4097, 6145, 8193, 12289, 16385, 24577};
static const uint8_t dist_extra[30] = {0, 0, 0, 0, 1, 1, 2, 2,  3,  3,  4,  4,  5,  5,  6,
                                       6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13, 13};

static void put_match(bit_writer *w, int len, int dist)
{
    int i = 28;
    while (len_base[i] > len)
        i--;
    put_symbol(w, 257 + i);
    put_bits(w, (uint32_t)(len - len_base[i]), len_extra[i]);
    int j = 29;
    while (dist_base[j] > dist)
        j--;
    put_code(w, (uint32_t)j, 5);
    put_bits(w, (uint32_t)(dist - dist_base[j]), dist_extra[j]);
}

#define WINDOW 32768
#define HASH_BITS 15
#define MAX_CHAIN 48
#define MIN_MATCH 3
#define MAX_MATCH 258

static uint32_t hash3(const uint8_t *p)
{
    return ((uint32_t)p[0] * 2654435761u ^ (uint32_t)p[1] * 40503u ^ p[2]) &
           ((1u << HASH_BITS) - 1);
}

int sp_png_zlib(const uint8_t *data, size_t n, uint8_t **out, size_t *out_len, sp_error *err)
{
    bit_writer w = {0};
    int32_t *head = malloc(sizeof(int32_t) << HASH_BITS);
    int32_t *prev = malloc(sizeof(int32_t) * WINDOW);
    if (!head || !prev) {
        free(head);
        free(prev);
        return sp_fail(err, SP_ENOMEM, "png: no memory to compress %zu bytes", n);
    }
    for (size_t i = 0; i < ((size_t)1 << HASH_BITS); i++)
        head[i] = -1;
    put_byte(&w, 0x78); /* deflate, 32 KiB window; (0x78 << 8 | 0x01) % 31 == 0 */
    put_byte(&w, 0x01);
    put_bits(&w, 1, 1); /* the final block */
    put_bits(&w, 1, 2); /* fixed Huffman codes */
    size_t i = 0;
    while (i < n) {
        int best = 0, best_dist = 0;
        if (i + MIN_MATCH <= n) {
            uint32_t h = hash3(data + i);
            int32_t c = head[h];
            size_t limit = n - i < MAX_MATCH ? n - i : MAX_MATCH;
            for (int chain = 0; c >= 0 && chain < MAX_CHAIN; chain++) {
                size_t d = i - (size_t)c;
                if (d > WINDOW - 1)
                    break;
                if (data[c + best] == data[i + best]) {
                    size_t l = 0;
                    while (l < limit && data[c + l] == data[i + l])
                        l++;
                    if ((int)l > best) {
                        best = (int)l;
                        best_dist = (int)d;
                        if (l == limit)
                            break;
                    }
                }
                int32_t nc = prev[c % WINDOW];
                if (nc >= c)
                    break; /* the slot was reused by a newer position */
                c = nc;
            }
        }
        size_t step = best >= MIN_MATCH ? (size_t)best : 1;
        if (best >= MIN_MATCH)
            put_match(&w, best, best_dist);
        else
            put_symbol(&w, data[i]);
        for (size_t k = 0; k < step; k++, i++)
            if (i + MIN_MATCH <= n) {
                uint32_t h = hash3(data + i);
                prev[i % WINDOW] = head[h];
                head[h] = (int32_t)i;
            }
    }
    put_symbol(&w, 256);
    if (w.n_acc > 0)
        put_bits(&w, 0, 8 - w.n_acc);
    uint32_t a = sp_png_adler32(data, n);
    for (int k = 3; k >= 0; k--)
        put_byte(&w, (uint8_t)(a >> (8 * k)));
    free(head);
    free(prev);
    if (w.oom) {
        free(w.buf);
        return sp_fail(err, SP_ENOMEM, "png: no memory for the compressed stream");
    }
    *out = w.buf;
    *out_len = w.len;
    return 0;
}

/* ---- Chunks and the file ------------------------------------------------------------- */

static void be32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v >> 24);
    p[1] = (uint8_t)(v >> 16);
    p[2] = (uint8_t)(v >> 8);
    p[3] = (uint8_t)v;
}

static int chunk(FILE *f, const char *type, const uint8_t *data, size_t n)
{
    uint8_t hdr[8], crc_b[4];
    be32(hdr, (uint32_t)n);
    memcpy(hdr + 4, type, 4);
    uint32_t crc = sp_png_crc32(hdr + 4, 4, 0);
    crc = sp_png_crc32(data, n, crc);
    be32(crc_b, crc);
    return fwrite(hdr, 1, 8, f) == 8 && (n == 0 || fwrite(data, 1, n, f) == n) &&
           fwrite(crc_b, 1, 4, f) == 4;
}

int sp_png_write(const char *path, const uint8_t *rgb, int w, int h, sp_error *err)
{
    if (w <= 0 || h <= 0 || w > 65536 || h > 65536)
        return sp_fail(err, SP_EINVAL, "png: %s: size %d x %d is outside 1..65536", path, w, h);
    size_t row = 1 + (size_t)3 * w, raw_n = row * (size_t)h;
    uint8_t *raw = malloc(raw_n);
    if (!raw)
        return sp_fail(err, SP_ENOMEM, "png: no memory for %d x %d pixels", w, h);
    for (int y = 0; y < h; y++) {
        raw[y * row] = 0; /* filter type None */
        memcpy(raw + y * row + 1, rgb + (size_t)3 * w * y, (size_t)3 * w);
    }
    uint8_t *z = NULL;
    size_t zn = 0;
    int rc = sp_png_zlib(raw, raw_n, &z, &zn, err);
    free(raw);
    if (rc)
        return rc;
    FILE *f = fopen(path, "wb");
    if (!f) {
        free(z);
        return sp_fail(err, SP_EIO, "png: %s: %s", path, strerror(errno));
    }
    static const uint8_t sig[8] = {137, 80, 78, 71, 13, 10, 26, 10};
    uint8_t ihdr[13];
    be32(ihdr, (uint32_t)w);
    be32(ihdr + 4, (uint32_t)h);
    ihdr[8] = 8; /* bits per sample */
    ihdr[9] = 2; /* truecolour */
    ihdr[10] = 0; /* deflate */
    ihdr[11] = 0; /* adaptive filtering */
    ihdr[12] = 0; /* no interlace */
    int ok = fwrite(sig, 1, 8, f) == 8 && chunk(f, "IHDR", ihdr, 13) && chunk(f, "IDAT", z, zn) &&
             chunk(f, "IEND", NULL, 0);
    free(z);
    if (fclose(f) != 0)
        ok = 0;
    if (!ok) {
        remove(path);
        return sp_fail(err, SP_EIO, "png: %s: write failed", path);
    }
    return 0;
}
