/* The scene request and reply of the codec (proto/PROTOCOL.md, `scene`): round trips of
 * every field, and each refusal with its code and a message naming the field. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "proto.h"
#include "test.h"

static int decode_header(const char *header, const float *xyz, size_t n, sp_proto_request *r,
                         sp_proto_error *e)
{
    sp_proto_frame f[2] = {{(void *)header, strlen(header)}, {(void *)xyz, 12 * n}};
    sp_proto_limits lim = {.max_points = 1000};
    return sp_proto_decode_request(f, 2, &lim, r, e);
}

static void refused(const char *extra, const float *xyz, size_t n, int code, const char *frag,
                    int line)
{
    char h[4096];
    snprintf(h, sizeof h, "{\"v\":1,\"type\":\"scene\",\"job\":\"s1\",\"points\":%zu%.3900s}", n, extra);
    sp_proto_request *r = malloc(sizeof *r);
    sp_proto_error e = {0};
    int rc = decode_header(h, xyz, n, r, &e);
    if (rc != code)
        sp_test_failf(__FILE__, line, "%s: got %s (%s), expected %s", h, sp_proto_code_name(rc),
                      e.msg, sp_proto_code_name(code));
    else if (frag && !strstr(e.msg, frag))
        sp_test_failf(__FILE__, line, "%s: message \"%s\" lacks \"%s\"", h, e.msg, frag);
    sp_proto_request_clear(r);
    free(r);
}

#define REFUSED(extra, xyz, n, code, frag) refused((extra), (xyz), (n), (code), (frag), __LINE__)

TEST(proto_scene_request_round_trips_boxes_up_options_and_nan_points)
{
    size_t n = 12;
    float xyz[36];
    for (size_t i = 0; i < 36; i++)
        xyz[i] = (i % 5 == 0) ? NAN : 0.1f * (float)i;
    sp_proto_request *q = malloc(sizeof *q), *r = malloc(sizeof *r);
    sp_proto_request_init(q, SP_PROTO_T_SCENE, "scene-1");
    q->n_points = n;
    q->xyz = xyz;
    q->width = 4;
    q->height = 3;
    q->n_boxes = 2;
    q->boxes[0] = (sp_proto_scene_box){{0.5f, -0.2f, 2.5f}, {0.6f, 0.9f, 0.6f}, 1.25f, "chair"};
    q->boxes[1] = (sp_proto_scene_box){{-1, 0, 3}, {1.2f, 0.75f, 0.8f}, 0, ""};
    q->has_up = 1;
    q->up[1] = -1;
    q->scene.yaw_unknown = 1;
    q->scene.yaw_hypotheses = 8;
    q->scene.complete = 1;
    q->scene.seed = 77;
    q->scene.mesh = 0;
    q->deadline_ms = 2500;
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    REQUIRE(sp_proto_encode_request(q, &m, &e) == 0);
    sp_proto_limits lim = {.max_points = 1000};
    REQUIRE(sp_proto_decode_request(m.f, m.n, &lim, r, &e) == 0);
    CHECK_INT(r->type, SP_PROTO_T_SCENE);
    CHECK_INT(r->n_points, n);
    CHECK_INT(r->width, 4);
    CHECK_INT(r->height, 3);
    CHECK_INT(r->n_boxes, 2);
    CHECK(memcmp(r->boxes, q->boxes, 2 * sizeof r->boxes[0]) == 0);
    CHECK(r->has_up && r->up[1] == -1);
    CHECK(r->scene.yaw_unknown && r->scene.complete && !r->scene.mesh);
    CHECK(r->deadline_ms == 2500);
    CHECK_INT(r->scene.yaw_hypotheses, 8);
    CHECK_INT(r->scene.seed, 77);
    int same = 1;
    for (size_t i = 0; i < 36; i++)
        same &= isnan(xyz[i]) ? isnan(r->xyz[i]) : r->xyz[i] == xyz[i];
    CHECK(same);
    sp_proto_request_clear(r);
    sp_proto_msg_clear(&m);
    free(q);
    free(r);
}

TEST(proto_scene_request_refusals_name_the_field)
{
    float xyz[30] = {0};
    const char *box = "{\"centre\":[0,0,2],\"size\":[1,1,1]}";
    char b[3000];
    REFUSED("", xyz, 10, SP_PROTO_MISSING_FIELD, "boxes");
    snprintf(b, sizeof b, ",\"boxes\":[%s],\"width\":3,\"height\":3", box);
    REFUSED(b, xyz, 10, SP_PROTO_BAD_FIELD, "is not the 10 points");
    snprintf(b, sizeof b, ",\"boxes\":[%s],\"width\":10", box);
    REFUSED(b, xyz, 10, SP_PROTO_BAD_FIELD, "both or neither");
    REFUSED(",\"boxes\":[{\"centre\":[0,0,2],\"size\":[1,0,1]}]", xyz, 10, SP_PROTO_BAD_FIELD,
            "boxes[0].size[1]");
    REFUSED(",\"boxes\":[{\"centre\":[0,0,2],\"size\":[1,1,1],\"colour\":1}]", xyz, 10,
            SP_PROTO_UNKNOWN_FIELD, "colour");
    REFUSED(",\"boxes\":[{\"centre\":[0,0,2],\"size\":[1,1,1],\"family\":\"Chair!\"}]", xyz, 10,
            SP_PROTO_BAD_FIELD, "family");
    snprintf(b, sizeof b, ",\"boxes\":[%s],\"up\":[0,0,0]", box);
    REFUSED(b, xyz, 10, SP_PROTO_BAD_FIELD, "zero vector");
    snprintf(b, sizeof b, ",\"boxes\":[%s],\"options\":{\"yaw_hypotheses\":13}", box);
    REFUSED(b, xyz, 10, SP_PROTO_BAD_FIELD, "yaw_hypotheses");
    snprintf(b, sizeof b, ",\"boxes\":[%s],\"options\":{\"labels\":true}", box);
    REFUSED(b, xyz, 10, SP_PROTO_UNKNOWN_FIELD, "labels");
    /* 65 boxes: over the limit, with the count in the message */
    size_t k = (size_t)snprintf(b, sizeof b, ",\"boxes\":[");
    for (int i = 0; i < 65; i++)
        k += (size_t)snprintf(b + k, sizeof b - k, "%s%s", i ? "," : "", "{\"centre\":[0,0,2],\"size\":[1,1,1]}");
    snprintf(b + k, sizeof b - k, "]");
    REFUSED(b, xyz, 10, SP_PROTO_BAD_FIELD, "65 boxes, limit 64");
    /* NaN is no depth, infinity is refused with its index */
    snprintf(b, sizeof b, ",\"boxes\":[%s]", box);
    xyz[4] = INFINITY;
    REFUSED(b, xyz, 10, SP_PROTO_BAD_POINTS, "point 1: coordinate y is infinite");
    xyz[4] = NAN;
    sp_proto_request *r = malloc(sizeof *r);
    sp_proto_error e = {0};
    char h[3100];
    snprintf(h, sizeof h, "{\"v\":1,\"type\":\"scene\",\"job\":\"s1\",\"points\":10%.3000s}", b);
    CHECK(decode_header(h, xyz, 10, r, &e) == 0);
    sp_proto_request_clear(r);
    free(r);
}

TEST(proto_scene_reply_round_trips_objects_mesh_and_inferred_points)
{
    sp_proto_scene_reply *p = calloc(1, sizeof *p);
    p->n_points = 6;
    p->up[1] = -1;
    p->up_estimated = 1;
    p->has_plane = 1;
    p->plane_normal[1] = -1;
    p->plane_d = 1.3f;
    p->plane_inliers = 900;
    snprintf(p->warning, sizeof p->warning, "a note");
    p->n_objects = 2;
    sp_proto_scene_object objs[2];
    memset(objs, 0, sizeof objs);
    objs[0].ok = 1;
    objs[0].n_points = 3;
    objs[0].yaw = 0.5f;
    snprintf(objs[0].template_name, sizeof objs[0].template_name, "mug_handle");
    snprintf(objs[0].family, sizeof objs[0].family, "mug");
    snprintf(objs[0].retrieved_shape, sizeof objs[0].retrieved_shape, "mug/0001");
    objs[0].energy = 0.02f;
    objs[0].score = 0.03f;
    for (int i = 0; i < 16; i++)
        objs[0].to_scene[i] = i % 5 == 0;
    objs[0].n_labels = 2;
    snprintf(objs[0].labels[0], sizeof objs[0].labels[0], "body");
    snprintf(objs[0].labels[1], sizeof objs[0].labels[1], "handle");
    objs[0].n_faces = 1;
    snprintf(objs[1].error, sizeof objs[1].error, "box 1: 0 frame points inside");
    p->objects = objs;
    p->n_mesh_labels = 2;
    snprintf(p->mesh_labels[0], sizeof p->mesh_labels[0], "body");
    snprintf(p->mesh_labels[1], sizeof p->mesh_labels[1], "handle");
    int32_t po[6] = {0, 0, 0, -1, -2, -1}, pl[6] = {0, 1, 0, -1, -1, -1};
    float v[9] = {0, 0, 1, 1, 0, 1, 0, 1, 1};
    uint32_t f[3] = {0, 1, 2};
    int32_t fo[1] = {0}, fl[1] = {1};
    float inf[6] = {0.5f, 0.5f, 1, 0.2f, 0.2f, 1};
    int32_t io[2] = {0, 0};
    p->point_objects = po;
    p->point_labels = pl;
    p->has_mesh = 1;
    p->n_vertices = 3;
    p->n_faces = 1;
    p->vertices = v;
    p->faces = f;
    p->face_objects = fo;
    p->face_labels = fl;
    p->n_inferred = 2;
    p->inferred = inf;
    p->inferred_objects = io;
    snprintf(p->models.version, sizeof p->models.version, "fnv1a64:0123456789abcdef");
    p->models.generation = 1;
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    REQUIRE(sp_proto_encode_scene_reply("s-r", p, &m, &e) == 0);
    CHECK_INT(m.n, 9);
    sp_proto_reply *r = malloc(sizeof *r);
    REQUIRE(sp_proto_decode_reply(m.f, m.n, r, &e) == 0);
    REQUIRE(r->type == SP_PROTO_T_SCENE);
    const sp_proto_scene_reply *q = &r->scene;
    CHECK(q->up_estimated && q->has_plane && q->plane_inliers == 900 && q->plane_d == 1.3f);
    CHECK(strcmp(q->warning, "a note") == 0);
    REQUIRE(q->n_objects == 2);
    CHECK(q->objects[0].ok && !q->objects[1].ok);
    CHECK(strcmp(q->objects[0].family, "mug") == 0);
    CHECK(strcmp(q->objects[0].retrieved_shape, "mug/0001") == 0);
    CHECK(strcmp(q->objects[0].labels[1], "handle") == 0);
    CHECK(memcmp(q->objects[0].to_scene, objs[0].to_scene, sizeof objs[0].to_scene) == 0);
    CHECK(strstr(q->objects[1].error, "0 frame points") != NULL);
    CHECK(memcmp(q->point_objects, po, sizeof po) == 0);
    CHECK(memcmp(q->point_labels, pl, sizeof pl) == 0);
    CHECK(q->n_vertices == 3 && q->n_faces == 1 && q->face_labels[0] == 1);
    CHECK(q->n_inferred == 2 && q->inferred[2] == 1 && q->inferred_objects[1] == 0);
    sp_proto_reply_clear(r);
    /* a point naming an object the reply lacks is refused */
    po[3] = 2;
    REQUIRE(sp_proto_encode_scene_reply("s-r", p, &m, &e) == 0);
    CHECK(sp_proto_decode_reply(m.f, m.n, r, &e) == SP_PROTO_BAD_FIELD);
    CHECK(strstr(e.msg, "point_objects[3]") != NULL);
    sp_proto_msg_clear(&m);
    free(r);
    free(p);
}
