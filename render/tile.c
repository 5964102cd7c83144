/* tile.c - a mesh drawn into a tile of a picture (tile.h). */
#include "tile.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define SS 2 /* supersampling factor per axis */

/* The view: the camera looks at the object from the front right (+X, +Z) and above. */
static void view_basis(double right[3], double up[3], double toward[3])
{
    const double yaw = 0.62, pitch = 0.42; /* about 35 and 24 degrees */
    toward[0] = sin(yaw) * cos(pitch);
    toward[1] = sin(pitch);
    toward[2] = cos(yaw) * cos(pitch);
    /* right = Y x toward, up = toward x right */
    right[0] = toward[2];
    right[1] = 0;
    right[2] = -toward[0];
    double n = sqrt(right[0] * right[0] + right[2] * right[2]);
    right[0] /= n;
    right[2] /= n;
    up[0] = toward[1] * right[2] - toward[2] * right[1];
    up[1] = toward[2] * right[0] - toward[0] * right[2];
    up[2] = toward[0] * right[1] - toward[1] * right[0];
}

int sp_tile_mesh(sp_image *im, int x0, int y0, int tw, int th, const sp_mesh *m,
                 const uint8_t (*colour)[3], int n_colours, sp_error *err)
{
    if (tw <= 0 || th <= 0)
        return sp_fail(err, SP_EINVAL, "tile: size %d x %d", tw, th);
    if (m->n_vertices == 0 || m->n_faces == 0)
        return 0;
    int W = tw * SS, H = th * SS;
    float *sx = malloc(m->n_vertices * 3 * sizeof *sx);
    float *depth = malloc((size_t)W * H * sizeof *depth);
    uint8_t *px = malloc((size_t)3 * W * H);
    uint8_t *hit = calloc((size_t)W * H, 1);
    if (!sx || !depth || !px || !hit) {
        free(sx);
        free(depth);
        free(px);
        free(hit);
        return sp_fail(err, SP_ENOMEM, "tile: no memory for a %d x %d tile", tw, th);
    }
    double r[3], u[3], v[3];
    view_basis(r, u, v);
    double lo[2] = {INFINITY, INFINITY}, hi[2] = {-INFINITY, -INFINITY};
    for (size_t i = 0; i < m->n_vertices; i++) {
        const float *p = m->v + 3 * i;
        double a = r[0] * p[0] + r[1] * p[1] + r[2] * p[2];
        double b = u[0] * p[0] + u[1] * p[1] + u[2] * p[2];
        double c = v[0] * p[0] + v[1] * p[1] + v[2] * p[2];
        sx[3 * i] = (float)a;
        sx[3 * i + 1] = (float)b;
        sx[3 * i + 2] = (float)c;
        lo[0] = fmin(lo[0], a);
        hi[0] = fmax(hi[0], a);
        lo[1] = fmin(lo[1], b);
        hi[1] = fmax(hi[1], b);
    }
    double span = fmax((hi[0] - lo[0]) / W, (hi[1] - lo[1]) / H) / 0.86;
    if (!(span > 0))
        span = 1;
    double cx = 0.5 * (lo[0] + hi[0]), cy = 0.5 * (lo[1] + hi[1]);
    for (size_t i = 0; i < m->n_vertices; i++) {
        sx[3 * i] = (float)(W / 2.0 + (sx[3 * i] - cx) / span);
        sx[3 * i + 1] = (float)(H / 2.0 - (sx[3 * i + 1] - cy) / span);
    }
    for (size_t i = 0; i < (size_t)W * H; i++)
        depth[i] = -INFINITY;
    /* Key light from the upper left front, a weaker fill from the right. */
    double key[3] = {-0.45, 0.75, 0.5}, fill[3] = {0.8, 0.2, 0.3};
    for (int k = 0; k < 3; k++) {
        key[k] /= sqrt(0.45 * 0.45 + 0.75 * 0.75 + 0.5 * 0.5);
        fill[k] /= sqrt(0.8 * 0.8 + 0.2 * 0.2 + 0.3 * 0.3);
    }
    for (size_t f = 0; f < m->n_faces; f++) {
        const uint32_t *t = m->f + 3 * f;
        const float *A = m->v + 3 * t[0], *B = m->v + 3 * t[1], *C = m->v + 3 * t[2];
        double e1[3] = {B[0] - A[0], B[1] - A[1], B[2] - A[2]},
               e2[3] = {C[0] - A[0], C[1] - A[1], C[2] - A[2]};
        double nrm[3] = {e1[1] * e2[2] - e1[2] * e2[1], e1[2] * e2[0] - e1[0] * e2[2],
                         e1[0] * e2[1] - e1[1] * e2[0]};
        double nl = sqrt(nrm[0] * nrm[0] + nrm[1] * nrm[1] + nrm[2] * nrm[2]);
        if (!(nl > 0))
            continue;
        double dk = (nrm[0] * key[0] + nrm[1] * key[1] + nrm[2] * key[2]) / nl;
        double df = (nrm[0] * fill[0] + nrm[1] * fill[1] + nrm[2] * fill[2]) / nl;
        double shade = 0.28 + 0.62 * fmax(0, dk) + 0.22 * fmax(0, df);
        if (shade > 1)
            shade = 1;
        int32_t l = m->face_label[f];
        static const uint8_t grey[3] = {160, 160, 160};
        const uint8_t *base = l >= 0 && l < n_colours ? colour[l] : grey;
        uint8_t rgb[3];
        for (int k = 0; k < 3; k++)
            rgb[k] = (uint8_t)lrint(fmin(255, base[k] * shade));
        const float *p0 = sx + 3 * t[0], *p1 = sx + 3 * t[1], *p2 = sx + 3 * t[2];
        double area = (p1[0] - p0[0]) * (p2[1] - p0[1]) - (p1[1] - p0[1]) * (p2[0] - p0[0]);
        if (area == 0)
            continue;
        int bx0 = (int)floor(fmin(p0[0], fmin(p1[0], p2[0])));
        int bx1 = (int)ceil(fmax(p0[0], fmax(p1[0], p2[0])));
        int by0 = (int)floor(fmin(p0[1], fmin(p1[1], p2[1])));
        int by1 = (int)ceil(fmax(p0[1], fmax(p1[1], p2[1])));
        if (bx0 < 0)
            bx0 = 0;
        if (by0 < 0)
            by0 = 0;
        if (bx1 > W - 1)
            bx1 = W - 1;
        if (by1 > H - 1)
            by1 = H - 1;
        for (int y = by0; y <= by1; y++)
            for (int x = bx0; x <= bx1; x++) {
                double qx = x + 0.5, qy = y + 0.5;
                double w0 = (p1[0] - qx) * (p2[1] - qy) - (p1[1] - qy) * (p2[0] - qx);
                double w1 = (p2[0] - qx) * (p0[1] - qy) - (p2[1] - qy) * (p0[0] - qx);
                double w2 = area - w0 - w1;
                if (area > 0 ? (w0 < 0 || w1 < 0 || w2 < 0) : (w0 > 0 || w1 > 0 || w2 > 0))
                    continue;
                double z = (w0 * p0[2] + w1 * p1[2] + w2 * p2[2]) / area;
                size_t o = (size_t)y * W + x;
                if (z <= depth[o])
                    continue;
                depth[o] = (float)z;
                memcpy(px + 3 * o, rgb, 3);
                hit[o] = 1;
            }
    }
    /* Box-filter the supersamples into the tile, over the tile's own background. */
    for (int y = 0; y < th; y++) {
        int iy = y0 + y;
        if (iy < 0 || iy >= im->h)
            continue;
        for (int x = 0; x < tw; x++) {
            int ix = x0 + x;
            if (ix < 0 || ix >= im->w)
                continue;
            uint8_t *dst = im->rgb + 3 * ((size_t)iy * im->w + ix);
            int sum[3] = {0, 0, 0};
            for (int j = 0; j < SS; j++)
                for (int i = 0; i < SS; i++) {
                    size_t o = (size_t)(y * SS + j) * W + (x * SS + i);
                    for (int k = 0; k < 3; k++)
                        sum[k] += hit[o] ? px[3 * o + k] : dst[k];
                }
            for (int k = 0; k < 3; k++)
                dst[k] = (uint8_t)(sum[k] / (SS * SS));
        }
    }
    free(sx);
    free(depth);
    free(px);
    free(hit);
    return 0;
}
