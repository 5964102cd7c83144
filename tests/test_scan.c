/* The bounding-volume hierarchy (bvh_*) and the virtual depth camera (scan_*). Meshes are
 * built here: a labelled box, a soup of random triangles, a bumpy sphere of 10k faces. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "bvh.h"
#include "geometry.h"
#include "mesh.h"
#include "rng.h"
#include "scan.h"
#include "test.h"

static double now_s(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return t.tv_sec + 1e-9 * t.tv_nsec;
}

/* Side labels of the box, in the order make_box gives them. */
static const char *const side_names[6] = {"px", "nx", "py", "ny", "pz", "nz"};

/* Appends the axis-aligned box [lo, hi] as 12 triangles, each side labelled by
 * side_names (with a prefix, so that two boxes can keep their labels apart). */
static int add_box(sp_mesh *m, const float lo[3], const float hi[3], const char *prefix)
{
    uint32_t base = (uint32_t)m->n_vertices;
    for (int i = 0; i < 8; i++) {
        float x = i & 1 ? hi[0] : lo[0], y = i & 2 ? hi[1] : lo[1], z = i & 4 ? hi[2] : lo[2];
        if (sp_mesh_add_vertex(m, x, y, z, NULL, NULL))
            return -1;
    }
    /* Corners of each side as bit patterns: fixed axis bit set (p) or clear (n). */
    for (int s = 0; s < 6; s++) {
        int axis = s / 2, bit = 1 << axis, set = s % 2 == 0;
        int others[2], k = 0;
        for (int a = 0; a < 3; a++)
            if (a != axis)
                others[k++] = 1 << a;
        int c0 = set ? bit : 0;
        int q[4] = {c0, c0 | others[0], c0 | others[0] | others[1], c0 | others[1]};
        char name[32];
        snprintf(name, sizeof name, "%s%s", prefix, side_names[s]);
        int label = sp_mesh_label(m, name, NULL);
        if (label < 0)
            return -1;
        if (sp_mesh_add_face(m, base + q[0], base + q[1], base + q[2], label, NULL) ||
            sp_mesh_add_face(m, base + q[0], base + q[2], base + q[3], label, NULL))
            return -1;
    }
    return 0;
}

static const float unit_lo[3] = {-0.5f, -0.5f, -0.5f}, unit_hi[3] = {0.5f, 0.5f, 0.5f};

/* Into an empty mesh: a sphere of radius about 1 with bumps, stacks x slices quads (two triangles each, fans
 * at the poles): 2 * slices * (stacks - 1) faces. */
static int make_bumpy_sphere(sp_mesh *m, int stacks, int slices)
{
    const double pi = 3.14159265358979323846;
    if (m->n_vertices != 0 || sp_mesh_add_vertex(m, 0, 1, 0, NULL, NULL))
        return -1;
    int lab = sp_mesh_label(m, "surface", NULL);
    for (int i = 1; i < stacks; i++)
        for (int j = 0; j < slices; j++) {
            double th = pi * i / stacks, ph = 2 * pi * j / slices;
            double r = 1 + 0.1 * sin(5 * th) * sin(4 * ph);
            if (sp_mesh_add_vertex(m, (float)(r * sin(th) * cos(ph)), (float)(r * cos(th)),
                                   (float)(r * sin(th) * sin(ph)), NULL, NULL))
                return -1;
        }
    uint32_t bottom;
    if (sp_mesh_add_vertex(m, 0, -1, 0, &bottom, NULL))
        return -1;
#define RING(i, j) ((uint32_t)(1 + ((i) - 1) * slices + ((j) % slices)))
    for (int j = 0; j < slices; j++) {
        if (sp_mesh_add_face(m, 0, RING(1, j + 1), RING(1, j), lab, NULL) ||
            sp_mesh_add_face(m, bottom, RING(stacks - 1, j), RING(stacks - 1, j + 1), lab,
                             NULL))
            return -1;
        for (int i = 1; i < stacks - 1; i++)
            if (sp_mesh_add_face(m, RING(i, j), RING(i, j + 1), RING(i + 1, j + 1), lab,
                                 NULL) ||
                sp_mesh_add_face(m, RING(i, j), RING(i + 1, j + 1), RING(i + 1, j), lab, NULL))
                return -1;
    }
#undef RING
    return 0;
}

/* Random triangles in about [0, 1]^3: centres uniform, corners within 0.15 of them. */
static int make_soup(sp_mesh *m, int n, uint64_t seed)
{
    sp_rng r;
    sp_rng_seed(&r, seed);
    int lab = sp_mesh_label(m, "soup", NULL);
    for (int t = 0; t < n; t++) {
        double c[3] = {sp_rng_uniform(&r), sp_rng_uniform(&r), sp_rng_uniform(&r)};
        uint32_t idx[3];
        for (int k = 0; k < 3; k++)
            if (sp_mesh_add_vertex(m, (float)(c[0] + 0.3 * (sp_rng_uniform(&r) - 0.5)),
                                   (float)(c[1] + 0.3 * (sp_rng_uniform(&r) - 0.5)),
                                   (float)(c[2] + 0.3 * (sp_rng_uniform(&r) - 0.5)), &idx[k],
                                   NULL))
                return -1;
        if (sp_mesh_add_face(m, idx[0], idx[1], idx[2], lab, NULL))
            return -1;
    }
    return 0;
}

/* An independent reference in double precision: plane hit, then inside-test by the signs
 * of the three edge functions. Returns t or INFINITY. */
static double ref_ray_triangle(const double o[3], const double d[3], const float *a,
                               const float *b, const float *c)
{
    double e1[3], e2[3], n[3];
    for (int k = 0; k < 3; k++) {
        e1[k] = (double)b[k] - a[k];
        e2[k] = (double)c[k] - a[k];
    }
    n[0] = e1[1] * e2[2] - e1[2] * e2[1];
    n[1] = e1[2] * e2[0] - e1[0] * e2[2];
    n[2] = e1[0] * e2[1] - e1[1] * e2[0];
    double dn = n[0] * d[0] + n[1] * d[1] + n[2] * d[2];
    if (dn == 0)
        return INFINITY;
    double t = (n[0] * (a[0] - o[0]) + n[1] * (a[1] - o[1]) + n[2] * (a[2] - o[2])) / dn;
    if (!(t > 0))
        return INFINITY;
    double p[3] = {o[0] + t * d[0], o[1] + t * d[1], o[2] + t * d[2]};
    const float *v[3] = {a, b, c};
    int pos = 0, neg = 0;
    for (int e = 0; e < 3; e++) {
        const float *s = v[e], *u = v[(e + 1) % 3];
        double ed[3] = {(double)u[0] - s[0], (double)u[1] - s[1], (double)u[2] - s[2]};
        double w[3] = {p[0] - s[0], p[1] - s[1], p[2] - s[2]};
        double cr[3] = {ed[1] * w[2] - ed[2] * w[1], ed[2] * w[0] - ed[0] * w[2],
                        ed[0] * w[1] - ed[1] * w[0]};
        double sgn = cr[0] * n[0] + cr[1] * n[1] + cr[2] * n[2];
        pos += sgn > 0;
        neg += sgn < 0;
    }
    return pos && neg ? INFINITY : t;
}

TEST(bvh_hits_agree_with_brute_force_on_random_rays)
{
    sp_mesh m;
    sp_mesh_init(&m);
    REQUIRE(make_soup(&m, 400, 11) == 0);
    sp_error err = {0};
    sp_bvh *b = sp_bvh_new(&m, &err);
    REQUIRE(b);
    CHECK_INT(sp_bvh_face_count(b), 400);
    CHECK(sp_bvh_node_count(b) <= 2 * 400 - 1);
    CHECK(sp_bvh_node_count(b) > 1);

    sp_rng r;
    sp_rng_seed(&r, 12);
    int n_rays = sp_test_quick() ? 300 : 1500, hits = 0, ties = 0, bad = 0;
    for (int q = 0; q < n_rays; q++) {
        double o[3], d[3];
        if (q % 3 == 2) {
            /* From inside the soup, any direction. */
            for (int k = 0; k < 3; k++) {
                o[k] = sp_rng_uniform(&r);
                d[k] = sp_rng_gauss(&r);
            }
        } else {
            /* From a sphere of radius 3, towards a random point of the cube. */
            double g[3] = {sp_rng_gauss(&r), sp_rng_gauss(&r), sp_rng_gauss(&r)};
            double gl = sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
            for (int k = 0; k < 3; k++) {
                o[k] = 0.5 + 3 * g[k] / gl;
                d[k] = sp_rng_uniform(&r) - o[k];
            }
        }
        float of[3] = {(float)o[0], (float)o[1], (float)o[2]};
        float df[3] = {(float)d[0], (float)d[1], (float)d[2]};
        for (int k = 0; k < 3; k++) {
            o[k] = of[k];   /* the reference sees the same (float) ray */
            d[k] = df[k];
        }
        double best = INFINITY, second = INFINITY;
        uint32_t bf = 0;
        for (size_t f = 0; f < m.n_faces; f++) {
            double t = ref_ray_triangle(o, d, m.v + 3 * m.f[3 * f], m.v + 3 * m.f[3 * f + 1],
                                        m.v + 3 * m.f[3 * f + 2]);
            if (t < best) {
                second = best;
                best = t;
                bf = (uint32_t)f;
            } else if (t < second) {
                second = t;
            }
        }
        sp_bvh_hit h;
        int got = sp_bvh_intersect(b, of, df, 0.0f, INFINITY, &h);
        if (got != (best < INFINITY)) {
            bad++;
            continue;
        }
        if (!got)
            continue;
        hits++;
        if (fabs(h.t - best) > 1e-4 * (1 + best)) {
            bad++;
            continue;
        }
        if (h.face != bf) {
            if (second - best < 1e-4 * (1 + best))
                ties++;
            else
                bad++;
        }
    }
    CHECK_INT(bad, 0);
    CHECK(ties <= 2);
    CHECK(hits > n_rays / 2);   /* most rays are aimed into the soup */
    sp_bvh_destroy(&b);
    CHECK(b == NULL);
    sp_mesh_clear(&m);
}

/* Distance from p to triangle abc by a dense barycentric grid (a reference that shares no
 * code with the Voronoi-region search): never below the true distance, within the grid's
 * spacing of it. */
static double ref_tri_dist(const float *p, const float *a, const float *b, const float *c)
{
    double best = INFINITY;
    enum { G = 60 };
    for (int i = 0; i <= G; i++)
        for (int j = 0; i + j <= G; j++) {
            double u = (double)i / G, v = (double)j / G, d2 = 0;
            for (int k = 0; k < 3; k++) {
                double q = a[k] + u * (b[k] - a[k]) + v * (c[k] - a[k]) - p[k];
                d2 += q * q;
            }
            best = fmin(best, d2);
        }
    return sqrt(best);
}

TEST(bvh_nearest_face_agrees_with_brute_force_and_keeps_to_its_limit)
{
    sp_mesh m;
    sp_mesh_init(&m);
    REQUIRE(make_soup(&m, 300, 11) == 0);
    sp_error err = {0};
    sp_bvh *b = sp_bvh_new(&m, &err);
    REQUIRE(b);
    sp_rng r;
    sp_rng_seed(&r, 5);
    int worse = 0;
    for (int q = 0; q < 200; q++) {
        float p[3];
        for (int k = 0; k < 3; k++)
            p[k] = (float)(1.6 * sp_rng_uniform(&r) - 0.3);
        double ref = INFINITY;
        for (size_t f = 0; f < m.n_faces; f++) {
            const uint32_t *t = m.f + 3 * f;
            ref = fmin(ref, ref_tri_dist(p, m.v + 3 * t[0], m.v + 3 * t[1], m.v + 3 * t[2]));
        }
        uint32_t face = 0;
        float d = -1;
        REQUIRE(sp_bvh_nearest(b, p, INFINITY, &face, &d) == 1);
        const uint32_t *t = m.f + 3 * face;
        double own = ref_tri_dist(p, m.v + 3 * t[0], m.v + 3 * t[1], m.v + 3 * t[2]);
        /* the answer is the nearest face, and its distance is that face's */
        worse += d > ref + 1e-4 || fabs(own - d) > 0.01 || d > own + 1e-4;
        /* a limit just below the distance finds nothing; just above finds the same */
        uint32_t f2;
        float d2;
        CHECK_INT(sp_bvh_nearest(b, p, d * 0.999f - 1e-6f, &f2, &d2), 0);
        CHECK_INT(sp_bvh_nearest(b, p, d * 1.001f + 1e-6f, &f2, &d2), 1);
    }
    CHECK_INT(worse, 0);
    sp_bvh_destroy(&b);
    /* an empty mesh has no nearest face */
    sp_mesh_clear(&m);
    b = sp_bvh_new(&m, &err);
    REQUIRE(b);
    uint32_t face;
    float d;
    float o[3] = {0, 0, 0};
    CHECK_INT(sp_bvh_nearest(b, o, INFINITY, &face, &d), 0);
    sp_bvh_destroy(&b);
}

TEST(bvh_rays_through_a_shared_edge_hit_one_of_its_faces)
{
    sp_mesh m;
    sp_mesh_init(&m);
    /* A unit quad in z = 0 cut along its diagonal (0,0)-(1,1). */
    REQUIRE(sp_mesh_add_vertex(&m, 0, 0, 0, NULL, NULL) == 0);
    REQUIRE(sp_mesh_add_vertex(&m, 1, 0, 0, NULL, NULL) == 0);
    REQUIRE(sp_mesh_add_vertex(&m, 1, 1, 0, NULL, NULL) == 0);
    REQUIRE(sp_mesh_add_vertex(&m, 0, 1, 0, NULL, NULL) == 0);
    REQUIRE(sp_mesh_add_face(&m, 0, 1, 2, SP_LABEL_NONE, NULL) == 0);
    REQUIRE(sp_mesh_add_face(&m, 0, 2, 3, SP_LABEL_NONE, NULL) == 0);
    sp_bvh *b = sp_bvh_new(&m, NULL);
    REQUIRE(b);
    int missed = 0;
    for (int i = 0; i <= 1000; i++) {
        float s = (float)i / 1000.0f;
        float o[3] = {s, s, 1.0f}, d[3] = {0, 0, -1};
        /* And slanted rays that cross the diagonal at z = 0. */
        float o2[3] = {s + 0.3f, s - 0.3f, 1.0f}, d2[3] = {-0.3f, 0.3f, -1};
        sp_bvh_hit h;
        missed += !sp_bvh_intersect(b, o, d, 0, INFINITY, &h);
        missed += !sp_bvh_intersect(b, o2, d2, 0, INFINITY, &h);
        if (sp_bvh_intersect(b, o, d, 0, INFINITY, &h))
            CHECK_NEAR(h.t, 1.0, 1e-6);
    }
    CHECK_INT(missed, 0);
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
}

TEST(bvh_respects_t_range_and_hits_from_behind)
{
    sp_mesh m;
    sp_mesh_init(&m);
    REQUIRE(add_box(&m, unit_lo, unit_hi, "") == 0);
    sp_bvh *b = sp_bvh_new(&m, NULL);
    REQUIRE(b);
    float o[3] = {0, 0, 3}, d[3] = {0, 0, -2};
    sp_bvh_hit h;
    REQUIRE(sp_bvh_intersect(b, o, d, 0, INFINITY, &h));
    CHECK_NEAR(h.t, 1.25, 1e-6);    /* z = 0.5 at t = 1.25 with |d| = 2 */
    CHECK_INT(m.face_label[h.face], sp_mesh_label(&m, "pz", NULL));
    /* Past the front face the back face is next; before t_max = 1 nothing is hit. */
    REQUIRE(sp_bvh_intersect(b, o, d, 1.3f, INFINITY, &h));
    CHECK_NEAR(h.t, 1.75, 1e-6);
    CHECK_INT(m.face_label[h.face], sp_mesh_label(&m, "nz", NULL));
    CHECK(!sp_bvh_intersect(b, o, d, 0, 1.0f, &h));
    /* From inside, the faces are hit from their back side. */
    float in[3] = {0.1f, 0.2f, 0.0f}, dx[3] = {1, 0, 0};
    REQUIRE(sp_bvh_intersect(b, in, dx, 0, INFINITY, &h));
    CHECK_NEAR(h.t, 0.4, 1e-6);
    /* Rays along an axis with zero components still work; a miss leaves hit alone. */
    float away[3] = {0, 0, 1};
    h.t = -7;
    CHECK(!sp_bvh_intersect(b, o, away, 0, INFINITY, &h));
    CHECK_NEAR(h.t, -7, 0);
    sp_bounds bb = sp_bvh_bounds(b);
    for (int k = 0; k < 3; k++) {
        CHECK_NEAR(bb.lo[k], -0.5, 0);
        CHECK_NEAR(bb.hi[k], 0.5, 0);
    }
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
}

TEST(bvh_of_empty_mesh_is_hit_by_nothing_and_bad_meshes_are_refused)
{
    sp_mesh m;
    sp_mesh_init(&m);
    sp_error err = {0};
    sp_bvh *b = sp_bvh_new(&m, &err);
    REQUIRE(b);
    float o[3] = {0, 0, 0}, d[3] = {1, 0, 0};
    sp_bvh_hit h;
    CHECK(!sp_bvh_intersect(b, o, d, 0, INFINITY, &h));
    sp_bounds bb = sp_bvh_bounds(b);
    CHECK(sp_bounds_is_empty(&bb));
    sp_bvh_destroy(&b);

    REQUIRE(add_box(&m, unit_lo, unit_hi, "") == 0);
    m.f[5] = 99;    /* a face naming a vertex that is not there */
    b = sp_bvh_new(&m, &err);
    CHECK(b == NULL);
    CHECK_INT(err.code, SP_EINVAL);
    CHECK(strstr(err.msg, "vertex 99") != NULL);
    m.f[5] = 1;
    m.v[4] = NAN;
    err.code = 0;
    b = sp_bvh_new(&m, &err);
    CHECK(b == NULL);
    CHECK_INT(err.code, SP_EINVAL);
    sp_mesh_clear(&m);
}

TEST(bvh_of_coincident_faces_is_split_by_halving_and_still_hit)
{
    /* 1000 copies of one triangle: no centroid spread to bin, so the builder halves. */
    sp_mesh m;
    sp_mesh_init(&m);
    REQUIRE(sp_mesh_add_vertex(&m, 0, 0, 0, NULL, NULL) == 0);
    REQUIRE(sp_mesh_add_vertex(&m, 1, 0, 0, NULL, NULL) == 0);
    REQUIRE(sp_mesh_add_vertex(&m, 0, 1, 0, NULL, NULL) == 0);
    for (int i = 0; i < 1000; i++)
        REQUIRE(sp_mesh_add_face(&m, 0, 1, 2, SP_LABEL_NONE, NULL) == 0);
    sp_bvh *b = sp_bvh_new(&m, NULL);
    REQUIRE(b);
    CHECK(sp_bvh_depth(b) <= 10);
    float o[3] = {0.2f, 0.2f, 1}, d[3] = {0, 0, -1};
    sp_bvh_hit h;
    REQUIRE(sp_bvh_intersect(b, o, d, 0, INFINITY, &h));
    CHECK_NEAR(h.t, 1, 1e-6);
    CHECK(h.face < 1000);
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
}

TEST(bvh_of_10k_faces_is_shallow_and_agrees_across_threads)
{
    sp_mesh m;
    sp_mesh_init(&m);
    REQUIRE(make_bumpy_sphere(&m, 51, 100) == 0);
    CHECK_INT(m.n_faces, 10000);
    double best = INFINITY;
    sp_bvh *b = NULL;
    for (int rep = 0; rep < 3; rep++) {
        sp_bvh_destroy(&b);
        double t0 = now_s();
        b = sp_bvh_new(&m, NULL);
        best = fmin(best, now_s() - t0);
        REQUIRE(b);
    }
    printf("    bvh_build_10k_faces_best_ms: %.2f\n", 1e3 * best);
    printf("    bvh_nodes: %zu\n", sp_bvh_node_count(b));
    printf("    bvh_depth: %d\n", sp_bvh_depth(b));
    CHECK(sp_bvh_depth(b) < 40);
    enum { N = 4000 };
    static float ts[N], ts2[N];
    static uint32_t fs[N], fs2[N];
    /* Rays from a ring around the sphere towards points near its centre. */
    for (int pass = 0; pass < 2; pass++) {
#pragma omp parallel for schedule(dynamic, 64) if (pass == 1)
        for (int q = 0; q < N; q++) {
            sp_rng r;
            sp_rng_seed(&r, (uint64_t)q);
            double a = 6.283185307179586 * sp_rng_uniform(&r);
            float o[3] = {(float)(3 * cos(a)), (float)(2 * sp_rng_uniform(&r) - 1),
                          (float)(3 * sin(a))};
            float d[3];
            for (int k = 0; k < 3; k++)
                d[k] = (float)(0.8 * (sp_rng_uniform(&r) - 0.5)) - o[k];
            sp_bvh_hit h = {.t = -1, .face = UINT32_MAX};
            sp_bvh_intersect(b, o, d, 0, INFINITY, &h);
            (pass ? ts2 : ts)[q] = h.t;
            (pass ? fs2 : fs)[q] = h.face;
        }
    }
    int same = 1, hit = 0;
    for (int q = 0; q < N; q++) {
        same &= ts[q] == ts2[q] && fs[q] == fs2[q];
        hit += ts[q] > 0;
    }
    CHECK(same);
    CHECK_INT(hit, N);  /* every ray aims at the inside of the closed sphere */
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
}

/* ---- the scanner ---- */

static sp_scan_options quiet_options(int w, int h)
{
    sp_scan_options o;
    sp_scan_options_default(&o);
    o.width = w;
    o.height = h;
    o.noise_k = 0;
    o.dropout = 0;
    o.edge_jump = 0;
    o.grazing_max_deg = 90;
    return o;
}

/* Is side s of the unit box turned towards eye? */
static int side_faces(int s, const float eye[3])
{
    int axis = s / 2;
    return s % 2 == 0 ? eye[axis] > 0.5f : eye[axis] < -0.5f;
}

TEST(scan_of_a_box_lies_on_its_visible_faces_with_their_labels)
{
    sp_mesh m;
    sp_mesh_init(&m);
    REQUIRE(add_box(&m, unit_lo, unit_hi, "") == 0);
    sp_bvh *b = sp_bvh_new(&m, NULL);
    REQUIRE(b);
    sp_scan_options o;
    sp_scan_options_default(&o);
    o.width = SP_SCAN_TRAINING_WIDTH;
    o.height = SP_SCAN_TRAINING_HEIGHT;
    o.shape_id = "unit-box";
    const float eye[3] = {1.6f, 1.2f, 2.0f}, target[3] = {0, 0, 0};
    sp_scan_view v;
    sp_error err = {0};
    REQUIRE(sp_scan_view_look_at(eye, target, &o, &v, &err) == 0);
    sp_scan s;
    sp_scan_init(&s);
    REQUIRE(sp_scan_render_view(b, &m, &o, &v, 5, &s, &err) == 0);
    /* The box (diagonal 1.73) at 2.8 spans about a third of the image height: a few
     * thousand of the 19200 pixels. */
    printf("    box_scan_points: %zu\n", s.n);
    CHECK(s.n > 2000 && s.n < 8000);
    CHECK(strcmp(s.shape_id, "unit-box") == 0);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(s.origin[k], eye[k], 0);
    sp_box box = {.c = {0, 0, 0}, .s = {1, 1, 1}};
    float sigma_max = sp_scan_noise_sigma(&o, 4.0f);   /* farther than any visible point */
    int off_surface = 0, wrong_label = 0, hidden = 0, off_side = 0;
    int seen[6] = {0};
    for (size_t i = 0; i < s.n; i++) {
        const float *p = s.xyz + 3 * i;
        if (sp_box_surface_distance(&box, p) > 5 * sigma_max)
            off_surface++;
        if (s.label[i] != m.face_label[s.face[i]])
            wrong_label++;
        int side = -1;
        for (int k = 0; k < 6; k++)
            if (s.label[i] >= 0 && strcmp(m.label_names[s.label[i]], side_names[k]) == 0)
                side = k;
        REQUIRE(side >= 0);
        seen[side]++;
        hidden += !side_faces(side, eye);
        /* The label names the side the point lies on. */
        float want = side % 2 == 0 ? 0.5f : -0.5f;
        if (fabsf(p[side / 2] - want) > 5 * sigma_max)
            off_side++;
    }
    CHECK_INT(off_surface, 0);
    CHECK_INT(wrong_label, 0);
    CHECK_INT(hidden, 0);
    CHECK_INT(off_side, 0);
    for (int k = 0; k < 6; k++)
        if (side_faces(k, eye))
            CHECK(seen[k] > 200);   /* all three visible sides are seen */
    /* Points map back to their pixels. */
    int bad_pixel = 0;
    for (size_t i = 0; i < s.n; i++) {
        const float *p = s.xyz + 3 * i;
        float q[3];
        for (int k = 0; k < 3; k++)
            q[k] = 0;
        for (int r = 0; r < 3; r++)
            for (int c = 0; c < 3; c++)
                q[c] += v.rot[3 * r + c] * (p[r] - eye[r]);
        int col = (int)floorf(v.fx * q[0] / q[2] + v.cx), row = (int)floorf(v.fy * q[1] / q[2] + v.cy);
        bad_pixel += (uint32_t)(row * v.width + col) != s.pixel[i];
    }
    CHECK_INT(bad_pixel, 0);
    sp_scan_clear(&s);
    CHECK(s.xyz == NULL && s.n == 0);
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
}

TEST(scan_is_deterministic_per_seed_and_differs_between_seeds)
{
    sp_mesh m;
    sp_mesh_init(&m);
    REQUIRE(add_box(&m, unit_lo, unit_hi, "") == 0);
    sp_bvh *b = sp_bvh_new(&m, NULL);
    REQUIRE(b);
    sp_scan_options o;
    sp_scan_options_default(&o);
    o.width = SP_SCAN_TRAINING_WIDTH;
    o.height = SP_SCAN_TRAINING_HEIGHT;
    sp_scan s1, s2, s3;
    sp_scan_init(&s1);
    sp_scan_init(&s2);
    sp_scan_init(&s3);
    REQUIRE(sp_scan_render(b, &m, &o, 42, &s1, NULL) == 0);
    REQUIRE(sp_scan_render(b, &m, &o, 42, &s2, NULL) == 0);
    REQUIRE(sp_scan_render(b, &m, &o, 43, &s3, NULL) == 0);
    REQUIRE(s1.n > 0);
    CHECK_INT(s1.n, s2.n);
    CHECK(memcmp(s1.xyz, s2.xyz, 3 * s1.n * sizeof(float)) == 0);
    CHECK(memcmp(s1.label, s2.label, s1.n * sizeof(int32_t)) == 0);
    CHECK(memcmp(&s1.view, &s2.view, sizeof s1.view) == 0);
    CHECK(memcmp(s1.origin, s3.origin, sizeof s1.origin) != 0);
    CHECK(s1.n != s3.n || memcmp(s1.xyz, s3.xyz, 3 * s1.n * sizeof(float)) != 0);
    /* The same view with another seed: same pixels hit, other noise. */
    sp_scan s4;
    sp_scan_init(&s4);
    o.dropout = 0;
    o.edge_jump = 0;
    REQUIRE(sp_scan_render_view(b, &m, &o, &s1.view, 1, &s1, NULL) == 0);
    REQUIRE(sp_scan_render_view(b, &m, &o, &s1.view, 2, &s4, NULL) == 0);
    REQUIRE(s1.n == s4.n);
    CHECK(memcmp(s1.pixel, s4.pixel, s1.n * sizeof(uint32_t)) == 0);
    CHECK(memcmp(s1.xyz, s4.xyz, 3 * s1.n * sizeof(float)) != 0);
    sp_scan_clear(&s1);
    sp_scan_clear(&s2);
    sp_scan_clear(&s3);
    sp_scan_clear(&s4);
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
}

TEST(scan_random_views_keep_to_their_elevation_distance_and_jitter)
{
    sp_scan_options o;
    sp_scan_options_default(&o);
    sp_bounds obj = {.lo = {-1, 0, -0.5f}, .hi = {1, 1, 0.5f}};
    float diag = sp_bounds_diagonal(&obj);
    float c[3] = {0, 0.5f, 0};
    sp_rng r;
    sp_rng_seed(&r, 3);
    int quadrant[4] = {0}, n = 400, bad = 0;
    double el_lo = 90, el_hi = -90, d_lo = 1e9, d_hi = 0;
    for (int i = 0; i < n; i++) {
        sp_scan_view v;
        REQUIRE(sp_scan_view_random(&obj, &o, &r, &v, NULL) == 0);
        double e[3] = {v.eye[0] - c[0], v.eye[1] - c[1], v.eye[2] - c[2]};
        double dist = sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]);
        double el = asin(e[1] / dist) * 180 / 3.14159265358979;
        el_lo = fmin(el_lo, el);
        el_hi = fmax(el_hi, el);
        d_lo = fmin(d_lo, dist / diag);
        d_hi = fmax(d_hi, dist / diag);
        quadrant[(e[0] > 0) + 2 * (e[2] > 0)]++;
        /* The optical axis passes near the centre: within 5 sigma of jitter. */
        double t[3] = {v.target[0] - c[0], v.target[1] - c[1], v.target[2] - c[2]};
        bad += sqrt(t[0] * t[0] + t[1] * t[1] + t[2] * t[2]) > 5 * sqrt(3.0) * 0.05 * diag;
        /* The rotation is orthonormal, right-handed, with no roll (x axis horizontal). */
        const float *R = v.rot;
        double det = R[0] * (R[4] * R[8] - R[5] * R[7]) - R[1] * (R[3] * R[8] - R[5] * R[6]) +
                     R[2] * (R[3] * R[7] - R[4] * R[6]);
        bad += fabs(det - 1) > 1e-5 || fabs(R[3]) > 1e-6 || R[4] > 0;
        /* The eye is above the floor the object rests on. */
        bad += v.eye[1] <= 0;
    }
    CHECK_INT(bad, 0);
    CHECK(el_lo >= 10 - 1e-3 && el_hi <= 50 + 1e-3);
    CHECK(el_lo < 12 && el_hi > 48);
    CHECK(d_lo >= 1.5 - 1e-4 && d_hi <= 3 + 1e-4);
    CHECK(d_lo < 1.55 && d_hi > 2.95);
    for (int q = 0; q < 4; q++)
        CHECK(quadrant[q] > n / 8);
}

/* Standard deviation of (measured - true depth) / sigma(true depth), and the mean depth,
 * from a fixed view at distance `dist` along (1, 0.8, 1.3). */
static void depth_residuals(const sp_bvh *b, const sp_mesh *m, const sp_scan_options *o,
                            float dist, double *std_norm, double *std_abs, double *z_mean,
                            size_t *count)
{
    float dir[3] = {1, 0.8f, 1.3f};
    float len = sqrtf(dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]);
    float eye[3] = {dist * dir[0] / len, dist * dir[1] / len, dist * dir[2] / len};
    float target[3] = {0, 0, 0};
    sp_scan_view v;
    sp_scan s;
    sp_scan_init(&s);
    *count = 0;
    if (sp_scan_view_look_at(eye, target, o, &v, NULL) ||
        sp_scan_render_view(b, m, o, &v, 77, &s, NULL))
        return;
    double sn = 0, sa = 0, sz = 0;
    for (size_t i = 0; i < s.n; i++) {
        const float *p = s.xyz + 3 * i;
        float d[3] = {p[0] - eye[0], p[1] - eye[1], p[2] - eye[2]};
        float z = d[0] * v.rot[2] + d[1] * v.rot[5] + d[2] * v.rot[8];
        sp_bvh_hit h;
        if (!sp_bvh_intersect(b, eye, d, 0, INFINITY, &h))
            continue;   /* noise pushed the point past the box's edge */
        double zt = h.t * z, res = z - zt, sig = sp_scan_noise_sigma(o, (float)zt);
        sn += (res / sig) * (res / sig);
        sa += res * res;
        sz += zt;
        (*count)++;
    }
    *std_norm = sqrt(sn / *count);
    *std_abs = sqrt(sa / *count);
    *z_mean = sz / *count;
    sp_scan_clear(&s);
}

TEST(scan_depth_noise_grows_with_distance_as_k_z_squared)
{
    sp_mesh m;
    sp_mesh_init(&m);
    REQUIRE(add_box(&m, unit_lo, unit_hi, "") == 0);
    sp_bvh *b = sp_bvh_new(&m, NULL);
    REQUIRE(b);
    sp_scan_options o = quiet_options(320, 240);
    o.noise_k = 0.004f;    /* large, so that float rounding does not matter at 2 m */
    double sn_near, sa_near, z_near, sn_far, sa_far, z_far;
    size_t n_near, n_far;
    depth_residuals(b, &m, &o, 2.0f, &sn_near, &sa_near, &z_near, &n_near);
    depth_residuals(b, &m, &o, 6.0f, &sn_far, &sa_far, &z_far, &n_far);
    printf("    noise_near_z_m: %.2f\n    noise_near_sigma_m: %.5f\n", z_near, sa_near);
    printf("    noise_far_z_m: %.2f\n    noise_far_sigma_m: %.5f\n", z_far, sa_far);
    REQUIRE(n_near > 2000 && n_far > 500);
    /* Normalised residuals have unit spread at both distances ... */
    CHECK_NEAR(sn_near, 1.0, 0.08);
    CHECK_NEAR(sn_far, 1.0, 0.08);
    /* ... so the spread itself grows as z^2: (6 - 0.5)^2 / (2 - 0.5)^2 = 13 or so. */
    CHECK(sa_far > 8 * sa_near);
    CHECK_NEAR(sa_far / sa_near, (z_far * z_far) / (z_near * z_near), 0.15 * sa_far / sa_near);
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
}

static size_t box_scan_count(const sp_bvh *b, const sp_mesh *m, const sp_scan_options *o,
                             uint64_t seed)
{
    const float eye[3] = {1.6f, 1.2f, 2.0f}, target[3] = {0, 0, 0};
    sp_scan_view v;
    sp_scan s;
    sp_scan_init(&s);
    if (sp_scan_view_look_at(eye, target, o, &v, NULL) ||
        sp_scan_render_view(b, m, o, &v, seed, &s, NULL))
        return 0;
    size_t n = s.n;
    sp_scan_clear(&s);
    return n;
}

TEST(scan_dropout_removes_its_share_of_points)
{
    sp_mesh m;
    sp_mesh_init(&m);
    REQUIRE(add_box(&m, unit_lo, unit_hi, "") == 0);
    sp_bvh *b = sp_bvh_new(&m, NULL);
    REQUIRE(b);
    sp_scan_options o = quiet_options(320, 240);
    size_t all = box_scan_count(b, &m, &o, 1);
    o.dropout = 0.3f;
    size_t some = box_scan_count(b, &m, &o, 1);
    o.dropout = 1.0f;
    size_t none = box_scan_count(b, &m, &o, 1);
    REQUIRE(all > 10000);
    CHECK_NEAR((double)some / (double)all, 0.7, 0.02);
    CHECK_INT(none, 0);
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
}

TEST(scan_edge_pixels_at_depth_jumps_are_dropped_or_smeared)
{
    /* A small box 1 in front of a wall: its outline is a depth jump of about 1 in 3. */
    sp_mesh m;
    sp_mesh_init(&m);
    const float wlo[3] = {-3, -3, -1.5f}, whi[3] = {3, 3, -1.0f};
    REQUIRE(add_box(&m, unit_lo, unit_hi, "") == 0);
    REQUIRE(add_box(&m, wlo, whi, "wall_") == 0);
    sp_bvh *b = sp_bvh_new(&m, NULL);
    REQUIRE(b);
    sp_box boxes[2] = {{.c = {0, 0, 0}, .s = {1, 1, 1}}, {.c = {0, 0, -1.25f}, .s = {6, 6, 0.5f}}};
    const float eye[3] = {0.3f, 0.4f, 3.0f}, target[3] = {0, 0, 0};
    sp_scan_options o = quiet_options(SP_SCAN_TRAINING_WIDTH, SP_SCAN_TRAINING_HEIGHT);
    sp_scan_view v;
    REQUIRE(sp_scan_view_look_at(eye, target, &o, &v, NULL) == 0);
    size_t n[3], flying[3];
    for (int c = 0; c < 3; c++) {
        o.edge_jump = c == 0 ? 0 : 0.05f;
        o.edge_drop = c == 2 ? 1.0f : 0.0f;
        o.edge_smear = c == 1 ? 1.0f : 0.0f;
        sp_scan s;
        sp_scan_init(&s);
        REQUIRE(sp_scan_render_view(b, &m, &o, &v, 9, &s, NULL) == 0);
        n[c] = s.n;
        flying[c] = 0;
        for (size_t i = 0; i < s.n; i++) {
            float d0 = sp_box_surface_distance(&boxes[0], s.xyz + 3 * i);
            float d1 = sp_box_surface_distance(&boxes[1], s.xyz + 3 * i);
            flying[c] += fminf(d0, d1) > 0.01f;
        }
        sp_scan_clear(&s);
    }
    printf("    edge_clean_points: %zu\n    edge_flying_points: %zu\n"
           "    edge_dropped_points: %zu\n", n[0], flying[1], n[0] - n[2]);
    CHECK_INT(flying[0], 0);
    CHECK_INT(flying[2], 0);
    CHECK_INT(n[1], n[0]);          /* smearing moves points, it does not lose them */
    /* The box's outline is about 2 * (40 + 40) pixels long, both sides of the jump count. */
    CHECK(flying[1] > 100);
    CHECK(n[0] - n[2] > flying[1]); /* dropping also takes silhouette pixels next to misses */
    CHECK(n[0] - n[2] < n[0] / 5);
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
}

TEST(scan_grazing_surfaces_are_lost)
{
    sp_mesh m;
    sp_mesh_init(&m);
    const float lo[3] = {-1, -0.05f, -1}, hi[3] = {1, 0, 1};
    REQUIRE(add_box(&m, lo, hi, "") == 0);
    sp_bvh *b = sp_bvh_new(&m, NULL);
    REQUIRE(b);
    sp_scan_options o = quiet_options(SP_SCAN_TRAINING_WIDTH, SP_SCAN_TRAINING_HEIGHT);
    /* Seen from 0.15 above its plane and 3 away: every ray meets the top more than 84
     * degrees from its normal (the thin sides, seen face-on, still give points). */
    const float eye[3] = {0, 0.15f, 3.0f}, target[3] = {0, 0, 0};
    sp_scan_view v;
    REQUIRE(sp_scan_view_look_at(eye, target, &o, &v, NULL) == 0);
    sp_scan s;
    sp_scan_init(&s);
    REQUIRE(sp_scan_render_view(b, &m, &o, &v, 1, &s, NULL) == 0);
    int py = sp_mesh_label(&m, "py", NULL);
    size_t top_all = 0, top_cut = 0;
    for (size_t i = 0; i < s.n; i++)
        top_all += s.label[i] == py;
    o.grazing_max_deg = 80;
    REQUIRE(sp_scan_render_view(b, &m, &o, &v, 1, &s, NULL) == 0);
    for (size_t i = 0; i < s.n; i++)
        top_cut += s.label[i] == py;
    CHECK(top_all > 500);
    CHECK_INT(top_cut, 0);
    CHECK(s.n > 0);     /* the front side is seen face-on */
    sp_scan_clear(&s);
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
}

TEST(scan_refuses_bad_options_and_mismatched_meshes)
{
    sp_mesh m;
    sp_mesh_init(&m);
    REQUIRE(add_box(&m, unit_lo, unit_hi, "") == 0);
    sp_bvh *b = sp_bvh_new(&m, NULL);
    REQUIRE(b);
    sp_scan_options o;
    sp_scan s;
    sp_scan_init(&s);
    sp_error err = {0};
    sp_scan_options_default(&o);
    o.width = 0;
    CHECK_INT(sp_scan_render(b, &m, &o, 1, &s, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "resolution") != NULL);
    sp_scan_options_default(&o);
    o.dropout = 1.5f;
    CHECK_INT(sp_scan_render(b, &m, &o, 1, &s, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "dropout") != NULL);
    sp_scan_options_default(&o);
    o.edge_drop = 0.8f;
    o.edge_smear = 0.8f;
    CHECK_INT(sp_scan_render(b, &m, &o, 1, &s, &err), SP_EINVAL);
    sp_scan_options_default(&o);
    o.dist_min = NAN;
    CHECK_INT(sp_scan_render(b, &m, &o, 1, &s, &err), SP_EINVAL);
    sp_scan_options_default(&o);
    o.shape_id = "a-shape-id-that-is-much-too-long-to-fit-into-the-sixty-four-bytes-of-a-scan";
    CHECK_INT(sp_scan_render(b, &m, &o, 1, &s, &err), SP_EINVAL);
    CHECK(s.n == 0 && s.xyz == NULL);
    /* A hierarchy of another mesh. */
    sp_scan_options_default(&o);
    REQUIRE(add_box(&m, unit_lo, unit_hi, "b_") == 0);
    CHECK_INT(sp_scan_render(b, &m, &o, 1, &s, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "faces") != NULL);
    float p[3] = {1, 2, 3};
    sp_scan_view v;
    CHECK_INT(sp_scan_view_look_at(p, p, &o, &v, &err), SP_EINVAL);
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
}

TEST(scan_of_an_empty_mesh_has_no_points)
{
    sp_mesh m;
    sp_mesh_init(&m);
    sp_bvh *b = sp_bvh_new(&m, NULL);
    REQUIRE(b);
    sp_scan_options o;
    sp_scan_options_default(&o);
    o.width = 16;
    o.height = 12;
    sp_scan s;
    sp_scan_init(&s);
    CHECK_INT(sp_scan_render(b, &m, &o, 1, &s, NULL), 0);
    CHECK_INT(s.n, 0);
    sp_scan_clear(&s);
    sp_bvh_destroy(&b);
}

TEST(scan_renders_from_threads_match_serial_renders)
{
    sp_mesh m;
    sp_mesh_init(&m);
    REQUIRE(make_bumpy_sphere(&m, 21, 40) == 0);
    sp_bvh *b = sp_bvh_new(&m, NULL);
    REQUIRE(b);
    sp_scan_options o;
    sp_scan_options_default(&o);
    o.width = 80;
    o.height = 60;
    enum { K = 8 };
    sp_scan serial[K], threaded[K];
    int rc[2 * K];
    for (int i = 0; i < K; i++) {
        sp_scan_init(&serial[i]);
        sp_scan_init(&threaded[i]);
        rc[i] = sp_scan_render(b, &m, &o, (uint64_t)i, &serial[i], NULL);
    }
#pragma omp parallel for
    for (int i = 0; i < K; i++)
        rc[K + i] = sp_scan_render(b, &m, &o, (uint64_t)i, &threaded[i], NULL);
    int same = 1;
    for (int i = 0; i < K; i++) {
        same &= rc[i] == 0 && rc[K + i] == 0 && serial[i].n == threaded[i].n &&
                serial[i].n > 0 &&
                memcmp(serial[i].xyz, threaded[i].xyz, 3 * serial[i].n * sizeof(float)) == 0;
        sp_scan_clear(&serial[i]);
        sp_scan_clear(&threaded[i]);
    }
    CHECK(same);
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
}

TEST(scan_timing_of_a_10k_face_mesh)
{
    sp_mesh m;
    sp_mesh_init(&m);
    REQUIRE(make_bumpy_sphere(&m, 51, 100) == 0);
    sp_bvh *b = sp_bvh_new(&m, NULL);
    REQUIRE(b);
    sp_scan_options o;
    sp_scan_options_default(&o);
    sp_scan s;
    sp_scan_init(&s);
    int sizes[2][2] = {{SP_SCAN_TRAINING_WIDTH, SP_SCAN_TRAINING_HEIGHT}, {640, 480}};
    for (int k = 0; k < (sp_test_quick() ? 1 : 2); k++) {
        o.width = sizes[k][0];
        o.height = sizes[k][1];
        int reps = k == 0 ? 20 : 3;
        size_t pts = 0;
        double t0 = now_s();
        for (int r = 0; r < reps; r++) {
            REQUIRE(sp_scan_render(b, &m, &o, (uint64_t)r, &s, NULL) == 0);
            pts += s.n;
        }
        double ms = 1e3 * (now_s() - t0) / reps;
        printf("    scan_10k_faces_%dx%d_ms: %.2f\n", o.width, o.height, ms);
        printf("    scan_10k_faces_%dx%d_points: %zu\n", o.width, o.height, pts / reps);
        CHECK(pts > 0);
    }
    sp_scan_clear(&s);
    sp_bvh_destroy(&b);
    sp_mesh_clear(&m);
}
