/* monitor.c - monitors on a stand: flat panels (16:9, 16:10, ultrawide) on rectangular,
 * round or V-shaped bases, curved ultrawide panels, and deep CRT monitors. All have the
 * structure of the one monitor template: screen, neck, base. */
#include <math.h>

#include "family.h"

enum { SCREEN, NECK, BASE };
static const char *const labels[] = {"screen", "neck", "base"};

enum { FLAT_RECT, FLAT_ROUND, FLAT_V, CURVED, CRT };
static const sp_gen_style styles[] = {
    {"flat_rect_base", "monitor_stand", 1, 0.35,
     "flat panel, back housing, straight or leaning neck, rounded rectangular base"},
    {"flat_round_base", "monitor_stand", 1, 0.20,
     "flat panel on a round or oval base, round or flat neck"},
    {"flat_v_base", "monitor_stand", 1, 0.15, "flat panel on a two-pronged V base"},
    {"curved_wide", "monitor_stand", 1, 0.15, "curved ultrawide panel (an arc extruded upwards)"},
    {"crt", "monitor_stand", 1, 0.15,
     "deep CRT: a front bezel and a tapered tube housing on a swivel disc"},
};

static void base_plate(sp_gen_ctx *g, int kind, double bw, double bd, double bt, double zc)
{
    sp_gen_use(g, BASE);
    if (kind == FLAT_ROUND || kind == CRT) {
        double e = fmin(0.4 * bt, 0.006);
        double ry[12] = {0,  0,   1,          0, 1,         bt - e, 1 - e / (0.5 * bw),
                         bt, 0.5, bt + 0.003, 0, bt + 0.003};
        sp_prim_lathe(
            &g->prim,
            sp_xform_mul(sp_xform_translate(0, 0, zc), sp_xform_scale(0.5 * bw, 1, 0.5 * bd)), ry,
            6, SEG_ROUND + 8);
    } else if (kind == FLAT_V) {
        /* Two prongs from the neck's foot, spreading forwards. */
        double spread = sp_gen_uni(g, 0.35, 0.6);
        for (int s = -1; s <= 1; s += 2) {
            double o[3] = {0, 0, zc - 0.4 * bd}, dir[3] = {s * sin(spread), 0, cos(spread)},
                   up[3] = {0, 1, 0};
            static const double q[8] = {-1, 0, 1, 0, 1, 1, -1, 1};
            double len = bd / cos(spread);
            sp_section sec[2] = {{0, 0.02, bt, 0, 0}, {len, 0.014, bt * 0.7, 0, 0}};
            sp_prim_loft(&g->prim, sp_xform_frame(o, dir, up), q, 4, sec, 2);
        }
        sp_gen_block(g, -0.04, 0, zc - 0.4 * bd - 0.03, 0.04, bt, zc - 0.4 * bd + 0.04, 0.005);
    } else {
        double xz[2 * 16];
        int n = sp_gen_rounded_rect(bw, bw, bd, sp_gen_uni(g, 0.01, 0.3 * fmin(bw, bd)), 3, xz);
        sp_gen_slab(g, sp_xform_translate(0, 0, zc), xz, n, 0, bt);
    }
}

static void build(sp_gen_ctx *g, int style)
{
    if (style == CRT) {
        double W = sp_gen_mid(g, 0.34, 0.48), H = W * sp_gen_uni(g, 0.8, 0.9);
        double depth = W * sp_gen_uni(g, 0.8, 1.05), fd = sp_gen_uni(g, 0.05, 0.09);
        double hn = sp_gen_uni(g, 0.02, 0.05), bt = sp_gen_uni(g, 0.015, 0.03);
        double y0 = bt + hn; /* the housing's bottom */
        sp_gen_use(g, SCREEN);
        sp_gen_block(g, -W / 2, y0, -fd, W / 2, y0 + H, 0, sp_gen_uni(g, 0.01, 0.03));
        /* The tube housing: the front's outline lofted back, shrinking and sinking. */
        static const double q[8] = {-1, -1, 1, -1, 1, 1, -1, 1};
        double s1 = sp_gen_uni(g, 0.45, 0.65);
        sp_section sec[3] = {{0, 0.48 * W, 0.47 * H, 0, 0},
                             {0.4 * (depth - fd), 0.44 * W, 0.43 * H, 0, -0.01},
                             {depth - fd, 0.48 * W * s1, 0.47 * H * s1, 0, -0.1 * H}};
        /* The loft runs along local z: a half turn about y makes that -z (backwards). */
        sp_prim_loft(&g->prim,
                     sp_xform_mul(sp_xform_translate(0, y0 + H / 2, -fd + 0.005),
                                  sp_xform_rotate(1, SP_GEN_PI)),
                     q, 4, sec, 3);
        sp_gen_use(g, NECK);
        double zc = -0.45 * depth;
        /* The swivel reaches up into the housing, whose underside rises towards the back. */
        sp_prim_cylinder(&g->prim, sp_xform_translate(0, bt - 0.002, zc), 0.09, 0.08,
                         hn + 0.2 * H, SEG_ROUND);
        base_plate(g, CRT, W * sp_gen_uni(g, 0.55, 0.8), depth * sp_gen_uni(g, 0.5, 0.7), bt, zc);
        return;
    }
    static const double aspect_w[3] = {0.6, 0.25, 0.15};
    static const double aspects[3] = {16.0 / 9, 16.0 / 10, 21.0 / 9};
    int ai = style == CURVED ? 2 : sp_gen_pick(g, aspect_w, 3);
    double W =
        style == CURVED ? sp_gen_mid(g, 0.7, 1.0) : sp_gen_mid(g, 0.42, ai == 2 ? 0.9 : 0.72);
    double H = W / aspects[ai], t = sp_gen_uni(g, 0.012, 0.03);
    double bt = sp_gen_uni(g, 0.01, 0.025), lift = sp_gen_uni(g, 0.05, 0.16);
    double y0 = bt + lift; /* the panel's bottom edge */
    double hd = sp_gen_uni(g, 0.015, 0.05); /* the back housing's depth */

    sp_gen_use(g, SCREEN);
    if (style == CURVED) {
        double R = sp_gen_uni(g, 1.0, 1.8), span = W / R;
        double xz[2 * 34];
        int m = 16;
        for (int i = 0; i <= m; i++) { /* the front arc, then the back arc */
            double a = -span / 2 + span * i / m;
            xz[2 * i] = R * sin(a);
            xz[2 * i + 1] = R - R * cos(a);
        }
        for (int i = 0; i <= m; i++) {
            double a = span / 2 - span * i / m;
            xz[2 * (m + 1 + i)] = (R + t) * sin(a);
            xz[2 * (m + 1 + i) + 1] = R - (R + t) * cos(a);
        }
        sp_gen_slab(g, sp_xform_identity(), xz, 2 * (m + 1), y0, y0 + H);
    } else {
        sp_gen_block(g, -W / 2, y0, -t, W / 2, y0 + H, 0, sp_gen_uni(g, 0.002, 0.4 * t));
    }
    double hw = W * sp_gen_uni(g, 0.4, 0.8), hh = H * sp_gen_uni(g, 0.5, 0.8);
    double zb = -t - hd; /* the housing's back */
    sp_gen_block(g, -hw / 2, y0 + 0.5 * (H - hh), zb, hw / 2, y0 + 0.5 * (H + hh), -t + 0.002,
                 fmin(0.4 * hd, 0.02));

    /* The neck from the base to the housing's back, maybe leaning back at its foot. */
    sp_gen_use(g, NECK);
    double nw = sp_gen_uni(g, 0.04, 0.09), nd = sp_gen_uni(g, 0.015, 0.035);
    double lean = sp_gen_chance(g, 0.4) ? sp_gen_uni(g, 0.05, 0.15) : 0;
    double top_y = y0 + 0.5 * H, zn = zb - nd / 2 + 0.004;
    double foot_z = zn - lean * (top_y - bt);
    int round_neck = style == FLAT_ROUND && sp_gen_chance(g, 0.5);
    double a[3] = {0, bt - 0.003, foot_z}, b[3] = {0, top_y, zn};
    if (round_neck) {
        sp_prim_rod(&g->prim, sp_xform_identity(), a, b, 0.018, 0.016, SEG_MID);
    } else {
        double d[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, fwd[3] = {0, 0, 1};
        double len = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        static const double q[8] = {-1, -1, 1, -1, 1, 1, -1, 1};
        sp_section sec[2] = {{0, nw / 2, nd / 2, 0, 0}, {len, nw / 2 * 0.85, nd / 2, 0, 0}};
        /* local z up the neck, local y towards the front */
        sp_prim_loft(&g->prim, sp_xform_frame(a, d, fwd), q, 4, sec, 2);
    }

    /* The base at the neck's foot, reaching forwards under the screen. */
    double bd = sp_gen_uni(g, 0.15, 0.26), bw = fmin(W * sp_gen_uni(g, 0.3, 0.55), 0.4);
    double zc = foot_z + 0.5 * bd - 0.04;
    int kind = style == FLAT_V ? FLAT_V : style == FLAT_ROUND ? FLAT_ROUND : FLAT_RECT;
    if (style == CURVED)
        kind = sp_gen_chance(g, 0.5) ? FLAT_V : FLAT_RECT;
    base_plate(g, kind, bw, bd, bt, zc);
}

const sp_gen_family sp_gen_monitor = {
    .name = "monitor",
    .labels = labels,
    .n_labels = 3,
    .styles = styles,
    .n_styles = (int)(sizeof styles / sizeof styles[0]),
    .build = build,
};
