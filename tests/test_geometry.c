/* Geometry: distances, volumes, bounds, exact union IoU, the surface sampler and the 4x4
 * transforms; and the order statistics (orderstats.h) they and the fitting sort with. */
#include <math.h>
#include <stdlib.h>

#include "geometry.h"
#include "orderstats.h"
#include "test.h"

static const sp_box unit2 = {.c = {0, 0, 0}, .s = {2, 2, 2}};

TEST(box_distance_inside_is_distance_to_nearest_face)
{
    float p[3] = {0.5f, 0, 0};
    CHECK_NEAR(sp_box_surface_distance(&unit2, p), 0.5f, 1e-6f);
    float q[3] = {0.9f, -0.2f, 0.3f};
    CHECK_NEAR(sp_box_surface_distance(&unit2, q), 0.1f, 1e-6f);
    float centre[3] = {0, 0, 0};
    CHECK_NEAR(sp_box_surface_distance(&unit2, centre), 1.0f, 1e-6f);
}

TEST(box_distance_outside_is_euclidean_to_the_box)
{
    float p[3] = {2.0f, 0, 0};
    CHECK_NEAR(sp_box_surface_distance(&unit2, p), 1.0f, 1e-6f);
    float corner[3] = {2.0f, 2.0f, 1.0f};
    CHECK_NEAR(sp_box_surface_distance(&unit2, corner), sqrtf(2.0f), 1e-6f);
    CHECK_NEAR(sp_box_solid_distance(&unit2, corner), sqrtf(2.0f), 1e-6f);
}

TEST(box_solid_distance_is_zero_inside)
{
    float p[3] = {0.3f, -0.9f, 0.1f};
    CHECK_NEAR(sp_box_solid_distance(&unit2, p), 0.0f, 0.0f);
    float on_face[3] = {1.0f, 0.0f, 0.0f};
    CHECK_NEAR(sp_box_surface_distance(&unit2, on_face), 0.0f, 1e-7f);
}

TEST(box_intersection_volume_of_overlapping_touching_and_apart_boxes)
{
    sp_box a = {.c = {0, 0, 0}, .s = {2, 2, 2}};
    sp_box b = {.c = {1, 1, 1}, .s = {2, 2, 2}};
    CHECK_NEAR(sp_box_intersection_volume(&a, &b), 1.0f, 1e-6f);
    sp_box touching = {.c = {2, 0, 0}, .s = {2, 2, 2}};
    CHECK_NEAR(sp_box_intersection_volume(&a, &touching), 0.0f, 0.0f);
    sp_box apart = {.c = {5, 0, 0}, .s = {1, 1, 1}};
    CHECK_NEAR(sp_box_intersection_volume(&a, &apart), 0.0f, 0.0f);
    sp_box inner = {.c = {0.2f, 0, 0}, .s = {0.5f, 0.5f, 0.5f}};
    CHECK_NEAR(sp_box_intersection_volume(&a, &inner), 0.125f, 1e-6f);
}

TEST(box_volume_of_degenerate_box_is_zero)
{
    sp_box flat = {.c = {0, 0, 0}, .s = {1, 0, 1}};
    sp_box neg = {.c = {0, 0, 0}, .s = {1, -1, 1}};
    CHECK_NEAR(sp_box_volume(&flat), 0.0f, 0.0f);
    CHECK_NEAR(sp_box_volume(&neg), 0.0f, 0.0f);
    CHECK_NEAR(sp_box_volume(&unit2), 8.0f, 1e-6f);
}

TEST(bounds_of_points_and_boxes)
{
    float pts[] = {1, 2, 3, -1, 0, 5, 0.5f, -2, 4};
    sp_bounds r = sp_bounds_of_points(pts, 3);
    CHECK_NEAR(r.lo[0], -1, 0);
    CHECK_NEAR(r.hi[0], 1, 0);
    CHECK_NEAR(r.lo[1], -2, 0);
    CHECK_NEAR(r.hi[2], 5, 0);
    CHECK_NEAR(sp_bounds_volume(&r), 2 * 4 * 2, 1e-5);
    CHECK_NEAR(sp_bounds_diagonal(&r), sqrtf(4 + 16 + 4), 1e-5);
    sp_box boxes[2] = {{.c = {0, 0, 0}, .s = {1, 1, 1}}, {.c = {3, 0, 0}, .s = {1, 3, 1}}};
    sp_bounds b = sp_bounds_of_boxes(boxes, 2);
    CHECK_NEAR(b.lo[0], -0.5f, 1e-6);
    CHECK_NEAR(b.hi[0], 3.5f, 1e-6);
    CHECK_NEAR(b.hi[1], 1.5f, 1e-6);
    sp_bounds e = sp_bounds_empty();
    CHECK(sp_bounds_is_empty(&e));
    CHECK_NEAR(sp_bounds_volume(&e), 0, 0);
}

TEST(union_volume_counts_overlap_once)
{
    sp_box boxes[2] = {{.c = {0, 0, 0}, .s = {2, 2, 2}}, {.c = {1, 1, 1}, .s = {2, 2, 2}}};
    CHECK_NEAR(sp_boxes_union_volume(boxes, 2), 8 + 8 - 1, 1e-9);
    sp_box same[2] = {boxes[0], boxes[0]};
    CHECK_NEAR(sp_boxes_union_volume(same, 2), 8, 1e-9);
}

TEST(iou_of_identical_shifted_and_disjoint_unions)
{
    sp_box a[1] = {{.c = {0, 0, 0}, .s = {2, 2, 2}}};
    sp_box b[1] = {{.c = {1, 0, 0}, .s = {2, 2, 2}}};
    sp_box far[1] = {{.c = {9, 0, 0}, .s = {1, 1, 1}}};
    CHECK_NEAR(sp_boxes_iou(a, 1, a, 1), 1.0, 1e-12);
    CHECK_NEAR(sp_boxes_iou(a, 1, b, 1), 4.0 / 12.0, 1e-9);
    CHECK_NEAR(sp_boxes_iou(a, 1, far, 1), 0.0, 0);
}

TEST(surface_samples_lie_on_exposed_faces_only)
{
    sp_box boxes[2] = {{.c = {0, 0, 0}, .s = {2, 2, 2}}, {.c = {0, 1.25f, 0}, .s = {1, 1, 1}}};
    size_t k = 4000;
    float *xyz = malloc(3 * k * sizeof(float));
    REQUIRE(xyz);
    size_t n = sp_boxes_sample_surface(boxes, 2, k, 7, xyz);
    CHECK(n > k * 8 / 10);
    CHECK(n < k * 95 / 100); /* faces buried in the other box are dropped */
    int bad = 0;
    for (size_t i = 0; i < n; i++) {
        float d0 = sp_box_surface_distance(&boxes[0], xyz + 3 * i);
        float d1 = sp_box_surface_distance(&boxes[1], xyz + 3 * i);
        float d = d0 < d1 ? d0 : d1;
        bad += d > 1e-5f;
        /* nothing strictly inside either box */
        bad += sp_box_solid_distance(&boxes[0], xyz + 3 * i) == 0 && d0 > 1e-5f;
    }
    CHECK_INT(bad, 0);
    float *again = malloc(3 * k * sizeof(float));
    REQUIRE(again);
    CHECK_INT(sp_boxes_sample_surface(boxes, 2, k, 7, again), n);
    int same = 1;
    for (size_t i = 0; i < 3 * n; i++)
        same &= xyz[i] == again[i];
    CHECK(same);
    free(xyz);
    free(again);
}

/* A rotation about y by 30 degrees, scaled by 2.5, then moved by (1, -2, 3). */
static void rigid_scale(float m[16])
{
    const float c = 2.5f * cosf(0.5235988f), s = 2.5f * sinf(0.5235988f);
    const float v[16] = {c, 0, s, 1, 0, 2.5f, 0, -2, -s, 0, c, 3, 0, 0, 0, 1};
    for (int i = 0; i < 16; i++)
        m[i] = v[i];
}

TEST(affine_apply_and_mul_compose_in_order)
{
    float m[16], t[16] = {1, 0, 0, 10, 0, 1, 0, 20, 0, 0, 1, 30, 0, 0, 0, 1};
    rigid_scale(m);
    const float p[3] = {0.5f, -1.0f, 2.0f};
    float q[3];
    sp_affine_apply(m, p, q);
    const float c = 2.5f * cosf(0.5235988f), s = 2.5f * sinf(0.5235988f);
    CHECK_NEAR(q[0], c * 0.5f + s * 2.0f + 1, 1e-5);
    CHECK_NEAR(q[1], -2.5f - 2, 1e-5);
    CHECK_NEAR(q[2], -s * 0.5f + c * 2.0f + 3, 1e-5);
    /* t m applies m first, then t's translation; in place into out = a works */
    float tm[16], r[3];
    sp_affine_mul(t, m, tm);
    sp_affine_apply(tm, p, r);
    CHECK_NEAR(r[0], q[0] + 10, 1e-5);
    CHECK_NEAR(r[1], q[1] + 20, 1e-5);
    CHECK_NEAR(r[2], q[2] + 30, 1e-5);
    sp_affine_mul(t, m, t);
    for (int i = 0; i < 16; i++)
        CHECK_NEAR(t[i], tm[i], 0);
    CHECK_NEAR(tm[12] + tm[13] + tm[14], 0, 0);
    CHECK_NEAR(tm[15], 1, 0);
    /* out may be p */
    float pp[3] = {p[0], p[1], p[2]};
    sp_affine_apply(m, pp, pp);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(pp[k], q[k], 0);
}

TEST(affine_invert_undoes_a_scaled_rotation_and_refuses_a_flat_map)
{
    float m[16], inv[16], id[16];
    rigid_scale(m);
    CHECK_INT(sp_affine_invert(m, inv), 0);
    sp_affine_mul(inv, m, id);
    for (int i = 0; i < 16; i++)
        CHECK_NEAR(id[i], (i % 5) == 0 ? 1.0f : 0.0f, 1e-6);
    const float p[3] = {3, 4, 5};
    float q[3], back[3];
    sp_affine_apply(m, p, q);
    sp_affine_apply(inv, q, back);
    for (int k = 0; k < 3; k++)
        CHECK_NEAR(back[k], p[k], 1e-5);
    /* a tiny scale is no reason to refuse: singular is relative to the size */
    float tiny[16] = {1e-4f, 0, 0, 0, 0, 1e-4f, 0, 0, 0, 0, 1e-4f, 0, 0, 0, 0, 1};
    CHECK_INT(sp_affine_invert(tiny, inv), 0);
    CHECK_NEAR(inv[0], 1e4f, 1);
    /* a map that flattens y, one with NaN, and all zeros are refused, out left alone */
    const float flat[16] = {1, 0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1};
    float nan_m[16] = {1, 0, 0, 0, 0, 1, 0, 0, 0, 0, NAN, 0, 0, 0, 0, 1}, zero[16] = {0};
    float keep[16];
    for (int i = 0; i < 16; i++)
        keep[i] = inv[i] = (float)i;
    CHECK_INT(sp_affine_invert(flat, inv), -1);
    CHECK_INT(sp_affine_invert(nan_m, inv), -1);
    CHECK_INT(sp_affine_invert(zero, inv), -1);
    for (int i = 0; i < 16; i++)
        CHECK_NEAR(inv[i], keep[i], 0);
    /* in place */
    float m2[16];
    rigid_scale(m2);
    CHECK_INT(sp_affine_invert(m2, m2), 0);
    sp_affine_invert(m, inv);
    for (int i = 0; i < 16; i++)
        CHECK_NEAR(m2[i], inv[i], 0);
}

TEST(stats_median_of_odd_even_and_empty_arrays_and_sorting)
{
    double odd[5] = {3, -1, 7, 2, 2};
    CHECK_NEAR(sp_median_in_place(odd, 5), 2.0, 0.0);
    CHECK(odd[0] == -1 && odd[4] == 7); /* sorted in place */
    double even[4] = {10, 1, 4, 2};
    CHECK_NEAR(sp_median_in_place(even, 4), 3.0, 0.0);
    CHECK(isnan(sp_median_in_place(even, 0)));
    float f[6] = {0.5f, -2, 9, 0.25f, -2, 1};
    sp_sort_floats(f, 6);
    for (int i = 1; i < 6; i++)
        CHECK(f[i - 1] <= f[i]);
    CHECK(f[0] == -2 && f[5] == 9);
}
