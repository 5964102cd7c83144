/* Tenants, totals and stuck loaders (issue 18), against the real daemon: jobs belong to an
 * authenticated sender (a CURVE key), never to a routing id a client chooses; a request
 * under an id in flight with another digest is refused; and the limits on whole messages,
 * pending replies, descriptors, reloads and deadlines. Raw ZeroMQ sockets stand in for
 * clients where a test must choose routing ids or leave replies unread; the daemon
 * helpers are tests/test_daemon.c's (test_daemon.h). */
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>
#include <zmq.h>

#include "client.h"
#include "keys.h"
#include "proto.h"
#include "test.h"
#include "test_daemon.h"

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

/* ------------------------------------------------------------------ raw clients */

typedef struct {
    void *ctx, *sock;
} raw_t;

/* A DEALER on endpoint with the given routing id (NULL: libzmq's), with CURVE when keys
 * is not NULL. */
static int raw_open(raw_t *r, const char *endpoint, const char *id, const sp_client_curve *keys)
{
    r->ctx = zmq_ctx_new();
    r->sock = zmq_socket(r->ctx, ZMQ_DEALER);
    int linger = 0;
    if (!r->sock || zmq_setsockopt(r->sock, ZMQ_LINGER, &linger, sizeof linger))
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
    if (encode(req, &m))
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

/* A simple request on r until it is answered (the connection may be refused and retried
 * by libzmq while another one holds the routing id): its reply in *out. */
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
    REQUIRE(write_text(k.allow, line, "a") == 0); /* both tenants are allowed */
    daemon_t d;
    const char *extra[] = {"--curve-secret-key-file", k.server_key, "--curve-allow-file", k.allow,
                           "--workers", "1", NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0) {
        rm_tree(k.dir);
        return;
    }
    REQUIRE(rc == 0);
    scan_t s = {0};
    raw_t a1 = {0}, b1 = {0}, b2 = {0}, a2 = {0};
    sp_proto_reply rep;
    sp_proto_request job, c;
    int got_cancel = 0, got_job = 0, of_a = 0;
    NEED(scan_make(&s, 400) == 0);
    NEED(raw_open(&a1, d.endpoint, "tenant-x", &k.a) == 0);
    NEED(raw_ask_until(&a1, SP_PROTO_T_PING, "a-ping", NULL, WAIT_MS, &rep) == 0);
    sp_proto_reply_clear(&rep);
    /* A's job: long enough to be in flight while B acts (canceled at the end) */
    fit_request(&job, "a-job", &s, 1);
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
    NEED(raw_ask_until(&b2, SP_PROTO_T_CANCEL, "b-cancel-2", "a-job", WAIT_MS, &rep) == 0);
    CHECK_INT(rep.cancel.state, SP_PROTO_CANCEL_NOT_FOUND);
    sp_proto_reply_clear(&rep);

    /* A comes back under another routing id: its key finds its job (the retry is told it
     * runs, and then A cancels it and hears of it) */
    NEED(raw_open(&a2, d.endpoint, "tenant-y", &k.a) == 0);
    NEED(raw_ask_until(&a2, SP_PROTO_T_PING, "a-ping-2", NULL, WAIT_MS, &rep) == 0);
    sp_proto_reply_clear(&rep);
    NEED(raw_send(&a2, &job) == 0);
    NEED(raw_recv(&a2, WAIT_MS, &rep) == 0);
    CHECK(rep.type == SP_PROTO_T_ERROR && rep.code == SP_PROTO_JOB_RUNNING);
    sp_proto_reply_clear(&rep);
    sp_proto_request_init(&c, SP_PROTO_T_CANCEL, "a-cancel");
    snprintf(c.target, sizeof c.target, "a-job");
    NEED(raw_send(&a2, &c) == 0);
    for (int i = 0; i < 2 && raw_recv(&a2, WAIT_MS, &rep) == 0; i++) {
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
    CHECK_INT(daemon_stop(&d), 0);
    scan_free(&s);
    daemon_cleanup(&d, sp_test_failures() > 0);
    rm_tree(k.dir);
}

TEST(daemon_without_curve_a_socket_taking_a_routing_id_gets_none_of_the_others_replies)
{
    daemon_t d;
    const char *extra[] = {"--workers", "1", NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    scan_t s = {0};
    raw_t a = {0}, b1 = {0}, b2 = {0};
    sp_proto_reply rep;
    sp_proto_request job;
    int of_job = 0;
    NEED(scan_make(&s, 400) == 0);
    NEED(raw_open(&a, d.endpoint, "victim", NULL) == 0);
    NEED(raw_ask_until(&a, SP_PROTO_T_PING, "a-ping", NULL, WAIT_MS, &rep) == 0);
    sp_proto_reply_clear(&rep);
    fit_request(&job, "short-job", &s, 1); /* runs until canceled */
    NEED(raw_send(&a, &job) == 0);
    /* while the victim is connected, its routing id is not handed over */
    NEED(raw_open(&b1, d.endpoint, "victim", NULL) == 0);
    CHECK(raw_ask_until(&b1, SP_PROTO_T_PING, "b-ping-1", NULL, 600, &rep) != 0);
    raw_close(&b1);
    /* the victim goes and a taker holds its routing id: the job's reply is not sent to it */
    raw_close(&a);
    NEED(raw_open(&b2, d.endpoint, "victim", NULL) == 0);
    NEED(raw_ask_until(&b2, SP_PROTO_T_PING, "b-ping-2", NULL, WAIT_MS, &rep) == 0);
    sp_proto_reply_clear(&rep);
    /* without CURVE the routing id is the owner (PROTOCOL.md section 1): the taker may
     * cancel the job, but its answer (canceled) still goes to no one but the victim's
     * closed connection */
    NEED(raw_ask_until(&b2, SP_PROTO_T_CANCEL, "b-cancel", "short-job", WAIT_MS, &rep) == 0);
    CHECK_INT(rep.cancel.state, SP_PROTO_CANCEL_RUNNING);
    sp_proto_reply_clear(&rep);
    long long end = ms_now() + WAIT_MS;
    while (!log_has(&d, "short-job fit canceled after") && ms_now() < end)
        sleep_ms(20);
    raw_count(&b2, 300, "short-job", &of_job);
    CHECK_INT(of_job, 0);
    CHECK(log_has(&d, "reply not sent: the connection the job came on has closed"));
done:
    raw_close(&a);
    raw_close(&b1);
    raw_close(&b2);
    CHECK_INT(daemon_stop(&d), 0);
    scan_free(&s);
    daemon_cleanup(&d, sp_test_failures() > 0);
}

/* ------------------------------------------------------------------ one request, one reply */

TEST(daemon_a_different_request_under_a_job_id_in_flight_is_job_id_reused)
{
    daemon_t d;
    const char *extra[] = {"--workers", "1", NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    scan_t s = {0};
    REQUIRE(scan_make(&s, 1000) == 0);
    sp_client *c = connect_to(&d);
    REQUIRE(c);
    sp_proto_request big;
    fit_request(&big, "robot-1", &s, 1);
    REQUIRE(send_req(c, &big) == 0);
    REQUIRE(wait_queue(c, 0, 1) == 0);
    /* the same id, another request (fewer points): refused, never given the other's reply */
    sp_proto_request other;
    fit_request(&other, "robot-1", &s, 1);
    other.n_points = 800;
    EXPECT_ERROR(ask(c, &other), SP_PROTO_JOB_ID_REUSED, "robot-1");
    /* the same request again is a retry: told it runs */
    EXPECT_ERROR(ask(c, &big), SP_PROTO_JOB_RUNNING, "robot-1");
    stash_t st = {0};
    sp_proto_reply *cr = cancel_job(c, &st, "cancel-1", "robot-1");
    CHECK(cr && cr->type == SP_PROTO_T_CANCEL);
    reply_free(cr);
    sp_proto_reply *r = await(c, &st, "robot-1");
    CHECK(r && r->type == SP_PROTO_T_ERROR && r->code == SP_PROTO_CANCELED);
    reply_free(r);
    stash_free(&st);
    sp_client_destroy(&c);
    CHECK_INT(daemon_stop(&d), 0);
    scan_free(&s);
    daemon_cleanup(&d, sp_test_failures() > 0);
}
