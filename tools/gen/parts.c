/* parts.c - parts that several families share: legs, swivel bases, blocks. */
#include <math.h>

#include "family.h"

sp_gen_leg_look sp_gen_leg_draw(sp_gen_ctx *g, const double *w, double r_lo, double r_hi)
{
    static const double equal[LEG_KINDS] = {1, 1, 1};
    sp_gen_leg_look l;
    l.kind = sp_gen_pick(g, w ? w : equal, LEG_KINDS);
    l.r_top = sp_gen_uni(g, r_lo, r_hi);
    l.taper = sp_gen_chance(g, 0.3) ? 1.0 : sp_gen_uni(g, 0.55, 0.9);
    return l;
}

void sp_gen_leg(sp_gen_ctx *g, const sp_gen_leg_look *look, const double top[3],
                const double bottom[3])
{
    double d[3] = {top[0] - bottom[0], top[1] - bottom[1], top[2] - bottom[2]};
    double len = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    double rt = look->r_top, rb = look->r_top * look->taper;
    if (!(len > 0)) {
        sp_prim_fail(&g->prim, SP_EINVAL, "a leg needs distinct ends");
        return;
    }
    sp_xform at = sp_xform_along(bottom, d); /* local +Y from the foot to the top */
    switch (look->kind) {
    case LEG_SQUARE: {
        /* A square section lofted up the leg: local z of the loft is the leg's axis. */
        static const double sq[8] = {-1, -1, 1, -1, 1, 1, -1, 1};
        sp_section sec[2] = {{0, rb, rb, 0, 0}, {len, rt, rt, 0, 0}};
        sp_prim_loft(&g->prim, sp_xform_mul(at, sp_xform_rotate(0, -SP_GEN_PI / 2)), sq, 4, sec, 2);
        break;
    }
    case LEG_TURNED: {
        /* A lathe-turned leg: a foot, a long taper, a bead, a neck and a square-ish top. */
        double f[][2] = {{0, 0},      {0.85, 0},    {1.0, 0.03}, {0.8, 0.07},
                         {0.75, 0.5}, {1.05, 0.56}, {1.1, 0.6},  {0.85, 0.66},
                         {0.9, 0.8},  {1.15, 0.84}, {1.15, 1.0}, {0, 1.0}};
        int n = (int)(sizeof f / sizeof f[0]);
        double ry[2 * 12];
        for (int i = 0; i < n; i++) {
            double s = f[i][1] < 0.5 ? rb + (rt - rb) * f[i][1] / 0.5 : rt;
            ry[2 * i] = f[i][0] * s;
            ry[2 * i + 1] = f[i][1] * len;
        }
        sp_prim_lathe(&g->prim, at, ry, n, SEG_THIN + 2);
        break;
    }
    default:
        sp_prim_cylinder(&g->prim, at, rb, rt, len, SEG_THIN + 2);
        break;
    }
}

void sp_gen_star_base(sp_gen_ctx *g, double cx, double cz, double radius, double y_hub, int n)
{
    double wheel = sp_gen_uni(g, 0.022, 0.032); /* caster wheel radius */
    double y_end = 2 * wheel + sp_gen_uni(g, 0.015, 0.03);
    double hub_r = sp_gen_uni(g, 0.035, 0.05), hub_h = sp_gen_uni(g, 0.04, 0.07);
    double spoke_w = sp_gen_uni(g, 0.022, 0.032), spoke_h = sp_gen_uni(g, 0.025, 0.04);
    double phase = sp_gen_uni(g, 0, 2 * SP_GEN_PI / n);
    if (y_hub - hub_h < y_end)
        y_hub = y_end + hub_h;
    sp_prim_cylinder(&g->prim, sp_xform_translate(cx, y_hub - hub_h, cz), hub_r, hub_r * 0.9, hub_h,
                     SEG_MID);
    /* A spoke: a flattened hexagon, thick at the hub, thin at the tip, sloping down. */
    static const double prof[12] = {-1, 0, -0.7, -1, 0.7, -1, 1, 0, 0.7, 1, -0.7, 1};
    for (int k = 0; k < n; k++) {
        double a = phase + 2 * SP_GEN_PI * k / n, ca = cos(a), sa = sin(a);
        double o[3] = {cx, y_hub - 0.5 * hub_h, cz};
        double e[3] = {cx + radius * ca, y_end + 0.5 * spoke_h * 0.6, cz + radius * sa};
        double d[3] = {e[0] - o[0], e[1] - o[1], e[2] - o[2]};
        double len = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
        double up[3] = {0, 1, 0};
        sp_section sec[2] = {{0, spoke_w / 2, spoke_h / 2, 0, 0},
                             {len, spoke_w * 0.35, spoke_h * 0.3, 0, 0}};
        sp_prim_loft(&g->prim, sp_xform_frame(o, d, up), prof, 6, sec, 2);
        /* The caster: a stem down from the tip, a wheel square to the spoke. */
        double s0[3] = {e[0], e[1], e[2]}, s1[3] = {e[0], wheel * 1.6, e[2]};
        sp_prim_rod(&g->prim, sp_xform_identity(), s1, s0, 0.006, 0.006, 8);
        double wa[3] = {e[0] - 0.012 * sa, wheel, e[2] + 0.012 * ca},
               wb[3] = {e[0] + 0.012 * sa, wheel, e[2] - 0.012 * ca};
        sp_prim_rod(&g->prim, sp_xform_identity(), wa, wb, wheel, wheel, SEG_MID);
    }
}

void sp_gen_block(sp_gen_ctx *g, double x0, double y0, double z0, double x1, double y1, double z1,
                  double radius)
{
    sp_prim_box(&g->prim, sp_xform_translate(0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5 * (z0 + z1)),
                fabs(x1 - x0), fabs(y1 - y0), fabs(z1 - z0), radius, SEG_EDGE);
}

int sp_gen_round_path(const double *in, int n, double radius, int steps, double *out, int max_out)
{
    int m = 0;
    if (n < 2 || max_out < n)
        return -1;
    for (int k = 0; k < 3; k++)
        out[k] = in[k];
    m = 1;
    for (int i = 1; i < n - 1; i++) {
        const double *p0 = in + 3 * (i - 1), *p = in + 3 * i, *p1 = in + 3 * (i + 1);
        double u[3], v[3], lu = 0, lv = 0;
        for (int k = 0; k < 3; k++) {
            u[k] = p[k] - p0[k];
            v[k] = p1[k] - p[k];
            lu += u[k] * u[k];
            lv += v[k] * v[k];
        }
        lu = sqrt(lu);
        lv = sqrt(lv);
        double r = fmin(radius, 0.45 * fmin(lu, lv));
        if (steps < 1 || !(r > 0) || m + steps + 1 > max_out) {
            if (m + 1 > max_out)
                return -1;
            for (int k = 0; k < 3; k++)
                out[3 * m + k] = p[k];
            m++;
            continue;
        }
        /* A quadratic Bezier from r before the corner to r after it, the corner its
         * control point: tangent to both segments where it joins them. */
        for (int s = 0; s <= steps; s++) {
            double t = (double)s / steps, a = (1 - t) * (1 - t), b = 2 * t * (1 - t), c = t * t;
            for (int k = 0; k < 3; k++) {
                double A = p[k] - r * u[k] / lu, B = p[k] + r * v[k] / lv;
                out[3 * m + k] = a * A + b * p[k] + c * B;
            }
            m++;
        }
    }
    if (m + 1 > max_out)
        return -1;
    for (int k = 0; k < 3; k++)
        out[3 * m + k] = in[3 * (n - 1) + k];
    return m + 1;
}

int sp_gen_rounded_rect(double w_back, double w_front, double depth, double r, int steps,
                        double *xz)
{
    /* Corners in order back-left, front-left, front-right, back-right (x, z). */
    double c[4][2] = {{-w_back / 2, -depth / 2},
                      {-w_front / 2, depth / 2},
                      {w_front / 2, depth / 2},
                      {w_back / 2, -depth / 2}};
    int m = 0;
    r = fmin(r, 0.45 * fmin(depth, fmin(w_back, w_front)));
    for (int i = 0; i < 4; i++) {
        const double *p0 = c[(i + 3) % 4], *p = c[i], *p1 = c[(i + 1) % 4];
        double u[2] = {p[0] - p0[0], p[1] - p0[1]}, v[2] = {p1[0] - p[0], p1[1] - p[1]};
        double lu = hypot(u[0], u[1]), lv = hypot(v[0], v[1]);
        for (int s = 0; s <= steps; s++) {
            double t = steps ? (double)s / steps : 0.5, a = (1 - t) * (1 - t), b = 2 * t * (1 - t),
                   cc = t * t;
            for (int k = 0; k < 2; k++) {
                double A = p[k] - r * u[k] / lu, B = p[k] + r * v[k] / lv;
                xz[2 * m + k] = r > 0 ? a * A + b * p[k] + cc * B : p[k];
            }
            m++;
            if (!(r > 0))
                break;
        }
    }
    return m;
}

void sp_gen_slab(sp_gen_ctx *g, sp_xform xf, const double *xz, int n, double y0, double y1)
{
    /* The loft runs along its local z: a quarter turn about x takes that to +y, and the
     * profile's second coordinate to -z, hence the sign flip. */
    double prof[2 * 256];
    if (n > 256) {
        sp_prim_fail(&g->prim, SP_ELIMIT, "a slab profile has more than 256 points");
        return;
    }
    for (int i = 0; i < n; i++) {
        prof[2 * i] = xz[2 * i];
        prof[2 * i + 1] = -xz[2 * i + 1];
    }
    sp_section sec[2] = {{y0, 1, 1, 0, 0}, {y1, 1, 1, 0, 0}};
    sp_prim_loft(&g->prim, sp_xform_mul(xf, sp_xform_rotate(0, -SP_GEN_PI / 2)), prof, n, sec, 2);
}
