/* image.h - an RGB picture with a depth buffer, the few primitives a result view needs
 * (depth-tested triangles, lines and dots, flat rectangles, text in a built-in 5x7 font)
 * and PNG files (written with zlib; read back for tests and contact sheets).
 *
 * Owns: sp_image (its pixel and depth arrays, freed by sp_image_clear). Promises: no
 * display, no GPU, no printing, no state; drawing clips to the picture, so any coordinates
 * are safe; a reader checks the whole file (signature, chunk CRCs, sizes, filters) and
 * fails with a message naming the file and the problem.
 *
 * Coordinates: x to the right, y down, pixel (x, y) covers [x, x+1) x [y, y+1); depth is
 * smaller nearer, +infinity where nothing was drawn. */
#ifndef SP_IMAGE_H
#define SP_IMAGE_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"

#define SP_IMAGE_MAX_SIDE 16384

typedef struct {
    int w, h;
    uint8_t *rgb;  /* w x h x 3, row by row from the top */
    float *depth;  /* w x h */
} sp_image;

/* A w x h picture filled with bg (white when NULL), depth cleared; owned by the caller. */
int sp_image_init(sp_image *im, int w, int h, const uint8_t *bg, sp_error *err);
void sp_image_clear(sp_image *im); /* frees, leaves an empty picture */

/* A filled rectangle, ignoring and leaving the depth buffer. */
void sp_image_rect(sp_image *im, int x, int y, int w, int h, const uint8_t rgb[3]);
/* The outline of a rectangle, one pixel wide. */
void sp_image_frame(sp_image *im, int x, int y, int w, int h, const uint8_t rgb[3]);
/* A triangle with corners (x, y, depth), filled where it is nearer than what is there. */
void sp_image_triangle(sp_image *im, const float a[3], const float b[3], const float c[3],
                       const uint8_t rgb[3]);
/* A line of the given width in pixels; depth tested after moving it bias nearer (so that
 * edges on a surface show), or drawn over everything when bias is infinite. */
void sp_image_line(sp_image *im, const float a[3], const float b[3], float width, float bias,
                   const uint8_t rgb[3]);
/* A round dot of the given radius, depth tested. */
void sp_image_dot(sp_image *im, const float p[3], float radius, const uint8_t rgb[3]);

/* Text in the built-in font (5x7 glyphs on a 6x9 cell, times scale), top-left at (x, y).
 * Letters are drawn lower case; characters without a glyph are drawn as '?'. */
void sp_image_text(sp_image *im, int x, int y, int scale, const char *text, const uint8_t rgb[3]);
int sp_image_text_width(const char *text, int scale);
#define SP_IMAGE_TEXT_HEIGHT 9

/* Copies src into dst at (x, y), clipped; depth is not copied. */
void sp_image_blit(sp_image *dst, const sp_image *src, int x, int y);

/* 8-bit RGB PNG, zlib level 6. A failed write removes the partial file. */
int sp_image_write_png(const sp_image *im, const char *path, sp_error *err);
/* Reads an 8-bit, non-interlaced PNG of colour type 0 (grey), 2 (RGB) or 6 (RGBA: alpha
 * dropped) into *out (RGB; owned by the caller). */
int sp_image_read_png(const char *path, sp_image *out, sp_error *err);

#endif
