#include "updir.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "orderstats.h"
#include "rng.h"

void sp_updir_options_default(sp_updir_options *o)
{
    memset(o, 0, sizeof *o);
    o->iterations = 400;
    o->tolerance = 0.025f;
    o->prior[1] = -1.0f;
    o->max_tilt_deg = 45.0f;
    o->max_samples = 20000;
    o->seed = 1;
    o->normal_step = 3;
    o->normal_max_deg = 30.0f;
}

static int finite3p(const float *p)
{
    return isfinite(p[0]) && isfinite(p[1]) && isfinite(p[2]);
}

static float dot3(const float *a, const float *b)
{
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
}

static float norm3(const float *a)
{
    return sqrtf(dot3(a, a));
}

float sp_updir_angle_deg(const float a[3], const float b[3])
{
    float na = norm3(a), nb = norm3(b);
    if (!(na > 0) || !(nb > 0))
        return 180.0f;
    float c = dot3(a, b) / (na * nb);
    c = c > 1 ? 1 : c < -1 ? -1 : c;
    return acosf(c) * (180.0f / 3.14159265358979f);
}

/* Eigenvector of the smallest eigenvalue of a symmetric 3x3 matrix (cyclic Jacobi). */
static void smallest_eigenvector(double a[3][3], float out[3])
{
    double v[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
    for (int sweep = 0; sweep < 32; sweep++) {
        double off = fabs(a[0][1]) + fabs(a[0][2]) + fabs(a[1][2]);
        if (off < 1e-18)
            break;
        for (int p = 0; p < 2; p++)
            for (int q = p + 1; q < 3; q++) {
                if (fabs(a[p][q]) < 1e-30)
                    continue;
                double theta = (a[q][q] - a[p][p]) / (2 * a[p][q]);
                double t = (theta >= 0 ? 1 : -1) / (fabs(theta) + sqrt(theta * theta + 1));
                double c = 1 / sqrt(t * t + 1), s = t * c;
                for (int k = 0; k < 3; k++) { /* a <- J^T a J */
                    double akp = a[k][p], akq = a[k][q];
                    a[k][p] = c * akp - s * akq;
                    a[k][q] = s * akp + c * akq;
                }
                for (int k = 0; k < 3; k++) {
                    double apk = a[p][k], aqk = a[q][k];
                    a[p][k] = c * apk - s * aqk;
                    a[q][k] = s * apk + c * aqk;
                }
                for (int k = 0; k < 3; k++) {
                    double vkp = v[k][p], vkq = v[k][q];
                    v[k][p] = c * vkp - s * vkq;
                    v[k][q] = s * vkp + c * vkq;
                }
            }
    }
    int m = 0;
    for (int k = 1; k < 3; k++)
        if (a[k][k] < a[m][m])
            m = k;
    for (int k = 0; k < 3; k++)
        out[k] = (float)v[k][m];
}

/* Turns the plane (n, d) so that the sensor is on its positive side; returns the tilt. */
static float orient(float n[3], float *d, const sp_updir_options *o)
{
    if (dot3(n, o->sensor) + *d < 0) {
        for (int k = 0; k < 3; k++)
            n[k] = -n[k];
        *d = -*d;
    }
    return norm3(o->prior) > 0 ? sp_updir_angle_deg(n, o->prior) : 0.0f;
}

/* A sampled point is on the plane when within tol and, where its local normal is known
 * (nrm not NULL), facing the plane's way within acos(cos_max). */
static int on_plane(const float *p, const float *nrm, const float n[3], float d, float tol,
                    float cos_max)
{
    if (fabsf(dot3(n, p) + d) > tol)
        return 0;
    return !nrm || fabsf(dot3(nrm, n)) >= cos_max;
}

static size_t count_inliers(const float *pts, const float *nrm, size_t m, const float n[3],
                            float d, float tol, float cos_max)
{
    size_t c = 0;
    for (size_t i = 0; i < m; i++)
        c += on_plane(pts + 3 * i, nrm ? nrm + 3 * i : NULL, n, d, tol, cos_max);
    return c;
}

/* The surface normal at pixel i of an organised frame, from the points step pixels away
 * left, right, above and below; 0 when one of them is missing. */
int sp_updir_pixel_normal(const float *xyz, uint32_t w, uint32_t h, size_t i, int step,
                          float out[3])
{
    size_t r = i / w, c = i % w, s = (size_t)step;
    if (r < s || c < s || r + s >= h || c + s >= w)
        return 0;
    const float *l = xyz + 3 * (i - s), *rt = xyz + 3 * (i + s), *up = xyz + 3 * (i - s * w),
                *dn = xyz + 3 * (i + s * w);
    if (!finite3p(l) || !finite3p(rt) || !finite3p(up) || !finite3p(dn))
        return 0;
    float a[3] = {rt[0] - l[0], rt[1] - l[1], rt[2] - l[2]};
    float b[3] = {dn[0] - up[0], dn[1] - up[1], dn[2] - up[2]};
    float n[3] = {a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]};
    float len = norm3(n);
    if (!(len > 0))
        return 0;
    for (int k = 0; k < 3; k++)
        out[k] = n[k] / len;
    return 1;
}

int sp_updir_estimate(const float *xyz, size_t n, const sp_updir_options *opt, sp_plane *out,
                      sp_error *err)
{
    sp_updir_options defaults;
    if (!opt) {
        sp_updir_options_default(&defaults);
        opt = &defaults;
    }
    memset(out, 0, sizeof *out);
    if (opt->iterations < 1 || opt->iterations > 1000000 || !(opt->tolerance > 0) ||
        !isfinite(opt->tolerance) || !(opt->max_tilt_deg > 0) || opt->max_tilt_deg > 180 ||
        opt->max_samples < 3)
        return sp_fail(err, SP_EINVAL, "up estimate: options out of range (iterations %d, "
                       "tolerance %g, max_tilt_deg %g, max_samples %zu)", opt->iterations,
                       opt->tolerance, opt->max_tilt_deg, opt->max_samples);
    size_t valid = 0;
    for (size_t i = 0; i < n; i++)
        valid += isfinite(xyz[3 * i]) && isfinite(xyz[3 * i + 1]) && isfinite(xyz[3 * i + 2]);
    if (valid < SP_UPDIR_MIN_INLIERS)
        return sp_fail(err, SP_EINVAL, "up estimate: %zu valid point%s of %zu, at least %d "
                       "needed to find a support plane", valid, valid == 1 ? "" : "s", n,
                       SP_UPDIR_MIN_INLIERS);
    /* a sample of the valid points, every k-th from a random phase (keeps spatial spread) */
    size_t m = valid < opt->max_samples ? valid : opt->max_samples;
    int organised = opt->width && opt->height && (size_t)opt->width * opt->height == n &&
                    opt->normal_step > 0;
    float cos_max = cosf(opt->normal_max_deg * 3.14159265f / 180.0f);
    /* owned here, freed before return; nrm only for organised frames */
    float *pts = malloc(3 * m * sizeof *pts), *nrm = organised ? malloc(3 * m * sizeof *nrm) : NULL;
    if (!pts || (organised && !nrm)) {
        free(pts);
        free(nrm);
        return sp_fail(err, SP_ENOMEM, "up estimate: no memory for %zu points", m);
    }
    sp_rng r;
    sp_rng_seed(&r, opt->seed);
    double stride = (double)valid / (double)m, next = stride * sp_rng_uniform(&r);
    size_t k = 0, seen = 0;
    for (size_t i = 0; i < n && k < m; i++) {
        const float *p = xyz + 3 * i;
        if (!(isfinite(p[0]) && isfinite(p[1]) && isfinite(p[2])))
            continue;
        if ((double)seen++ >= next) {
            next += stride;
            if (organised) {
                float q[3];
                if (!sp_updir_pixel_normal(xyz, opt->width, opt->height, i, opt->normal_step, q))
                    continue; /* no surface to judge: left out */
                memcpy(nrm + 3 * k, q, sizeof q);
            }
            memcpy(pts + 3 * k++, p, 3 * sizeof *p);
        }
    }
    m = k;
    if (m < 3) {
        free(pts);
        free(nrm);
        return sp_fail(err, SP_EINVAL, "up estimate: %zu valid points of %zu, but no surface "
                       "normal could be had from their pixel neighbours", valid, n);
    }
    float best_n[3] = {0, 0, 0}, best_d = 0;
    size_t best = 0;
    for (int it = 0; it < opt->iterations; it++) {
        const float *a = pts + 3 * sp_rng_below(&r, m), *b = pts + 3 * sp_rng_below(&r, m),
                    *c = pts + 3 * sp_rng_below(&r, m);
        float u[3] = {b[0] - a[0], b[1] - a[1], b[2] - a[2]};
        float v[3] = {c[0] - a[0], c[1] - a[1], c[2] - a[2]};
        float nn[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2],
                       u[0] * v[1] - u[1] * v[0]};
        float len = norm3(nn);
        if (!(len > 1e-9f))
            continue;
        for (int j = 0; j < 3; j++)
            nn[j] /= len;
        float d = -dot3(nn, a);
        if (orient(nn, &d, opt) > opt->max_tilt_deg)
            continue;
        size_t c_in = count_inliers(pts, nrm, m, nn, d, opt->tolerance, cos_max);
        if (c_in > best) {
            best = c_in;
            memcpy(best_n, nn, sizeof best_n);
            best_d = d;
        }
    }
    if (best < SP_UPDIR_MIN_INLIERS) {
        free(pts);
        free(nrm);
        return sp_fail(err, SP_EINVAL, "up estimate: no support plane within %.0f degrees of "
                       "the prior up (%g %g %g): the best held %zu of %zu sampled points, at "
                       "least %d needed", opt->max_tilt_deg, opt->prior[0], opt->prior[1],
                       opt->prior[2], best, m, SP_UPDIR_MIN_INLIERS);
    }
    /* least-squares refit on the inliers, twice (the refit may gather a few more) */
    for (int round = 0; round < 2; round++) {
        double mean[3] = {0, 0, 0}, cov[3][3] = {{0}};
        size_t c_in = 0;
        for (size_t i = 0; i < m; i++) {
            const float *p = pts + 3 * i;
            if (!on_plane(p, nrm ? nrm + 3 * i : NULL, best_n, best_d, opt->tolerance, cos_max))
                continue;
            for (int j = 0; j < 3; j++)
                mean[j] += p[j];
            c_in++;
        }
        for (int j = 0; j < 3; j++)
            mean[j] /= (double)c_in;
        for (size_t i = 0; i < m; i++) {
            const float *p = pts + 3 * i;
            if (!on_plane(p, nrm ? nrm + 3 * i : NULL, best_n, best_d, opt->tolerance, cos_max))
                continue;
            double q[3] = {p[0] - mean[0], p[1] - mean[1], p[2] - mean[2]};
            for (int a = 0; a < 3; a++)
                for (int b = 0; b < 3; b++)
                    cov[a][b] += q[a] * q[b];
        }
        float nn[3];
        smallest_eigenvector(cov, nn);
        float len = norm3(nn);
        if (!(len > 0))
            break;
        for (int j = 0; j < 3; j++)
            nn[j] /= len;
        float mf[3] = {(float)mean[0], (float)mean[1], (float)mean[2]};
        float d = -dot3(nn, mf);
        orient(nn, &d, opt);
        if (sp_updir_angle_deg(nn, best_n) > 10.0f) /* a refit that runs away is not kept */
            break;
        memcpy(best_n, nn, sizeof best_n);
        best_d = d;
    }
    memcpy(out->normal, best_n, sizeof out->normal);
    out->d = best_d;
    out->inliers = count_inliers(pts, nrm, m, best_n, best_d, opt->tolerance, cos_max);
    out->sampled = m;
    out->tilt_deg = norm3(opt->prior) > 0 ? sp_updir_angle_deg(best_n, opt->prior) : 0.0f;
    /* noise: the points within three tolerances of the plane (and facing its way), each
     * |distance| / r^2; the median, scaled to a Gaussian's sigma */
    float *ratio = malloc((m + 1) * sizeof *ratio); /* owned here */
    size_t nr = 0;
    for (size_t i = 0; ratio && i < m; i++) {
        const float *p = pts + 3 * i;
        float dist = fabsf(dot3(best_n, p) + best_d);
        if (dist > 3 * opt->tolerance || (nrm && fabsf(dot3(nrm + 3 * i, best_n)) < cos_max))
            continue;
        float q[3] = {p[0] - opt->sensor[0], p[1] - opt->sensor[1], p[2] - opt->sensor[2]};
        float r2 = dot3(q, q);
        if (r2 > 1e-6f)
            ratio[nr++] = dist / r2;
    }
    if (nr >= SP_UPDIR_MIN_INLIERS) {
        sp_sort_floats(ratio, nr);
        size_t kth = nr / 2;
        out->noise_k = 1.4826f * ratio[kth];
    }
    free(ratio);
    free(pts);
    free(nrm);
    return 0;
}
