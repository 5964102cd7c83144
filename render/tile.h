/* tile.h - a mesh drawn into a tile of a picture, for contact sheets of shapes (the
 * procedural collection's, tools/gen/sheet.c): a three-quarter view from the front right
 * and above, orthographic, fitted to the tile, flat-shaded per face in its part label's
 * colour, with a depth buffer of its own and 2 x 2 supersampling over what the tile
 * already shows.
 *
 * Owns: nothing (the supersampled buffers live for one call). Promises: no state, no I/O,
 * draws only inside the tile (clipped to the picture) and leaves the picture's depth
 * buffer alone; a face wound the wrong way shows up dark (faces are lit from the side
 * their winding says is outside), which makes a sheet a check of its meshes too. */
#ifndef SP_TILE_H
#define SP_TILE_H

#include <stdint.h>

#include "error.h"
#include "image.h"
#include "mesh.h"

/* Draws m into the tile at (x0, y0) of size tw x th. colour[k] is the colour of label k
 * (n_colours of them; faces without one, or beyond, are grey). */
int sp_tile_mesh(sp_image *im, int x0, int y0, int tw, int th, const sp_mesh *m,
                 const uint8_t (*colour)[3], int n_colours, sp_error *err);

#endif
