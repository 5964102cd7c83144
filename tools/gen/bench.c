/* bench.c - benches: backless on four legs, with a back (park benches with slats), with a
 * back and armrests, and styles no template captures exactly: solid end panels, six legs. */
#include <math.h>

#include "family.h"

enum { SEAT, LEG, BACK, ARM };
static const char *const labels[] = {"seat", "leg", "back", "arm"};

enum { PLAIN, PANEL_ENDS, SIX_LEGS, WITH_BACK, PARK_ARMS };
static const sp_gen_style styles[] = {
    {"plain", "bench_plain", 1, 0.35, "board or slatted seat on four round, square or turned legs"},
    {"panel_ends", "bench_plain", 0, 0.12, "seat on two solid end panels (nearest: four legs)"},
    {"six_legs", "bench_plain", 0, 0.08,
     "long bench with a middle pair of legs (nearest: four legs)"},
    {"back", "bench_back", 1, 0.30, "slatted seat and a tilted slatted or solid back on four legs"},
    {"park_arms", "bench_back_arms", 1, 0.15, "park bench with armrests on its side frames"},
};

/* A seat from x = -L/2 to L/2, z from -D/2 to D/2, top at hs: one board or slats. */
static void seat(sp_gen_ctx *g, double L, double D, double hs, double t, int slats)
{
    sp_gen_use(g, SEAT);
    if (slats <= 1) {
        sp_gen_block(g, -L / 2, hs - t, -D / 2, L / 2, hs, D / 2, sp_gen_uni(g, 0.003, 0.4 * t));
        return;
    }
    double gap = sp_gen_uni(g, 0.008, 0.02), w = (D - (slats - 1) * gap) / slats;
    for (int i = 0; i < slats; i++) {
        double z0 = -D / 2 + i * (w + gap);
        sp_gen_block(g, -L / 2, hs - t, z0, L / 2, hs, z0 + w, 0.3 * fmin(t, w));
    }
    /* Battens under the slats hold them together. */
    for (int s = -1; s <= 1; s += 2)
        sp_gen_block(g, s * (L / 2 - 0.12) - 0.025, hs - t - 0.04, -D / 2 + 0.01,
                     s * (L / 2 - 0.12) + 0.025, hs - t + 0.002, D / 2 - 0.01, 0.004);
}

static void build(sp_gen_ctx *g, int style)
{
    double L = sp_gen_mid(g, style == SIX_LEGS ? 1.7 : 0.9, style == SIX_LEGS ? 2.4 : 1.9);
    double D = sp_gen_mid(g, 0.3, 0.48), hs = sp_gen_mid(g, 0.40, 0.48);
    double t = sp_gen_uni(g, 0.025, 0.06);
    int backed = style == WITH_BACK || style == PARK_ARMS;
    int slats = backed ? (sp_gen_chance(g, 0.8) ? sp_gen_int(g, 3, 6) : 1)
                       : (sp_gen_chance(g, 0.35) ? sp_gen_int(g, 3, 5) : 1);
    seat(g, L, D, hs, t, slats);
    double y_under = hs - t + 0.002; /* supports reach the seat's (or the slats') underside */

    sp_gen_use(g, LEG);
    if (style == PANEL_ENDS) {
        double pt = sp_gen_uni(g, 0.03, 0.06), in = sp_gen_uni(g, 0.0, 0.12);
        int arch = sp_gen_chance(g, 0.5);
        for (int s = -1; s <= 1; s += 2) {
            double x = s * (L / 2 - in - pt / 2);
            if (!arch) {
                sp_gen_block(g, x - pt / 2, 0, -D / 2 + 0.01, x + pt / 2, y_under, D / 2 - 0.01,
                             0.004);
                continue;
            }
            /* A panel with a notch cut from its foot: the profile in (z, y). */
            double d = D / 2 - 0.01, hn = 0.5 * y_under, dn = 0.6 * d;
            double zy[16] = {-d,  0,
                             -dn, 0,
                             -dn, hn,
                             dn,  hn,
                             dn,  0,
                             d,   0,
                             d,   y_under,
                             -d,  y_under};
            double prof[16];
            for (int i = 0; i < 8; i++) { /* loft along x: local x is world -z */
                prof[2 * i] = -zy[2 * i];
                prof[2 * i + 1] = zy[2 * i + 1];
            }
            sp_section sec[2] = {{x - pt / 2, 1, 1, 0, 0}, {x + pt / 2, 1, 1, 0, 0}};
            sp_prim_loft(&g->prim, sp_xform_rotate(1, SP_GEN_PI / 2), prof, 8, sec, 2);
        }
    } else {
        static const double w[LEG_KINDS] = {3, 3, 1};
        sp_gen_leg_look look = sp_gen_leg_draw(g, w, 0.016, 0.03);
        double in_x = sp_gen_uni(g, 0.04, 0.15), in_z = look.r_top + sp_gen_uni(g, 0.0, 0.04);
        double splay = sp_gen_chance(g, 0.4) ? sp_gen_uni(g, 0.01, 0.05) : 0;
        int cols = style == SIX_LEGS ? 3 : 2;
        for (int c = 0; c < cols; c++) {
            double x = -L / 2 + in_x + (L - 2 * in_x) * c / (cols - 1);
            double sx = cols == 3 && c == 1 ? 0 : (x < 0 ? -1 : 1);
            for (int s = -1; s <= 1; s += 2) {
                double z = s * (D / 2 - in_z);
                double top[3] = {x, y_under, z},
                       bot[3] = {x + sx * splay * 0.5, 0, z + s * splay};
                sp_gen_leg(g, &look, top, bot);
            }
            if (sp_gen_chance(g, 0.5)) { /* a rail between each front and back leg */
                double y = 0.3 * y_under, r = 0.01;
                double a[3] = {x, y, -(D / 2 - in_z)}, b[3] = {x, y, D / 2 - in_z};
                sp_prim_rod(&g->prim, sp_xform_identity(), a, b, r, r, 8);
            }
        }
    }

    if (backed) {
        /* A back on the seat's top at its back edge, as long as the seat, leaning back. */
        sp_gen_use(g, BACK);
        double bh = sp_gen_uni(g, 0.3, 0.5), lean = sp_gen_uni(g, 0.1, 0.3);
        double bt = sp_gen_uni(g, 0.02, 0.04);
        sp_xform at =
            sp_xform_mul(sp_xform_translate(0, hs, -D / 2 + bt / 2), sp_xform_rotate(0, -lean));
        int back_slats = sp_gen_chance(g, 0.7) ? sp_gen_int(g, 2, 4) : 1;
        double gap = 0.03, sh = (bh - 0.04 - (back_slats - 1) * gap) / back_slats;
        for (int i = 0; i < back_slats; i++) {
            double y = 0.04 + i * (sh + gap) + sh / 2;
            sp_prim_box(&g->prim, sp_xform_mul(at, sp_xform_translate(0, y, 0)), L, sh, bt,
                        0.4 * bt, SEG_EDGE);
        }
        for (int s = -1; s <= 1; s += 2) { /* uprights carrying the slats */
            double x = s * (L / 2 - 0.12);
            double y0 = -t - 0.03; /* down past the seat's edge, where it is fixed */
            sp_prim_box(&g->prim, sp_xform_mul(at, sp_xform_translate(x, 0.5 * (y0 + bh), -0.8 * bt)),
                        0.04, bh - y0, bt, 0.005, SEG_EDGE);
        }
        if (style == PARK_ARMS) {
            sp_gen_use(g, ARM);
            double ha = sp_gen_uni(g, 0.18, 0.26);
            for (int s = -1; s <= 1; s += 2) {
                double x = s * (L / 2 + 0.015);
                double pts[4 * 3] = {x, hs - t,  -D / 2 + 0.05, x, hs + ha, -D / 2 + 0.05,
                                     x, hs + ha, D / 2,         x, hs - t,  D / 2 - 0.02};
                double path[3 * 48];
                int n = sp_gen_round_path(pts, 4, 0.06, 5, path, 48);
                if (n > 0)
                    sp_prim_tube(&g->prim, sp_xform_identity(), path, n, 0.014, SEG_THIN);
                sp_gen_block(g, x - 0.025, hs + ha, -D / 2 + 0.03, x + 0.025, hs + ha + 0.025,
                             D / 2 + 0.02, 0.008);
            }
        }
    }
}

const sp_gen_family sp_gen_bench = {
    .name = "bench",
    .labels = labels,
    .n_labels = 4,
    .styles = styles,
    .n_styles = (int)(sizeof styles / sizeof styles[0]),
    .build = build,
};
