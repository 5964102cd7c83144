#include "image.h"

#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zlib.h>

int sp_image_init(sp_image *im, int w, int h, const uint8_t *bg, sp_error *err)
{
    memset(im, 0, sizeof *im);
    if (w <= 0 || h <= 0 || w > SP_IMAGE_MAX_SIDE || h > SP_IMAGE_MAX_SIDE)
        return sp_fail(err, SP_EINVAL, "picture of %d x %d pixels: each side 1 .. %d", w, h,
                       SP_IMAGE_MAX_SIDE);
    size_t n = (size_t)w * (size_t)h;
    im->rgb = malloc(3 * n);
    im->depth = malloc(n * sizeof *im->depth);
    if (!im->rgb || !im->depth) {
        sp_image_clear(im);
        return sp_fail(err, SP_ENOMEM, "no memory for a %d x %d picture", w, h);
    }
    im->w = w;
    im->h = h;
    static const uint8_t white[3] = {255, 255, 255};
    if (!bg)
        bg = white;
    for (size_t i = 0; i < n; i++) {
        memcpy(im->rgb + 3 * i, bg, 3);
        im->depth[i] = INFINITY;
    }
    return 0;
}

void sp_image_clear(sp_image *im)
{
    free(im->rgb);
    free(im->depth);
    memset(im, 0, sizeof *im);
}

static void put(sp_image *im, int x, int y, const uint8_t rgb[3])
{
    if (x >= 0 && y >= 0 && x < im->w && y < im->h)
        memcpy(im->rgb + 3 * ((size_t)y * (size_t)im->w + (size_t)x), rgb, 3);
}

/* Writes the pixel when z is nearer than what is there (z infinite: always, depth kept). */
static void put_depth(sp_image *im, int x, int y, float z, const uint8_t rgb[3])
{
    if (x < 0 || y < 0 || x >= im->w || y >= im->h)
        return;
    size_t i = (size_t)y * (size_t)im->w + (size_t)x;
    if (isinf(z) && z < 0) {
        memcpy(im->rgb + 3 * i, rgb, 3);
        return;
    }
    if (z < im->depth[i]) {
        im->depth[i] = z;
        memcpy(im->rgb + 3 * i, rgb, 3);
    }
}

void sp_image_rect(sp_image *im, int x, int y, int w, int h, const uint8_t rgb[3])
{
    for (int j = y < 0 ? 0 : y; j < y + h && j < im->h; j++)
        for (int i = x < 0 ? 0 : x; i < x + w && i < im->w; i++)
            put(im, i, j, rgb);
}

void sp_image_frame(sp_image *im, int x, int y, int w, int h, const uint8_t rgb[3])
{
    sp_image_rect(im, x, y, w, 1, rgb);
    sp_image_rect(im, x, y + h - 1, w, 1, rgb);
    sp_image_rect(im, x, y, 1, h, rgb);
    sp_image_rect(im, x + w - 1, y, 1, h, rgb);
}

static float edge(const float *a, const float *b, float px, float py)
{
    return (b[0] - a[0]) * (py - a[1]) - (b[1] - a[1]) * (px - a[0]);
}

void sp_image_triangle(sp_image *im, const float a[3], const float b[3], const float c[3],
                       const uint8_t rgb[3])
{
    float area = edge(a, b, c[0], c[1]);
    if (!(fabsf(area) > 1e-12f))
        return;
    float x0 = fminf(a[0], fminf(b[0], c[0])), x1 = fmaxf(a[0], fmaxf(b[0], c[0]));
    float y0 = fminf(a[1], fminf(b[1], c[1])), y1 = fmaxf(a[1], fmaxf(b[1], c[1]));
    if (!(x1 >= 0 && y1 >= 0 && x0 < (float)im->w && y0 < (float)im->h))
        return;
    int i0 = x0 < 0 ? 0 : (int)x0, i1 = x1 >= (float)im->w ? im->w - 1 : (int)x1;
    int j0 = y0 < 0 ? 0 : (int)y0, j1 = y1 >= (float)im->h ? im->h - 1 : (int)y1;
    for (int j = j0; j <= j1; j++)
        for (int i = i0; i <= i1; i++) {
            float px = (float)i + 0.5f, py = (float)j + 0.5f;
            float wa = edge(b, c, px, py) / area, wb = edge(c, a, px, py) / area;
            float wc = 1.0f - wa - wb;
            if (wa < 0 || wb < 0 || wc < 0)
                continue;
            put_depth(im, i, j, wa * a[2] + wb * b[2] + wc * c[2], rgb);
        }
}

void sp_image_dot(sp_image *im, const float p[3], float radius, const uint8_t rgb[3])
{
    if (!isfinite(p[0]) || !isfinite(p[1]))
        return;
    int r = (int)ceilf(radius);
    int cx = (int)floorf(p[0]), cy = (int)floorf(p[1]);
    for (int dy = -r; dy <= r; dy++)
        for (int dx = -r; dx <= r; dx++) {
            float ex = (float)(cx + dx) + 0.5f - p[0], ey = (float)(cy + dy) + 0.5f - p[1];
            if (ex * ex + ey * ey <= radius * radius + 0.25f)
                put_depth(im, cx + dx, cy + dy, p[2], rgb);
        }
}

void sp_image_line(sp_image *im, const float a[3], const float b[3], float width, float bias,
                   const uint8_t rgb[3])
{
    if (!isfinite(a[0]) || !isfinite(a[1]) || !isfinite(b[0]) || !isfinite(b[1]))
        return;
    float dx = b[0] - a[0], dy = b[1] - a[1];
    float len = sqrtf(dx * dx + dy * dy);
    int steps = (int)ceilf(len * 2.0f) + 1;
    if (steps > 4 * SP_IMAGE_MAX_SIDE)
        steps = 4 * SP_IMAGE_MAX_SIDE;
    float half = width * 0.5f;
    for (int s = 0; s <= steps; s++) {
        float t = (float)s / (float)steps;
        float p[3] = {a[0] + t * dx, a[1] + t * dy,
                      isinf(bias) ? -INFINITY : a[2] + t * (b[2] - a[2]) - bias};
        sp_image_dot(im, p, half, rgb);
    }
}

/* ------------------------------------------------------------------ text */

typedef struct {
    char c;
    const char *rows; /* 35 characters: 7 rows of 5 */
} glyph;

static const glyph font[] = {
#include "font.inc"
};

static const char *glyph_rows(char c)
{
    if (c >= 'A' && c <= 'Z')
        c = (char)(c - 'A' + 'a');
    for (size_t i = 0; i < sizeof font / sizeof font[0]; i++)
        if (font[i].c == c)
            return font[i].rows;
    return glyph_rows('?');
}

int sp_image_text_width(const char *text, int scale)
{
    return (int)strlen(text) * 6 * scale;
}

void sp_image_text(sp_image *im, int x, int y, int scale, const char *text, const uint8_t rgb[3])
{
    for (const char *c = text; *c; c++, x += 6 * scale) {
        const char *rows = glyph_rows(*c);
        for (int r = 0; r < 7; r++)
            for (int col = 0; col < 5; col++)
                if (rows[5 * r + col] == '#')
                    sp_image_rect(im, x + col * scale, y + (r + 1) * scale, scale, scale, rgb);
    }
}

void sp_image_blit(sp_image *dst, const sp_image *src, int x, int y)
{
    for (int j = 0; j < src->h; j++)
        for (int i = 0; i < src->w; i++)
            put(dst, x + i, y + j, src->rgb + 3 * ((size_t)j * (size_t)src->w + (size_t)i));
}

/* ------------------------------------------------------------------ PNG */

static const uint8_t png_signature[8] = {137, 'P', 'N', 'G', '\r', '\n', 26, '\n'};

static void be32(uint8_t *p, uint32_t v)
{
    p[0] = (uint8_t)(v >> 24);
    p[1] = (uint8_t)(v >> 16);
    p[2] = (uint8_t)(v >> 8);
    p[3] = (uint8_t)v;
}

static uint32_t get_be32(const uint8_t *p)
{
    return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
}

static int write_chunk(FILE *f, const char *type, const uint8_t *data, size_t n)
{
    uint8_t head[8];
    be32(head, (uint32_t)n);
    memcpy(head + 4, type, 4);
    uLong crc = crc32(0L, (const Bytef *)type, 4);
    if (n)
        crc = crc32(crc, data, (uInt)n);
    uint8_t tail[4];
    be32(tail, (uint32_t)crc);
    return fwrite(head, 1, 8, f) == 8 && (n == 0 || fwrite(data, 1, n, f) == n) &&
           fwrite(tail, 1, 4, f) == 4;
}

int sp_image_write_png(const sp_image *im, const char *path, sp_error *err)
{
    size_t row = 1 + 3 * (size_t)im->w, raw_n = row * (size_t)im->h;
    uint8_t *raw = malloc(raw_n);                 /* owner: this function */
    uLongf z_n = compressBound((uLong)raw_n);
    uint8_t *z = malloc(z_n);                     /* owner: this function */
    int rc = 0;
    if (!raw || !z) {
        rc = sp_fail(err, SP_ENOMEM, "%s: no memory for a %d x %d PNG", path, im->w, im->h);
        goto done;
    }
    /* Each row with the Sub filter (the difference to the pixel on the left): the flat
     * areas of a rendering then compress to almost nothing. */
    for (int y = 0; y < im->h; y++) {
        uint8_t *out = raw + (size_t)y * row;
        const uint8_t *in = im->rgb + (size_t)y * 3 * (size_t)im->w;
        out[0] = 1;
        for (size_t i = 0; i < 3 * (size_t)im->w; i++)
            out[1 + i] = (uint8_t)(in[i] - (i >= 3 ? in[i - 3] : 0));
    }
    if (compress2(z, &z_n, raw, (uLong)raw_n, 6) != Z_OK) {
        rc = sp_fail(err, SP_ENOMEM, "%s: zlib could not compress the picture", path);
        goto done;
    }
    uint8_t ihdr[13];
    be32(ihdr, (uint32_t)im->w);
    be32(ihdr + 4, (uint32_t)im->h);
    ihdr[8] = 8;   /* bits per channel */
    ihdr[9] = 2;   /* RGB */
    ihdr[10] = ihdr[11] = ihdr[12] = 0; /* deflate, adaptive filters, no interlace */
    FILE *f = fopen(path, "wb");
    if (!f) {
        rc = sp_fail(err, SP_EIO, "%s: %s", path, strerror(errno));
        goto done;
    }
    int ok = fwrite(png_signature, 1, 8, f) == 8 && write_chunk(f, "IHDR", ihdr, 13) &&
             write_chunk(f, "IDAT", z, z_n) && write_chunk(f, "IEND", NULL, 0);
    if (fclose(f))
        ok = 0;
    if (!ok) {
        remove(path);
        rc = sp_fail(err, SP_EIO, "%s: cannot write", path);
    }
done:
    free(raw);
    free(z);
    return rc;
}

static int paeth(int a, int b, int c)
{
    int p = a + b - c, pa = abs(p - a), pb = abs(p - b), pc = abs(p - c);
    return pa <= pb && pa <= pc ? a : pb <= pc ? b : c;
}

int sp_image_read_png(const char *path, sp_image *out, sp_error *err)
{
    memset(out, 0, sizeof *out);
    FILE *f = fopen(path, "rb");
    if (!f)
        return sp_fail(err, SP_EIO, "%s: %s", path, strerror(errno));
    uint8_t *file = NULL, *idat = NULL, *raw = NULL; /* owner: this function */
    size_t n = 0, cap = 0, idat_n = 0;
    int rc = 0;
    for (;;) {
        if (n == cap) {
            if (cap >= (size_t)1 << 30) {
                rc = sp_fail(err, SP_ELIMIT, "%s: over 1 GiB, not a picture of ours", path);
                goto done;
            }
            cap = cap ? 2 * cap : 65536;
            uint8_t *p = realloc(file, cap);
            if (!p) {
                rc = sp_fail(err, SP_ENOMEM, "%s: no memory", path);
                goto done;
            }
            file = p;
        }
        size_t got = fread(file + n, 1, cap - n, f);
        n += got;
        if (got == 0)
            break;
    }
    if (ferror(f)) {
        rc = sp_fail(err, SP_EIO, "%s: read error", path);
        goto done;
    }
    if (n < 8 || memcmp(file, png_signature, 8)) {
        rc = sp_fail(err, SP_EFORMAT, "%s: not a PNG file (signature)", path);
        goto done;
    }
    uint32_t w = 0, h = 0;
    int ctype = -1, channels = 0, seen_end = 0;
    for (size_t pos = 8; pos < n && !seen_end;) {
        if (n - pos < 12) {
            rc = sp_fail(err, SP_EFORMAT, "%s: byte %zu: truncated chunk", path, pos);
            goto done;
        }
        uint32_t len = get_be32(file + pos);
        if (len > n - pos - 12) {
            rc = sp_fail(err, SP_EFORMAT, "%s: byte %zu: chunk of %u bytes past the end", path,
                         pos, len);
            goto done;
        }
        const uint8_t *type = file + pos + 4, *data = file + pos + 8;
        uint32_t crc = (uint32_t)crc32(0L, type, 4 + len);
        if (crc != get_be32(data + len)) {
            rc = sp_fail(err, SP_EFORMAT, "%s: byte %zu: chunk %.4s: bad CRC", path, pos, type);
            goto done;
        }
        if (!memcmp(type, "IHDR", 4)) {
            if (len != 13) {
                rc = sp_fail(err, SP_EFORMAT, "%s: IHDR of %u bytes, expected 13", path, len);
                goto done;
            }
            w = get_be32(data);
            h = get_be32(data + 4);
            ctype = data[9];
            channels = ctype == 0 ? 1 : ctype == 2 ? 3 : ctype == 6 ? 4 : 0;
            if (data[8] != 8 || !channels || data[10] || data[11] || data[12] || w == 0 ||
                h == 0 || w > SP_IMAGE_MAX_SIDE || h > SP_IMAGE_MAX_SIDE) {
                rc = sp_fail(err, SP_EFORMAT, "%s: %ux%u, depth %d, colour type %d, interlace "
                             "%d: only 8-bit grey, RGB or RGBA, not interlaced, sides up to %d",
                             path, w, h, data[8], ctype, data[12], SP_IMAGE_MAX_SIDE);
                goto done;
            }
        } else if (!memcmp(type, "IDAT", 4)) {
            uint8_t *p = realloc(idat, idat_n + len + 1);
            if (!p) {
                rc = sp_fail(err, SP_ENOMEM, "%s: no memory", path);
                goto done;
            }
            idat = p;
            memcpy(idat + idat_n, data, len);
            idat_n += len;
        } else if (!memcmp(type, "IEND", 4)) {
            seen_end = 1;
        }
        pos += 12 + (size_t)len;
    }
    if (!channels || !idat || !seen_end) {
        rc = sp_fail(err, SP_EFORMAT, "%s: %s missing", path,
                     !channels ? "IHDR" : !idat ? "IDAT" : "IEND");
        goto done;
    }
    size_t stride = (size_t)w * (size_t)channels, raw_n = (stride + 1) * h;
    raw = malloc(raw_n);
    if (!raw) {
        rc = sp_fail(err, SP_ENOMEM, "%s: no memory", path);
        goto done;
    }
    uLongf got = (uLongf)raw_n;
    if (uncompress(raw, &got, idat, (uLong)idat_n) != Z_OK || got != raw_n) {
        rc = sp_fail(err, SP_EFORMAT, "%s: image data does not inflate to %zu bytes", path,
                     raw_n);
        goto done;
    }
    if ((rc = sp_image_init(out, (int)w, (int)h, NULL, err)))
        goto done;
    int bpp = channels;
    for (uint32_t y = 0; y < h; y++) {
        uint8_t *line = raw + y * (stride + 1), *cur = line + 1;
        const uint8_t *prev = y ? raw + (y - 1) * (stride + 1) + 1 : NULL;
        if (line[0] > 4) {
            sp_image_clear(out);
            rc = sp_fail(err, SP_EFORMAT, "%s: row %u: filter %d (0 .. 4)", path, y, line[0]);
            goto done;
        }
        for (size_t i = 0; i < stride; i++) {
            int a = i >= (size_t)bpp ? cur[i - (size_t)bpp] : 0, b = prev ? prev[i] : 0;
            int c = prev && i >= (size_t)bpp ? prev[i - (size_t)bpp] : 0;
            int add = line[0] == 1 ? a : line[0] == 2 ? b : line[0] == 3 ? (a + b) / 2
                    : line[0] == 4 ? paeth(a, b, c) : 0;
            cur[i] = (uint8_t)(cur[i] + add);
        }
        for (uint32_t x = 0; x < w; x++) {
            uint8_t *o = out->rgb + 3 * ((size_t)y * w + x);
            const uint8_t *s = cur + (size_t)x * (size_t)channels;
            o[0] = s[0];
            o[1] = channels == 1 ? s[0] : s[1];
            o[2] = channels == 1 ? s[0] : s[2];
        }
    }
done:
    fclose(f);
    free(file);
    free(idat);
    free(raw);
    return rc;
}
