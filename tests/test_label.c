/* Labels from boxes and the ShapeNet-part IoU. */
#include "label.h"
#include "test.h"

TEST(points_take_the_label_of_the_box_they_are_in_or_nearest)
{
    sp_box boxes[2] = {{.c = {0, 0, 0}, .s = {2, 2, 2}}, {.c = {0, 2, 0}, .s = {1, 2, 1}}};
    int labels[2] = {7, 3};
    float pts[] = {0, 0, 0,   0, 2.5f, 0,   3, 0, 0,   0.2f, 1.05f, 0,   0, 0.95f, 0};
    int out[5];
    sp_label_by_boxes(boxes, labels, 2, pts, 5, out);
    CHECK_INT(out[0], 7);
    CHECK_INT(out[1], 3);
    CHECK_INT(out[2], 7);
    CHECK_INT(out[3], 3); /* inside the upper box only */
    CHECK_INT(out[4], 7); /* inside both: deeper in the lower one */
}

TEST(part_iou_counts_absent_parts_as_one_and_skips_unlabelled_points)
{
    int truth[] = {0, 0, 1, 1, -1};
    int same[] = {0, 0, 1, 1, 2};
    int half[] = {0, 1, 1, 1, 0};
    CHECK_NEAR(sp_part_iou(same, truth, 5, 3), 1.0, 1e-12); /* label 2 absent in both */
    /* label 0: 1/2, label 1: 2/3, label 2: absent -> 1 */
    CHECK_NEAR(sp_part_iou(half, truth, 5, 3), (0.5 + 2.0 / 3.0 + 1.0) / 3.0, 1e-12);
}
