/* family.h - what a family source file of the generator provides, and the shared helpers
 * they build with (random draws, legs, star bases). Internal to tools/gen.
 *
 * A family file defines one sp_gen_family: its labels (families.json order), its styles
 * with their shares and structural types, and a build function that emits one shape of a
 * given style through the context's primitive builder. Build functions may place the
 * shape anywhere; gen.c then puts it on y = 0 and centres it in x and z. They draw every
 * random number from the context's generator, so a shape depends on its seed alone. */
#ifndef SP_GEN_FAMILY_H
#define SP_GEN_FAMILY_H

#include "gen.h"
#include "prim.h"
#include "rng.h"

#define SP_GEN_PI 3.14159265358979323846
#define SP_GEN_MAX_STYLES 32 /* styles of one family */

/* Tessellation: segments around a thin round part, a medium and a large one, and the
 * steps per quarter circle of a rounded box edge. */
enum { SEG_THIN = 10, SEG_MID = 16, SEG_ROUND = 32, SEG_EDGE = 2 };

typedef struct {
    sp_rng *rng;
    sp_prim prim; /* faces go to the shape's mesh with prim.label */
    /* The shape's structural type when a draw inside the style decides it (a desk whose
     * single pedestal came out on the left has the left-handed template's structure); NULL:
     * the style's. Setting it draws nothing, so the meshes do not depend on it. */
    const char *structure;
} sp_gen_ctx;

typedef struct {
    const char *name;
    const char *const *labels;
    int n_labels;
    const sp_gen_style *styles;
    int n_styles;
    void (*build)(sp_gen_ctx *g, int style);
    /* Per style (n_styles entries), the template of a shape drawn the other way round, set
     * as sp_gen_ctx.structure by the build when its draw says so; NULL (the array or an
     * entry) for styles without such a draw. */
    const char *const *mirror_structures;
} sp_gen_family;

extern const sp_gen_family sp_gen_chair, sp_gen_sofa, sp_gen_bench, sp_gen_table, sp_gen_desk,
    sp_gen_dresser, sp_gen_monitor, sp_gen_mug, sp_gen_lamp, sp_gen_airplane;
extern const sp_gen_family sp_gen_unknown; /* no family: never counted (gen.c) */

/* Faces emitted from now on get label slot k (an index into the family's labels, which
 * are registered in the mesh in that order, so the slot is the mesh label index). */
static inline void sp_gen_use(sp_gen_ctx *g, int k)
{
    g->prim.label = k;
}

/* Uniform in [lo, hi). */
static inline double sp_gen_uni(sp_gen_ctx *g, double lo, double hi)
{
    return lo + (hi - lo) * sp_rng_uniform(g->rng);
}

/* In [lo, hi), most often near the middle (the mean of two uniforms): sizes of things
 * made to a standard, such as seat heights, cluster around the usual value. */
static inline double sp_gen_mid(sp_gen_ctx *g, double lo, double hi)
{
    double u = 0.5 * (sp_rng_uniform(g->rng) + sp_rng_uniform(g->rng));
    return lo + (hi - lo) * u;
}

static inline int sp_gen_chance(sp_gen_ctx *g, double p)
{
    return sp_rng_uniform(g->rng) < p;
}

/* An integer in [lo, hi]. */
static inline int sp_gen_int(sp_gen_ctx *g, int lo, int hi)
{
    return lo + (int)sp_rng_below(g->rng, (uint64_t)(hi - lo + 1));
}

/* An index drawn with the given (non-negative, not all zero) weights. */
int sp_gen_pick(sp_gen_ctx *g, const double *w, int n);

/* ---- Shared parts ------------------------------------------------------------------- */

enum { LEG_ROUND, LEG_SQUARE, LEG_TURNED, LEG_KINDS };

/* How a set of legs looks: kind, radius (half-width for square legs) at the top, the
 * bottom's radius as a fraction of it. */
typedef struct {
    int kind;
    double r_top, taper;
} sp_gen_leg_look;

/* Draws a leg look (kinds weighted by w, NULL for equal weights), radius in
 * [r_lo, r_hi). */
sp_gen_leg_look sp_gen_leg_draw(sp_gen_ctx *g, const double *w, double r_lo, double r_hi);

/* One leg from top (under a seat or a top) to bottom (on the floor). */
void sp_gen_leg(sp_gen_ctx *g, const sp_gen_leg_look *look, const double top[3],
                const double bottom[3]);

/* A swivel base: a hub under the column, n spokes reaching radius, each ending in a caster
 * that stands on y = 0; hub top at height y_hub. Faces get the current label. */
void sp_gen_star_base(sp_gen_ctx *g, double cx, double cz, double radius, double y_hub, int n);

/* A box given by its corners (axis-aligned), rounded with radius. */
void sp_gen_block(sp_gen_ctx *g, double x0, double y0, double z0, double x1, double y1, double z1,
                  double radius);

/* A polyline with its corners rounded (radius, steps points per corner): up to max_out
 * points into out; returns the count, or -1 when out is too small. */
int sp_gen_round_path(const double *in, int n, double radius, int steps, double *out, int max_out);

/* A rounded quadrilateral in the XZ plane, centred: back width, front width, depth,
 * corner radius, steps + 1 points per corner. Writes 4 * (steps + 1) (x, z) pairs (4 when
 * r is 0) and returns the count. */
int sp_gen_rounded_rect(double w_back, double w_front, double depth, double r, int steps,
                        double *xz);

/* A profile given in the XZ plane extruded up from y0 to y1 (then placed by xf). */
void sp_gen_slab(sp_gen_ctx *g, sp_xform xf, const double *xz, int n, double y0, double y1);

#endif
