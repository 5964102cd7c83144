#include "client.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>
#include <zmq.h>

struct sp_client {
    void *ctx;
    void *sock;
    char endpoint[512];
    char rid[24];          /* "sp-" and 16 hex digits */
    unsigned long counter; /* for job ids */
    int has_curve;
    sp_client_curve curve;
};

void sp_client_options_default(sp_client_options *o)
{
    o->timeout_ms = 10000;
    o->retries = 2;
    o->busy_retries = 5;
    o->progress = NULL;
    o->progress_arg = NULL;
}

static long long now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

static void sleep_ms(int ms)
{
    struct timespec ts = {ms / 1000, (long)(ms % 1000) * 1000000L};
    while (nanosleep(&ts, &ts) != 0 && errno == EINTR) {
    }
}

/* 64 random bits for the routing id: the kernel's, or clock and pid when it has none. */
static unsigned long long random_bits(void)
{
    unsigned long long v = 0;
    int fd = open("/dev/urandom", O_RDONLY | O_CLOEXEC);
    if (fd >= 0) {
        ssize_t n = read(fd, &v, sizeof v);
        close(fd);
        if (n == (ssize_t)sizeof v)
            return v;
    }
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    v = (unsigned long long)ts.tv_nsec ^ ((unsigned long long)ts.tv_sec << 20) ^
        ((unsigned long long)getpid() << 40);
    v ^= v >> 31;
    v *= 0x9e3779b97f4a7c15ull;
    return v ^ (v >> 29);
}

static int open_socket(sp_client *c, sp_proto_error *err)
{
    c->sock = zmq_socket(c->ctx, ZMQ_DEALER);
    if (!c->sock)
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "zmq_socket: %s", zmq_strerror(zmq_errno()));
    int linger = 0;
    int64_t maxmsg = (int64_t)1 << 30;
    if (zmq_setsockopt(c->sock, ZMQ_ROUTING_ID, c->rid, strlen(c->rid)) ||
        zmq_setsockopt(c->sock, ZMQ_LINGER, &linger, sizeof linger) ||
        zmq_setsockopt(c->sock, ZMQ_MAXMSGSIZE, &maxmsg, sizeof maxmsg)) {
        sp_proto_fail(err, SP_PROTO_INTERNAL, "zmq_setsockopt: %s", zmq_strerror(zmq_errno()));
        goto fail;
    }
    if (c->has_curve &&
        (zmq_setsockopt(c->sock, ZMQ_CURVE_SERVERKEY, c->curve.server_public, SP_KEY_Z85_LEN + 1) ||
         zmq_setsockopt(c->sock, ZMQ_CURVE_PUBLICKEY, c->curve.public_key, SP_KEY_Z85_LEN + 1) ||
         zmq_setsockopt(c->sock, ZMQ_CURVE_SECRETKEY, c->curve.secret_key, SP_KEY_Z85_LEN + 1))) {
        sp_proto_fail(err, SP_PROTO_INTERNAL, "CURVE keys: %s", zmq_strerror(zmq_errno()));
        goto fail;
    }
    if (zmq_connect(c->sock, c->endpoint)) {
        sp_proto_fail(err, SP_PROTO_INTERNAL, "endpoint %s: %s", c->endpoint,
                      zmq_strerror(zmq_errno()));
        goto fail;
    }
    return 0;
fail:
    zmq_close(c->sock);
    c->sock = NULL;
    return SP_CLIENT_ESOCKET;
}

sp_client *sp_client_new(const char *endpoint, sp_proto_error *err)
{
    return sp_client_new_curve(endpoint, NULL, err);
}

sp_client *sp_client_new_curve(const char *endpoint, const sp_client_curve *curve,
                               sp_proto_error *err)
{
    if (!endpoint || strlen(endpoint) >= sizeof ((sp_client *)0)->endpoint) {
        sp_proto_fail(err, SP_PROTO_INTERNAL, "endpoint missing or too long");
        return NULL;
    }
    sp_client *c = calloc(1, sizeof *c);
    if (!c) {
        sp_proto_fail(err, SP_PROTO_INTERNAL, "no memory for a client");
        return NULL;
    }
    snprintf(c->endpoint, sizeof c->endpoint, "%s", endpoint);
    if (curve) {
        if (!sp_keys_z85_valid(curve->server_public, NULL) ||
            !sp_keys_z85_valid(curve->public_key, NULL) ||
            !sp_keys_z85_valid(curve->secret_key, NULL)) {
            sp_proto_fail(err, SP_PROTO_BAD_FIELD, "CURVE: a key is not 40 characters of Z85");
            free(c);
            return NULL;
        }
        c->has_curve = 1;
        c->curve = *curve;
    }
    snprintf(c->rid, sizeof c->rid, "sp-%016llx", random_bits());
    c->ctx = zmq_ctx_new();
    if (!c->ctx) {
        sp_proto_fail(err, SP_PROTO_INTERNAL, "zmq_ctx_new: %s", zmq_strerror(zmq_errno()));
        free(c);
        return NULL;
    }
    if (open_socket(c, err)) {
        zmq_ctx_term(c->ctx);
        memset(&c->curve, 0, sizeof c->curve);
        free(c);
        return NULL;
    }
    return c;
}

void sp_client_destroy(sp_client **pc)
{
    sp_client *c = *pc;
    if (!c)
        return;
    if (c->sock)
        zmq_close(c->sock);
    zmq_ctx_term(c->ctx);
    memset(&c->curve, 0, sizeof c->curve);
    free(c);
    *pc = NULL;
}

const char *sp_client_routing_id(const sp_client *c)
{
    return c->rid;
}

int sp_client_reconnect(sp_client *c, sp_proto_error *err)
{
    if (c->sock)
        zmq_close(c->sock);
    c->sock = NULL;
    /* The daemon refuses a second connection with a routing id in use (it keeps
     * ROUTER_HANDOVER off, so that no socket can take another's replies): ending the
     * context closes the old connection now (linger 0), before the new one presents the
     * same id, instead of whenever libzmq's I/O thread gets to it. That narrows the race
     * below; it does not close it. */
    zmq_ctx_term(c->ctx);
    c->ctx = zmq_ctx_new();
    if (!c->ctx)
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "zmq_ctx_new: %s", zmq_strerror(zmq_errno()));
    return open_socket(c, err);
}

/* ------------------------------------------------------------------ a served reconnect
 *
 * Why a retry's new connection is probed with a ping before the request goes out on it.
 *
 * The daemon (and the broker's frontend) keep ROUTER_HANDOVER off. libzmq's ROUTER
 * (router.cpp, identify_peer) then refuses a connection whose routing id is still in its
 * table and puts its pipe among the anonymous ones, which nothing reads again: every
 * message sent on that connection is lost, and libzmq never retries it. Closing our old
 * connection first does not settle it: the daemon lets go of the old pipe in two passes
 * of its loop's command processing with a round trip to libzmq's I/O thread between them,
 * and under load the new connection's handshake wins that race. A retry sent blind on
 * such a "parked" connection waits its whole timeout for nothing (last session's flaky
 * daemon tests and the command-line client's `--retries 1` failures).
 *
 * Options weighed:
 * - A fresh routing id per retry. Without CURVE the routing id IS the owner of a job
 *   (PROTOCOL.md section 1, daemon/conn.c "owners and connections"), and through a broker
 *   the routing id at the broker is: a retry under a new id is another owner's request.
 *   The reply cache, keyed by (owner, job id), would miss and the job would be computed
 *   twice; a job still in flight would not answer job_running (and bind its reply to the
 *   retry's connection) but be queued a second time, counted against another "peer"'s
 *   max_jobs_per_peer; the first copy's reply would be lost with its closed connection.
 *   Only under CURVE (owner = key) would it be harmless. Rejected.
 * - ROUTER_HANDOVER on in the daemon: a new connection would take a live connection's id,
 *   which the daemon's rule "a reply goes only to the connection its job came in on, never
 *   to whoever holds the routing id by then" and the tenancy design exist to prevent.
 *   Rejected (and it is the daemon's, not the client's).
 * - Resending on the old connection without reconnecting: the daemon sends a job's reply
 *   at most once per connection (PROTOCOL.md section 6), so a retry on a connection whose
 *   reply went out and was lost on the way (max_pending_reply_bytes) gets nothing more.
 *   The reconnect stays.
 * - Chosen: after reconnecting, a ping on the new connection, and the request only once
 *   the ping is answered. The daemon answers a ping at once on its loop's thread (no job,
 *   no queue, not cached, no owner state), so an answer proves the connection is read;
 *   one connection's messages are read in order, so the request sent after it is read
 *   too. No answer within a short wait: close it and open another. A parked connection
 *   never holds the id, so the first one opened after the daemon let go of the old one
 *   is served: the wait is for an answer (a condition), starting at PROBE_FIRST_MS and
 *   twice as long each time, all of it within the try's timeout (a daemon that answers no
 *   ping within timeout_ms is a try without an answer, as a silent request was). The
 *   owner, the job id and the bytes of the retry are unchanged, so the reply cache, the
 *   job_running binding and the "computed once" promise hold exactly as before. */
enum { PROBE_FIRST_MS = 100 };

/* The reconnect of a retry: see above. progress (opt, may be NULL) hears
 * SP_CLIENT_EV_UNSERVED for each connection given up on. */
static int reconnect_served(sp_client *c, int wait_ms, const sp_client_options *opt,
                            const char *job, int *connections, sp_proto_error *err)
{
    long long end = now_ms() + (wait_ms > 0 ? wait_ms : 0);
    int opened = 0, rc = 0;
    sp_proto_msg ping = {0}, got = {0};
    for (long long wait = PROBE_FIRST_MS;; wait *= 2) {
        if ((rc = sp_client_reconnect(c, err)))
            goto out;
        opened++;
        char probe[SP_PROTO_JOB_MAX + 1];
        sp_client_job_id(c, "probe", probe);
        sp_proto_request q;
        sp_proto_request_init(&q, SP_PROTO_T_PING, probe);
        sp_proto_msg_clear(&ping);
        sp_proto_error perr;
        if (sp_proto_encode_request(&q, &ping, &perr)) {
            sp_proto_fail(err, perr.code, "probe ping: %s", perr.msg);
            rc = SP_CLIENT_ESOCKET;
            goto out;
        }
        if ((rc = sp_client_send(c, ping.f, ping.n, 0, err)))
            goto out;
        long long until = now_ms() + wait;
        if (until > end)
            until = end;
        for (;;) {
            long long left = until - now_ms();
            rc = sp_client_recv(c, left > 0 ? (int)left : 0, &got, err);
            if (rc)
                break;
            char got_job[SP_PROTO_JOB_MAX + 1];
            int type;
            /* Any reply to the probe proves the connection is read (an error reply too);
             * nothing else can come on a new connection before it. */
            int ours = got.n >= 1 && !sp_proto_peek_reply(&got.f[0], got_job, &type) &&
                       !strcmp(got_job, probe);
            sp_proto_msg_clear(&got);
            if (ours)
                goto out;
        }
        if (rc != SP_CLIENT_ENOREPLY)
            goto out;
        if (now_ms() >= end) {
            sp_proto_fail(err, SP_PROTO_INTERNAL, "no ping answered at %s on %d new "
                          "connection%s within %d ms", c->endpoint, opened,
                          opened == 1 ? "" : "s", wait_ms);
            goto out;
        }
        if (opt && opt->progress)
            opt->progress(opt->progress_arg, SP_CLIENT_EV_UNSERVED, job, opened);
    }
out:
    sp_proto_msg_clear(&ping);
    sp_proto_msg_clear(&got);
    if (connections)
        *connections = opened;
    return rc;
}

int sp_client_reconnect_served(sp_client *c, int wait_ms, int *connections,
                               sp_proto_error *err)
{
    return reconnect_served(c, wait_ms, NULL, NULL, connections, err);
}

void sp_client_job_id(sp_client *c, const char *prefix, char out[SP_PROTO_JOB_MAX + 1])
{
    c->counter++;
    snprintf(out, SP_PROTO_JOB_MAX + 1, "%.24s-%s-%lu", prefix && *prefix ? prefix : "job",
             c->rid + 3, c->counter);
}

int sp_client_send(sp_client *c, const sp_proto_frame *frames, int n, int raw_envelope,
                   sp_proto_error *err)
{
    if (!c->sock)
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "no socket"), SP_CLIENT_ESOCKET;
    if (!raw_envelope && zmq_send(c->sock, "", 0, ZMQ_SNDMORE | ZMQ_DONTWAIT) < 0)
        goto fail;
    for (int i = 0; i < n; i++) {
        int flags = ZMQ_DONTWAIT | (i + 1 < n ? ZMQ_SNDMORE : 0);
        if (zmq_send(c->sock, frames[i].data, frames[i].size, flags) < 0)
            goto fail;
    }
    return 0;
fail:
    sp_proto_fail(err, SP_PROTO_INTERNAL, "send to %s: %s", c->endpoint, zmq_strerror(zmq_errno()));
    return SP_CLIENT_ESOCKET;
}

int sp_client_recv(sp_client *c, int timeout_ms, sp_proto_msg *out, sp_proto_error *err)
{
    sp_proto_msg_clear(out);
    zmq_pollitem_t item = {.socket = c->sock, .events = ZMQ_POLLIN};
    long long deadline = now_ms() + (timeout_ms > 0 ? timeout_ms : 0);
    for (;;) {
        long long left = deadline - now_ms();
        int rc = zmq_poll(&item, 1, left > 0 ? (long)left : 0);
        if (rc < 0 && zmq_errno() == EINTR)
            continue;
        if (rc < 0) {
            sp_proto_fail(err, SP_PROTO_INTERNAL, "poll: %s", zmq_strerror(zmq_errno()));
            return SP_CLIENT_ESOCKET;
        }
        if (rc == 0) {
            sp_proto_fail(err, SP_PROTO_INTERNAL, "no reply from %s within %d ms", c->endpoint,
                          timeout_ms);
            return SP_CLIENT_ENOREPLY;
        }
        break;
    }
    int first = 1, more = 1, too_many = 0;
    while (more) {
        zmq_msg_t m;
        zmq_msg_init(&m);
        if (zmq_msg_recv(&m, c->sock, ZMQ_DONTWAIT) < 0) {
            zmq_msg_close(&m);
            sp_proto_msg_clear(out);
            sp_proto_fail(err, SP_PROTO_INTERNAL, "receive: %s", zmq_strerror(zmq_errno()));
            return SP_CLIENT_ESOCKET;
        }
        more = zmq_msg_more(&m);
        size_t size = zmq_msg_size(&m);
        if (first && size == 0) {
            /* the empty delimiter of the envelope */
        } else if (sp_proto_msg_add(out, zmq_msg_data(&m), size)) {
            too_many = 1;
        }
        first = 0;
        zmq_msg_close(&m);
    }
    if (too_many) {
        sp_proto_msg_clear(out);
        sp_proto_fail(err, SP_PROTO_BAD_FRAMES, "reply with more than %d frames (or no memory)",
                      SP_PROTO_MAX_FRAMES + 1);
        return SP_CLIENT_EBADREPLY;
    }
    return 0;
}

int sp_client_call(sp_client *c, const sp_proto_msg *req, const char *job,
                   const sp_client_options *opt, sp_proto_reply *reply, sp_proto_msg *raw,
                   int *tries, sp_proto_error *err)
{
    sp_client_options defaults;
    if (!opt) {
        sp_client_options_default(&defaults);
        opt = &defaults;
    }
    sp_proto_reply_init(reply);
    if (raw)
        sp_proto_msg_clear(raw);
    int sends = 0, busy_left = opt->busy_retries, rc;
    int timeouts = 0, probes_failed = 0; /* probes: reconnects no ping answered in time */
    sp_proto_msg got = {0};
resend:
    if ((rc = sp_client_send(c, req->f, req->n, 0, err)))
        goto out;
    sends++;
    long long deadline = now_ms() + opt->timeout_ms;
    for (;;) {
        long long left = deadline - now_ms();
        rc = sp_client_recv(c, left > 0 ? (int)left : 0, &got, err);
        if (rc == SP_CLIENT_ENOREPLY) {
            while (timeouts++ < opt->retries) {
                if (opt->progress)
                    opt->progress(opt->progress_arg, SP_CLIENT_EV_TIMEOUT, job,
                                  sends + probes_failed);
                /* Lazy Pirate: a new connection under the same routing id (the owner of
                 * the job: the reply cache and job_running find it), and the same bytes
                 * again, but only on a connection the daemon has shown it reads ("a
                 * served reconnect" above). A probe that no ping answered within the
                 * timeout is a try without an answer. */
                rc = reconnect_served(c, opt->timeout_ms, opt, job, NULL, err);
                if (rc == 0)
                    goto resend;
                if (rc != SP_CLIENT_ENOREPLY)
                    goto out;
                probes_failed++;
            }
            sp_proto_fail(err, SP_PROTO_INTERNAL, "no daemon answering at %s; is scanparsed "
                          "running? (no reply for job %s after %d tr%s of %d ms)", c->endpoint,
                          job, sends + probes_failed, sends + probes_failed == 1 ? "y" : "ies",
                          opt->timeout_ms);
            rc = SP_CLIENT_ENOREPLY;
            goto out;
        }
        if (rc)
            goto out;
        char got_job[SP_PROTO_JOB_MAX + 1];
        int type;
        if (got.n < 1 || sp_proto_peek_reply(&got.f[0], got_job, &type) ||
            strcmp(got_job, job) != 0) {
            /* The answer to an earlier try (or someone else's): not ours to return. A reply
             * that cannot even be peeked at with our job id is dropped the same way. */
            sp_proto_msg_clear(&got);
            continue;
        }
        sp_proto_error derr;
        if (sp_proto_decode_reply(got.f, got.n, reply, &derr)) {
            sp_proto_fail(err, derr.code, "reply to job %s: %s", job, derr.msg);
            rc = SP_CLIENT_EBADREPLY;
            goto out;
        }
        if (reply->type == SP_PROTO_T_ERROR && reply->code == SP_PROTO_BUSY && busy_left > 0) {
            busy_left--;
            sleep_ms(reply->retry_after_ms > 0 ? reply->retry_after_ms : 100);
            sp_proto_reply_clear(reply);
            sp_proto_msg_clear(&got);
            goto resend;
        }
        if (reply->type == SP_PROTO_T_ERROR && reply->code == SP_PROTO_JOB_RUNNING) {
            /* The daemon has the job: its reply will come on this routing id. It is alive
             * and working, so the timeouts start again (its job deadline bounds the wait). */
            timeouts = 0;
            if (opt->progress)
                opt->progress(opt->progress_arg, SP_CLIENT_EV_RUNNING, job, sends);
            sp_proto_reply_clear(reply);
            sp_proto_msg_clear(&got);
            deadline = now_ms() + opt->timeout_ms;
            continue;
        }
        rc = 0;
        if (raw) {
            *raw = got;
            memset(&got, 0, sizeof got);
        }
        goto out;
    }
out:
    sp_proto_msg_clear(&got);
    if (rc)
        sp_proto_reply_clear(reply);
    if (tries)
        *tries = sends;
    return rc;
}
