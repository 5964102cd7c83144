/* Labels from boxes and the ShapeNet-part IoU. */
#include <string.h>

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

TEST(part_iou_by_label_gives_each_label_its_own_term_and_marks_absent_ones)
{
    int truth[] = {0, 0, 1, 1, -1};
    int half[] = {0, 1, 1, 1, 0};
    double per[3] = {9, 9, 9};
    double mean = sp_part_iou_by_label(half, truth, 5, 3, per);
    CHECK_NEAR(per[0], 0.5, 1e-12);
    CHECK_NEAR(per[1], 2.0 / 3.0, 1e-12);
    CHECK_NEAR(per[2], -1.0, 1e-12); /* neither side has label 2 */
    CHECK_NEAR(mean, sp_part_iou(half, truth, 5, 3), 1e-15);
}

TEST(nearest_box_gives_the_part_instance_of_every_point)
{
    /* two legs of one label: the label cannot tell them apart, the box index can */
    sp_box boxes[3] = {{.c = {0, 1, 0}, .s = {2, 0.2f, 2}},
                       {.c = {-0.9f, 0.45f, 0}, .s = {0.1f, 0.9f, 0.1f}},
                       {.c = {0.9f, 0.45f, 0}, .s = {0.1f, 0.9f, 0.1f}}};
    int labels[3] = {0, 1, 1};
    float pts[] = {0, 1, 0,   -0.9f, 0.2f, 0,   0.9f, 0.2f, 0,   1.5f, 0.3f, 0};
    int part[4], label[4];
    sp_label_nearest_box(boxes, 3, pts, 4, part);
    sp_label_by_boxes(boxes, labels, 3, pts, 4, label);
    CHECK_INT(part[0], 0);
    CHECK_INT(part[1], 1);
    CHECK_INT(part[2], 2);
    CHECK_INT(part[3], 2);
    for (int i = 0; i < 4; i++)
        CHECK_INT(label[i], labels[part[i]]);
    sp_label_nearest_box(boxes, 0, pts, 1, part);
    CHECK_INT(part[0], -1);
}

TEST(part_instance_iou_matches_instances_one_to_one_and_charges_misses)
{
    sp_error err = {0};
    double v = -1;
    /* truth: instances 5 and 9 (any ids), one unlabelled point */
    int truth[] = {5, 5, 9, 9, -1};
    int perfect[] = {2, 2, 0, 0, 1}; /* other ids, same split; the unlabelled point ignored */
    REQUIRE(sp_part_instance_iou(perfect, truth, 5, &v, &err) == 0);
    CHECK_NEAR(v, 1.0, 1e-12);
    int merged[] = {0, 0, 0, 0, 0}; /* both as one: IoU 1/2 with one, the other missed */
    REQUIRE(sp_part_instance_iou(merged, truth, 5, &v, &err) == 0);
    CHECK_NEAR(v, 0.5 / 2.0, 1e-12);
    int split[] = {0, 1, 2, 2, 0}; /* instance 5 split in two: 1/2 matched, 1 spurious */
    REQUIRE(sp_part_instance_iou(split, truth, 5, &v, &err) == 0);
    CHECK_NEAR(v, (0.5 + 1.0) / 3.0, 1e-12);
    int none[] = {-1, -1, -1, -1, -1};
    REQUIRE(sp_part_instance_iou(none, truth, 5, &v, &err) == 0);
    CHECK_NEAR(v, 0.0, 1e-12);
    int empty_truth[] = {-1, -1};
    REQUIRE(sp_part_instance_iou(none, empty_truth, 2, &v, &err) == 0);
    CHECK_NEAR(v, 1.0, 1e-12);
    /* greedy: the best pair first (truth 1 with pred 0 at 4/5), then truth 0 with pred 1 */
    int t2[] = {0, 0, 0, 1, 1, 1, 1, 1};
    int p2[] = {1, 1, 1, 1, 0, 0, 0, 0};
    REQUIRE(sp_part_instance_iou(p2, t2, 8, &v, &err) == 0);
    CHECK_NEAR(v, (0.75 + 0.8) / 2.0, 1e-12);
}

static void add_box(sp_mesh *m, float x0, float y0, float x1, float y1, int32_t label)
{
    /* two triangles sharing two vertices: one piece */
    uint32_t a, b, c, d;
    sp_mesh_add_vertex(m, x0, y0, 0, &a, NULL);
    sp_mesh_add_vertex(m, x1, y0, 0, &b, NULL);
    sp_mesh_add_vertex(m, x1, y1, 0, &c, NULL);
    sp_mesh_add_vertex(m, x0, y1, 0, &d, NULL);
    sp_mesh_add_face(m, a, b, c, label, NULL);
    sp_mesh_add_face(m, a, c, d, label, NULL);
}

TEST(mesh_part_instances_join_touching_pieces_of_one_label_only)
{
    sp_mesh m;
    sp_mesh_init(&m);
    int seat = sp_mesh_label(&m, "seat", NULL), leg = sp_mesh_label(&m, "leg", NULL);
    add_box(&m, 0, 1, 2, 1.2f, seat);        /* faces 0-1 */
    add_box(&m, 0, 0, 0.1f, 1, leg);         /* 2-3: left leg, touches the seat */
    add_box(&m, 0, -0.2f, 0.1f, 0, leg);     /* 4-5: its foot, touching it: same leg */
    add_box(&m, 1.9f, 0, 2, 1, leg);         /* 6-7: right leg, apart from the left */
    add_box(&m, 5, 0, 6, 1, SP_LABEL_NONE);  /* 8-9: unlabelled */
    int32_t inst[10];
    int n = -1;
    sp_error err = {0};
    REQUIRE(sp_mesh_part_instances(&m, 0.01f, inst, &n, &err) == 0);
    CHECK_INT(n, 3);
    CHECK_INT(inst[0], 0);
    CHECK_INT(inst[1], 0);
    CHECK_INT(inst[2], 1);
    CHECK_INT(inst[3], 1);
    CHECK_INT(inst[4], 1);
    CHECK_INT(inst[6], 2);
    CHECK_INT(inst[7], 2);
    CHECK_INT(inst[8], -1);
    /* a wide gap joins the two legs too, never the seat */
    REQUIRE(sp_mesh_part_instances(&m, 3.0f, inst, &n, &err) == 0);
    CHECK_INT(n, 2);
    CHECK_INT(inst[6], inst[2]);
    CHECK(inst[0] != inst[2]);
    sp_mesh_clear(&m);
}

TEST(mesh_labels_come_from_the_nearest_face_within_the_limit)
{
    sp_mesh m;
    sp_mesh_init(&m);
    int body = sp_mesh_label(&m, "body", NULL), handle = sp_mesh_label(&m, "handle", NULL);
    add_box(&m, 0, 0, 1, 1, body);
    add_box(&m, 1.2f, 0.3f, 1.5f, 0.7f, handle);
    float pts[] = {0.5f, 0.5f, 0.01f,   1.3f, 0.5f, -0.02f,   1.1f, 0.5f, 0.0f,   3, 3, 3};
    int out[4];
    sp_error err = {0};
    REQUIRE(sp_label_by_mesh(&m, pts, 4, 0.5f, out, &err) == 0);
    CHECK_INT(out[0], body);
    CHECK_INT(out[1], handle);
    CHECK(out[2] == body || out[2] == handle); /* halfway: either face is nearest */
    CHECK_INT(out[3], -1);                     /* beyond the limit */
    sp_mesh_clear(&m);
}

TEST(fusion_takes_the_mesh_label_only_where_a_box_of_it_is_near)
{
    /* a body box and a handle box overlapping it; the mesh says body inside the overlap,
     * and handle at a point far from the handle's box */
    sp_box boxes[2] = {{.c = {0, 0, 0}, .s = {2, 2, 2}}, {.c = {1.1f, 0, 0}, .s = {0.6f, 1, 0.2f}}};
    int box_labels[2] = {0, 1};
    float pts[] = {0.95f, 0, 0,   1.3f, 0, 0,   -0.9f, 0, 0,   0, 0, 0};
    int by_box[4], mesh[4] = {0, 1, 1, -1}, out[4];
    sp_label_by_boxes(boxes, box_labels, 2, pts, 4, by_box);
    CHECK_INT(by_box[0], 1); /* deeper in the handle's box than in the body's */
    sp_label_fuse(by_box, mesh, boxes, box_labels, 2, pts, 4, 0.05f, out);
    CHECK_INT(out[0], 0);   /* the mesh moves the border: body */
    CHECK_INT(out[1], 1);   /* agree */
    CHECK_INT(out[2], 0);   /* mesh says handle, but no handle box is near: box label kept */
    CHECK_INT(out[3], by_box[3]); /* no mesh label */
    CHECK_INT(sp_label_source_parse("fused"), SP_LABELS_FUSED);
    CHECK_INT(sp_label_source_parse("nearest"), -1);
    CHECK(strcmp(sp_label_source_name(SP_LABELS_MESH), "mesh") == 0);
}
