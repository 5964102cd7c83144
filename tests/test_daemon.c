/* The daemon serving jobs end to end: tcp and ipc endpoints, a fit against the library
 * call, retries answered from the reply cache, every kind of bad request answered with its
 * code, busy at once on a full queue, the client binary's results and exit codes, a reply
 * lost with its connection, bad settings at start, lazy-pirate retries of a long job. Each test starts
 * the real BUILD/daemon/scanparsed (tests/harness.h: the build folder is the one this
 * runner lives in, so the ASan runner starts the ASan daemon) and talks to it with the
 * client library (tests/wire.h). Nothing waits on a guess: readiness, reloads and stopping
 * come over a NOTIFY_SOCKET the test owns, job states from `status`, and every reply is
 * awaited with a timeout that is only a failure bound. The daemon's log is printed when a
 * test fails. */
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <cJSON.h>

#include "client.h"
#include "fileio.h"
#include "fit.h"
#include "harness.h"
#include "label.h"
#include "meshio.h"
#include "pipeline.h"
#include "pointio.h"
#include "proto.h"
#include "synth.h"
#include "template.h"
#include "test.h"
#include "wire.h"

extern char **environ;

TEST(daemon_tcp_fit_matches_the_library_call_and_retries_come_from_the_cache)
{
    harness_daemon d;
    wire_scan s = {0};
    sp_client *c = NULL;
    int before = 0;
    const char *extra[] = {"--workers", "2", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    REQUIRE(wire_scan_make(&s, 800) == 0);
    c = wire_connect(&d);
    if (!c)
        goto out;
    CHECK(wire_ping_ok(c));

    sp_proto_reply *st = wire_status(c);
    if (EXPECT_OK(st, SP_PROTO_T_STATUS)) {
        CHECK_INT(st->status.workers, 2);
        CHECK_INT(st->status.models_generation, 1);
        CHECK(strncmp(st->status.models_version, "fnv1a64:", 8) == 0);
        /* every template of the folder it serves (fit takes any; parse only those with
         * clusters), so the count follows models/templates rather than a constant */
        sp_catalogue cat;
        sp_error cerr = {0};
        int n_templates = -1;
        if (sp_catalogue_load("models/templates", &cat, &cerr) == 0) {
            n_templates = cat.n_templates;
            sp_catalogue_clear(&cat);
        }
        CHECK_INT(st->status.models_templates, n_templates);
        CHECK_INT(st->status.draining, 0);
        CHECK_INT(st->status.n_capabilities, 4); /* ping status cancel fit; no parse yet */
        CHECK_INT(st->status.has_last_reload, 0);
    }
    wire_reply_free(st);

    /* The daemon's fit against the library's, same scan and options: bit for bit. */
    sp_proto_request req;
    wire_fit_request(&req, "round-trip-1", &s, 0);
    req.fit.starts = 2;
    req.fit.seed = 11;
    req.fit.max_evals = 0;
    sp_proto_msg sent = {0}, first = {0};
    REQUIRE(wire_encode(&req, &sent) == 0);
    sp_proto_error e = {0};
    sp_proto_reply *r = malloc(sizeof *r);
    sp_client_options o = {.timeout_ms = HARNESS_WAIT_MS, .retries = 0, .busy_retries = 0};
    CHECK_INT(sp_client_call(c, &sent, req.job, &o, r, &first, NULL, &e), 0);
    if (EXPECT_OK(r, SP_PROTO_T_FIT)) {
        const sp_template *t = sp_catalogue_template(&s.cat, "chair_four_legs");
        sp_fit_options fo;
        sp_fit_options_default(&fo);
        fo.seed = 11;
        fo.starts = 2;
        sp_fit_result lib;
        sp_error err = {0};
        REQUIRE(sp_fit(t, s.xyz, s.n, &fo, &lib, &err) == 0);
        const sp_proto_fit_reply *f = &r->fit;
        CHECK_INT(f->n_points, s.n);
        CHECK(strcmp(f->template_name, "chair_four_legs") == 0);
        CHECK_INT(f->n_boxes, t->n_nodes);
        CHECK(f->energy.total == lib.terms.total);
        CHECK(f->energy.proj == lib.terms.proj);
        CHECK_INT(f->evaluations, lib.evaluations);
        CHECK_INT(f->n_params, t->n_params);
        for (int i = 0; i < t->n_params; i++)
            CHECK(f->params[i] == lib.params[i]);
        for (int b = 0; b < t->n_nodes; b++) {
            CHECK(memcmp(f->boxes[b].centre, lib.boxes[b].c, 12) == 0);
            CHECK(memcmp(f->boxes[b].size, lib.boxes[b].s, 12) == 0);
            CHECK(strcmp(f->boxes[b].node, t->nodes[b].name) == 0);
        }
        int ids[SP_TEMPLATE_MAX_NODES], *near = malloc(s.n * sizeof *near);
        for (int b = 0; b < t->n_nodes; b++)
            ids[b] = b;
        sp_label_by_boxes(lib.boxes, ids, t->n_nodes, s.xyz, s.n, near);
        int same = 1;
        for (size_t i = 0; i < s.n; i++) {
            same &= f->point_boxes[i] == near[i];
            same &= strcmp(f->labels[f->point_labels[i]], t->nodes[near[i]].label) == 0;
        }
        CHECK(same);
        free(near);
        CHECK_INT(f->models.generation, 1);
    }
    wire_reply_free(r);

    /* A retry (same routing id, same bytes) is answered from the cache, byte for byte. */
    st = wire_status(c);
    if (EXPECT_OK(st, SP_PROTO_T_STATUS))
        before = (int)st->status.accepted;
    wire_reply_free(st);
    REQUIRE(wire_reconnect(c) == 0); /* as a Lazy Pirate retry does */
    sp_proto_msg again = {0};
    r = malloc(sizeof *r);
    CHECK_INT(sp_client_call(c, &sent, req.job, &o, r, &again, NULL, &e), 0);
    EXPECT_OK(r, SP_PROTO_T_FIT);
    wire_reply_free(r);
    CHECK_INT(again.n, first.n);
    for (int i = 0; i < again.n && i < first.n; i++)
        CHECK(again.f[i].size == first.f[i].size &&
              memcmp(again.f[i].data, first.f[i].data, first.f[i].size) == 0);
    st = wire_status(c);
    if (EXPECT_OK(st, SP_PROTO_T_STATUS)) {
        CHECK_INT(st->status.accepted, before); /* not computed twice */
        CHECK_INT(st->status.cached, 1);
        CHECK_INT(st->status.done, 1);
        CHECK_INT(st->status.latency_count, 1);
        CHECK(st->status.p50_ms > 0);
        CHECK_INT(st->status.cache_entries, 1);
    }
    wire_reply_free(st);
    /* The same id for a different request is refused. */
    req.fit.seed = 12;
    EXPECT_ERROR(wire_ask(c, &req), SP_PROTO_JOB_ID_REUSED, "round-trip-1");
    sp_proto_msg_clear(&sent);
    sp_proto_msg_clear(&first);
    sp_proto_msg_clear(&again);
    CHECK_INT(harness_daemon_stop(&d), 0);
    harness_drain_notify(&d, 0);
    CHECK(strstr(d.notes, "STOPPING=1") != NULL);
out:
    sp_client_destroy(&c);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, 0);
}

TEST(daemon_ipc_endpoint_serves_ping_status_and_fit)
{
    harness_daemon d;
    wire_scan s = {0};
    const char *extra[] = {"--workers", "1", NULL};
    int rc = harness_daemon_start(&d, 1, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    CHECK(strncmp(d.endpoint, "ipc://", 6) == 0);
    sp_client *c = wire_connect(&d);
    REQUIRE(c);
    REQUIRE(wire_scan_make(&s, 300) == 0);
    CHECK(wire_ping_ok(c));
    sp_proto_request req;
    wire_fit_request(&req, "ipc-fit", &s, 0);
    sp_proto_reply *r = wire_ask(c, &req);
    if (EXPECT_OK(r, SP_PROTO_T_FIT))
        CHECK(r->fit.energy.total > 0);
    wire_reply_free(r);
    wire_reply_free(wire_status(c));
    CHECK_INT(harness_daemon_stop(&d), 0);
    sp_client_destroy(&c);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, 0);
}

TEST(daemon_answers_every_kind_of_bad_request_with_its_code_and_keeps_serving)
{
    harness_daemon d;
    wire_scan s = {0};
    const char *extra[] = {"--workers", "1", "--queue-length", "4", "--max-points", "1000",
                           "--max-message-bytes", "64K", "--max-jobs-per-peer", "2", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = wire_connect(&d), *c2 = wire_connect(&d);
    REQUIRE(c && c2);
    REQUIRE(wire_scan_make(&s, 900) == 0);
    REQUIRE(s.n <= 1000);
    int kinds = 0;
    char h[512];
    size_t bytes = 12 * s.n;
#define FIT_HEADER(job, extra_fields)                                                      \
    (snprintf(h, sizeof h, "{\"v\":1,\"type\":\"fit\",\"job\":\"%s\",\"template\":"          \
              "\"chair_four_legs\",\"points\":%zu%s}", job, s.n, extra_fields), h)
#define BAD(reply, code, job)                           \
    do {                                                \
        kinds += EXPECT_ERROR((reply), (code), (job));  \
        CHECK(wire_ping_ok(c));                              \
    } while (0)

    BAD(wire_ask_text(c, "this is not json", NULL, 0, 0), SP_PROTO_MALFORMED, "");
    BAD(wire_ask_text(c, "{\"v\":2,\"type\":\"ping\",\"job\":\"b-version\"}", NULL, 0, 0),
        SP_PROTO_BAD_VERSION, "b-version");
    BAD(wire_ask_text(c, "{\"v\":1,\"type\":\"teleport\",\"job\":\"b-type\"}", NULL, 0, 0),
        SP_PROTO_UNKNOWN_TYPE, "b-type");
    BAD(wire_ask_text(c, "{\"v\":1,\"type\":\"fit\",\"job\":\"b-missing\",\"points\":9}", NULL, 0, 0),
        SP_PROTO_MISSING_FIELD, "b-missing");
    BAD(wire_ask_text(c, FIT_HEADER("b-unknown", ",\"colour\":\"red\""), s.xyz, bytes, 1),
        SP_PROTO_UNKNOWN_FIELD, "b-unknown");
    BAD(wire_ask_text(c, FIT_HEADER("b-field", ",\"options\":{\"starts\":0}"), s.xyz, bytes, 1),
        SP_PROTO_BAD_FIELD, "b-field");
    BAD(wire_ask_text(c, FIT_HEADER("b-size", ""), s.xyz, bytes - 12, 1), SP_PROTO_SIZE_MISMATCH,
        "b-size");
    float *nan_pts = malloc(bytes);
    memcpy(nan_pts, s.xyz, bytes);
    nan_pts[3 * 17 + 1] = NAN;
    BAD(wire_ask_text(c, FIT_HEADER("b-nan", ""), nan_pts, bytes, 1), SP_PROTO_BAD_POINTS, "b-nan");
    free(nan_pts);
    BAD(wire_ask_text(c, "{\"v\":1,\"type\":\"fit\",\"job\":\"b-zero\",\"template\":\"chair_arms\","
                    "\"points\":0}", "", 0, 1), SP_PROTO_TOO_FEW_POINTS, "b-zero");
    float *many = calloc(3 * 1001, sizeof *many);
    BAD(wire_ask_text(c, "{\"v\":1,\"type\":\"fit\",\"job\":\"b-many\",\"template\":\"chair_arms\","
                    "\"points\":1001}", many, 12 * 1001, 1), SP_PROTO_TOO_MANY_POINTS, "b-many");
    free(many);
    size_t big = 80 * 1024;
    char *huge = calloc(1, big);
    BAD(wire_ask_text(c, "{\"v\":1,\"type\":\"fit\",\"job\":\"b-large\",\"template\":\"chair_arms\","
                    "\"points\":6826}", huge, big, 1), SP_PROTO_TOO_LARGE, "b-large");
    free(huge);
    BAD(wire_ask_text(c, FIT_HEADER("b-extra", ""), s.xyz, bytes, 2), SP_PROTO_BAD_FRAMES, "b-extra");
    BAD(wire_ask_text(c, FIT_HEADER("b-noframe", ""), NULL, 0, 0), SP_PROTO_BAD_FRAMES, "b-noframe");
    BAD(wire_ask_text(c, "{\"v\":1,\"type\":\"ping\",\"job\":\"b-frames9\"}", "x", 1, 9),
        SP_PROTO_BAD_FRAMES, "b-frames9");
    {   /* a binary frame where the header should be: the points first */
        const void *data[2] = {s.xyz, FIT_HEADER("b-binary", "")};
        size_t sizes[2] = {bytes, strlen(h)};
        BAD(wire_ask_raw(c, data, sizes, 2, 0), SP_PROTO_MALFORMED, "");
    }
    {   /* an envelope with no header at all */
        const void *data[1] = {""};
        size_t sizes[1] = {0};
        BAD(wire_ask_raw(c, data, sizes, 1, 0), SP_PROTO_MALFORMED, "");
    }
    {   /* between the bad ones, a good one is served */
        sp_proto_reply *good = wire_ask_text(c, FIT_HEADER("b-good", ",\"options\":{\"starts\":1}"),
                                        s.xyz, bytes, 1);
        EXPECT_OK(good, SP_PROTO_T_FIT);
        wire_reply_free(good);
    }
    BAD(wire_ask_text(c, "{\"v\":1,\"type\":\"fit\",\"job\":\"b-tmpl\",\"template\":\"chair_rocking\","
                    "\"points\":9}", s.xyz, 108, 1), SP_PROTO_UNKNOWN_TEMPLATE, "b-tmpl");
    snprintf(h, sizeof h, "{\"v\":1,\"type\":\"parse\",\"job\":\"b-family\",\"points\":%zu,"
             "\"family\":\"spaceship\"}", s.n);
    BAD(wire_ask_text(c, h, s.xyz, bytes, 1), SP_PROTO_UNKNOWN_FAMILY, "b-family");
    snprintf(h, sizeof h, "{\"v\":1,\"type\":\"parse\",\"job\":\"b-parse\",\"points\":%zu,"
             "\"family\":\"chair\"}", s.n);
    BAD(wire_ask_text(c, h, s.xyz, bytes, 1), SP_PROTO_UNAVAILABLE, "b-parse");

    /* While a holder runs: the same id again, then the per-peer limit. */
    sp_proto_request hold, hold2, third, dup;
    wire_fit_request(&hold, "b-holder", &s, 1);
    wire_fit_request(&hold2, "b-holder-2", &s, 1);
    wire_fit_request(&third, "b-third", &s, 0);
    wire_fit_request(&dup, "b-holder", &s, 0);
    CHECK(wire_send(c, &hold) == 0);
    CHECK(wire_wait_queue(c2, 0, 1) == 0);
    BAD(wire_ask(c, &hold), SP_PROTO_JOB_RUNNING, "b-holder");
    BAD(wire_ask(c, &dup), SP_PROTO_JOB_ID_REUSED, "b-holder"); /* another request, same id */
    CHECK(wire_send(c, &hold2) == 0);
    CHECK(wire_wait_queue(c2, 1, 1) == 0);
    BAD(wire_ask(c, &third), SP_PROTO_TOO_MANY_JOBS, "b-third");
    /* ...but another peer is not limited by this one's jobs, and a busy daemon still pings */
    sp_proto_request other;
    wire_fit_request(&other, "b-other-peer", &s, 0);
    CHECK(wire_send(c2, &other) == 0);
    wire_stash st = {0};
    sp_proto_reply *cr = wire_cancel(c, &st, "b-cancel-2", "b-holder-2");
    if (EXPECT_OK(cr, SP_PROTO_T_CANCEL))
        CHECK_INT(cr->cancel.state, SP_PROTO_CANCEL_QUEUED);
    wire_reply_free(cr);
    /* the queued holder's own reply came first (canceled), then the cancel's */
    EXPECT_ERROR(wire_await(c, &st, "b-holder-2"), SP_PROTO_CANCELED, "b-holder-2");
    cr = wire_cancel(c, &st, "b-cancel-1", "b-holder");
    if (EXPECT_OK(cr, SP_PROTO_T_CANCEL))
        CHECK_INT(cr->cancel.state, SP_PROTO_CANCEL_RUNNING);
    wire_reply_free(cr);
    EXPECT_ERROR(wire_await(c, &st, "b-holder"), SP_PROTO_CANCELED, "b-holder");
    sp_proto_reply *orr = wire_await(c2, NULL, "b-other-peer");
    EXPECT_OK(orr, SP_PROTO_T_FIT);
    wire_reply_free(orr);
    cr = wire_cancel(c, &st, "b-cancel-3", "b-holder");
    if (EXPECT_OK(cr, SP_PROTO_T_CANCEL))
        CHECK_INT(cr->cancel.state, SP_PROTO_CANCEL_NOT_FOUND);
    wire_reply_free(cr);
    wire_stash_free(&st);

    /* A request with no envelope delimiter (a raw DEALER) is answered the same way. */
    {
        const char *hdr = "{\"v\":1,\"type\":\"ping\",\"job\":\"no-delim\"}";
        const void *data[1] = {hdr};
        size_t sizes[1] = {strlen(hdr)};
        sp_proto_reply *pr = wire_ask_raw(c, data, sizes, 1, 1);
        if (EXPECT_OK(pr, SP_PROTO_T_PING))
            CHECK(strcmp(pr->job, "no-delim") == 0);
        wire_reply_free(pr);
    }
    printf("    %d kinds of bad request answered with their codes\n", kinds);
    CHECK(kinds >= 12);
    sp_proto_reply *fin = wire_status(c);
    if (EXPECT_OK(fin, SP_PROTO_T_STATUS)) {
        CHECK_INT(fin->status.canceled, 2);
        CHECK(fin->status.rejected >= 12);
        CHECK_INT(fin->status.failed, 0);
    }
    wire_reply_free(fin);
    CHECK_INT(harness_daemon_stop(&d), 0);
    sp_client_destroy(&c);
    sp_client_destroy(&c2);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, 0);
#undef BAD
#undef FIT_HEADER
}

TEST(daemon_answers_busy_at_once_when_the_queue_is_full)
{
    harness_daemon d;
    wire_scan s = {0};
    const char *extra[] = {"--workers", "1", "--queue-length", "1", "--busy-retry-ms", "321", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = wire_connect(&d);
    REQUIRE(c);
    REQUIRE(wire_scan_make(&s, 400) == 0);
    sp_proto_request a, b, x;
    wire_fit_request(&a, "busy-holder", &s, 1);
    wire_fit_request(&b, "busy-queued", &s, 0);
    wire_fit_request(&x, "busy-refused", &s, 0);
    /* In order on one socket: the holder takes the worker, the next fills the queue of
     * one, the third finds it full. The holder runs for a minute, so this is no race. */
    CHECK(wire_send(c, &a) == 0);
    CHECK(wire_send(c, &b) == 0);
    CHECK(wire_send(c, &x) == 0);
    wire_stash st = {0};
    sp_proto_reply *r = wire_await(c, &st, "busy-refused");
    if (r && r->type == SP_PROTO_T_ERROR)
        CHECK_INT(r->retry_after_ms, 321);
    EXPECT_ERROR(r, SP_PROTO_BUSY, "busy-refused");
    CHECK_INT(st.n, 0); /* nothing else was answered before it */
    /* The worker takes the holder when its thread next runs: wait for that, not a guess. */
    CHECK(wire_wait_queue(c, 1, 1) == 0);
    sp_proto_reply *sr = wire_status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.queue_capacity, 1);
        CHECK_INT(sr->status.busy, 1);
    }
    wire_reply_free(sr);
    sp_proto_reply *cr = wire_cancel(c, &st, "busy-cancel", "busy-holder");
    if (EXPECT_OK(cr, SP_PROTO_T_CANCEL))
        CHECK_INT(cr->cancel.state, SP_PROTO_CANCEL_RUNNING);
    wire_reply_free(cr);
    EXPECT_ERROR(wire_await(c, &st, "busy-holder"), SP_PROTO_CANCELED, "busy-holder");
    r = wire_await(c, &st, "busy-queued");
    EXPECT_OK(r, SP_PROTO_T_FIT);
    wire_reply_free(r);
    wire_stash_free(&st);
    CHECK_INT(harness_daemon_stop(&d), 0);
    sp_client_destroy(&c);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, 0);
}

TEST(daemon_client_binary_reads_scans_writes_results_and_exits_with_its_codes)
{
    harness_daemon d;
    char exe[PATH_MAX];
    if (harness_binary("client/scanparse", exe, sizeof exe))
        return;
    const char *extra[] = {"--workers", "2", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    char out[8192], outdir[PATH_MAX];
    snprintf(outdir, sizeof outdir, "%s/out", d.dir);
    const char *ping[] = {"ping", "--endpoint", d.endpoint, NULL};
    CHECK_INT(harness_run_built("client/scanparse", ping, out, sizeof out), 0);
    CHECK(strstr(out, "pong: scanparsed") != NULL);
    const char *status_args[] = {"status", "--endpoint", d.endpoint, NULL};
    CHECK_INT(harness_run_built("client/scanparse", status_args, out, sizeof out), 0);
    CHECK(strstr(out, "capabilities: ping status cancel fit") != NULL);
    /* the real chair scan that ships in tests/data */
    const char *fit[] = {"fit", "tests/data/pcn-partial/chair.pcd", "--template", "chair_four_legs",
                         "--endpoint", d.endpoint, "--out", outdir, "--starts", "2", NULL};
    CHECK_INT(harness_run_built("client/scanparse", fit, out, sizeof out), 0);
    const char *files[] = {"template.json", "points.ply", "boxes.obj", "boxes.ply"};
    for (int i = 0; i < 4; i++) {
        char p[PATH_MAX + 64];
        snprintf(p, sizeof p, "%s/%s", outdir, files[i]);
        struct stat sb;
        CHECK(stat(p, &sb) == 0 && sb.st_size > 0);
        CHECK(strstr(out, p) != NULL); /* listed as a `wrote:` line */
    }
    CHECK(strstr(out, "fit chair_four_legs: 1193 points") != NULL);
    /* an XYZ file written here, and parse, which this build answers unavailable */
    char xyz[PATH_MAX];
    snprintf(xyz, sizeof xyz, "%s/scan.xyz", d.dir);
    wire_scan s = {0};
    REQUIRE(wire_scan_make(&s, 200) == 0);
    FILE *f = fopen(xyz, "w");
    for (size_t i = 0; f && i < s.n; i++)
        fprintf(f, "%.9g %.9g %.9g\n", s.xyz[3 * i], s.xyz[3 * i + 1], s.xyz[3 * i + 2]);
    if (f)
        fclose(f);
    wire_scan_free(&s);
    const char *parse[] = {"parse", xyz, "--endpoint", d.endpoint, "--family", "chair", NULL};
    CHECK_INT(harness_run_built("client/scanparse", parse, out, sizeof out), 1);
    CHECK(strstr(out, "unavailable") != NULL);
    const char *bad_tmpl[] = {"fit", xyz, "--template", "no_such", "--endpoint", d.endpoint, NULL};
    CHECK_INT(harness_run_built("client/scanparse", bad_tmpl, out, sizeof out), 1);
    CHECK(strstr(out, "unknown_template") != NULL);
    const char *missing[] = {"fit", "/nonexistent/scan.ply", "--template", "chair_arms",
                             "--endpoint", d.endpoint, NULL};
    CHECK_INT(harness_run_built("client/scanparse", missing, out, sizeof out), 3);
    CHECK(strstr(out, "/nonexistent/scan.ply") != NULL);
    const char *usage[] = {"fit", xyz, NULL};
    CHECK_INT(harness_run_built("client/scanparse", usage, out, sizeof out), 2);
    const char *cmd[] = {"teleport", NULL};
    CHECK_INT(harness_run_built("client/scanparse", cmd, out, sizeof out), 2);
    CHECK_INT(harness_daemon_stop(&d), 0);
    /* nobody there now: the client retries (Lazy Pirate), then gives up with 4 */
    const char *dead[] = {"ping", "--endpoint", d.endpoint, "--timeout", "0.2", "--retries", "2",
                          NULL};
    long long t0 = harness_now_ms();
    CHECK_INT(harness_run_built("client/scanparse", dead, out, sizeof out), 4);
    CHECK(harness_now_ms() - t0 >= 600); /* three tries of 0.2 s */
    CHECK(strstr(out, "after 3 tries") != NULL);
    harness_daemon_cleanup(&d, 0);
}

TEST(daemon_reply_lost_on_a_dropped_connection_is_resent_from_the_cache)
{
    harness_daemon d;
    wire_scan s = {0};
    const char *extra[] = {"--workers", "1", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = wire_connect(&d), *watch = wire_connect(&d);
    REQUIRE(c && watch);
    REQUIRE(wire_scan_make(&s, 300) == 0);
    sp_proto_request req;
    wire_fit_request(&req, "lost-reply", &s, 0);
    sp_proto_msg m = {0};
    REQUIRE(wire_encode(&req, &m) == 0);
    sp_proto_error e = {0};
    CHECK(sp_client_send(c, m.f, m.n, 0, &e) == 0);
    /* The job finishes and its reply goes to a connection that then drops it unread. */
    long long end = harness_now_ms() + HARNESS_WAIT_MS;
    int done = 0;
    while (!done && harness_now_ms() < end) {
        sp_proto_reply *sr = wire_status(watch);
        done = sr && sr->type == SP_PROTO_T_STATUS && sr->status.done == 1;
        wire_reply_free(sr);
        if (!done)
            harness_sleep_ms(5);
    }
    CHECK(done);
    CHECK(wire_reconnect(c) == 0);
    sp_proto_reply *r = malloc(sizeof *r);
    sp_client_options o = {.timeout_ms = HARNESS_WAIT_MS, .retries = 1, .busy_retries = 0};
    CHECK_INT(sp_client_call(c, &m, req.job, &o, r, NULL, NULL, &e), 0);
    EXPECT_OK(r, SP_PROTO_T_FIT);
    wire_reply_free(r);
    sp_proto_reply *sr = wire_status(watch);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.accepted, 1);
        CHECK_INT(sr->status.cached, 1);
    }
    wire_reply_free(sr);
    sp_proto_msg_clear(&m);
    CHECK_INT(harness_daemon_stop(&d), 0);
    sp_client_destroy(&c);
    sp_client_destroy(&watch);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, 0);
}

TEST(daemon_refuses_bad_settings_and_a_missing_model_dir_at_start)
{
    char exe[PATH_MAX];
    if (harness_binary("daemon/scanparsed", exe, sizeof exe))
        return;
    const char *cases[][6] = {
        {"--workers", "-3", NULL},
        {"--no-such-setting", "1", NULL},
        {"--endpoint", "http://x", NULL},
        {"--connect", "udp://broker:5558", NULL},
        {"--queue-length", NULL},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++)
        CHECK_INT(harness_run(exe, cases[i], NULL, 0), 2);
    const char *missing[] = {"--models", "/nonexistent/models", "--check", NULL};
    CHECK_INT(harness_run(exe, missing, NULL, 0), 1);
}

TEST(daemon_lazy_pirate_retries_of_a_long_job_wait_for_it_and_compute_it_once)
{
    harness_daemon d;
    wire_scan s = {0};
    const char *extra[] = {"--workers", "1", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = wire_connect(&d), *watch = wire_connect(&d);
    REQUIRE(c && watch);
    REQUIRE(wire_scan_make(&s, 800) == 0);
    /* About half a second of work (several seconds under ASan) against a 25 ms timeout:
     * the client gives up on its first try many times over, reconnects with the same
     * routing id and resends; the daemon answers job_running and, when the job is done,
     * sends the one result to the connection the last retry came on (each retry on a new
     * connection the daemon was shown to read: a ping answered first). */
    sp_proto_request req;
    wire_fit_request(&req, "pirate", &s, 0);
    req.fit.restarts = 5;
    req.fit.max_evals = 10000000;
    sp_proto_msg m = {0};
    REQUIRE(wire_encode(&req, &m) == 0);
    sp_proto_reply *r = malloc(sizeof *r);
    sp_client_options o = {.timeout_ms = 25, .retries = 2000, .busy_retries = 0};
    sp_proto_error e = {0};
    int tries = 0;
    CHECK_INT(sp_client_call(c, &m, req.job, &o, r, NULL, &tries, &e), 0);
    if (EXPECT_OK(r, SP_PROTO_T_FIT))
        CHECK(r->fit.evaluations > 10000);
    wire_reply_free(r);
    printf("    answered after %d tries\n", tries);
    CHECK(tries >= 2);
    sp_proto_reply *sr = wire_status(watch);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.accepted, 1);   /* computed once */
        CHECK_INT(sr->status.done, 1);
        CHECK(sr->status.rejected + sr->status.cached >= 1); /* job_running, or the cache */
    }
    wire_reply_free(sr);
    sp_proto_msg_clear(&m);
    CHECK_INT(harness_daemon_stop(&d), 0);
    sp_client_destroy(&c);
    sp_client_destroy(&watch);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, 0);
}
