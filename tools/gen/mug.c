/* mug.c - mugs and cups: hollow turned bodies (straight, tapered, bellied) with a torus
 * or D-shaped tube handle on the right (+X), handleless tumblers and paper cups, and a
 * teacup on its saucer (mug_saucer). */
#include <math.h>

#include "family.h"

enum { BODY, HANDLE };
static const char *const labels[] = {"body", "handle"};

enum { ROUND_HANDLE, D_HANDLE, TEACUP, TUMBLER, PAPER_CUP };
static const sp_gen_style styles[] = {
    {"mug_round_handle", "mug_handle", 1, 0.45,
     "hollow mug, straight, tapered or bellied, torus-arc handle"},
    {"mug_d_handle", "mug_handle", 1, 0.20, "hollow mug with a D-shaped handle swept from a tube"},
    {"teacup_saucer", "mug_saucer", 1, 0.08,
     "wide teacup with a small handle, on a saucer (labelled body, as ShapeNet has no saucer)"},
    {"tumbler", "mug_plain", 1, 0.17, "handleless cup or beaker, straight or flared"},
    {"paper_cup", "mug_plain", 1, 0.10, "strongly tapered cup with a rolled rim"},
};

/* A hollow body of revolution: the outside profile (n points (r, y) from the foot up to
 * the rim), a wall of thickness wall, a floor of thickness floor_t above the foot. Writes
 * the closed lathe profile (axis, outside up, over the rim, inside down, inner floor,
 * axis) into ry and returns its point count (at most 2 n + 4). */
static int hollow(const double *out, int n, double wall, double floor_t, double *ry)
{
    int m = 0;
    double y_floor = out[1] + floor_t;
    ry[2 * m] = 0;
    ry[2 * m++ + 1] = out[1];
    for (int i = 0; i < n; i++) {
        ry[2 * m] = out[2 * i];
        ry[2 * m++ + 1] = out[2 * i + 1];
    }
    for (int i = n - 1; i >= 1 && out[2 * i + 1] > y_floor; i--) {
        ry[2 * m] = out[2 * i] - wall;
        ry[2 * m++ + 1] = out[2 * i + 1];
    }
    /* The outside radius at the floor's height, then in by the wall. */
    double r = out[2 * (n - 1)];
    for (int i = 1; i < n; i++)
        if (out[2 * i + 1] >= y_floor) {
            double u = (y_floor - out[2 * i - 1]) / (out[2 * i + 1] - out[2 * i - 1]);
            r = out[2 * (i - 1)] + u * (out[2 * i] - out[2 * (i - 1)]);
            break;
        }
    ry[2 * m] = r - wall;
    ry[2 * m++ + 1] = y_floor;
    ry[2 * m] = 0;
    ry[2 * m++ + 1] = y_floor;
    return m;
}

static void build(sp_gen_ctx *g, int style)
{
    double h, r0, r1, belly = 0;
    switch (style) {
    case TEACUP:
        h = sp_gen_uni(g, 0.05, 0.07);
        r1 = sp_gen_uni(g, 0.042, 0.055);
        r0 = r1 * sp_gen_uni(g, 0.45, 0.6);
        break;
    case TUMBLER:
        h = sp_gen_mid(g, 0.07, 0.15);
        r1 = sp_gen_uni(g, 0.032, 0.045);
        r0 = r1 * sp_gen_uni(g, 0.7, 1.0);
        break;
    case PAPER_CUP:
        h = sp_gen_mid(g, 0.08, 0.14);
        r1 = sp_gen_uni(g, 0.035, 0.048);
        r0 = r1 * sp_gen_uni(g, 0.6, 0.75);
        break;
    default:
        h = sp_gen_mid(g, 0.08, 0.125);
        r1 = sp_gen_mid(g, 0.035, 0.05);
        r0 = r1 * (sp_gen_chance(g, 0.6) ? 1.0 : sp_gen_uni(g, 0.8, 1.1));
        belly = sp_gen_chance(g, 0.25) ? sp_gen_uni(g, 0.05, 0.15) * r1 : 0;
        break;
    }
    double wall = style == PAPER_CUP ? 0.0015 : sp_gen_uni(g, 0.003, 0.006);
    double floor_t = style == PAPER_CUP ? 0.004 : sp_gen_uni(g, 0.005, 0.01);
    double y0 = 0;
    if (style == TEACUP) { /* the saucer: a shallow dish under the cup */
        sp_gen_use(g, BODY);
        double rs = r1 * sp_gen_uni(g, 1.45, 1.7), hs = sp_gen_uni(g, 0.012, 0.02);
        double ry[16] = {0,  0,          0.45 * rs, 0,        0.5 * rs, 0.004, rs,
                         hs, rs - 0.004, hs,        0.5 * rs, 0.007,    0,     0.007};
        sp_prim_lathe(&g->prim, sp_xform_identity(), ry, 7, SEG_ROUND + 16);
        y0 = 0.006;
    }
    /* The outside profile: foot, wall (bellied or straight), rim. */
    double out[2 * 12];
    int n = 0;
    double foot = fmin(0.004, 0.3 * floor_t);
    out[n++] = r0 - foot;
    out[n++] = y0;
    out[n++] = r0;
    out[n++] = y0 + foot;
    int steps = belly > 0 || style == TEACUP ? 6 : 1;
    for (int i = 1; i <= steps; i++) {
        double u = (double)i / steps;
        double r = r0 + (r1 - r0) * (style == TEACUP ? sqrt(u) : u) +
                   belly * sin(SP_GEN_PI * u) * (u < 1 ? 1 : 0);
        out[n++] = r;
        out[n++] = y0 + foot + (h - foot) * u;
    }
    double ry[2 * 32];
    int m = hollow(out, n / 2, wall, floor_t, ry);
    sp_gen_use(g, BODY);
    sp_prim_lathe(&g->prim, sp_xform_identity(), ry, m, SEG_ROUND + 8);
    if (style == PAPER_CUP) /* the rolled rim */
        sp_prim_torus(&g->prim,
                      sp_xform_mul(sp_xform_translate(0, y0 + h - 0.001, 0),
                                   sp_xform_rotate(0, SP_GEN_PI / 2)),
                      r1 + 0.0005, 0.0018, 0, 2 * SP_GEN_PI, SEG_ROUND + 8, 6);
    if (style == TUMBLER || style == PAPER_CUP)
        return;

    /* The handle on the right: its ends sink into the wall, at heights ya and yb. */
    sp_gen_use(g, HANDLE);
    double ya = y0 + h * sp_gen_uni(g, 0.15, 0.3), yb = y0 + h * sp_gen_uni(g, 0.72, 0.88);
    if (style == TEACUP) {
        ya = y0 + h * 0.35;
        yb = y0 + h * 0.85;
    }
    double ra = r0 + (r1 - r0) * (ya - y0) / h, rb = r0 + (r1 - r0) * (yb - y0) / h;
    double tube = style == TEACUP ? sp_gen_uni(g, 0.003, 0.004) : sp_gen_uni(g, 0.005, 0.0085);
    double reach = style == TEACUP ? sp_gen_uni(g, 0.015, 0.022) : sp_gen_uni(g, 0.022, 0.038);
    double xa = ra + belly * 0.5 - wall, xb = rb + belly * 0.5 - wall;
    if (style == D_HANDLE) {
        double pts[4 * 3] = {xa, ya, 0,  xa + reach, ya + 0.1 * (yb - ya), 0, xb + reach, yb,
                             0,  xb, yb, 0};
        double path[3 * 64];
        int np = sp_gen_round_path(pts, 4, 0.5 * fmin(reach, yb - ya), 6, path, 64);
        if (np > 0)
            sp_prim_tube(&g->prim, sp_xform_identity(), path, np, tube, SEG_THIN);
        return;
    }
    /* A torus arc through both ends, bulging out by reach: a circle through (xa, ya),
     * (xb, yb) and the apex (max(xa, xb) + reach, mid height). */
    double xm = fmax(xa, xb) + reach, ym = 0.5 * (ya + yb);
    double ax = xa, ay = ya, bx = xm, by = ym, cx = xb, cy = yb;
    double dd = 2 * (ax * (by - cy) + bx * (cy - ay) + cx * (ay - by));
    double ux = ((ax * ax + ay * ay) * (by - cy) + (bx * bx + by * by) * (cy - ay) +
                 (cx * cx + cy * cy) * (ay - by)) /
                dd;
    double uy = ((ax * ax + ay * ay) * (cx - bx) + (bx * bx + by * by) * (ax - cx) +
                 (cx * cx + cy * cy) * (bx - ax)) /
                dd;
    double R = hypot(ax - ux, ay - uy);
    double a0 = atan2(ay - uy, ax - ux), a1 = atan2(cy - uy, cx - ux);
    if (a1 < a0)
        a1 += 2 * SP_GEN_PI;
    if (R <= tube)
        R = tube * 1.5;
    sp_prim_torus(&g->prim, sp_xform_translate(ux, uy, 0), R, tube, a0, a1, SEG_ROUND, SEG_THIN);
}

const sp_gen_family sp_gen_mug = {
    .name = "mug",
    .labels = labels,
    .n_labels = 2,
    .styles = styles,
    .n_styles = (int)(sizeof styles / sizeof styles[0]),
    .build = build,
};
