/* sofa.c - sofas: standing on their seat block, or on short legs; cushions with rounded
 * edges, straight, rolled or sloped arms; and three styles no template captures exactly:
 * armless sofas, sectionals with a chaise, sofas on a recessed plinth. */
#include <math.h>

#include "family.h"

enum { BACK, SEAT, ARM, LEG, BASE };
static const char *const labels[] = {"back", "seat", "arm", "leg", "base"};

enum { ON_BLOCK, ON_LEGS, ARMLESS, CHAISE, PLINTH };
static const sp_gen_style styles[] = {
    {"block", "sofa_arms", 1, 0.36, "seat block to the floor, seat and back cushions, two arms"},
    {"legs", "sofa_legs", 1, 0.36, "raised on four short round, square or block legs"},
    {"armless_legs", "sofa_legs", 0, 0.08,
     "no arms, on legs (nearest: sofa on legs, arms at their minimum)"},
    {"sectional_chaise", "sofa_arms", 0, 0.10,
     "L-shaped: one side's seat runs forward into a chaise (nearest: sofa on its block)"},
    {"plinth", "sofa_arms", 0, 0.10,
     "body on a recessed plinth labelled base (nearest: sofa on its block)"},
};

static void arm(sp_gen_ctx *g, int kind, double x0, double x1, double y0, double y1, double z0,
                double z1)
{
    double w = x1 - x0, r = fmin(0.04, 0.3 * w);
    switch (kind) {
    case 1: { /* rolled: a lower block and a bolster along the top, bulging outwards */
        double rr = 0.5 * w * 1.15, side = x0 < 0 ? -1 : 1;
        double xc = 0.5 * (x0 + x1) + side * 0.1 * w;
        sp_gen_block(g, x0, y0, z0, x1, y1 - rr, z1, r);
        double a[3] = {xc, y1 - rr, z0 + 0.01}, b[3] = {xc, y1 - rr, z1};
        sp_prim_rod(&g->prim, sp_xform_identity(), a, b, rr, rr, SEG_MID);
        break;
    }
    case 2: { /* sloped: lower at the front */
        static const double quad[8] = {0, 0, 1, 0, 1, 0.8, 0, 1};
        double prof[8];
        for (int i = 0; i < 4; i++) { /* (z, y) in the arm's side plane */
            prof[2 * i] = z0 + quad[2 * i] * (z1 - z0);
            prof[2 * i + 1] = y0 + quad[2 * i + 1] * (y1 - y0);
        }
        /* The loft runs along local z: a quarter turn about y takes it to +x. Local x is
         * then world -z, so the profile's first coordinate is negated. */
        for (int i = 0; i < 4; i++)
            prof[2 * i] = -prof[2 * i];
        sp_section sec[2] = {{x0, 1, 1, 0, 0}, {x1, 1, 1, 0, 0}};
        sp_prim_loft(&g->prim, sp_xform_rotate(1, SP_GEN_PI / 2), prof, 4, sec, 2);
        break;
    }
    default:
        sp_gen_block(g, x0, y0, z0, x1, y1, z1, r);
        break;
    }
}

static void build(sp_gen_ctx *g, int style)
{
    int n = sp_gen_int(g, 2, 3) + (sp_gen_chance(g, 0.15) ? 1 : 0);
    double cw = sp_gen_mid(g, 0.5, 0.66);
    int has_arms = style != ARMLESS;
    double aw = has_arms ? sp_gen_uni(g, 0.1, 0.24) : 0;
    double W = n * cw + 2 * aw, D = sp_gen_mid(g, 0.8, 1.0);
    double hs = sp_gen_mid(g, 0.40, 0.47), ct = sp_gen_uni(g, 0.1, 0.16);
    double Hb = sp_gen_mid(g, 0.74, 0.95), ha = sp_gen_uni(g, 0.54, 0.68);
    double bt = sp_gen_uni(g, 0.14, 0.24);
    int legs = style == ON_LEGS || style == ARMLESS;
    double y0 = legs ? sp_gen_uni(g, 0.06, 0.18) : style == PLINTH ? sp_gen_uni(g, 0.03, 0.08) : 0;
    if (hs - ct - y0 < 0.12)
        y0 = hs - ct - 0.12;
    double x_in = W / 2 - aw; /* the seat block's half width, between the arms */
    int chaise_side = sp_gen_chance(g, 0.5) ? 1 : -1;
    double chaise = style == CHAISE ? sp_gen_uni(g, 0.55, 0.9) : 0;
    double chaise_w = cw + sp_gen_uni(g, 0.0, 0.15);

    /* The seat block, its cushions and (sectional) the chaise in front of one end. */
    sp_gen_use(g, SEAT);
    double rb = sp_gen_uni(g, 0.01, 0.04);
    sp_gen_block(g, -x_in, y0, -D / 2, x_in, hs - ct + 0.01, D / 2, rb);
    double cr = sp_gen_uni(g, 0.025, 0.06), gap = 0.008;
    double cz0 = -D / 2 + bt, cz1 = D / 2 + sp_gen_uni(g, 0.0, 0.03);
    int one_cushion = sp_gen_chance(g, 0.2);
    int nc = one_cushion ? 1 : n;
    for (int i = 0; i < nc; i++) {
        double xa = -x_in + 2 * x_in * i / nc + gap, xb = -x_in + 2 * x_in * (i + 1) / nc - gap;
        sp_gen_block(g, xa, hs - ct, cz0, xb, hs, cz1, cr);
    }
    if (chaise > 0) {
        double xa = chaise_side > 0 ? x_in - chaise_w : -x_in,
               xb = chaise_side > 0 ? x_in : -x_in + chaise_w;
        sp_gen_block(g, xa, y0, D / 2 - 0.02, xb, hs - ct + 0.01, D / 2 + chaise, rb);
        sp_gen_block(g, xa + gap, hs - ct, D / 2 + gap, xb - gap, hs, D / 2 + chaise, cr);
    }

    /* The back: a frame on the block's top at its back edge, cushions leaning on it. */
    sp_gen_use(g, BACK);
    double bx = sp_gen_chance(g, 0.5) ? x_in : W / 2;
    sp_gen_block(g, -bx, hs - ct, -D / 2, bx, Hb, -D / 2 + bt * 0.6, sp_gen_uni(g, 0.02, 0.05));
    if (sp_gen_chance(g, 0.8)) {
        double lean = sp_gen_uni(g, 0.12, 0.3), bh = (Hb - hs) * sp_gen_uni(g, 0.8, 0.98);
        double bct = bt * 0.5;
        int nb = sp_gen_chance(g, 0.25) ? n + 1 : n;
        for (int i = 0; i < nb; i++) {
            double xa = -x_in + 2 * x_in * i / nb + gap, xb = -x_in + 2 * x_in * (i + 1) / nb - gap;
            sp_xform at =
                sp_xform_mul(sp_xform_translate(0.5 * (xa + xb), hs, -D / 2 + bt * 0.6 + bct / 2),
                             sp_xform_rotate(0, -lean));
            sp_prim_box(&g->prim, sp_xform_mul(at, sp_xform_translate(0, bh / 2, 0)), xb - xa, bh,
                        bct, 0.4 * bct, SEG_EDGE);
        }
    }

    /* Arms on the block's left and right faces, from its bottom to above the seat. */
    if (has_arms) {
        sp_gen_use(g, ARM);
        int kind = sp_gen_int(g, 0, 2);
        for (int side = -1; side <= 1; side += 2) {
            double z1 = D / 2 + (side == chaise_side ? chaise : 0);
            double xa = side < 0 ? -W / 2 : x_in, xb = side < 0 ? -x_in : W / 2;
            arm(g, kind, xa, xb, y0, ha, -D / 2, z1);
        }
    }

    if (legs) {
        sp_gen_use(g, LEG);
        double hl = y0 + 0.005;
        int kind = sp_gen_int(g, 0, 2);
        double r = sp_gen_uni(g, 0.018, 0.03), in = sp_gen_uni(g, 0.03, 0.08);
        for (int i = 0; i < 4; i++) {
            double x = (i & 1 ? 1 : -1) * (W / 2 - in), z = (i & 2 ? 1 : -1) * (D / 2 - in);
            if (kind == 2) {
                sp_gen_block(g, x - r * 1.5, 0, z - r * 1.5, x + r * 1.5, hl, z + r * 1.5, 0.004);
            } else {
                sp_gen_leg_look look = {kind == 0 ? LEG_ROUND : LEG_SQUARE, r,
                                        sp_gen_uni(g, 0.55, 0.9)};
                double top[3] = {x, hl, z},
                       bot[3] = {x + (x > 0 ? 1 : -1) * 0.01, 0, z + (z > 0 ? 1 : -1) * 0.01};
                sp_gen_leg(g, &look, top, bot);
            }
        }
    }
    if (style == PLINTH) {
        sp_gen_use(g, BASE);
        double in = sp_gen_uni(g, 0.03, 0.1);
        sp_gen_block(g, -W / 2 + in, 0, -D / 2 + in, W / 2 - in, y0 + 0.005, D / 2 - in, 0.003);
    }
}

const sp_gen_family sp_gen_sofa = {
    .name = "sofa",
    .labels = labels,
    .n_labels = 5,
    .styles = styles,
    .n_styles = (int)(sizeof styles / sizeof styles[0]),
    .build = build,
};
