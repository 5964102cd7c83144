/* The truncated distance field: distances against brute force, truncation, the grid's
 * placement, free-space carving, the unsigned mode, errors, threads and timing. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "field.h"
#include "rng.h"
#include "test.h"

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

static size_t vidx(int r, int x, int y, int z)
{
    return ((size_t)z * r + y) * r + x;
}

/* Brute-force min(d, tau) / tau at the centre of voxel (x, y, z). */
static double brute(const float *xyz, size_t n, const sp_field_grid *g, float trunc_vox, int x,
                    int y, int z)
{
    double c[3] = {g->lo[0] + (x + 0.5) * g->voxel, g->lo[1] + (y + 0.5) * g->voxel,
                   g->lo[2] + (z + 0.5) * g->voxel};
    double best = INFINITY;
    for (size_t i = 0; i < n; i++) {
        double dx = xyz[3 * i] - c[0], dy = xyz[3 * i + 1] - c[1], dz = xyz[3 * i + 2] - c[2];
        double d = dx * dx + dy * dy + dz * dz;
        best = d < best ? d : best;
    }
    double tau = trunc_vox * g->voxel;
    return fmin(sqrt(best), tau) / tau;
}

/* n points on the cap of a unit sphere facing +z (a partial scan of a ball), with noise. */
static float *sphere_cap(size_t n, uint64_t seed)
{
    float *p = malloc(3 * n * sizeof *p);
    if (!p)
        return NULL;
    sp_rng r;
    sp_rng_seed(&r, seed);
    for (size_t i = 0; i < n;) {
        double g[3] = {sp_rng_gauss(&r), sp_rng_gauss(&r), sp_rng_gauss(&r)};
        double l = sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
        if (g[2] / l < 0.2)
            continue;
        double rad = 1 + 0.003 * sp_rng_gauss(&r);
        for (int k = 0; k < 3; k++)
            p[3 * i + k] = (float)(rad * g[k] / l);
        i++;
    }
    return p;
}

TEST(field_grid_is_the_points_box_made_cubic_with_a_margin)
{
    float pts[] = {0, 0, 0, 2, 1, 0.5f, 1, 0.2f, 0.1f};
    sp_field_options o;
    sp_field_options_default(&o);
    CHECK_INT(o.resolution, 32);
    sp_field_grid g;
    REQUIRE(sp_field_grid_fit(pts, 3, &o, &g, NULL) == 0);
    /* Longest side 2 over 32 - 2 * 2 = 28 voxels, centred on (1, 0.5, 0.25). */
    CHECK_NEAR(g.voxel, 2.0 / 28, 1e-6);
    CHECK_NEAR(g.lo[0], 1 - 16 * 2.0 / 28, 1e-6);
    CHECK_NEAR(g.lo[1], 0.5 - 16 * 2.0 / 28, 1e-6);
    CHECK_NEAR(g.lo[2], 0.25 - 16 * 2.0 / 28, 1e-6);
    CHECK_INT(g.resolution, 32);
    o.resolution = 16;
    o.margin_voxels = 0;
    REQUIRE(sp_field_grid_fit(pts, 3, &o, &g, NULL) == 0);
    CHECK_NEAR(g.voxel, 2.0 / 16, 1e-6);
    CHECK_NEAR(g.lo[0], 0, 1e-6);
    CHECK_INT(sp_field_size(&o), 2 * 16 * 16 * 16);
}

TEST(field_distance_matches_brute_force_for_a_few_points)
{
    float pts[] = {0, 0, 0, 1, 0.3f, 0.2f, 0.5f, 0.9f, -0.4f, 0.2f, 0.25f, 0.8f, 0.7f, 0.1f, 0.0f};
    size_t n = 5;
    sp_field_options o;
    sp_field_options_default(&o);
    o.truncation_voxels = 6;    /* a wide band, so that propagation has work to do */
    size_t sz = sp_field_size(&o);
    float *f = malloc(sz * sizeof *f);
    REQUIRE(f);
    sp_error err = {0};
    REQUIRE(sp_field_build(pts, n, NULL, &o, f, &err) == 0);
    sp_field_grid g;
    REQUIRE(sp_field_grid_fit(pts, n, &o, &g, NULL) == 0);
    int R = o.resolution;
    double worst = 0;
    int below_one = 0;
    for (int z = 0; z < R; z++)
        for (int y = 0; y < R; y++)
            for (int x = 0; x < R; x++) {
                double want = brute(pts, n, &g, o.truncation_voxels, x, y, z);
                double got = f[vidx(R, x, y, z)];
                worst = fmax(worst, fabs(got - want));
                below_one += got < 1;
            }
    printf("    field_few_points_max_error_voxels: %.2e\n", worst * o.truncation_voxels);
    CHECK(worst * o.truncation_voxels < 1e-4);
    CHECK(below_one > 1000);     /* the band is really there */
    /* Without a sensor origin the mask is 1 everywhere. */
    int mask_ones = 0;
    for (size_t i = 0; i < sz / 2; i++)
        mask_ones += f[sz / 2 + i] == 1.0f;
    CHECK_INT(mask_ones, (int)(sz / 2));
    free(f);
}

TEST(field_distance_of_a_dense_partial_scan_is_within_a_small_part_of_a_voxel)
{
    size_t n = 20000;
    float *pts = sphere_cap(n, 5);
    REQUIRE(pts);
    sp_field_options o;
    sp_field_options_default(&o);
    float *f = malloc(sp_field_size(&o) * sizeof *f);
    REQUIRE(f);
    REQUIRE(sp_field_build(pts, n, NULL, &o, f, NULL) == 0);
    sp_field_grid g;
    REQUIRE(sp_field_grid_fit(pts, n, &o, &g, NULL) == 0);
    int R = o.resolution, samples = sp_test_quick() ? 300 : 3000;
    sp_rng r;
    sp_rng_seed(&r, 6);
    double worst = 0, sum = 0;
    int out_of_range = 0, truncated_wrong = 0;
    for (int s = 0; s < samples; s++) {
        int x = (int)sp_rng_below(&r, R), y = (int)sp_rng_below(&r, R), z = (int)sp_rng_below(&r, R);
        double want = brute(pts, n, &g, o.truncation_voxels, x, y, z);
        double got = f[vidx(R, x, y, z)];
        worst = fmax(worst, fabs(got - want));
        sum += fabs(got - want);
        out_of_range += !(got >= 0 && got <= 1);
        truncated_wrong += want == 1.0 && got != 1.0f;
    }
    printf("    field_20k_points_max_error_voxels: %.2e\n",
           worst * o.truncation_voxels);
    printf("    field_20k_points_mean_error_voxels: %.2e\n",
           sum / samples * o.truncation_voxels);
    CHECK(worst * o.truncation_voxels < 0.2);
    CHECK(sum / samples * o.truncation_voxels < 0.01);
    CHECK_INT(out_of_range, 0);
    CHECK_INT(truncated_wrong, 0);
    free(f);
    free(pts);
}

TEST(field_values_are_truncated_to_one_beyond_tau)
{
    /* Two points far apart: everything more than tau = 3 voxels from both is exactly 1,
     * the voxels holding them are below 1 / 3 (at most half a voxel diagonal away). */
    float pts[] = {0, 0, 0, 1, 1, 1};
    sp_field_options o;
    sp_field_options_default(&o);
    float *f = malloc(sp_field_size(&o) * sizeof *f);
    REQUIRE(f);
    REQUIRE(sp_field_build(pts, 2, NULL, &o, f, NULL) == 0);
    sp_field_grid g;
    REQUIRE(sp_field_grid_fit(pts, 2, &o, &g, NULL) == 0);
    int R = o.resolution, ones = 0, bad = 0;
    for (int z = 0; z < R; z++)
        for (int y = 0; y < R; y++)
            for (int x = 0; x < R; x++) {
                float v = f[vidx(R, x, y, z)];
                double want = brute(pts, 2, &g, o.truncation_voxels, x, y, z);
                bad += !(v >= 0 && v <= 1);
                bad += want >= 1 && v != 1.0f;
                ones += v == 1.0f;
            }
    CHECK_INT(bad, 0);
    CHECK(ones > R * R * R - 2 * 4 * 4 * 3.1416 * 27 / 3 - 50);   /* all but two balls */
    /* The point (0,0,0) sits at grid coordinate 2 (the margin) on each axis: the corner of
     * voxel (2,2,2), half a voxel diagonal from its centre. */
    CHECK_NEAR(f[vidx(R, 2, 2, 2)], sqrt(3.0) / 2 / 3, 1e-5);
    free(f);
}

TEST(field_carves_free_space_between_the_sensor_and_a_wall)
{
    /* A wall of points in z = 0, x and y in [-1, 1], seen from (0, 0, 5). */
    enum { S = 41 };
    float pts[3 * S * S];
    for (int i = 0; i < S; i++)
        for (int j = 0; j < S; j++) {
            float *p = pts + 3 * (i * S + j);
            p[0] = -1 + 2.0f * i / (S - 1);
            p[1] = -1 + 2.0f * j / (S - 1);
            p[2] = 0;
        }
    const float sensor[3] = {0, 0, 5};
    sp_field_options o;
    sp_field_options_default(&o);
    int R = o.resolution;
    size_t nv = (size_t)R * R * R;
    float *f = malloc(2 * sp_field_size(&o) * sizeof *f), *u = f + sp_field_size(&o);
    REQUIRE(f);
    REQUIRE(sp_field_build(pts, S * S, sensor, &o, f, NULL) == 0);
    REQUIRE(sp_field_build(pts, S * S, NULL, &o, u, NULL) == 0);
    sp_field_grid g;
    REQUIRE(sp_field_grid_fit(pts, S * S, &o, &g, NULL) == 0);
    /* The wall lies on the boundary between voxel layers z = 15 and z = 16; the grid
     * spans z in [-16 h, 16 h]. In front (z >= 17) within the cone from the sensor to the
     * wall's edge: free. Behind (z <= 14): unknown. */
    int free_front = 0, front = 0, unknown_back = 0, back = 0, bad_sign = 0;
    for (int z = 0; z < R; z++)
        for (int y = 0; y < R; y++)
            for (int x = 0; x < R; x++) {
                size_t i = vidx(R, x, y, z);
                float cx = g.lo[0] + (x + 0.5f) * g.voxel, cy = g.lo[1] + (y + 0.5f) * g.voxel;
                float cz = g.lo[2] + (z + 0.5f) * g.voxel;
                /* Inside the cone, with half a voxel diagonal to spare. */
                float half = 1.0f * (5 - cz) / 5 - 0.9f * g.voxel;
                int in_cone = fabsf(cx) < half && fabsf(cy) < half;
                if (z >= 17 && in_cone) {
                    front++;
                    free_front += f[nv + i] == 1.0f && f[i] > 0;
                }
                if (z <= 14) {
                    back++;
                    unknown_back += f[nv + i] == 0.0f && f[i] < 0;
                }
                /* Signs follow the mask, and |signed| is the unsigned field. */
                bad_sign += (f[nv + i] == 0.0f) != (f[i] < 0);
                bad_sign += fabsf(f[i]) != u[i];
                bad_sign += u[nv + i] != 1.0f;
            }
    CHECK(front > 5000);
    CHECK_INT(free_front, front);
    CHECK_INT(unknown_back, back);
    CHECK_INT(bad_sign, 0);
    /* Just behind the wall the value is small and negative, in front small and
     * positive: the sign changes across the observed surface. */
    double behind = brute(pts, S * S, &g, o.truncation_voxels, 16, 16, 14);
    double front_v = brute(pts, S * S, &g, o.truncation_voxels, 16, 16, 17);
    CHECK(behind > 0.45 && behind < 0.55);
    CHECK_NEAR(f[vidx(R, 16, 16, 14)], -behind, 1e-5);
    CHECK_NEAR(f[vidx(R, 16, 16, 17)], front_v, 1e-5);
    /* The wall's own voxels hold points: known. */
    CHECK_NEAR(f[nv + vidx(R, 16, 16, 16)], 1.0, 0);
    /* A top corner outside the cone, beside the wall, is not seen. */
    CHECK_NEAR(f[nv + vidx(R, R - 1, R - 1, R - 1)], 0.0, 0);
    CHECK_NEAR(f[vidx(R, R - 1, R - 1, R - 1)], -1.0, 0);
    free(f);
}

TEST(field_one_ray_per_half_voxel_cell_carves_almost_what_every_ray_does)
{
    size_t n = 20000;
    float *pts = sphere_cap(n, 12);
    REQUIRE(pts);
    const float sensor[3] = {0.3f, 0.8f, 3.5f};
    sp_field_options o;
    sp_field_options_default(&o);
    size_t sz = sp_field_size(&o), nv = sz / 2;
    float *a = malloc(sz * sizeof *a), *b = malloc(sz * sizeof *b);
    REQUIRE(a && b);
    REQUIRE(sp_field_build(pts, n, sensor, &o, a, NULL) == 0);
    o.carve_every_point = 1;
    REQUIRE(sp_field_build(pts, n, sensor, &o, b, NULL) == 0);
    size_t known_all = 0, known_fewer = 0, extra = 0;
    for (size_t i = 0; i < nv; i++) {
        known_all += b[nv + i] == 1.0f;
        known_fewer += a[nv + i] == 1.0f;
        extra += a[nv + i] == 1.0f && b[nv + i] != 1.0f;
    }
    printf("    field_carve_known_every_ray: %zu\n", known_all);
    printf("    field_carve_known_per_half_voxel: %zu\n", known_fewer);
    CHECK_INT(extra, 0);    /* fewer rays never carve more */
    CHECK(known_all > 3000);
    CHECK((double)(known_all - known_fewer) < 0.02 * (double)known_all);
    free(a);
    free(b);
    free(pts);
}

/* The frame search classifies a turn and its half turn; the second field is the first's
 * mirrored (sp_field_half_turn) instead of a second build. */
TEST(field_half_turn_is_the_field_of_the_points_turned_half_about_y)
{
    size_t n = 4000;
    float *pts = sphere_cap(n, 21), *turned = malloc(3 * n * sizeof *turned);
    REQUIRE(pts && turned);
    for (size_t i = 0; i < n; i++) {   /* off centre and squashed: no symmetry of its own */
        pts[3 * i] = 0.7f * pts[3 * i] + 0.3f;
        pts[3 * i + 1] += 0.1f;
        turned[3 * i] = -pts[3 * i];
        turned[3 * i + 1] = pts[3 * i + 1];
        turned[3 * i + 2] = -pts[3 * i + 2];
    }
    const float sensor[3] = {0.6f, 0.9f, 3.5f}, sensor_turned[3] = {-0.6f, 0.9f, -3.5f};
    sp_field_options o;
    sp_field_options_default(&o);
    size_t sz = sp_field_size(&o), nv = sz / 2;
    float *a = malloc(sz * sizeof *a), *b = malloc(sz * sizeof *b), *c = malloc(sz * sizeof *c);
    REQUIRE(a && b && c);
    REQUIRE(sp_field_build(pts, n, sensor, &o, a, NULL) == 0);
    REQUIRE(sp_field_build(turned, n, sensor_turned, &o, b, NULL) == 0);
    sp_field_half_turn(a, o.resolution, c);
    /* The distances' raster sweeps run in one order on either grid, so the few voxels
     * they leave inexact (see field.h) are not all the same ones: there the mirrored field
     * may differ from the built one, and both are as near the true distance as a build */
    sp_field_grid g;
    REQUIRE(sp_field_grid_fit(turned, n, &o, &g, NULL) == 0);
    int R = o.resolution;
    size_t mask_differs = 0, known = 0, off = 0;
    double worst_mirrored = 0;
    for (int z = 0; z < R; z++)
        for (int y = 0; y < R; y++)
            for (int x = 0; x < R; x++) {
                size_t i = vidx(R, x, y, z);
                known += b[nv + i] == 1.0f;
                mask_differs += b[nv + i] != c[nv + i];
                if (fabsf(b[i] - c[i]) <= 1e-5f)
                    continue;
                off++;
                double want = brute(turned, n, &g, o.truncation_voxels, x, y, z);
                worst_mirrored = fmax(worst_mirrored, fabs(fabsf(c[i]) - want));
            }
    printf("    field_half_turn_mask_differs: %zu of %zu known\n", mask_differs, known);
    printf("    field_half_turn_distance_differs: %zu of %zu voxels\n", off, nv);
    printf("    field_half_turn_there_max_error_voxels: %.3f\n",
           worst_mirrored * o.truncation_voxels);
    CHECK(known > 1000);
    CHECK((double)mask_differs < 0.005 * (double)known);
    CHECK((double)off < 0.01 * (double)nv);
    CHECK(worst_mirrored * o.truncation_voxels < 0.2);
    /* and it is not the identity: the cap is off centre */
    size_t moved = 0;
    for (size_t i = 0; i < nv; i++)
        moved += a[i] != c[i];
    CHECK(moved > nv / 10);
    free(a);
    free(b);
    free(c);
    free(turned);
    free(pts);
}

TEST(field_with_caller_grid_and_workspace_matches_the_fitted_build)
{
    size_t n = 3000;
    float *pts = sphere_cap(n, 8);
    REQUIRE(pts);
    const float sensor[3] = {0.2f, 0.3f, 4.0f};
    sp_field_options o;
    sp_field_options_default(&o);
    o.resolution = 24;
    size_t sz = sp_field_size(&o), ws = sp_field_work_size(&o);
    float *a = malloc(sz * sizeof *a), *b = malloc(sz * sizeof *b);
    void *work = malloc(ws);
    REQUIRE(a && b && work);
    REQUIRE(sp_field_build(pts, n, sensor, &o, a, NULL) == 0);
    sp_field_grid g;
    REQUIRE(sp_field_grid_fit(pts, n, &o, &g, NULL) == 0);
    memset(b, 0xff, sz * sizeof *b);
    REQUIRE(sp_field_build_in(pts, n, sensor, &o, &g, work, ws, b, NULL) == 0);
    CHECK(memcmp(a, b, sz * sizeof *a) == 0);
    /* A grid that cuts off half the points: the points outside still count as nearest
     * points, so a voxel at the cut sees them. */
    sp_field_grid half = g;
    half.lo[0] += 0.5f * g.voxel * o.resolution;
    REQUIRE(sp_field_build_in(pts, n, sensor, &o, &half, work, ws, b, NULL) == 0);
    int R = o.resolution, worst_ok = 1;
    for (int z = 0; z < R; z += 3)
        for (int y = 0; y < R; y += 3) {
            double want = brute(pts, n, &half, o.truncation_voxels, 0, y, z);
            worst_ok &= fabs(fabsf(b[vidx(R, 0, y, z)]) - want) < 0.02;
        }
    CHECK(worst_ok);
    free(a);
    free(b);
    free(work);
    free(pts);
}

TEST(field_refuses_bad_input_and_leaves_the_output_alone)
{
    float pts[] = {0, 0, 0, 1, 1, 1};
    sp_field_options o;
    sp_field_options_default(&o);
    size_t sz = sp_field_size(&o);
    float *f = malloc(sz * sizeof *f);
    REQUIRE(f);
    for (size_t i = 0; i < sz; i++)
        f[i] = 7;
    sp_error err = {0};
    CHECK_INT(sp_field_build(pts, 0, NULL, &o, f, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "no points") != NULL);
    float same[] = {1, 2, 3, 1, 2, 3};
    CHECK_INT(sp_field_build(same, 2, NULL, &o, f, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "coincide") != NULL);
    float bad[] = {0, 0, 0, 1, NAN, 1};
    CHECK_INT(sp_field_build(bad, 2, NULL, &o, f, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "point 1") != NULL);
    float origin[3] = {0, INFINITY, 0};
    CHECK_INT(sp_field_build(pts, 2, origin, &o, f, &err), SP_EINVAL);
    sp_field_options w = o;
    w.resolution = 2;
    CHECK_INT(sp_field_build(pts, 2, NULL, &w, f, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "resolution 2") != NULL);
    w = o;
    w.margin_voxels = 16;
    CHECK_INT(sp_field_build(pts, 2, NULL, &w, f, &err), SP_EINVAL);
    w = o;
    w.truncation_voxels = 0;
    CHECK_INT(sp_field_build(pts, 2, NULL, &w, f, &err), SP_EINVAL);
    char small[64];
    CHECK_INT(sp_field_build_in(pts, 2, NULL, &o, NULL, small, sizeof small, f, &err),
              SP_EINVAL);
    CHECK(strstr(err.msg, "workspace") != NULL);
    int untouched = 1;
    for (size_t i = 0; i < sz; i++)
        untouched &= f[i] == 7;
    CHECK(untouched);
    free(f);
}

TEST(field_builds_from_threads_match_serial_builds)
{
    size_t n = 4000;
    float *pts = sphere_cap(n, 9);
    REQUIRE(pts);
    sp_field_options o;
    sp_field_options_default(&o);
    size_t sz = sp_field_size(&o);
    enum { K = 8 };
    float *serial = malloc(K * sz * sizeof *serial), *threaded = malloc(K * sz * sizeof *threaded);
    REQUIRE(serial && threaded);
    int rc = 0;
    for (int k = 0; k < K; k++) {
        float origin[3] = {0.1f * k, 0.5f, 3.0f};
        rc |= sp_field_build(pts, n - 100 * k, origin, &o, serial + k * sz, NULL);
    }
#pragma omp parallel for reduction(| : rc)
    for (int k = 0; k < K; k++) {
        float origin[3] = {0.1f * k, 0.5f, 3.0f};
        rc |= sp_field_build(pts, n - 100 * k, origin, &o, threaded + k * sz, NULL);
    }
    CHECK_INT(rc, 0);
    CHECK(memcmp(serial, threaded, K * sz * sizeof *serial) == 0);
    free(serial);
    free(threaded);
    free(pts);
}

TEST(field_timing_32_cubed_from_20k_points)
{
    size_t n = 20000;
    float *pts = sphere_cap(n, 10);
    REQUIRE(pts);
    const float sensor[3] = {0.3f, 0.8f, 3.5f};
    sp_field_options o;
    sp_field_options_default(&o);
    size_t sz = sp_field_size(&o), ws = sp_field_work_size(&o);
    float *f = malloc(sz * sizeof *f);
    void *work = malloc(ws);
    REQUIRE(f && work);
    int reps = sp_test_quick() ? 3 : 30;
    for (int mode = 2; mode >= 0; mode--) {
        int signed_field = mode > 0;
        o.carve_every_point = mode == 2;
        double best = INFINITY, total = 0;
        for (int r = 0; r < reps; r++) {
            double t0 = now_s();
            int rc = sp_field_build_in(pts, n, signed_field ? sensor : NULL, &o, NULL, work, ws,
                                       f, NULL);
            double t = now_s() - t0;
            REQUIRE(rc == 0);
            best = fmin(best, t);
            total += t;
        }
        const char *kind = mode == 2 ? "signed_every_ray" : signed_field ? "signed" : "unsigned";
        printf("    field_32_20k_%s_ms: %.3f\n", kind, 1e3 * total / reps);
        printf("    field_32_20k_%s_best_ms: %.3f\n", kind, 1e3 * best);
    }
    /* A scan at the training resolution has one to four thousand points. */
    double best = INFINITY;
    for (int r = 0; r < reps; r++) {
        o.carve_every_point = 0;
        double t0 = now_s();
        REQUIRE(sp_field_build_in(pts, 2000, sensor, &o, NULL, work, ws, f, NULL) == 0);
        best = fmin(best, now_s() - t0);
    }
    printf("    field_32_2k_signed_best_ms: %.3f\n", 1e3 * best);
    free(f);
    free(work);
    free(pts);
}
