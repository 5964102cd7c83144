#include "frame.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "cmaes.h"
#include "orderstats.h"
#include "updir.h"

#define PI_F 3.14159265358979f
#define PCA_DISTINCT_DEG 15.0f   /* a principal axis this far from every plane axis adds */
#define SENSOR_BELOW_DEG 30.0f   /* a sensor this far below an up's horizon rules it out */

static float dot3(const float *a, const float *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static int unit3(float *v)
{
    float l = sqrtf(dot3(v, v));
    if (!(l > 1e-12f) || !isfinite(l))
        return -1;
    for (int k = 0; k < 3; k++)
        v[k] /= l;
    return 0;
}

static void cross3(const float *a, const float *b, float *out)
{
    float r[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
    memcpy(out, r, sizeof r);
}

int sp_frame_mode_parse(const char *s, sp_frame_mode *out, sp_error *err)
{
    if (s && !strcmp(s, "auto"))
        *out = SP_FRAME_AUTO;
    else if (s && !strcmp(s, "canonical"))
        *out = SP_FRAME_CANONICAL;
    else
        return sp_fail(err, SP_EINVAL, "frame '%.40s': must be auto or canonical", s ? s : "");
    return 0;
}

const char *sp_frame_mode_name(sp_frame_mode m)
{
    return m == SP_FRAME_CANONICAL ? "canonical" : "auto";
}

int sp_units_parse(const char *s, sp_units *out, sp_error *err)
{
    static const char *const names[] = {"auto", "m", "cm", "mm"};
    for (int i = 0; s && i < 4; i++)
        if (!strcmp(s, names[i])) {
            *out = (sp_units)i;
            return 0;
        }
    return sp_fail(err, SP_EINVAL, "units '%.40s': must be m, cm, mm or auto", s ? s : "");
}

const char *sp_units_name(sp_units u)
{
    switch (u) {
    case SP_UNITS_M: return "m";
    case SP_UNITS_CM: return "cm";
    case SP_UNITS_MM: return "mm";
    default: return "auto";
    }
}

double sp_units_scale(sp_units u)
{
    return u == SP_UNITS_CM ? 0.01 : u == SP_UNITS_MM ? 0.001 : 1.0;
}

sp_units sp_units_of_scale(double s)
{
    for (int u = SP_UNITS_M; u <= SP_UNITS_MM; u++)
        if (fabs(s / sp_units_scale((sp_units)u) - 1) < 0.01)
            return (sp_units)u;
    return SP_UNITS_AUTO;
}

int sp_frame_parse_up(const char *s, float up[3], sp_error *err)
{
    static const struct { const char *name; float v[3]; } names[] = {
        {"+y", {0, 1, 0}}, {"y", {0, 1, 0}}, {"-y", {0, -1, 0}}, {"+z", {0, 0, 1}}, {"z", {0, 0, 1}},
        {"-z", {0, 0, -1}}, {"+x", {1, 0, 0}}, {"x", {1, 0, 0}}, {"-x", {-1, 0, 0}},
        {"camera", {0, -1, 0}}, {"optical", {0, -1, 0}}, {"ros", {0, 0, 1}}};
    if (!s || !*s)
        return sp_fail(err, SP_EINVAL, "up: empty (a name such as +z or camera, or x,y,z)");
    for (size_t i = 0; i < sizeof names / sizeof names[0]; i++)
        if (!strcmp(s, names[i].name)) {
            memcpy(up, names[i].v, 3 * sizeof *up);
            return 0;
        }
    float v[3];
    const char *p = s;
    for (int k = 0; k < 3; k++) {
        char *end;
        v[k] = strtof(p, &end);
        if (end == p || !isfinite(v[k]) || (k < 2 && *end != ',') || (k == 2 && *end))
            return sp_fail(err, SP_EINVAL,
                           "up '%.40s': not +x, -x, +y, -y, +z, -z, camera, ros or x,y,z", s);
        p = end + 1;
    }
    if (unit3(v))
        return sp_fail(err, SP_EINVAL, "up '%.40s': a zero vector has no direction", s);
    memcpy(up, v, sizeof v);
    return 0;
}

void sp_frame_level(const float up[3], float level[9])
{
    float x[3] = {1, 0, 0};
    if (fabsf(up[0]) > 0.9f) /* +X nearly vertical: level +Z instead */
        x[0] = 0, x[2] = 1;
    float t = dot3(x, up);
    for (int k = 0; k < 3; k++)
        x[k] -= t * up[k];
    unit3(x);
    float z[3];
    cross3(x, up, z);
    memcpy(level, x, 3 * sizeof *x);
    memcpy(level + 3, up, 3 * sizeof *up);
    memcpy(level + 6, z, 3 * sizeof *z);
}

/* Bins of the footprint's projections across the circle about the centroid that holds it:
 * about 1.5 cm for a chair, fine enough that a fuselage's or a face's points fall in few. */
#define FOOTPRINT_BINS 64
#define FOOTPRINT_POINTS 4000

/* The entropy of the points' projections on u and on v (level x and z turned by deg),
 * each point split between its two nearest bins so that the sum changes smoothly with the
 * angle. A cast and comparisons where floor and fmin/fmax would do: those are library
 * calls on x86-64's baseline, and this loop runs 110 times over 4000 points per up (the
 * same values: every projection lies in [0, FOOTPRINT_BINS] and none is NaN). */
static double footprint_entropy(const float *xz, size_t m, double r, float deg)
{
    double hu[FOOTPRINT_BINS + 2] = {0}, hv[FOOTPRINT_BINS + 2] = {0};
    double c = cos(deg * PI_F / 180), s = sin(deg * PI_F / 180), w = 2 * r / FOOTPRINT_BINS;
    for (size_t i = 0; i < m; i++) {
        double x = xz[2 * i], z = xz[2 * i + 1];
        double pu = (c * x - s * z + r) / w, pv = (s * x + c * z + r) / w;
        int iu = pu > 0 ? (int)pu : 0, iv = pv > 0 ? (int)pv : 0;
        iu = iu > FOOTPRINT_BINS ? FOOTPRINT_BINS : iu;
        iv = iv > FOOTPRINT_BINS ? FOOTPRINT_BINS : iv;
        double fu = pu - iu, fv = pv - iv;
        fu = fu < 0 ? 0 : fu > 1 ? 1 : fu;
        fv = fv < 0 ? 0 : fv > 1 ? 1 : fv;
        hu[iu] += 1 - fu, hu[iu + 1] += fu;
        hv[iv] += 1 - fv, hv[iv + 1] += fv;
    }
    double h = 0;
    for (int b = 0; b < FOOTPRINT_BINS + 2; b++) {
        h -= hu[b] > 0 ? hu[b] / (double)m * log(hu[b] / (double)m) : 0;
        h -= hv[b] > 0 ? hv[b] / (double)m * log(hv[b] / (double)m) : 0;
    }
    return h;
}

/* The stride through n points that looks at about FOOTPRINT_POINTS of them. */
static size_t footprint_step(size_t n)
{
    return n > FOOTPRINT_POINTS ? n / FOOTPRINT_POINTS : 1;
}

/* The points seen along up: level x and z of at most FOOTPRINT_POINTS + 1 of them, every
 * footprint_step-th through the array, into xz; returns how many. Only those higher along
 * up than above (-INFINITY: all of them). */
static size_t footprint_points(const float level[9], const float *xyz, size_t n, float above,
                               float *xz)
{
    size_t step = footprint_step(n), m = 0;
    for (size_t i = 0; i < n && m <= FOOTPRINT_POINTS; i += step)
        if (above == -INFINITY || dot3(level + 3, xyz + 3 * i) > above) {
            xz[2 * m] = dot3(level, xyz + 3 * i);
            xz[2 * m + 1] = dot3(level + 6, xyz + 3 * i);
            m++;
        }
    return m;
}

float sp_frame_footprint_yaw(const float level[9], const float *xyz, size_t n)
{
    float xz[2 * (FOOTPRINT_POINTS + 1)];
    size_t m = footprint_points(level, xyz, n, -INFINITY, xz);
    double cx = 0, cz = 0, r = 0;
    for (size_t i = 0; i < m; i++)
        cx += xz[2 * i], cz += xz[2 * i + 1];
    if (m == 0)
        return 0;
    cx /= (double)m, cz /= (double)m;
    for (size_t i = 0; i < m; i++) {
        xz[2 * i] -= (float)cx, xz[2 * i + 1] -= (float)cz;
        r = fmax(r, hypot(xz[2 * i], xz[2 * i + 1]));
    }
    if (!(r > 0))
        return 0;
    r *= 1.001; /* the farthest point inside the last bin */
    double best_h = INFINITY;
    float best = 0;
    for (int pass = 0; pass < 2; pass++) {
        float lo = pass ? best - 1.0f : 0.0f, hi = pass ? best + 1.0f : 90.0f;
        float inc = pass ? 0.1f : 1.0f;
        for (float deg = lo; deg < hi; deg += inc) {
            double h = footprint_entropy(xz, m, r, deg);
            if (h < best_h) {
                best_h = h;
                best = deg;
            }
        }
    }
    best = fmodf(best + 90.0f, 90.0f);
    return best * PI_F / 180;
}

/* The circle through the points weighted by keep (NULL: all) in the least-squares sense of
 * x^2 + z^2 + D x + E z + F = 0 (Kasa's fit: linear, and a half circle's arc, which is what
 * a scan sees of a round body, gives its centre well); 0 with the centre and radius, -1 when
 * the points are on a line or too few. */
static int fit_circle(const float *xz, size_t m, const unsigned char *keep, double *cx,
                      double *cz, double *radius)
{
    double a[3][4] = {{0}};
    size_t used = 0;
    for (size_t i = 0; i < m; i++) {
        if (keep && !keep[i])
            continue;
        double x = xz[2 * i], z = xz[2 * i + 1], row[4] = {x, z, 1, -(x * x + z * z)};
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 4; c++)
                a[r][c] += row[r] * row[c];
        used++;
    }
    if (used < 8)
        return -1;
    for (int col = 0; col < 3; col++) { /* Gauss-Jordan with partial pivoting */
        int piv = col;
        for (int r = col + 1; r < 3; r++)
            if (fabs(a[r][col]) > fabs(a[piv][col]))
                piv = r;
        if (fabs(a[piv][col]) < 1e-12 * (fabs(a[0][0]) + fabs(a[1][1]) + 1e-30))
            return -1;
        for (int c = 0; c < 4; c++) {
            double t = a[col][c];
            a[col][c] = a[piv][c];
            a[piv][c] = t;
        }
        for (int r = 0; r < 3; r++) {
            if (r == col)
                continue;
            double f = a[r][col] / a[col][col];
            for (int c = col; c < 4; c++)
                a[r][c] -= f * a[col][c];
        }
    }
    double d = a[0][3] / a[0][0], e = a[1][3] / a[1][1], f = a[2][3] / a[2][2];
    *cx = -d / 2, *cz = -e / 2;
    double r2 = *cx * *cx + *cz * *cz - f;
    if (!(r2 > 0))
        return -1;
    *radius = sqrt(r2);
    return 0;
}

/* What sticks out of a round footprint: beyond this share of the circle's radius, in at
 * least PROTRUSION_MIN_SHARE of the points, gathered on one side (the resultant of their
 * directions at least PROTRUSION_MIN_RESULTANT). A mug's handle reaches 20 to 100% of its
 * body's radius past it. */
#define PROTRUSION_RADIUS 1.15
#define PROTRUSION_MIN_SHARE 0.02
#define PROTRUSION_MIN_RESULTANT 0.8
#define PROTRUSION_SECTORS 36

/* sp_frame_protrusion_yaw on m projected points xz (at most FOOTPRINT_POINTS + 1). */
static int protrusion_of(const float *xz, size_t m, float *yaw)
{
    unsigned char keep[FOOTPRINT_POINTS + 1] = {0};
    double cx, cz, radius;
    if (fit_circle(xz, m, NULL, &cx, &cz, &radius))
        return 0;
    /* The body's outline: the farthest point in each of PROTRUSION_SECTORS directions about
     * the centre (a cup wider at its rim than at its foot fills a disc from above; its rim
     * is the outline). The circle is fitted again to the outline's points no farther out
     * than PROTRUSION_RADIUS times the sectors' median, which leaves the protrusion out. */
    for (int pass = 0; pass < 2; pass++) {
        double far_r[PROTRUSION_SECTORS], sorted[PROTRUSION_SECTORS];
        size_t far_i[PROTRUSION_SECTORS];
        int n_far = 0;
        for (int b = 0; b < PROTRUSION_SECTORS; b++)
            far_r[b] = -1;
        for (size_t i = 0; i < m; i++) {
            double dx = xz[2 * i] - cx, dz = xz[2 * i + 1] - cz, r = sqrt(dx * dx + dz * dz);
            int b = (int)((atan2(dz, dx) + 3.14159265358979) / (2 * 3.14159265358979) *
                          PROTRUSION_SECTORS);
            b = b < 0 ? 0 : b >= PROTRUSION_SECTORS ? PROTRUSION_SECTORS - 1 : b;
            if (r > far_r[b])
                far_r[b] = r, far_i[b] = i;
        }
        for (int b = 0; b < PROTRUSION_SECTORS; b++)
            if (far_r[b] >= 0)
                sorted[n_far++] = far_r[b];
        if (n_far < 8)
            return 0;
        double median = sp_median_in_place(sorted, (size_t)n_far);
        memset(keep, 0, m);
        for (int b = 0; b < PROTRUSION_SECTORS; b++)
            if (far_r[b] >= 0 && far_r[b] <= PROTRUSION_RADIUS * median)
                keep[far_i[b]] = 1;
        if (fit_circle(xz, m, keep, &cx, &cz, &radius))
            return 0;
    }
    double sx = 0, sz = 0, w = 0;
    size_t out = 0;
    for (size_t i = 0; i < m; i++) {
        double dx = xz[2 * i] - cx, dz = xz[2 * i + 1] - cz, r = sqrt(dx * dx + dz * dz);
        if (r <= PROTRUSION_RADIUS * radius)
            continue;
        double weight = r - radius; /* the farther out, the surer it is the protrusion */
        sx += weight * dx / r, sz += weight * dz / r, w += weight;
        out++;
    }
    if ((double)out < PROTRUSION_MIN_SHARE * (double)m || out < 8 ||
        hypot(sx, sz) < PROTRUSION_MIN_RESULTANT * w)
        return 0;
    /* footprint_entropy's and sp_frame_pose's turn takes direction phi to phi + yaw: the
     * protrusion lands on an axis at yaw = -phi (mod 90 degrees) */
    double phi = atan2(sz, sx) * 180 / 3.14159265358979;
    double deg = fmod(-phi, 90.0);
    *yaw = (float)((deg < 0 ? deg + 90 : deg) * 3.14159265358979 / 180);
    return 1;
}

/* The height along up under which lies the lowest FOOT_SHARE of the object (looked at on
 * the points footprint_points takes): above it, a cup without its saucer, a body without
 * a foot wider than itself. */
#define FOOT_SHARE 0.25
static float foot_height(const float level[9], const float *xyz, size_t n)
{
    size_t step = footprint_step(n);
    float lo = INFINITY, hi = -INFINITY;
    for (size_t i = 0; i < n; i += step) {
        float h = dot3(level + 3, xyz + 3 * i);
        lo = fminf(lo, h), hi = fmaxf(hi, h);
    }
    return lo + (float)FOOT_SHARE * (hi - lo);
}

int sp_frame_protrusion_yaw(const float level[9], const float *xyz, size_t n, float *yaw)
{
    float xz[2 * (FOOTPRINT_POINTS + 1)];
    if (protrusion_of(xz, footprint_points(level, xyz, n, -INFINITY, xz), yaw))
        return 1;
    /* a teacup's handle stays inside its saucer's circle: look above the foot */
    return protrusion_of(xz, footprint_points(level, xyz, n, foot_height(level, xyz, n), xz), yaw);
}

float sp_frame_angle_deg(const float a[3], const float b[3])
{
    return sp_updir_angle_deg(a, b);
}

float sp_frame_yaw_error_deg(float a, float b, int fold)
{
    double period = 2 * 3.14159265358979 / (fold < 1 ? 1 : fold);
    double d = fmod(fabs((double)a - b), period);
    if (d > period / 2)
        d = period - d;
    return (float)(d * 180 / 3.14159265358979);
}

/* Adds u (unit) unless an existing candidate is within 10 degrees of it. */
static void add_up(sp_frame_candidates *c, const float u[3])
{
    if (c->n == SP_FRAME_MAX_UPS)
        return;
    for (int i = 0; i < c->n; i++)
        if (dot3(c->up[i], u) > cosf(10.0f * PI_F / 180))
            return;
    memcpy(c->up[c->n++], u, 3 * sizeof *u);
}

/* Snaps u onto a signed axis of the caller's frame when within SP_FRAME_SNAP_DEG. */
static void snap(float u[3])
{
    for (int k = 0; k < 3; k++)
        if (fabsf(u[k]) > cosf(SP_FRAME_SNAP_DEG * PI_F / 180)) {
            float s = u[k] > 0 ? 1.0f : -1.0f;
            u[0] = u[1] = u[2] = 0;
            u[k] = s;
            return;
        }
}

/* Both ways of the three axes a (rows, unit). */
static void add_axes(sp_frame_candidates *c, const float a[9])
{
    for (int i = 0; i < 3; i++)
        for (int s = 0; s < 2; s++) {
            float u[3] = {a[3 * i], a[3 * i + 1], a[3 * i + 2]};
            if (s)
                u[0] = -u[0], u[1] = -u[1], u[2] = -u[2];
            snap(u);
            add_up(c, u);
        }
}

/* Axes from a normal: the normal, then the smallest rectangle's sides about it. */
static void axes_about(const float normal[3], const float *xyz, size_t n, float axes[9])
{
    float level[9];
    sp_frame_level(normal, level);
    float yaw = sp_frame_footprint_yaw(level, xyz, n), c = cosf(yaw), s = sinf(yaw);
    /* the rectangle's sides in the level frame are (c, -s) and (s, c) in (x, z) */
    for (int k = 0; k < 3; k++) {
        axes[k] = normal[k];
        axes[3 + k] = c * level[k] - s * level[6 + k];
        axes[6 + k] = s * level[k] + c * level[6 + k];
    }
}

int sp_frame_candidates_find(const float *xyz, size_t n, const float *given_up,
                             const float *sensor, sp_frame_candidates *out, sp_error *err)
{
    memset(out, 0, sizeof *out);
    if (!xyz || n < 8)
        return sp_fail(err, SP_EINVAL, "frame: %zu points, at least 8 needed", n);
    if (given_up) {
        float u[3] = {given_up[0], given_up[1], given_up[2]};
        if (unit3(u))
            return sp_fail(err, SP_EINVAL, "frame: the given up is a zero vector");
        memcpy(out->up[0], u, sizeof u);
        out->n = 1;
    } else {
        /* principal axes */
        double mean[3] = {0, 0, 0}, cov[9] = {0}, w[3], v[9], work[64];
        for (size_t i = 0; i < n; i++)
            for (int k = 0; k < 3; k++)
                mean[k] += xyz[3 * i + k] / (double)n;
        for (size_t i = 0; i < n; i++) {
            double d[3] = {xyz[3 * i] - mean[0], xyz[3 * i + 1] - mean[1], xyz[3 * i + 2] - mean[2]};
            for (int a = 0; a < 3; a++)
                for (int b = 0; b < 3; b++)
                    cov[3 * a + b] += d[a] * d[b] / (double)n;
        }
        if (!(cov[0] + cov[4] + cov[8] > 0))
            return sp_fail(err, SP_EINVAL, "frame: all points at one spot");
        float pca[9];
        if (sp_cmaes_symeig(3, cov, w, v, work) == 0) {
            for (int j = 0; j < 3; j++) /* column j of v: eigenvector j, ascending */
                for (int k = 0; k < 3; k++)
                    pca[3 * j + k] = (float)v[3 * k + j];
        } else {
            float id[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
            memcpy(pca, id, sizeof pca);
        }
        /* the caller's own axes first, exactly: robots' and cameras' frames are the
         * world's more often than not, and a data axis can be thrown off by a slanted
         * back or wing; data axes within 10 degrees of them add nothing */
        float id[9] = {1, 0, 0, 0, 1, 0, 0, 0, 1};
        add_axes(out, id);
        /* the dominant plane, any orientation, tolerance 1% of the scan's size */
        float diag = 2 * sqrtf((float)(cov[0] + cov[4] + cov[8]));
        sp_updir_options uo;
        sp_updir_options_default(&uo);
        uo.prior[0] = uo.prior[1] = uo.prior[2] = 0;
        uo.tolerance = 0.01f * diag;
        uo.iterations = 300;
        uo.max_samples = 4000;
        for (int k = 0; k < 3; k++)
            uo.sensor[k] = (float)mean[k] + diag;
        sp_plane plane;
        sp_error perr = {0};
        if (n >= SP_UPDIR_MIN_INLIERS * 2 && sp_updir_estimate(xyz, n, &uo, &plane, &perr) == 0 &&
            plane.inliers * 10 >= plane.sampled) {
            float axes[9];
            axes_about(plane.normal, xyz, n, axes);
            add_axes(out, axes);
            out->from_plane = 1;
        }
        /* principal axes, where they say something new */
        for (int j = 0; j < 3; j++) {
            int distinct = 1;
            for (int i = 0; i < out->n; i++)
                if (fabsf(dot3(out->up[i], pca + 3 * j)) > cosf(PCA_DISTINCT_DEG * PI_F / 180))
                    distinct = 0;
            if (distinct) {
                float axes[9];
                axes_about(pca + 3 * j, xyz, n, axes);
                add_axes(out, axes);
            }
        }
        /* the sensor looks down at objects, rarely from far below */
        if (sensor) {
            float c[3] = {(float)mean[0], (float)mean[1], (float)mean[2]}, d[3];
            for (int k = 0; k < 3; k++)
                d[k] = sensor[k] - c[k];
            if (unit3(d) == 0) {
                int kept = 0;
                for (int i = 0; i < out->n; i++)
                    if (dot3(out->up[i], d) >= -sinf(SENSOR_BELOW_DEG * PI_F / 180))
                        memmove(out->up[kept++], out->up[i], sizeof out->up[i]);
                if (kept > 0)
                    out->n = kept;
            }
        }
    }
    float c[3] = {0, 0, 0}, d[3];
    for (size_t i = 0; i < n; i++)
        for (int k = 0; k < 3; k++)
            c[k] += xyz[3 * i + k] / (float)n;
    int has_dir = 0;
    if (sensor) {
        for (int k = 0; k < 3; k++)
            d[k] = sensor[k] - c[k];
        has_dir = unit3(d) == 0;
    }
    for (int i = 0; i < out->n; i++) {
        const float *u = out->up[i];
        if (given_up)
            out->prior[i] = 1.0f;
        else if (has_dir) {
            /* the sensor's elevation over this up's horizon: 5 to 60 degrees is how
             * sensors look at objects; from the side or steeply above less often. The
             * three ups frames come with (mesh files +Y, ROS +Z, optical -Y) weigh alike:
             * with the sensor known, its elevation tells them apart, and an optical
             * frame's -Y weighed as a lying turn lost a quarter of its scans */
            float e = asinf(fmaxf(-1.0f, fminf(1.0f, dot3(u, d)))) * 180 / PI_F;
            out->prior[i] = e >= 5 && e <= 60 ? 1.0f : e > 60 ? 0.6f : 0.3f;
            out->prior[i] *= u[1] == 1 || u[2] == 1 || u[1] == -1 ? 1.0f : 0.8f;
        } else
            out->prior[i] = u[1] == 1 ? 1.0f : u[2] == 1 ? 0.95f : 0.6f;
    }
    for (int i = 0; i < out->n; i++) {
        out->yaw0[i] = out->yaw_protrusion[i] = 0;
        out->has_protrusion[i] = 0;
        if (!sp_frame_up_considered(out, i))
            continue;
        float level[9];
        sp_frame_level(out->up[i], level);
        out->yaw0[i] = sp_frame_footprint_yaw(level, xyz, n);
        out->has_protrusion[i] =
            (unsigned char)sp_frame_protrusion_yaw(level, xyz, n, &out->yaw_protrusion[i]);
    }
    return 0;
}

int sp_frame_up_considered(const sp_frame_candidates *fc, int u)
{
    float best = 0;
    for (int i = 0; i < fc->n; i++)
        best = fmaxf(best, fc->prior[i]);
    return fc->prior[u] >= SP_FRAME_CONSIDER_SHARE * best;
}

void sp_frame_pose(const float level[9], float yaw, double scale, const float *xyz, size_t n,
                   float pose[16])
{
    float c = cosf(yaw), s = sinf(yaw);
    float rot[9] = {c, 0, -s, 0, 1, 0, s, 0, c}; /* R(-yaw) about +Y, as sp_pose_from_box */
    float r[9];
    for (int i = 0; i < 3; i++)
        for (int j = 0; j < 3; j++)
            r[3 * i + j] = (float)scale * (rot[3 * i] * level[j] + rot[3 * i + 1] * level[3 + j] +
                                           rot[3 * i + 2] * level[6 + j]);
    float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (size_t p = 0; p < n; p++)
        for (int i = 0; i < 3; i++) {
            float v = dot3(r + 3 * i, xyz + 3 * p);
            lo[i] = v < lo[i] ? v : lo[i];
            hi[i] = v > hi[i] ? v : hi[i];
        }
    memset(pose, 0, 16 * sizeof *pose);
    for (int i = 0; i < 3; i++) {
        memcpy(pose + 4 * i, r + 3 * i, 3 * sizeof *r);
        pose[4 * i + 3] = n == 0 ? 0 : i == 1 ? -lo[1] : -0.5f * (lo[i] + hi[i]);
    }
    pose[15] = 1;
}
