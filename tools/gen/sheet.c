#include "sheet.h"

#include <stdio.h>
#include <string.h>

#include "gen.h"
#include "image.h"
#include "tile.h"

#define HEADER_W 64 /* the column with the family's name and label legend */

/* Label colours, by index in the family's label set: distinct under flat shading. */
static const uint8_t palette[8][3] = {
    {214, 96, 77},   {74, 134, 200}, {96, 176, 96},   {232, 176, 64},
    {156, 106, 196}, {70, 180, 180}, {200, 120, 170}, {140, 140, 90},
};

int sp_gen_sheet_write(const char *path, const int *families, int n_families, int columns, int tile,
                       uint64_t seed, sp_error *err)
{
    if (n_families < 1 || columns < 1 || tile < 16)
        return sp_fail(err, SP_EINVAL,
                       "sheet: needs a family, a column and tiles of 16 pixels or more");
    static const uint8_t paper[3] = {250, 250, 248}, ink[3] = {40, 40, 40},
                         faint[3] = {120, 120, 120}, rule[3] = {215, 215, 210};
    sp_image im;
    int w = HEADER_W + columns * tile, h = n_families * tile;
    int rc = sp_image_init(&im, w, h, paper, err);
    if (rc)
        return rc;
    int text = tile >= 160 ? 2 : 1;
    for (int r = 0; r < n_families && rc == 0; r++) {
        int fam = families[r];
        const char *const *labels;
        int n_labels = sp_gen_family_labels(fam, &labels);
        sp_image_text(&im, 4, r * tile + 4, text, sp_gen_family_name(fam), ink);
        for (int k = 0; k < n_labels; k++)
            sp_image_text(&im, 4, r * tile + 4 + (k + 2) * SP_IMAGE_TEXT_HEIGHT * text, text,
                          labels[k], palette[k % 8]);
        for (int c = 0; c < columns && rc == 0; c++) {
            sp_mesh m;
            sp_gen_info info;
            rc = sp_gen_shape(fam, c, seed, NULL, &m, &info, err);
            if (rc)
                break;
            int x0 = HEADER_W + c * tile, y0 = r * tile;
            int th = tile - SP_IMAGE_TEXT_HEIGHT * text;
            rc = sp_tile_mesh(&im, x0, y0, tile, th, &m, palette, 8, err);
            sp_mesh_clear(&m);
            char name[SP_GEN_NAME_MAX]; /* clipped to the tile */
            snprintf(name, sizeof name, "%.*s", (tile - 2) / (6 * text), info.style);
            sp_image_text(&im, x0 + 2, y0 + th, text, name, faint);
        }
        sp_image_rect(&im, 0, r * tile + tile - 1, w, 1, rule); /* a rule between rows */
    }
    if (rc == 0)
        rc = sp_image_write_png(&im, path, err);
    sp_image_clear(&im);
    return rc;
}
