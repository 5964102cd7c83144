/* unknown.c - objects of no family (issue 13): shipping boxes, drink cartons, bottles and
 * open shelves, for measuring whether a parse says "none" when nothing the models know fits.
 * They never enter the models: the family is not counted by sp_gen_family_count (gen.c
 * keeps it apart), so the default collection, buildmodels, makescans and training never see
 * it; `scanparse-gen --families unknown` writes them on request. One label, "object". */
#include <math.h>

#include "family.h"

static const char *const labels[] = {"object"};

enum { BOX, CARTON, BOTTLE, SHELF };
static const sp_gen_style styles[] = {
    {"box", "", 0, 0.25, "a closed shipping box, a little rounded"},
    {"carton", "", 0, 0.25, "a drink carton: a tall square prism with a gable top"},
    {"bottle", "", 0, 0.25, "a bottle: body, shoulder, neck and cap turned on a lathe"},
    {"shelf", "", 0, 0.25, "an open shelf unit: two sides and three to six boards, no back"},
};

static void build(sp_gen_ctx *g, int style)
{
    sp_gen_use(g, 0);
    sp_xform id = sp_xform_identity();
    switch (style) {
    case BOX: {
        double w = sp_gen_uni(g, 0.2, 0.7), h = sp_gen_uni(g, 0.15, 0.5), d = sp_gen_uni(g, 0.2, 0.6);
        sp_prim_box(&g->prim, sp_xform_translate(0, h / 2, 0), w, h, d, 0.005, 1);
        break;
    }
    case CARTON: {
        double s = sp_gen_uni(g, 0.06, 0.1), h = sp_gen_uni(g, 0.15, 0.26), gable = 0.3 * s;
        sp_prim_box(&g->prim, sp_xform_translate(0, h / 2, 0), s, h, s, 0.002, 1);
        /* the gable: a triangle across x, extruded along z, then the seam on top */
        double tri[6] = {-s / 2, h, s / 2, h, 0, h + gable};
        sp_prim_extrude(&g->prim, sp_xform_translate(0, 0, -s / 2), tri, 3, s);
        sp_prim_box(&g->prim, sp_xform_translate(0, h + gable + 0.008, 0), 0.004, 0.016, s, 0, 1);
        break;
    }
    case BOTTLE: {
        double r = sp_gen_uni(g, 0.03, 0.05), h = sp_gen_uni(g, 0.18, 0.32);
        double neck = sp_gen_uni(g, 0.3, 0.45) * r, shoulder = h * sp_gen_uni(g, 0.6, 0.72);
        double ry[] = {0, 0, r, 0, r, shoulder, neck, shoulder + 0.6 * r + 0.02, neck, h * 0.95,
                       neck * 1.15, h * 0.95, neck * 1.15, h, 0, h};
        sp_prim_lathe(&g->prim, id, ry, 8, SEG_ROUND);
        break;
    }
    default: {
        double w = sp_gen_uni(g, 0.5, 1.2), h = sp_gen_uni(g, 0.8, 2.0), d = sp_gen_uni(g, 0.25, 0.4);
        double t = 0.018;
        int boards = sp_gen_int(g, 3, 6);
        for (int side = -1; side <= 1; side += 2)
            sp_prim_box(&g->prim, sp_xform_translate(side * (w - t) / 2, h / 2, 0), t, h, d, 0, 1);
        for (int b = 0; b < boards; b++) {
            double y = t / 2 + (h - t) * b / (boards - 1);
            sp_prim_box(&g->prim, sp_xform_translate(0, y, 0), w - 2 * t, t, d, 0, 1);
        }
        break;
    }
    }
}

const sp_gen_family sp_gen_unknown = {
    .name = "unknown",
    .labels = labels,
    .n_labels = 1,
    .styles = styles,
    .n_styles = 4,
    .build = build,
};
