/* Frames without a pose (core/recovery/frame.h, issue 13): names of ups and units, up candidates
 * and footprint yaw of synthetic scans with a known up, yaw and scale, poses, the
 * protocol's new fields, and the shipped PCN scans in other frames. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "frame.h"
#include "pipeline.h"
#include "pointio.h"
#include "proto.h"
#include "rng.h"
#include "test.h"

#define PI 3.14159265358979

TEST(frame_up_names_and_vectors_parse_and_bad_ones_fail)
{
    float up[3];
    sp_error e = {0};
    REQUIRE(sp_frame_parse_up("+z", up, &e) == 0);
    CHECK(up[0] == 0 && up[1] == 0 && up[2] == 1);
    REQUIRE(sp_frame_parse_up("camera", up, &e) == 0);
    CHECK(up[0] == 0 && up[1] == -1 && up[2] == 0);
    REQUIRE(sp_frame_parse_up("0,0,2", up, &e) == 0);
    CHECK_NEAR(up[2], 1, 1e-6);
    CHECK(sp_frame_parse_up("0,0,0", up, &e) == SP_EINVAL);
    CHECK(strstr(e.msg, "zero") != NULL);
    CHECK(sp_frame_parse_up("upwards", up, &e) == SP_EINVAL);
    CHECK(sp_frame_parse_up("1,2", up, &e) == SP_EINVAL);
    sp_units u;
    REQUIRE(sp_units_parse("mm", &u, &e) == 0);
    CHECK_NEAR(sp_units_scale(u), 0.001, 1e-12);
    CHECK(sp_units_parse("inch", &u, &e) == SP_EINVAL);
    CHECK_INT(sp_units_of_scale(0.01), SP_UNITS_CM);
    sp_frame_mode fm;
    CHECK(sp_frame_mode_parse("canonical", &fm, &e) == 0 && fm == SP_FRAME_CANONICAL);
    CHECK(sp_frame_mode_parse("guess", &fm, &e) == SP_EINVAL);
}

TEST(frame_yaw_error_respects_symmetry)
{
    CHECK_NEAR(sp_frame_yaw_error_deg(0, (float)PI, 1), 180, 1e-3);
    CHECK_NEAR(sp_frame_yaw_error_deg(0, (float)PI, 2), 0, 1e-3);
    CHECK_NEAR(sp_frame_yaw_error_deg(0.1f, (float)(2 * PI - 0.1), 1), 2 * 0.1 * 180 / PI, 1e-2);
    CHECK_NEAR(sp_frame_yaw_error_deg(0, (float)(PI / 2 + 0.05), 4), 0.05 * 180 / PI, 1e-2);
}

/* Writes point (x, y, z), turned by yaw about +Y, to out. */
static void put_turned(float x, float y, float z, float yaw, float *out)
{
    float c = cosf(yaw), s = sinf(yaw);
    out[0] = c * x + s * z;
    out[1] = y;
    out[2] = -s * x + c * z;
}

/* Points on the faces of a box (w x h x d, a dresser-like block) turned by yaw about +Y,
 * then the whole frame turned so that +Y goes to up (a rotation about +X by -90 degrees for
 * Z-up), scaled by scale. The top and the two faces towards +X, +Z are sampled. */
static float *box_scan(float yaw, int z_up, float scale, size_t *n)
{
    const float w = 1.0f, h = 0.6f, d = 0.45f;
    size_t per = 1500, total = 3 * per;
    float *p = malloc(3 * total * sizeof *p);
    sp_rng rng;
    sp_rng_seed(&rng, 5);
    for (size_t i = 0; i < total; i++) {
        float u = (float)sp_rng_uniform(&rng), v = (float)sp_rng_uniform(&rng), x, y, z;
        if (i < per)
            x = (u - 0.5f) * w, y = h, z = (v - 0.5f) * d;
        else if (i < 2 * per)
            x = w / 2, y = v * h, z = (u - 0.5f) * d;
        else
            x = (u - 0.5f) * w, y = v * h, z = d / 2;
        float q[3];
        put_turned(x, y, z, yaw, q);
        if (z_up) { /* +Y -> +Z, +Z -> -Y */
            float zr = q[2];
            q[2] = q[1], q[1] = -zr;
        }
        for (int k = 0; k < 3; k++)
            p[3 * i + k] = scale * q[k];
    }
    *n = total;
    return p;
}

TEST(frame_candidates_hold_the_true_up_and_yaw_of_turned_box_scans)
{
    float yaws[3] = {0.3f, 1.1f, -0.7f};
    for (int zup = 0; zup < 2; zup++)
        for (int k = 0; k < 3; k++) {
            size_t n;
            float *p = box_scan(yaws[k], zup, zup ? 1000.0f : 1.0f, &n);
            REQUIRE(p);
            sp_frame_candidates fc;
            sp_error e = {0};
            REQUIRE(sp_frame_candidates_find(p, n, NULL, NULL, &fc, &e) == 0);
            float truth[3] = {0, zup ? 0.0f : 1.0f, zup ? 1.0f : 0.0f};
            int found = -1;
            for (int i = 0; i < fc.n; i++)
                if (sp_frame_angle_deg(fc.up[i], truth) < 2)
                    found = i;
            CHECK(found >= 0);
            CHECK(fc.n >= 6 && fc.n <= SP_FRAME_MAX_UPS);
            if (found >= 0) {
                /* the footprint's yaw is the box's, modulo 90 degrees; in the Z-up frame the
                 * level frame of +Z has x = +X and z = x cross up = -Y, the box's +Z */
                CHECK(sp_frame_yaw_error_deg(fc.yaw0[found], yaws[k], 4) < 2);
            }
            /* a given up is the only candidate */
            REQUIRE(sp_frame_candidates_find(p, n, truth, NULL, &fc, &e) == 0);
            CHECK_INT(fc.n, 1);
            free(p);
        }
    sp_error e = {0};
    sp_frame_candidates fc;
    float one[24] = {0};
    CHECK(sp_frame_candidates_find(one, 8, NULL, NULL, &fc, &e) == SP_EINVAL);
}

/* Points of an airplane's footprint seen from above (a fuselage 1.6 long and wings 1.2
 * across: a cross), or, with corner set, a box's two visible faces seen from a corner (an
 * L), turned by yaw about +Y (put_turned). */
static float *footprint_scan(float yaw, int corner, size_t *n)
{
    size_t total = 3000;
    float *p = malloc(3 * total * sizeof *p);
    if (!p)
        return NULL;
    sp_rng rng;
    sp_rng_seed(&rng, 9);
    for (size_t i = 0; i < total; i++) {
        float u = (float)sp_rng_uniform(&rng), v = (float)sp_rng_uniform(&rng), x, z;
        if (corner)
            x = i % 3 ? u * 1.0f : 0.0f, z = i % 3 ? 0.0f : v * 0.4f;
        else if (i % 2)
            x = (u - 0.5f) * 0.12f, z = (v - 0.5f) * 1.6f; /* fuselage */
        else
            x = (u - 0.5f) * 1.2f, z = (v - 0.5f) * 0.2f + 0.1f; /* wings */
        put_turned(x, 0.3f * v, z, yaw, p + 3 * i);
    }
    *n = total;
    return p;
}

TEST(frame_footprint_yaw_squares_a_cross_and_an_l_with_the_axes)
{
    float level[9];
    float up[3] = {0, 1, 0};
    sp_frame_level(up, level);
    float yaws[4] = {0.0f, 0.3f, 0.79f, -1.2f};
    for (int corner = 0; corner < 2; corner++)
        for (int k = 0; k < 4; k++) {
            size_t n;
            float *p = footprint_scan(yaws[k], corner, &n);
            REQUIRE(p);
            float got = sp_frame_footprint_yaw(level, p, n);
            printf("    %s turned %.0f deg: footprint yaw %.1f\n", corner ? "L" : "cross",
                   yaws[k] * 180 / PI, got * 180 / PI);
            /* the smallest-area rectangle, used before, put the cross at 45 degrees */
            CHECK(sp_frame_yaw_error_deg(got, yaws[k], 4) < 2);
            free(p);
        }
}

/* A mug's points: the side of a round body (radius 0.2 at the rim, 0.2 or, tapered, 0.14
 * at the foot, 0.4 tall) seen from +Z (the half facing it) or all round, and, with handle
 * set, a handle reaching 0.1 past the body on +X; turned by yaw about +Y as
 * footprint_scan turns its points. */
static float *mug_scan(float yaw, int tapered, int handle, int all_round, size_t *n)
{
    size_t total = 3000;
    float *p = malloc(3 * total * sizeof *p);
    if (!p)
        return NULL;
    sp_rng rng;
    sp_rng_seed(&rng, 5);
    for (size_t i = 0; i < total; i++) {
        float u = (float)sp_rng_uniform(&rng), v = (float)sp_rng_uniform(&rng), x, y, z;
        if (handle && i % 10 == 0) { /* a tenth of the points: a loop's outer face */
            x = 0.2f + 0.1f * u, y = 0.1f + 0.2f * v, z = 0.01f * (u - 0.5f);
        } else {
            float a = all_round ? 2 * (float)PI * u : (float)PI * u; /* z >= 0: the seen half */
            float r = tapered ? 0.14f + 0.06f * v : 0.2f;
            x = r * cosf(a), y = 0.4f * v, z = r * sinf(a);
        }
        put_turned(x, y, z, yaw, p + 3 * i);
    }
    *n = total;
    return p;
}

TEST(frame_protrusion_yaw_puts_a_mugs_handle_on_an_axis_and_finds_none_on_a_plain_body)
{
    float level[9], up[3] = {0, 1, 0};
    sp_frame_level(up, level);
    float yaws[3] = {0.4f, -1.0f, 1.3f};
    for (int tapered = 0; tapered < 2; tapered++)
        for (int all_round = 0; all_round < 2; all_round++)
            for (int k = 0; k < 3; k++) {
                size_t n;
                float got = -1, *p = mug_scan(yaws[k], tapered, 1, all_round, &n);
                REQUIRE(p);
                int found = sp_frame_protrusion_yaw(level, p, n, &got);
                printf("    %s%s mug turned %.0f deg: %s %.1f\n", tapered ? "tapered " : "",
                       all_round ? "all-round" : "half-seen", yaws[k] * 180 / PI,
                       found ? "protrusion yaw" : "no protrusion", got * 180 / PI);
                CHECK(found);
                CHECK(sp_frame_yaw_error_deg(got, yaws[k], 4) < 3);
                free(p);
                p = mug_scan(yaws[k], tapered, 0, all_round, &n); /* no handle */
                REQUIRE(p);
                CHECK(!sp_frame_protrusion_yaw(level, p, n, &got));
                free(p);
            }
}

/* A teacup on its saucer: mug_scan's cup (and handle) lifted onto a disc of radius 0.36,
 * wider than the cup and its handle, which reach 0.3 from the axis. */
static float *teacup_scan(float yaw, int handle, size_t *n)
{
    size_t cup = 0, disc = 1500;
    float *c = mug_scan(yaw, 0, handle, 1, &cup);
    float *p = c ? realloc(c, 3 * (cup + disc) * sizeof *p) : NULL;
    if (!p) {
        free(c);
        return NULL;
    }
    sp_rng rng;
    sp_rng_seed(&rng, 9);
    for (size_t i = 0; i < cup; i++)
        p[3 * i + 1] += 0.04f;
    for (size_t i = 0; i < disc; i++) {
        float a = 2 * (float)PI * (float)sp_rng_uniform(&rng);
        float r = 0.36f * sqrtf((float)sp_rng_uniform(&rng));
        put_turned(r * cosf(a), 0.04f * (float)sp_rng_uniform(&rng), r * sinf(a), yaw,
                   p + 3 * (cup + i));
    }
    *n = cup + disc;
    return p;
}

/* Its handle lies inside the saucer's circle, so the footprint of all the points is round;
 * the points above the foot are a cup with a handle. */
TEST(frame_protrusion_yaw_finds_a_teacups_handle_inside_its_saucers_circle)
{
    float level[9], up[3] = {0, 1, 0};
    sp_frame_level(up, level);
    float yaws[3] = {0.4f, -1.0f, 1.3f};
    for (int k = 0; k < 3; k++) {
        size_t n;
        float got = -1, *p = teacup_scan(yaws[k], 1, &n);
        REQUIRE(p);
        int found = sp_frame_protrusion_yaw(level, p, n, &got);
        printf("    teacup turned %.0f deg: %s %.1f\n", yaws[k] * 180 / PI,
               found ? "protrusion yaw" : "no protrusion", got * 180 / PI);
        CHECK(found);
        CHECK(sp_frame_yaw_error_deg(got, yaws[k], 4) < 3);
        free(p);
        p = teacup_scan(yaws[k], 0, &n); /* a handleless cup on a saucer */
        REQUIRE(p);
        CHECK(!sp_frame_protrusion_yaw(level, p, n, &got));
        free(p);
    }
}

TEST(frame_sensor_below_rules_out_ups)
{
    size_t n;
    float *p = box_scan(0.2f, 0, 1.0f, &n);
    REQUIRE(p);
    float sensor[3] = {0.5f, 2.0f, 2.5f}; /* above and in front */
    sp_frame_candidates fc;
    sp_error e = {0};
    REQUIRE(sp_frame_candidates_find(p, n, NULL, sensor, &fc, &e) == 0);
    float down[3] = {0, -1, 0};
    for (int i = 0; i < fc.n; i++)
        CHECK(sp_frame_angle_deg(fc.up[i], down) > 5);
    free(p);
}

/* An optical frame (+Y down) with the sensor above the object: its up, -Y, weighs as much
 * as +Y and +Z do in their frames, and more than an up lying on its side. */
TEST(frame_sensor_above_an_optical_frame_weighs_minus_y_as_a_frame_convention)
{
    size_t n;
    float *p = box_scan(0.2f, 0, 1.0f, &n);
    REQUIRE(p);
    for (size_t i = 0; i < n; i++) /* 180 degrees about X: +Y -> -Y, +Z -> -Z */
        p[3 * i + 1] = -p[3 * i + 1], p[3 * i + 2] = -p[3 * i + 2];
    float sensor[3] = {0.5f, -1.5f, -2.5f}; /* above (along -Y) and in front */
    sp_frame_candidates fc;
    sp_error e = {0};
    REQUIRE(sp_frame_candidates_find(p, n, NULL, sensor, &fc, &e) == 0);
    float up[3] = {0, -1, 0};
    int found = -1;
    float best_other = 0;
    for (int i = 0; i < fc.n; i++) {
        if (sp_frame_angle_deg(fc.up[i], up) < 1)
            found = i;
        else if (fc.prior[i] > best_other)
            best_other = fc.prior[i];
    }
    REQUIRE(found >= 0);
    CHECK(fabsf(fc.prior[found] - 1.0f) < 1e-6f);
    CHECK(best_other < fc.prior[found]);
    free(p);
}

TEST(frame_pose_turns_scales_and_rests_the_points_on_the_floor)
{
    size_t n;
    float *p = box_scan(0.5f, 1, 1000.0f, &n); /* millimetres, Z-up */
    REQUIRE(p);
    float up[3] = {0, 0, 1}, level[9], pose[16];
    sp_frame_level(up, level);
    sp_frame_pose(level, 0.5f, 0.001, p, n, pose);
    float lo[3] = {1e9f, 1e9f, 1e9f}, hi[3] = {-1e9f, -1e9f, -1e9f};
    for (size_t i = 0; i < n; i++)
        for (int r = 0; r < 3; r++) {
            float v = pose[4 * r] * p[3 * i] + pose[4 * r + 1] * p[3 * i + 1] +
                      pose[4 * r + 2] * p[3 * i + 2] + pose[4 * r + 3];
            lo[r] = fminf(lo[r], v), hi[r] = fmaxf(hi[r], v);
        }
    CHECK_NEAR(lo[1], 0, 1e-5);
    CHECK_NEAR(hi[1], 0.6, 1e-3);       /* the box's height, in metres */
    CHECK_NEAR(hi[0] - lo[0], 1.0, 5e-3); /* its width along canonical x: the yaw undone */
    CHECK_NEAR(hi[2] - lo[2], 0.45, 5e-3);
    CHECK_NEAR(lo[0] + hi[0], 0, 1e-4);
    free(p);
}

TEST(frame_parse_request_up_units_frame_round_trip_and_bad_ones_fail)
{
    float xyz[3 * 16];
    for (int i = 0; i < 48; i++)
        xyz[i] = (float)(i % 7) * 0.1f;
    sp_proto_request r, back;
    sp_proto_request_init(&r, SP_PROTO_T_PARSE, "frame-1");
    r.xyz = xyz;
    r.n_points = 16;
    r.has_up = 1;
    r.up[2] = 1;
    snprintf(r.parse.units, sizeof r.parse.units, "mm");
    snprintf(r.parse.frame, sizeof r.parse.frame, "auto");
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    int enc = sp_proto_encode_request(&r, &m, &e);
    if (enc)
        printf("    encode: %s\n", e.msg);
    REQUIRE(enc == 0);
    REQUIRE(sp_proto_decode_request(m.f, m.n, NULL, &back, &e) == 0);
    CHECK_INT(back.has_up, 1);
    CHECK(back.up[2] == 1);
    CHECK(strcmp(back.parse.units, "mm") == 0);
    CHECK(strcmp(back.parse.frame, "auto") == 0);
    sp_proto_request_clear(&back);
    sp_proto_msg_clear(&m);
    snprintf(r.parse.units, sizeof r.parse.units, "feet");
    /* the encoder checks what it sends as the decoder would: no bad request comes out */
    CHECK_INT(sp_proto_encode_request(&r, &m, &e), SP_PROTO_BAD_FIELD);
    CHECK(strstr(e.msg, "units") != NULL);
    sp_proto_msg_clear(&m);
}

/* --- the shipped PCN scans (need the shipped models) ---------------------------------- */

static int have_models(void)
{
    return access("models/net.weights", R_OK) == 0 && access("models/clusters.db", R_OK) == 0;
}

static size_t count_label(const sp_parse_result *r, const char *name)
{
    size_t c = 0;
    for (size_t i = 0; i < r->n_points; i++)
        c += r->point_labels[i] >= 0 && !strcmp(r->label_names[r->point_labels[i]], name);
    return c;
}

/* sp_parse of in with the frame found (no pose), without a mesh; unscaled for PCN's
 * normalised files. */
static int parse_without_a_pose(const sp_models *m, const sp_scan_input *in, int unscaled,
                                sp_parse_result *r, sp_error *e)
{
    sp_parse_options po;
    sp_parse_options_default(&po);
    po.frame = SP_FRAME_AUTO;
    po.unscaled = unscaled;
    po.want_mesh = 0;
    return sp_parse(m, in, &po, r, e);
}

TEST_TIMEOUT(frame_pcn_airplane_without_a_box_has_its_fuselage_as_body, 600)
{
    if (!have_models())
        return;
    sp_error e = {0};
    sp_cloud_file cf;
    REQUIRE(sp_points_read("tests/data/pcn-partial/airplane.pcd", NULL, &cf, &e) == 0);
    sp_models *m = sp_models_load("models", "/nonexistent", &e);
    REQUIRE(m);
    sp_scan_input in = {.xyz = cf.xyz, .n = cf.n};
    sp_parse_result r;
    REQUIRE(parse_without_a_pose(m, &in, 1, &r, &e) == 0);
    printf("    airplane: %s (%s), up (%.2f %.2f %.2f), yaw %.0f, body %zu wing %zu\n",
           r.template_name, r.family, r.frame.up[0], r.frame.up[1], r.frame.up[2],
           r.frame.yaw * 180 / PI, count_label(&r, "body"), count_label(&r, "wing"));
    CHECK(strcmp(r.family, "airplane") == 0);
    CHECK_INT(r.frame.estimated, 1);
    /* the fuselage holds most of PCN's points: body is the biggest part */
    CHECK(count_label(&r, "body") > count_label(&r, "wing"));
    CHECK(count_label(&r, "body") > r.n_points / 3);
    CHECK(r.frame.up[1] > 0.99f);
    CHECK_INT(r.n_alternatives, 2);
    sp_parse_result_clear(&r);
    sp_models_destroy(&m);
    sp_cloud_file_clear(&cf);
}

TEST_TIMEOUT(frame_pcn_chair_upright_and_turned_z_up_comes_out_chair_with_its_back_as_back, 900)
{
    if (!have_models())
        return;
    sp_error e = {0};
    sp_cloud_file cf;
    REQUIRE(sp_points_read("tests/data/pcn-partial/chair.pcd", NULL, &cf, &e) == 0);
    float *zup = malloc(3 * cf.n * sizeof *zup);
    REQUIRE(zup);
    /* Y-up to Z-up as ROS frames are: (x, y, z) -> (x, -z, y) */
    for (size_t i = 0; i < cf.n; i++) {
        zup[3 * i] = cf.xyz[3 * i];
        zup[3 * i + 1] = -cf.xyz[3 * i + 2];
        zup[3 * i + 2] = cf.xyz[3 * i + 1];
    }
    sp_models *m = sp_models_load("models", "/nonexistent", &e);
    REQUIRE(m);
    /* PCN's own frame (+Y up, the chair facing +X) without a box; Z-up without a hint;
     * Z-up with up +z */
    for (int c = 0; c < 3; c++) {
        sp_scan_input in = {.xyz = c ? zup : cf.xyz, .n = cf.n, .has_up = c == 2,
                            .up = {0, 0, 1}};
        sp_parse_result r;
        REQUIRE(parse_without_a_pose(m, &in, 1, &r, &e) == 0);
        size_t back = count_label(&r, "back"), arm = count_label(&r, "arm");
        printf("    chair %s: %s (%s), up (%.2f %.2f %.2f) %s, yaw %.0f, back %zu arm %zu\n",
               c == 0 ? "pcn frame" : c == 1 ? "z-up, no hint" : "z-up, up +z", r.template_name,
               r.family, r.frame.up[0], r.frame.up[1], r.frame.up[2], r.frame.up_source,
               r.frame.yaw * 180 / PI, back, arm);
        CHECK(strcmp(r.family, "chair") == 0);
        CHECK(c ? r.frame.up[2] > 0.99f : r.frame.up[1] > 0.99f);
        CHECK(strcmp(r.frame.up_source, c == 2 ? "given" : "data") == 0);
        /* the back is the back (issue 13: it was taken for two arms): most of PCN's
         * points are on it, and it faces +X */
        CHECK(back > arm);
        CHECK(back > r.n_points / 3);
        CHECK(sp_frame_yaw_error_deg(r.frame.yaw, (float)(PI / 2), 1) < 20);
        sp_parse_result_clear(&r);
    }
    free(zup);
    sp_models_destroy(&m);
    sp_cloud_file_clear(&cf);
}

/* A mug turned so that its handle's side came out of the footprint's half turn: each square
 * turn needs its own view (framesearch.c, step 1). Before, the turn with the handle where
 * the classifier learnt it took the view of the turn with the handle on the other side,
 * fitted a table there, and the answer came 73 degrees off with 130 points called handle
 * (the test's figures at 7248a96). */
TEST_TIMEOUT(frame_a_turned_mug_keeps_its_handle_and_its_front, 300)
{
    if (!have_models())
        return;
    sp_error e = {0};
    sp_cloud_file cf;
    REQUIRE(sp_points_read("tests/data/posefree/mug_turned.xyz", NULL, &cf, &e) == 0);
    sp_models *m = sp_models_load("models", "/nonexistent", &e);
    REQUIRE(m);
    sp_scan_input in = {.xyz = cf.xyz, .n = cf.n, .has_sensor = 1,
                        .sensor = {0.188145f, 0.182021f, -0.172911f}};
    sp_parse_result r;
    REQUIRE(parse_without_a_pose(m, &in, 0, &r, &e) == 0);
    float front_yaw = atan2f(-0.7560f, 0.6546f); /* the file's header: the mug's +Z */
    size_t handle = count_label(&r, "handle");
    printf("    mug: %s (%s), up (%.2f %.2f %.2f), yaw %.0f (truth %.0f), handle %zu of %zu\n",
           r.template_name, r.family, r.frame.up[0], r.frame.up[1], r.frame.up[2],
           r.frame.yaw * 180 / PI, front_yaw * 180 / PI, handle, r.n_points);
    CHECK(strcmp(r.template_name, "mug_handle") == 0);
    CHECK(r.frame.up[1] > 0.99f);
    CHECK(sp_frame_yaw_error_deg(r.frame.yaw, front_yaw, 1) < 20);
    CHECK(handle > 250 && handle < 420); /* 332 of its points lie on the handle */
    sp_parse_result_clear(&r);
    sp_models_destroy(&m);
    sp_cloud_file_clear(&cf);
}

TEST(frame_parse_reply_carries_frame_confidence_match_and_alternatives)
{
    sp_proto_parse_reply *p = calloc(1, sizeof *p);
    REQUIRE(p);
    snprintf(p->template_name, sizeof p->template_name, "chair_arms");
    snprintf(p->family, sizeof p->family, "chair");
    for (int i = 0; i < 4; i++)
        p->to_caller[5 * i] = 1;
    snprintf(p->models.version, sizeof p->models.version, "templates 1 clusters 2 net 3");
    p->has_frame = 1;
    p->frame.estimated = 1;
    snprintf(p->frame.up_source, sizeof p->frame.up_source, "data");
    p->frame.up[2] = 1;
    p->frame.yaw = 0.5f;
    snprintf(p->frame.units, sizeof p->frame.units, "mm");
    snprintf(p->frame.units_source, sizeof p->frame.units_source, "auto");
    p->frame.scale = 0.001;
    p->frame.up_margin = 0.25f;
    p->frame.yaw_margin = NAN; /* sent as null */
    p->frame.scale_margin = 0.5f;
    p->has_confidence = 1;
    p->confidence = 0.125;
    p->match_none = 1;
    p->n_alternatives = 2;
    snprintf(p->alternatives[0].family, SP_PROTO_NAME_MAX, "sofa");
    snprintf(p->alternatives[0].template_name, SP_PROTO_NAME_MAX, "sofa_arms");
    p->alternatives[0].has_score = 1;
    p->alternatives[0].score = 0.03;
    p->alternatives[0].probability = 0.25f;
    snprintf(p->alternatives[1].family, SP_PROTO_NAME_MAX, "bench");
    snprintf(p->alternatives[1].template_name, SP_PROTO_NAME_MAX, "bench_back");
    p->alternatives[1].probability = 0.125f;
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    int rc = sp_proto_encode_parse_reply("j", p, &m, &e);
    if (rc)
        printf("    encode: %s\n", e.msg);
    REQUIRE(rc == 0);
    sp_proto_reply *r = malloc(sizeof *r);
    REQUIRE(r);
    sp_proto_reply_init(r);
    rc = sp_proto_decode_reply(m.f, m.n, r, &e);
    if (rc)
        printf("    decode: %s\n", e.msg);
    REQUIRE(rc == 0);
    const sp_proto_parse_reply *q = &r->parse;
    CHECK_INT(q->has_frame, 1);
    CHECK_INT(q->frame.estimated, 1);
    CHECK(strcmp(q->frame.up_source, "data") == 0 && strcmp(q->frame.units, "mm") == 0);
    CHECK(q->frame.up[2] == 1 && q->frame.yaw == 0.5f && q->frame.scale == 0.001);
    CHECK(q->frame.up_margin == 0.25f && isnan(q->frame.yaw_margin));
    CHECK_INT(q->has_confidence, 1);
    CHECK(q->confidence == 0.125);
    CHECK_INT(q->match_none, 1);
    CHECK_INT(q->n_alternatives, 2);
    CHECK(strcmp(q->alternatives[0].template_name, "sofa_arms") == 0);
    CHECK(q->alternatives[0].has_score && q->alternatives[0].score == 0.03);
    CHECK(!q->alternatives[1].has_score && q->alternatives[1].probability == 0.125f);
    sp_proto_reply_clear(r);
    free(r);
    sp_proto_msg_clear(&m);
    free(p);
}

/* no_classifier (the evaluation's all-templates baseline) fits every template of the
 * family, whatever the models' classifier would have said: it once picked clusters from
 * the probabilities of a classification that never ran (uninitialised memory) */
TEST_TIMEOUT(parse_without_the_classifier_fits_every_template_of_the_family, 300)
{
    if (!have_models())
        return;
    sp_error e = {0};
    sp_models *m = sp_models_load_uncalibrated("models", "/nonexistent", &e);
    REQUIRE(m);
    sp_cloud_file cf;
    REQUIRE(sp_points_read("tests/data/pcn-partial/chair.pcd", NULL, &cf, &e) == 0);
    sp_scan_input in = {.xyz = cf.xyz, .n = cf.n, .family = "chair"};
    sp_parse_options po;
    sp_parse_options_default(&po);
    po.no_classifier = 1;
    po.unscaled = 1;
    po.want_mesh = 0;
    const sp_family *fam = sp_catalogue_family(sp_models_catalogue(m), "chair");
    REQUIRE(fam);
    sp_parse_result r;
    REQUIRE(sp_parse(m, &in, &po, &r, &e) == 0);
    for (int t = 0; t < fam->n_templates; t++) {
        const char *name = sp_models_catalogue(m)->templates[fam->templates[t]].name;
        int fitted = 0;
        for (int c = 0; c < r.n_candidates; c++)
            fitted |= strcmp(r.candidates[c].template_name, name) == 0 &&
                      isfinite(r.candidates[c].energy);
        printf("    %s %s\n", name, fitted ? "fitted" : "not fitted");
        CHECK(fitted);
    }
    for (int c = 0; c < r.n_candidates; c++)
        CHECK(r.candidates[c].probability == 0); /* nothing the classifier said */
    sp_parse_result_clear(&r);
    sp_models_destroy(&m);
    sp_cloud_file_clear(&cf);
}

TEST_TIMEOUT(frame_pcl_milk_carton_comes_out_none, 600)
{
    if (!have_models())
        return;
    sp_error e = {0};
    sp_models *m = sp_models_load("models", "/nonexistent", &e);
    REQUIRE(m);
    if (!sp_models_has_calibration(m)) { /* models/calibration.json: make calibration */
        sp_models_destroy(&m);
        return;
    }
    sp_cloud_file cf;
    REQUIRE(sp_points_read("tests/data/pcl-scans/milk.pcd", NULL, &cf, &e) == 0);
    /* the carton as PCL's frame has it (the sensor's optical frame, sensor at the origin),
     * with no hint at all, and with the camera's up */
    for (int hint = 0; hint < 2; hint++) {
        sp_scan_input in = {.xyz = cf.xyz, .n = cf.n, .has_sensor = 1, .has_up = hint,
                            .up = {0, -1, 0}};
        sp_parse_options po;
        sp_parse_options_default(&po);
        po.frame = SP_FRAME_AUTO;
        po.want_mesh = 0;
        sp_parse_result r;
        REQUIRE(sp_parse(m, &in, &po, &r, &e) == 0);
        printf("    milk %s: %s (%s), confidence %.3f, match %s\n", hint ? "up camera" : "no hint",
               r.template_name, r.family, r.confidence, r.match_none ? "none" : "best");
        CHECK(isfinite(r.confidence) && r.confidence >= 0 && r.confidence <= 1);
        /* "none" either way, as the issue asks. With the camera's up it was a mug_handle at
         * confidence 0.70 under the models of 2026-12-17 until the frame search weighed
         * templates and the answer's shape distance was measured in its template's
         * spacings (then recalibrated): since, a dresser at 0.004, "none" */
        CHECK_INT(r.match_none, 1);
        CHECK(r.family[0] != '\0'); /* the best guess is still attached */
        sp_parse_result_clear(&r);
    }
    sp_models_destroy(&m);
    sp_cloud_file_clear(&cf);
}
