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
 * floats, one pass per box over all points. It is compiled once per instruction set it
 * ships for (sp_energy_isa) from one source, and the widest one the CPU runs is picked at
 * each call (or the one the caller names); every variant gives bit-identical results, the
 * same as the scalar order of operations written in energy.c, so a fit is the same on
 * every machine. */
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

/* The instruction sets the projection kernel is compiled for. AUTO (0, what a zeroed or
 * default config holds) is the widest one the running CPU has. */
typedef enum {
    SP_ENERGY_ISA_AUTO = 0,
    SP_ENERGY_ISA_BASELINE, /* x86-64 (SSE2), or plain C on other architectures */
    SP_ENERGY_ISA_AVX2,     /* x86-64-v3: AVX2, FMA, BMI2 */
    SP_ENERGY_ISA_AVX512,   /* x86-64-v4: AVX-512 F, BW, CD, DQ, VL */
    SP_ENERGY_ISA_NEON,     /* aarch64's Advanced SIMD, part of every aarch64 CPU */
    SP_ENERGY_ISA_COUNT
} sp_energy_isa;

typedef struct {
    float proj, bbox, min, disent; /* weights */
    int bbox_mode;                 /* SP_BBOX_SYMDIFF or SP_BBOX_VOLDIFF */
    float mirror;                  /* weight of the mirrored projection (see sp_energy_eval) */
    sp_energy_isa isa;             /* kernel variant; AUTO unless a benchmark forces one */
} sp_energy_config;

/* 1 when this build has a variant for isa and the running CPU can execute it (AUTO: 1). */
int sp_energy_isa_supported(sp_energy_isa isa);

/* The variant a call asking for want runs: want itself when supported, otherwise (AUTO, an
 * ISA the CPU lacks or this build has no variant of) the widest supported one. */
sp_energy_isa sp_energy_isa_resolve(sp_energy_isa want);

/* "auto", "baseline", "avx2", "avx512", "neon"; "?" for anything else. */
const char *sp_energy_isa_name(sp_energy_isa isa);

/* The inverse of sp_energy_isa_name: 0 and *out set, or -1 for an unknown name. */
int sp_energy_isa_parse(const char *name, sp_energy_isa *out);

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

/* The same with the kernel variant named (resolved by sp_energy_isa_resolve). */
float sp_energy_projection_isa(sp_energy_isa isa, const sp_box *boxes, int n_boxes,
                               const sp_points *pts, float *scratch);

/* The mean of sqrt(m2[i]) is summed in SP_ENERGY_SUM_LANES interleaved partial sums, lane
 * k taking i = k, k + LANES, ... in order, then the lanes added pairwise (0+1, 2+3, ...,
 * then again) and divided by n: the order every variant keeps, so that the sum can be in
 * vector registers and still be the same everywhere. */
#define SP_ENERGY_SUM_LANES 16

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

/* Floating-point operations per point-box pair of the projection kernel, counted as sgemm
 * and an FMA peak count them: multiplies and adds (subtractions) only, never the absolute
 * values, maxima, minima or selects. Per pair (box_pass in energy.c): 3 subtractions of the
 * centre, 3 of the half size, 4 squares and 3 adds of the squared distance: 13. (The once-
 * per-point square root and sum, and the once-per-box half sizes, are not counted.) */
#define SP_ENERGY_FLOPS_PER_PAIR 13

#endif
