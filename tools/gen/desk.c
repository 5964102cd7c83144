/* desk.c - desks: one drawer pedestal and a leg panel, two pedestals, writing desks on four
 * legs, and styles no template captures exactly: L-shaped corner desks, a pedestal with a
 * pair of legs at the other end. */
#include <math.h>

#include "family.h"

enum { TOP, LEG, BASE, CABINET };
static const char *const labels[] = {"top", "leg", "base", "cabinet"};

enum { SIDE_CABINET, TWO_PEDESTALS, WRITING, L_SHAPED, CABINET_LEGS };
static const sp_gen_style styles[] = {
    {"side_cabinet", "desk_side_cabinet", 1, 0.35,
     "top, a drawer pedestal (full height or hanging) under one end, a leg panel under the "
     "other (on the left 30% of the time)"},
    {"two_pedestals", "desk_two_pedestals", 1, 0.25,
     "top on two drawer pedestals, knee space between"},
    {"writing_desk", "table_four_legs", 1, 0.22, "top on four legs, maybe a thin drawer apron"},
    {"l_shaped", "desk_side_cabinet", 0, 0.10,
     "corner desk: a return top forward on one side, a pedestal under it (nearest: side cabinet)"},
    {"cabinet_two_legs", "desk_side_cabinet", 0, 0.08,
     "a pedestal under one end, two legs under the other (nearest: side cabinet)"},
};

/* The styles with a single pedestal have the mirror image's structure when it comes out
 * on the left (sp_gen_family.mirror_structures). */
static const char *const mirrors[] = {"desk_side_cabinet_left", NULL, NULL,
                                      "desk_side_cabinet_left", "desk_side_cabinet_left"};
_Static_assert(sizeof mirrors / sizeof mirrors[0] == sizeof styles / sizeof styles[0],
               "one mirror entry per desk style");

/* A plinth under a standing pedestal, recessed at the front (labelled base). */
static void plinth(sp_gen_ctx *g, double x0, double x1, double y0, double z0, double z1)
{
    if (y0 < 0.005)
        return;
    sp_gen_use(g, BASE);
    sp_gen_block(g, x0 + 0.01, 0, z0 + 0.01, x1 - 0.01, y0 + 0.002, z1 - 0.04, 0.002);
}

/* A drawer pedestal between x0 and x1, from y0 up to y1, z from -d/2 to d/2: a carcass,
 * drawer fronts standing proud of it, a handle on each; on a plinth unless hanging. */
static void pedestal(sp_gen_ctx *g, double x0, double x1, double y0, double y1, double d,
                     int drawers, int handle_kind, int hanging)
{
    if (!hanging)
        plinth(g, x0, x1, y0, -d / 2, d / 2);
    sp_gen_use(g, CABINET);
    sp_gen_block(g, x0, y0, -d / 2, x1, y1, d / 2 - 0.012, 0.003);
    double gap = 0.004, fh = (y1 - y0 - 0.02 - gap * (drawers + 1)) / drawers;
    for (int i = 0; i < drawers; i++) {
        double ya = y0 + 0.02 + gap + i * (fh + gap), yb = ya + fh;
        sp_gen_block(g, x0 + gap, ya, d / 2 - 0.014, x1 - gap, yb, d / 2, 0.002);
        double xm = 0.5 * (x0 + x1), ym = yb - fmin(0.05, 0.35 * fh);
        if (handle_kind == 0) { /* a bar handle */
            double a[3] = {xm - 0.05, ym, d / 2 + 0.012}, b[3] = {xm + 0.05, ym, d / 2 + 0.012};
            sp_prim_rod(&g->prim, sp_xform_identity(), a, b, 0.005, 0.005, 8);
            for (int s = -1; s <= 1; s += 2) {
                double p[3] = {xm + s * 0.045, ym, d / 2 - 0.002},
                       q[3] = {xm + s * 0.045, ym, d / 2 + 0.013};
                sp_prim_rod(&g->prim, sp_xform_identity(), p, q, 0.004, 0.004, 6);
            }
        } else if (handle_kind == 1) { /* a knob */
            sp_prim_ellipsoid(&g->prim, sp_xform_translate(xm, ym, d / 2 + 0.01), 0.012, 0.012,
                              0.012, SEG_THIN);
        }
    }
}

static void build(sp_gen_ctx *g, int style)
{
    double h = sp_gen_mid(g, 0.72, 0.77), t = sp_gen_uni(g, 0.022, 0.04);
    double w = sp_gen_mid(g, style == TWO_PEDESTALS ? 1.3 : 1.0, 1.9);
    double d = sp_gen_mid(g, 0.55, 0.82);
    if (style == WRITING)
        w = fmin(w, 1.4), d = fmin(d, 0.7);
    int handle = sp_gen_int(g, 0, 2);
    double cw = sp_gen_uni(g, 0.38, 0.46); /* a pedestal's width */
    int right = sp_gen_chance(g, 0.7); /* which end the single pedestal is under */
    double side = right ? 1 : -1;
    if (!right)
        g->structure = mirrors[style]; /* NULL for the two-sided styles */
    double ret = style == L_SHAPED ? sp_gen_uni(g, 0.7, 1.2) : 0; /* the return's length */
    double ret_w = sp_gen_uni(g, 0.45, 0.6);

    sp_gen_use(g, TOP);
    double r = sp_gen_uni(g, 0.002, 0.4 * t);
    sp_gen_block(g, -w / 2, h - t, -d / 2, w / 2, h, d / 2, r);
    if (ret > 0) { /* the return runs forward from the pedestal's end */
        double xa = side > 0 ? w / 2 - ret_w : -w / 2, xb = side > 0 ? w / 2 : -w / 2 + ret_w;
        sp_gen_block(g, xa, h - t, d / 2 - 0.01, xb, h, d / 2 + ret, r);
    }
    double y = h - t;
    int hanging = style == SIDE_CABINET && sp_gen_chance(g, 0.3);
    double y0 = hanging ? y - sp_gen_uni(g, 0.25, 0.4) : sp_gen_uni(g, 0.0, 0.08);
    double pd = d * sp_gen_uni(g, 0.9, 1.0);
    int drawers = hanging ? sp_gen_int(g, 1, 2) : sp_gen_int(g, 2, 4);

    switch (style) {
    case SIDE_CABINET:
    case L_SHAPED:
    case CABINET_LEGS: {
        double x0 = side > 0 ? w / 2 - cw - 0.01 : -w / 2 + 0.01, x1 = x0 + cw;
        if (ret > 0) {
            /* Under the return's far end, its drawers facing the knee space. */
            double xa = side > 0 ? w / 2 - ret_w + 0.01 : -w / 2 + 0.01, xb = xa + ret_w - 0.02;
            double zb = d / 2 + ret - 0.01, za = zb - cw;
            plinth(g, xa, xb, y0, za, zb);
            sp_gen_use(g, CABINET);
            sp_gen_block(g, xa, y0, za, xb, y, zb, 0.003);
            int n = sp_gen_int(g, 2, 3);
            double fh = (y - y0 - 0.02) / n, xf = side > 0 ? xa - 0.012 : xb;
            for (int i = 0; i < n; i++)
                sp_gen_block(g, xf, y0 + 0.015 + i * fh, za + 0.005, xf + 0.012,
                             y0 + 0.015 + (i + 1) * fh - 0.004, zb - 0.005, 0.002);
        } else {
            pedestal(g, x0, x1, y0, y, pd, drawers, handle, hanging);
        }
        /* The other end: a leg panel (as deep as the top), or two legs. */
        sp_gen_use(g, LEG);
        double pt = sp_gen_uni(g, 0.018, 0.04), xo = -side * (w / 2 - 0.01 - pt / 2);
        if (style == CABINET_LEGS) {
            static const double lw[LEG_KINDS] = {1, 1, 0};
            sp_gen_leg_look look = sp_gen_leg_draw(g, lw, 0.018, 0.03);
            for (int k = -1; k <= 1; k += 2) {
                double a[3] = {xo, y + 0.003, k * (d / 2 - 0.05)},
                       b[3] = {xo, 0, k * (d / 2 - 0.05)};
                sp_gen_leg(g, &look, a, b);
            }
        } else {
            sp_gen_block(g, xo - pt / 2, 0, -pd / 2, xo + pt / 2, y + 0.003, pd / 2, 0.003);
        }
        if (ret > 0) /* a second panel under the corner where the tops meet */
            sp_gen_block(g, side * (w / 2 - 0.01) - pt / 2, 0, -pd / 2,
                         side * (w / 2 - 0.01) + pt / 2, y + 0.003, pd / 2, 0.003);
        if (sp_gen_chance(g, 0.5)) { /* a modesty panel at the back (structure: the top) */
            sp_gen_use(g, TOP);
            double xin = ret > 0 ? side * (w / 2 - 0.01 - pt / 2) : side > 0 ? x0 : x1;
            double xa = side > 0 ? xo + pt / 2 : xin, xb = side > 0 ? xin : xo - pt / 2;
            sp_gen_block(g, xa, y - sp_gen_uni(g, 0.25, 0.4), -pd / 2 + 0.02, xb, y + 0.002,
                         -pd / 2 + 0.038, 0.002);
        }
        break;
    }
    case TWO_PEDESTALS:
        for (int s = -1; s <= 1; s += 2) {
            double x0 = s > 0 ? w / 2 - cw - 0.01 : -w / 2 + 0.01;
            pedestal(g, x0, x0 + cw, y0, y, pd, drawers, handle, 0);
        }
        if (sp_gen_chance(g, 0.6)) {
            sp_gen_use(g, CABINET); /* a centre drawer over the knee space */
            sp_gen_block(g, -w / 2 + cw + 0.02, y - 0.08, -pd / 2 + 0.03, w / 2 - cw - 0.02,
                         y + 0.002, pd / 2, 0.002);
        }
        break;
    case WRITING: {
        static const double lw[LEG_KINDS] = {2, 3, 2};
        sp_gen_leg_look look = sp_gen_leg_draw(g, lw, 0.016, 0.028);
        double in = look.r_top + sp_gen_uni(g, 0.01, 0.05);
        if (sp_gen_chance(g, 0.6)) { /* an apron with a drawer front (part of the top) */
            sp_gen_use(g, TOP);
            sp_gen_block(g, -w / 2 + in, y - 0.09, -d / 2 + in, w / 2 - in, y + 0.002,
                         d / 2 - in + 0.005, 0.003);
        }
        sp_gen_use(g, LEG);
        double splay = sp_gen_chance(g, 0.4) ? sp_gen_uni(g, 0.01, 0.05) : 0;
        for (int i = 0; i < 4; i++) {
            double sx = i & 1 ? 1 : -1, sz = i & 2 ? 1 : -1;
            double a[3] = {sx * (w / 2 - in), y + 0.003, sz * (d / 2 - in)},
                   b[3] = {a[0] + sx * splay, 0, a[2] + sz * splay};
            sp_gen_leg(g, &look, a, b);
        }
        break;
    }
    default:
        break;
    }
}

const sp_gen_family sp_gen_desk = {
    .name = "desk",
    .labels = labels,
    .n_labels = 4,
    .styles = styles,
    .n_styles = (int)(sizeof styles / sizeof styles[0]),
    .build = build,
    .mirror_structures = mirrors,
};
