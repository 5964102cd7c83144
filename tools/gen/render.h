/* render.h - a small software rasteriser for contact sheets: a mesh drawn into a tile of
 * an RGB image, three-quarter view from the front right and above, orthographic, fitted to
 * the tile, flat-shaded per face in its part label's colour, with a depth buffer and 2 x 2
 * supersampling.
 *
 * Owns: sp_image pixels (sp_image_clear frees them). Promises: no state, no I/O; a face
 * wound the wrong way shows up dark (faces are lit from the side their winding says is
 * outside), which makes the sheet a check of the generator too. */
#ifndef SP_GEN_RENDER_H
#define SP_GEN_RENDER_H

#include <stdint.h>

#include "error.h"
#include "mesh.h"

typedef struct {
    int w, h;
    uint8_t *rgb; /* w * h triples, rows top to bottom */
} sp_image;

int sp_image_init(sp_image *im, int w, int h, const uint8_t background[3], sp_error *err);
void sp_image_clear(sp_image *im);

/* Draws m into the tile at (x0, y0) of size tw x th. colour[k] is the colour of label k
 * (n_colours of them; faces without one, or beyond, are grey). */
int sp_render_mesh(sp_image *im, int x0, int y0, int tw, int th, const sp_mesh *m,
                   const uint8_t (*colour)[3], int n_colours, sp_error *err);

/* Writes text (A-Z, 0-9, '_', '-', ' '; lower case drawn as upper) with its top-left
 * corner at (x, y), pixel size scale, clipped to the image. */
void sp_image_text(sp_image *im, int x, int y, const char *text, int scale,
                   const uint8_t colour[3]);

#endif
