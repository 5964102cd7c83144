#include "energy.h"

#include <math.h>
#include <string.h>

sp_energy_config sp_energy_default_config(void)
{
    sp_energy_config c = {.proj = 1.0f, .bbox = 0.03f, .min = 0.05f, .disent = 0.4f,
                          .bbox_mode = SP_BBOX_SYMDIFF, .mirror = 1.0f,
                          .isa = SP_ENERGY_ISA_AUTO};
    return c;
}

sp_energy_config sp_energy_paper_config(void)
{
    sp_energy_config c = {.proj = 0.3f, .bbox = 1.0f, .min = 0.8f, .disent = 0.4f,
                          .bbox_mode = SP_BBOX_VOLDIFF, .mirror = 0.0f,
                          .isa = SP_ENERGY_ISA_AUTO};
    return c;
}

/* ---- the projection kernel ----------------------------------------------------------
 *
 * One source, compiled once per instruction set: the bodies below are always inlined into
 * one small function per variant (projection_<isa>), each with its own target attribute,
 * and sp_energy_projection_isa picks one. Explicit variants rather than target_clones, so
 * that a caller can name the variant it wants (the benchmark runs each in turn) and no
 * ifunc resolver runs before main.
 *
 * Written so that gcc vectorises every variant (checked by tools/check-vector on the
 * object code: packed instructions and no branches in the loops): every maximum, minimum
 * and select is a `a > b ? a : b` (KMAX, KMIN) on values that are computed either way, and the file is
 * built with -fno-trapping-math (Makefile), without which gcc will not compute x * x for
 * the lanes where the select discards it and keeps a compare and branch per point and
 * axis (26 cycles per pair instead of about 1). That flag only lets the compiler drop
 * operations whose sole effect is a floating-point exception flag: it changes no value.
 * The file is also built with -ffp-contract=off: no variant fuses a multiply and an add,
 * so the FMA variant rounds exactly as the baseline and the scalar reference do and a fit
 * is bit-identical on every machine (fusing the 3 adds of d2 would save 3 of about 20
 * vector operations per pair, measured in the closing note of issue 14). */

/* Points go through the kernel in blocks of SP_ENERGY_SUM_LANES: a loop of a fixed 16
 * that gcc turns into straight vector code (1 zmm, 2 ymm, 4 xmm or 4 NEON registers a
 * value), with no scalar epilogue; the last n % 16 points go through the same block from
 * a padded copy, so they are vector code too and no variant has a per-point branch. */
enum { BLOCK = SP_ENERGY_SUM_LANES };

/* Maxima and minima. On x86 the select, which is one maxps/minps. On aarch64 the select
 * is a compare, a NaN test and a bit select (gcc keeps its NaN rule), where fmaxf and
 * fminf are one fmaxnm/fminnm each; for the finite coordinates the kernel is given (the
 * readers and the optimiser's bounds see to it) both give the same value, up to the sign
 * of a zero, which the squares drop. */
#if defined(__aarch64__)
#define KMAX(a, b) fmaxf(a, b)
#define KMIN(a, b) fminf(a, b)
#else
#define KMAX(a, b) ((a) > (b) ? (a) : (b))
#define KMIN(a, b) ((a) < (b) ? (a) : (b))
#endif

/* One box against one block: m2[k] = min(m2[k], d(p_k, box)^2), or = when first.
 * The squared distance to the surface is |max(q, 0)|^2 + min(max_k q_k, 0)^2 with
 * q = |p - c| - h: outside only the first part is non-zero, inside only the second (the
 * depth to the nearest face). Keeping squares defers the square root to once per point.
 * Flops per pair (SP_ENERGY_FLOPS_PER_PAIR): 3 + 3 subtractions, 4 multiplies, 3 adds. */
static inline __attribute__((always_inline)) void
box_block(const float c[3], const float h[3], const float *restrict x,
          const float *restrict y, const float *restrict z, float *restrict m2, int first)
{
    for (int k = 0; k < BLOCK; k++) {
        float qx = fabsf(x[k] - c[0]) - h[0];
        float qy = fabsf(y[k] - c[1]) - h[1];
        float qz = fabsf(z[k] - c[2]) - h[2];
        float ox = KMAX(qx, 0.0f);
        float oy = KMAX(qy, 0.0f);
        float oz = KMAX(qz, 0.0f);
        float qm = KMAX(KMAX(qx, qy), qz);
        float in = KMIN(qm, 0.0f);
        float d2 = ox * ox + oy * oy + oz * oz + in * in;
        if (first)                  /* a constant after inlining: no branch in the loop */
            m2[k] = d2;
        else
            m2[k] = KMIN(d2, m2[k]);
    }
}

/* One box against all points. */
static inline __attribute__((always_inline)) void
box_pass(const sp_box *b, const float *restrict x, const float *restrict y,
         const float *restrict z, size_t n, float *restrict m2, int first)
{
    const float c[3] = {b->c[0], b->c[1], b->c[2]};
    const float h[3] = {0.5f * b->s[0], 0.5f * b->s[1], 0.5f * b->s[2]};
    size_t full = n - n % BLOCK;
    for (size_t i = 0; i < full; i += BLOCK)
        box_block(c, h, x + i, y + i, z + i, m2 + i, first);
    if (full < n) {
        /* the tail, padded with copies of its last point (their results are dropped) */
        float tx[BLOCK], ty[BLOCK], tz[BLOCK], tm[BLOCK];
        size_t r = n - full;
        for (size_t k = 0; k < BLOCK; k++) {
            size_t src = full + (k < r ? k : r - 1);
            tx[k] = x[src];
            ty[k] = y[src];
            tz[k] = z[src];
            tm[k] = first ? 0.0f : m2[src];
        }
        box_block(c, h, tx, ty, tz, tm, first);
        memcpy(m2 + full, tm, r * sizeof *tm);
    }
}

/* Mean of sqrt(m2[i]) in the lane order energy.h states (SP_ENERGY_SUM_LANES): lane k
 * sums i = k, k + 16, ...; the padded tail adds sqrt(0) = 0 to the lanes it lacks. */
static inline __attribute__((always_inline)) float mean_sqrt(const float *restrict m2,
                                                             size_t n)
{
    float acc[BLOCK] = {0}, tail[BLOCK] = {0};
    size_t full = n - n % BLOCK;
    for (size_t i = 0; i < full; i += BLOCK)
        for (int k = 0; k < BLOCK; k++)
            acc[k] += sqrtf(m2[i + k]);
    memcpy(tail, m2 + full, (n - full) * sizeof *tail);
    for (int k = 0; k < BLOCK; k++)
        acc[k] += sqrtf(tail[k]);
    /* folded in halves, unrolled so that no loop with branches is left in the variant */
#pragma GCC unroll 4
    for (int w = BLOCK / 2; w >= 1; w /= 2)
#pragma GCC unroll 8
        for (int k = 0; k < w; k++)
            acc[k] += acc[k + w];
    return acc[0] / (float)n;
}

static inline __attribute__((always_inline)) float
projection(const sp_box *boxes, int n_boxes, const sp_points *pts, float *scratch)
{
    box_pass(&boxes[0], pts->x, pts->y, pts->z, pts->n, scratch, 1);
    for (int j = 1; j < n_boxes; j++)
        box_pass(&boxes[j], pts->x, pts->y, pts->z, pts->n, scratch, 0);
    return mean_sqrt(scratch, pts->n);
}

/* The variants: noinline, so that each keeps its own symbol for tools/check-vector. */
#define SP_VARIANT(name, attrs)                                                              \
    __attribute__((noinline)) attrs static float projection_##name(                          \
        const sp_box *boxes, int n_boxes, const sp_points *pts, float *scratch)              \
    {                                                                                        \
        return projection(boxes, n_boxes, pts, scratch);                                     \
    }

#if defined(__x86_64__)
SP_VARIANT(baseline, )
SP_VARIANT(avx2, __attribute__((target("arch=x86-64-v3"))))
/* gcc's x86-64-v4 tuning prefers 256-bit vectors; the kernel has no shuffles or
 * gathers to fear from 512 bits, and 512 bits is twice the work per instruction. */
SP_VARIANT(avx512, __attribute__((target("arch=x86-64-v4,prefer-vector-width=512"))))
#elif defined(__aarch64__)
SP_VARIANT(neon, ) /* Advanced SIMD is part of the aarch64 base: -O3 vectorises to it */
#else
SP_VARIANT(baseline, )
#endif

int sp_energy_isa_supported(sp_energy_isa isa)
{
    switch (isa) {
    case SP_ENERGY_ISA_AUTO:
        return 1;
#if defined(__x86_64__)
    case SP_ENERGY_ISA_BASELINE:
        return 1;
    case SP_ENERGY_ISA_AVX2:    /* libgcc's CPU model, checked against what the OS saves */
        return __builtin_cpu_supports("x86-64-v3") != 0;
    case SP_ENERGY_ISA_AVX512:
        return __builtin_cpu_supports("x86-64-v4") != 0;
#elif defined(__aarch64__)
    case SP_ENERGY_ISA_NEON:
        return 1;
#else
    case SP_ENERGY_ISA_BASELINE:
        return 1;
#endif
    default:
        return 0;
    }
}

sp_energy_isa sp_energy_isa_resolve(sp_energy_isa want)
{
    if (want != SP_ENERGY_ISA_AUTO && sp_energy_isa_supported(want))
        return want;
#if defined(__x86_64__)
    if (sp_energy_isa_supported(SP_ENERGY_ISA_AVX512))
        return SP_ENERGY_ISA_AVX512;
    if (sp_energy_isa_supported(SP_ENERGY_ISA_AVX2))
        return SP_ENERGY_ISA_AVX2;
    return SP_ENERGY_ISA_BASELINE;
#elif defined(__aarch64__)
    return SP_ENERGY_ISA_NEON;
#else
    return SP_ENERGY_ISA_BASELINE;
#endif
}

static const char *const isa_names[SP_ENERGY_ISA_COUNT] = {
    [SP_ENERGY_ISA_AUTO] = "auto",     [SP_ENERGY_ISA_BASELINE] = "baseline",
    [SP_ENERGY_ISA_AVX2] = "avx2",     [SP_ENERGY_ISA_AVX512] = "avx512",
    [SP_ENERGY_ISA_NEON] = "neon",
};

const char *sp_energy_isa_name(sp_energy_isa isa)
{
    return (unsigned)isa < SP_ENERGY_ISA_COUNT ? isa_names[isa] : "?";
}

int sp_energy_isa_parse(const char *name, sp_energy_isa *out)
{
    for (int i = 0; name && i < SP_ENERGY_ISA_COUNT; i++)
        if (!strcmp(name, isa_names[i])) {
            *out = (sp_energy_isa)i;
            return 0;
        }
    return -1;
}

float sp_energy_projection_isa(sp_energy_isa isa, const sp_box *boxes, int n_boxes,
                               const sp_points *pts, float *scratch)
{
    if (pts->n == 0 || n_boxes <= 0)
        return 0.0f;
    switch (sp_energy_isa_resolve(isa)) {
#if defined(__x86_64__)
    case SP_ENERGY_ISA_AVX512:
        return projection_avx512(boxes, n_boxes, pts, scratch);
    case SP_ENERGY_ISA_AVX2:
        return projection_avx2(boxes, n_boxes, pts, scratch);
    default:
        return projection_baseline(boxes, n_boxes, pts, scratch);
#elif defined(__aarch64__)
    default:
        return projection_neon(boxes, n_boxes, pts, scratch);
#else
    default:
        return projection_baseline(boxes, n_boxes, pts, scratch);
#endif
    }
}

float sp_energy_projection(const sp_box *boxes, int n_boxes, const sp_points *pts,
                           float *scratch)
{
    return sp_energy_projection_isa(SP_ENERGY_ISA_AUTO, boxes, n_boxes, pts, scratch);
}

static float bbox_term(const sp_box *boxes, int n_boxes, const sp_bounds *scan, int mode)
{
    sp_bounds tb = sp_bounds_of_boxes(boxes, (size_t)n_boxes);
    float vt = sp_bounds_volume(&tb), vs = sp_bounds_volume(scan);
    if (mode == SP_BBOX_VOLDIFF)
        return fabsf(vt - vs);
    if (sp_bounds_is_empty(&tb))
        return vs;
    sp_box a = sp_bounds_box(&tb), b = sp_bounds_box(scan);
    return vt + vs - 2.0f * sp_box_intersection_volume(&a, &b);
}

static float overlap_term(const sp_box *boxes, int n_boxes)
{
    float sum = 0.0f;
    for (int i = 0; i < n_boxes; i++)
        for (int j = i + 1; j < n_boxes; j++)
            sum += sp_box_intersection_volume(&boxes[i], &boxes[j]);
    return 2.0f * sum; /* ordered pairs, as the paper writes the sum */
}

/* Projection of the mirrored points, as the projection of the points on mirrored boxes. */
static float mirrored_projection(sp_energy_isa isa, const sp_box *boxes, int n_boxes,
                                 const sp_points *pts, float mirror_x, float *scratch)
{
    sp_box m[SP_ENERGY_MAX_MIRROR_BOXES];
    for (int j = 0; j < n_boxes; j++) {
        m[j] = boxes[j];
        m[j].c[0] = 2.0f * mirror_x - m[j].c[0];
    }
    return sp_energy_projection_isa(isa, m, n_boxes, pts, scratch);
}

void sp_energy_eval(const sp_box *boxes, int n_boxes, const sp_points *pts,
                    const sp_bounds *scan_bounds, const sp_energy_config *cfg, float mirror_x,
                    float *scratch, sp_energy_terms *out)
{
    int mirrored = isfinite(mirror_x) && cfg->mirror > 0.0f &&
                   n_boxes <= SP_ENERGY_MAX_MIRROR_BOXES;
    /* The scale comes from the scan as given: bounds grown by the mirror move with the
     * parameters, and a scale that moved would let the optimiser shrink every term. */
    float d = sp_bounds_diagonal(scan_bounds);
    sp_bounds grown;
    if (mirrored) {
        grown = *scan_bounds;
        grown.lo[0] = fminf(scan_bounds->lo[0], 2.0f * mirror_x - scan_bounds->hi[0]);
        grown.hi[0] = fmaxf(scan_bounds->hi[0], 2.0f * mirror_x - scan_bounds->lo[0]);
        scan_bounds = &grown;
    }
    /* A scan with no extent has no scale; 1 keeps the terms finite (callers reject it). */
    if (!(d > 0.0f))
        d = 1.0f;
    float d3 = d * d * d;
    float vol = 0.0f;
    for (int i = 0; i < n_boxes; i++)
        vol += sp_box_volume(&boxes[i]);
    float proj = sp_energy_projection_isa(cfg->isa, boxes, n_boxes, pts, scratch);
    if (mirrored)
        proj = (proj + cfg->mirror * mirrored_projection(cfg->isa, boxes, n_boxes, pts, mirror_x,
                                                         scratch)) /
               (1.0f + cfg->mirror);
    out->proj = proj / d;
    out->bbox = bbox_term(boxes, n_boxes, scan_bounds, cfg->bbox_mode) / d3;
    out->min = vol / d3;
    out->disent = overlap_term(boxes, n_boxes) / d3;
    out->total = cfg->proj * out->proj + cfg->bbox * out->bbox + cfg->min * out->min +
                 cfg->disent * out->disent;
}
