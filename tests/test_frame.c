/* Frames without a pose (core/frame.h, issue 13): names of ups and units, up candidates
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
        float c = cosf(yaw), s = sinf(yaw);
        float xr = c * x + s * z, zr = -s * x + c * z;
        float q[3] = {xr, y, zr};
        if (z_up) /* +Y -> +Z, +Z -> -Y */
            q[1] = -zr, q[2] = y;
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

TEST(frame_pcn_airplane_without_a_box_has_its_fuselage_as_body)
{
    if (!have_models())
        return;
    sp_error e = {0};
    sp_cloud_file cf;
    REQUIRE(sp_points_read("tests/data/pcn-partial/airplane.pcd", NULL, &cf, &e) == 0);
    sp_models *m = sp_models_load("models", "/nonexistent", &e);
    REQUIRE(m);
    sp_scan_input in = {.xyz = cf.xyz, .n = cf.n};
    sp_parse_options po;
    sp_parse_options_default(&po);
    po.frame = SP_FRAME_AUTO;
    po.unscaled = 1;
    po.want_mesh = 0;
    sp_parse_result r;
    REQUIRE(sp_parse(m, &in, &po, &r, &e) == 0);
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

TEST(frame_pcn_chair_turned_z_up_comes_out_chair_with_and_without_up)
{
    if (!have_models())
        return;
    sp_error e = {0};
    sp_cloud_file cf;
    REQUIRE(sp_points_read("tests/data/pcn-partial/chair.pcd", NULL, &cf, &e) == 0);
    /* Y-up to Z-up as ROS frames are: (x, y, z) -> (x, -z, y) */
    for (size_t i = 0; i < cf.n; i++) {
        float y = cf.xyz[3 * i + 1], z = cf.xyz[3 * i + 2];
        cf.xyz[3 * i + 1] = -z;
        cf.xyz[3 * i + 2] = y;
    }
    sp_models *m = sp_models_load("models", "/nonexistent", &e);
    REQUIRE(m);
    for (int hint = 0; hint < 2; hint++) {
        sp_scan_input in = {.xyz = cf.xyz, .n = cf.n, .has_up = hint, .up = {0, 0, 1}};
        sp_parse_options po;
        sp_parse_options_default(&po);
        po.frame = SP_FRAME_AUTO;
        po.unscaled = 1;
        po.want_mesh = 0;
        sp_parse_result r;
        REQUIRE(sp_parse(m, &in, &po, &r, &e) == 0);
        printf("    chair z-up %s: %s (%s), up (%.2f %.2f %.2f) %s, back %zu arm %zu\n",
               hint ? "up +z" : "no hint", r.template_name, r.family, r.frame.up[0],
               r.frame.up[1], r.frame.up[2], r.frame.up_source, count_label(&r, "back"),
               count_label(&r, "arm"));
        CHECK(strcmp(r.family, "chair") == 0);
        CHECK(r.frame.up[2] > 0.99f);
        CHECK(strcmp(r.frame.up_source, hint ? "given" : "data") == 0);
        sp_parse_result_clear(&r);
    }
    sp_models_destroy(&m);
    sp_cloud_file_clear(&cf);
}
