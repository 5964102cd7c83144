/* test_sample.c - area-weighted surface sampling: one seed gives one point set, points lie
 * on their triangles, label and sub-triangle shares follow area, degenerate faces are
 * never picked, bad input fails cleanly. */
#include "test.h"

#include <stdlib.h>
#include <string.h>

#include "sample.h"

/* Two labelled rectangles in the z = 0 plane, areas 1 ("small") and 3 ("large"), a
 * zero-area sliver labelled "sliver", and one face without a label (area 0.5, tilted). */
static void make_plates(sp_mesh *m)
{
    sp_mesh_init(m);
    int small = sp_mesh_label(m, "small", NULL);
    int large = sp_mesh_label(m, "large", NULL);
    int sliver = sp_mesh_label(m, "sliver", NULL);
    const float v[][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0},       /* small */
                          {2, 0, 0}, {5, 0, 0}, {5, 1, 0}, {2, 1, 0},       /* large */
                          {6, 0, 0}, {7, 0, 0}, {8, 0, 0},                   /* sliver */
                          {0, 0, 1}, {1, 0, 2}, {0, 1, 1}};                  /* tilted */
    for (size_t i = 0; i < sizeof v / sizeof v[0]; i++)
        sp_mesh_add_vertex(m, v[i][0], v[i][1], v[i][2], NULL, NULL);
    sp_mesh_add_face(m, 0, 1, 2, small, NULL);
    sp_mesh_add_face(m, 8, 9, 10, sliver, NULL);
    sp_mesh_add_face(m, 0, 2, 3, small, NULL);
    sp_mesh_add_face(m, 4, 5, 6, large, NULL);
    sp_mesh_add_face(m, 11, 12, 13, SP_LABEL_NONE, NULL);
    sp_mesh_add_face(m, 4, 6, 7, large, NULL);
}

static size_t n_samples(void)
{
    return sp_test_quick() ? 20000 : 60000;
}

TEST(sample_same_seed_same_points_other_seed_other_points)
{
    sp_mesh m;
    make_plates(&m);
    sp_samples a, b, c;
    sp_error err = {0};
    REQUIRE(sp_sample_surface(&m, 1000, 42, &a, &err) == 0);
    REQUIRE(sp_sample_surface(&m, 1000, 42, &b, &err) == 0);
    REQUIRE(sp_sample_surface(&m, 1000, 43, &c, &err) == 0);
    CHECK_INT(a.n, 1000);
    CHECK(memcmp(a.xyz, b.xyz, 3000 * sizeof(float)) == 0);
    CHECK(memcmp(a.label, b.label, 1000 * sizeof(int32_t)) == 0);
    CHECK(memcmp(a.face, b.face, 1000 * sizeof(uint32_t)) == 0);
    size_t same = 0;
    for (size_t i = 0; i < 1000; i++)
        same += memcmp(a.xyz + 3 * i, c.xyz + 3 * i, 3 * sizeof(float)) == 0;
    CHECK(same < 5);
    sp_samples_clear(&a);
    sp_samples_clear(&b);
    sp_samples_clear(&c);
    sp_mesh_clear(&m);
}

/* Barycentric coordinates of p in triangle abc and its distance to the triangle's plane. */
static void barycentric(const float *a, const float *b, const float *c, const float *p,
                        double w[3], double *plane)
{
    double u[3], v[3], q[3];
    for (int k = 0; k < 3; k++) {
        u[k] = (double)b[k] - a[k];
        v[k] = (double)c[k] - a[k];
        q[k] = (double)p[k] - a[k];
    }
    double n[3] = {u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2],
                   u[0] * v[1] - u[1] * v[0]};
    double nn = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
    *plane = fabs(q[0] * n[0] + q[1] * n[1] + q[2] * n[2]) / nn;
    double uu = u[0] * u[0] + u[1] * u[1] + u[2] * u[2], vv = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    double uv = u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
    double qu = q[0] * u[0] + q[1] * u[1] + q[2] * u[2], qv = q[0] * v[0] + q[1] * v[1] + q[2] * v[2];
    double d = uu * vv - uv * uv;
    w[1] = (vv * qu - uv * qv) / d;
    w[2] = (uu * qv - uv * qu) / d;
    w[0] = 1 - w[1] - w[2];
}

TEST(sample_points_lie_on_their_faces_with_the_faces_labels)
{
    sp_mesh m;
    make_plates(&m);
    sp_samples s;
    sp_error err = {0};
    size_t n = n_samples();
    REQUIRE(sp_sample_surface(&m, n, 1, &s, &err) == 0);
    double worst_plane = 0, worst_outside = 0;
    for (size_t i = 0; i < n; i++) {
        uint32_t f = s.face[i];
        REQUIRE(f < m.n_faces);
        CHECK_INT(s.label[i], m.face_label[f]);
        double w[3], plane;
        barycentric(m.v + 3 * m.f[3 * f], m.v + 3 * m.f[3 * f + 1], m.v + 3 * m.f[3 * f + 2],
                    s.xyz + 3 * i, w, &plane);
        if (plane > worst_plane)
            worst_plane = plane;
        for (int k = 0; k < 3; k++)
            if (-w[k] > worst_outside)
                worst_outside = -w[k];
    }
    CHECK(worst_plane < 1e-6);
    CHECK(worst_outside < 1e-6);
    sp_samples_clear(&s);
    sp_mesh_clear(&m);
}

TEST(sample_label_shares_follow_area_and_slivers_are_never_hit)
{
    sp_mesh m;
    make_plates(&m);
    double tilted = 0.5 * sqrt(2.0); /* |(1,0,1) x (0,1,0)| / 2 = |(-1,0,1)| / 2 */
    double total = 1 + 3 + tilted;
    sp_samples s;
    sp_error err = {0};
    size_t n = n_samples();
    REQUIRE(sp_sample_surface(&m, n, 99, &s, &err) == 0);
    size_t count[3] = {0}, none = 0, central = 0, on_first = 0;
    for (size_t i = 0; i < n; i++) {
        if (s.label[i] == SP_LABEL_NONE)
            none++;
        else
            count[s.label[i]]++;
        if (s.face[i] == 0) {
            /* triangle (0,0) (1,0) (1,1): its middle sub-triangle (corners at the edge
             * midpoints) holds a quarter of the area */
            const float *p = s.xyz + 3 * i;
            on_first++;
            central += p[0] <= 1.0f && p[0] >= 0.5f && p[1] <= 0.5f && p[1] <= p[0] &&
                       p[0] - p[1] <= 0.5f;
        }
    }
    /* binomial standard deviations are below 0.004 here; allow four */
    CHECK_NEAR((double)count[0] / n, 1 / total, 0.016);
    CHECK_NEAR((double)count[1] / n, 3 / total, 0.016);
    CHECK_NEAR((double)none / n, tilted / total, 0.016);
    CHECK_INT(count[2], 0);
    CHECK(on_first > 1000);
    CHECK_NEAR((double)central / on_first, 0.25, 0.05);
    sp_samples_clear(&s);
    sp_mesh_clear(&m);
}

TEST(sample_refuses_empty_flat_or_non_finite_meshes_and_bad_counts)
{
    sp_mesh m;
    sp_samples s;
    sp_error err = {0};
    sp_mesh_init(&m);
    CHECK_INT(sp_sample_surface(&m, 10, 1, &s, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "no faces") != NULL);
    CHECK(s.n == 0 && s.xyz == NULL);
    sp_mesh_add_vertex(&m, 0, 0, 0, NULL, NULL);
    sp_mesh_add_vertex(&m, 1, 0, 0, NULL, NULL);
    sp_mesh_add_vertex(&m, 2, 0, 0, NULL, NULL);
    sp_mesh_add_face(&m, 0, 1, 2, SP_LABEL_NONE, NULL);
    CHECK_INT(sp_sample_surface(&m, 10, 1, &s, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "area is 0") != NULL);
    m.v[5] = NAN;
    CHECK_INT(sp_sample_surface(&m, 10, 1, &s, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "positive and finite") != NULL);
    CHECK_INT(sp_sample_surface(&m, 0, 1, &s, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "0 points asked") != NULL);
    CHECK(s.n == 0 && s.xyz == NULL && s.label == NULL && s.face == NULL);
    sp_mesh_clear(&m);
}
