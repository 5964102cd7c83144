/* The daemon's signals: SIGHUP reloads the models with jobs in flight (and keeps the old
 * set on a broken folder), SIGTERM drains what is in flight and exits 0, and the drain
 * deadline cancels what would not finish. Each test starts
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

TEST(daemon_sighup_with_jobs_in_flight_swaps_models_and_drops_nothing)
{
    harness_daemon d;
    wire_scan s = {0};
    const char *extra[] = {"--workers", "1", "--queue-length", "4", NULL};
    int rc = harness_daemon_start(&d, 0, "copy", extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = wire_connect(&d);
    REQUIRE(c);
    REQUIRE(wire_scan_make(&s, 400) == 0);
    char v1[40] = "";
    sp_proto_reply *sr = wire_status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS))
        snprintf(v1, sizeof v1, "%s", sr->status.models_version);
    wire_reply_free(sr);
    sp_proto_request a, b, x;
    wire_fit_request(&a, "hup-holder", &s, 1);
    wire_fit_request(&b, "hup-queued-1", &s, 0);
    wire_fit_request(&x, "hup-queued-2", &s, 0);
    CHECK(wire_send(c, &a) == 0);
    CHECK(wire_send(c, &b) == 0);
    CHECK(wire_send(c, &x) == 0);
    CHECK(wire_wait_queue(c, 2, 1) == 0);
    /* A new model set: the same templates, one file changed (and so the version). */
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%.3000s/families.json", d.models);
    CHECK(harness_write_text(path, "\n", "a") == 0);
    kill(d.pid, SIGHUP);
    CHECK(harness_wait_notify(&d, "RELOADING=1", HARNESS_WAIT_MS) == 0);
    CHECK(harness_wait_notify(&d, "READY=1", HARNESS_WAIT_MS) == 0);
    sr = wire_status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.models_generation, 2);
        CHECK(strcmp(sr->status.models_version, v1) != 0);
        CHECK_INT(sr->status.has_last_reload, 1);
        CHECK_INT(sr->status.last_reload.ok, 1);
        CHECK_INT(sr->status.running, 1); /* the jobs were in flight through the reload */
        CHECK_INT(sr->status.queued, 2);
    }
    wire_reply_free(sr);
    wire_stash st = {0};
    wire_reply_free(wire_cancel(c, &st, "hup-cancel", "hup-holder"));
    EXPECT_ERROR(wire_await(c, &st, "hup-holder"), SP_PROTO_CANCELED, "hup-holder");
    /* Jobs admitted before the reload finish on the set they were admitted under. */
    const char *queued[2] = {"hup-queued-1", "hup-queued-2"};
    for (int i = 0; i < 2; i++) {
        sp_proto_reply *r = wire_await(c, &st, queued[i]);
        if (EXPECT_OK(r, SP_PROTO_T_FIT)) {
            CHECK_INT(r->fit.models.generation, 1);
            CHECK(strcmp(r->fit.models.version, v1) == 0);
        }
        wire_reply_free(r);
    }
    sp_proto_request after;
    wire_fit_request(&after, "hup-after", &s, 0);
    CHECK(wire_send(c, &after) == 0);
    sp_proto_reply *r = wire_await(c, &st, "hup-after");
    if (EXPECT_OK(r, SP_PROTO_T_FIT))
        CHECK_INT(r->fit.models.generation, 2);
    wire_reply_free(r);
    sr = wire_status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS))
        CHECK_INT(sr->status.failed, 0);
    wire_reply_free(sr);
    wire_stash_free(&st);
    CHECK_INT(harness_daemon_stop(&d), 0);
    sp_client_destroy(&c);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, 0);
}

TEST(daemon_sighup_with_a_broken_model_dir_keeps_the_old_set_serving)
{
    harness_daemon d;
    wire_scan s = {0};
    const char *extra[] = {"--workers", "1", NULL};
    int rc = harness_daemon_start(&d, 0, "copy", extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = wire_connect(&d);
    REQUIRE(c);
    REQUIRE(wire_scan_make(&s, 300) == 0);
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%.3000s/chair_four_legs.json", d.models);
    CHECK(harness_write_text(path, "{ \"name\": \"chair_four_legs\", broken", "w") == 0);
    kill(d.pid, SIGHUP);
    CHECK(harness_wait_notify(&d, "RELOADING=1", HARNESS_WAIT_MS) == 0);
    CHECK(harness_wait_notify(&d, "READY=1", HARNESS_WAIT_MS) == 0);
    sp_proto_reply *sr = wire_status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.models_generation, 1);
        CHECK_INT(sr->status.has_last_reload, 1);
        CHECK_INT(sr->status.last_reload.ok, 0);
        CHECK(strstr(sr->status.last_reload.error, "chair_four_legs.json") != NULL);
    }
    wire_reply_free(sr);
    /* the broken template still fits: from the old set */
    sp_proto_request req;
    wire_fit_request(&req, "broken-still-fits", &s, 0);
    sp_proto_reply *r = wire_ask(c, &req);
    if (EXPECT_OK(r, SP_PROTO_T_FIT))
        CHECK_INT(r->fit.models.generation, 1);
    wire_reply_free(r);
    /* and once the folder is mended, the next reload takes it */
    char good[PATH_MAX];
    snprintf(good, sizeof good, "models/templates/chair_four_legs.json");
    CHECK(harness_copy_file(good, path) == 0);
    kill(d.pid, SIGHUP);
    CHECK(harness_wait_notify(&d, "RELOADING=1", HARNESS_WAIT_MS) == 0);
    CHECK(harness_wait_notify(&d, "READY=1", HARNESS_WAIT_MS) == 0);
    sr = wire_status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.models_generation, 2);
        CHECK_INT(sr->status.last_reload.ok, 1);
    }
    wire_reply_free(sr);
    CHECK_INT(harness_daemon_stop(&d), 0);
    FILE *f = fopen(d.log, "r");
    char line[1024];
    int logged = 0;
    while (f && fgets(line, sizeof line, f))
        logged |= strstr(line, "reload of") && strstr(line, "failed") &&
                  strstr(line, "chair_four_legs.json");
    if (f)
        fclose(f);
    CHECK(logged);
    sp_client_destroy(&c);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, 0);
}

TEST(daemon_sigterm_with_jobs_in_flight_answers_them_all_and_exits_0)
{
    harness_daemon d;
    wire_scan s = {0};
    const char *extra[] = {"--workers", "1", "--queue-length", "4", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = wire_connect(&d);
    REQUIRE(c);
    REQUIRE(wire_scan_make(&s, 400) == 0);
    sp_proto_request a, b, x, late;
    wire_fit_request(&a, "term-holder", &s, 1);
    wire_fit_request(&b, "term-1", &s, 0);
    wire_fit_request(&x, "term-2", &s, 0);
    wire_fit_request(&late, "term-late", &s, 0);
    CHECK(wire_send(c, &a) == 0);
    CHECK(wire_send(c, &b) == 0);
    CHECK(wire_send(c, &x) == 0);
    CHECK(wire_wait_queue(c, 2, 1) == 0);
    kill(d.pid, SIGTERM);
    CHECK(harness_wait_notify(&d, "STOPPING=1", HARNESS_WAIT_MS) == 0);
    /* Draining: new jobs are refused, ping and status still answer. */
    wire_stash st = {0};
    wire_send(c, &late);
    EXPECT_ERROR(wire_await(c, &st, "term-late"), SP_PROTO_SHUTTING_DOWN, "term-late");
    CHECK(wire_ping_ok(c));
    sp_proto_reply *sr = wire_status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.draining, 1);
        CHECK_INT(sr->status.running + sr->status.queued, 3);
    }
    wire_reply_free(sr);
    CHECK(!harness_exited(&d));
    wire_reply_free(wire_cancel(c, &st, "term-cancel", "term-holder"));
    EXPECT_ERROR(wire_await(c, &st, "term-holder"), SP_PROTO_CANCELED, "term-holder");
    const char *jobs[2] = {"term-1", "term-2"};
    for (int i = 0; i < 2; i++) {
        sp_proto_reply *r = wire_await(c, &st, jobs[i]);
        EXPECT_OK(r, SP_PROTO_T_FIT);
        wire_reply_free(r);
    }
    wire_stash_free(&st);
    CHECK(harness_daemon_wait_exit(&d, HARNESS_WAIT_MS) == 0);
    CHECK(WIFEXITED(d.status) && WEXITSTATUS(d.status) == 0);
    sp_client_destroy(&c);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, 0);
}

TEST(daemon_drain_deadline_cancels_what_would_not_finish_and_exits_0)
{
    harness_daemon d;
    wire_scan s = {0};
    const char *extra[] = {"--workers", "1", "--queue-length", "4", "--drain-timeout-s", "0.3",
                           NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = wire_connect(&d);
    REQUIRE(c);
    REQUIRE(wire_scan_make(&s, 400) == 0);
    sp_proto_request a, b;
    wire_fit_request(&a, "deadline-holder", &s, 1);
    wire_fit_request(&b, "deadline-queued", &s, 1);
    CHECK(wire_send(c, &a) == 0);
    CHECK(wire_send(c, &b) == 0);
    CHECK(wire_wait_queue(c, 1, 1) == 0);
    kill(d.pid, SIGTERM);
    wire_stash st = {0};
    sp_proto_reply *r = wire_await(c, &st, "deadline-holder");
    if (r && r->type == SP_PROTO_T_ERROR)
        CHECK(strstr(r->message, "drain deadline") != NULL);
    EXPECT_ERROR(r, SP_PROTO_CANCELED, "deadline-holder");
    EXPECT_ERROR(wire_await(c, &st, "deadline-queued"), SP_PROTO_CANCELED, "deadline-queued");
    wire_stash_free(&st);
    CHECK(harness_daemon_wait_exit(&d, HARNESS_WAIT_MS) == 0);
    CHECK(WIFEXITED(d.status) && WEXITSTATUS(d.status) == 0);
    sp_client_destroy(&c);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, 0);
}

/* Runs the client binary; returns its exit status, with stdout+stderr in out. */
