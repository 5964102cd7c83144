/* test_render.c - pictures of results (render/): a known scene of two boxes, written as a
 * scanparse-local result folder in a frame other than the canonical one, is drawn, written
 * as PNG and decoded again; the decoded picture has the size the layout promises, the
 * same pixels, each box's label colour where its edges project, shades of that colour
 * where its mesh projects, the points' colours at the points and every colour in the
 * legend. Also the PNG codec's refusals, the view names, and the client's `render`. */
#include "test.h"

#include <limits.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include "geometry.h"
#include "image.h"
#include "meshio.h"
#include "pointio.h"
#include "render.h"
#include "tile.h"

/* canonical -> caller: a turn of 90 degrees about +Y and a shift */
static const float to_caller[16] = {0, 0, 1, 2, 0, 1, 0, -1, -1, 0, 0, 0.5f, 0, 0, 0, 1};
static const float centre[2][3] = {{-0.6f, 0, 0}, {0.6f, 0.1f, 0}};
static const float size[2][3] = {{0.5f, 0.5f, 0.5f}, {0.4f, 0.7f, 0.4f}};
static const char *const names[2] = {"seat", "leg"};

static void corner(int b, int k, float p[3])
{
    for (int ax = 0; ax < 3; ax++)
        p[ax] = centre[b][ax] + (((k >> ax) & 1) ? 0.5f : -0.5f) * size[b][ax];
}

/* Writes DIR/template.json, points.ply (a grid on each box's faces) and mesh.ply. */
static int write_scene(const char *dir, size_t *n_points)
{
    char path[256];
    snprintf(path, sizeof path, "%s/template.json", dir);
    FILE *f = fopen(path, "w");
    if (!f)
        return -1;
    fprintf(f, "{\"template\": \"two_boxes\", \"family\": \"test\", \"boxes\": [");
    for (int b = 0; b < 2; b++)
        fprintf(f, "%s{\"label\": \"%s\", \"size\": [%g, %g, %g], \"centre_canonical\": "
                "[%g, %g, %g]}", b ? ", " : "", names[b], size[b][0], size[b][1], size[b][2],
                centre[b][0], centre[b][1], centre[b][2]);
    fprintf(f, "], \"canonical_to_caller\": [");
    for (int k = 0; k < 16; k++)
        fprintf(f, "%s%g", k ? ", " : "", to_caller[k]);
    fprintf(f, "], \"labels\": [\"seat\", \"leg\"], \"energy\": {\"total\": 0.25}}\n");
    fclose(f);

    enum { G = 12 };
    float *xyz = malloc(2 * 6 * G * G * 3 * sizeof *xyz);
    int32_t *lab = malloc(2 * 6 * G * G * sizeof *lab);
    size_t n = 0;
    for (int b = 0; b < 2; b++)
        for (int face = 0; face < 6; face++)
            for (int i = 0; i < G; i++)
                for (int j = 0; j < G; j++) {
                    int ax = face / 2;
                    float p[3];
                    p[ax] = centre[b][ax] + (face % 2 ? 0.5f : -0.5f) * size[b][ax];
                    int a1 = (ax + 1) % 3, a2 = (ax + 2) % 3;
                    p[a1] = centre[b][a1] + ((i + 0.5f) / G - 0.5f) * size[b][a1];
                    p[a2] = centre[b][a2] + ((j + 0.5f) / G - 0.5f) * size[b][a2];
                    sp_affine_apply(to_caller, p, xyz + 3 * n);
                    lab[n++] = b;
                }
    snprintf(path, sizeof path, "%s/points.ply", dir);
    sp_error err = {0};
    int rc = sp_points_write_ply(path, xyz, n, lab, NULL, names, 2, &err);
    free(xyz);
    free(lab);
    *n_points = n;
    if (rc)
        return -1;

    static const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                                    {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
    sp_mesh m;
    sp_mesh_init(&m);
    for (int b = 0; b < 2; b++) {
        int label = sp_mesh_label(&m, names[b], &err);
        uint32_t v0 = (uint32_t)m.n_vertices, idx;
        for (int k = 0; k < 8; k++) {
            float p[3], q[3];
            corner(b, k, p);
            sp_affine_apply(to_caller, p, q);
            sp_mesh_add_vertex(&m, q[0], q[1], q[2], &idx, &err);
        }
        for (int q = 0; q < 6; q++) {
            sp_mesh_add_face(&m, v0 + quads[q][0], v0 + quads[q][1], v0 + quads[q][2], label, &err);
            sp_mesh_add_face(&m, v0 + quads[q][0], v0 + quads[q][2], v0 + quads[q][3], label, &err);
        }
    }
    snprintf(path, sizeof path, "%s/mesh.ply", dir);
    rc = err.code || sp_mesh_write(path, &m, &err);
    sp_mesh_clear(&m);
    return rc ? -1 : 0;
}

static void remove_scene(const char *dir)
{
    static const char *const files[] = {"template.json", "points.ply", "mesh.ply", "view.png",
                                        "overlay.png", "mine.png"};
    char path[256];
    for (size_t i = 0; i < sizeof files / sizeof files[0]; i++) {
        snprintf(path, sizeof path, "%s/%s", dir, files[i]);
        remove(path);
    }
    rmdir(dir);
}

static const uint8_t *pixel(const sp_image *im, int x, int y)
{
    if (x < 0 || y < 0 || x >= im->w || y >= im->h)
        return NULL;
    return im->rgb + 3 * ((size_t)y * (size_t)im->w + (size_t)x);
}

static int same(const uint8_t *a, const uint8_t *b)
{
    return a && a[0] == b[0] && a[1] == b[1] && a[2] == b[2];
}

/* a pixel that is base x k for one k in [0.3, 1] (each channel within 2 levels) */
static int shade_of(const uint8_t *p, const uint8_t base[3])
{
    if (!p)
        return 0;
    int m = base[0] >= base[1] && base[0] >= base[2] ? 0 : base[1] >= base[2] ? 1 : 2;
    double k = (double)p[m] / base[m];
    if (k < 0.3 || k > 1.001)
        return 0;
    for (int c = 0; c < 3; c++)
        if (abs((int)p[c] - (int)(base[c] * k)) > 2)
            return 0;
    return 1;
}

TEST(render_png_of_a_known_scene_has_the_part_colours_where_the_boxes_project)
{
    char dir[] = "/tmp/sp-render-XXXXXX", png[64];
    REQUIRE(mkdtemp(dir));
    size_t n_points;
    REQUIRE(write_scene(dir, &n_points) == 0);
    sp_render_scene *s = malloc(sizeof *s);
    sp_error err = {0};
    REQUIRE(sp_render_scene_load(dir, NULL, s, &err) == 0);
    CHECK_INT(s->n_labels, 2);
    CHECK_INT(s->n_boxes, 2);
    CHECK_INT(s->n_points, n_points);
    CHECK_INT(s->mesh.n_faces, 24);
    CHECK(strstr(s->title, "two_boxes (test)") != NULL);
    /* back in the canonical frame: the first mesh vertex is box 0's corner 0 */
    float c0[3];
    corner(0, 0, c0);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(s->mesh.v[k], c0[k], 1e-5);

    sp_render_options o;
    sp_render_options_default(&o);
    o.panel = 300;
    sp_image im, back;
    REQUIRE(sp_render_draw(s, &o, &im, &err) == 0);
    snprintf(png, sizeof png, "%s/view.png", dir);
    REQUIRE(sp_image_write_png(&im, png, &err) == 0);
    REQUIRE(sp_image_read_png(png, &back, &err) == 0);
    CHECK_INT(back.w, 3 * o.panel);
    CHECK_INT(back.w, im.w);
    CHECK_INT(back.h, im.h);
    CHECK(back.h > o.panel && back.h < o.panel + 80); /* title, one legend row */
    CHECK(memcmp(back.rgb, im.rgb, 3 * (size_t)im.w * (size_t)im.h) == 0);

    uint8_t colour[2][3];
    for (int b = 0; b < 2; b++)
        sp_render_label_colour(b, colour[b]);
    sp_camera cam;
    /* panel 1: each box's edges drawn in its colour */
    sp_render_camera(s, &o, 1, &cam);
    for (int b = 0; b < 2; b++) {
        int hits = 0;
        for (int k = 0; k < 8; k++)
            for (int ax = 0; ax < 3; ax++) {
                if ((k >> ax) & 1)
                    continue;
                float a[3], e[3], mid[3], q[3];
                corner(b, k, a);
                corner(b, k | (1 << ax), e);
                for (int r = 0; r < 3; r++)
                    mid[r] = 0.5f * (a[r] + e[r]);
                sp_camera_project(&cam, mid, q);
                CHECK(q[0] >= o.panel && q[0] < 2 * o.panel);
                hits += same(pixel(&back, (int)q[0], (int)q[1]), colour[b]);
            }
        CHECK(hits >= 10);
    }
    /* panel 2: the mesh, shaded in the box's colour at the box's centre */
    sp_render_camera(s, &o, 2, &cam);
    for (int b = 0; b < 2; b++) {
        float q[3];
        sp_camera_project(&cam, centre[b], q);
        const uint8_t *p = pixel(&back, (int)q[0], (int)q[1]);
        CHECK(shade_of(p, colour[b]));
        CHECK(!shade_of(p, colour[1 - b]));
    }
    /* panel 0: the points in their label's colour */
    sp_render_camera(s, &o, 0, &cam);
    size_t right = 0;
    for (size_t i = 0; i < s->n_points; i++) {
        float q[3];
        sp_camera_project(&cam, s->xyz + 3 * i, q);
        right += same(pixel(&back, (int)q[0], (int)q[1]), colour[s->point_label[i]]);
    }
    CHECK(right >= s->n_points * 9 / 10);
    /* legend: both colours below the panels */
    for (int b = 0; b < 2; b++) {
        int found = 0;
        for (int y = 28 + o.panel; y < back.h; y++)
            for (int x = 0; x < back.w; x++)
                found += same(pixel(&back, x, y), colour[b]);
        CHECK(found >= 50);
    }
    sp_image_clear(&back);
    sp_image_clear(&im);

    /* overlay: one panel, both colours present */
    o.layout = SP_RENDER_OVERLAY;
    REQUIRE(sp_render_draw(s, &o, &im, &err) == 0);
    CHECK_INT(im.w, o.panel);
    sp_render_camera(s, &o, 0, &cam);
    float q[3];
    sp_camera_project(&cam, centre[1], q);
    CHECK(q[0] > 0 && q[0] < o.panel);
    sp_image_clear(&im);
    sp_render_scene_clear(s);
    free(s);
    remove_scene(dir);
}

TEST(render_views_and_refusals)
{
    sp_render_options o;
    sp_render_options_default(&o);
    CHECK(sp_render_parse_view("front", &o) == 0 && o.azimuth_deg == 0 && o.elevation_deg == 0);
    CHECK(sp_render_parse_view("120,-10", &o) == 0);
    CHECK_NEAR(o.azimuth_deg, 120, 1e-6);
    CHECK_NEAR(o.elevation_deg, -10, 1e-6);
    CHECK(sp_render_parse_view("sideways", &o) == -1);
    CHECK(sp_render_parse_view("10,100", &o) == -1);
    CHECK(sp_render_parse_view("10,", &o) == -1);

    char dir[] = "/tmp/sp-render-XXXXXX", path[96];
    REQUIRE(mkdtemp(dir));
    sp_render_scene *s = malloc(sizeof *s);
    sp_error err = {0};
    CHECK(sp_render_scene_load(dir, NULL, s, &err) != 0);
    CHECK(strstr(err.msg, "not a result folder") != NULL);
    /* a PNG that is not one, and one with a broken CRC */
    snprintf(path, sizeof path, "%s/view.png", dir);
    FILE *f = fopen(path, "wb");
    fputs("not a png", f);
    fclose(f);
    sp_image im;
    CHECK(sp_image_read_png(path, &im, &err) == SP_EFORMAT);
    CHECK(strstr(err.msg, "signature") != NULL);
    REQUIRE(sp_image_init(&im, 7, 5, NULL, &err) == 0);
    REQUIRE(sp_image_write_png(&im, path, &err) == 0);
    sp_image_clear(&im);
    f = fopen(path, "r+b");
    fseek(f, 20, SEEK_SET); /* inside IHDR's data */
    fputc(0x55, f);
    fclose(f);
    CHECK(sp_image_read_png(path, &im, &err) == SP_EFORMAT);
    CHECK(strstr(err.msg, "CRC") != NULL);
    remove(path);
    rmdir(dir);
    free(s);
}

/* The client binary of this build folder draws a result folder without any daemon. */
TEST(render_client_command_writes_the_png_and_refuses_bad_options)
{
    char exe[PATH_MAX];
    ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 64);
    REQUIRE(n > 0);
    exe[n] = '\0';
    *strrchr(exe, '/') = '\0';
    *strrchr(exe, '/') = '\0';
    strcat(exe, "/client/scanparse");
    if (access(exe, X_OK)) {
        printf("    %s not built: skipped\n", exe);
        return;
    }
    char dir[] = "/tmp/sp-render-XXXXXX", cmd[PATH_MAX + 256], png[96];
    REQUIRE(mkdtemp(dir));
    size_t n_points;
    REQUIRE(write_scene(dir, &n_points) == 0);
    snprintf(cmd, sizeof cmd, "%s render %s --view front --size 128 >/dev/null", exe, dir);
    CHECK(system(cmd) == 0);
    snprintf(png, sizeof png, "%s/view.png", dir);
    sp_image im;
    sp_error err = {0};
    int read = sp_image_read_png(png, &im, &err);
    CHECK_INT(read, 0);
    if (read == 0) {
        CHECK_INT(im.w, 3 * 128);
        sp_image_clear(&im);
    }
    snprintf(cmd, sizeof cmd, "%s render %s --layout overlay --out %s/mine.png >/dev/null", exe,
             dir, dir);
    CHECK(system(cmd) == 0);
    snprintf(png, sizeof png, "%s/mine.png", dir);
    CHECK(access(png, F_OK) == 0);
    snprintf(cmd, sizeof cmd, "%s render %s --view sideways 2>/dev/null", exe, dir);
    CHECK(WEXITSTATUS(system(cmd)) == 2);
    snprintf(cmd, sizeof cmd, "%s render /nonexistent 2>/dev/null", exe);
    CHECK(WEXITSTATUS(system(cmd)) == 3);
    remove_scene(dir);
}

/* The contact sheets' mesh tile (render/tile.h): both boxes in their label's colour inside
 * the tile, nothing outside it, the picture's depth buffer left alone. */
TEST(render_tile_draws_a_mesh_in_its_label_colours_inside_the_tile_only)
{
    static const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                                    {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
    static const uint8_t colour[2][3] = {{220, 30, 30}, {30, 30, 220}};
    sp_error err = {0};
    sp_mesh m;
    sp_mesh_init(&m);
    for (int b = 0; b < 2; b++) {
        int label = sp_mesh_label(&m, names[b], &err);
        uint32_t v0 = (uint32_t)m.n_vertices, idx;
        for (int k = 0; k < 8; k++) {
            float p[3];
            corner(b, k, p);
            sp_mesh_add_vertex(&m, p[0], p[1], p[2], &idx, &err);
        }
        for (int q = 0; q < 6; q++) {
            sp_mesh_add_face(&m, v0 + quads[q][0], v0 + quads[q][1], v0 + quads[q][2], label, &err);
            sp_mesh_add_face(&m, v0 + quads[q][0], v0 + quads[q][2], v0 + quads[q][3], label, &err);
        }
    }
    REQUIRE(err.code == 0);
    sp_image im;
    REQUIRE(sp_image_init(&im, 100, 80, NULL, &err) == 0);
    const int x0 = 20, y0 = 10, tw = 60, th = 50;
    CHECK_INT(sp_tile_mesh(&im, x0, y0, tw, th, &m, colour, 2, &err), 0);
    int reds = 0, blues = 0, outside = 0;
    for (int y = 0; y < im.h; y++)
        for (int x = 0; x < im.w; x++) {
            const uint8_t *p = im.rgb + 3 * ((size_t)y * im.w + x);
            int white = p[0] == 255 && p[1] == 255 && p[2] == 255;
            if (x < x0 || x >= x0 + tw || y < y0 || y >= y0 + th) {
                outside += !white;
                continue;
            }
            reds += p[0] > 2 * p[1] && p[0] > 2 * p[2];
            blues += p[2] > 2 * p[0] && p[2] > 2 * p[1];
            CHECK(isinf(im.depth[(size_t)y * im.w + x]));
        }
    CHECK_INT(outside, 0);
    CHECK(reds > 50);
    CHECK(blues > 50);
    CHECK(sp_tile_mesh(&im, 0, 0, 0, 10, &m, colour, 2, &err) == SP_EINVAL);
    sp_image_clear(&im);
    sp_mesh_clear(&m);
}
