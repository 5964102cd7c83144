/* The wire protocol's codec (proto/proto.h, issue 6): every request field checked for type,
 * range, characters and count against frame sizes; NaN and infinite points; unknown and
 * duplicate fields; version mismatch; round trips of every request and reply type; the
 * lenient reply decoder. Each check names the error code PROTOCOL.md gives the fault. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "proto.h"
#include "test.h"

/* ------------------------------------------------------------------ helpers */

static float *make_points(size_t n)
{
    float *xyz = malloc(12 * n + 4);
    for (size_t i = 0; i < n; i++) {
        xyz[3 * i] = (float)(i % 7) * 0.1f - 0.3f;
        xyz[3 * i + 1] = (float)(i % 11) * 0.05f;
        xyz[3 * i + 2] = (float)(i % 5) * 0.07f - 0.1f;
    }
    return xyz;
}

/* Decodes a header text followed by n_payload frames (each `size` bytes of `payload`). */
static int decode_text(const char *header, const void *payload, size_t size, int n_payload,
                       size_t max_points, sp_proto_request *r, sp_proto_error *e)
{
    sp_proto_frame f[12];
    f[0] = (sp_proto_frame){(void *)header, strlen(header)};
    for (int i = 0; i < n_payload; i++)
        f[1 + i] = (sp_proto_frame){(void *)payload, size};
    sp_proto_limits lim = {.max_points = max_points};
    return sp_proto_decode_request(f, 1 + n_payload, &lim, r, e);
}

/* A header that must be refused with `code` and a message holding `fragment`. */
static void expect_refused(const char *header, const void *payload, size_t size, int n_payload,
                           int code, const char *fragment, int line)
{
    sp_proto_request r;
    sp_proto_error e = {0};
    int rc = decode_text(header, payload, size, n_payload, 1000, &r, &e);
    if (rc != code)
        sp_test_failf(__FILE__, line, "%s: got %s (%s), expected %s", header,
                      sp_proto_code_name(rc), e.msg, sp_proto_code_name(code));
    else if (fragment && !strstr(e.msg, fragment))
        sp_test_failf(__FILE__, line, "%s: message \"%s\" lacks \"%s\"", header, e.msg, fragment);
    if (r.xyz)
        sp_test_failf(__FILE__, line, "a refused request kept its points");
    sp_proto_request_clear(&r);
}

#define REFUSED(h, code, frag) expect_refused((h), NULL, 0, 0, (code), (frag), __LINE__)
#define REFUSED_P(h, p, size, n, code, frag) expect_refused((h), (p), (size), (n), (code), (frag), __LINE__)

/* A fit header for 10 points with something spliced in before the closing brace. */
static const char *fit10(const char *extra, char *buf, size_t cap)
{
    snprintf(buf, cap, "{\"v\":1,\"type\":\"fit\",\"job\":\"j1\",\"template\":\"chair_arms\","
             "\"points\":10%s}", extra);
    return buf;
}

static const char *parse10(const char *extra, char *buf, size_t cap)
{
    snprintf(buf, cap, "{\"v\":1,\"type\":\"parse\",\"job\":\"p1\",\"points\":10%s}", extra);
    return buf;
}

/* Whether a frame's bytes (not NUL-terminated) hold text. */
static int frame_has(const sp_proto_frame *f, const char *text)
{
    char *copy = malloc(f->size + 1);
    memcpy(copy, f->data, f->size);
    copy[f->size] = '\0';
    int found = strstr(copy, text) != NULL;
    free(copy);
    return found;
}

/* ------------------------------------------------------------------ codes and frames */

TEST(proto_code_names_are_distinct_and_parse_back)
{
    for (int c = 0; c < SP_PROTO_N_CODES; c++) {
        CHECK_INT(sp_proto_code_parse(sp_proto_code_name(c)), c);
        for (int d = 0; d < c; d++)
            CHECK(strcmp(sp_proto_code_name(c), sp_proto_code_name(d)) != 0);
    }
    CHECK_INT(sp_proto_code_parse("no_such_code"), -1);
    CHECK(strcmp(sp_proto_code_name(SP_PROTO_N_CODES), "unknown") == 0);
    CHECK_INT(sp_proto_type_parse("fit"), SP_PROTO_T_FIT);
    CHECK_INT(sp_proto_type_parse("error"), SP_PROTO_T_NONE); /* not a request type */
}

TEST(proto_job_ids_follow_the_character_rules)
{
    CHECK(sp_proto_job_valid("a"));
    CHECK(sp_proto_job_valid("Job-1.2_x:y"));
    CHECK(!sp_proto_job_valid(""));
    CHECK(!sp_proto_job_valid("has space"));
    CHECK(!sp_proto_job_valid("quote\""));
    char long_id[80];
    memset(long_id, 'a', 64);
    long_id[64] = '\0';
    CHECK(sp_proto_job_valid(long_id));
    long_id[64] = 'a';
    long_id[65] = '\0';
    CHECK(!sp_proto_job_valid(long_id));
}

TEST(proto_digest_sees_every_byte_and_frame_boundary)
{
    sp_proto_frame a[2] = {{"ab", 2}, {"c", 1}}, b[2] = {{"a", 1}, {"bc", 2}};
    sp_proto_frame c[2] = {{"ab", 2}, {"d", 1}};
    CHECK(sp_proto_digest(a, 2) != sp_proto_digest(b, 2));
    CHECK(sp_proto_digest(a, 2) != sp_proto_digest(c, 2));
    CHECK(sp_proto_digest(a, 2) == sp_proto_digest(a, 2));
}

TEST(proto_msg_owns_its_frames)
{
    sp_proto_msg m = {0};
    for (int i = 0; i < SP_PROTO_MAX_FRAMES + 1; i++)
        CHECK_INT(sp_proto_msg_add(&m, "xyz", 3), 0);
    CHECK_INT(sp_proto_msg_add(&m, "x", 1), -1); /* full */
    CHECK_INT(m.n, SP_PROTO_MAX_FRAMES + 1);
    CHECK_INT(sp_proto_msg_bytes(&m), 3 * (SP_PROTO_MAX_FRAMES + 1));
    sp_proto_msg_clear(&m);
    CHECK_INT(m.n, 0);
    sp_proto_msg e = {0};
    sp_proto_msg_add(&e, "", 0);
    CHECK_INT(e.f[0].size, 0);
    sp_proto_msg_clear(&e);
}

/* ------------------------------------------------------------------ request round trips */

TEST(proto_ping_status_cancel_round_trip)
{
    int types[3] = {SP_PROTO_T_PING, SP_PROTO_T_STATUS, SP_PROTO_T_CANCEL};
    for (int i = 0; i < 3; i++) {
        sp_proto_request r, back;
        sp_proto_request_init(&r, types[i], "id-7");
        if (types[i] == SP_PROTO_T_CANCEL)
            strcpy(r.target, "other:job");
        sp_proto_msg m = {0};
        sp_proto_error e = {0};
        REQUIRE(sp_proto_encode_request(&r, &m, &e) == 0);
        CHECK_INT(m.n, 1);
        REQUIRE(sp_proto_decode_request(m.f, m.n, NULL, &back, &e) == 0);
        CHECK_INT(back.type, types[i]);
        CHECK(strcmp(back.job, "id-7") == 0);
        if (types[i] == SP_PROTO_T_CANCEL)
            CHECK(strcmp(back.target, "other:job") == 0);
        sp_proto_request_clear(&back);
        sp_proto_msg_clear(&m);
    }
}

TEST(proto_fit_request_round_trips_every_field)
{
    sp_proto_request r, back;
    sp_proto_request_init(&r, SP_PROTO_T_FIT, "fit-1");
    strcpy(r.template_name, "table_four_legs");
    r.n_points = 123;
    r.xyz = make_points(r.n_points);
    r.xyz[5] = -0.0f;
    r.xyz[7] = 1e-38f; /* near the smallest normal float: bits must survive */
    r.fit = (sp_proto_fit_options){.seed = 9007199254740991ull, .starts = 64, .restarts = 8,
                                   .max_evals = 100000000L, .max_points = 100000};
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    REQUIRE(sp_proto_encode_request(&r, &m, &e) == 0);
    CHECK_INT(m.n, 2);
    CHECK_INT(m.f[1].size, 12 * 123);
    REQUIRE(sp_proto_decode_request(m.f, m.n, NULL, &back, &e) == 0);
    CHECK_INT(back.type, SP_PROTO_T_FIT);
    CHECK(strcmp(back.template_name, "table_four_legs") == 0);
    CHECK_INT(back.n_points, 123);
    CHECK(memcmp(back.xyz, r.xyz, 12 * 123) == 0);
    CHECK(back.fit.seed == 9007199254740991ull);
    CHECK_INT(back.fit.starts, 64);
    CHECK_INT(back.fit.restarts, 8);
    CHECK_INT(back.fit.max_evals, 100000000L);
    CHECK_INT(back.fit.max_points, 100000);
    sp_proto_request_clear(&back);
    sp_proto_msg_clear(&m);
    free(r.xyz);
}

TEST(proto_fit_options_default_when_absent)
{
    char buf[256];
    float *xyz = make_points(10);
    sp_proto_request r;
    sp_proto_error e = {0};
    REQUIRE(decode_text(fit10("", buf, sizeof buf), xyz, 120, 1, 1000, &r, &e) == 0);
    CHECK(r.fit.seed == 1);
    CHECK_INT(r.fit.starts, 4);
    CHECK_INT(r.fit.restarts, 0);
    CHECK_INT(r.fit.max_evals, 0);
    CHECK_INT(r.fit.max_points, 0);
    sp_proto_request_clear(&r);
    /* An empty options object is the defaults too; integers may be written as 4.0. */
    REQUIRE(decode_text(fit10(",\"options\":{\"starts\":2.0}", buf, sizeof buf), xyz, 120, 1,
                        1000, &r, &e) == 0);
    CHECK_INT(r.fit.starts, 2);
    sp_proto_request_clear(&r);
    free(xyz);
}

TEST(proto_parse_request_round_trips_pose_origin_and_options)
{
    for (int kind = SP_PROTO_POSE_NONE; kind <= SP_PROTO_POSE_BOX; kind++) {
        sp_proto_request r, back;
        sp_proto_request_init(&r, SP_PROTO_T_PARSE, "parse:42");
        strcpy(r.family, "chair");
        r.n_points = 50;
        r.xyz = make_points(50);
        r.pose.kind = kind;
        /* a quarter turn about +Y and a translation */
        double m[16] = {0, 0, 1, 0.5, 0, 1, 0, -1, -1, 0, 0, 2.25, 0, 0, 0, 1};
        memcpy(r.pose.matrix, m, sizeof m);
        r.pose.centre[0] = 1.5f;
        r.pose.centre[1] = 0.4f;
        r.pose.centre[2] = -2;
        r.pose.size[0] = 0.6f;
        r.pose.size[1] = 0.9f;
        r.pose.size[2] = 0.55f;
        r.pose.yaw = -3.1f;
        r.has_sensor_origin = 1;
        r.sensor_origin[2] = -1.25f;
        r.parse = (sp_proto_parse_options){.top_k = 10, .seed = 0, .max_points = 5000,
                                           .mesh = 0, .labels = 0, .unscaled = 1};
        sp_proto_msg msg = {0};
        sp_proto_error e = {0};
        REQUIRE(sp_proto_encode_request(&r, &msg, &e) == 0);
        REQUIRE(sp_proto_decode_request(msg.f, msg.n, NULL, &back, &e) == 0);
        CHECK(strcmp(back.family, "chair") == 0);
        CHECK_INT(back.pose.kind, kind);
        if (kind == SP_PROTO_POSE_MATRIX)
            CHECK(memcmp(back.pose.matrix, m, sizeof m) == 0);
        if (kind == SP_PROTO_POSE_BOX) {
            CHECK(memcmp(back.pose.centre, r.pose.centre, sizeof r.pose.centre) == 0);
            CHECK(memcmp(back.pose.size, r.pose.size, sizeof r.pose.size) == 0);
            CHECK(back.pose.yaw == r.pose.yaw);
        }
        CHECK_INT(back.has_sensor_origin, 1);
        CHECK(back.sensor_origin[2] == -1.25f);
        CHECK_INT(back.parse.top_k, 10);
        CHECK(back.parse.seed == 0);
        CHECK_INT(back.parse.max_points, 5000);
        CHECK_INT(back.parse.mesh, 0);
        CHECK_INT(back.parse.labels, 0);
        CHECK_INT(back.parse.unscaled, 1);
        CHECK(memcmp(back.xyz, r.xyz, 12 * 50) == 0);
        sp_proto_request_clear(&back);
        sp_proto_msg_clear(&msg);
        free(r.xyz);
    }
}

TEST(proto_points_are_little_endian_and_may_be_unaligned)
{
    /* 8 points: the first is (1, -2, 0.5), written byte by byte in little-endian order. */
    unsigned char raw[1 + 96] = {0};
    unsigned char *p = raw + 1; /* deliberately not 4-aligned */
    const unsigned char one[4] = {0x00, 0x00, 0x80, 0x3f}, m2[4] = {0x00, 0x00, 0x00, 0xc0},
                        half[4] = {0x00, 0x00, 0x00, 0x3f};
    memcpy(p, one, 4);
    memcpy(p + 4, m2, 4);
    memcpy(p + 8, half, 4);
    const char *h = "{\"v\":1,\"type\":\"fit\",\"job\":\"le\",\"template\":\"t\",\"points\":8}";
    sp_proto_frame f[2] = {{(void *)h, strlen(h)}, {p, 96}};
    sp_proto_request r;
    sp_proto_error e = {0};
    REQUIRE(sp_proto_decode_request(f, 2, NULL, &r, &e) == 0);
    CHECK(r.xyz[0] == 1.0f);
    CHECK(r.xyz[1] == -2.0f);
    CHECK(r.xyz[2] == 0.5f);
    CHECK(r.xyz[3] == 0.0f);
    sp_proto_request_clear(&r);
}

/* ------------------------------------------------------------------ refusals: the header */

TEST(proto_header_that_is_not_a_json_object_is_malformed)
{
    REFUSED("", SP_PROTO_MALFORMED, "empty");
    REFUSED("{\"v\":1,", SP_PROTO_MALFORMED, "not JSON");
    REFUSED("not json at all", SP_PROTO_MALFORMED, "not JSON");
    REFUSED("[1,2,3]", SP_PROTO_MALFORMED, "not an object");
    REFUSED("\"v\"", SP_PROTO_MALFORMED, "not an object");
    REFUSED("{\"v\":1,\"type\":\"ping\",\"job\":\"a\"} trailing", SP_PROTO_MALFORMED, "after");
    REFUSED("{\"v\":1,\"type\":\"ping\",\"job\":\"a\",\"job\":\"b\"}", SP_PROTO_MALFORMED,
            "twice");
    REFUSED("{\"v\":1,\"type\":\"parse\",\"job\":\"a\",\"points\":9,\"pose\":{\"box\":1,"
            "\"box\":2}}", SP_PROTO_MALFORMED, "twice");
    /* a binary frame where the header should be: a NUL byte, and invalid UTF-8 */
    const char bin[] = {'{', 0, 1, 2, '}'};
    sp_proto_frame f = {(void *)bin, sizeof bin};
    sp_proto_request r;
    sp_proto_error e = {0};
    CHECK_INT(sp_proto_decode_request(&f, 1, NULL, &r, &e), SP_PROTO_MALFORMED);
    CHECK(strstr(e.msg, "byte 1") != NULL);
    const unsigned char bad_utf8[] = "{\"v\":1,\"type\":\"ping\",\"job\":\"\xc3\x28\"}";
    f = (sp_proto_frame){(void *)bad_utf8, sizeof bad_utf8 - 1};
    CHECK_INT(sp_proto_decode_request(&f, 1, NULL, &r, &e), SP_PROTO_MALFORMED);
    const unsigned char overlong[] = "{\"v\":1,\"job\":\"\xc0\xaf\"}";
    f = (sp_proto_frame){(void *)overlong, sizeof overlong - 1};
    CHECK_INT(sp_proto_decode_request(&f, 1, NULL, &r, &e), SP_PROTO_MALFORMED);
    const unsigned char surrogate[] = "{\"x\":\"\xed\xa0\x80\"}";
    f = (sp_proto_frame){(void *)surrogate, sizeof surrogate - 1};
    CHECK_INT(sp_proto_decode_request(&f, 1, NULL, &r, &e), SP_PROTO_MALFORMED);
    /* valid UTF-8 outside ASCII is text, and then refused for what it says */
    REFUSED("{\"v\":1,\"type\":\"ping\",\"job\":\"caf\xc3\xa9\"}", SP_PROTO_BAD_FIELD, "job");
    /* no frames at all */
    CHECK_INT(sp_proto_decode_request(NULL, 0, NULL, &r, &e), SP_PROTO_MALFORMED);
}

TEST(proto_header_over_64k_is_too_large)
{
    size_t n = SP_PROTO_HEADER_MAX + 10;
    char *h = malloc(n + 1);
    memset(h, ' ', n);
    const char *ping = "{\"v\":1,\"type\":\"ping\",\"job\":\"a\"}";
    memcpy(h, ping, strlen(ping));
    h[n] = '\0';
    REFUSED(h, SP_PROTO_TOO_LARGE, "65536");
    /* just under the limit is fine (white space after the object is allowed) */
    h[SP_PROTO_HEADER_MAX] = '\0';
    sp_proto_request r;
    sp_proto_error e = {0};
    CHECK_INT(decode_text(h, NULL, 0, 0, 0, &r, &e), 0);
    free(h);
}

TEST(proto_version_is_checked_before_anything_else)
{
    REFUSED("{\"type\":\"ping\",\"job\":\"a\"}", SP_PROTO_MISSING_FIELD, "missing field v");
    REFUSED("{\"v\":2,\"type\":\"ping\",\"job\":\"a\"}", SP_PROTO_BAD_VERSION, "version 2");
    REFUSED("{\"v\":0,\"type\":\"whatever\",\"job\":\"a\",\"x\":1}", SP_PROTO_BAD_VERSION, NULL);
    REFUSED("{\"v\":\"1\",\"type\":\"ping\",\"job\":\"a\"}", SP_PROTO_BAD_FIELD, "v: a string");
    REFUSED("{\"v\":1.5,\"type\":\"ping\",\"job\":\"a\"}", SP_PROTO_BAD_FIELD, "not an integer");
    REFUSED("{\"v\":1e999,\"type\":\"ping\",\"job\":\"a\"}", SP_PROTO_BAD_FIELD, "finite");
    /* the job id is echoed even when the version is wrong */
    sp_proto_request r;
    sp_proto_error e = {0};
    CHECK_INT(decode_text("{\"v\":3,\"type\":\"ping\",\"job\":\"echo-me\"}", NULL, 0, 0, 0, &r, &e),
              SP_PROTO_BAD_VERSION);
    CHECK(strcmp(r.job, "echo-me") == 0);
}

TEST(proto_type_and_job_are_required_and_checked)
{
    REFUSED("{\"v\":1,\"job\":\"a\"}", SP_PROTO_MISSING_FIELD, "type");
    REFUSED("{\"v\":1,\"type\":\"explode\",\"job\":\"a\"}", SP_PROTO_UNKNOWN_TYPE, "explode");
    REFUSED("{\"v\":1,\"type\":7,\"job\":\"a\"}", SP_PROTO_BAD_FIELD, "type");
    REFUSED("{\"v\":1,\"type\":\"error\",\"job\":\"a\"}", SP_PROTO_UNKNOWN_TYPE, NULL);
    REFUSED("{\"v\":1,\"type\":\"ping\"}", SP_PROTO_MISSING_FIELD, "job");
    REFUSED("{\"v\":1,\"type\":\"ping\",\"job\":\"\"}", SP_PROTO_BAD_FIELD, "job");
    REFUSED("{\"v\":1,\"type\":\"ping\",\"job\":\"a b\"}", SP_PROTO_BAD_FIELD, "character 1");
    REFUSED("{\"v\":1,\"type\":\"ping\",\"job\":12}", SP_PROTO_BAD_FIELD, "a number");
    REFUSED("{\"v\":1,\"type\":\"ping\",\"job\":null}", SP_PROTO_BAD_FIELD, "null");
    REFUSED("{\"v\":1,\"type\":\"ping\",\"job\":\"aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa"
            "aaaaaaaaaaaaa\"}", SP_PROTO_BAD_FIELD, "65 characters");
    /* the type is known to the error reply once the version is right */
    sp_proto_request r;
    sp_proto_error e = {0};
    CHECK_INT(decode_text("{\"v\":1,\"type\":\"fit\",\"job\":\"j\"}", NULL, 0, 0, 0, &r, &e),
              SP_PROTO_MISSING_FIELD);
    CHECK_INT(r.type, SP_PROTO_T_FIT);
    CHECK(strcmp(r.job, "j") == 0);
}

TEST(proto_unknown_fields_are_refused_at_every_level)
{
    char buf[512];
    REFUSED("{\"v\":1,\"type\":\"ping\",\"job\":\"a\",\"points\":10}", SP_PROTO_UNKNOWN_FIELD,
            "points");
    REFUSED("{\"v\":1,\"type\":\"status\",\"job\":\"a\",\"verbose\":true}", SP_PROTO_UNKNOWN_FIELD,
            "verbose");
    REFUSED(fit10(",\"templat\":\"x\"", buf, sizeof buf), SP_PROTO_UNKNOWN_FIELD, "templat");
    REFUSED(fit10(",\"family\":\"chair\"", buf, sizeof buf), SP_PROTO_UNKNOWN_FIELD, "family");
    REFUSED(fit10(",\"options\":{\"sead\":3}", buf, sizeof buf), SP_PROTO_UNKNOWN_FIELD,
            "options.sead");
    REFUSED(parse10(",\"options\":{\"starts\":3}", buf, sizeof buf), SP_PROTO_UNKNOWN_FIELD,
            "options.starts");
    REFUSED(parse10(",\"pose\":{\"matrix\":[1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1],\"scale\":2}", buf,
                    sizeof buf), SP_PROTO_UNKNOWN_FIELD, "pose.scale");
    REFUSED(parse10(",\"pose\":{\"box\":{\"centre\":[0,0,0],\"size\":[1,1,1],\"yaw\":0,"
                    "\"pitch\":0}}", buf, sizeof buf), SP_PROTO_UNKNOWN_FIELD, "pose.box.pitch");
}

/* ------------------------------------------------------------------ refusals: fields */

TEST(proto_fit_fields_are_checked_for_type_and_range)
{
    char buf[512];
    REFUSED("{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"points\":10}", SP_PROTO_MISSING_FIELD,
            "template");
    REFUSED("{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"template\":\"t\"}", SP_PROTO_MISSING_FIELD,
            "points");
    REFUSED("{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"template\":\"Chair\",\"points\":10}",
            SP_PROTO_BAD_FIELD, "template: character 0");
    REFUSED("{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"template\":null,\"points\":10}",
            SP_PROTO_BAD_FIELD, "template: null");
    REFUSED("{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"template\":\"t\",\"points\":\"10\"}",
            SP_PROTO_BAD_FIELD, "points: a string");
    REFUSED("{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"template\":\"t\",\"points\":10.5}",
            SP_PROTO_BAD_FIELD, "not an integer");
    REFUSED(fit10(",\"options\":[]", buf, sizeof buf), SP_PROTO_BAD_FIELD, "options: an array");
    REFUSED(fit10(",\"options\":{\"seed\":-1}", buf, sizeof buf), SP_PROTO_BAD_FIELD, "options.seed");
    REFUSED(fit10(",\"options\":{\"seed\":9007199254740992}", buf, sizeof buf), SP_PROTO_BAD_FIELD,
            "options.seed");
    REFUSED(fit10(",\"options\":{\"seed\":null}", buf, sizeof buf), SP_PROTO_BAD_FIELD, "null");
    REFUSED(fit10(",\"options\":{\"starts\":0}", buf, sizeof buf), SP_PROTO_BAD_FIELD,
            "options.starts");
    REFUSED(fit10(",\"options\":{\"starts\":65}", buf, sizeof buf), SP_PROTO_BAD_FIELD,
            "options.starts");
    REFUSED(fit10(",\"options\":{\"restarts\":9}", buf, sizeof buf), SP_PROTO_BAD_FIELD,
            "options.restarts");
    REFUSED(fit10(",\"options\":{\"max_evals\":100000001}", buf, sizeof buf), SP_PROTO_BAD_FIELD,
            "options.max_evals");
    REFUSED(fit10(",\"options\":{\"max_points\":100001}", buf, sizeof buf), SP_PROTO_BAD_FIELD,
            "options.max_points");
    REFUSED(fit10(",\"options\":{\"starts\":true}", buf, sizeof buf), SP_PROTO_BAD_FIELD,
            "a boolean");
}

TEST(proto_point_counts_are_checked_against_limits)
{
    char buf[256];
    snprintf(buf, sizeof buf, "{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"template\":\"t\","
             "\"points\":0}");
    REFUSED(buf, SP_PROTO_TOO_FEW_POINTS, "at least 8");
    snprintf(buf, sizeof buf, "{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"template\":\"t\","
             "\"points\":7}");
    REFUSED(buf, SP_PROTO_TOO_FEW_POINTS, "points: 7");
    snprintf(buf, sizeof buf, "{\"v\":1,\"type\":\"fit\",\"job\":\"a\",\"template\":\"t\","
             "\"points\":-5}");
    REFUSED(buf, SP_PROTO_TOO_FEW_POINTS, NULL);
    /* expect_refused runs with a limit of 1,000 points */
    snprintf(buf, sizeof buf, "{\"v\":1,\"type\":\"parse\",\"job\":\"a\",\"points\":1001}");
    REFUSED(buf, SP_PROTO_TOO_MANY_POINTS, "limit 1000");
    /* the limit itself is allowed */
    snprintf(buf, sizeof buf, "{\"v\":1,\"type\":\"parse\",\"job\":\"a\",\"points\":1000}");
    float *xyz = make_points(1000);
    sp_proto_request r;
    sp_proto_error e = {0};
    CHECK_INT(decode_text(buf, xyz, 12000, 1, 1000, &r, &e), 0);
    sp_proto_request_clear(&r);
    free(xyz);
}

TEST(proto_payload_frames_must_match_the_type_and_the_count)
{
    char buf[256];
    float *xyz = make_points(11);
    fit10("", buf, sizeof buf);
    REFUSED_P(buf, NULL, 0, 0, SP_PROTO_BAD_FRAMES, "0 payload frames, expected 1");
    REFUSED_P(buf, xyz, 120, 2, SP_PROTO_BAD_FRAMES, "2 payload frames");
    REFUSED_P("{\"v\":1,\"type\":\"ping\",\"job\":\"a\"}", xyz, 120, 1, SP_PROTO_BAD_FRAMES,
              "expected 0");
    REFUSED_P(buf, xyz, 119, 1, SP_PROTO_SIZE_MISMATCH, "119 bytes, expected 120");
    REFUSED_P(buf, xyz, 132, 1, SP_PROTO_SIZE_MISMATCH, "132 bytes");
    REFUSED_P(buf, xyz, 0, 1, SP_PROTO_SIZE_MISMATCH, "0 bytes");
    /* more frames than any message may carry */
    REFUSED_P(buf, xyz, 120, SP_PROTO_MAX_FRAMES + 1, SP_PROTO_BAD_FRAMES, "at most");
    free(xyz);
}

TEST(proto_nan_and_infinite_points_are_refused_with_their_index)
{
    char buf[256];
    fit10("", buf, sizeof buf);
    float *xyz = make_points(10);
    xyz[3 * 4 + 1] = NAN;
    REFUSED_P(buf, xyz, 120, 1, SP_PROTO_BAD_POINTS, "point 4: coordinate y is NaN");
    xyz[3 * 4 + 1] = 0;
    xyz[3 * 9 + 2] = INFINITY;
    REFUSED_P(buf, xyz, 120, 1, SP_PROTO_BAD_POINTS, "point 9: coordinate z is infinite");
    xyz[3 * 9 + 2] = -INFINITY;
    REFUSED_P(buf, xyz, 120, 1, SP_PROTO_BAD_POINTS, "infinite");
    free(xyz);
}

TEST(proto_parse_fields_are_checked)
{
    char buf[512];
    const char *id = "[1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1]";
    char m[256];
    REFUSED(parse10(",\"family\":\"Chair!\"", buf, sizeof buf), SP_PROTO_BAD_FIELD, "family");
    REFUSED(parse10(",\"pose\":{}", buf, sizeof buf), SP_PROTO_MISSING_FIELD, "pose.matrix or pose.box");
    snprintf(m, sizeof m, ",\"pose\":{\"matrix\":%s,\"box\":{}}", id);
    REFUSED(parse10(m, buf, sizeof buf), SP_PROTO_BAD_FIELD, "not both");
    REFUSED(parse10(",\"pose\":{\"matrix\":[1,0,0,0,0,1,0,0,0,0,1,0,0,0,0]}", buf, sizeof buf),
            SP_PROTO_BAD_FIELD, "15 values, expected 16");
    REFUSED(parse10(",\"pose\":{\"matrix\":[2,0,0,0,0,2,0,0,0,0,2,0,0,0,0,1]}", buf, sizeof buf),
            SP_PROTO_BAD_FIELD, "orthonormal");
    REFUSED(parse10(",\"pose\":{\"matrix\":[-1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1]}", buf, sizeof buf),
            SP_PROTO_BAD_FIELD, "mirror");
    REFUSED(parse10(",\"pose\":{\"matrix\":[1,0,0,0,0,1,0,0,0,0,1,0,0,0,1,1]}", buf, sizeof buf),
            SP_PROTO_BAD_FIELD, "last row");
    REFUSED(parse10(",\"pose\":{\"matrix\":[1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,\"1\"]}", buf, sizeof buf),
            SP_PROTO_BAD_FIELD, "pose.matrix[15]");
    REFUSED(parse10(",\"pose\":{\"box\":{\"centre\":[0,0,0],\"size\":[1,0,1],\"yaw\":0}}", buf,
                    sizeof buf), SP_PROTO_BAD_FIELD, "size[1]");
    REFUSED(parse10(",\"pose\":{\"box\":{\"centre\":[0,0,0],\"size\":[1,1,1],\"yaw\":7}}", buf,
                    sizeof buf), SP_PROTO_BAD_FIELD, "yaw");
    REFUSED(parse10(",\"pose\":{\"box\":{\"centre\":[0,0,0],\"size\":[1,1,1]}}", buf, sizeof buf),
            SP_PROTO_MISSING_FIELD, "pose.box.yaw");
    REFUSED(parse10(",\"sensor_origin\":[0,0]", buf, sizeof buf), SP_PROTO_BAD_FIELD,
            "sensor_origin");
    REFUSED(parse10(",\"sensor_origin\":\"here\"", buf, sizeof buf), SP_PROTO_BAD_FIELD,
            "sensor_origin");
    REFUSED(parse10(",\"options\":{\"top_k\":11}", buf, sizeof buf), SP_PROTO_BAD_FIELD, "top_k");
    REFUSED(parse10(",\"options\":{\"top_k\":0}", buf, sizeof buf), SP_PROTO_BAD_FIELD, "top_k");
    REFUSED(parse10(",\"options\":{\"mesh\":\"yes\"}", buf, sizeof buf), SP_PROTO_BAD_FIELD,
            "options.mesh");
    REFUSED(parse10(",\"options\":{\"labels\":1}", buf, sizeof buf), SP_PROTO_BAD_FIELD,
            "options.labels");
    REFUSED(parse10(",\"options\":{\"unscaled\":\"yes\"}", buf, sizeof buf), SP_PROTO_BAD_FIELD,
            "options.unscaled");
    /* a slightly noisy rotation passes the 1e-3 tolerance */
    float *xyz = make_points(10);
    sp_proto_request r;
    sp_proto_error e = {0};
    REQUIRE(decode_text(parse10(",\"pose\":{\"matrix\":[1.0002,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1]}",
                                buf, sizeof buf), xyz, 120, 1, 1000, &r, &e) == 0);
    CHECK_INT(r.pose.kind, SP_PROTO_POSE_MATRIX);
    sp_proto_request_clear(&r);
    free(xyz);
}

TEST(proto_cancel_needs_a_valid_target)
{
    REFUSED("{\"v\":1,\"type\":\"cancel\",\"job\":\"c\"}", SP_PROTO_MISSING_FIELD, "target");
    REFUSED("{\"v\":1,\"type\":\"cancel\",\"job\":\"c\",\"target\":\"x y\"}", SP_PROTO_BAD_FIELD,
            "target");
}

TEST(proto_encoder_refuses_what_the_decoder_would)
{
    sp_proto_request r;
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    sp_proto_request_init(&r, SP_PROTO_T_PING, "bad id");
    CHECK_INT(sp_proto_encode_request(&r, &m, &e), SP_PROTO_BAD_FIELD);
    CHECK_INT(m.n, 0);
    sp_proto_request_init(&r, SP_PROTO_T_FIT, "ok");
    strcpy(r.template_name, "t");
    r.n_points = 10;
    r.xyz = make_points(10);
    r.xyz[0] = NAN;
    CHECK_INT(sp_proto_encode_request(&r, &m, &e), SP_PROTO_BAD_POINTS);
    CHECK_INT(m.n, 0);
    r.n_points = 3;
    CHECK_INT(sp_proto_encode_request(&r, &m, &e), SP_PROTO_TOO_FEW_POINTS);
    r.n_points = 10;
    r.xyz[0] = 0;
    r.fit.starts = 0;
    CHECK_INT(sp_proto_encode_request(&r, &m, &e), SP_PROTO_BAD_FIELD);
    r.fit.starts = 4;
    CHECK_INT(sp_proto_encode_request(&r, &m, &e), 0);
    /* defaults are left out of the header */
    CHECK(!frame_has(&m.f[0], "options"));
    sp_proto_msg_clear(&m);
    free(r.xyz);
    r.type = 99;
    CHECK_INT(sp_proto_encode_request(&r, &m, &e), SP_PROTO_UNKNOWN_TYPE);
}

TEST(proto_peek_request_reads_job_and_type_of_anything)
{
    char job[SP_PROTO_JOB_MAX + 1];
    int type;
    const char *h = "{\"v\":9,\"type\":\"fit\",\"job\":\"peek\",\"junk\":[1]}";
    sp_proto_frame f = {(void *)h, strlen(h)};
    sp_proto_peek_request(&f, job, &type);
    CHECK(strcmp(job, "peek") == 0);
    CHECK_INT(type, SP_PROTO_T_FIT);
    f = (sp_proto_frame){"\x01\x02", 2};
    sp_proto_peek_request(&f, job, &type);
    CHECK(job[0] == '\0');
    CHECK_INT(type, SP_PROTO_T_NONE);
}

/* ------------------------------------------------------------------ replies */

static sp_proto_reply *decode_reply_msg(const sp_proto_msg *m, int expect_rc, int line)
{
    sp_proto_reply *r = malloc(sizeof *r);
    sp_proto_error e = {0};
    int rc = sp_proto_decode_reply(m->f, m->n, r, &e);
    if (rc != expect_rc)
        sp_test_failf(__FILE__, line, "decode_reply: %s (%s), expected %s", sp_proto_code_name(rc),
                      e.msg, sp_proto_code_name(expect_rc));
    return r;
}

static void free_reply(sp_proto_reply *r)
{
    sp_proto_reply_clear(r);
    free(r);
}

TEST(proto_error_replies_round_trip)
{
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    REQUIRE(sp_proto_encode_error("j-9", SP_PROTO_T_FIT, SP_PROTO_BUSY, "queue full", 250, &m,
                                  &e) == 0);
    sp_proto_reply *r = decode_reply_msg(&m, 0, __LINE__);
    CHECK_INT(r->type, SP_PROTO_T_ERROR);
    CHECK_INT(r->code, SP_PROTO_BUSY);
    CHECK(strcmp(r->job, "j-9") == 0);
    CHECK(strcmp(r->message, "queue full") == 0);
    CHECK_INT(r->request_type, SP_PROTO_T_FIT);
    CHECK_INT(r->retry_after_ms, 250);
    free_reply(r);
    /* a version mismatch lists the supported versions; a null job stays null */
    REQUIRE(sp_proto_encode_error("", SP_PROTO_T_NONE, SP_PROTO_BAD_VERSION, "v2", -1, &m, &e) == 0);
    CHECK(frame_has(&m.f[0], "\"supported\":[1]"));
    CHECK(frame_has(&m.f[0], "\"job\":null"));
    r = decode_reply_msg(&m, 0, __LINE__);
    CHECK_INT(r->code, SP_PROTO_BAD_VERSION);
    CHECK(r->job[0] == '\0');
    CHECK_INT(r->retry_after_ms, -1);
    CHECK_INT(r->request_type, SP_PROTO_T_NONE);
    free_reply(r);
    sp_proto_msg_clear(&m);
    /* every code survives the trip */
    for (int c = 1; c < SP_PROTO_N_CODES; c++) {
        REQUIRE(sp_proto_encode_error("x", SP_PROTO_T_PARSE, c, "m", -1, &m, &e) == 0);
        r = decode_reply_msg(&m, 0, __LINE__);
        CHECK_INT(r->code, c);
        free_reply(r);
        sp_proto_msg_clear(&m);
    }
}

TEST(proto_unknown_error_code_and_unknown_reply_fields_are_tolerated)
{
    const char *h = "{\"v\":1,\"type\":\"error\",\"job\":\"a\",\"status\":\"error\","
                    "\"code\":\"quota_exceeded\",\"message\":\"try tomorrow\",\"new\":{\"x\":1}}";
    sp_proto_msg m = {0};
    sp_proto_msg_add(&m, h, strlen(h));
    sp_proto_reply *r = decode_reply_msg(&m, 0, __LINE__);
    CHECK_INT(r->code, SP_PROTO_INTERNAL);
    CHECK(strstr(r->message, "[quota_exceeded] try tomorrow") != NULL);
    free_reply(r);
    sp_proto_msg_clear(&m);
    const char *p = "{\"v\":1,\"type\":\"ping\",\"job\":\"a\",\"status\":\"ok\",\"server\":\"s\","
                    "\"version\":\"9\",\"protocol\":1,\"extra\":[1,2]}";
    sp_proto_msg_add(&m, p, strlen(p));
    r = decode_reply_msg(&m, 0, __LINE__);
    CHECK_INT(r->type, SP_PROTO_T_PING);
    CHECK(strcmp(r->ping.server, "s") == 0);
    free_reply(r);
    sp_proto_msg_clear(&m);
    /* but a reply in another version, or with status and type at odds, is refused */
    const char *v2 = "{\"v\":2,\"type\":\"ping\",\"job\":\"a\",\"status\":\"ok\"}";
    sp_proto_msg_add(&m, v2, strlen(v2));
    free_reply(decode_reply_msg(&m, SP_PROTO_BAD_VERSION, __LINE__));
    sp_proto_msg_clear(&m);
    const char *odd = "{\"v\":1,\"type\":\"ping\",\"job\":\"a\",\"status\":\"error\"}";
    sp_proto_msg_add(&m, odd, strlen(odd));
    free_reply(decode_reply_msg(&m, SP_PROTO_BAD_FIELD, __LINE__));
    sp_proto_msg_clear(&m);
}

TEST(proto_status_and_cancel_replies_round_trip)
{
    sp_proto_status_reply *s = calloc(1, sizeof *s);
    strcpy(s->server, "scanparsed");
    strcpy(s->version, "0.1.0");
    s->protocol = 1;
    s->pid = 4242;
    s->uptime_s = 12.5;
    s->draining = 1;
    s->workers = 3;
    s->omp_threads = 2;
    s->queue_capacity = 64;
    s->queued = 5;
    s->running = 3;
    s->received = 1000;
    s->accepted = 900;
    s->done = 850;
    s->failed = 7;
    s->rejected = 60;
    s->busy = 40;
    s->cached = 11;
    s->canceled = 2;
    s->latency_count = 850;
    s->p50_ms = 80.25;
    s->p90_ms = 120;
    s->p99_ms = 300.5;
    s->max_ms = 512;
    strcpy(s->models_dir, "/usr/share/scanparse/templates");
    strcpy(s->models_version, "fnv1a64:0123456789abcdef");
    s->models_generation = 4;
    s->models_files = 23;
    s->models_templates = 22;
    s->models_families = 10;
    s->models_loaded_at = 1700000000;
    s->has_last_reload = 1;
    s->last_reload = (sp_proto_reload){.ok = 0, .at = 1700000100};
    strcpy(s->last_reload.error, "chair.json: line 3: bad");
    s->max_points = 1048576;
    s->max_message_bytes = 16777216;
    s->max_jobs_per_peer = 8;
    s->reply_cache_s = 60;
    s->cache_entries = 11;
    s->cache_bytes = 4096;
    s->n_capabilities = 4;
    s->capabilities[0] = SP_PROTO_T_PING;
    s->capabilities[1] = SP_PROTO_T_STATUS;
    s->capabilities[2] = SP_PROTO_T_CANCEL;
    s->capabilities[3] = SP_PROTO_T_FIT;
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    REQUIRE(sp_proto_encode_status_reply("st", s, &m, &e) == 0);
    sp_proto_reply *r = decode_reply_msg(&m, 0, __LINE__);
    CHECK_INT(r->type, SP_PROTO_T_STATUS);
    /* every field back as it went: the struct compares equal byte for byte */
    CHECK(memcmp(&r->status, s, sizeof *s) == 0);
    free_reply(r);
    sp_proto_msg_clear(&m);
    free(s);

    for (int st = SP_PROTO_CANCEL_NOT_FOUND; st <= SP_PROTO_CANCEL_RUNNING; st++) {
        sp_proto_cancel_reply c = {.state = st};
        REQUIRE(sp_proto_encode_cancel_reply("c", &c, &m, &e) == 0);
        r = decode_reply_msg(&m, 0, __LINE__);
        CHECK_INT(r->cancel.state, st);
        free_reply(r);
        sp_proto_msg_clear(&m);
    }
}

static void fill_fit_reply(sp_proto_fit_reply *f, size_t n)
{
    memset(f, 0, sizeof *f);
    f->n_points = n;
    strcpy(f->template_name, "chair_arms");
    f->n_families = 1;
    strcpy(f->families[0], "chair");
    f->n_params = 3;
    strcpy(f->param_names[0], "seat.size.x");
    strcpy(f->param_names[1], "seat.size.y");
    strcpy(f->param_names[2], "back.size.y");
    f->params[0] = 0.1234567890123;
    f->params[1] = 0.1 + 0.2; /* 0.30000000000000004: needs all 17 digits */
    f->params[2] = 1e-9;
    f->n_boxes = 2;
    strcpy(f->boxes[0].node, "seat");
    strcpy(f->boxes[0].label, "seat");
    strcpy(f->boxes[1].node, "back");
    strcpy(f->boxes[1].label, "back");
    for (int i = 0; i < 3; i++) {
        f->boxes[0].centre[i] = 0.1f * (float)i;
        f->boxes[0].size[i] = 0.3f + (float)i;
        f->boxes[1].centre[i] = -0.7f;
        f->boxes[1].size[i] = 1.0f / 3.0f;
    }
    f->energy = (sp_proto_energy){0.01f, 0.02f, 0.3f, 0.0f, 0.123f};
    f->support = 0.25f;
    f->score = 0.13;
    f->evaluations = 16984;
    f->best_start = 2;
    f->frame_centre[1] = 0.45f;
    f->frame_scale = 1.2f;
    f->n_labels = 2;
    strcpy(f->labels[0], "seat");
    strcpy(f->labels[1], "back");
    strcpy(f->models.version, "fnv1a64:00000000deadbeef");
    f->models.generation = 3;
    f->queue_ms = 0.5;
    f->fit_ms = 80;
    f->label_ms = 0.25;
    f->total_ms = 80.75;
    f->point_labels = malloc(4 * n + 4);
    f->point_boxes = malloc(4 * n + 4);
    for (size_t i = 0; i < n; i++) {
        f->point_labels[i] = (int32_t)(i % 3) - 1; /* -1, 0, 1 */
        f->point_boxes[i] = (int32_t)(i % 2);
    }
}

TEST(proto_fit_reply_round_trips_every_field)
{
    sp_proto_fit_reply *f = malloc(sizeof *f);
    fill_fit_reply(f, 37);
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    REQUIRE(sp_proto_encode_fit_reply("fit-r", f, &m, &e) == 0);
    CHECK_INT(m.n, 3);
    CHECK_INT(m.f[1].size, 4 * 37);
    sp_proto_reply *r = decode_reply_msg(&m, 0, __LINE__);
    REQUIRE(r->type == SP_PROTO_T_FIT);
    const sp_proto_fit_reply *g = &r->fit;
    CHECK_INT(g->n_points, 37);
    CHECK(strcmp(g->template_name, "chair_arms") == 0);
    CHECK_INT(g->n_families, 1);
    CHECK(strcmp(g->families[0], "chair") == 0);
    CHECK_INT(g->n_params, 3);
    CHECK(strcmp(g->param_names[2], "back.size.y") == 0);
    CHECK(memcmp(g->params, f->params, 3 * sizeof(double)) == 0);
    CHECK_INT(g->n_boxes, 2);
    CHECK(memcmp(g->boxes, f->boxes, 2 * sizeof(sp_proto_box)) == 0);
    CHECK(memcmp(&g->energy, &f->energy, sizeof f->energy) == 0);
    CHECK(g->support == f->support);
    CHECK(g->score == f->score);
    CHECK_INT(g->evaluations, 16984);
    CHECK_INT(g->best_start, 2);
    CHECK(g->frame_centre[1] == 0.45f && g->frame_scale == 1.2f);
    CHECK_INT(g->n_labels, 2);
    CHECK(strcmp(g->labels[1], "back") == 0);
    CHECK(strcmp(g->models.version, f->models.version) == 0);
    CHECK_INT(g->models.generation, 3);
    CHECK(g->queue_ms == 0.5 && g->fit_ms == 80 && g->label_ms == 0.25 && g->total_ms == 80.75);
    CHECK(memcmp(g->point_labels, f->point_labels, 4 * 37) == 0);
    CHECK(memcmp(g->point_boxes, f->point_boxes, 4 * 37) == 0);
    free_reply(r);

    /* frames that disagree with the header are caught */
    sp_proto_msg bad = {0};
    sp_proto_msg_add(&bad, m.f[0].data, m.f[0].size);
    sp_proto_msg_add(&bad, m.f[1].data, m.f[1].size);
    free_reply(decode_reply_msg(&bad, SP_PROTO_BAD_FRAMES, __LINE__));
    sp_proto_msg_add(&bad, m.f[2].data, m.f[2].size - 4);
    free_reply(decode_reply_msg(&bad, SP_PROTO_SIZE_MISMATCH, __LINE__));
    sp_proto_msg_clear(&bad);
    /* a label outside the label list, or a box index outside the boxes */
    f->point_labels[5] = 2;
    REQUIRE(sp_proto_encode_fit_reply("fit-r", f, &m, &e) == 0);
    free_reply(decode_reply_msg(&m, SP_PROTO_BAD_FIELD, __LINE__));
    f->point_labels[5] = 0;
    f->point_boxes[9] = -1;
    REQUIRE(sp_proto_encode_fit_reply("fit-r", f, &m, &e) == 0);
    free_reply(decode_reply_msg(&m, SP_PROTO_BAD_FIELD, __LINE__));
    sp_proto_msg_clear(&m);
    free(f->point_labels);
    free(f->point_boxes);
    free(f);
}

static void fill_parse_reply(sp_proto_parse_reply *p, size_t n, int mesh, int labels)
{
    memset(p, 0, sizeof *p);
    p->n_points = n;
    strcpy(p->template_name, "table_four_legs");
    strcpy(p->family, "table");
    p->n_params = 1;
    strcpy(p->param_names[0], "top.size.x");
    p->params[0] = 0.75;
    p->n_boxes = 1;
    strcpy(p->boxes[0].node, "top");
    strcpy(p->boxes[0].label, "top");
    p->boxes[0].size[0] = 1.5f;
    p->energy.total = 0.05f;
    p->n_clusters = 3;
    for (int k = 0; k < 3; k++) {
        p->clusters[k].rank = k + 1;
        p->clusters[k].id = 40 + k;
        strcpy(p->clusters[k].template_name, k == 2 ? "table_pedestal" : "table_four_legs");
        p->clusters[k].probability = 0.5f / (float)(k + 1);
        p->clusters[k].has_energy = k < 2;
        p->clusters[k].energy = p->clusters[k].has_energy ? 0.05f * (float)(k + 1) : 0;
    }
    for (int i = 0; i < 16; i++)
        p->to_caller[i] = i % 5 == 0 ? 1.0 : 0.0;
    p->to_caller[3] = 2.5; /* a translation */
    p->has_retrieved = 1;
    strcpy(p->retrieved_shape, "table/0042");
    strcpy(p->retrieved_family, "table");
    p->has_distance = 1;
    p->retrieved_distance = 0.031f;
    p->n_labels = 2;
    strcpy(p->labels[0], "top");
    strcpy(p->labels[1], "leg");
    strcpy(p->models.version, "fnv1a64:1111111111111111");
    p->models.generation = 1;
    p->queue_ms = 1;
    p->classify_ms = 5;
    p->fit_ms = 200;
    p->retrieve_ms = 0.5;
    p->deform_ms = 4;
    p->label_ms = 0.2;
    p->total_ms = 210.8;
    if (labels) {
        p->point_labels = malloc(4 * n + 4);
        for (size_t i = 0; i < n; i++)
            p->point_labels[i] = (int32_t)(i % 2);
        /* part instances ride with the labels here (the daemon sends them when asked) */
        p->point_parts = malloc(4 * n + 4);
        for (size_t i = 0; i < n; i++)
            p->point_parts[i] = i % 3 == 2 ? -1 : 0;
    }
    if (mesh) {
        p->has_mesh = 1;
        p->n_vertices = 4;
        p->n_faces = 2;
        p->vertices = malloc(12 * 4);
        p->faces = malloc(12 * 2);
        p->face_labels = malloc(4 * 2);
        for (int i = 0; i < 12; i++)
            p->vertices[i] = (float)i * 0.25f;
        uint32_t f[6] = {0, 1, 2, 0, 2, 3};
        memcpy(p->faces, f, sizeof f);
        p->face_labels[0] = 0;
        p->face_labels[1] = -1;
    }
}

static void free_parse_arrays(sp_proto_parse_reply *p)
{
    free(p->point_labels);
    free(p->point_parts);
    free(p->vertices);
    free(p->faces);
    free(p->face_labels);
}

TEST(proto_parse_reply_round_trips_with_and_without_mesh_and_labels)
{
    for (int variant = 0; variant < 4; variant++) {
        int mesh = variant & 1, labels = (variant >> 1) & 1;
        sp_proto_parse_reply *p = malloc(sizeof *p);
        fill_parse_reply(p, 20, mesh, labels);
        sp_proto_msg m = {0};
        sp_proto_error e = {0};
        REQUIRE(sp_proto_encode_parse_reply("parse-r", p, &m, &e) == 0);
        CHECK_INT(m.n, 1 + 2 * labels + 3 * mesh);
        sp_proto_reply *r = decode_reply_msg(&m, 0, __LINE__);
        REQUIRE(r->type == SP_PROTO_T_PARSE);
        const sp_proto_parse_reply *q = &r->parse;
        CHECK(strcmp(q->template_name, "table_four_legs") == 0);
        CHECK(strcmp(q->family, "table") == 0);
        CHECK(q->params[0] == 0.75);
        CHECK(memcmp(q->boxes, p->boxes, sizeof(sp_proto_box)) == 0);
        CHECK(q->energy.total == 0.05f);
        CHECK_INT(q->n_clusters, 3);
        CHECK(memcmp(q->clusters, p->clusters, 3 * sizeof(sp_proto_cluster)) == 0);
        CHECK(memcmp(q->to_caller, p->to_caller, sizeof p->to_caller) == 0);
        CHECK_INT(q->has_retrieved, 1);
        CHECK(strcmp(q->retrieved_shape, "table/0042") == 0);
        CHECK_INT(q->has_distance, 1);
        CHECK(q->retrieved_distance == 0.031f);
        CHECK(q->classify_ms == 5);
        CHECK_INT(q->n_labels, 2);
        CHECK(q->fit_ms == 200 && q->deform_ms == 4 && q->total_ms == 210.8);
        CHECK_INT(q->point_labels != NULL, labels);
        if (labels && q->point_labels)
            CHECK(memcmp(q->point_labels, p->point_labels, 4 * 20) == 0);
        CHECK_INT(q->point_parts != NULL, labels);
        if (labels && q->point_parts)
            CHECK(memcmp(q->point_parts, p->point_parts, 4 * 20) == 0);
        CHECK_INT(q->has_mesh, mesh);
        if (mesh && q->has_mesh) {
            CHECK_INT(q->n_vertices, 4);
            CHECK_INT(q->n_faces, 2);
            CHECK(memcmp(q->vertices, p->vertices, 48) == 0);
            CHECK(memcmp(q->faces, p->faces, 24) == 0);
            CHECK(memcmp(q->face_labels, p->face_labels, 8) == 0);
        }
        free_reply(r);
        if (labels) {
            /* a part naming a box the reply lacks is refused */
            p->point_parts[3] = 1;
            REQUIRE(sp_proto_encode_parse_reply("parse-r", p, &m, &e) == 0);
            free_reply(decode_reply_msg(&m, SP_PROTO_BAD_FIELD, __LINE__));
            p->point_parts[3] = 0;
            /* parts alone, without labels, come through too */
            int32_t *keep = p->point_labels;
            p->point_labels = NULL;
            REQUIRE(sp_proto_encode_parse_reply("parse-r", p, &m, &e) == 0);
            r = decode_reply_msg(&m, 0, __LINE__);
            CHECK(r->parse.point_labels == NULL && r->parse.point_parts != NULL);
            free_reply(r);
            p->point_labels = keep;
        }
        if (mesh) {
            /* a face naming a vertex the mesh lacks is refused */
            p->faces[4] = 4;
            REQUIRE(sp_proto_encode_parse_reply("parse-r", p, &m, &e) == 0);
            free_reply(decode_reply_msg(&m, SP_PROTO_BAD_FIELD, __LINE__));
        }
        sp_proto_msg_clear(&m);
        free_parse_arrays(p);
        free(p);
    }
}

TEST(proto_parse_reply_without_a_retrieved_shape_says_null)
{
    sp_proto_parse_reply *p = malloc(sizeof *p);
    fill_parse_reply(p, 10, 0, 1);
    p->has_retrieved = 0;
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    REQUIRE(sp_proto_encode_parse_reply("no-shape", p, &m, &e) == 0);
    CHECK(frame_has(&m.f[0], "\"retrieved\":null"));
    sp_proto_reply *r = decode_reply_msg(&m, 0, __LINE__);
    CHECK_INT(r->parse.has_retrieved, 0);
    free_reply(r);
    p->has_retrieved = 1;
    p->has_distance = 0;
    REQUIRE(sp_proto_encode_parse_reply("no-distance", p, &m, &e) == 0);
    r = decode_reply_msg(&m, 0, __LINE__);
    CHECK_INT(r->parse.has_retrieved, 1);
    CHECK_INT(r->parse.has_distance, 0);
    free_reply(r);
    sp_proto_msg_clear(&m);
    free_parse_arrays(p);
    free(p);
}

TEST(proto_reply_encoders_refuse_counts_over_their_limits)
{
    sp_proto_fit_reply *f = malloc(sizeof *f);
    fill_fit_reply(f, 4);
    f->n_boxes = SP_PROTO_MAX_BOXES + 1;
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    CHECK_INT(sp_proto_encode_fit_reply("x", f, &m, &e), SP_PROTO_BAD_FIELD);
    CHECK_INT(m.n, 0);
    free(f->point_labels);
    free(f->point_boxes);
    free(f);
    sp_proto_parse_reply *p = malloc(sizeof *p);
    fill_parse_reply(p, 4, 0, 0);
    p->n_clusters = SP_PROTO_MAX_TOP_K + 1;
    CHECK_INT(sp_proto_encode_parse_reply("x", p, &m, &e), SP_PROTO_BAD_FIELD);
    free(p);
}

TEST(proto_peek_reply_finds_the_job_of_any_reply)
{
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    REQUIRE(sp_proto_encode_error("abc", SP_PROTO_T_FIT, SP_PROTO_BUSY, "", 1, &m, &e) == 0);
    char job[SP_PROTO_JOB_MAX + 1];
    int type;
    CHECK_INT(sp_proto_peek_reply(&m.f[0], job, &type), 0);
    CHECK(strcmp(job, "abc") == 0);
    CHECK_INT(type, SP_PROTO_T_ERROR);
    sp_proto_msg_clear(&m);
    sp_proto_frame junk = {"\x00\x01", 2};
    CHECK_INT(sp_proto_peek_reply(&junk, job, &type), -1);
}
