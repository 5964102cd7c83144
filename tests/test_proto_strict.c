/* The codec's strictness (issue 18): every string and field name read whole (an escaped
 * NUL, \u0000, is refused as bad_field wherever it is, never read up to it); points whose
 * extent float arithmetic cannot hold after normalisation refused as bad_points with the
 * reason; replies that would carry a non-finite number refused by the encoder; and, over
 * the fuzzer's protocol corpus (tests/fuzz-corpus/proto), every reply that decodes holds
 * finite numbers only. */
#include <cJSON.h>
#include <dirent.h>
#include <float.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fileio.h"
#include "fit.h"
#include "proto.h"
#include "test.h"

static float *grid_points(size_t n)
{
    float *xyz = malloc(12 * n + 4);
    for (size_t i = 0; i < n; i++) {
        xyz[3 * i] = (float)(i % 7) * 0.1f - 0.3f;
        xyz[3 * i + 1] = (float)(i % 11) * 0.05f;
        xyz[3 * i + 2] = (float)(i % 5) * 0.07f - 0.1f;
    }
    return xyz;
}

/* Decodes header text with one points frame of n points (none when xyz is NULL). */
static int decode_with(const char *header, const float *xyz, size_t n, sp_proto_request *r,
                       sp_proto_error *e)
{
    sp_proto_frame f[2] = {{(void *)header, strlen(header)}, {(void *)xyz, 12 * n}};
    sp_proto_limits lim = {.max_points = 1000};
    return sp_proto_decode_request(f, xyz ? 2 : 1, &lim, r, e);
}

static void expect_code(const char *header, const float *xyz, size_t n, int code,
                        const char *fragment, int line)
{
    sp_proto_request r;
    sp_proto_error e = {0};
    int rc = decode_with(header, xyz, n, &r, &e);
    if (rc != code)
        sp_test_failf(__FILE__, line, "%s: got %s (%s), expected %s", header,
                      sp_proto_code_name(rc), e.msg, sp_proto_code_name(code));
    else if (fragment && !strstr(e.msg, fragment))
        sp_test_failf(__FILE__, line, "%s: message \"%s\" lacks \"%s\"", header, e.msg, fragment);
    sp_proto_request_clear(&r);
}

#define EXPECT_CODE(h, xyz, n, code, frag) expect_code((h), (xyz), (n), (code), (frag), __LINE__)

TEST(proto_an_escaped_nul_in_any_string_or_field_name_is_bad_field)
{
    float *p = grid_points(10);
    /* the same requests without the NUL are fine: the refusal is the NUL's */
    EXPECT_CODE("{\"v\":1,\"type\":\"ping\",\"job\":\"abcd\"}", NULL, 0, SP_PROTO_OK, NULL);
    EXPECT_CODE("{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"template\":\"chair\",\"points\":10,"
                "\"options\":{\"seed\":2}}", p, 10, SP_PROTO_OK, NULL);
    /* every string field of every request type */
    EXPECT_CODE("{\"v\":1,\"type\":\"ping\",\"job\":\"ab\\u0000cd\"}", NULL, 0,
                SP_PROTO_BAD_FIELD, "job: an escaped NUL");
    EXPECT_CODE("{\"v\":1,\"type\":\"ping\\u0000x\",\"job\":\"a\"}", NULL, 0, SP_PROTO_BAD_FIELD,
                "type: an escaped NUL");
    EXPECT_CODE("{\"v\":1,\"type\":\"cancel\",\"job\":\"a\",\"target\":\"robot\\u0000X\"}", NULL,
                0, SP_PROTO_BAD_FIELD, "target: an escaped NUL");
    EXPECT_CODE("{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"template\":\"chair\\u0000x\","
                "\"points\":10}", p, 10, SP_PROTO_BAD_FIELD, "template: an escaped NUL");
    EXPECT_CODE("{\"v\":1,\"type\":\"parse\",\"job\":\"a\",\"family\":\"chair\\u0000\","
                "\"points\":10}", p, 10, SP_PROTO_BAD_FIELD, "family: an escaped NUL");
    EXPECT_CODE("{\"v\":1,\"type\":\"scene\",\"job\":\"a\",\"points\":10,\"boxes\":[{\"centre\":"
                "[0,0,0],\"size\":[1,1,1],\"family\":\"\\u0000chair\"}]}", p, 10,
                SP_PROTO_BAD_FIELD, "boxes[0].family: an escaped NUL");
    /* field names, at the top and inside objects */
    EXPECT_CODE("{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"template\":\"chair\",\"points\":10,"
                "\"options\\u0000typo\":{}}", p, 10, SP_PROTO_BAD_FIELD, "field name \"options");
    EXPECT_CODE("{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"template\":\"chair\",\"points\":10,"
                "\"options\":{\"seed\\u0000\":3}}", p, 10, SP_PROTO_BAD_FIELD,
                "options: field name \"seed");
    EXPECT_CODE("{\"v\\u0000\":1,\"type\":\"ping\",\"job\":\"a\"}", NULL, 0, SP_PROTO_BAD_FIELD,
                "field name \"v");
    /* upper-case hex is the same escape; an escaped backslash before u0000 is not one */
    EXPECT_CODE("{\"v\":1,\"type\":\"ping\",\"job\":\"ab\\u0000\"}", NULL, 0, SP_PROTO_BAD_FIELD,
                NULL);
    EXPECT_CODE("{\"v\":1,\"type\":\"ping\",\"job\":\"a\\\\u0000\"}", NULL, 0, SP_PROTO_BAD_FIELD,
                "is not allowed");
    /* the peek that error replies echo from: no job taken from a cut string */
    const char *h = "{\"v\":1,\"type\":\"ping\",\"job\":\"robot\\u0000X\"}";
    sp_proto_frame f = {(void *)h, strlen(h)};
    char job[SP_PROTO_JOB_MAX + 1];
    int type;
    sp_proto_peek_request(&f, job, &type);
    CHECK(strcmp(job, "robot") != 0);
    CHECK_INT(job[0], 0);
    /* a reply's strings too (the client's decoder shares the header reader) */
    const char *rep = "{\"v\":1,\"type\":\"ping\",\"job\":\"a\",\"status\":\"ok\",\"server\":"
                      "\"scan\\u0000parsed\",\"version\":\"1\",\"protocol\":1}";
    sp_proto_frame rf = {(void *)rep, strlen(rep)};
    sp_proto_reply r;
    sp_proto_error e = {0};
    sp_proto_reply_init(&r);
    CHECK_INT(sp_proto_decode_reply(&rf, 1, &r, &e), SP_PROTO_BAD_FIELD);
    sp_proto_reply_clear(&r);
    free(p);
}

/* ------------------------------------------------------------------ finite numbers */

/* The attack's three far-point clouds, n points each: two clusters 1e30 apart, points near
 * FLT_MAX, and a unit cloud with one outlier 1e20 away. */
static float *far_points(int kind, size_t n)
{
    float *xyz = grid_points(n);
    if (kind == 0)
        for (size_t i = n / 2; i < n; i++)
            xyz[3 * i] += 1e30f;
    else if (kind == 1)
        for (size_t i = 0; i < 3 * n; i++)
            xyz[i] = (i % 2 ? -1 : 1) * (FLT_MAX - (float)(i % 5) * 1e32f);
    else
        xyz[3 * (n - 1) + 1] = 1e20f;
    return xyz;
}

TEST(proto_points_whose_extent_float_cannot_normalise_are_bad_points_with_the_reason)
{
    static const char *const headers[] = {
        "{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"template\":\"chair\",\"points\":10}",
        "{\"v\":1,\"type\":\"parse\",\"job\":\"a\",\"points\":10}",
        "{\"v\":1,\"type\":\"scene\",\"job\":\"a\",\"points\":10,\"boxes\":[]}",
    };
    for (int kind = 0; kind < 3; kind++) {
        float *p = far_points(kind, 10);
        for (int h = 0; h < 3; h++)
            EXPECT_CODE(headers[h], p, 10, SP_PROTO_BAD_POINTS, "after normalisation");
        free(p);
    }
    /* at the limit the cloud is taken, and the fitter's frame of it is finite */
    float *p = grid_points(10);
    p[3 * 9 + 1] = (float)SP_PROTO_MAX_COORD;
    p[0] = -(float)SP_PROTO_MAX_COORD;
    EXPECT_CODE(headers[0], p, 10, SP_PROTO_OK, NULL);
    sp_cloud c;
    sp_error err = {0};
    REQUIRE(sp_cloud_prepare(p, 10, 0, 1, &c, &err) == 0);
    CHECK(isfinite(c.frame.scale) && c.frame.scale > 0);
    for (size_t i = 0; i < c.n; i++)
        CHECK(isfinite(c.x[i]) && isfinite(c.y[i]) && isfinite(c.z[i]));
    sp_cloud_clear(&c);
    free(p);
}

/* A fit reply with one field set to NaN by the caller. */
static int encode_fit_with(int which, sp_proto_msg *m, sp_proto_error *e)
{
    sp_proto_fit_reply *r = calloc(1, sizeof *r);
    int32_t lab[8] = {0}, box[8] = {0};
    r->n_points = 8;
    snprintf(r->template_name, sizeof r->template_name, "t");
    r->n_boxes = 1;
    snprintf(r->boxes[0].node, sizeof r->boxes[0].node, "seat");
    snprintf(r->boxes[0].label, sizeof r->boxes[0].label, "seat");
    r->boxes[0].size[0] = r->boxes[0].size[1] = r->boxes[0].size[2] = 1;
    r->n_labels = 1;
    snprintf(r->labels[0], sizeof r->labels[0], "seat");
    r->frame_scale = 1;
    r->point_labels = lab;
    r->point_boxes = box;
    if (which == 1)
        r->boxes[0].centre[1] = NAN;
    else if (which == 2)
        r->frame_centre[2] = INFINITY;
    else if (which == 3)
        r->energy.total = -INFINITY;
    int rc = sp_proto_encode_fit_reply("j", r, m, e);
    free(r);
    return rc;
}

TEST(proto_a_reply_with_a_non_finite_number_is_never_encoded)
{
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    CHECK_INT(encode_fit_with(0, &m, &e), SP_PROTO_OK);
    sp_proto_msg_clear(&m);
    static const char *const where[] = {NULL, "template.boxes[0].centre[1]", "frame.centre[2]",
                                        "energy.total"};
    for (int k = 1; k < 4; k++) {
        e.msg[0] = '\0';
        CHECK_INT(encode_fit_with(k, &m, &e), SP_PROTO_INTERNAL);
        if (!strstr(e.msg, where[k]))
            sp_test_failf(__FILE__, __LINE__, "message \"%s\" lacks \"%s\"", e.msg, where[k]);
        CHECK_INT(m.n, 0);
        sp_proto_msg_clear(&m);
    }
    /* a parse reply's mesh vertices (a binary frame) too */
    sp_proto_parse_reply *r = calloc(1, sizeof *r);
    float v[9] = {0, 0, 0, 1, 0, 0, 0, NAN, 0};
    uint32_t f[3] = {0, 1, 2};
    int32_t fl[1] = {-1};
    r->n_points = 8;
    r->has_mesh = 1;
    r->n_vertices = 3;
    r->n_faces = 1;
    r->vertices = v;
    r->faces = f;
    r->face_labels = fl;
    for (int k = 0; k < 16; k += 5)
        r->to_caller[k] = 1;
    CHECK_INT(sp_proto_encode_parse_reply("j", r, &m, &e), SP_PROTO_INTERNAL);
    CHECK(strstr(e.msg, "mesh_vertices[7]") != NULL);
    sp_proto_msg_clear(&m);
    free(r);
}

/* The corpus format (fuzz/frames.h): repeated [uint32 LE length][bytes]. */
static int split_frames(const unsigned char *d, size_t n, sp_proto_frame *f, int max)
{
    int k = 0;
    size_t at = 0;
    while (at < n && k < max) {
        size_t len = n - at;
        if (n - at >= 4) {
            uint32_t l = (uint32_t)d[at] | (uint32_t)d[at + 1] << 8 | (uint32_t)d[at + 2] << 16 |
                         (uint32_t)d[at + 3] << 24;
            at += 4;
            len = l < n - at ? l : n - at;
        }
        f[k++] = (sp_proto_frame){(void *)(d + at), len};
        at += len;
    }
    return k;
}

/* Every number of a JSON tree finite (a reply that decodes holds no 1e400, no null where a
 * number belongs is the decoder's own check). */
static int all_finite(const cJSON *it)
{
    if (cJSON_IsNumber(it) && !isfinite(it->valuedouble))
        return 0;
    for (const cJSON *c = it->child; c; c = c->next)
        if (!all_finite(c))
            return 0;
    return 1;
}

TEST(proto_fuzz_corpus_requests_with_far_points_are_refused_and_replies_are_finite)
{
    DIR *dir = opendir("tests/fuzz-corpus/proto");
    REQUIRE(dir);
    struct dirent *de;
    int requests = 0, replies = 0, with_points = 0;
    while ((de = readdir(dir))) {
        if (de->d_name[0] == '.')
            continue;
        char path[512];
        snprintf(path, sizeof path, "tests/fuzz-corpus/proto/%.400s", de->d_name);
        size_t len;
        sp_error ferr = {0};
        unsigned char *bytes = (unsigned char *)sp_read_file(path, 1 << 24, &len, &ferr);
        REQUIRE(bytes);
        sp_proto_frame f[16];
        int n = split_frames(bytes, len, f, 16);
        sp_proto_request rq;
        sp_proto_error e = {0};
        sp_proto_limits lim = {.max_points = 1 << 20};
        if (n > 0 && sp_proto_decode_request(f, n, &lim, &rq, &e) == 0) {
            requests++;
            for (size_t i = 0; rq.xyz && i < 3 * rq.n_points; i++)
                CHECK(isnan(rq.xyz[i]) || fabs(rq.xyz[i]) <= SP_PROTO_MAX_COORD);
            if (rq.n_points && n == 2) {
                /* the same request with each far-point cloud in its payload */
                with_points++;
                for (int kind = 0; kind < 3; kind++) {
                    float *p = far_points(kind, rq.n_points);
                    sp_proto_frame g[2] = {f[0], {p, 12 * rq.n_points}};
                    sp_proto_request r2;
                    int rc = sp_proto_decode_request(g, 2, &lim, &r2, &e);
                    if (rc != SP_PROTO_BAD_POINTS)
                        sp_test_failf(__FILE__, __LINE__, "%s with far points %d: %s (%s)",
                                      de->d_name, kind, sp_proto_code_name(rc), e.msg);
                    sp_proto_request_clear(&r2);
                    free(p);
                }
            }
            sp_proto_request_clear(&rq);
        }
        sp_proto_reply rp;
        sp_proto_reply_init(&rp);
        if (n > 0 && sp_proto_decode_reply(f, n, &rp, &e) == 0) {
            replies++;
            cJSON *root = cJSON_ParseWithLength(f[0].data, f[0].size);
            CHECK(root && all_finite(root));
            if (root && !all_finite(root))
                printf("    %s: a reply with a non-finite number decoded\n", de->d_name);
            cJSON_Delete(root);
        }
        sp_proto_reply_clear(&rp);
        free(bytes);
    }
    closedir(dir);
    printf("    corpus: %d requests (%d with points), %d replies decoded\n", requests, with_points,
           replies);
    CHECK(requests >= 8);
    CHECK(with_points >= 3);
    CHECK(replies >= 5);
}
