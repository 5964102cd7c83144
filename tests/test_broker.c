/* Scaling out: scanparse-broker serves one front endpoint from two daemons (started with
 * the harness, as the daemon tests start theirs). Each test starts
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

/* Asks status through the front until every daemon has answered one (each names its pid):
 * then all of them are connected to the broker. */
static int wait_all_behind(sp_client *front, const harness_daemon *d, int n)
{
    int seen[8] = {0}, left = n;
    long long end = harness_now_ms() + HARNESS_WAIT_MS;
    while (left > 0 && harness_now_ms() < end) {
        sp_proto_reply *r = wire_status(front);
        if (!r || r->type != SP_PROTO_T_STATUS) {
            wire_reply_free(r);
            return -1;
        }
        for (int i = 0; i < n; i++)
            if (!seen[i] && r->status.pid == (long)d[i].pid) {
                seen[i] = 1;
                left--;
            }
        wire_reply_free(r);
    }
    return left == 0 ? 0 : -1;
}

TEST(broker_serves_one_front_endpoint_from_two_daemons)
{
    harness_daemon b, d[2];
    wire_scan s = {0};
    sp_client *front = NULL, *direct[2] = {NULL, NULL};
    wire_stash st = {0};
    char backend[64];
    int started = 0, answered = 0;
    memset(d, 0, sizeof d);
    int rc = harness_broker_start(&b, backend, sizeof backend);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    /* Each daemon also binds its own endpoint, so the test can ask it how much it did. */
    const char *extra[] = {"--workers", "1", "--connect", backend, NULL};
    for (; started < 2; started++)
        if (harness_daemon_start(&d[started], 0, NULL, extra))
            break;
    if (started < 2 || wire_scan_make(&s, 300))
        goto out;
    front = sp_client_new(b.endpoint, NULL);
    direct[0] = wire_connect(&d[0]);
    direct[1] = wire_connect(&d[1]);
    if (!front || !direct[0] || !direct[1])
        goto out;
    CHECK(wire_ping_ok(front));
    if (wait_all_behind(front, d, 2)) {
        sp_test_failf(__FILE__, __LINE__, "both daemons never answered through the broker");
        goto out;
    }
    /* Eight jobs at once: the broker deals them out in turn, so both daemons get some. */
    enum { JOBS = 8 };
    char ids[JOBS][24];
    for (int k = 0; k < JOBS; k++) {
        sp_proto_request req;
        snprintf(ids[k], sizeof ids[k], "spread-%d", k);
        wire_fit_request(&req, ids[k], &s, 0);
        CHECK(wire_send(front, &req) == 0);
    }
    for (int k = 0; k < JOBS; k++) {
        sp_proto_reply *r = wire_await(front, &st, ids[k]);
        if (EXPECT_OK(r, SP_PROTO_T_FIT))
            answered++;
        wire_reply_free(r);
    }
    CHECK_INT(answered, JOBS);
    uint64_t done[2] = {0, 0};
    for (int i = 0; i < 2; i++) {
        sp_proto_reply *r = wire_status(direct[i]);
        if (EXPECT_OK(r, SP_PROTO_T_STATUS))
            done[i] = r->status.done;
        wire_reply_free(r);
    }
    printf("    jobs done behind the broker: %llu and %llu\n", (unsigned long long)done[0],
           (unsigned long long)done[1]);
    CHECK(done[0] > 0 && done[1] > 0);
    CHECK_INT((int)(done[0] + done[1]), JOBS);
    for (int i = 0; i < 2; i++)
        CHECK_INT(harness_daemon_stop(&d[i]), 0);
    kill(b.pid, SIGTERM);
    CHECK(harness_daemon_wait_exit(&b, HARNESS_WAIT_MS) == 0 && WIFEXITED(b.status) && WEXITSTATUS(b.status) == 0);
out:
    CHECK_INT(started, 2);
    wire_stash_free(&st);
    sp_client_destroy(&front);
    sp_client_destroy(&direct[0]);
    sp_client_destroy(&direct[1]);
    wire_scan_free(&s);
    for (int i = 0; i < started; i++)
        harness_daemon_cleanup(&d[i], sp_test_failures() > 0);
    harness_daemon_cleanup(&b, sp_test_failures() > 0);
}
