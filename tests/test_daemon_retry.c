/* A Lazy Pirate retry after a timeout, against the real daemon, at the moment the daemon
 * cannot yet serve the retry's new connection.
 *
 * The daemon's ROUTER (ROUTER_HANDOVER off) leaves a connection unread for good when it
 * presents a routing id whose previous connection the daemon's loop has not let go of yet
 * (proto/client.c, "a served reconnect"). In the wild that is a race under load; here it is
 * forced: the test stops the daemon's loop thread (the main thread: daemon/server.c runs
 * the loop there) with ptrace while libzmq's I/O thread goes on accepting and handshaking,
 * so the old connection's release cannot happen while the retry's first new connection
 * comes in. The first try times out (nothing is read while the loop is stopped), the
 * retry's first connection goes unserved, and the loop is let go on again only then.
 * sp_client_call must still return the job's reply, computed once, sent once.
 *
 * The one guess: that the daemon's I/O thread handshakes the retry's first connection
 * within its 100 ms probe (milliseconds on loopback). Had it not, that connection would be
 * served after all and the test would pass for a reason other than the one it is about;
 * it says which it saw. Without ptrace (not permitted here) the test says so and skips. */
#include <errno.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ptrace.h>
#include <sys/types.h>
#include <sys/wait.h>

#include "client.h"
#include "harness.h"
#include "proto.h"
#include "test.h"
#include "wire.h"

/* The tracer: only the thread that attached may let the tracee go, so one thread does it
 * all. */
typedef struct {
    pid_t pid;
    atomic_int state;     /* 0 starting, 1 loop stopped, 2 resumed, -1 could not stop */
    atomic_int timeouts;  /* SP_CLIENT_EV_TIMEOUT events heard */
    atomic_int unserved;  /* SP_CLIENT_EV_UNSERVED events heard */
    atomic_int done;      /* the call returned: resume whatever happened */
    char why[128];
} stopper;

static void *stopper_main(void *arg)
{
    stopper *s = arg;
    if (ptrace(PTRACE_SEIZE, s->pid, NULL, NULL) != 0) {
        snprintf(s->why, sizeof s->why, "PTRACE_SEIZE: %s", strerror(errno));
        atomic_store(&s->state, -1);
        return NULL;
    }
    int st = 0;
    if (ptrace(PTRACE_INTERRUPT, s->pid, NULL, NULL) != 0 ||
        waitpid(s->pid, &st, 0) != s->pid || !WIFSTOPPED(st)) {
        snprintf(s->why, sizeof s->why, "PTRACE_INTERRUPT: %s", strerror(errno));
        ptrace(PTRACE_DETACH, s->pid, NULL, NULL);
        atomic_store(&s->state, -1);
        return NULL;
    }
    atomic_store(&s->state, 1);
    /* Resume once the retry's first connection went unserved; or, for a client that does
     * not probe (the old sp_client_call, to see this test fail), 500 ms after the first
     * timeout, time enough for its blind retry to be handshaken; never later than
     * HARNESS_WAIT_MS. */
    long long end = harness_now_ms() + HARNESS_WAIT_MS, timed_out_at = 0;
    while (!atomic_load(&s->done) && !atomic_load(&s->unserved) && harness_now_ms() < end) {
        if (!timed_out_at && atomic_load(&s->timeouts))
            timed_out_at = harness_now_ms();
        if (timed_out_at && harness_now_ms() - timed_out_at >= 500)
            break;
        harness_sleep_ms(2);
    }
    ptrace(PTRACE_DETACH, s->pid, NULL, NULL);
    atomic_store(&s->state, 2);
    return NULL;
}

static void heard(void *arg, int event, const char *job, int tries)
{
    (void)job;
    (void)tries;
    stopper *s = arg;
    if (event == SP_CLIENT_EV_TIMEOUT)
        atomic_fetch_add(&s->timeouts, 1);
    else if (event == SP_CLIENT_EV_UNSERVED)
        atomic_fetch_add(&s->unserved, 1);
}

TEST(daemon_a_retry_after_a_timeout_is_answered_though_its_new_connection_is_parked)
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
    REQUIRE(wire_ping_ok(c));     /* c's first connection holds its routing id */
    REQUIRE(wire_ping_ok(watch));
    REQUIRE(wire_scan_make(&s, 300) == 0);
    sp_proto_request req;
    wire_fit_request(&req, "parked-retry", &s, 0);
    sp_proto_msg m = {0};
    REQUIRE(wire_encode(&req, &m) == 0);

    stopper st = {.pid = d.pid};
    pthread_t th;
    REQUIRE(pthread_create(&th, NULL, stopper_main, &st) == 0);
    while (atomic_load(&st.state) == 0)
        harness_sleep_ms(1);
    if (atomic_load(&st.state) < 0) {
        pthread_join(th, NULL);
        printf("    skip: cannot stop the daemon's loop thread (%s)\n", st.why);
        goto done;
    }
    sp_client_options o = {.timeout_ms = 2000, .retries = 1, .busy_retries = 0,
                           .progress = heard, .progress_arg = &st};
    sp_proto_reply r;
    sp_proto_msg raw = {0};
    sp_proto_error e = {0};
    int tries = 0;
    rc = sp_client_call(c, &m, req.job, &o, &r, &raw, &tries, &e);
    atomic_store(&st.done, 1);
    pthread_join(th, NULL);
    if (rc)
        printf("    call: %s\n", e.msg);
    CHECK_INT(rc, 0);
    if (rc == 0) {
        CHECK_INT(r.type, SP_PROTO_T_FIT);
        CHECK(strcmp(r.job, req.job) == 0);
        sp_proto_reply_clear(&r);
    }
    sp_proto_msg_clear(&raw);
    CHECK_INT(tries, 2);                       /* the first try and one retry */
    CHECK_INT(atomic_load(&st.timeouts), 1);   /* the first try timed out (loop stopped) */
    /* The retry's first connection got no answer to its probe within 100 ms: the loop was
     * stopped all that time (it is let go only on this event). */
    CHECK(atomic_load(&st.unserved) >= 1);
    printf("    retry sent on the connection after %d unserved one%s\n",
           atomic_load(&st.unserved), atomic_load(&st.unserved) == 1 ? "" : "s");
    /* Computed once: the first try's copy (read once the loop ran again, its reply kept
     * in the cache when its connection had gone) or the retry's, never both ... */
    sp_proto_reply *sr = wire_status(watch);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.accepted, 1);
        CHECK_INT(sr->status.done, 1);
    }
    wire_reply_free(sr);
    /* ... and sent once to this client: nothing more comes for the job. */
    sp_proto_msg more = {0};
    int late = 0;
    while (sp_client_recv(c, 300, &more, &e) == 0) {
        char job[SP_PROTO_JOB_MAX + 1];
        int type;
        late += more.n >= 1 && !sp_proto_peek_reply(&more.f[0], job, &type) &&
                !strcmp(job, req.job);
        sp_proto_msg_clear(&more);
    }
    CHECK_INT(late, 0);
done:
    sp_proto_msg_clear(&m);
    CHECK_INT(harness_daemon_stop(&d), 0);
    sp_client_destroy(&c);
    sp_client_destroy(&watch);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
}
