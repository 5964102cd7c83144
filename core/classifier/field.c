#include "field.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

void sp_field_options_default(sp_field_options *opt)
{
    opt->resolution = 32;
    opt->margin_voxels = 2.0f;
    opt->truncation_voxels = 3.0f;
    opt->carve_every_point = 0;
}

int sp_field_options_check(const sp_field_options *o, sp_error *err)
{
    if (o->resolution < SP_FIELD_MIN_RESOLUTION || o->resolution > SP_FIELD_MAX_RESOLUTION)
        return sp_fail(err, SP_EINVAL, "field: resolution %d, expected %d to %d", o->resolution,
                       SP_FIELD_MIN_RESOLUTION, SP_FIELD_MAX_RESOLUTION);
    if (!(o->margin_voxels >= 0) || !((float)o->resolution - 2 * o->margin_voxels >= 1))
        return sp_fail(err, SP_EINVAL,
                       "field: margin %g voxels, expected 0 <= margin <= (%d - 1) / 2",
                       o->margin_voxels, o->resolution);
    if (!(o->truncation_voxels > 0) || !isfinite(o->truncation_voxels))
        return sp_fail(err, SP_EINVAL, "field: truncation %g voxels, expected > 0",
                       o->truncation_voxels);
    return 0;
}

size_t sp_field_size(const sp_field_options *opt)
{
    size_t r = (size_t)opt->resolution;
    return SP_FIELD_CHANNELS * r * r * r;
}

/* Workspace: squared distance (float), nearest point (int32), known and band flags
 * (bytes), and a bit for each of the (2R)^3 half-voxel cells (R^3 bytes). */
size_t sp_field_work_size(const sp_field_options *opt)
{
    size_t r = (size_t)opt->resolution, v = r * r * r;
    return v * (sizeof(float) + sizeof(int32_t) + 3);
}

int sp_field_grid_fit(const float *xyz, size_t n, const sp_field_options *opt,
                      sp_field_grid *grid, sp_error *err)
{
    int rc = sp_field_options_check(opt, err);
    if (rc)
        return rc;
    if (n == 0)
        return sp_fail(err, SP_EINVAL, "field: no points");
    float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (size_t i = 0; i < n; i++)
        for (int k = 0; k < 3; k++) {
            float x = xyz[3 * i + k];
            if (!isfinite(x))
                return sp_fail(err, SP_EINVAL, "field: point %zu is not finite", i);
            lo[k] = x < lo[k] ? x : lo[k];
            hi[k] = x > hi[k] ? x : hi[k];
        }
    float e = 0;
    for (int k = 0; k < 3; k++)
        e = hi[k] - lo[k] > e ? hi[k] - lo[k] : e;
    if (!(e > 0))
        return sp_fail(err, SP_EINVAL, "field: all %zu points coincide", n);
    float h = e / ((float)opt->resolution - 2 * opt->margin_voxels);
    if (!isfinite(e) || !isfinite(h * (float)opt->resolution) || !(h > 1e-30f))
        return sp_fail(err, SP_EINVAL, "field: points span %g, out of the usable range", e);
    for (int k = 0; k < 3; k++)
        grid->lo[k] = 0.5f * (lo[k] + hi[k]) - 0.5f * h * (float)opt->resolution;
    grid->voxel = h;
    grid->resolution = opt->resolution;
    return 0;
}

static inline int clampi(int x, int lo, int hi)
{
    return x < lo ? lo : x > hi ? hi : x;
}

/* The cell of coordinate x along one axis, clamped into the grid. */
static inline int cell_of(float x, float lo, float inv_h, int r)
{
    float g = (x - lo) * inv_h;
    if (!(g > 0))
        return 0;
    if (g >= (float)r)
        return r - 1;
    return (int)g;
}

/* One 3D DDA walk (Amanatides and Woo) from a to b, in grid units (voxel i spans
 * [i, i+1]): marks known every voxel the segment leaves before reaching b, that is every
 * voxel it crosses up to, not including, the one holding b. */
static void carve(const double a[3], const double b[3], int r, uint8_t *known)
{
    double d[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, inv[3];
    /* Clip the segment to the grid box [0, r]^3. */
    double t0 = 0, t1 = 1;
    for (int k = 0; k < 3; k++) {
        if (d[k] == 0) {
            if (a[k] < 0 || a[k] > r)
                return;
            inv[k] = INFINITY;
            continue;
        }
        inv[k] = 1 / d[k];
        double u = -a[k] * inv[k], w = (r - a[k]) * inv[k];
        if (u > w) {
            double x = u;
            u = w;
            w = x;
        }
        t0 = u > t0 ? u : t0;
        t1 = w < t1 ? w : t1;
    }
    if (!(t0 < t1))
        return;
    /* Per axis: the voxel, the parameter of its next face crossing, the parameter
     * between crossings, and how many more crossings stay inside the grid. */
    int v[3], left[3];
    double tm[3], td[3];
    ptrdiff_t stride[3];
    const ptrdiff_t axis_stride[3] = {1, r, (ptrdiff_t)r * r};
    for (int k = 0; k < 3; k++) {
        /* Clamped as a double first: far-away origins lose precision here, and the
         * conversion of an out-of-range double to int would be undefined. */
        double f = floor(a[k] + t0 * d[k]);
        v[k] = f <= 0 ? 0 : f >= r - 1 ? r - 1 : (int)f;
        if (d[k] > 0) {
            tm[k] = (v[k] + 1 - a[k]) * inv[k];
            td[k] = inv[k];
            stride[k] = axis_stride[k];
            left[k] = r - 1 - v[k];
        } else if (d[k] < 0) {
            tm[k] = (v[k] - a[k]) * inv[k];
            td[k] = -inv[k];
            stride[k] = -axis_stride[k];
            left[k] = v[k];
        } else {
            tm[k] = INFINITY;
            td[k] = 0;
            stride[k] = 0;
            left[k] = 0;
        }
    }
    double tx = tm[0], ty = tm[1], tz = tm[2];
    int nx = left[0], ny = left[1], nz = left[2];
    ptrdiff_t idx = ((ptrdiff_t)v[2] * r + v[1]) * r + v[0];
    for (;;) {
        /* Which axis steps next is a coin toss for a branch predictor: selects, so that
         * the only branches are the two exits. */
        double tmin = tx < ty ? tx : ty;
        tmin = tz < tmin ? tz : tmin;
        if (tmin >= 1)
            return;         /* this voxel holds b */
        known[idx] = 1;
        int cx = tx <= tmin, cy = !cx & (ty <= tmin), cz = !cx & !cy;
        nx -= cx;
        ny -= cy;
        nz -= cz;
        if ((nx | ny | nz) < 0)
            return;         /* the segment leaves the grid */
        idx += (stride[0] & -(ptrdiff_t)cx) + (stride[1] & -(ptrdiff_t)cy) +
               (stride[2] & -(ptrdiff_t)cz);
        tx = cx ? tx + td[0] : tx;
        ty = cy ? ty + td[1] : ty;
        tz = cz ? tz + td[2] : tz;
    }
}

/* Chebyshev dilation of a 0/1 byte volume by `rad` voxels, one axis at a time: on each
 * line, a voxel is set when a set voxel lies within rad before or after it. */
static void dilate(uint8_t *vol, int r, int rad)
{
    if (rad <= 0)
        return;
    uint8_t line[SP_FIELD_MAX_RESOLUTION];
    const size_t rr = (size_t)r;
    const size_t stride[3] = {1, rr, rr * rr};
    for (int axis = 0; axis < 3; axis++) {
        size_t st = stride[axis];
        for (size_t a = 0; a < rr; a++)
            for (size_t b = 0; b < rr; b++) {
                /* The line's start: the two other axes' coordinates a and b. */
                size_t base = axis == 0 ? (a * rr + b) * rr
                            : axis == 1 ? a * rr * rr + b
                                        : a * rr + b;
                int last = -(1 << 20);
                for (int i = 0; i < r; i++) {
                    if (vol[base + (size_t)i * st])
                        last = i;
                    line[i] = i - last <= rad;
                }
                last = 1 << 20;
                for (int i = r - 1; i >= 0; i--) {
                    if (vol[base + (size_t)i * st])
                        last = i;
                    line[i] |= last - i <= rad;
                }
                for (int i = 0; i < r; i++)
                    vol[base + (size_t)i * st] = line[i];
            }
    }
}

int sp_field_build_in(const float *xyz, size_t n, const float *sensor_origin,
                      const sp_field_options *opt, const sp_field_grid *grid, void *work,
                      size_t work_size, float *out, sp_error *err)
{
    int rc = sp_field_options_check(opt, err);
    if (rc)
        return rc;
    if (n > INT32_MAX)
        return sp_fail(err, SP_ELIMIT, "field: %zu points, limit %d", n, INT32_MAX);
    sp_field_grid fitted;
    if (!grid) {
        if ((rc = sp_field_grid_fit(xyz, n, opt, &fitted, err)))
            return rc;
        grid = &fitted;
    } else {
        if (grid->resolution != opt->resolution)
            return sp_fail(err, SP_EINVAL, "field: grid of resolution %d, options say %d",
                           grid->resolution, opt->resolution);
        float span = grid->voxel * (float)grid->resolution;
        if (!(grid->voxel > 1e-30f) || !isfinite(span) || !isfinite(grid->lo[0] + span) ||
            !isfinite(grid->lo[1] + span) || !isfinite(grid->lo[2] + span))
            return sp_fail(err, SP_EINVAL, "field: grid voxel %g or corner is not finite",
                           grid->voxel);
        if (n == 0)
            return sp_fail(err, SP_EINVAL, "field: no points");
        for (size_t i = 0; i < 3 * n; i++)
            if (!isfinite(xyz[i]))
                return sp_fail(err, SP_EINVAL, "field: point %zu is not finite", i / 3);
    }
    if (sensor_origin && (!isfinite(sensor_origin[0]) || !isfinite(sensor_origin[1]) ||
                          !isfinite(sensor_origin[2])))
        return sp_fail(err, SP_EINVAL, "field: sensor origin is not finite");
    if (!work || work_size < sp_field_work_size(opt) || ((uintptr_t)work & 3))
        return sp_fail(err, SP_EINVAL,
                       "field: workspace of %zu bytes, need %zu, 4-byte aligned", work_size,
                       sp_field_work_size(opt));

    const int R = opt->resolution;
    const size_t rr = (size_t)R, nv = rr * rr * rr;
    const float h = grid->voxel, inv_h = 1.0f / h;
    const float *lo = grid->lo;
    float *d2 = work;
    int32_t *cand = (int32_t *)(d2 + nv);
    uint8_t *known = (uint8_t *)(cand + nv);
    uint8_t *band = known + nv;
    uint8_t *sent = band + nv;  /* one bit per half-voxel cell: it has sent its ray */
    for (size_t i = 0; i < nv; i++) {
        d2[i] = INFINITY;
        cand[i] = -1;
    }
    memset(known, 0, nv);

    /* 1. Exact distances in each point's 3 x 3 x 3 neighbourhood of voxels. The centres'
     * coordinates along each axis are separable, so each point needs 9 squared axis
     * offsets and 27 sums. */
    for (size_t i = 0; i < n; i++) {
        const float *p = xyz + 3 * i;
        int c[3];
        float q[3][3];
        for (int k = 0; k < 3; k++) {
            c[k] = cell_of(p[k], lo[k], inv_h, R);
            for (int o = -1; o <= 1; o++) {
                float x = lo[k] + ((float)(c[k] + o) + 0.5f) * h - p[k];
                q[k][o + 1] = x * x;
            }
        }
        if (sensor_origin) {
            /* Only a point inside the grid marks its own voxel as observed. */
            int inside = 1;
            for (int k = 0; k < 3; k++) {
                float g = (p[k] - lo[k]) * inv_h;
                inside &= g >= 0 && g < (float)R;
            }
            if (inside)
                known[((size_t)c[2] * rr + (size_t)c[1]) * rr + (size_t)c[0]] = 1;
        }
        int x0 = c[0] > 0 ? -1 : 0, x1 = c[0] < R - 1 ? 1 : 0;
        for (int oz = -1; oz <= 1; oz++) {
            int z = c[2] + oz;
            if (z < 0 || z >= R)
                continue;
            for (int oy = -1; oy <= 1; oy++) {
                int y = c[1] + oy;
                if (y < 0 || y >= R)
                    continue;
                float qzy = q[2][oz + 1] + q[1][oy + 1];
                float *drow = d2 + ((size_t)z * rr + (size_t)y) * rr + c[0];
                int32_t *crow = cand + ((size_t)z * rr + (size_t)y) * rr + c[0];
                for (int ox = x0; ox <= x1; ox++) {
                    /* Unconditional loads and stores of selects, not a branch: whether a
                     * point is nearer is a coin toss for the predictor. */
                    float s = qzy + q[0][ox + 1], old = drow[ox];
                    int32_t oc = crow[ox];
                    int nearer = s < old;
                    drow[ox] = nearer ? s : old;
                    crow[ox] = nearer ? (int32_t)i : oc;
                }
            }
        }
    }

    /* 2. The band that can come out below the truncation: a point k cells away (in the
     * largest of the three axis offsets) is at least (k - 0.5) h from a voxel centre, so
     * only voxels within K - 1 cells of a point's cell, K = ceil(tau / h + 0.5), can be
     * nearer than tau. Step 1 reached 1 cell; dilate by the rest. */
    for (size_t i = 0; i < nv; i++)
        band[i] = d2[i] < INFINITY;
    dilate(band, R, (int)ceilf(opt->truncation_voxels + 0.5f) - 2);

    /* 3. Vector propagation inside the band: a forward and a backward raster sweep, each
     * offering every voxel the nearest points of its 13 neighbours already swept. A voxel
     * under 1.5 h from its point is exact already (its true nearest point lies in its
     * 3 x 3 x 3 neighbourhood) and is skipped. */
    const float exact2 = 2.25f * h * h;
    for (int pass = 0; pass < 2; pass++) {
        /* The 13 neighbours that come before (x, y, z) in this sweep: offsets
         * sgn * (dx, dy, dz) with dz > 0, or dz = 0 and dy > 0, or dz = dy = 0 and dx > 0;
         * as index offsets, for voxels off the grid's faces, which need no bounds test. */
        const int sgn = pass == 0 ? -1 : 1;
        int nb[13][3];
        ptrdiff_t off[13];
        int m = 0;
        for (int dz = 0; dz <= 1; dz++)
            for (int dy = dz ? -1 : 0; dy <= 1; dy++)
                for (int dx = (dz || dy) ? -1 : 1; dx <= 1; dx++) {
                    nb[m][0] = sgn * dx;
                    nb[m][1] = sgn * dy;
                    nb[m][2] = sgn * dz;
                    off[m] = ((ptrdiff_t)nb[m][2] * R + nb[m][1]) * R + nb[m][0];
                    m++;
                }
        for (int zi = 0; zi < R; zi++) {
            int z = pass == 0 ? zi : R - 1 - zi;
            float cz = lo[2] + ((float)z + 0.5f) * h;
            for (int yi = 0; yi < R; yi++) {
                int y = pass == 0 ? yi : R - 1 - yi;
                float cy = lo[1] + ((float)y + 0.5f) * h;
                int yz_inner = z > 0 && z < R - 1 && y > 0 && y < R - 1;
                for (int xi = 0; xi < R; xi++) {
                    int x = pass == 0 ? xi : R - 1 - xi;
                    size_t i = ((size_t)z * rr + (size_t)y) * rr + (size_t)x;
                    if (!band[i] || d2[i] < exact2)
                        continue;
                    float cx = lo[0] + ((float)x + 0.5f) * h;
                    float best = d2[i];
                    int32_t bc = cand[i];
                    int inner = yz_inner && x > 0 && x < R - 1;
                    for (int k = 0; k < 13; k++) {
                        if (!inner && ((unsigned)(x + nb[k][0]) >= (unsigned)R ||
                                       (unsigned)(y + nb[k][1]) >= (unsigned)R ||
                                       (unsigned)(z + nb[k][2]) >= (unsigned)R))
                            continue;
                        int32_t c = cand[(ptrdiff_t)i + off[k]];
                        if (c < 0 || c == bc)
                            continue;
                        const float *p = xyz + 3 * (size_t)c;
                        float ex = p[0] - cx, ey = p[1] - cy, ez = p[2] - cz;
                        float sq = ex * ex + ey * ey + ez * ez;
                        int nearer = sq < best;
                        best = nearer ? sq : best;
                        bc = nearer ? c : bc;
                    }
                    d2[i] = best;
                    cand[i] = bc;
                }
            }
        }
    }

    /* 4. Free space along the rays. */
    if (sensor_origin) {
        double a[3];
        for (int k = 0; k < 3; k++)
            a[k] = ((double)sensor_origin[k] - lo[k]) / h;
        const size_t r2 = 2 * rr;
        memset(sent, 0, nv);
        for (size_t i = 0; i < n; i++) {
            double b[3];
            int inside = 1;
            size_t sub = 0;
            for (int k = 2; k >= 0; k--) {
                b[k] = ((double)xyz[3 * i + k] - lo[k]) / h;
                double g = 2 * b[k];
                inside &= g >= 0 && g < (double)r2;
                sub = sub * r2 + (inside ? (size_t)g : 0);
            }
            if (inside && !opt->carve_every_point) {
                uint8_t bit = (uint8_t)(1u << (sub & 7));
                if (sent[sub >> 3] & bit)
                    continue;
                sent[sub >> 3] |= bit;
            }
            carve(a, b, R, known);
        }
    }

    /* 5. The channels; outside the band every voxel is at least tau away. */
    const float tau = opt->truncation_voxels * h, inv_tau = 1.0f / tau;
    float *dist = out, *mask = out + nv;
    for (size_t i = 0; i < nv; i++) {
        float d = band[i] ? sqrtf(d2[i]) : tau;
        float v = d >= tau ? 1.0f : d * inv_tau;
        if (!sensor_origin) {
            dist[i] = v;
            mask[i] = 1.0f;
        } else if (known[i]) {
            dist[i] = v;
            mask[i] = 1.0f;
        } else {
            dist[i] = v > 0 ? -v : 0.0f;
            mask[i] = 0.0f;
        }
    }
    return 0;
}

int sp_field_build(const float *xyz, size_t n, const float *sensor_origin,
                   const sp_field_options *opt, float *out, sp_error *err)
{
    int rc = sp_field_options_check(opt, err);
    if (rc)
        return rc;
    size_t ws = sp_field_work_size(opt);
    void *work = malloc(ws);
    if (!work)
        return sp_fail(err, SP_ENOMEM, "field: no memory for a %zu-byte workspace", ws);
    rc = sp_field_build_in(xyz, n, sensor_origin, opt, NULL, work, ws, out, err);
    free(work);
    return rc;
}

void sp_field_half_turn(const float *src, int resolution, float *dst)
{
    const size_t r = (size_t)resolution;
    for (size_t c = 0; c < SP_FIELD_CHANNELS; c++)
        for (size_t z = 0; z < r; z++)
            for (size_t y = 0; y < r; y++) {
                const float *row = src + ((c * r + z) * r + y) * r;
                float *turned = dst + ((c * r + (r - 1 - z)) * r + y) * r;
                for (size_t x = 0; x < r; x++)
                    turned[r - 1 - x] = row[x];
            }
}
