#include "prim.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#define PI 3.14159265358979323846
#define MAX_SEGMENTS 256
#define MAX_PROFILE 1024

/* ---- Affine maps --------------------------------------------------------------------- */

sp_xform sp_xform_identity(void)
{
    sp_xform x = {.a = {1, 0, 0, 0, 1, 0, 0, 0, 1}, .t = {0, 0, 0}};
    return x;
}

sp_xform sp_xform_translate(double x, double y, double z)
{
    sp_xform r = sp_xform_identity();
    r.t[0] = x;
    r.t[1] = y;
    r.t[2] = z;
    return r;
}

sp_xform sp_xform_scale(double x, double y, double z)
{
    sp_xform r = sp_xform_identity();
    r.a[0] = x;
    r.a[4] = y;
    r.a[8] = z;
    return r;
}

sp_xform sp_xform_rotate(int axis, double angle)
{
    sp_xform r = sp_xform_identity();
    double c = cos(angle), s = sin(angle);
    int i = (axis + 1) % 3, j = (axis + 2) % 3; /* the rotated plane, i towards j */
    r.a[3 * i + i] = c;
    r.a[3 * i + j] = -s;
    r.a[3 * j + i] = s;
    r.a[3 * j + j] = c;
    return r;
}

sp_xform sp_xform_mul(sp_xform a, sp_xform b)
{
    sp_xform r;
    for (int i = 0; i < 3; i++) {
        for (int j = 0; j < 3; j++)
            r.a[3 * i + j] =
                a.a[3 * i] * b.a[j] + a.a[3 * i + 1] * b.a[3 + j] + a.a[3 * i + 2] * b.a[6 + j];
        r.t[i] = a.a[3 * i] * b.t[0] + a.a[3 * i + 1] * b.t[1] + a.a[3 * i + 2] * b.t[2] + a.t[i];
    }
    return r;
}

static void normalise(double v[3])
{
    double n = sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2]);
    if (n > 0) {
        v[0] /= n;
        v[1] /= n;
        v[2] /= n;
    }
}

static void cross(const double a[3], const double b[3], double out[3])
{
    double x = a[1] * b[2] - a[2] * b[1], y = a[2] * b[0] - a[0] * b[2],
           z = a[0] * b[1] - a[1] * b[0];
    out[0] = x;
    out[1] = y;
    out[2] = z;
}

sp_xform sp_xform_along(const double origin[3], const double d[3])
{
    double y[3] = {d[0], d[1], d[2]}, x[3], z[3];
    normalise(y);
    /* Any helper not parallel to y gives the basis; the least aligned axis is safest. */
    double h[3] = {0, 0, 0};
    int k = fabs(y[0]) < fabs(y[1]) ? (fabs(y[0]) < fabs(y[2]) ? 0 : 2)
                                    : (fabs(y[1]) < fabs(y[2]) ? 1 : 2);
    h[k] = 1;
    cross(y, h, x);
    normalise(x);
    cross(x, y, z);
    sp_xform r;
    for (int i = 0; i < 3; i++) {
        r.a[3 * i] = x[i];
        r.a[3 * i + 1] = y[i];
        r.a[3 * i + 2] = z[i];
        r.t[i] = origin[i];
    }
    return r;
}

sp_xform sp_xform_frame(const double origin[3], const double zd[3], const double y_hint[3])
{
    double z[3] = {zd[0], zd[1], zd[2]}, y[3], x[3];
    normalise(z);
    double d = y_hint[0] * z[0] + y_hint[1] * z[1] + y_hint[2] * z[2];
    for (int k = 0; k < 3; k++)
        y[k] = y_hint[k] - d * z[k];
    normalise(y);
    cross(y, z, x);
    sp_xform r;
    for (int i = 0; i < 3; i++) {
        r.a[3 * i] = x[i];
        r.a[3 * i + 1] = y[i];
        r.a[3 * i + 2] = z[i];
        r.t[i] = origin[i];
    }
    return r;
}

void sp_xform_apply(const sp_xform *x, const double p[3], double out[3])
{
    double q[3];
    for (int i = 0; i < 3; i++)
        q[i] = x->a[3 * i] * p[0] + x->a[3 * i + 1] * p[1] + x->a[3 * i + 2] * p[2] + x->t[i];
    memcpy(out, q, sizeof q);
}

static double det3(const double *a)
{
    return a[0] * (a[4] * a[8] - a[5] * a[7]) - a[1] * (a[3] * a[8] - a[5] * a[6]) +
           a[2] * (a[3] * a[7] - a[4] * a[6]);
}

/* ---- The emitter: weld, drop flattened faces, place, append ------------------------- */

void sp_prim_init(sp_prim *p, sp_mesh *mesh, sp_error *err)
{
    p->mesh = mesh;
    p->label = SP_LABEL_NONE;
    p->rc = 0;
    p->err = err;
}

static int usable(sp_prim *p)
{
    return p->rc == 0;
}

void sp_prim_fail(sp_prim *p, int code, const char *what)
{
    if (p->rc == 0)
        p->rc = sp_fail(p->err, code, "primitive: %s", what);
}

static void fail(sp_prim *p, int code, const char *what)
{
    sp_prim_fail(p, code, what);
}

typedef struct {
    double x;
    int i;
} sort_key;

static int cmp_key(const void *a, const void *b)
{
    const sort_key *u = a, *v = b;
    if (u->x != v->x)
        return u->x < v->x ? -1 : 1;
    return (u->i > v->i) - (u->i < v->i);
}

/* Appends np local points and nt triangles (index triples, counter-clockwise seen from
 * outside in the local frame) placed by xf. Points closer than a tiny fraction of the
 * primitive's size are merged first; triangles that merging flattens are dropped. */
static void emit(sp_prim *p, const sp_xform *xf, const double *pts, int np, const int *tri, int nt)
{
    if (!usable(p))
        return;
    if (np <= 0 || nt <= 0) {
        fail(p, SP_EINVAL, "nothing to emit");
        return;
    }
    for (int i = 0; i < 3 * np; i++)
        if (!isfinite(pts[i])) {
            fail(p, SP_EINVAL, "a coordinate is not finite");
            return;
        }
    sort_key *key = malloc((size_t)np * sizeof *key);
    int *rep = malloc((size_t)np * sizeof *rep);
    uint32_t *idx = malloc((size_t)np * sizeof *idx);
    if (!key || !rep || !idx) {
        fail(p, SP_ENOMEM, "no memory to weld");
        goto done;
    }
    double lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (int i = 0; i < np; i++)
        for (int k = 0; k < 3; k++) {
            lo[k] = fmin(lo[k], pts[3 * i + k]);
            hi[k] = fmax(hi[k], pts[3 * i + k]);
        }
    double ext = fmax(hi[0] - lo[0], fmax(hi[1] - lo[1], hi[2] - lo[2]));
    double eps = 1e-9 * ext + 1e-300;
    for (int i = 0; i < np; i++) {
        key[i].x = pts[3 * i];
        key[i].i = i;
        rep[i] = i;
    }
    qsort(key, (size_t)np, sizeof *key, cmp_key);
    for (int s = 0; s < np; s++) {
        int i = key[s].i;
        if (rep[i] != i)
            continue;
        for (int t = s + 1; t < np && key[t].x - key[s].x <= eps; t++) {
            int j = key[t].i;
            if (rep[j] == j && fabs(pts[3 * j + 1] - pts[3 * i + 1]) <= eps &&
                fabs(pts[3 * j + 2] - pts[3 * i + 2]) <= eps)
                rep[j] = i;
        }
    }
    int flip = det3(xf->a) < 0;
    sp_error *err = p->err;
    for (int i = 0; i < np; i++) {
        if (rep[i] != i)
            continue;
        double q[3];
        sp_xform_apply(xf, pts + 3 * i, q);
        int rc = sp_mesh_add_vertex(p->mesh, (float)q[0], (float)q[1], (float)q[2], &idx[i], err);
        if (rc) {
            p->rc = rc;
            goto done;
        }
    }
    for (int t = 0; t < nt; t++) {
        uint32_t a = idx[rep[tri[3 * t]]], b = idx[rep[tri[3 * t + 1]]],
                 c = idx[rep[tri[3 * t + 2]]];
        if (a == b || b == c || a == c)
            continue;
        int rc = flip ? sp_mesh_add_face(p->mesh, a, c, b, p->label, err)
                      : sp_mesh_add_face(p->mesh, a, b, c, p->label, err);
        if (rc) {
            p->rc = rc;
            goto done;
        }
    }
done:
    free(key);
    free(rep);
    free(idx);
}

/* Triangles of a rows x cols grid of points (point (r, c) at r * cols + c), columns
 * wrapping around, rows wrapping when wrap_rows; a quad (r, c), (r, c+1), (r+1, c+1),
 * (r+1, c) faces outwards when columns turn counter-clockwise about the direction rows
 * advance in, seen from where they advance to (the lathe's convention). Returns the count
 * written to tri (room for 6 * rows * cols ints). */
static int grid_triangles(int rows, int cols, int wrap_rows, int *tri)
{
    int n = 0;
    int strips = wrap_rows ? rows : rows - 1;
    for (int r = 0; r < strips; r++) {
        int r1 = (r + 1) % rows;
        for (int c = 0; c < cols; c++) {
            int c1 = (c + 1) % cols;
            int a = r * cols + c, b = r * cols + c1, cc = r1 * cols + c1, d = r1 * cols + c;
            tri[3 * n] = a;
            tri[3 * n + 1] = b;
            tri[3 * n + 2] = cc;
            n++;
            tri[3 * n] = a;
            tri[3 * n + 1] = cc;
            tri[3 * n + 2] = d;
            n++;
        }
    }
    return n;
}

static void emit_grid(sp_prim *p, const sp_xform *xf, const double *pts, int rows, int cols,
                      int wrap_rows)
{
    if (!usable(p))
        return;
    int *tri = malloc((size_t)6 * rows * cols * sizeof *tri);
    if (!tri) {
        fail(p, SP_ENOMEM, "no memory for a grid");
        return;
    }
    int nt = grid_triangles(rows, cols, wrap_rows, tri);
    emit(p, xf, pts, rows * cols, tri, nt);
    free(tri);
}

static int clamp_segments(int s)
{
    return s < 3 ? 3 : s > MAX_SEGMENTS ? MAX_SEGMENTS : s;
}

/* ---- Primitives ---------------------------------------------------------------------- */

void sp_prim_box(sp_prim *p, sp_xform xf, double sx, double sy, double sz, double radius,
                 int segments)
{
    if (!usable(p))
        return;
    if (!(sx > 0 && sy > 0 && sz > 0)) {
        fail(p, SP_EINVAL, "box sizes must be positive");
        return;
    }
    double h[3] = {sx / 2, sy / 2, sz / 2};
    double rmax = 0.98 * fmin(h[0], fmin(h[1], h[2]));
    double r = radius > 0 ? fmin(radius, rmax) : 0;
    int n = r > 0 ? (segments < 1 ? 1 : segments > 16 ? 16 : segments) : 1;
    /* A lat-long grid of a sphere of radius r, each octant pushed out to its corner of the
     * inner box: n + 1 samples per quarter turn (the quarters' shared angles give the flat
     * faces between them), two hemispheres, and a pole row at each end. */
    int cols = 4 * (n + 1), rows = 2 * (n + 1) + 2;
    double *pts = malloc((size_t)3 * rows * cols * sizeof *pts);
    if (!pts) {
        fail(p, SP_ENOMEM, "no memory for a box");
        return;
    }
    for (int row = 0; row < rows; row++) {
        for (int c = 0; c < cols; c++) {
            double *q = pts + 3 * (row * cols + c);
            if (row == 0 || row == rows - 1) {
                q[0] = 0;
                q[1] = row == 0 ? -h[1] : h[1];
                q[2] = 0;
                continue;
            }
            int hemi = (row - 1) / (n + 1), k = (row - 1) % (n + 1); /* 0 bottom, 1 top */
            double phi = hemi == 0 ? -PI / 2 + k * (PI / 2) / n : k * (PI / 2) / n;
            int quad = c / (n + 1), j = c % (n + 1);
            double theta = quad * (PI / 2) + j * (PI / 2) / n;
            double mid = quad * (PI / 2) + PI / 4;
            double cx = cos(mid) > 0 ? h[0] - r : -(h[0] - r);
            double cz = -sin(mid) > 0 ? h[2] - r : -(h[2] - r);
            double cy = hemi == 0 ? -(h[1] - r) : h[1] - r;
            q[0] = cx + r * cos(phi) * cos(theta);
            q[1] = cy + r * sin(phi);
            q[2] = cz - r * cos(phi) * sin(theta);
        }
    }
    emit_grid(p, &xf, pts, rows, cols, 0);
    free(pts);
}

static void lathe(sp_prim *p, const sp_xform *xf, const double *ry, int n, int segments, int loop)
{
    if (!usable(p))
        return;
    if (n < (loop ? 3 : 2) || n > MAX_PROFILE) {
        fail(p, SP_EINVAL, "a lathe profile needs 3 to 1024 points");
        return;
    }
    for (int i = 0; i < n; i++)
        if (ry[2 * i] < 0 || (loop && ry[2 * i] <= 0)) {
            fail(p, SP_EINVAL, "lathe radii must not be negative (positive for a loop)");
            return;
        }
    if (!loop && (ry[0] != 0 || ry[2 * (n - 1)] != 0)) {
        fail(p, SP_EINVAL, "an open lathe profile must start and end on the axis");
        return;
    }
    int cols = clamp_segments(segments);
    double *pts = malloc((size_t)3 * n * cols * sizeof *pts);
    if (!pts) {
        fail(p, SP_ENOMEM, "no memory for a lathe");
        return;
    }
    for (int i = 0; i < n; i++)
        for (int c = 0; c < cols; c++) {
            double th = 2 * PI * c / cols, *q = pts + 3 * (i * cols + c);
            q[0] = ry[2 * i] * cos(th);
            q[1] = ry[2 * i + 1];
            q[2] = -ry[2 * i] * sin(th);
        }
    emit_grid(p, xf, pts, n, cols, loop);
    free(pts);
}

void sp_prim_lathe(sp_prim *p, sp_xform xf, const double *ry, int n, int segments)
{
    lathe(p, &xf, ry, n, segments, 0);
}

void sp_prim_lathe_loop(sp_prim *p, sp_xform xf, const double *ry, int n, int segments)
{
    lathe(p, &xf, ry, n, segments, 1);
}

void sp_prim_cylinder(sp_prim *p, sp_xform xf, double r0, double r1, double h, int segments)
{
    if (!usable(p))
        return;
    if (!(h > 0) || r0 < 0 || r1 < 0 || (r0 == 0 && r1 == 0)) {
        fail(p, SP_EINVAL, "a cylinder needs a positive height and a positive radius");
        return;
    }
    double ry[8] = {0, 0, r0, 0, r1, h, 0, h};
    lathe(p, &xf, ry, 4, segments, 0);
}

void sp_prim_cone(sp_prim *p, sp_xform xf, double r, double h, int segments)
{
    sp_prim_cylinder(p, xf, r, 0, h, segments);
}

void sp_prim_rod(sp_prim *p, sp_xform xf, const double a[3], const double b[3], double ra,
                 double rb, int segments)
{
    double d[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
    double len = sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
    if (!(len > 0)) {
        fail(p, SP_EINVAL, "a rod needs two distinct end points");
        return;
    }
    sp_prim_cylinder(p, sp_xform_mul(xf, sp_xform_along(a, d)), ra, rb, len, segments);
}

void sp_prim_ellipsoid(sp_prim *p, sp_xform xf, double rx, double ry, double rz, int segments)
{
    if (!usable(p))
        return;
    if (!(rx > 0 && ry > 0 && rz > 0)) {
        fail(p, SP_EINVAL, "ellipsoid semi-axes must be positive");
        return;
    }
    int cols = clamp_segments(segments), rows = cols / 2 + 1;
    if (rows < 3)
        rows = 3;
    double *prof = malloc((size_t)2 * rows * sizeof *prof);
    if (!prof) {
        fail(p, SP_ENOMEM, "no memory for an ellipsoid");
        return;
    }
    for (int i = 0; i < rows; i++) {
        double phi = -PI / 2 + PI * i / (rows - 1);
        prof[2 * i] = i == 0 || i == rows - 1 ? 0 : cos(phi);
        prof[2 * i + 1] = sin(phi);
    }
    sp_xform s = sp_xform_mul(xf, sp_xform_scale(rx, ry, rz));
    lathe(p, &s, prof, rows, cols, 0);
    free(prof);
}

void sp_prim_torus(sp_prim *p, sp_xform xf, double R, double r, double a0, double a1, int seg_major,
                   int seg_minor)
{
    if (!usable(p))
        return;
    if (!(r > 0 && R > r) || !(a1 > a0)) {
        fail(p, SP_EINVAL, "a torus needs 0 < r < R and a0 < a1");
        return;
    }
    int minor = clamp_segments(seg_minor);
    if (a1 - a0 >= 2 * PI - 1e-12) {
        /* The lathe turns from +X towards -Z about +Y; a quarter turn about +X takes that
         * to +X towards +Y about +Z. */
        double *prof = malloc((size_t)2 * minor * sizeof *prof);
        if (!prof) {
            fail(p, SP_ENOMEM, "no memory for a torus");
            return;
        }
        for (int i = 0; i < minor; i++) {
            double psi = 2 * PI * i / minor;
            prof[2 * i] = R + r * cos(psi);
            prof[2 * i + 1] = r * sin(psi);
        }
        sp_xform s = sp_xform_mul(xf, sp_xform_rotate(0, PI / 2));
        lathe(p, &s, prof, minor, seg_major, 1);
        free(prof);
        return;
    }
    int major = clamp_segments((int)ceil(clamp_segments(seg_major) * (a1 - a0) / (2 * PI)));
    double *pts = malloc((size_t)3 * (major + 1) * sizeof *pts);
    if (!pts) {
        fail(p, SP_ENOMEM, "no memory for a torus arc");
        return;
    }
    for (int i = 0; i <= major; i++) {
        double a = a0 + (a1 - a0) * i / major;
        pts[3 * i] = R * cos(a);
        pts[3 * i + 1] = R * sin(a);
        pts[3 * i + 2] = 0;
    }
    sp_prim_tube(p, xf, pts, major + 1, r, minor);
    free(pts);
}

void sp_prim_tube(sp_prim *p, sp_xform xf, const double *path, int n, double r, int segments)
{
    if (!usable(p))
        return;
    if (n < 2 || n > MAX_PROFILE || !(r > 0)) {
        fail(p, SP_EINVAL, "a tube needs 2 to 1024 points and a positive radius");
        return;
    }
    int cols = clamp_segments(segments), rows = n + 2;
    double *pts = malloc((size_t)3 * rows * cols * sizeof *pts);
    if (!pts) {
        fail(p, SP_ENOMEM, "no memory for a tube");
        return;
    }
    double nrm[3] = {0, 0, 0};
    for (int i = 0; i < n; i++) {
        const double *a = path + 3 * (i > 0 ? i - 1 : 0), *b = path + 3 * (i < n - 1 ? i + 1 : i);
        double t[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]}, bn[3];
        normalise(t);
        if (i == 0) {
            double h[3] = {0, 0, 0};
            h[fabs(t[0]) < 0.6 ? 0 : fabs(t[1]) < 0.6 ? 1 : 2] = 1;
            cross(h, t, nrm);
        } else {
            /* Parallel transport: keep the last normal, less its part along the tangent. */
            double d = nrm[0] * t[0] + nrm[1] * t[1] + nrm[2] * t[2];
            for (int k = 0; k < 3; k++)
                nrm[k] -= d * t[k];
        }
        normalise(nrm);
        cross(t, nrm, bn);
        for (int c = 0; c < cols; c++) {
            double ph = 2 * PI * c / cols, *q = pts + 3 * ((i + 1) * cols + c);
            for (int k = 0; k < 3; k++)
                q[k] = path[3 * i + k] + r * (nrm[k] * cos(ph) + bn[k] * sin(ph));
        }
    }
    for (int c = 0; c < cols; c++) {
        memcpy(pts + 3 * c, path, 3 * sizeof *pts);
        memcpy(pts + 3 * ((rows - 1) * cols + c), path + 3 * (n - 1), 3 * sizeof *pts);
    }
    emit_grid(p, &xf, pts, rows, cols, 0);
    free(pts);
}

/* ---- Lofted profiles ----------------------------------------------------------------- */

static double cross2(const double *o, const double *a, const double *b)
{
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0]);
}

/* Ear clipping of a counter-clockwise simple polygon: n - 2 triangles into tri. */
static int ear_clip(const double *xy, int n, int *tri)
{
    int *v = malloc((size_t)n * sizeof *v);
    if (!v)
        return -1;
    for (int i = 0; i < n; i++)
        v[i] = i;
    int m = n, nt = 0, guard = 0;
    while (m > 3) {
        int found = -1;
        for (int i = 0; i < m && found < 0; i++) {
            int a = v[(i + m - 1) % m], b = v[i], c = v[(i + 1) % m];
            if (cross2(xy + 2 * a, xy + 2 * b, xy + 2 * c) <= 0)
                continue;
            int inside = 0;
            for (int j = 0; j < m && !inside; j++) {
                int q = v[j];
                if (q == a || q == b || q == c)
                    continue;
                inside = cross2(xy + 2 * a, xy + 2 * b, xy + 2 * q) >= 0 &&
                         cross2(xy + 2 * b, xy + 2 * c, xy + 2 * q) >= 0 &&
                         cross2(xy + 2 * c, xy + 2 * a, xy + 2 * q) >= 0;
            }
            if (!inside)
                found = i;
        }
        if (found < 0) {
            /* Only collinear or numerically tied corners remain: clip any, so that the
             * loop ends; the triangles stay inside the polygon's outline. */
            found = guard++ % m;
        }
        tri[3 * nt] = v[(found + m - 1) % m];
        tri[3 * nt + 1] = v[found];
        tri[3 * nt + 2] = v[(found + 1) % m];
        nt++;
        memmove(v + found, v + found + 1, (size_t)(m - found - 1) * sizeof *v);
        m--;
    }
    tri[3 * nt] = v[0];
    tri[3 * nt + 1] = v[1];
    tri[3 * nt + 2] = v[2];
    nt++;
    free(v);
    return nt;
}

void sp_prim_loft(sp_prim *p, sp_xform xf, const double *xy_in, int n, const sp_section *sec,
                  int n_sec)
{
    if (!usable(p))
        return;
    if (n < 3 || n > MAX_PROFILE || n_sec < 2 || n_sec > MAX_PROFILE) {
        fail(p, SP_EINVAL, "a loft needs 3 to 1024 profile points and 2 to 1024 sections");
        return;
    }
    for (int s = 0; s < n_sec; s++)
        if (!(sec[s].sx > 0 && sec[s].sy > 0) || (s > 0 && !(sec[s].z > sec[s - 1].z))) {
            fail(p, SP_EINVAL, "loft sections need positive scales and increasing z");
            return;
        }
    double area = 0;
    for (int i = 0; i < n; i++) {
        const double *a = xy_in + 2 * i, *b = xy_in + 2 * ((i + 1) % n);
        area += a[0] * b[1] - a[1] * b[0];
    }
    if (area == 0) {
        fail(p, SP_EINVAL, "a loft profile must enclose an area");
        return;
    }
    double *xy = malloc((size_t)2 * n * sizeof *xy);
    double *pts = malloc((size_t)3 * n * n_sec * sizeof *pts);
    int *tri = malloc(((size_t)6 * n * n_sec + (size_t)6 * n) * sizeof *tri);
    if (!xy || !pts || !tri) {
        fail(p, SP_ENOMEM, "no memory for a loft");
        goto done;
    }
    for (int i = 0; i < n; i++) { /* counter-clockwise from here on */
        int j = area > 0 ? i : n - 1 - i;
        xy[2 * i] = xy_in[2 * j];
        xy[2 * i + 1] = xy_in[2 * j + 1];
    }
    for (int s = 0; s < n_sec; s++)
        for (int i = 0; i < n; i++) {
            double *q = pts + 3 * (s * n + i);
            q[0] = sec[s].dx + sec[s].sx * xy[2 * i];
            q[1] = sec[s].dy + sec[s].sy * xy[2 * i + 1];
            q[2] = sec[s].z;
        }
    int nt = grid_triangles(n_sec, n, 0, tri);
    int *cap = tri + 3 * nt;
    int nc = ear_clip(xy, n, cap);
    if (nc < 0) {
        fail(p, SP_ENOMEM, "no memory for a loft's caps");
        goto done;
    }
    /* The far cap as clipped (facing +z), the near one reversed (facing -z). */
    int base = (n_sec - 1) * n;
    for (int t = 0; t < nc; t++) {
        int a = cap[3 * t], b = cap[3 * t + 1], c = cap[3 * t + 2];
        cap[3 * t] = base + a;
        cap[3 * t + 1] = base + b;
        cap[3 * t + 2] = base + c;
        cap[3 * (nc + t)] = a;
        cap[3 * (nc + t) + 1] = c;
        cap[3 * (nc + t) + 2] = b;
    }
    emit(p, &xf, pts, n * n_sec, tri, nt + 2 * nc);
done:
    free(xy);
    free(pts);
    free(tri);
}

void sp_prim_extrude(sp_prim *p, sp_xform xf, const double *xy, int n, double depth)
{
    if (!(depth > 0)) {
        fail(p, SP_EINVAL, "an extrusion needs a positive depth");
        return;
    }
    sp_section sec[2] = {{0, 1, 1, 0, 0}, {depth, 1, 1, 0, 0}};
    sp_prim_loft(p, xf, xy, n, sec, 2);
}
