/* airplane.c - airplanes, nose towards +Z: twin-engine airliners (lofted fuselage, swept
 * tapered wings with an airfoil section, engine pods on pylons), propeller light aircraft
 * (high or low wing), delta-wing fighters and gliders without pods, and two styles no
 * template captures exactly: four-engine airliners and business jets with engines on the
 * rear fuselage. Sizes are real: a 7 m light aircraft to a 70 m airliner. */
#include <math.h>

#include "family.h"

enum { BODY, WING, TAIL, ENGINE };
static const char *const labels[] = {"body", "wing", "tail", "engine"};

enum { TWIN, QUAD, REAR_JET, LIGHT_PROP, FIGHTER, GLIDER };
static const sp_gen_style styles[] = {
    {"airliner_twin", "airplane_engines", 1, 0.35,
     "airliner: lofted fuselage, swept tapered wings, two underwing engine pods on pylons"},
    {"airliner_quad", "airplane_engines", 0, 0.10,
     "four underwing engines (nearest: two engines, the template's pods covering each pair)"},
    {"rear_engine_jet", "airplane_engines", 0, 0.10,
     "business jet: engines on the rear fuselage, T-tail (nearest: engines under the wings)"},
    {"light_prop", "airplane_plain", 1, 0.20,
     "propeller light aircraft, high or low straight wing"},
    {"fighter_delta", "airplane_plain", 1, 0.13,
     "pointed fuselage, delta wings, small tailplanes, one or two fins"},
    {"glider", "airplane_plain", 1, 0.12, "slender pod and boom, long thin wings, T-tail"},
};

/* A symmetric airfoil (NACA 00xx thickness) of unit chord, leading edge at x = 0,
 * trailing edge at x = 1: 2 m + 1 points into xy. */
static int airfoil(double thick, double *xy)
{
    const int m = 8;
    int n = 0;
    for (int pass = 0; pass < 2; pass++)
        for (int k = 0; k <= m; k++) {
            int i = pass == 0 ? m - k : k;
            if (pass == 1 && i == 0)
                continue; /* the leading edge point is shared */
            double x = 0.5 * (1 - cos(SP_GEN_PI * i / m));
            double yt = 5 * thick *
                        (0.2969 * sqrt(x) - 0.126 * x - 0.3516 * x * x + 0.2843 * x * x * x -
                         0.1015 * x * x * x * x);
            xy[2 * n] = x;
            xy[2 * n + 1] = pass == 0 ? yt : -yt;
            n++;
        }
    return n;
}

/* A lifting surface and its mirror image: root leading edge at o (x >= 0), reaching
 * `span` along +X; chord, sweep of the leading edge and dihedral. With kink > 0 the
 * trailing edge runs straight back to the fuselage inboard of that fraction of the span
 * (an airliner's inner wing). */
static void wing_pair(sp_gen_ctx *g, const double o[3], double span, double c_root, double c_tip,
                      double sweep, double dihedral, double thick, double kink)
{
    double xy[2 * 17];
    int n = airfoil(thick, xy);
    sp_section sec[3];
    int ns = 0;
    double us[3] = {0, kink, 1};
    for (int i = 0; i < 3; i++) {
        double u = us[i];
        if (i == 1 && !(kink > 0))
            continue;
        double le = u * span * tan(sweep);
        double c = c_root + (c_tip - c_root) * u;
        if (kink > 0 && i == 0) {
            /* the root chord reaches back to where the kink's trailing edge projects */
            double c_k = c_root + (c_tip - c_root) * kink;
            c = kink * span * tan(sweep) + c_k;
        }
        sec[ns++] = (sp_section){u * span, c, c, le, u * span * tan(dihedral)};
    }
    double z_dir[3] = {1, 0, 0}, up[3] = {0, 1, 0};
    sp_xform right = sp_xform_frame(o, z_dir, up); /* local x: world -z, backwards */
    sp_prim_loft(&g->prim, right, xy, n, sec, ns);
    sp_prim_loft(&g->prim, sp_xform_mul(sp_xform_scale(-1, 1, 1), right), xy, n, sec, ns);
}

/* A vertical fin on the centre plane: root leading edge at o, height h. */
static void fin(sp_gen_ctx *g, const double o[3], double h, double c_root, double c_tip,
                double sweep, double thick, double cant)
{
    double xy[2 * 17];
    int n = airfoil(thick, xy);
    sp_section sec[2] = {{0, c_root, c_root, 0, 0}, {h, c_tip, c_tip, h * tan(sweep), 0}};
    double z_dir[3] = {sin(cant), cos(cant), 0}, side[3] = {-cos(cant), sin(cant), 0};
    sp_prim_loft(&g->prim, sp_xform_frame(o, z_dir, side), xy, n, sec, 2);
}

/* A fuselage along +Z from z = 0 (tail) to z = L (nose): a circle lofted through
 * sections given by the radius fraction and vertical offset (in R) at fractions of L. */
static void fuselage(sp_gen_ctx *g, double L, double R, double height, const double (*s)[3], int n)
{
    double circle[2 * 20];
    for (int i = 0; i < 20; i++) {
        circle[2 * i] = cos(2 * SP_GEN_PI * i / 20);
        circle[2 * i + 1] = sin(2 * SP_GEN_PI * i / 20);
    }
    sp_section sec[24];
    for (int i = 0; i < n && i < 24; i++)
        sec[i] = (sp_section){s[i][0] * L, s[i][1] * R, s[i][1] * R * height, 0, s[i][2] * R};
    sp_prim_loft(&g->prim, sp_xform_identity(), circle, 20, sec, n < 24 ? n : 24);
}

/* An engine nacelle along +Z, its rear at z0, centre (x, y), radius r, length len, with
 * its mirror image when mirror. */
static void nacelle(sp_gen_ctx *g, double x, double y, double z0, double r, double len, int mirror)
{
    double ry[2 * 8] = {
        0,          0,        0.45 * r, 0,       0.75 * r,         0.3 * len, r,
        0.75 * len, 0.95 * r, len,      0.7 * r, len - 0.02 * len, 0,         len - 0.02 * len};
    for (int s = 0; s <= mirror; s++) {
        sp_xform at =
            sp_xform_mul(sp_xform_translate(s ? -x : x, y, z0), sp_xform_rotate(0, SP_GEN_PI / 2));
        sp_prim_lathe(&g->prim, at, ry, 7, SEG_MID + 4);
    }
}

static void airliner(sp_gen_ctx *g, int style)
{
    double L = style == REAR_JET ? sp_gen_mid(g, 15, 30) : sp_gen_mid(g, 30, 72);
    double R = L * sp_gen_uni(g, 0.045, 0.056);
    double span = L * (style == REAR_JET ? sp_gen_uni(g, 0.42, 0.5) : sp_gen_uni(g, 0.44, 0.52));
    double sweep = sp_gen_uni(g, 0.42, 0.62), dihedral = sp_gen_uni(g, 0.06, 0.1);
    double c_root = L * sp_gen_uni(g, 0.13, 0.18), c_tip = c_root * sp_gen_uni(g, 0.2, 0.35);
    sp_gen_use(g, BODY);
    double f[][3] = {{0, 0.1, 0.6},       {0.06, 0.35, 0.42},   {0.14, 0.65, 0.22},
                     {0.22, 0.88, 0.08},  {0.3, 1, 0},          {0.8, 1, 0},
                     {0.86, 0.97, -0.02}, {0.91, 0.88, -0.06},  {0.95, 0.72, -0.12},
                     {0.98, 0.48, -0.18}, {0.995, 0.22, -0.22}, {1, 0.04, -0.24}};
    fuselage(g, L, R, 1.05, (const double(*)[3])f, 12);
    sp_gen_use(g, WING);
    double z_le = L * sp_gen_uni(g, 0.55, 0.62);
    double wo[3] = {0, -0.5 * R, z_le};
    wing_pair(g, wo, span, c_root, c_tip, sweep, dihedral, 0.12, style == REAR_JET ? 0 : 0.33);

    sp_gen_use(g, TAIL);
    double fh = L * sp_gen_uni(g, 0.13, 0.17), fc = L * sp_gen_uni(g, 0.13, 0.17);
    double fo[3] = {0, 0.5 * R, L * 0.2};
    double fsweep = sp_gen_uni(g, 0.6, 0.8);
    fin(g, fo, fh, fc, fc * 0.35, fsweep, 0.1, 0);
    double ts = L * sp_gen_uni(g, 0.15, 0.2), tc = L * sp_gen_uni(g, 0.09, 0.12);
    if (style == REAR_JET) { /* a T-tail: the tailplane on the fin's top */
        double to[3] = {0, fo[1] + fh - 0.02 * fh, fo[2] - fh * tan(fsweep) - 0.1 * fc};
        wing_pair(g, to, ts * 0.8, tc * 0.6, tc * 0.3, fsweep * 0.8, 0.02, 0.1, 0);
    } else {
        double to[3] = {0, 0.25 * R, L * 0.14};
        wing_pair(g, to, ts, tc, tc * 0.35, sweep + 0.05, 0.08, 0.1, 0);
    }

    sp_gen_use(g, ENGINE);
    double re = L * (style == REAR_JET ? sp_gen_uni(g, 0.03, 0.04) : sp_gen_uni(g, 0.027, 0.036));
    double len = L * (style == REAR_JET ? sp_gen_uni(g, 0.12, 0.16) : sp_gen_uni(g, 0.1, 0.13));
    if (style == REAR_JET) {
        double x = R + 1.2 * re, y = 0.35 * R, z0 = L * 0.14;
        nacelle(g, x, y, z0, re, len, 1);
        for (int s = -1; s <= 1; s += 2) /* stub pylons to the fuselage */
            sp_gen_block(g, s > 0 ? 0.5 * R : -x, y - 0.15 * re, z0 + 0.25 * len,
                         s > 0 ? x : -0.5 * R, y + 0.15 * re, z0 + 0.7 * len, 0.02 * re);
        return;
    }
    int per_side = style == QUAD ? 2 : 1;
    for (int k = 0; k < per_side; k++) {
        double u = per_side == 1 ? sp_gen_uni(g, 0.3, 0.38) : (k == 0 ? 0.3 : 0.62);
        double x = u * span, yw = wo[1] + x * tan(dihedral);
        double zl = z_le - x * tan(sweep); /* the leading edge there */
        double r = per_side == 2 ? re * 0.8 : re;
        double y = yw - 1.25 * r, z0 = zl + 0.4 * len - len;
        nacelle(g, x, y, z0, r, len, 1);
        for (int s = -1; s <= 1; s += 2)
            sp_gen_block(g, s * x - 0.12 * r, y + 0.5 * r, zl - 0.5 * len, s * x + 0.12 * r,
                         yw + 0.05 * r, zl + 0.1 * len, 0.03 * r);
    }
}

static void light_prop(sp_gen_ctx *g)
{
    double L = sp_gen_mid(g, 6.5, 9.5), R = sp_gen_uni(g, 0.5, 0.7);
    int high = sp_gen_chance(g, 0.5);
    sp_gen_use(g, BODY);
    double f[][3] = {{0, 0.12, 0.5}, {0.15, 0.3, 0.35},  {0.4, 0.65, 0.15}, {0.62, 0.95, 0.02},
                     {0.75, 1.0, 0}, {0.88, 0.9, -0.05}, {0.96, 0.7, -0.1}, {1, 0.5, -0.1}};
    fuselage(g, L, R, 1.15, (const double(*)[3])f, 8);
    /* Spinner and two blades at the nose. */
    sp_xform nose = sp_xform_translate(0, -0.1 * R, L - 0.02);
    sp_prim_cone(&g->prim, sp_xform_mul(nose, sp_xform_rotate(0, SP_GEN_PI / 2)), 0.3 * R, 0.5,
                 SEG_MID);
    double blade = sp_gen_uni(g, 0.8, 1.0), tilt = sp_gen_uni(g, 0, SP_GEN_PI);
    sp_prim_box(&g->prim,
                sp_xform_mul(sp_xform_translate(0, -0.1 * R, L + 0.08), sp_xform_rotate(2, tilt)),
                0.1, 2 * blade, 0.03, 0.01, 1);
    sp_gen_use(g, WING);
    double span = sp_gen_uni(g, 4.8, 5.8), c = sp_gen_uni(g, 1.3, 1.6);
    double wo[3] = {0, high ? 1.05 * R : -0.7 * R, L * sp_gen_uni(g, 0.6, 0.66)};
    wing_pair(g, wo, span, c, c * sp_gen_uni(g, 0.65, 1.0), sp_gen_uni(g, 0.0, 0.06),
              high ? 0.03 : sp_gen_uni(g, 0.06, 0.1), 0.15, 0);
    if (high) { /* wing struts down to the fuselage */
        for (int s = -1; s <= 1; s += 2) {
            double a[3] = {s * 0.45 * R, -0.3 * R, wo[2] - 0.4 * c},
                   b[3] = {s * 0.55 * span, wo[1] + 0.02, wo[2] - 0.35 * c};
            sp_prim_rod(&g->prim, sp_xform_identity(), a, b, 0.03, 0.03, 8);
        }
    }
    sp_gen_use(g, TAIL);
    double fo[3] = {0, 0.35 * R, L * 0.13};
    fin(g, fo, sp_gen_uni(g, 1.0, 1.5), 1.1, 0.6, sp_gen_uni(g, 0.3, 0.6), 0.1, 0);
    double to[3] = {0, 0.3 * R, L * 0.1};
    wing_pair(g, to, sp_gen_uni(g, 1.4, 1.8), 0.85, 0.6, 0.05, 0.0, 0.1, 0);
}

static void fighter(sp_gen_ctx *g)
{
    double L = sp_gen_mid(g, 14, 20), R = L * sp_gen_uni(g, 0.045, 0.06);
    sp_gen_use(g, BODY);
    double f[][3] = {{0, 0.75, 0},   {0.3, 1.0, 0},       {0.6, 1.0, 0.05}, {0.75, 0.8, 0.05},
                     {0.88, 0.5, 0}, {0.96, 0.22, -0.05}, {1, 0.03, -0.05}};
    fuselage(g, L, R, 1.1, (const double(*)[3])f, 7);
    /* A canopy bubble over the cockpit. */
    sp_prim_ellipsoid(&g->prim, sp_xform_translate(0, 0.75 * R, 0.75 * L), 0.55 * R, 0.6 * R,
                      0.12 * L, SEG_MID);
    sp_gen_use(g, WING);
    double c_root = L * sp_gen_uni(g, 0.35, 0.5), sweep = sp_gen_uni(g, 0.75, 1.05);
    double span = L * sp_gen_uni(g, 0.25, 0.33);
    double wo[3] = {0, 0, L * sp_gen_uni(g, 0.5, 0.62)};
    wing_pair(g, wo, span, c_root, L * sp_gen_uni(g, 0.03, 0.08), sweep, sp_gen_uni(g, -0.04, 0.0),
              0.05, 0);
    sp_gen_use(g, TAIL);
    double fh = L * sp_gen_uni(g, 0.16, 0.22), fc = L * sp_gen_uni(g, 0.16, 0.22);
    if (sp_gen_chance(g, 0.5)) {
        double fo[3] = {0, 0.6 * R, L * 0.18};
        fin(g, fo, fh, fc, fc * 0.3, sp_gen_uni(g, 0.7, 0.9), 0.06, 0);
    } else { /* two fins, canted outwards */
        double cant = sp_gen_uni(g, 0.2, 0.4);
        for (int s = -1; s <= 1; s += 2) {
            double fo[3] = {s * 0.7 * R, 0.5 * R, L * 0.15};
            fin(g, fo, fh * 0.85, fc, fc * 0.3, sp_gen_uni(g, 0.6, 0.8), 0.06, s * cant);
        }
    }
    double to[3] = {0.5 * R, 0, L * 0.1};
    wing_pair(g, to, L * 0.13, L * 0.12, L * 0.04, 0.7, -0.05, 0.05, 0);
}

static void glider(sp_gen_ctx *g)
{
    double L = sp_gen_mid(g, 6.5, 9), R = sp_gen_uni(g, 0.32, 0.4);
    sp_gen_use(g, BODY);
    double f[][3] = {{0, 0.15, 0.2}, {0.3, 0.25, 0.15},  {0.5, 0.35, 0.1},   {0.62, 0.8, 0},
                     {0.75, 1.0, 0}, {0.88, 0.85, -0.1}, {0.96, 0.5, -0.25}, {1, 0.1, -0.3}};
    fuselage(g, L, R, 1.2, (const double(*)[3])f, 8);
    sp_gen_use(g, WING);
    double span = sp_gen_uni(g, 7.5, 11), c = sp_gen_uni(g, 0.85, 1.1);
    double wo[3] = {0, 0.55 * R, L * sp_gen_uni(g, 0.62, 0.68)};
    wing_pair(g, wo, span, c, c * sp_gen_uni(g, 0.35, 0.5), sp_gen_uni(g, 0.0, 0.04),
              sp_gen_uni(g, 0.03, 0.06), 0.14, 0);
    sp_gen_use(g, TAIL);
    double fh = sp_gen_uni(g, 1.0, 1.4), fc = sp_gen_uni(g, 0.8, 1.1), fs = sp_gen_uni(g, 0.3, 0.5);
    double fo[3] = {0, 0.2 * R, 0.1 + fc * 0.2};
    fin(g, fo, fh, fc, fc * 0.55, fs, 0.1, 0);
    double to[3] = {0, fo[1] + fh * 0.97, fo[2] - fh * tan(fs)};
    wing_pair(g, to, sp_gen_uni(g, 1.1, 1.5), 0.55, 0.35, 0.05, 0, 0.1, 0);
}

static void build(sp_gen_ctx *g, int style)
{
    switch (style) {
    case LIGHT_PROP:
        light_prop(g);
        break;
    case FIGHTER:
        fighter(g);
        break;
    case GLIDER:
        glider(g);
        break;
    default:
        airliner(g, style);
        break;
    }
}

const sp_gen_family sp_gen_airplane = {
    .name = "airplane",
    .labels = labels,
    .n_labels = 4,
    .styles = styles,
    .n_styles = (int)(sizeof styles / sizeof styles[0]),
    .build = build,
};
