/* lamp.c - lamps: table and floor lamps with turned or cylindrical bases and conical or
 * drum shades, torchieres, desk lamps with a jointed arm, arc floor lamps, and pendant
 * lamps hanging from a ceiling canopy (lamp_pendant: a straight lamp upside down). Shades
 * are thin shells (a lathed loop), open at both ends as real shades are. */
#include <math.h>

#include "family.h"

enum { BASE, TUBE, SHADE, CANOPY };
static const char *const labels[] = {"base", "tube", "lampshade", "canopy"};

enum { TABLE, FLOOR, TORCHIERE, DESK_ARM, ARC, PENDANT };
static const sp_gen_style styles[] = {
    {"table_lamp", "lamp_straight", 1, 0.30,
     "turned, round or square base, short tube, drum or conical shade"},
    {"floor_lamp", "lamp_straight", 1, 0.15, "disc base, tall thin tube, shade on top"},
    {"torchiere", "lamp_straight", 1, 0.07, "floor lamp with an upturned bowl shade"},
    {"desk_arm", "lamp_arm", 1, 0.20,
     "desk lamp: base, upright, forward arm, conical shade hanging from its end"},
    {"arc_floor", "lamp_arm", 1, 0.13,
     "heavy base, tube rising and arcing forwards, dome shade hanging from it"},
    {"pendant", "lamp_pendant", 1, 0.15, "ceiling canopy, cord, shade below"},
};

/* A shade as a thin shell: bottom radius rb at y, top radius rt at y + h, wall t; a dome
 * when dome (a quarter ellipse from the rim up to a small top opening). */
static void shade(sp_gen_ctx *g, sp_xform at, double rb, double rt, double h, double t, int dome)
{
    sp_gen_use(g, SHADE);
    double ry[2 * 24];
    int n = 0;
    if (dome) {
        int m = 8;
        for (int i = 0; i <= m; i++) { /* the outside, rim up to the top */
            double a = 0.5 * SP_GEN_PI * i / m;
            ry[2 * n] = rt + (rb - rt) * cos(a);
            ry[2 * n++ + 1] = h * sin(a);
        }
        for (int i = m; i >= 0; i--) { /* the inside, back down */
            double a = 0.5 * SP_GEN_PI * i / m;
            ry[2 * n] = rt - t + (rb - rt) * cos(a);
            ry[2 * n++ + 1] = (h - t) * sin(a);
        }
    } else {
        ry[2 * n] = rb;
        ry[2 * n++ + 1] = 0;
        ry[2 * n] = rt;
        ry[2 * n++ + 1] = h;
        ry[2 * n] = rt - t;
        ry[2 * n++ + 1] = h;
        ry[2 * n] = rb - t;
        ry[2 * n++ + 1] = 0;
    }
    /* Outside up, inside down: counter-clockwise in (r, y), the shell on the left. */
    sp_prim_lathe_loop(&g->prim, at, ry, n, SEG_ROUND + 8);
}

/* A base at the origin, its height returned; a turned vase only when vase is set (table
 * lamps), else a block, a cone or a disc. */
static double base(sp_gen_ctx *g, double scale, int vase)
{
    sp_gen_use(g, BASE);
    int kind = sp_gen_int(g, vase ? 0 : 1, 3);
    double r = sp_gen_uni(g, 0.06, 0.1) * scale, h;
    switch (kind) {
    case 0: { /* a turned vase */
        h = sp_gen_uni(g, 0.12, 0.3) * scale;
        double belly = sp_gen_uni(g, 1.0, 1.5);
        double ry[2 * 14];
        int n = 0;
        ry[2 * n] = 0;
        ry[2 * n++ + 1] = 0;
        for (int i = 0; i <= 10; i++) {
            double u = i / 10.0;
            ry[2 * n] = r * (0.6 + (belly - 0.6) * sin(SP_GEN_PI * (0.15 + 0.75 * u))) *
                        (u > 0.95 ? 0.5 : 1);
            ry[2 * n++ + 1] = h * u;
        }
        ry[2 * n] = 0;
        ry[2 * n++ + 1] = h;
        sp_prim_lathe(&g->prim, sp_xform_identity(), ry, n, SEG_ROUND);
        break;
    }
    case 1: /* a square block */
        h = sp_gen_uni(g, 0.02, 0.07) * scale;
        sp_gen_block(g, -r, 0, -r, r, h, r, sp_gen_uni(g, 0.003, 0.02));
        break;
    case 2: /* a cone */
        h = sp_gen_uni(g, 0.04, 0.12) * scale;
        sp_prim_cylinder(&g->prim, sp_xform_identity(), r * 1.2, r * 0.3, h, SEG_ROUND);
        break;
    default: { /* a flat disc with a rounded edge */
        h = sp_gen_uni(g, 0.015, 0.035) * scale;
        double e = 0.4 * h;
        double ry[12] = {0, 0,       r * 1.2,   0, r * 1.2 + e * 0.3, 0.5 * h, r * 1.2,
                         h, 0.3 * r, h + 0.004, 0, h + 0.004};
        sp_prim_lathe(&g->prim, sp_xform_identity(), ry, 6, SEG_ROUND);
        break;
    }
    }
    return h;
}

static void build(sp_gen_ctx *g, int style)
{
    switch (style) {
    case TABLE:
    case FLOOR:
    case TORCHIERE: {
        int floor = style != TABLE;
        double hb = base(g, floor ? 1.6 : 1.0, !floor);
        double total = floor ? sp_gen_mid(g, 1.4, 1.9) : sp_gen_mid(g, 0.38, 0.7);
        double sh = style == TORCHIERE ? sp_gen_uni(g, 0.1, 0.18)
                                       : sp_gen_uni(g, 0.16, 0.32) * (floor ? 1.3 : 1);
        double rb = style == TORCHIERE ? sp_gen_uni(g, 0.04, 0.06)
                                       : sp_gen_uni(g, 0.1, 0.2) * (floor ? 1.2 : 1);
        double rt = style == TORCHIERE
                        ? sp_gen_uni(g, 0.17, 0.24)
                        : rb * (sp_gen_chance(g, 0.35) ? 1.0 : sp_gen_uni(g, 0.5, 0.8));
        if (total < hb + sh + 0.12) /* a tall base makes a taller lamp */
            total = hb + sh + 0.12;
        /* The tube reaches into the shade (it carries the bulb holder). */
        double y_shade = total - sh;
        sp_gen_use(g, TUBE);
        double tr = floor ? sp_gen_uni(g, 0.01, 0.018) : sp_gen_uni(g, 0.008, 0.02);
        double top = style == TORCHIERE ? y_shade + 0.02 : y_shade + 0.5 * sh;
        sp_prim_cylinder(&g->prim, sp_xform_translate(0, hb - 0.003, 0), tr, tr, top - hb + 0.003,
                         SEG_MID);
        shade(g, sp_xform_translate(0, y_shade, 0), rb, rt, sh, 0.003,
              style == TORCHIERE && sp_gen_chance(g, 0.5));
        break;
    }
    case DESK_ARM: {
        double hb = base(g, 0.9, 0);
        sp_gen_use(g, TUBE);
        double up = sp_gen_uni(g, 0.25, 0.45), reach = sp_gen_uni(g, 0.25, 0.45);
        double tr = sp_gen_uni(g, 0.006, 0.011);
        double drop = sp_gen_uni(g, -0.05, 0.08);
        /* Upright, elbow, arm forwards (slightly down), the head at its end. */
        double pts[3 * 3] = {0, hb - 0.003, 0, 0, hb + up, -0.02, 0, hb + up - drop, reach};
        double path[3 * 24];
        int n = sp_gen_round_path(pts, 3, 0.03, 4, path, 24);
        if (n > 0)
            sp_prim_tube(&g->prim, sp_xform_identity(), path, n, tr, SEG_THIN);
        sp_prim_ellipsoid(&g->prim, sp_xform_translate(0, hb + up, -0.02), tr * 1.8, tr * 1.8,
                          tr * 1.8, SEG_THIN);
        double rb = sp_gen_uni(g, 0.06, 0.1), sh = sp_gen_uni(g, 0.08, 0.15);
        shade(g, sp_xform_translate(0, hb + up - drop - sh + 0.01, reach), rb,
              rb * sp_gen_uni(g, 0.2, 0.45), sh, 0.002, sp_gen_chance(g, 0.4));
        break;
    }
    case ARC: {
        double hb = base(g, 1.7, 0);
        sp_gen_use(g, TUBE);
        double H = sp_gen_mid(g, 1.6, 2.1), reach = sp_gen_uni(g, 0.9, 1.6);
        double tr = sp_gen_uni(g, 0.01, 0.016);
        /* Straight up, then half an ellipse over to the front: it leaves the upright
         * going up and ends pointing straight down, where the shade hangs. */
        double pts[3 * 20], amp = 0.35 * reach, rise = H - amp;
        int n = 0;
        pts[3 * n] = 0;
        pts[3 * n + 1] = hb - 0.003;
        pts[3 * n++ + 2] = 0;
        for (int i = 0; i <= 16; i++) {
            double th = SP_GEN_PI * (1 - i / 16.0);
            pts[3 * n] = 0;
            pts[3 * n + 1] = rise + amp * sin(th);
            pts[3 * n++ + 2] = 0.5 * reach * (1 + cos(th));
        }
        sp_prim_tube(&g->prim, sp_xform_identity(), pts, n, tr, SEG_THIN);
        double end_y = pts[3 * (n - 1) + 1], end_z = pts[3 * (n - 1) + 2];
        double rb = sp_gen_uni(g, 0.15, 0.25), sh = sp_gen_uni(g, 0.12, 0.22);
        shade(g, sp_xform_translate(0, end_y - sh + 0.02, end_z), rb, rb * sp_gen_uni(g, 0.1, 0.3),
              sh, 0.003, 1);
        break;
    }
    default: { /* pendant: canopy at the top, cord, shade; built from the shade's rim up */
        double rb = sp_gen_uni(g, 0.1, 0.25), sh = sp_gen_uni(g, 0.1, 0.3);
        double cord = sp_gen_uni(g, 0.3, 1.0);
        shade(g, sp_xform_identity(), rb, rb * sp_gen_uni(g, 0.1, 0.5), sh, 0.003,
              sp_gen_chance(g, 0.6));
        sp_gen_use(g, TUBE);
        sp_prim_cylinder(&g->prim, sp_xform_translate(0, 0.5 * sh, 0), 0.004, 0.004,
                         cord + 0.5 * sh, SEG_THIN);
        sp_prim_cylinder(&g->prim, sp_xform_translate(0, 0.4 * sh, 0), 0.02, 0.018, 0.1 * sh + 0.03,
                         SEG_MID);
        sp_gen_use(g, CANOPY);
        double cr = sp_gen_uni(g, 0.05, 0.08), ch = sp_gen_uni(g, 0.02, 0.05);
        sp_prim_cylinder(&g->prim, sp_xform_translate(0, sh + cord - 0.002, 0), cr * 0.8, cr, ch,
                         SEG_ROUND);
        break;
    }
    }
}

const sp_gen_family sp_gen_lamp = {
    .name = "lamp",
    .labels = labels,
    .n_labels = 4,
    .styles = styles,
    .n_styles = (int)(sizeof styles / sizeof styles[0]),
    .build = build,
};
