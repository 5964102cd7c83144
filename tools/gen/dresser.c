/* dresser.c - dressers, chests of drawers and nightstands: on four short feet, on a plinth
 * (recessed toe kick or standing proud), and on a leg frame, which no template captures
 * exactly. Drawer fronts, knobs and bar handles belong to the body. */
#include <math.h>

#include "family.h"

enum { BODY, BASE, LEG };
static const char *const labels[] = {"body", "base", "leg"};

enum { ON_LEGS, ON_PLINTH, ON_FRAME };
static const sp_gen_style styles[] = {
    {"legs", "dresser_legs", 1, 0.42,
     "carcass, top slab, drawer fronts with knobs or bars, four short feet"},
    {"plinth", "dresser_plinth", 1, 0.45,
     "the carcass on a plinth, recessed at the front or proud"},
    {"frame_legs", "dresser_legs", 0, 0.13,
     "on a rail frame (labelled base) with four tall tapered legs (nearest: on feet)"},
};

static void build(sp_gen_ctx *g, int style)
{
    static const double kind_w[3] = {0.5, 0.25, 0.25}; /* dresser, tall chest, nightstand */
    int kind = sp_gen_pick(g, kind_w, 3);
    double w, h, d;
    if (kind == 0) {
        w = sp_gen_mid(g, 0.8, 1.7);
        h = sp_gen_mid(g, 0.7, 1.0);
        d = sp_gen_mid(g, 0.42, 0.55);
    } else if (kind == 1) {
        w = sp_gen_mid(g, 0.6, 1.0);
        h = sp_gen_mid(g, 1.0, 1.45);
        d = sp_gen_mid(g, 0.4, 0.55);
    } else {
        w = sp_gen_mid(g, 0.4, 0.6);
        h = sp_gen_mid(g, 0.45, 0.65);
        d = sp_gen_mid(g, 0.35, 0.45);
    }
    double y0; /* the carcass's bottom */
    if (style == ON_LEGS)
        y0 = sp_gen_uni(g, 0.05, 0.16);
    else if (style == ON_PLINTH)
        y0 = sp_gen_uni(g, 0.04, 0.11);
    else
        y0 = sp_gen_uni(g, 0.18, 0.3);
    if (kind == 2)
        y0 *= 0.8;

    /* The body: carcass, a top slab overhanging a little, drawer fronts, handles. */
    sp_gen_use(g, BODY);
    double top_t = sp_gen_uni(g, 0.018, 0.035),
           over = sp_gen_chance(g, 0.6) ? sp_gen_uni(g, 0.005, 0.03) : 0;
    sp_gen_block(g, -w / 2, y0, -d / 2, w / 2, y0 + h - top_t, d / 2 - 0.015, 0.004);
    sp_gen_block(g, -w / 2 - over, y0 + h - top_t, -d / 2 - 0.002, w / 2 + over, y0 + h,
                 d / 2 + over, sp_gen_uni(g, 0.002, 0.4 * top_t));
    int cols = w > 1.1 && sp_gen_chance(g, 0.7) ? sp_gen_int(g, 2, 3) : 1;
    int rows = kind == 2   ? sp_gen_int(g, 1, 3)
               : kind == 1 ? sp_gen_int(g, 4, 6)
                           : sp_gen_int(g, 3, 4);
    int handle = sp_gen_int(g, 0, 2);
    double gap = 0.004, fx = (w - 0.03 - gap * (cols + 1)) / cols;
    double fy = (h - top_t - 0.03 - gap * (rows + 1)) / rows;
    for (int r = 0; r < rows; r++)
        for (int c = 0; c < cols; c++) {
            double xa = -w / 2 + 0.015 + gap + c * (fx + gap), xb = xa + fx;
            double ya = y0 + 0.015 + gap + r * (fy + gap), yb = ya + fy;
            sp_gen_block(g, xa, ya, d / 2 - 0.017, xb, yb, d / 2, 0.002);
            double xm = 0.5 * (xa + xb), ym = 0.5 * (ya + yb);
            if (handle == 0) {
                for (int s = -1; s <= 1; s += (fx > 0.5 ? 2 : 4)) {
                    double x = fx > 0.5 ? xm + s * 0.25 * fx : xm;
                    sp_prim_ellipsoid(&g->prim, sp_xform_translate(x, ym, d / 2 + 0.01), 0.014,
                                      0.014, 0.012, SEG_THIN);
                }
            } else if (handle == 1) {
                double hw = fmin(0.16, 0.35 * fx);
                double a[3] = {xm - hw / 2, ym, d / 2 + 0.014},
                       b[3] = {xm + hw / 2, ym, d / 2 + 0.014};
                sp_prim_rod(&g->prim, sp_xform_identity(), a, b, 0.005, 0.005, 8);
                for (int s = -1; s <= 1; s += 2) {
                    double p[3] = {xm + s * (hw / 2 - 0.005), ym, d / 2 - 0.002},
                           q[3] = {xm + s * (hw / 2 - 0.005), ym, d / 2 + 0.015};
                    sp_prim_rod(&g->prim, sp_xform_identity(), p, q, 0.004, 0.004, 6);
                }
            } else { /* a finger pull along the drawer's top edge */
                sp_gen_block(g, xm - 0.3 * fx, yb - 0.025, d / 2 - 0.002, xm + 0.3 * fx, yb - 0.005,
                             d / 2 + 0.012, 0.003);
            }
        }

    switch (style) {
    case ON_LEGS: {
        sp_gen_use(g, LEG);
        static const double lw[LEG_KINDS] = {3, 3, 1};
        sp_gen_leg_look look = sp_gen_leg_draw(g, lw, 0.018, 0.03);
        double in = sp_gen_uni(g, 0.01, 0.05) + look.r_top,
               splay = sp_gen_chance(g, 0.4) ? 0.02 : 0;
        for (int i = 0; i < 4; i++) {
            double sx = i & 1 ? 1 : -1, sz = i & 2 ? 1 : -1;
            double a[3] = {sx * (w / 2 - in), y0 + 0.004, sz * (d / 2 - 0.015 - in)},
                   b[3] = {a[0] + sx * splay, 0, a[2] + sz * splay};
            sp_gen_leg(g, &look, a, b);
        }
        break;
    }
    case ON_PLINTH: {
        sp_gen_use(g, BASE);
        if (sp_gen_chance(g, 0.65)) { /* recessed: a toe kick at the front */
            double kick = sp_gen_uni(g, 0.02, 0.07), side = sp_gen_uni(g, 0.0, 0.03);
            sp_gen_block(g, -w / 2 + side, 0, -d / 2, w / 2 - side, y0 + 0.003,
                         d / 2 - 0.015 - kick, 0.002);
        } else { /* proud: a moulded base a little larger than the carcass */
            double out = sp_gen_uni(g, 0.005, 0.02);
            sp_gen_block(g, -w / 2 - out, 0, -d / 2, w / 2 + out, y0 + 0.003, d / 2 + out,
                         sp_gen_uni(g, 0.002, 0.01));
        }
        break;
    }
    default: { /* a frame of rails under the carcass, legs under its corners */
        sp_gen_use(g, BASE);
        double rh = sp_gen_uni(g, 0.04, 0.08), in = 0.01;
        double yt = y0 + 0.003;
        sp_gen_block(g, -w / 2 + in, yt - rh, d / 2 - 0.035 - in, w / 2 - in, yt,
                     d / 2 - 0.015 - in, 0.002);
        sp_gen_block(g, -w / 2 + in, yt - rh, -d / 2 + in, w / 2 - in, yt, -d / 2 + in + 0.02,
                     0.002);
        sp_gen_block(g, -w / 2 + in, yt - rh, -d / 2 + in, -w / 2 + in + 0.02, yt,
                     d / 2 - 0.015 - in, 0.002);
        sp_gen_block(g, w / 2 - in - 0.02, yt - rh, -d / 2 + in, w / 2 - in, yt, d / 2 - 0.015 - in,
                     0.002);
        sp_gen_use(g, LEG);
        sp_gen_leg_look look = {sp_gen_chance(g, 0.7) ? LEG_ROUND : LEG_SQUARE,
                                sp_gen_uni(g, 0.016, 0.025), sp_gen_uni(g, 0.4, 0.7)};
        double splay = sp_gen_uni(g, 0.02, 0.06);
        for (int i = 0; i < 4; i++) {
            double sx = i & 1 ? 1 : -1, sz = i & 2 ? 1 : -1;
            double a[3] = {sx * (w / 2 - in - look.r_top), yt - rh + 0.004,
                           sz * (d / 2 - 0.015 - in - look.r_top)},
                   b[3] = {a[0] + sx * splay, 0, a[2] + sz * splay};
            sp_gen_leg(g, &look, a, b);
        }
        break;
    }
    }
}

const sp_gen_family sp_gen_dresser = {
    .name = "dresser",
    .labels = labels,
    .n_labels = 3,
    .styles = styles,
    .n_styles = (int)(sizeof styles / sizeof styles[0]),
    .build = build,
};
