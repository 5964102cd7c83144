/* chair.c - chairs: four-legged, with armrests, swivel (office) chairs with and without
 * armrests, and two styles no template captures exactly: three-legged stools and
 * sled-base chairs. */
#include <math.h>

#include "family.h"

enum { BACK, SEAT, LEG, ARM };
static const char *const labels[] = {"back", "seat", "leg", "arm"};

enum { FOUR_LEGS, ARMS, SWIVEL, SWIVEL_ARMS, STOOL3, SLED, SLED_ARMS };
static const sp_gen_style styles[] = {
    {"four_legs", "chair_four_legs", 1, 0.30,
     "seat, back (slab, curved, bent, ladder or spindle), four round, square or turned legs"},
    {"arms", "chair_arms", 1, 0.15, "four-legged chair with armrests on posts or panels"},
    {"swivel", "chair_swivel", 1, 0.17,
     "office chair: cushions, gas column, five-spoke star base on casters"},
    {"swivel_arms", "chair_swivel_arms", 1, 0.18, "office chair with T-shaped or loop armrests"},
    {"stool_three_legs", "chair_stool", 0, 0.08,
     "round seat on three splayed legs, no back, a foot ring when tall (nearest: a stool's four "
     "legs)"},
    {"sled_base", "chair_four_legs", 0, 0.07,
     "moulded seat and back on two bent-tube runners (nearest: four legs)"},
    {"sled_base_arms", "chair_arms", 0, 0.05,
     "sled-base chair whose tube frame also forms the armrests (nearest: chair with arms)"},
};

/* The chair as drawn: the seat's top height, size and thickness. */
typedef struct {
    double hs, w, d, t;
} seat_dims;

static void seat_board(sp_gen_ctx *g, const seat_dims *s, int cushion)
{
    sp_gen_use(g, SEAT);
    if (cushion || sp_gen_chance(g, 0.5)) {
        double r = cushion ? sp_gen_uni(g, 0.015, 0.4 * s->t) : sp_gen_uni(g, 0.003, 0.012);
        sp_gen_block(g, -s->w / 2, s->hs - s->t, -s->d / 2, s->w / 2, s->hs, s->d / 2, r);
    } else {
        /* A seat wider at the front than at the back, with rounded corners. */
        double xz[2 * 16];
        double wf = s->w, wb = s->w * sp_gen_uni(g, 0.82, 0.97);
        int n = sp_gen_rounded_rect(wb, wf, s->d, sp_gen_uni(g, 0.02, 0.08), 3, xz);
        sp_gen_slab(g, sp_xform_identity(), xz, n, s->hs - s->t, s->hs);
    }
}

/* A back on the seat's top at its back edge: width w, height h above the seat, tilted
 * back by tilt radians about its bottom edge. */
static void back(sp_gen_ctx *g, const seat_dims *s, double w, double h, double tilt, int padded)
{
    sp_gen_use(g, BACK);
    double t = padded ? sp_gen_uni(g, 0.05, 0.09) : sp_gen_uni(g, 0.018, 0.04);
    double z0 = -s->d / 2 + t / 2;
    /* Built upright with its bottom edge on the origin, then tilted and put in place. */
    sp_xform place = sp_xform_mul(sp_xform_translate(0, s->hs, z0), sp_xform_rotate(0, -tilt));
    static const double w_kind[5] = {3, 2, 2, 1.5, 1.5};
    int kind = sp_gen_pick(g, w_kind, 5);
    if (padded)
        kind = sp_gen_chance(g, 0.5) ? 0 : 2;
    switch (kind) {
    case 1: { /* curved around the sitter: an arc-shaped section extruded upwards */
        double span = sp_gen_uni(g, 0.5, 1.1); /* radians of arc */
        double rc = 0.5 * w / sin(span / 2);
        double xz[2 * 26];
        int m = 12;
        for (int i = 0; i <= m; i++) {
            double a = -span / 2 + span * i / m;
            xz[2 * i] = (rc + t / 2) * sin(a);
            xz[2 * i + 1] = rc - (rc + t / 2) * cos(a) + t / 2;
        }
        for (int i = 0; i <= m; i++) {
            double a = span / 2 - span * i / m;
            xz[2 * (m + 1 + i)] = (rc - t / 2) * sin(a);
            xz[2 * (m + 1 + i) + 1] = rc - (rc - t / 2) * cos(a) + t / 2;
        }
        sp_gen_slab(g, sp_xform_mul(place, sp_xform_translate(0, 0, -t / 2)), xz, 2 * (m + 1), 0,
                    h);
        break;
    }
    case 2: { /* bent: a rounded section lofted up, bowing back towards the top */
        double xz[2 * 16];
        int n = sp_gen_rounded_rect(w, w, t, 0.45 * t, 2, xz);
        double prof[2 * 16];
        for (int i = 0; i < n; i++) {
            prof[2 * i] = xz[2 * i];
            prof[2 * i + 1] = -xz[2 * i + 1];
        }
        double bow = sp_gen_uni(g, 0.02, 0.08), top_w = sp_gen_uni(g, 0.85, 1.1);
        sp_section sec[6];
        for (int i = 0; i < 6; i++) {
            double u = i / 5.0;
            double sx = 1 + (top_w - 1) * u;
            sec[i] = (sp_section){u * h, sx, 1, 0, bow * u * u};
        }
        sp_prim_loft(&g->prim, sp_xform_mul(place, sp_xform_rotate(0, -SP_GEN_PI / 2)), prof, n,
                     sec, 6);
        break;
    }
    case 3: /* ladder: two posts and horizontal slats */
    case 4: { /* spindles: two posts, a top rail and thin vertical spindles */
        double pr = sp_gen_uni(g, 0.012, 0.02);
        for (int side = -1; side <= 1; side += 2) {
            double a[3] = {side * (w / 2 - pr), -s->t, 0}, b[3] = {side * (w / 2 - pr), h, 0};
            sp_prim_rod(&g->prim, place, a, b, pr, pr * 0.9, SEG_THIN);
        }
        double rail_h = sp_gen_uni(g, 0.04, 0.09);
        if (kind == 3) {
            int slats = sp_gen_int(g, 2, 4);
            for (int i = 0; i < slats; i++) {
                double y = h - rail_h / 2 - i * (h * 0.7) / slats;
                sp_prim_box(&g->prim, sp_xform_mul(place, sp_xform_translate(0, y, 0)), w - 2 * pr,
                            rail_h, 0.016, 0.005, SEG_EDGE);
            }
        } else {
            sp_prim_box(&g->prim, sp_xform_mul(place, sp_xform_translate(0, h - rail_h / 2, 0)), w,
                        rail_h, 0.025, 0.008, SEG_EDGE);
            int sp = sp_gen_int(g, 3, 7);
            double sr = sp_gen_uni(g, 0.006, 0.01);
            for (int i = 0; i < sp; i++) {
                double x = -w / 2 + pr + (w - 2 * pr) * (i + 1) / (sp + 1);
                double a[3] = {x, 0, 0}, b[3] = {x, h - rail_h / 2, 0};
                sp_prim_rod(&g->prim, place, a, b, sr, sr, 8);
            }
        }
        break;
    }
    default: { /* a slab, straight or narrower at the top */
        double r = padded ? sp_gen_uni(g, 0.02, 0.4 * t) : sp_gen_uni(g, 0.004, 0.4 * t);
        if (sp_gen_chance(g, 0.5)) {
            sp_prim_box(&g->prim, sp_xform_mul(place, sp_xform_translate(0, h / 2, 0)), w, h, t, r,
                        SEG_EDGE + 1);
        } else {
            double xz[2 * 16];
            int n = sp_gen_rounded_rect(w, w, t, 0.45 * t, 2, xz);
            double prof[2 * 16];
            for (int i = 0; i < n; i++) {
                prof[2 * i] = xz[2 * i];
                prof[2 * i + 1] = -xz[2 * i + 1];
            }
            double top = sp_gen_uni(g, 0.7, 0.95);
            sp_section sec[2] = {{0, 1, 1, 0, 0}, {h, top, 1, 0, 0}};
            sp_prim_loft(&g->prim, sp_xform_mul(place, sp_xform_rotate(0, -SP_GEN_PI / 2)), prof, n,
                         sec, 2);
        }
        break;
    }
    }
}

/* Four legs under the seat's corners, splayed a little, with optional stretchers. */
static void four_legs(sp_gen_ctx *g, const seat_dims *s)
{
    sp_gen_use(g, LEG);
    static const double w[LEG_KINDS] = {4, 3, 1.5};
    sp_gen_leg_look look = sp_gen_leg_draw(g, w, 0.012, 0.024);
    double inset = look.r_top + sp_gen_uni(g, 0.0, 0.03);
    double splay = sp_gen_chance(g, 0.4) ? sp_gen_uni(g, 0.01, 0.05) : 0;
    double y_top = s->hs - s->t;
    double top[4][3], bot[4][3];
    for (int i = 0; i < 4; i++) {
        double sx = i & 1 ? 1 : -1, sz = i & 2 ? 1 : -1;
        top[i][0] = sx * (s->w / 2 - inset);
        top[i][1] = y_top + 0.005;
        top[i][2] = sz * (s->d / 2 - inset);
        bot[i][0] = top[i][0] + sx * splay;
        bot[i][1] = 0;
        bot[i][2] = top[i][2] + sz * splay;
        sp_gen_leg(g, &look, top[i], bot[i]);
    }
    if (sp_gen_chance(g, 0.35)) {
        double u = sp_gen_uni(g, 0.55, 0.75), r = sp_gen_uni(g, 0.007, 0.011);
        int pairs[4][2] = {{0, 2}, {1, 3}, {0, 1}, {2, 3}};
        int n = sp_gen_chance(g, 0.5) ? 4 : 2;
        for (int k = 0; k < n; k++) {
            double a[3], b[3];
            for (int j = 0; j < 3; j++) {
                a[j] = top[pairs[k][0]][j] + u * (bot[pairs[k][0]][j] - top[pairs[k][0]][j]);
                b[j] = top[pairs[k][1]][j] + u * (bot[pairs[k][1]][j] - top[pairs[k][1]][j]);
            }
            sp_prim_rod(&g->prim, sp_xform_identity(), a, b, r, r, 8);
        }
    }
}

/* Armrests on the seat's top at its left and right edges, reaching its front. */
static void arms(sp_gen_ctx *g, const seat_dims *s, double ha, int swivel)
{
    sp_gen_use(g, ARM);
    double aw = sp_gen_uni(g, 0.035, 0.07), at = sp_gen_uni(g, 0.02, 0.04);
    double len = s->d * sp_gen_uni(g, swivel ? 0.45 : 0.7, swivel ? 0.65 : 0.95);
    double z1 = s->d / 2 - sp_gen_uni(g, 0.0, 0.05), z0 = z1 - len;
    int kind = swivel ? (sp_gen_chance(g, 0.7) ? 0 : 2) : sp_gen_int(g, 0, 2);
    for (int side = -1; side <= 1; side += 2) {
        /* A swivel chair's post stands beside the seat on a bracket; the rest sit on it. */
        double out = swivel && kind == 0 ? sp_gen_uni(g, 0.01, 0.04) : 0;
        double x = side * (s->w / 2 - aw / 2 + out);
        double y = s->hs + ha;
        sp_gen_block(g, x - aw / 2, y - at, z0, x + aw / 2, y, z1, 0.45 * at);
        switch (kind) {
        case 0: { /* one post (front for wooden chairs, middle for swivel chairs) */
            double zp = swivel ? 0.5 * (z0 + z1) : z1 - 0.03;
            double a[3] = {x, s->hs - (swivel ? s->t : 0), zp}, b[3] = {x, y - at / 2, zp};
            if (swivel) {
                /* A post beside the seat, on a bracket from under the seat. */
                double yb = s->hs - s->t;
                sp_gen_block(g, x - 0.012, yb - 0.02, zp - 0.025, x + 0.012, b[1], zp + 0.025,
                             0.005);
                sp_gen_block(g, side * (s->w / 2 - 0.06), yb - 0.02, zp - 0.02, x, yb + 0.002,
                             zp + 0.02, 0.004);
            } else
                sp_prim_rod(&g->prim, sp_xform_identity(), a, b, 0.013, 0.015, SEG_THIN);
            break;
        }
        case 1: /* a solid side panel under the rest */
            sp_gen_block(g, x - 0.01, s->hs - 0.01, z0 + 0.02, x + 0.01, y - at / 2, z1 - 0.02,
                         0.004);
            break;
        default: { /* a loop of tube from the back of the rest down to the seat */
            double pts[4 * 3] = {x, s->hs - 0.01, z0 + 0.03, x, y - at / 2,   z0 + 0.03,
                                 x, y - at / 2,   z1 - 0.03, x, s->hs - 0.01, z1 - 0.03};
            double path[3 * 64];
            int n = sp_gen_round_path(pts, 4, 0.04, 4, path, 64);
            if (n > 0)
                sp_prim_tube(&g->prim, sp_xform_identity(), path, n, 0.011, SEG_THIN);
            break;
        }
        }
    }
}

static void swivel_base(sp_gen_ctx *g, const seat_dims *s)
{
    sp_gen_use(g, SEAT); /* the tilt mechanism under the seat belongs to the seat */
    double mh = sp_gen_uni(g, 0.03, 0.06);
    sp_gen_block(g, -0.1, s->hs - s->t - mh, -0.12, 0.1, s->hs - s->t + 0.002, 0.1, 0.01);
    sp_gen_use(g, LEG); /* column and star base are legs, as in ShapeNet-part */
    double radius = sp_gen_uni(g, 0.28, 0.35), y_hub = sp_gen_uni(g, 0.1, 0.14);
    double rc = sp_gen_uni(g, 0.022, 0.03), y_top = s->hs - s->t - mh + 0.005;
    double sleeve = sp_gen_uni(g, 0.35, 0.6) * (y_top - y_hub);
    sp_prim_cylinder(&g->prim, sp_xform_translate(0, y_hub - 0.01, 0), rc * 1.5, rc * 1.4, sleeve,
                     SEG_MID);
    sp_prim_cylinder(&g->prim, sp_xform_translate(0, y_hub, 0), rc, rc, y_top - y_hub, SEG_MID);
    sp_gen_star_base(g, 0, 0, radius, y_hub, sp_gen_chance(g, 0.9) ? 5 : 4);
}

static void stool(sp_gen_ctx *g)
{
    double h = sp_gen_chance(g, 0.5) ? sp_gen_uni(g, 0.42, 0.52) : sp_gen_uni(g, 0.6, 0.78);
    double rs = sp_gen_uni(g, 0.14, 0.2), t = sp_gen_uni(g, 0.025, 0.05);
    sp_gen_use(g, SEAT);
    double e = fmin(0.4 * t, sp_gen_uni(g, 0.004, 0.015));
    double ry[] = {0, h - t, rs - e, h - t, rs, h - t + e, rs, h - e, rs - e, h, 0, h};
    sp_prim_lathe(&g->prim, sp_xform_identity(), ry, 6, SEG_ROUND);
    sp_gen_use(g, LEG);
    sp_gen_leg_look look = sp_gen_leg_draw(g, NULL, 0.014, 0.022);
    if (look.kind == LEG_TURNED && sp_gen_chance(g, 0.5))
        look.kind = LEG_ROUND;
    double r_top = rs * sp_gen_uni(g, 0.5, 0.75), r_bot = rs * sp_gen_uni(g, 0.95, 1.35);
    double phase = sp_gen_uni(g, 0, 2 * SP_GEN_PI);
    double top[3][3], bot[3][3];
    for (int k = 0; k < 3; k++) {
        double a = phase + 2 * SP_GEN_PI * k / 3;
        top[k][0] = r_top * cos(a);
        top[k][1] = h - t + 0.004;
        top[k][2] = r_top * sin(a);
        bot[k][0] = r_bot * cos(a);
        bot[k][1] = 0;
        bot[k][2] = r_bot * sin(a);
        sp_gen_leg(g, &look, top[k], bot[k]);
    }
    if (h > 0.58) { /* a foot ring where the legs pass a third of the way up */
        double y = sp_gen_uni(g, 0.25, 0.35) * h, u = (h - t - y) / (h - t);
        double R = r_top + u * (r_bot - r_top);
        sp_prim_torus(&g->prim,
                      sp_xform_mul(sp_xform_translate(0, y, 0), sp_xform_rotate(0, SP_GEN_PI / 2)),
                      R, 0.009, 0, 2 * SP_GEN_PI, SEG_ROUND, 8);
    }
}

static void sled(sp_gen_ctx *g, const seat_dims *s, int with_arms)
{
    sp_gen_use(g, LEG);
    double r = sp_gen_uni(g, 0.009, 0.013);
    double x = s->w / 2 - sp_gen_uni(g, 0.0, 0.04);
    double zf = s->d / 2 - sp_gen_uni(g, 0.04, 0.08), zb = -s->d / 2 + sp_gen_uni(g, 0.02, 0.06);
    double foot_f = zf + sp_gen_uni(g, 0.0, 0.05), foot_b = zb - sp_gen_uni(g, 0.0, 0.06);
    double y = s->hs - s->t - 0.002;
    for (int side = -1; side <= 1; side += 2) {
        double pts[4 * 3] = {side * x, y, zf,     side * x, r, foot_f,
                             side * x, r, foot_b, side * x, y, zb};
        double path[3 * 64];
        int n = sp_gen_round_path(pts, 4, 0.06, 5, path, 64);
        if (n > 0)
            sp_prim_tube(&g->prim, sp_xform_identity(), path, n, r, SEG_THIN);
    }
    /* Cross bars under the seat tie the runners together. */
    for (int k = 0; k < 2; k++) {
        double z = k ? zf - 0.02 : zb + 0.02;
        double a[3] = {-x, y - r, z}, b[3] = {x, y - r, z};
        sp_prim_rod(&g->prim, sp_xform_identity(), a, b, r, r, SEG_THIN);
    }
    if (with_arms) {
        sp_gen_use(g, ARM);
        double ha = sp_gen_uni(g, 0.18, 0.24);
        for (int side = -1; side <= 1; side += 2) {
            double xa = side * (x + sp_gen_uni(g, 0.0, 0.02));
            double pts[4 * 3] = {xa, y,          zb + 0.06, xa, s->hs + ha, zb + 0.04,
                                 xa, s->hs + ha, zf - 0.02, xa, y,          zf - 0.06};
            double path[3 * 64];
            int n = sp_gen_round_path(pts, 4, 0.05, 5, path, 64);
            if (n > 0)
                sp_prim_tube(&g->prim, sp_xform_identity(), path, n, r, SEG_THIN);
            if (sp_gen_chance(g, 0.6))
                sp_gen_block(g, xa - 0.025, s->hs + ha, zb + 0.1, xa + 0.025, s->hs + ha + 0.02,
                             zf - 0.05, 0.008);
        }
    }
}

static void build(sp_gen_ctx *g, int style)
{
    int swivel = style == SWIVEL || style == SWIVEL_ARMS;
    if (style == STOOL3) {
        stool(g);
        return;
    }
    seat_dims s;
    s.hs = swivel ? sp_gen_mid(g, 0.44, 0.54) : sp_gen_mid(g, 0.41, 0.49);
    s.w = sp_gen_mid(g, 0.40, swivel ? 0.54 : 0.52);
    s.d = sp_gen_mid(g, 0.38, 0.52);
    int cushion = swivel || sp_gen_chance(g, 0.3);
    s.t = cushion ? sp_gen_uni(g, 0.05, 0.1) : sp_gen_uni(g, 0.02, 0.045);
    seat_board(g, &s, cushion);
    double bh = sp_gen_mid(g, 0.32, swivel ? 0.62 : 0.52);
    double tilt = sp_gen_uni(g, 0.04, 0.26);
    if (swivel) {
        /* The back floats above the seat on a spine from under the seat's rear. */
        double gap = sp_gen_uni(g, 0.02, 0.1), bw = s.w * sp_gen_uni(g, 0.85, 1.02);
        seat_dims raised = s;
        raised.hs = s.hs + gap;
        back(g, &raised, bw, bh, tilt, 1);
        sp_gen_use(g, BACK);
        double zb = -s.d / 2 + 0.02;
        double pts[3 * 3] = {0, s.hs - s.t - 0.02, -0.05,
                             0, s.hs - s.t - 0.02, zb - 0.02,
                             0, raised.hs + 0.15,  zb - 0.02 - 0.15 * tan(tilt)};
        double path[3 * 32];
        int n = sp_gen_round_path(pts, 3, 0.05, 4, path, 32);
        if (n > 0)
            sp_prim_tube(&g->prim, sp_xform_identity(), path, n, 0.015, SEG_THIN);
        swivel_base(g, &s);
        if (style == SWIVEL_ARMS)
            arms(g, &s, sp_gen_uni(g, 0.18, 0.26), 1);
        return;
    }
    if (style == SLED || style == SLED_ARMS) {
        back(g, &s, s.w * sp_gen_uni(g, 0.9, 1.0), bh, tilt, 0);
        sled(g, &s, style == SLED_ARMS);
        return;
    }
    back(g, &s, s.w * sp_gen_uni(g, 0.88, 1.0), bh, tilt * 0.8, 0);
    four_legs(g, &s);
    if (style == ARMS)
        arms(g, &s, sp_gen_uni(g, 0.18, 0.26), 0);
}

const sp_gen_family sp_gen_chair = {
    .name = "chair",
    .labels = labels,
    .n_labels = 4,
    .styles = styles,
    .n_styles = (int)(sizeof styles / sizeof styles[0]),
    .build = build,
};
