/* Tenants, totals and stuck loaders (issue 18), against the real daemon: jobs belong to an
 * authenticated sender (a CURVE key), never to a routing id a client chooses; a request
 * under an id in flight with another digest is refused; and the limits on whole messages,
 * pending replies, descriptors, reloads and deadlines. Raw ZeroMQ sockets stand in for
 * clients where a test must choose routing ids or leave replies unread; the daemon and
 * request helpers are tests/harness.h and tests/wire.h. */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include <zmq.h>

#include "client.h"
#include "keys.h"
#include "proto.h"
#include "test.h"
#include "harness.h"
#include "wire.h"

static long long ms_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

/* REQUIRE for the part of a test that holds a daemon: records the failure and goes to the
 * test's cleanup (done:), so that no daemon is left running. */
#define NEED(cond)                                                        \
    do {                                                                  \
        if (!(cond)) {                                                    \
            sp_test_failf(__FILE__, __LINE__, "NEED(%s)", #cond);         \
            goto done;                                                    \
        }                                                                 \
    } while (0)

/* Resident memory means little under ASan (its quarantine keeps freed blocks, its shadow
 * grows with use): the sanitizer runs print those figures and do not judge them. */
#ifdef __SANITIZE_ADDRESS__
#define RSS_JUDGED 0
#else
#define RSS_JUDGED 1
#endif

/* ------------------------------------------------------------------ raw clients */

typedef struct {
    void *ctx, *sock;
    /* how it was opened, for raw_ask_until's reopening */
    const char *endpoint, *id;
    const sp_client_curve *keys;
    int rcvhwm, rcvbuf;
    int answered; /* a message came on this connection: the daemon reads it */
} raw_t;

/* A DEALER on endpoint with the given routing id (NULL: libzmq's), with CURVE when keys
 * is not NULL. */
static int raw_open_hwm(raw_t *r, const char *endpoint, const char *id,
                        const sp_client_curve *keys, int rcvhwm, int rcvbuf);

static int raw_open(raw_t *r, const char *endpoint, const char *id, const sp_client_curve *keys)
{
    return raw_open_hwm(r, endpoint, id, keys, 0, 0);
}

/* rcvhwm, rcvbuf (0: libzmq's): a reader that stops taking messages after rcvhwm of them
 * and lets the kernel hold little more, so that the daemon sees a slow reader. */
static int raw_open_hwm(raw_t *r, const char *endpoint, const char *id,
                        const sp_client_curve *keys, int rcvhwm, int rcvbuf)
{
    *r = (raw_t){.endpoint = endpoint, .id = id, .keys = keys, .rcvhwm = rcvhwm,
                 .rcvbuf = rcvbuf};
    r->ctx = zmq_ctx_new();
    r->sock = zmq_socket(r->ctx, ZMQ_DEALER);
    int linger = 0, sndtimeo = 2000; /* a refused connection leaves nowhere to send */
    if (!r->sock || zmq_setsockopt(r->sock, ZMQ_LINGER, &linger, sizeof linger) ||
        zmq_setsockopt(r->sock, ZMQ_SNDTIMEO, &sndtimeo, sizeof sndtimeo))
        return -1;
    if ((rcvhwm && zmq_setsockopt(r->sock, ZMQ_RCVHWM, &rcvhwm, sizeof rcvhwm)) ||
        (rcvbuf && zmq_setsockopt(r->sock, ZMQ_RCVBUF, &rcvbuf, sizeof rcvbuf)))
        return -1;
    if (id && zmq_setsockopt(r->sock, ZMQ_ROUTING_ID, id, strlen(id)))
        return -1;
    if (keys && (zmq_setsockopt(r->sock, ZMQ_CURVE_SERVERKEY, keys->server_public, 40) ||
                 zmq_setsockopt(r->sock, ZMQ_CURVE_PUBLICKEY, keys->public_key, 40) ||
                 zmq_setsockopt(r->sock, ZMQ_CURVE_SECRETKEY, keys->secret_key, 40)))
        return -1;
    return zmq_connect(r->sock, endpoint);
}

static void raw_close(raw_t *r)
{
    if (r->sock)
        zmq_close(r->sock);
    if (r->ctx)
        zmq_ctx_term(r->ctx);
    r->sock = r->ctx = NULL;
}

/* Sends a request (delimiter, then its frames). */
static int raw_send(raw_t *r, const sp_proto_request *req)
{
    sp_proto_msg m = {0};
    if (wire_encode(req, &m))
        return -1;
    int rc = zmq_send(r->sock, "", 0, ZMQ_SNDMORE) < 0;
    for (int i = 0; !rc && i < m.n; i++)
        rc = zmq_send(r->sock, m.f[i].data, m.f[i].size, i + 1 < m.n ? ZMQ_SNDMORE : 0) < 0;
    sp_proto_msg_clear(&m);
    return rc ? -1 : 0;
}

/* The next reply within ms, decoded into *out (0), or -1 when none came. */
static int raw_recv(raw_t *r, int ms, sp_proto_reply *out)
{
    zmq_pollitem_t it = {r->sock, 0, ZMQ_POLLIN, 0};
    sp_proto_reply_init(out);
    if (zmq_poll(&it, 1, ms) <= 0)
        return -1;
    r->answered = 1;
    sp_proto_msg m = {0};
    int more = 1, first = 1;
    while (more) {
        zmq_msg_t part;
        zmq_msg_init(&part);
        if (zmq_msg_recv(&part, r->sock, 0) < 0) {
            zmq_msg_close(&part);
            break;
        }
        more = zmq_msg_more(&part);
        if (!(first && zmq_msg_size(&part) == 0))
            sp_proto_msg_add(&m, zmq_msg_data(&part), zmq_msg_size(&part));
        first = 0;
        zmq_msg_close(&part);
    }
    sp_proto_error e;
    int rc = sp_proto_decode_reply(m.f, m.n, out, &e);
    if (rc)
        printf("    raw reply: %s: %s\n", sp_proto_code_name(rc), e.msg);
    sp_proto_msg_clear(&m);
    return rc ? -1 : 0;
}

/* Every reply that comes within ms: how many, and how many of them answer job. */
static int raw_count(raw_t *r, int ms, const char *job, int *of_job)
{
    int n = 0;
    *of_job = 0;
    long long end = ms_now() + ms;
    for (long long left = ms; left > 0; left = end - ms_now()) {
        sp_proto_reply rep;
        if (raw_recv(r, (int)left, &rep))
            break;
        n++;
        *of_job += strcmp(rep.job, job) == 0;
        sp_proto_reply_clear(&rep);
    }
    return n;
}

/* A simple request on r until it is answered: its reply in *out. A connection that
 * presents a routing id another connection holds, or held until so recently that the
 * daemon's ROUTER has not let go of it (ROUTER_HANDOVER off), is parked by libzmq for
 * good: nothing sent on it is read, and libzmq never tries it again. So while nothing has
 * come on r, an attempt that goes unanswered opens r afresh (the same id and keys): a
 * parked connection never holds the id, and one opened after the daemon let go of the
 * old one is read. (This, and not a longer wait, is what makes a test that closes one
 * connection and opens another with its routing id deterministic.) */
static int raw_ask_until(raw_t *r, int type, const char *job, const char *target, int total_ms,
                         sp_proto_reply *out)
{
    long long end = ms_now() + total_ms;
    while (ms_now() < end) {
        sp_proto_request q;
        sp_proto_request_init(&q, type, job);
        if (target)
            snprintf(q.target, sizeof q.target, "%s", target);
        if (raw_send(r, &q))
            return -1;
        long long wait_end = ms_now() + 300;
        while (ms_now() < wait_end) {
            if (raw_recv(r, (int)(wait_end - ms_now()), out))
                break;
            if (strcmp(out->job, job) == 0)
                return 0;
            sp_proto_reply_clear(out);
        }
        if (!r->answered) {
            printf("    %s: no answer on this connection: opening another\n", job);
            raw_t again;
            raw_close(r);
            int bad = raw_open_hwm(&again, r->endpoint, r->id, r->keys, r->rcvhwm, r->rcvbuf);
            *r = again;
            if (bad)
                return -1;
        }
    }
    return -1;
}


/* ------------------------------------------------------------------ owners */

TEST(daemon_curve_tenant_taking_another_routing_id_gets_none_of_its_replies_or_jobs)
{
    curve_keys k;
    REQUIRE(curve_keys_make(&k) == 0);
    char line[128];
    snprintf(line, sizeof line, "%s robot-b\n", k.b.public_key);
    REQUIRE(harness_write_text(k.allow, line, "a") == 0); /* both tenants are allowed */
    harness_daemon d;
    const char *extra[] = {"--curve-secret-key-file", k.server_key, "--curve-allow-file", k.allow,
                           "--workers", "1", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0) {
        harness_rm_tree(k.dir);
        return;
    }
    REQUIRE(rc == 0);
    wire_scan s = {0};
    raw_t a1 = {0}, b1 = {0}, b2 = {0}, a2 = {0};
    sp_proto_reply rep;
    sp_proto_request job, c;
    int got_cancel = 0, got_job = 0, of_a = 0;
    NEED(wire_scan_make(&s, 400) == 0);
    NEED(raw_open(&a1, d.endpoint, "tenant-x", &k.a) == 0);
    NEED(raw_ask_until(&a1, SP_PROTO_T_PING, "a-ping", NULL, HARNESS_WAIT_MS, &rep) == 0);
    sp_proto_reply_clear(&rep);
    /* A's job: long enough to be in flight while B acts (canceled at the end) */
    wire_fit_request(&job, "a-job", &s, 1);
    NEED(raw_send(&a1, &job) == 0);

    /* B, another allowed key, presents A's routing id while A is connected: refused at
     * the connection (no handover), so it can neither cancel nor hear anything */
    NEED(raw_open(&b1, d.endpoint, "tenant-x", &k.b) == 0);
    CHECK(raw_ask_until(&b1, SP_PROTO_T_CANCEL, "b-cancel-1", "a-job", 1500, &rep) != 0);
    raw_close(&b1);

    /* A's connection closes; B then holds the routing id, and still owns none of A's
     * jobs: the cancel does not find it */
    raw_close(&a1);
    NEED(raw_open(&b2, d.endpoint, "tenant-x", &k.b) == 0);
    NEED(raw_ask_until(&b2, SP_PROTO_T_CANCEL, "b-cancel-2", "a-job", HARNESS_WAIT_MS, &rep) == 0);
    CHECK_INT(rep.cancel.state, SP_PROTO_CANCEL_NOT_FOUND);
    sp_proto_reply_clear(&rep);

    /* A comes back under another routing id: its key finds its job (the retry is told it
     * runs, and then A cancels it and hears of it) */
    NEED(raw_open(&a2, d.endpoint, "tenant-y", &k.a) == 0);
    NEED(raw_ask_until(&a2, SP_PROTO_T_PING, "a-ping-2", NULL, HARNESS_WAIT_MS, &rep) == 0);
    sp_proto_reply_clear(&rep);
    NEED(raw_send(&a2, &job) == 0);
    NEED(raw_recv(&a2, HARNESS_WAIT_MS, &rep) == 0);
    CHECK(rep.type == SP_PROTO_T_ERROR && rep.code == SP_PROTO_JOB_RUNNING);
    sp_proto_reply_clear(&rep);
    sp_proto_request_init(&c, SP_PROTO_T_CANCEL, "a-cancel");
    snprintf(c.target, sizeof c.target, "a-job");
    NEED(raw_send(&a2, &c) == 0);
    for (int i = 0; i < 2 && raw_recv(&a2, HARNESS_WAIT_MS, &rep) == 0; i++) {
        if (!strcmp(rep.job, "a-cancel"))
            got_cancel = rep.type == SP_PROTO_T_CANCEL && rep.cancel.state == SP_PROTO_CANCEL_RUNNING;
        if (!strcmp(rep.job, "a-job"))
            got_job = rep.type == SP_PROTO_T_ERROR && rep.code == SP_PROTO_CANCELED;
        sp_proto_reply_clear(&rep);
    }
    CHECK(got_cancel);
    CHECK(got_job);
    /* and B, holding A's old routing id all along, heard nothing of A's job */
    raw_count(&b2, 500, "a-job", &of_a);
    CHECK_INT(of_a, 0);
done:
    raw_close(&a1);
    raw_close(&b1);
    raw_close(&b2);
    raw_close(&a2);
    CHECK_INT(harness_daemon_stop(&d), 0);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
    harness_rm_tree(k.dir);
}

TEST(daemon_without_curve_a_socket_taking_a_routing_id_gets_none_of_the_others_replies)
{
    harness_daemon d;
    const char *extra[] = {"--workers", "1", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    wire_scan s = {0};
    raw_t a = {0}, b1 = {0}, b2 = {0};
    sp_proto_reply rep;
    sp_proto_request job;
    int of_job = 0;
    NEED(wire_scan_make(&s, 400) == 0);
    NEED(raw_open(&a, d.endpoint, "victim", NULL) == 0);
    NEED(raw_ask_until(&a, SP_PROTO_T_PING, "a-ping", NULL, HARNESS_WAIT_MS, &rep) == 0);
    sp_proto_reply_clear(&rep);
    wire_fit_request(&job, "short-job", &s, 1); /* runs until canceled */
    NEED(raw_send(&a, &job) == 0);
    /* while the victim is connected, its routing id is not handed over */
    NEED(raw_open(&b1, d.endpoint, "victim", NULL) == 0);
    CHECK(raw_ask_until(&b1, SP_PROTO_T_PING, "b-ping-1", NULL, 600, &rep) != 0);
    raw_close(&b1);
    /* the victim goes and a taker holds its routing id: the job's reply is not sent to it */
    raw_close(&a);
    NEED(raw_open(&b2, d.endpoint, "victim", NULL) == 0);
    NEED(raw_ask_until(&b2, SP_PROTO_T_PING, "b-ping-2", NULL, HARNESS_WAIT_MS, &rep) == 0);
    sp_proto_reply_clear(&rep);
    /* without CURVE the routing id is the owner (PROTOCOL.md section 1): the taker may
     * cancel the job, but its answer (canceled) still goes to no one but the victim's
     * closed connection */
    NEED(raw_ask_until(&b2, SP_PROTO_T_CANCEL, "b-cancel", "short-job", HARNESS_WAIT_MS, &rep) == 0);
    CHECK_INT(rep.cancel.state, SP_PROTO_CANCEL_RUNNING);
    sp_proto_reply_clear(&rep);
    long long end = ms_now() + HARNESS_WAIT_MS;
    while (!harness_log_has(&d, "short-job fit canceled after") && ms_now() < end)
        harness_sleep_ms(20);
    raw_count(&b2, 300, "short-job", &of_job);
    CHECK_INT(of_job, 0);
    CHECK(harness_log_has(&d, "reply not sent: the connection the job came on has closed"));
done:
    raw_close(&a);
    raw_close(&b1);
    raw_close(&b2);
    CHECK_INT(harness_daemon_stop(&d), 0);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
}

/* ------------------------------------------------------------------ one request, one reply */

TEST(daemon_a_different_request_under_a_job_id_in_flight_is_job_id_reused)
{
    harness_daemon d;
    const char *extra[] = {"--workers", "1", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    wire_scan s = {0};
    REQUIRE(wire_scan_make(&s, 1000) == 0);
    sp_client *c = wire_connect(&d);
    REQUIRE(c);
    sp_proto_request big;
    wire_fit_request(&big, "robot-1", &s, 1);
    REQUIRE(wire_send(c, &big) == 0);
    REQUIRE(wire_wait_queue(c, 0, 1) == 0);
    /* the same id, another request (fewer points): refused, never given the other's reply */
    sp_proto_request other;
    wire_fit_request(&other, "robot-1", &s, 1);
    other.n_points = 800;
    EXPECT_ERROR(wire_ask(c, &other), SP_PROTO_JOB_ID_REUSED, "robot-1");
    /* the same request again is a retry: told it runs */
    EXPECT_ERROR(wire_ask(c, &big), SP_PROTO_JOB_RUNNING, "robot-1");
    wire_stash st = {0};
    sp_proto_reply *cr = wire_cancel(c, &st, "cancel-1", "robot-1");
    CHECK(cr && cr->type == SP_PROTO_T_CANCEL);
    wire_reply_free(cr);
    sp_proto_reply *r = wire_await(c, &st, "robot-1");
    CHECK(r && r->type == SP_PROTO_T_ERROR && r->code == SP_PROTO_CANCELED);
    wire_reply_free(r);
    wire_stash_free(&st);
    sp_client_destroy(&c);
    CHECK_INT(harness_daemon_stop(&d), 0);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
}

/* ------------------------------------------------------------------ totals */

/* A /proc/PID/status field in KiB (VmRSS, VmHWM), or -1. */
static long proc_kib(pid_t pid, const char *field)
{
    char path[64], line[256];
    snprintf(path, sizeof path, "/proc/%d/status", (int)pid);
    FILE *f = fopen(path, "r");
    long v = -1;
    size_t n = strlen(field);
    while (f && fgets(line, sizeof line, f))
        if (strncmp(line, field, n) == 0 && line[n] == ':')
            v = strtol(line + n + 1, NULL, 10);
    if (f)
        fclose(f);
    return v;
}

TEST(daemon_a_message_of_40_frames_of_24_mib_is_refused_without_holding_it)
{
    harness_daemon d;
    const char *extra[] = {"--max-message-bytes", "16M", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = wire_connect(&d);
    raw_t big = {0};
    const size_t frame = (size_t)24 << 20, limit = (size_t)16 << 20;
    char *buf = calloc(1, frame); /* shared by every frame: zmq_send_const copies nothing */
    NEED(c && buf && wire_ping_ok(c));
    long base = proc_kib(d.pid, "VmHWM");
    NEED(base > 0);
    NEED(raw_open(&big, d.endpoint, NULL, NULL) == 0);
    const char *hdr = "{\"v\":1,\"type\":\"fit\",\"job\":\"huge\",\"template\":\"chair_four_legs\","
                      "\"points\":8}";
    NEED(zmq_send(big.sock, "", 0, ZMQ_SNDMORE) == 0);
    NEED(zmq_send(big.sock, hdr, strlen(hdr), ZMQ_SNDMORE) >= 0);
    for (int i = 0; i < 40; i++)
        NEED(zmq_send_const(big.sock, buf, frame, i + 1 < 40 ? ZMQ_SNDMORE : 0) >= 0);
    for (int i = 0; i < 15; i++)
        harness_sleep_ms(100); /* the sender's I/O thread pushes what the daemon lets it */
    raw_close(&big);
    CHECK(wire_ping_ok(c)); /* the daemon lives and serves */
    long peak = proc_kib(d.pid, "VmHWM");
    printf("    daemon peak RSS: %ld KiB before, %ld KiB after the 960 MiB message (limit %zu "
           "MiB: bound %zu MiB above)\n", base, peak, limit >> 20, 2 * (limit >> 20));
    CHECK(!RSS_JUDGED || peak - base < (long)(2 * limit / 1024));
    /* a message of frames each under the limit but over it in all is answered too_large */
    {
        sp_proto_frame f[4] = {{(void *)hdr, strlen(hdr)}, {buf, 6 << 20}, {buf, 6 << 20},
                               {buf, 6 << 20}};
        sp_proto_error e;
        NEED(sp_client_send(c, f, 4, 0, &e) == 0);
        sp_proto_reply r;
        NEED(wire_recv(c, &r, NULL) == 0);
        CHECK(r.type == SP_PROTO_T_ERROR && r.code == SP_PROTO_TOO_LARGE && !strcmp(r.job, "huge"));
        sp_proto_reply_clear(&r);
    }
done:
    raw_close(&big);
    free(buf);
    sp_client_destroy(&c);
    CHECK_INT(harness_daemon_stop(&d), 0);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
}

TEST(daemon_replies_for_a_reader_that_never_reads_are_capped_and_counted)
{
    harness_daemon d;
    const char *extra[] = {"--max-pending-reply-bytes", "16M", "--max-pending-reply-total", "32M",
                           "--max-jobs-per-peer", "300", "--queue-length", "300", "--workers",
                           "2", "--omp-threads", "1", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    const size_t n = 200000;
    const int jobs = sp_test_quick() ? 60 : 240, wave = 8;
    float *xyz = malloc(12 * n);
    sp_client *c = wire_connect(&d);
    raw_t slow = {0};
    wire_scan s = {0};
    NEED(xyz && c && wire_scan_make(&s, 4000) == 0);
    for (size_t i = 0; i < n; i++) /* the chair scan, repeated with a little jitter */
        for (int a = 0; a < 3; a++)
            xyz[3 * i + a] = s.xyz[3 * (i % s.n) + a] + 1e-4f * (float)((i * 7 + a) % 13);
    sp_proto_reply *st = wire_status(c);
    NEED(st && st->type == SP_PROTO_T_STATUS);
    wire_reply_free(st);
    long base = proc_kib(d.pid, "VmRSS");
    /* libzmq would read every reply into the client's own queue: it takes one, and its
     * kernel little more, so the replies wait on the daemon's side */
    NEED(raw_open_hwm(&slow, d.endpoint, "never-reads", NULL, 1, 64 << 10) == 0);
    int done = 0;
    for (int sent = 0; sent < jobs;) {
        for (int k = 0; k < wave && sent < jobs; k++, sent++) {
            sp_proto_request r;
            char id[32];
            snprintf(id, sizeof id, "unread-%d", sent);
            sp_proto_request_init(&r, SP_PROTO_T_FIT, id);
            strcpy(r.template_name, "chair_four_legs");
            r.xyz = xyz;
            r.n_points = n;
            r.fit.starts = 1;
            r.fit.max_evals = 200;
            r.fit.max_points = 500;
            NEED(raw_send(&slow, &r) == 0);
        }
        long long end = ms_now() + HARNESS_WAIT_MS;
        while (done < sent && ms_now() < end) {
            st = wire_status(c);
            NEED(st && st->type == SP_PROTO_T_STATUS);
            done = (int)(st->status.done + st->status.failed);
            wire_reply_free(st);
            if (done < sent)
                harness_sleep_ms(20);
        }
        NEED(done == sent);
    }
    st = wire_status(c);
    NEED(st && st->type == SP_PROTO_T_STATUS);
    long rss = proc_kib(d.pid, "VmRSS");
    printf("    %d replies of %zu points (%.1f MiB each) to a reader that never reads: %llu "
           "dropped, %.1f MiB pending; daemon RSS %ld -> %ld KiB\n", jobs, n, 8.0 * n / 1048576.0,
           (unsigned long long)st->status.replies_dropped,
           st->status.pending_reply_bytes / 1048576.0, base, rss);
    CHECK(st->status.replies_dropped >= (uint64_t)(jobs - 24));
    CHECK(st->status.pending_reply_bytes <= (uint64_t)(18 << 20));
    CHECK(!RSS_JUDGED || rss - base < 160 * 1024); /* 32 MiB of replies, the rest allocator slack */
    wire_reply_free(st);
    CHECK(harness_log_has(&d, "max_pending_reply_bytes"));
done:
    raw_close(&slow);
    sp_client_destroy(&c);
    CHECK_INT(harness_daemon_stop(&d), 0);
    wire_scan_free(&s);
    free(xyz);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
}

/* ------------------------------------------------------------------ descriptors */

TEST(daemon_ping_is_answered_within_100_ms_under_1100_idle_connections)
{
    /* The daemon starts with the soft limit many systems give (1,024): it must raise it
     * itself. This process keeps its own limit for the idle connections. */
    struct rlimit mine, low;
    REQUIRE(getrlimit(RLIMIT_NOFILE, &mine) == 0);
    if (mine.rlim_max < 4096) {
        printf("    skip: the hard limit on open files is %llu here\n",
               (unsigned long long)mine.rlim_max);
        return;
    }
    low = mine;
    low.rlim_cur = 1024;
    REQUIRE(setrlimit(RLIMIT_NOFILE, &low) == 0);
    harness_daemon d;
    const char *extra[] = {"--handshake-ms", "3000", NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    setrlimit(RLIMIT_NOFILE, &mine);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    enum { IDLE = 1100 };
    int *fds = malloc(IDLE * sizeof *fds), opened = 0;
    sp_client *c = NULL;
    NEED(fds);
    int port = atoi(strrchr(d.endpoint, ':') + 1);
    struct sockaddr_in a = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port),
                            .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
    for (; opened < IDLE; opened++) {
        fds[opened] = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
        NEED(fds[opened] >= 0);
        NEED(connect(fds[opened], (struct sockaddr *)&a, sizeof a) == 0);
    }
    harness_sleep_ms(300); /* the daemon accepts what it can */
    c = wire_connect(&d);
    NEED(c);
    sp_proto_request q;
    sp_proto_request_init(&q, SP_PROTO_T_PING, "first-ping");
    sp_proto_msg m = {0}, raw = {0};
    sp_proto_error e;
    NEED(wire_encode(&q, &m) == 0);
    sp_client_options o = {.timeout_ms = 2000, .retries = 0, .busy_retries = 0};
    sp_proto_reply rep;
    sp_proto_reply_init(&rep);
    long long t0 = ms_now();
    rc = sp_client_call(c, &m, "first-ping", &o, &rep, &raw, NULL, &e);
    long long first_ms = ms_now() - t0;
    sp_proto_reply_clear(&rep);
    sp_proto_msg_clear(&raw);
    sp_proto_msg_clear(&m);
    CHECK_INT(rc, 0); /* a new client gets in and is answered */
    long long worst = 0;
    for (int i = 0; i < 20 && rc == 0; i++) {
        t0 = ms_now();
        CHECK(wire_ping_ok(c));
        long long dt = ms_now() - t0;
        worst = dt > worst ? dt : worst;
    }
    printf("    %d idle connections: first ping (with the connect) %lld ms, then at most %lld ms\n",
           IDLE, first_ms, worst);
    CHECK(worst < 100);
    /* the idle ones never finish a handshake: dropped after handshake_ms */
    int closed = 0;
    long long end = ms_now() + 15000;
    while (closed < IDLE && ms_now() < end) {
        closed = 0;
        for (int i = 0; i < IDLE; i++) {
            char b[64];
            struct pollfd p = {.fd = fds[i], .events = POLLIN};
            /* ZMTP's greeting may come first; a closed one reads 0 */
            while (poll(&p, 1, 0) > 0 && recv(fds[i], b, sizeof b, MSG_DONTWAIT) > 0)
                ;
            ssize_t r = recv(fds[i], b, sizeof b, MSG_DONTWAIT | MSG_PEEK);
            closed += r == 0 || (r < 0 && errno != EAGAIN && errno != EWOULDBLOCK);
        }
        if (closed < IDLE)
            harness_sleep_ms(200);
    }
    printf("    after the handshake interval: %d of %d idle connections dropped\n", closed, IDLE);
    CHECK_INT(closed, IDLE);
    CHECK(harness_log_has(&d, "open files: the soft limit raised from 1024"));
done:
    for (int i = 0; i < opened; i++)
        close(fds[i]);
    free(fds);
    sp_client_destroy(&c);
    CHECK_INT(harness_daemon_stop(&d), 0);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
}

/* ------------------------------------------------------------------ reloads */

/* A model folder the test may break: templates/, clusters.db and net.weights copied from
 * models/ into dir/models. 0, or 1 when models/ has no classifier (skip). */
static int full_models_copy(const char *dir, char *out, size_t cap)
{
    if (access("models/net.weights", R_OK) || access("models/clusters.db", R_OK)) {
        printf("    skip: models/ has no net.weights or clusters.db (make models)\n");
        return 1;
    }
    char path[PATH_MAX];
    snprintf(out, cap, "%s/models", dir);
    snprintf(path, sizeof path, "%.3000s/templates", out);
    if (mkdir(out, 0700) || harness_copy_templates(path))
        return -1;
    snprintf(path, sizeof path, "%.3000s/clusters.db", out);
    if (harness_copy_file("models/clusters.db", path))
        return -1;
    snprintf(path, sizeof path, "%.3000s/net.weights", out);
    return harness_copy_file("models/net.weights", path);
}

/* SIGHUP and the reload's end (READY=1 follows RELOADING=1 either way): its status. */
static sp_proto_reply *reload_and_status(harness_daemon *d, sp_client *c)
{
    kill(d->pid, SIGHUP);
    if (harness_wait_notify(d, "RELOADING=1", HARNESS_WAIT_MS) || harness_wait_notify(d, "READY=1", HARNESS_WAIT_MS))
        return NULL;
    return wire_status(c);
}

TEST(daemon_reloads_that_would_degrade_or_hang_fail_and_sigterm_still_exits)
{
    char dir[] = "/tmp/sp-reload-XXXXXX", models[PATH_MAX], path[PATH_MAX], arg[PATH_MAX + 8];
    REQUIRE(mkdtemp(dir));
    int rc = full_models_copy(dir, models, sizeof models);
    if (rc) {
        harness_rm_tree(dir);
        CHECK(rc > 0);
        return;
    }
    harness_daemon d;
    snprintf(arg, sizeof arg, "path:%s", models);
    const char *extra[] = {"--collection", "models/collection", "--reload-timeout-s", "20", NULL};
    rc = harness_daemon_start(&d, 0, arg, extra);
    if (rc) {
        harness_rm_tree(dir);
        CHECK(rc > 0);
        return;
    }
    sp_client *c = wire_connect(&d);
    sp_proto_reply *st = NULL;
    NEED(c && wire_ping_ok(c));
    /* 1. net.weights gone: the reload would serve parse without the classifier */
    snprintf(path, sizeof path, "%.3000s/net.weights", models);
    char saved[PATH_MAX];
    snprintf(saved, sizeof saved, "%s/net.weights.saved", dir);
    NEED(rename(path, saved) == 0);
    st = reload_and_status(&d, c);
    NEED(st && st->type == SP_PROTO_T_STATUS && st->status.has_last_reload);
    CHECK(!st->status.last_reload.ok);
    CHECK(strstr(st->status.last_reload.error, "classifier") != NULL);
    CHECK_INT(st->status.models_generation, 1);
    wire_reply_free(st);
    /* 2. net.weights unreadable: a directory in its place (the tests run as root, which
     * mode 000 does not stop, so the read is made to fail this way) */
    NEED(mkdir(path, 0700) == 0);
    st = reload_and_status(&d, c);
    NEED(st && st->type == SP_PROTO_T_STATUS);
    CHECK(!st->status.last_reload.ok);
    CHECK(strstr(st->status.last_reload.error, "net.weights") != NULL);
    CHECK_INT(st->status.models_generation, 1);
    wire_reply_free(st);
    NEED(rmdir(path) == 0 && rename(saved, path) == 0);
    /* 3. a FIFO among the templates: refused at once, never read (nobody writes to it) */
    char fifo[PATH_MAX];
    snprintf(fifo, sizeof fifo, "%.3000s/templates/stuck.json", models);
    NEED(mkfifo(fifo, 0600) == 0);
    long long t0 = ms_now();
    st = reload_and_status(&d, c);
    long long fifo_ms = ms_now() - t0;
    NEED(st && st->type == SP_PROTO_T_STATUS);
    CHECK(!st->status.last_reload.ok);
    CHECK(strstr(st->status.last_reload.error, "FIFO") != NULL);
    printf("    a reload with a FIFO in templates/ failed in %lld ms: %s\n", fifo_ms,
           st->status.last_reload.error);
    wire_reply_free(st);
    st = NULL;
    CHECK(wire_ping_ok(c));
    /* 4. SIGTERM right after another SIGHUP with the FIFO still there: exits 0, in time */
    kill(d.pid, SIGHUP);
    t0 = ms_now();
    CHECK_INT(harness_daemon_stop(&d), 0);
    long long stop_ms = ms_now() - t0;
    printf("    SIGTERM after that reload: exited in %lld ms\n", stop_ms);
    CHECK(stop_ms < 10000);
done:
    wire_reply_free(st);
    sp_client_destroy(&c);
    if (!d.exited)
        CHECK_INT(harness_daemon_stop(&d), 0);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
    harness_rm_tree(dir);
}

TEST(daemon_a_reload_that_loses_the_classifier_is_taken_when_asked_for)
{
    char dir[] = "/tmp/sp-reload-XXXXXX", models[PATH_MAX], path[PATH_MAX], arg[PATH_MAX + 8];
    REQUIRE(mkdtemp(dir));
    int rc = full_models_copy(dir, models, sizeof models);
    if (rc) {
        harness_rm_tree(dir);
        CHECK(rc > 0);
        return;
    }
    harness_daemon d;
    snprintf(arg, sizeof arg, "path:%s", models);
    const char *extra[] = {"--collection", "models/collection", "--allow-degraded-reload",
                           "true", NULL};
    rc = harness_daemon_start(&d, 0, arg, extra);
    if (rc) {
        harness_rm_tree(dir);
        CHECK(rc > 0);
        return;
    }
    sp_client *c = wire_connect(&d);
    sp_proto_reply *st = NULL;
    NEED(c);
    snprintf(path, sizeof path, "%.3000s/net.weights", models);
    NEED(unlink(path) == 0);
    st = reload_and_status(&d, c);
    NEED(st && st->type == SP_PROTO_T_STATUS);
    CHECK(st->status.last_reload.ok);
    CHECK_INT(st->status.models_generation, 2);
    CHECK(harness_log_has(&d, "lacks the classifier"));
done:
    wire_reply_free(st);
    sp_client_destroy(&c);
    CHECK_INT(harness_daemon_stop(&d), 0);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
    harness_rm_tree(dir);
}

/* ------------------------------------------------------------------ deadlines */

/* 64 chairs side by side in one frame (+Y up), a box around each: far more work than a
 * second (each object is a whole parse). xyz is the caller's. */
static float *scene_of_64(const wire_scan *s, sp_proto_request *r, const char *job)
{
    float lo[3] = {1e9f, 1e9f, 1e9f}, hi[3] = {-1e9f, -1e9f, -1e9f};
    for (size_t i = 0; i < s->n; i++)
        for (int a = 0; a < 3; a++) {
            lo[a] = fminf(lo[a], s->xyz[3 * i + a]);
            hi[a] = fmaxf(hi[a], s->xyz[3 * i + a]);
        }
    float *xyz = malloc(64 * 12 * s->n);
    if (!xyz)
        return NULL;
    sp_proto_request_init(r, SP_PROTO_T_SCENE, job);
    r->n_points = 64 * s->n;
    r->xyz = xyz;
    r->n_boxes = 64;
    r->has_up = 1;
    r->up[1] = 1;
    r->scene.mesh = 0;
    for (int k = 0; k < 64; k++) {
        float off[3] = {3.0f * (float)(k % 8), 0, 3.0f * (float)(k / 8)};
        for (size_t i = 0; i < s->n; i++)
            for (int a = 0; a < 3; a++)
                xyz[3 * (k * s->n + i) + a] = s->xyz[3 * i + a] + off[a];
        for (int a = 0; a < 3; a++) {
            r->boxes[k].centre[a] = off[a] + 0.5f * (lo[a] + hi[a]);
            r->boxes[k].size[a] = hi[a] - lo[a] + 0.02f;
        }
    }
    return xyz;
}

TEST(daemon_a_scene_of_64_boxes_stops_at_its_deadline_at_cancel_and_at_sigterm)
{
    char dir[] = "/tmp/sp-scene-XXXXXX", models[PATH_MAX], arg[PATH_MAX + 8];
    REQUIRE(mkdtemp(dir));
    int rc = full_models_copy(dir, models, sizeof models);
    if (rc) {
        harness_rm_tree(dir);
        CHECK(rc > 0);
        return;
    }
    harness_daemon d;
    snprintf(arg, sizeof arg, "path:%s", models);
    const char *extra[] = {"--collection", "models/collection", "--workers", "1",
                           "--drain-timeout-s", "0.3", NULL};
    rc = harness_daemon_start(&d, 0, arg, extra);
    if (rc) {
        harness_rm_tree(dir);
        CHECK(rc > 0);
        return;
    }
    wire_scan s = {0};
    sp_client *c = wire_connect(&d);
    sp_proto_request r;
    float *xyz = NULL;
    sp_proto_reply *rep = NULL;
    wire_stash st = {0};
    NEED(c && wire_scan_make(&s, 400) == 0);
    /* 1. a deadline of 1 s: answered timeout within 1.2 s of sending */
    NEED((xyz = scene_of_64(&s, &r, "scene-deadline")) != NULL);
    r.deadline_ms = 1000;
    long long t0 = ms_now();
    NEED(wire_send(c, &r) == 0);
    rep = wire_await(c, NULL, "scene-deadline");
    long long deadline_ms = ms_now() - t0;
    CHECK(rep && rep->type == SP_PROTO_T_ERROR && rep->code == SP_PROTO_TIMEOUT);
    wire_reply_free(rep);
    rep = NULL;
    /* 2. canceled while running: its reply within 1.2 s of the cancel */
    memcpy(r.job, "scene-cancel", sizeof "scene-cancel");
    r.deadline_ms = 0;
    NEED(wire_send(c, &r) == 0);
    NEED(wire_wait_queue(c, 0, 1) == 0);
    harness_sleep_ms(300);
    t0 = ms_now();
    sp_proto_reply *cr = wire_cancel(c, &st, "cancel-scene", "scene-cancel");
    CHECK(cr && cr->type == SP_PROTO_T_CANCEL && cr->cancel.state == SP_PROTO_CANCEL_RUNNING);
    wire_reply_free(cr);
    rep = wire_await(c, &st, "scene-cancel");
    long long cancel_ms = ms_now() - t0;
    CHECK(rep && rep->type == SP_PROTO_T_ERROR && rep->code == SP_PROTO_CANCELED);
    wire_reply_free(rep);
    rep = NULL;
    /* 3. SIGTERM while one runs: the drain deadline (0.3 s) cancels it, it is answered
     * canceled, and the daemon exits 0 */
    memcpy(r.job, "scene-term", sizeof "scene-term");
    NEED(wire_send(c, &r) == 0);
    NEED(wire_wait_queue(c, 0, 1) == 0);
    t0 = ms_now();
    kill(d.pid, SIGTERM);
    rep = wire_await(c, &st, "scene-term");
    long long term_ms = ms_now() - t0;
    CHECK(rep && rep->type == SP_PROTO_T_ERROR && rep->code == SP_PROTO_CANCELED);
    CHECK(harness_daemon_wait_exit(&d, HARNESS_WAIT_MS) == 0);
    CHECK(WIFEXITED(d.status) && WEXITSTATUS(d.status) == 0);
    printf("    a scene of 64 boxes (%zu points): timeout answered %lld ms after sending with "
           "deadline_ms 1000; canceled answered %lld ms after the cancel; on SIGTERM (drain "
           "0.3 s) %lld ms after the signal\n", r.n_points, deadline_ms, cancel_ms, term_ms);
    CHECK(deadline_ms <= 1200);
    CHECK(cancel_ms <= 1200);
    CHECK(term_ms <= 1500);
done:
    wire_reply_free(rep);
    wire_stash_free(&st);
    sp_client_destroy(&c);
    if (!d.exited)
        CHECK_INT(harness_daemon_stop(&d), 0);
    free(xyz);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
    harness_rm_tree(dir);
}

/* ------------------------------------------------------------------ one reply, revocation */

TEST(daemon_a_cached_reply_is_answered_again_to_its_owner_on_either_connection)
{
    harness_daemon d;
    int rc = harness_daemon_start(&d, 0, NULL, NULL);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    wire_scan s = {0};
    raw_t a = {0}, b = {0};
    sp_proto_request job;
    sp_proto_reply rep;
    int of_job = 0;
    NEED(wire_scan_make(&s, 400) == 0);
    NEED(raw_open(&a, d.endpoint, "once", NULL) == 0);
    wire_fit_request(&job, "once-1", &s, 0);
    NEED(raw_send(&a, &job) == 0);
    NEED(raw_recv(&a, HARNESS_WAIT_MS, &rep) == 0);
    CHECK(rep.type == SP_PROTO_T_FIT && !strcmp(rep.job, "once-1"));
    sp_proto_reply_clear(&rep);
    /* asked again on the connection the reply went to: answered again from the cache,
     * once (the owner asked; a reply cache that kept quiet would leave it waiting) */
    NEED(raw_send(&a, &job) == 0);
    raw_count(&a, 800, "once-1", &of_job);
    CHECK_INT(of_job, 1);
    CHECK(harness_log_has(&d, "answered from the reply cache"));
    of_job = 0;
    /* a retry on a new connection (the reply may have been lost with the old) gets it */
    raw_close(&a);
    NEED(raw_open(&b, d.endpoint, "once", NULL) == 0);
    NEED(raw_ask_until(&b, SP_PROTO_T_PING, "once-ping", NULL, HARNESS_WAIT_MS, &rep) == 0);
    sp_proto_reply_clear(&rep);
    NEED(raw_send(&b, &job) == 0);
    raw_count(&b, 800, "once-1", &of_job);
    CHECK_INT(of_job, 1);
done:
    raw_close(&a);
    raw_close(&b);
    CHECK_INT(harness_daemon_stop(&d), 0);
    wire_scan_free(&s);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
}

TEST(daemon_a_key_taken_off_the_allow_list_is_cut_off_at_the_reload)
{
    curve_keys k;
    REQUIRE(curve_keys_make(&k) == 0);
    char line[128];
    snprintf(line, sizeof line, "%s robot-b\n", k.b.public_key);
    REQUIRE(harness_write_text(k.allow, line, "a") == 0);
    harness_daemon d;
    const char *extra[] = {"--curve-secret-key-file", k.server_key, "--curve-allow-file", k.allow,
                           NULL};
    int rc = harness_daemon_start(&d, 0, NULL, extra);
    if (rc > 0) {
        harness_rm_tree(k.dir);
        return;
    }
    REQUIRE(rc == 0);
    raw_t a = {0}, b = {0};
    sp_proto_reply rep;
    NEED(raw_open(&a, d.endpoint, "key-a", &k.a) == 0);
    NEED(raw_open(&b, d.endpoint, "key-b", &k.b) == 0);
    NEED(raw_ask_until(&a, SP_PROTO_T_PING, "a-1", NULL, HARNESS_WAIT_MS, &rep) == 0);
    sp_proto_reply_clear(&rep);
    NEED(raw_ask_until(&b, SP_PROTO_T_PING, "b-1", NULL, HARNESS_WAIT_MS, &rep) == 0);
    sp_proto_reply_clear(&rep);
    /* B's key leaves the list; SIGHUP */
    snprintf(line, sizeof line, "%s robot-a\n", k.a.public_key);
    NEED(harness_write_text(k.allow, line, "w") == 0);
    kill(d.pid, SIGHUP);
    NEED(harness_wait_notify(&d, "READY=1", HARNESS_WAIT_MS) == 0);
    /* B's open connection is served no more (nor are its reconnects: ZAP refuses them) */
    CHECK(raw_ask_until(&b, SP_PROTO_T_PING, "b-2", NULL, 1500, &rep) != 0);
    CHECK(harness_log_has(&d, "taken off the allow-list"));
    /* A goes on */
    NEED(raw_ask_until(&a, SP_PROTO_T_PING, "a-2", NULL, HARNESS_WAIT_MS, &rep) == 0);
    sp_proto_reply_clear(&rep);
done:
    raw_close(&a);
    raw_close(&b);
    CHECK_INT(harness_daemon_stop(&d), 0);
    harness_daemon_cleanup(&d, sp_test_failures() > 0);
    harness_rm_tree(k.dir);
}

/* ------------------------------------------------------------------ memory estimates */

/* The estimate the daemon makes for r: what its too_much_memory refusal says under a
 * max_job_memory of 64 KiB. 0 when it did not say. */
static size_t estimate_of(sp_client *c, const sp_proto_request *r)
{
    sp_proto_reply *rep = wire_ask(c, r);
    size_t need = 0;
    const char *p = rep && rep->type == SP_PROTO_T_ERROR && rep->code == SP_PROTO_TOO_MUCH_MEMORY
                        ? strstr(rep->message, "need about ")
                        : NULL;
    if (p)
        need = (size_t)strtoull(p + 11, NULL, 10);
    else
        printf("    no estimate: %s\n", rep ? rep->message : "no reply");
    wire_reply_free(rep);
    return need;
}

/* The peak resident memory a job adds to a fresh daemon: VmHWM after it less before. */
static long job_peak_kib(const char *models_arg, sp_proto_request *r)
{
    harness_daemon d;
    const char *extra[] = {"--collection", "models/collection", "--workers", "1", NULL};
    if (harness_daemon_start(&d, 0, models_arg, extra))
        return -1;
    sp_client *c = wire_connect(&d);
    long before = -1, after = -1;
    if (c && wire_ping_ok(c)) {
        before = proc_kib(d.pid, "VmHWM");
        sp_proto_reply *rep = wire_ask(c, r);
        if (rep && rep->type == r->type)
            after = proc_kib(d.pid, "VmHWM");
        else
            printf("    %s: %s\n", r->job, rep ? rep->message : "no reply");
        wire_reply_free(rep);
    }
    sp_client_destroy(&c);
    harness_daemon_stop(&d);
    harness_daemon_cleanup(&d, after < 0);
    return after < 0 ? -1 : after - before;
}

TEST(daemon_memory_estimates_of_fit_parse_and_scene_bound_their_measured_peaks)
{
    char dir[] = "/tmp/sp-memest-XXXXXX", models[PATH_MAX], arg[PATH_MAX + 8];
    REQUIRE(mkdtemp(dir));
    int rc = full_models_copy(dir, models, sizeof models);
    if (rc) {
        harness_rm_tree(dir);
        CHECK(rc > 0);
        return;
    }
    snprintf(arg, sizeof arg, "path:%s", models);
    wire_scan s = {0};
    REQUIRE(wire_scan_make(&s, 4000) == 0);
    const size_t n = 200000;
    float *big = malloc(12 * n), *frame = NULL;
    REQUIRE(big);
    for (size_t i = 0; i < n; i++)
        for (int a = 0; a < 3; a++)
            big[3 * i + a] = s.xyz[3 * (i % s.n) + a] + 1e-4f * (float)((i * 7 + a) % 13);
    sp_proto_request req[3];
    wire_fit_request(&req[0], "mem-fit", &s, 0);
    req[0].xyz = big;
    req[0].n_points = n;
    sp_proto_request_init(&req[1], SP_PROTO_T_PARSE, "mem-parse");
    req[1].xyz = big;
    req[1].n_points = n;
    req[1].parse.mesh = 0;
    wire_scan small = {0};
    REQUIRE(wire_scan_make(&small, 400) == 0);
    frame = scene_of_64(&small, &req[2], "mem-scene");
    REQUIRE(frame);
    req[2].n_boxes = 8; /* the first 8 chairs' boxes; the frame keeps all 64 */
    /* the estimates, from a daemon that refuses everything over 64 KiB */
    harness_daemon d;
    const char *extra[] = {"--collection", "models/collection", "--max-job-memory", "64K",
                           "--workers", "1", NULL};
    size_t est[3] = {0};
    if (harness_daemon_start(&d, 0, arg, extra) == 0) {
        sp_client *c = wire_connect(&d);
        for (int k = 0; c && k < 3; k++)
            est[k] = estimate_of(c, &req[k]);
        sp_client_destroy(&c);
        CHECK_INT(harness_daemon_stop(&d), 0);
        harness_daemon_cleanup(&d, sp_test_failures() > 0);
    }
    for (int k = 0; k < 3; k++) {
        long peak = job_peak_kib(arg, &req[k]);
        printf("    %-9s %zu points: estimate %.1f MiB, measured peak %.1f MiB above the idle "
               "daemon (%.2fx)\n", req[k].job, req[k].n_points, est[k] / 1048576.0,
               peak / 1024.0, peak > 0 ? est[k] / (1024.0 * (double)peak) : 0.0);
        CHECK(peak >= 0);
        CHECK(est[k] > 0);
        if (!RSS_JUDGED)
            continue;
        CHECK((double)est[k] >= 1024.0 * (double)peak);        /* an upper bound */
        CHECK((double)est[k] <= 4.0 * 1024.0 * (double)peak + (16 << 20)); /* and not a guess */
    }
    free(big);
    free(frame);
    wire_scan_free(&s);
    wire_scan_free(&small);
    harness_rm_tree(dir);
}
