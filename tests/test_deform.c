/* Box-wise skinning: exact inside isolated boxes, identity for equal boxes, mesh kept. */
#include "deform.h"
#include "test.h"

TEST(deform_maps_points_inside_an_isolated_box_by_its_affine_map)
{
    sp_box src[2] = {{.c = {0, 0, 0}, .s = {1, 1, 1}}, {.c = {10, 0, 0}, .s = {1, 1, 1}}};
    sp_box dst[2] = {{.c = {0, 1, 0}, .s = {2, 1, 0.5f}}, {.c = {10, 0, 0}, .s = {1, 1, 1}}};
    float p[] = {0.25f, -0.2f, 0.4f, 0, 0, 0};
    sp_deform_points(src, dst, 2, p, 2, 0);
    CHECK_NEAR(p[0], 0.5f, 1e-5);
    CHECK_NEAR(p[1], 1.0f - 0.2f, 1e-5);
    CHECK_NEAR(p[2], 0.2f, 1e-5);
    CHECK_NEAR(p[3], 0, 1e-5);
    CHECK_NEAR(p[4], 1, 1e-5);
}

TEST(deform_with_equal_boxes_leaves_points_unchanged_with_global_fit)
{
    sp_box b[2] = {{.c = {0, 0.5f, 0}, .s = {1, 0.1f, 1}}, {.c = {0, 0.2f, 0}, .s = {0.1f, 0.5f, 0.1f}}};
    float p[] = {0.5f, 0.55f, 0.5f, -0.52f, 0.0f, 0.1f, 0.3f, 0.9f, -0.2f, 0, 0.3f, 0};
    float q[12];
    for (int i = 0; i < 12; i++)
        q[i] = p[i];
    sp_deform_points(b, b, 2, q, 4, 1);
    for (int i = 0; i < 12; i++)
        CHECK_NEAR(q[i], p[i], 1e-5);
}

TEST(deform_global_fit_puts_points_in_the_target_boxes_bounds)
{
    sp_box src[1] = {{.c = {0, 0, 0}, .s = {1, 1, 1}}};
    sp_box dst[1] = {{.c = {1, 2, 3}, .s = {2, 4, 6}}};
    float p[] = {-0.5f, -0.5f, -0.5f, 0.5f, 0.5f, 0.5f, 0.1f, 0.2f, 0.3f};
    sp_deform_points(src, dst, 1, p, 3, 1);
    CHECK_NEAR(p[0], 0, 1e-5);
    CHECK_NEAR(p[1], 0, 1e-5);
    CHECK_NEAR(p[2], 0, 1e-5);
    CHECK_NEAR(p[3], 2, 1e-5);
    CHECK_NEAR(p[4], 4, 1e-5);
    CHECK_NEAR(p[5], 6, 1e-5);
    CHECK_NEAR(p[6], 1.2f, 1e-5);
}
