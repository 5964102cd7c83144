#include "energy.h"

#include <math.h>

sp_energy_config sp_energy_default_config(void)
{
    sp_energy_config c = {.proj = 1.0f, .bbox = 0.03f, .min = 0.05f, .disent = 0.4f,
                          .bbox_mode = SP_BBOX_SYMDIFF, .mirror = 1.0f};
    return c;
}

sp_energy_config sp_energy_paper_config(void)
{
    sp_energy_config c = {.proj = 0.3f, .bbox = 1.0f, .min = 0.8f, .disent = 0.4f,
                          .bbox_mode = SP_BBOX_VOLDIFF, .mirror = 0.0f};
    return c;
}

/* One box against all points: m2[i] = min(m2[i], d(p_i, box)^2), or = when first.
 * The squared distance to the surface is |max(q, 0)|^2 + min(max_k q_k, 0)^2 with
 * q = |p - c| - h: outside only the first part is non-zero, inside only the second (the
 * depth to the nearest face). Keeping squares defers the square root to once per point. */
__attribute__((target_clones("avx512f", "avx2", "default")))
static void box_pass(const sp_box *b, const float *restrict x, const float *restrict y,
                     const float *restrict z, size_t n, float *restrict m2, int first)
{
    const float cx = b->c[0], cy = b->c[1], cz = b->c[2];
    const float hx = 0.5f * b->s[0], hy = 0.5f * b->s[1], hz = 0.5f * b->s[2];
    for (size_t i = 0; i < n; i++) {
        float qx = fabsf(x[i] - cx) - hx;
        float qy = fabsf(y[i] - cy) - hy;
        float qz = fabsf(z[i] - cz) - hz;
        float ox = qx > 0.0f ? qx : 0.0f;
        float oy = qy > 0.0f ? qy : 0.0f;
        float oz = qz > 0.0f ? qz : 0.0f;
        float qm = qx > qy ? qx : qy;
        qm = qm > qz ? qm : qz;
        float in = qm < 0.0f ? qm : 0.0f;
        float d2 = ox * ox + oy * oy + oz * oz + in * in;
        m2[i] = first ? d2 : (d2 < m2[i] ? d2 : m2[i]);
    }
}

__attribute__((target_clones("avx512f", "avx2", "default")))
static float mean_sqrt(const float *restrict m2, size_t n)
{
    float sum = 0.0f;
    for (size_t i = 0; i < n; i++)
        sum += sqrtf(m2[i]);
    return sum / (float)n;
}

float sp_energy_projection(const sp_box *boxes, int n_boxes, const sp_points *pts,
                           float *scratch)
{
    if (pts->n == 0 || n_boxes <= 0)
        return 0.0f;
    for (int j = 0; j < n_boxes; j++)
        box_pass(&boxes[j], pts->x, pts->y, pts->z, pts->n, scratch, j == 0);
    return mean_sqrt(scratch, pts->n);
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
static float mirrored_projection(const sp_box *boxes, int n_boxes, const sp_points *pts,
                                 float mirror_x, float *scratch)
{
    sp_box m[SP_ENERGY_MAX_MIRROR_BOXES];
    for (int j = 0; j < n_boxes; j++) {
        m[j] = boxes[j];
        m[j].c[0] = 2.0f * mirror_x - m[j].c[0];
    }
    return sp_energy_projection(m, n_boxes, pts, scratch);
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
    float proj = sp_energy_projection(boxes, n_boxes, pts, scratch);
    if (mirrored)
        proj = (proj + cfg->mirror * mirrored_projection(boxes, n_boxes, pts, mirror_x, scratch)) /
               (1.0f + cfg->mirror);
    out->proj = proj / d;
    out->bbox = bbox_term(boxes, n_boxes, scan_bounds, cfg->bbox_mode) / d3;
    out->min = vol / d3;
    out->disent = overlap_term(boxes, n_boxes) / d3;
    out->total = cfg->proj * out->proj + cfg->bbox * out->bbox + cfg->min * out->min +
                 cfg->disent * out->disent;
}
