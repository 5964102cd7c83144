#include "geometry.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "orderstats.h"
#include "rng.h"

static float half(const sp_box *b, int k) { return 0.5f * b->s[k]; }

float sp_box_surface_distance(const sp_box *b, const float p[3])
{
    /* q > 0 on an axis: outside along it by q; all q <= 0: inside, nearest face at -max q. */
    float out2 = 0.0f, qmax = -INFINITY;
    for (int k = 0; k < 3; k++) {
        float q = fabsf(p[k] - b->c[k]) - half(b, k);
        if (q > 0.0f)
            out2 += q * q;
        if (q > qmax)
            qmax = q;
    }
    return qmax > 0.0f ? sqrtf(out2) : -qmax;
}

float sp_box_solid_distance(const sp_box *b, const float p[3])
{
    float out2 = 0.0f;
    for (int k = 0; k < 3; k++) {
        float q = fabsf(p[k] - b->c[k]) - half(b, k);
        if (q > 0.0f)
            out2 += q * q;
    }
    return sqrtf(out2);
}

float sp_box_volume(const sp_box *b)
{
    if (b->s[0] <= 0.0f || b->s[1] <= 0.0f || b->s[2] <= 0.0f)
        return 0.0f;
    return b->s[0] * b->s[1] * b->s[2];
}

float sp_box_intersection_volume(const sp_box *a, const sp_box *b)
{
    float v = 1.0f;
    for (int k = 0; k < 3; k++) {
        float lo = fmaxf(a->c[k] - half(a, k), b->c[k] - half(b, k));
        float hi = fminf(a->c[k] + half(a, k), b->c[k] + half(b, k));
        if (hi <= lo)
            return 0.0f;
        v *= hi - lo;
    }
    return v;
}

sp_bounds sp_box_bounds(const sp_box *b)
{
    sp_bounds r;
    for (int k = 0; k < 3; k++) {
        r.lo[k] = b->c[k] - half(b, k);
        r.hi[k] = b->c[k] + half(b, k);
    }
    return r;
}

sp_box sp_bounds_box(const sp_bounds *r)
{
    sp_box b;
    for (int k = 0; k < 3; k++) {
        b.c[k] = 0.5f * (r->lo[k] + r->hi[k]);
        b.s[k] = r->hi[k] - r->lo[k];
    }
    return b;
}

sp_bounds sp_bounds_empty(void)
{
    sp_bounds r;
    for (int k = 0; k < 3; k++) {
        r.lo[k] = INFINITY;
        r.hi[k] = -INFINITY;
    }
    return r;
}

/* Comparisons rather than fminf/fmaxf: those are library calls here (IEEE NaN rules keep
 * gcc from inlining them without -ffinite-math-only) on the hottest loop of a frame search,
 * and a NaN coordinate is ignored the same way by both (the comparison is false). */
void sp_bounds_extend_point(sp_bounds *r, const float p[3])
{
    for (int k = 0; k < 3; k++) {
        r->lo[k] = p[k] < r->lo[k] ? p[k] : r->lo[k];
        r->hi[k] = p[k] > r->hi[k] ? p[k] : r->hi[k];
    }
}

void sp_bounds_extend_box(sp_bounds *r, const sp_box *b)
{
    sp_bounds e = sp_box_bounds(b);
    sp_bounds_extend_point(r, e.lo);
    sp_bounds_extend_point(r, e.hi);
}

int sp_bounds_is_empty(const sp_bounds *r)
{
    return !(r->lo[0] <= r->hi[0] && r->lo[1] <= r->hi[1] && r->lo[2] <= r->hi[2]);
}

float sp_bounds_volume(const sp_bounds *r)
{
    if (sp_bounds_is_empty(r))
        return 0.0f;
    return (r->hi[0] - r->lo[0]) * (r->hi[1] - r->lo[1]) * (r->hi[2] - r->lo[2]);
}

float sp_bounds_diagonal(const sp_bounds *r)
{
    if (sp_bounds_is_empty(r))
        return 0.0f;
    float d2 = 0.0f;
    for (int k = 0; k < 3; k++)
        d2 += (r->hi[k] - r->lo[k]) * (r->hi[k] - r->lo[k]);
    return sqrtf(d2);
}

sp_bounds sp_bounds_of_points(const float *xyz, size_t n)
{
    sp_bounds r = sp_bounds_empty();
    for (size_t i = 0; i < n; i++)
        sp_bounds_extend_point(&r, xyz + 3 * i);
    return r;
}

sp_bounds sp_bounds_of_boxes(const sp_box *boxes, size_t n)
{
    sp_bounds r = sp_bounds_empty();
    for (size_t i = 0; i < n; i++)
        if (sp_box_volume(&boxes[i]) > 0.0f)
            sp_bounds_extend_box(&r, &boxes[i]);
    return r;
}

/* Sorted, de-duplicated slab coordinates of all boxes along one axis; returns the count. */
static size_t slab_edges(const sp_box *const *sets, const size_t *counts, int n_sets, int k,
                         double *edges)
{
    size_t m = 0;
    for (int s = 0; s < n_sets; s++)
        for (size_t i = 0; i < counts[s]; i++) {
            const sp_box *b = &sets[s][i];
            if (sp_box_volume(b) <= 0.0f)
                continue;
            edges[m++] = (double)b->c[k] - 0.5 * b->s[k];
            edges[m++] = (double)b->c[k] + 0.5 * b->s[k];
        }
    sp_sort_doubles(edges, m);
    size_t u = 0;
    for (size_t i = 0; i < m; i++)
        if (u == 0 || edges[i] != edges[u - 1])
            edges[u++] = edges[i];
    return u;
}

static int cell_inside(const sp_box *boxes, size_t n, const double p[3])
{
    for (size_t i = 0; i < n; i++) {
        const sp_box *b = &boxes[i];
        if (sp_box_volume(b) <= 0.0f)
            continue;
        if (fabs(p[0] - b->c[0]) < 0.5 * b->s[0] && fabs(p[1] - b->c[1]) < 0.5 * b->s[1] &&
            fabs(p[2] - b->c[2]) < 0.5 * b->s[2])
            return 1;
    }
    return 0;
}

/* Volumes of union(a), union(b) and their intersection over one shared grid of cells. */
static int union_volumes(const sp_box *a, size_t na, const sp_box *b, size_t nb, double *va,
                         double *vb, double *vab)
{
    const sp_box *sets[2] = {a, b};
    size_t counts[2] = {na, nb};
    size_t cap = 2 * (na + nb) + 1;
    double *e[3] = {NULL, NULL, NULL};
    size_t m[3];
    int rc = -1;
    for (int k = 0; k < 3; k++) {
        e[k] = malloc(cap * sizeof(double));
        if (!e[k])
            goto done;
        m[k] = slab_edges(sets, counts, 2, k, e[k]);
    }
    *va = *vb = *vab = 0.0;
    for (size_t i = 0; i + 1 < m[0]; i++)
        for (size_t j = 0; j + 1 < m[1]; j++)
            for (size_t l = 0; l + 1 < m[2]; l++) {
                double p[3] = {0.5 * (e[0][i] + e[0][i + 1]), 0.5 * (e[1][j] + e[1][j + 1]),
                               0.5 * (e[2][l] + e[2][l + 1])};
                double vol = (e[0][i + 1] - e[0][i]) * (e[1][j + 1] - e[1][j]) *
                             (e[2][l + 1] - e[2][l]);
                int in_a = cell_inside(a, na, p), in_b = cell_inside(b, nb, p);
                *va += in_a ? vol : 0.0;
                *vb += in_b ? vol : 0.0;
                *vab += (in_a && in_b) ? vol : 0.0;
            }
    rc = 0;
done:
    for (int k = 0; k < 3; k++)
        free(e[k]);
    return rc;
}

double sp_boxes_union_volume(const sp_box *boxes, size_t n)
{
    double va, vb, vab;
    if (union_volumes(boxes, n, NULL, 0, &va, &vb, &vab) != 0)
        return -1.0;
    return va;
}

double sp_boxes_iou(const sp_box *a, size_t na, const sp_box *b, size_t nb)
{
    double va, vb, vab;
    if (union_volumes(a, na, b, nb, &va, &vb, &vab) != 0)
        return -1.0;
    double vu = va + vb - vab;
    return vu > 0.0 ? vab / vu : 0.0;
}

static int strictly_inside_other(const sp_box *boxes, size_t n, size_t self, const float p[3])
{
    for (size_t j = 0; j < n; j++) {
        if (j == self || sp_box_volume(&boxes[j]) <= 0.0f)
            continue;
        const sp_box *b = &boxes[j];
        if (fabsf(p[0] - b->c[0]) < 0.5f * b->s[0] && fabsf(p[1] - b->c[1]) < 0.5f * b->s[1] &&
            fabsf(p[2] - b->c[2]) < 0.5f * b->s[2])
            return 1;
    }
    return 0;
}

/* A point on face f (0..5: -x, +x, -y, +y, -z, +z) of b, at uniform (u, v) in the face. */
static void face_point(const sp_box *b, int f, double u, double v, float p[3])
{
    int axis = f / 2, a = (axis + 1) % 3, c = (axis + 2) % 3;
    p[axis] = b->c[axis] + (f % 2 ? 0.5f : -0.5f) * b->s[axis];
    p[a] = b->c[a] + (float)(u - 0.5) * b->s[a];
    p[c] = b->c[c] + (float)(v - 0.5) * b->s[c];
}

size_t sp_boxes_sample_surface(const sp_box *boxes, size_t n, size_t k, unsigned long long seed,
                               float *xyz)
{
    double total = 0.0;
    for (size_t i = 0; i < n; i++)
        if (sp_box_volume(&boxes[i]) > 0.0f)
            total += 2.0 * ((double)boxes[i].s[0] * boxes[i].s[1] +
                            (double)boxes[i].s[1] * boxes[i].s[2] +
                            (double)boxes[i].s[0] * boxes[i].s[2]);
    if (!(total > 0.0))
        return 0;
    sp_rng rng;
    sp_rng_seed(&rng, seed);
    size_t out = 0;
    for (size_t s = 0; s < k; s++) {
        /* Pick a face with probability proportional to its area, then a spot on it. */
        double r = sp_rng_uniform(&rng) * total;
        size_t bi = 0;
        int f = 0;
        for (bi = 0; bi < n; bi++) {
            const sp_box *b = &boxes[bi];
            if (sp_box_volume(b) <= 0.0f)
                continue;
            double area[3] = {(double)b->s[1] * b->s[2], (double)b->s[0] * b->s[2],
                              (double)b->s[0] * b->s[1]};
            for (f = 0; f < 6; f++) {
                r -= area[f / 2];
                if (r <= 0.0)
                    break;
            }
            if (f < 6)
                break;
        }
        if (bi == n) { /* rounding left r a hair above 0: take the last face */
            for (bi = n; bi-- > 0;)
                if (sp_box_volume(&boxes[bi]) > 0.0f)
                    break;
            f = 5;
        }
        double u = sp_rng_uniform(&rng), v = sp_rng_uniform(&rng);
        float *p = xyz + 3 * out;
        face_point(&boxes[bi], f, u, v, p);
        if (!strictly_inside_other(boxes, n, bi, p))
            out++;
    }
    return out;
}

/* --- 4x4 transforms ------------------------------------------------------------------ */

void sp_affine_apply(const float m[16], const float p[3], float out[3])
{
    float q[3];
    for (int r = 0; r < 3; r++)
        q[r] = m[4 * r] * p[0] + m[4 * r + 1] * p[1] + m[4 * r + 2] * p[2] + m[4 * r + 3];
    out[0] = q[0];
    out[1] = q[1];
    out[2] = q[2];
}

void sp_affine_apply_points(const float m[16], const float *xyz, size_t n, float *out)
{
    for (size_t i = 0; i < n; i++)
        sp_affine_apply(m, xyz + 3 * i, out + 3 * i);
}

void sp_affine_mul(const float a[16], const float b[16], float out[16])
{
    float c[16];
    for (int r = 0; r < 4; r++)
        for (int k = 0; k < 4; k++)
            c[4 * r + k] = a[4 * r] * b[k] + a[4 * r + 1] * b[4 + k] + a[4 * r + 2] * b[8 + k] +
                           a[4 * r + 3] * b[12 + k];
    for (int i = 0; i < 16; i++)
        out[i] = c[i];
}

int sp_affine_invert(const float m[16], float out[16])
{
    double a = m[0], b = m[1], c = m[2], d = m[4], e = m[5], f = m[6], g = m[8], h = m[9],
           k = m[10];
    double det = a * (e * k - f * h) - b * (d * k - f * g) + c * (d * h - e * g);
    double s = fabs(a) + fabs(b) + fabs(c) + fabs(d) + fabs(e) + fabs(f) + fabs(g) + fabs(h) +
               fabs(k);
    /* Relative to the size, so a uniformly scaled rotation of any scale inverts, while a
     * matrix that flattens space does not. */
    if (!isfinite(det) || !isfinite(s) || s == 0 || fabs(det) <= 1e-9 * s * s * s)
        return -1;
    double r[9] = {(e * k - f * h) / det, (c * h - b * k) / det, (b * f - c * e) / det,
                   (f * g - d * k) / det, (a * k - c * g) / det, (c * d - a * f) / det,
                   (d * h - e * g) / det, (b * g - a * h) / det, (a * e - b * d) / det};
    double t[3];
    for (int row = 0; row < 3; row++) {
        t[row] = 0;
        for (int col = 0; col < 3; col++)
            t[row] -= r[3 * row + col] * m[4 * col + 3];
    }
    for (int row = 0; row < 3; row++) {
        for (int col = 0; col < 3; col++)
            out[4 * row + col] = (float)r[3 * row + col];
        out[4 * row + 3] = (float)t[row];
    }
    out[12] = out[13] = out[14] = 0;
    out[15] = 1;
    return 0;
}
