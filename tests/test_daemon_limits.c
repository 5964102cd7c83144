/* The daemon's per-job limits: deadlines (the request's and the default) stop running and
 * queued jobs with timeout, and a job whose memory estimate is over the limit is refused. Each test starts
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

TEST(daemon_deadline_stops_running_and_queued_jobs_with_timeout)
{
    harness_daemon d;
    wire_scan s = {0};
    /* The daemon's default deadline is long; the jobs ask for short ones themselves. */
    const char *extra[] = {"--workers", "1", "--omp-threads", "1", "--job-deadline-s", "120",
                           "--max-deadline-s", "600", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = wire_connect(&d), *c2 = wire_connect(&d);
    REQUIRE(c && c2);
    REQUIRE(wire_scan_make(&s, 600) == 0);
    /* A holder (~70 s of work) that asks for 400 ms, and a job queued behind it that asks
     * for 150 ms: the queued one times out before it starts, the holder while it runs. */
    sp_proto_request hold, queued;
    wire_fit_request(&hold, "dl-holder", &s, 1);
    hold.deadline_ms = 400;
    wire_fit_request(&queued, "dl-queued", &s, 0);
    queued.deadline_ms = 150;
    long long t0 = harness_now_ms();
    CHECK(wire_send(c, &hold) == 0);
    CHECK(wire_wait_queue(c2, 0, 1) == 0);
    CHECK(wire_send(c, &queued) == 0);
    wire_stash st = {0};
    sp_proto_reply *q = wire_await(c, &st, "dl-queued");
    if (q && q->type == SP_PROTO_T_ERROR)
        CHECK(strstr(q->message, "still queued") != NULL);
    EXPECT_ERROR(q, SP_PROTO_TIMEOUT, "dl-queued");
    sp_proto_reply *h = wire_await(c, &st, "dl-holder");
    if (h && h->type == SP_PROTO_T_ERROR)
        CHECK(strstr(h->message, "running") != NULL);
    EXPECT_ERROR(h, SP_PROTO_TIMEOUT, "dl-holder");
    long long took = harness_now_ms() - t0;
    printf("    the 400 ms holder was answered timeout after %lld ms (70 s of work)\n", took);
    CHECK(took < 30000); /* stopped long before its work was done */
    /* A deadline over the daemon's maximum is refused before anything runs. */
    sp_proto_request over;
    wire_fit_request(&over, "dl-over", &s, 0);
    over.deadline_ms = 700000;
    EXPECT_ERROR(wire_ask(c, &over), SP_PROTO_BAD_FIELD, "dl-over");
    /* The worker is free again: a job with a generous deadline is served, and a timed-out
     * id may be sent again (timeouts are not cached). */
    sp_proto_request again;
    wire_fit_request(&again, "dl-queued", &s, 0);
    again.deadline_ms = 600000;
    sp_proto_reply *ok = wire_ask(c, &again);
    EXPECT_OK(ok, SP_PROTO_T_FIT);
    wire_reply_free(ok);
    CHECK(wire_ping_ok(c2));
    sp_proto_reply *sr = wire_status(c2);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.timed_out, 2);
        CHECK_NEAR(sr->status.job_deadline_s, 120, 0);
        CHECK_NEAR(sr->status.max_deadline_s, 600, 0);
        CHECK_INT(sr->status.queued, 0);
        CHECK_INT(sr->status.running, 0);
    }
    wire_reply_free(sr);
    wire_stash_free(&st);
    CHECK_INT(harness_daemon_stop(&d), 0);
    sp_client_destroy(&c);
    sp_client_destroy(&c2);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
}

TEST(daemon_default_deadline_applies_when_the_request_sets_none)
{
    harness_daemon d;
    wire_scan s = {0};
    const char *extra[] = {"--workers", "1", "--job-deadline-s", "0.3", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = wire_connect(&d);
    REQUIRE(c);
    REQUIRE(wire_scan_make(&s, 400) == 0);
    sp_proto_request hold;
    wire_fit_request(&hold, "dd-holder", &s, 1);
    EXPECT_ERROR(wire_ask(c, &hold), SP_PROTO_TIMEOUT, "dd-holder");
    CHECK(wire_ping_ok(c));
    CHECK_INT(harness_daemon_stop(&d), 0);
    sp_client_destroy(&c);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
}

TEST(daemon_refuses_a_job_whose_memory_estimate_is_over_the_limit)
{
    harness_daemon d;
    wire_scan s = {0}, big = {0};
    const char *extra[] = {"--workers", "1", "--max-job-memory", "2M", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = wire_connect(&d);
    REQUIRE(c);
    REQUIRE(wire_scan_make(&s, 400) == 0);
    REQUIRE(wire_scan_make(&big, 40000) == 0);
    sp_proto_request r;
    wire_fit_request(&r, "mem-big", &big, 0);
    sp_proto_reply *x = wire_ask(c, &r);
    if (x && x->type == SP_PROTO_T_ERROR) {
        printf("    %zu points: %s\n", big.n, x->message);
        CHECK(strstr(x->message, "max_job_memory") != NULL);
    }
    EXPECT_ERROR(x, SP_PROTO_TOO_MUCH_MEMORY, "mem-big");
    wire_fit_request(&r, "mem-small", &s, 0);
    sp_proto_reply *ok = wire_ask(c, &r);
    EXPECT_OK(ok, SP_PROTO_T_FIT);
    wire_reply_free(ok);
    sp_proto_reply *sr = wire_status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS))
        CHECK_INT(sr->status.max_job_memory, (size_t)2 << 20);
    wire_reply_free(sr);
    CHECK_INT(harness_daemon_stop(&d), 0);
    sp_client_destroy(&c);
    wire_scan_free(&s);
    wire_scan_free(&big);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
}
