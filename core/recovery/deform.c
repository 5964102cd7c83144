#include "deform.h"

#include <math.h>

/* Where box i's affine map sends p. */
static void box_map(const sp_box *a, const sp_box *b, const float p[3], float out[3])
{
    for (int k = 0; k < 3; k++) {
        float ratio = a->s[k] > 0.0f ? b->s[k] / a->s[k] : 1.0f;
        out[k] = b->c[k] + ratio * (p[k] - a->c[k]);
    }
}

static void skin_point(const sp_box *src, const sp_box *dst, int n, float inv_d2s2, float p[3])
{
    double acc[3] = {0, 0, 0}, wsum = 0.0;
    /* Weights relative to the nearest box: exp(-(d^2 - dmin^2)) keeps them in range far from
     * every box, where all exp(-d^2) would underflow to zero. */
    float dmin2 = INFINITY;
    for (int i = 0; i < n; i++) {
        float d = sp_box_solid_distance(&src[i], p);
        dmin2 = fminf(dmin2, d * d);
    }
    for (int i = 0; i < n; i++) {
        float d = sp_box_solid_distance(&src[i], p);
        double w = exp(-(double)(d * d - dmin2) * inv_d2s2);
        float q[3];
        box_map(&src[i], &dst[i], p, q);
        for (int k = 0; k < 3; k++)
            acc[k] += w * q[k];
        wsum += w;
    }
    for (int k = 0; k < 3; k++)
        p[k] = (float)(acc[k] / wsum);
}

/* Scales and shifts points per axis so their bounding box becomes `target`. */
static void fit_bounds(float *xyz, size_t n, const sp_bounds *target)
{
    sp_bounds now = sp_bounds_of_points(xyz, n);
    for (int k = 0; k < 3; k++) {
        float span = now.hi[k] - now.lo[k], want = target->hi[k] - target->lo[k];
        float scale = span > 0.0f ? want / span : 1.0f;
        for (size_t i = 0; i < n; i++)
            xyz[3 * i + k] = target->lo[k] + (xyz[3 * i + k] - now.lo[k]) * scale;
    }
}

void sp_deform_points(const sp_box *src, const sp_box *dst, int n_boxes, float *xyz, size_t n,
                      int global_fit)
{
    if (n_boxes <= 0 || n == 0)
        return;
    sp_bounds sb = sp_bounds_of_boxes(src, (size_t)n_boxes);
    float d = sp_bounds_diagonal(&sb);
    if (!(d > 0.0f))
        d = 1.0f;
    float inv = 1.0f / (d * d * SP_DEFORM_SIGMA * SP_DEFORM_SIGMA);
    /* Where the points' bounding box belongs: the target boxes' box, with the margins the
     * points had around the source boxes scaled along (a mesh whose surface lies a little
     * outside its fitted boxes keeps doing so). */
    sp_bounds want = sp_bounds_empty(), pb = sp_bounds_of_points(xyz, n);
    sp_bounds db = sp_bounds_of_boxes(dst, (size_t)n_boxes);
    for (int k = 0; global_fit && !sp_bounds_is_empty(&db) && k < 3; k++) {
        float ss = sb.hi[k] - sb.lo[k], ds = db.hi[k] - db.lo[k];
        float r = ss > 0.0f ? ds / ss : 1.0f;
        want.lo[k] = db.lo[k] + (pb.lo[k] - sb.lo[k]) * r;
        want.hi[k] = db.hi[k] + (pb.hi[k] - sb.hi[k]) * r;
    }
    for (size_t i = 0; i < n; i++)
        skin_point(src, dst, n_boxes, inv, xyz + 3 * i);
    if (global_fit && !sp_bounds_is_empty(&want))
        fit_bounds(xyz, n, &want);
}
