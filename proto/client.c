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
     * same id, instead of whenever libzmq's I/O thread gets to it. */
    zmq_ctx_term(c->ctx);
    c->ctx = zmq_ctx_new();
    if (!c->ctx)
        return sp_proto_fail(err, SP_PROTO_INTERNAL, "zmq_ctx_new: %s", zmq_strerror(zmq_errno()));
    return open_socket(c, err);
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
    int timeouts = 0;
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
            if (timeouts++ < opt->retries) {
                if (opt->progress)
                    opt->progress(opt->progress_arg, SP_CLIENT_EV_TIMEOUT, job, sends);
                /* Lazy Pirate: the old socket may be wedged; a new one with the same routing
                 * id takes over the daemon's side of the connection. */
                if ((rc = sp_client_reconnect(c, err)))
                    goto out;
                goto resend;
            }
            sp_proto_fail(err, SP_PROTO_INTERNAL, "no daemon answering at %s; is scanparsed "
                          "running? (no reply for job %s after %d tr%s of %d ms)", c->endpoint,
                          job, sends, sends == 1 ? "y" : "ies", opt->timeout_ms);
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
