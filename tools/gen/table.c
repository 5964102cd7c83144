/* table.c - tables: four-legged (rectangular, round; dining, coffee and side tables),
 * pedestal tables on a disc or on feet, trestle tables on panels or A-frames, and round
 * three-legged tables, which no template captures exactly. */
#include <math.h>

#include "family.h"

enum { TOP, LEG, BASE };
static const char *const labels[] = {"top", "leg", "base"};

enum { RECT_LEGS, ROUND_LEGS, PED_DISC, PED_FEET, TRESTLE_PANELS, TRESTLE_FRAMES, ROUND3 };
static const sp_gen_style styles[] = {
    {"rect_four_legs", "table_four_legs", 1, 0.38,
     "rectangular top (dining, coffee or side table), four legs, often an apron"},
    {"round_four_legs", "table_four_legs", 1, 0.08, "round or oval top on four legs"},
    {"pedestal_disc", "table_pedestal", 1, 0.12, "round or square top, turned column, disc base"},
    {"pedestal_feet", "table_pedestal", 1, 0.10,
     "column on three to five spreading feet (the base)"},
    {"trestle_panels", "table_trestle", 1, 0.12, "top on two solid end panels, maybe a stretcher"},
    {"trestle_frames", "table_trestle", 1, 0.10, "top on two A-frame or rectangular leg frames"},
    {"round_three_legs", "table_four_legs", 0, 0.10,
     "round top on three splayed legs (nearest: four legs)"},
};

/* A top of thickness t with its upper face at height h: rectangular (rounded corners) or
 * round/oval (the caller's choice). */
static void top(sp_gen_ctx *g, double w, double d, double h, double t, int round)
{
    sp_gen_use(g, TOP);
    if (round) {
        double e = fmin(0.4 * t, sp_gen_uni(g, 0.003, 0.012));
        /* A unit-radius profile; the scale gives width and depth (an oval when unequal). */
        double ry[12] = {0, h - t, 1 - e / (0.5 * w), h - t, 1, h - t + e,
                         1, h - e, 1 - e / (0.5 * w), h,     0, h};
        sp_prim_lathe(&g->prim, sp_xform_scale(0.5 * w, 1, 0.5 * d), ry, 6, SEG_ROUND + 16);
        return;
    }
    if (sp_gen_chance(g, 0.5)) {
        sp_gen_block(g, -w / 2, h - t, -d / 2, w / 2, h, d / 2, sp_gen_uni(g, 0.002, 0.4 * t));
    } else {
        double xz[2 * 16];
        int n = sp_gen_rounded_rect(w, w, d, sp_gen_uni(g, 0.02, 0.2 * fmin(w, d)), 3, xz);
        sp_gen_slab(g, sp_xform_identity(), xz, n, h - t, h);
    }
}

/* An apron: four boards under a rectangular top's edges, inset (labelled top, as it
 * hangs from the top inside its outline). */
static void apron(sp_gen_ctx *g, double w, double d, double y, double inset)
{
    sp_gen_use(g, TOP);
    double ah = sp_gen_uni(g, 0.05, 0.1), at = 0.02;
    double x = w / 2 - inset, z = d / 2 - inset;
    sp_gen_block(g, -x, y - ah, z - at, x, y + 0.002, z, 0.003);
    sp_gen_block(g, -x, y - ah, -z, x, y + 0.002, -z + at, 0.003);
    sp_gen_block(g, -x, y - ah, -z, -x + at, y + 0.002, z, 0.003);
    sp_gen_block(g, x - at, y - ah, -z, x, y + 0.002, z, 0.003);
}

static void legs_at(sp_gen_ctx *g, const sp_gen_leg_look *look, int n, const double (*xz)[2],
                    double y, double splay)
{
    sp_gen_use(g, LEG);
    for (int i = 0; i < n; i++) {
        double r = hypot(xz[i][0], xz[i][1]);
        double ux = r > 0 ? xz[i][0] / r : 0, uz = r > 0 ? xz[i][1] / r : 0;
        double a[3] = {xz[i][0], y + 0.004, xz[i][1]},
               b[3] = {xz[i][0] + splay * ux, 0, xz[i][1] + splay * uz};
        sp_gen_leg(g, look, a, b);
    }
}

static void build(sp_gen_ctx *g, int style)
{
    /* Dining, coffee or side table: the height and the top's size go together. */
    static const double kind_w[3] = {0.6, 0.25, 0.15};
    int kind = sp_gen_pick(g, kind_w, 3);
    double h, w, d;
    if (kind == 0) {
        h = sp_gen_mid(g, 0.70, 0.78);
        w = sp_gen_mid(g, 0.8, 2.0);
        d = sp_gen_mid(g, 0.7, 1.0);
    } else if (kind == 1) {
        h = sp_gen_mid(g, 0.36, 0.48);
        w = sp_gen_mid(g, 0.8, 1.3);
        d = sp_gen_mid(g, 0.5, 0.75);
    } else {
        h = sp_gen_mid(g, 0.48, 0.66);
        w = sp_gen_mid(g, 0.4, 0.65);
        d = w * sp_gen_uni(g, 0.8, 1.0);
    }
    double t = sp_gen_uni(g, 0.02, 0.05);
    int round = style == ROUND_LEGS || style == ROUND3 ||
                ((style == PED_DISC || style == PED_FEET) && sp_gen_chance(g, 0.75));
    if (round) {
        w = fmin(w, 1.4);
        d = style == ROUND_LEGS && sp_gen_chance(g, 0.4) ? w * sp_gen_uni(g, 0.6, 0.85) : w;
    }
    if (style == PED_DISC || style == PED_FEET) {
        w = fmin(w, 1.2);
        d = fmin(d, 1.2);
    }
    top(g, w, d, h, t, round);
    double y = h - t;
    static const double lw[LEG_KINDS] = {3, 3, 2};

    switch (style) {
    case RECT_LEGS:
    case ROUND_LEGS: {
        sp_gen_leg_look look = sp_gen_leg_draw(g, lw, 0.016, kind == 0 ? 0.035 : 0.026);
        double in = look.r_top + sp_gen_uni(g, 0.01, 0.08);
        double xz[4][2];
        for (int i = 0; i < 4; i++) {
            double sx = i & 1 ? 1 : -1, sz = i & 2 ? 1 : -1;
            if (round) { /* on the diagonals, inside the ellipse */
                xz[i][0] = sx * (w / 2 - in) * 0.7071;
                xz[i][1] = sz * (d / 2 - in) * 0.7071;
            } else {
                xz[i][0] = sx * (w / 2 - in);
                xz[i][1] = sz * (d / 2 - in);
            }
        }
        if (sp_gen_chance(g, 0.6)) {
            double ax = fabs(xz[0][0]) + look.r_top * 0.6, az = fabs(xz[0][1]) + look.r_top * 0.6;
            apron(g, 2 * ax, 2 * az, y, 0);
        }
        legs_at(g, &look, 4, (const double(*)[2])xz, y,
                sp_gen_chance(g, 0.3) ? sp_gen_uni(g, 0.02, 0.07) : 0);
        if (kind == 1 && sp_gen_chance(g, 0.4)) { /* a coffee table's lower shelf */
            sp_gen_use(g, LEG);
            double sy = sp_gen_uni(g, 0.08, 0.15);
            sp_gen_block(g, xz[0][0], sy, xz[0][1], xz[3][0], sy + 0.018, xz[3][1], 0.003);
        }
        break;
    }
    case ROUND3: {
        sp_gen_leg_look look = sp_gen_leg_draw(g, lw, 0.016, 0.03);
        double xz[3][2], ph = sp_gen_uni(g, 0, 2 * SP_GEN_PI),
                         rr = 0.5 * w * sp_gen_uni(g, 0.45, 0.7);
        for (int i = 0; i < 3; i++) {
            xz[i][0] = rr * cos(ph + 2 * SP_GEN_PI * i / 3);
            xz[i][1] = rr * sin(ph + 2 * SP_GEN_PI * i / 3);
        }
        legs_at(g, &look, 3, (const double(*)[2])xz, y, sp_gen_uni(g, 0.03, 0.1));
        break;
    }
    case PED_DISC:
    case PED_FEET: {
        /* The column (a leg, as the template labels it) and its base. */
        sp_gen_use(g, LEG);
        double rc = sp_gen_uni(g, 0.035, 0.08),
               hb = style == PED_DISC ? sp_gen_uni(g, 0.02, 0.05) : 0.04;
        double ry[2 * 10];
        int n = 0;
        double prof[][2] = {{0, 0},      {1.0, 0},    {1.0, 0.06}, {0.8, 0.12}, {0.75, 0.8},
                            {1.0, 0.88}, {1.1, 0.94}, {1.0, 1.0},  {0, 1.0}};
        int turned = sp_gen_chance(g, 0.5);
        for (int i = 0; i < 9; i++) {
            if (!turned && i > 0 && i < 8 && i != 1 && i != 7)
                continue;
            ry[2 * n] = prof[i][0] * rc;
            ry[2 * n + 1] = hb - 0.005 + prof[i][1] * (y - hb + 0.01);
            n++;
        }
        sp_prim_lathe(&g->prim, sp_xform_identity(), ry, n, SEG_MID + 4);
        sp_gen_use(g, BASE);
        if (style == PED_DISC) {
            double rb = fmin(0.5 * fmin(w, d) * sp_gen_uni(g, 0.55, 0.85), 0.4);
            double e = fmin(0.3 * hb, 0.01);
            double b[12] = {0, 0, rb, 0, rb, hb - e, rb - e, hb, 0.6 * rb, hb + 0.01, 0, hb + 0.01};
            sp_prim_lathe(&g->prim, sp_xform_identity(), b, 6, SEG_ROUND + 8);
        } else {
            int feet = sp_gen_int(g, 3, 5);
            double reach = fmin(0.5 * fmin(w, d) * sp_gen_uni(g, 0.6, 0.9), 0.45);
            double ph = sp_gen_uni(g, 0, SP_GEN_PI);
            for (int k = 0; k < feet; k++) {
                double a = ph + 2 * SP_GEN_PI * k / feet, ca = cos(a), sa = sin(a);
                double o[3] = {0, 0, 0}, dir[3] = {ca, 0, sa}, up[3] = {0, 1, 0};
                /* A foot: thick at the column, thinning and dropping to the floor. */
                static const double q[8] = {-1, 0, 1, 0, 1, 1, -1, 1};
                double fh = sp_gen_uni(g, 0.05, 0.12), fw = sp_gen_uni(g, 0.03, 0.05);
                sp_section sec[3] = {{0, fw / 2, fh, 0, 0},
                                     {reach * 0.6, fw * 0.4, fh * 0.55, 0, 0},
                                     {reach, fw * 0.3, 0.025, 0, 0}};
                sp_prim_loft(&g->prim, sp_xform_frame(o, dir, up), q, 4, sec, 3);
            }
        }
        break;
    }
    case TRESTLE_PANELS:
    case TRESTLE_FRAMES: {
        sp_gen_use(g, LEG);
        double in = sp_gen_uni(g, 0.05, 0.2) * (w > 1.2 ? 1 : 0.5);
        double pt = sp_gen_uni(g, 0.03, 0.07), pd = d * sp_gen_uni(g, 0.7, 0.95);
        for (int s = -1; s <= 1; s += 2) {
            double x = s * (w / 2 - in - pt / 2);
            if (style == TRESTLE_PANELS) {
                sp_gen_block(g, x - pt / 2, 0, -pd / 2, x + pt / 2, y + 0.003, pd / 2, 0.004);
            } else if (sp_gen_chance(g, 0.5)) { /* an A-frame: two legs, foot and top bars */
                double spread = pd / 2, top_half = 0.15 * pd;
                for (int k = -1; k <= 1; k += 2) {
                    double a[3] = {x, y - 0.04, k * top_half}, b[3] = {x, 0.04, k * spread};
                    sp_prim_rod(&g->prim, sp_xform_identity(), a, b, pt / 2, pt / 2, SEG_THIN);
                }
                sp_gen_block(g, x - pt / 2, 0, -spread - 0.04, x + pt / 2, 0.05, spread + 0.04,
                             0.006);
                sp_gen_block(g, x - pt / 2, y - 0.05, -pd / 2, x + pt / 2, y + 0.003, pd / 2,
                             0.006);
            } else { /* a rectangular frame of square tube */
                double tube = pt * 0.7;
                sp_gen_block(g, x - tube / 2, 0, -pd / 2, x + tube / 2, tube, pd / 2, 0.003);
                sp_gen_block(g, x - tube / 2, y - tube, -pd / 2, x + tube / 2, y + 0.003, pd / 2,
                             0.003);
                for (int k = -1; k <= 1; k += 2)
                    sp_gen_block(g, x - tube / 2, 0, k * pd / 2 - (k > 0 ? tube : 0), x + tube / 2,
                                 y, k * pd / 2 + (k < 0 ? tube : 0), 0.003);
            }
        }
        if (sp_gen_chance(g, 0.6)) { /* a stretcher between the two ends */
            /* Frames are open in the middle: their stretcher joins the foot bars. */
            double sy = style == TRESTLE_FRAMES ? 0.035 : sp_gen_uni(g, 0.15, 0.5) * y;
            double xs = w / 2 - in - pt / 2; /* from one end's middle plane to the other's */
            sp_gen_block(g, -xs, sy - 0.03, -0.02, xs, sy + 0.03, 0.02, 0.005);
        }
        break;
    }
    default:
        break;
    }
}

const sp_gen_family sp_gen_table = {
    .name = "table",
    .labels = labels,
    .n_labels = 3,
    .styles = styles,
    .n_styles = (int)(sizeof styles / sizeof styles[0]),
    .build = build,
};
