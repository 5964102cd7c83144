/* energy.h - the template fitting energy of paper section 3.2.1, normalised (DESIGN.md 4).
 *
 *   E = w_proj E_proj + w_bbox E_bbox + w_min E_min + w_disent E_disent
 *   E_proj   mean over points of min_j d(p, B_j) / D      (d: distance to the box surface)
 *   E_bbox   bounding boxes of template and scan compared, / D^3 (two forms, see below)
 *   E_min    sum of box volumes / D^3
 *   E_disent sum over ordered pairs i != j of Vol(B_i n B_j) / D^3
 * with D the scan's bounding-box diagonal, so weights mean the same for any point count
 * and object size.
 *
 * Owns: nothing (pure functions). Promises: no allocation, no state; the caller passes
 * the scratch the projection term needs, so any number of threads evaluate side by side.
 * The projection kernel is the hot loop of scanparse: points in structure-of-arrays
 * floats, one pass per box over all points, compiled for the widest vector unit found at
 * run time. */
#ifndef SP_ENERGY_H
#define SP_ENERGY_H

#include <stddef.h>

#include "geometry.h"

/* Points as structure of arrays: x[i], y[i], z[i]. */
typedef struct {
    const float *x, *y, *z;
    size_t n;
} sp_points;

enum {
    SP_BBOX_SYMDIFF = 0, /* Vol(A) + Vol(B) - 2 Vol(A n B): also penalises misplacement */
    SP_BBOX_VOLDIFF = 1  /* |Vol(A) - Vol(B)|, the paper's form */
};

typedef struct {
    float proj, bbox, min, disent; /* weights */
    int bbox_mode;                 /* SP_BBOX_SYMDIFF or SP_BBOX_VOLDIFF */
    float mirror;                  /* weight of the mirrored projection (see sp_energy_eval) */
} sp_energy_config;

typedef struct {
    float proj, bbox, min, disent; /* unweighted, normalised term values */
    float total;                   /* weighted sum */
} sp_energy_terms;

/* The defaults scanparse fits with (chosen by measurement, see tests/test_fit.c and the
 * README's notes on the energy). */
sp_energy_config sp_energy_default_config(void);

/* The paper's weights 0.3, 1.0, 0.8, 0.4 with its bounding-box form. */
sp_energy_config sp_energy_paper_config(void);

/* Mean over points of the distance to the nearest box surface (not normalised).
 * scratch holds pts->n floats. Boxes with a non-positive size still count as their
 * (degenerate) surface. */
float sp_energy_projection(const sp_box *boxes, int n_boxes, const sp_points *pts,
                           float *scratch);

/* All four terms and the total. scan_bounds and the points describe the scan.
 *
 * Symmetric completion: when mirror_x is finite and cfg->mirror > 0, the scan is taken to
 * be mirror-symmetric about the plane x = mirror_x (the root box's mid-plane of a
 * left-right symmetric template), so the mirror images of the points must be explained
 * too: E_proj becomes (P + mirror * P_m) / (1 + mirror) with P_m the projection term of
 * the mirrored points, and the scan bounds grow by their mirror image. A scan that misses
 * one side of a chair then still pulls the template out to the chair's full width.
 * P_m is computed against the mirrored boxes, which is the same and needs no copy of
 * the points. Pass NAN to fit without it. Only boxes sets of at most
 * SP_ENERGY_MAX_MIRROR_BOXES are mirrored (templates have at most 32 boxes). */
#define SP_ENERGY_MAX_MIRROR_BOXES 64
void sp_energy_eval(const sp_box *boxes, int n_boxes, const sp_points *pts,
                    const sp_bounds *scan_bounds, const sp_energy_config *cfg, float mirror_x,
                    float *scratch, sp_energy_terms *out);

/* Floating-point operations the projection kernel counts per point-box pair (for the
 * benchmark's GFLOP/s). */
#define SP_ENERGY_FLOPS_PER_PAIR 23

#endif
