#include "bvh.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define BINS 16
#define MAX_LEAF 8
#define SAH_DEPTH 56     /* below this depth, split by halving: depth stays under 56 + 32 */
#define STACK_MAX 96
#define BARY_EPS 1e-6f

/* A node's box, and either its first triangle and count (a leaf, count > 0) or its first
 * child (an inner node, count == 0; the second child follows the first). */
typedef struct {
    float lo[3], hi[3];
    uint32_t index;
    uint32_t count;
} node;

/* A triangle as the intersection test wants it: first vertex and the two edges from it. */
typedef struct {
    float v0[3], e1[3], e2[3];
} tri;

struct sp_bvh {
    size_t n_nodes;
    node *nodes;
    size_t n_tris;
    tri *tris;          /* leaf order */
    uint32_t *face;     /* leaf order -> mesh face index */
    int depth;
};

/* Build-time data of one triangle. */
typedef struct {
    float lo[3], hi[3], c[3];
} prim;

typedef struct {
    float lo[3], hi[3];
} box;

static void box_empty(box *b)
{
    for (int k = 0; k < 3; k++) {
        b->lo[k] = INFINITY;
        b->hi[k] = -INFINITY;
    }
}

/* Written as selects rather than conditional stores: gcc makes them minss/maxss, and the
 * build does not stall on mispredicted branches. */
static inline void box_grow(box *b, const float lo[3], const float hi[3])
{
    for (int k = 0; k < 3; k++) {
        b->lo[k] = lo[k] < b->lo[k] ? lo[k] : b->lo[k];
        b->hi[k] = hi[k] > b->hi[k] ? hi[k] : b->hi[k];
    }
}

static float box_area(const box *b)
{
    float dx = b->hi[0] - b->lo[0], dy = b->hi[1] - b->lo[1], dz = b->hi[2] - b->lo[2];
    if (dx < 0 || dy < 0 || dz < 0)
        return 0;
    return dx * dy + dy * dz + dz * dx;
}

/* The bin of centroid coordinate c, clamped in float before the conversion (which would
 * be undefined for values out of int's range; NaN goes to bin 0). */
static inline int bin_of(float c, float lo, float scale)
{
    float f = (c - lo) * scale;
    return f >= BINS - 1 ? BINS - 1 : f > 0 ? (int)f : 0;
}

/* Chooses a split of prims idx[s..e) by binned SAH. Returns 1 with the axis and the bin
 * boundary (prims whose bin < *split go left) when splitting beats a leaf or the range is
 * too large for one, 0 for a leaf. *axis = -1 when the centroids do not spread: then the
 * caller halves the range. */
static int choose_split(const prim *p, const uint32_t *idx, size_t s, size_t e,
                        const box *nb, const box *cb, int *axis, int *split)
{
    size_t n = e - s;
    float best = INFINITY;
    *axis = -1;
    for (int k = 0; k < 3; k++) {
        float ext = cb->hi[k] - cb->lo[k];
        if (!(ext > 0))
            continue;
        float scale = BINS / ext;
        if (!isfinite(scale) || !isfinite(ext))
            continue;   /* too thin or too wide to bin in float: the caller halves */
        box bb[BINS];
        size_t cnt[BINS] = {0};
        for (int i = 0; i < BINS; i++)
            box_empty(&bb[i]);
        for (size_t i = s; i < e; i++) {
            const prim *q = &p[idx[i]];
            int b = bin_of(q->c[k], cb->lo[k], scale);
            cnt[b]++;
            box_grow(&bb[b], q->lo, q->hi);
        }
        /* Right-to-left sweep for the right sides, then left-to-right for the costs. */
        float right_area[BINS];
        size_t right_cnt[BINS];
        box acc;
        box_empty(&acc);
        size_t c = 0;
        for (int i = BINS - 1; i > 0; i--) {
            box_grow(&acc, bb[i].lo, bb[i].hi);
            c += cnt[i];
            right_area[i] = box_area(&acc);
            right_cnt[i] = c;
        }
        box_empty(&acc);
        c = 0;
        for (int i = 1; i < BINS; i++) {
            box_grow(&acc, bb[i - 1].lo, bb[i - 1].hi);
            c += cnt[i - 1];
            if (c == 0 || right_cnt[i] == 0)
                continue;
            float cost = box_area(&acc) * (float)c + right_area[i] * (float)right_cnt[i];
            if (cost < best) {
                best = cost;
                *axis = k;
                *split = i;
            }
        }
    }
    if (*axis < 0)
        return n > MAX_LEAF;
    /* Costs in units of one triangle test, with a traversal step costing one as well. */
    float leaf_cost = (float)n * box_area(nb);
    float split_cost = box_area(nb) + best;
    return n > MAX_LEAF || split_cost < leaf_cost;
}

static void node_set_box(node *nd, const box *b)
{
    memcpy(nd->lo, b->lo, sizeof nd->lo);
    memcpy(nd->hi, b->hi, sizeof nd->hi);
}

sp_bvh *sp_bvh_new(const sp_mesh *m, sp_error *err)
{
    size_t nf = m->n_faces;
    if (nf > UINT32_MAX / 2) {
        sp_fail(err, SP_ELIMIT, "bvh: %zu faces, limit %u", nf, UINT32_MAX / 2);
        return NULL;
    }
    for (size_t i = 0; i < m->n_vertices; i++)
        for (int k = 0; k < 3; k++)
            if (!isfinite(m->v[3 * i + k])) {
                sp_fail(err, SP_EINVAL, "bvh: vertex %zu is not finite", i);
                return NULL;
            }
    for (size_t i = 0; i < 3 * nf; i++)
        if (m->f[i] >= m->n_vertices) {
            sp_fail(err, SP_EINVAL, "bvh: face %zu names vertex %u, mesh has %zu", i / 3,
                    m->f[i], m->n_vertices);
            return NULL;
        }

    sp_bvh *b = calloc(1, sizeof *b);
    prim *p = NULL;
    uint32_t *idx = NULL;
    struct {
        uint32_t node;
        size_t s, e;
        int depth;
    } *stack = NULL;
    if (!b)
        goto nomem;
    size_t cap_nodes = nf ? 2 * nf - 1 : 1;
    b->nodes = malloc(cap_nodes * sizeof *b->nodes);
    b->tris = malloc((nf ? nf : 1) * sizeof *b->tris);
    b->face = malloc((nf ? nf : 1) * sizeof *b->face);
    p = malloc((nf ? nf : 1) * sizeof *p);
    idx = malloc((nf ? nf : 1) * sizeof *idx);
    stack = malloc((SAH_DEPTH + 40) * 2 * sizeof *stack);
    if (!b->nodes || !b->tris || !b->face || !p || !idx || !stack)
        goto nomem;

    box root, croot;
    box_empty(&root);
    box_empty(&croot);
    for (size_t i = 0; i < nf; i++) {
        const float *a = m->v + 3 * m->f[3 * i], *bb = m->v + 3 * m->f[3 * i + 1],
                    *c = m->v + 3 * m->f[3 * i + 2];
        for (int k = 0; k < 3; k++) {
            p[i].lo[k] = fminf(a[k], fminf(bb[k], c[k]));
            p[i].hi[k] = fmaxf(a[k], fmaxf(bb[k], c[k]));
            p[i].c[k] = 0.5f * (p[i].lo[k] + p[i].hi[k]);
        }
        box_grow(&root, p[i].lo, p[i].hi);
        box_grow(&croot, p[i].c, p[i].c);
        idx[i] = (uint32_t)i;
    }
    b->n_nodes = 1;
    node_set_box(&b->nodes[0], &root);
    b->nodes[0].index = 0;
    b->nodes[0].count = (uint32_t)nf;
    if (nf == 0)
        goto done;

    /* Depth-first: the stack holds ranges still to be split; each level pushes at most
     * one range (the second child) while the loop goes on with the first, so the stack
     * never holds more entries than the tree is deep. */
    size_t top = 0;
    stack[top].node = 0;
    stack[top].s = 0;
    stack[top].e = nf;
    stack[top].depth = 0;
    top++;
    while (top) {
        top--;
        uint32_t ni = stack[top].node;
        size_t s = stack[top].s, e = stack[top].e;
        int depth = stack[top].depth;
        for (;;) {
            if (depth > b->depth)
                b->depth = depth;
            box nb, cb;
            box_empty(&nb);
            box_empty(&cb);
            for (size_t i = s; i < e; i++) {
                box_grow(&nb, p[idx[i]].lo, p[idx[i]].hi);
                box_grow(&cb, p[idx[i]].c, p[idx[i]].c);
            }
            node *nd = &b->nodes[ni];
            node_set_box(nd, &nb);
            size_t n = e - s, mid;
            if (n <= 2) {
                nd->index = (uint32_t)s;
                nd->count = (uint32_t)n;
                break;
            }
            int axis = -1, split = 0;
            if (depth < SAH_DEPTH) {
                if (!choose_split(p, idx, s, e, &nb, &cb, &axis, &split)) {
                    nd->index = (uint32_t)s;
                    nd->count = (uint32_t)n;
                    break;
                }
            } else if (n <= MAX_LEAF) {
                nd->index = (uint32_t)s;
                nd->count = (uint32_t)n;
                break;
            }
            if (axis >= 0) {
                float scale = BINS / (cb.hi[axis] - cb.lo[axis]);
                size_t i = s, j = e;
                while (i < j) {
                    if (bin_of(p[idx[i]].c[axis], cb.lo[axis], scale) < split) {
                        i++;
                    } else {
                        j--;
                        uint32_t t = idx[i];
                        idx[i] = idx[j];
                        idx[j] = t;
                    }
                }
                mid = i;
                if (mid == s || mid == e)   /* cannot happen with both sides counted, */
                    mid = s + n / 2;        /* but rounding is not worth trusting */
            } else {
                mid = s + n / 2;
            }
            uint32_t left = (uint32_t)b->n_nodes;
            b->n_nodes += 2;
            nd->index = left;
            nd->count = 0;
            stack[top].node = left + 1;
            stack[top].s = mid;
            stack[top].e = e;
            stack[top].depth = depth + 1;
            top++;
            ni = left;
            e = mid;
            depth++;
        }
    }

done:
    b->n_tris = nf;
    for (size_t i = 0; i < nf; i++) {
        uint32_t fi = idx[i];
        const float *a = m->v + 3 * m->f[3 * fi], *bb = m->v + 3 * m->f[3 * fi + 1],
                    *c = m->v + 3 * m->f[3 * fi + 2];
        for (int k = 0; k < 3; k++) {
            b->tris[i].v0[k] = a[k];
            b->tris[i].e1[k] = bb[k] - a[k];
            b->tris[i].e2[k] = c[k] - a[k];
        }
        b->face[i] = fi;
    }
    free(p);
    free(idx);
    free(stack);
    return b;

nomem:
    free(p);
    free(idx);
    free(stack);
    sp_bvh_destroy(&b);
    sp_fail(err, SP_ENOMEM, "bvh: no memory for %zu faces", nf);
    return NULL;
}

void sp_bvh_destroy(sp_bvh **self)
{
    if (!self || !*self)
        return;
    free((*self)->nodes);
    free((*self)->tris);
    free((*self)->face);
    free(*self);
    *self = NULL;
}

static inline void cross3(const float a[3], const float b[3], float out[3])
{
    out[0] = a[1] * b[2] - a[2] * b[1];
    out[1] = a[2] * b[0] - a[0] * b[2];
    out[2] = a[0] * b[1] - a[1] * b[0];
}

static inline float dot3(const float a[3], const float b[3])
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

/* Moller-Trumbore on the stored first vertex and edges. */
static inline int hit_tri(const tri *tr, const float o[3], const float d[3], float t_min,
                          float t_max, float *t, float *u, float *v)
{
    float pv[3], s[3], q[3];
    cross3(d, tr->e2, pv);
    float det = dot3(tr->e1, pv);
    /* Parallel rays, and degenerate faces, give det == 0 up to rounding; the barycentric
     * tests below reject what rounding lets through (u and v come out huge). */
    if (fabsf(det) < 1e-30f)
        return 0;
    float inv = 1.0f / det;
    s[0] = o[0] - tr->v0[0];
    s[1] = o[1] - tr->v0[1];
    s[2] = o[2] - tr->v0[2];
    float uu = dot3(s, pv) * inv;
    if (!(uu >= -BARY_EPS && uu <= 1.0f + BARY_EPS))
        return 0;
    cross3(s, tr->e1, q);
    float vv = dot3(d, q) * inv;
    if (!(vv >= -BARY_EPS && uu + vv <= 1.0f + BARY_EPS))
        return 0;
    float tt = dot3(tr->e2, q) * inv;
    if (!(tt > t_min && tt < t_max))
        return 0;
    *t = tt;
    *u = uu;
    *v = vv;
    return 1;
}

int sp_ray_triangle(const float origin[3], const float dir[3], const float a[3],
                    const float b[3], const float c[3], float t_min, float t_max, float *t,
                    float *u, float *v)
{
    tri tr;
    for (int k = 0; k < 3; k++) {
        tr.v0[k] = a[k];
        tr.e1[k] = b[k] - a[k];
        tr.e2[k] = c[k] - a[k];
    }
    return hit_tri(&tr, origin, dir, t_min, t_max, t, u, v);
}

/* Slab test: the entry parameter of the ray into the node's box when it enters before
 * t_max and leaves after t_min, else INFINITY. inv holds 1/dir, infinite where dir is 0:
 * then a slab the origin lies outside gives two infinities of one sign (a miss), and an
 * origin inside gives infinities of both signs, or NaN (0 * inf) when it lies on the
 * slab's boundary, which the comparisons below ignore (the slab does not limit the ray). */
static inline float enter_box(const node *nd, const float o[3], const float inv[3],
                              float t_min, float t_max)
{
    float t0 = t_min, t1 = t_max;
    for (int k = 0; k < 3; k++) {
        float a = (nd->lo[k] - o[k]) * inv[k];
        float b = (nd->hi[k] - o[k]) * inv[k];
        if (a > b) {
            float x = a;
            a = b;
            b = x;
        }
        t0 = a > t0 ? a : t0;
        t1 = b < t1 ? b : t1;
    }
    return t0 <= t1 ? t0 : INFINITY;
}

int sp_bvh_intersect(const sp_bvh *b, const float origin[3], const float dir[3], float t_min,
                     float t_max, sp_bvh_hit *hit)
{
    if (b->n_tris == 0)
        return 0;
    float inv[3];
    for (int k = 0; k < 3; k++)
        inv[k] = dir[k] == 0 ? copysignf(INFINITY, dir[k]) : 1.0f / dir[k];
    float best = t_max, bu = 0, bv = 0;
    uint32_t bface = 0;
    int found = 0;
    uint32_t stack[STACK_MAX];
    int top = 0;
    if (enter_box(&b->nodes[0], origin, inv, t_min, best) == INFINITY)
        return 0;
    stack[top++] = 0;
    while (top) {
        const node *nd = &b->nodes[stack[--top]];
        /* The entry test is repeated: a closer hit may have been found since the push. */
        if (enter_box(nd, origin, inv, t_min, best) == INFINITY)
            continue;
        if (nd->count) {
            for (uint32_t i = nd->index; i < nd->index + nd->count; i++) {
                float t, u, v;
                if (hit_tri(&b->tris[i], origin, dir, t_min, best, &t, &u, &v)) {
                    best = t;
                    bu = u;
                    bv = v;
                    bface = b->face[i];
                    found = 1;
                }
            }
            continue;
        }
        uint32_t l = nd->index, r = l + 1;
        float tl = enter_box(&b->nodes[l], origin, inv, t_min, best);
        float tr = enter_box(&b->nodes[r], origin, inv, t_min, best);
        /* Push the farther child first so that the nearer one is visited next. */
        if (tl > tr) {
            float x = tl;
            tl = tr;
            tr = x;
            uint32_t y = l;
            l = r;
            r = y;
        }
        if (tr != INFINITY)
            stack[top++] = r;
        if (tl != INFINITY)
            stack[top++] = l;
    }
    if (!found)
        return 0;
    hit->t = best;
    hit->u = bu;
    hit->v = bv;
    hit->face = bface;
    return 1;
}

size_t sp_bvh_face_count(const sp_bvh *b)
{
    return b->n_tris;
}

size_t sp_bvh_node_count(const sp_bvh *b)
{
    return b->n_nodes;
}

int sp_bvh_depth(const sp_bvh *b)
{
    return b->depth;
}

sp_bounds sp_bvh_bounds(const sp_bvh *b)
{
    if (b->n_tris == 0)
        return sp_bounds_empty();
    sp_bounds r;
    memcpy(r.lo, b->nodes[0].lo, sizeof r.lo);
    memcpy(r.hi, b->nodes[0].hi, sizeof r.hi);
    return r;
}

/* Squared distance from p to a node's box (0 inside). */
static inline float box_dist2(const node *nd, const float p[3])
{
    float d2 = 0;
    for (int k = 0; k < 3; k++) {
        float lo = nd->lo[k] - p[k], hi = p[k] - nd->hi[k];
        float d = lo > hi ? lo : hi;
        d = d > 0 ? d : 0;
        d2 += d * d;
    }
    return d2;
}

/* Squared distance from p to a triangle given as v0 and edges e1, e2: the closest point by
 * the triangle's Voronoi regions (vertex, edge or face), after Ericson, Real-Time Collision
 * Detection 5.1.5, written here for the edge form. */
static float tri_dist2(const tri *t, const float p[3])
{
    const float *a = t->v0, *ab = t->e1, *ac = t->e2;
    float ap[3] = {p[0] - a[0], p[1] - a[1], p[2] - a[2]};
    float d1 = dot3(ab, ap), d2 = dot3(ac, ap);
    float s = 0, u = 0; /* closest point a + s ab + u ac */
    if (d1 <= 0 && d2 <= 0)
        goto found;                                   /* vertex a */
    float bp[3] = {ap[0] - ab[0], ap[1] - ab[1], ap[2] - ab[2]};
    float d3 = dot3(ab, bp), d4 = dot3(ac, bp);
    if (d3 >= 0 && d4 <= d3) {
        s = 1;                                        /* vertex b */
        goto found;
    }
    float vc = d1 * d4 - d3 * d2;
    if (vc <= 0 && d1 >= 0 && d3 <= 0) {
        s = d1 - d3 != 0 ? d1 / (d1 - d3) : 0;        /* edge ab */
        goto found;
    }
    float cp[3] = {ap[0] - ac[0], ap[1] - ac[1], ap[2] - ac[2]};
    float d5 = dot3(ab, cp), d6 = dot3(ac, cp);
    if (d6 >= 0 && d5 <= d6) {
        u = 1;                                        /* vertex c */
        goto found;
    }
    float vb = d5 * d2 - d1 * d6;
    if (vb <= 0 && d2 >= 0 && d6 <= 0) {
        u = d2 - d6 != 0 ? d2 / (d2 - d6) : 0;        /* edge ac */
        goto found;
    }
    float va = d3 * d6 - d5 * d4;
    if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0) {
        float w = (d4 - d3) + (d5 - d6);
        w = w != 0 ? (d4 - d3) / w : 0;               /* edge bc */
        s = 1 - w;
        u = w;
        goto found;
    }
    float den = va + vb + vc;
    if (den != 0) {                                   /* inside the face */
        s = vb / den;
        u = vc / den;
    }
found:;
    float d[3];
    for (int k = 0; k < 3; k++)
        d[k] = ap[k] - s * ab[k] - u * ac[k];
    return dot3(d, d);
}

int sp_bvh_nearest(const sp_bvh *b, const float p[3], float max_dist, uint32_t *face,
                   float *dist)
{
    if (b->n_tris == 0 || !(max_dist >= 0))
        return 0;
    float best = max_dist == INFINITY ? INFINITY : max_dist * max_dist;
    int found = 0;
    uint32_t bface = 0, stack[STACK_MAX];
    int top = 0;
    stack[top++] = 0;
    while (top) {
        const node *nd = &b->nodes[stack[--top]];
        if (box_dist2(nd, p) > best)
            continue;
        if (nd->count) {
            for (uint32_t i = nd->index; i < nd->index + nd->count; i++) {
                float d2 = tri_dist2(&b->tris[i], p);
                if (d2 <= best) {
                    best = d2;
                    bface = b->face[i];
                    found = 1;
                }
            }
            continue;
        }
        uint32_t l = nd->index, r = l + 1;
        float dl = box_dist2(&b->nodes[l], p), dr = box_dist2(&b->nodes[r], p);
        if (dl > dr) { /* the nearer child is visited first */
            uint32_t y = l;
            l = r;
            r = y;
            float x = dl;
            dl = dr;
            dr = x;
        }
        if (dr <= best)
            stack[top++] = r;
        if (dl <= best)
            stack[top++] = l;
    }
    if (found) {
        *face = bface;
        *dist = sqrtf(best);
    }
    return found;
}
