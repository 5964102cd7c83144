#include "server.h"

#include <errno.h>
#include <linux/tcp.h> /* struct tcp_info with tcpi_bytes_acked (glibc's lacks it) */
#include <malloc.h>
#include <netinet/in.h>
#include <ev.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/random.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <systemd/sd-daemon.h>
#include <time.h>
#include <unistd.h>
#include <zmq.h>

#include "cache.h"
#include "job.h"
#include "keys.h"
#include "log.h"
#include "modelset.h"
#include "pool.h"
#include "proto.h"
#include "stats.h"
#include "zap.h"

/* identity, delimiter, header, payload frames: what a message may hold before the rest of
 * it is only counted */
#define MAX_PARTS (2 + SP_PROTO_MAX_FRAMES + 1)

typedef struct {
    struct ev_loop *loop;
    const sp_config *cfg;
    void *zctx, *sock;
    ev_prepare prepare;
    ev_check check;
    ev_idle idle;
    ev_io io;
    ev_io mon_io;            /* the monitor's ZMQ_FD, the same discipline as io */
    ev_async done_async, reload_async;
    ev_signal sig_hup, sig_term, sig_int;
    ev_timer tick, drain_timer, grace_timer;
    ev_timer deadline_timer;  /* at the earliest deadline of the jobs in flight */
    double deadline_armed;    /* when it fires (monotonic s); 0 when stopped */
    sp_pool *pool;
    int workers, omp_threads;
    sp_modelset *models;     /* the set new jobs get */
    sp_cache *cache;
    sp_zap *zap;             /* the CURVE allow-list's handler; NULL without CURVE */
    /* Connections (see "owners and connections" below): the socket monitor's events keep
     * a generation per descriptor, bumped at every connect and disconnect. */
    void *mon;               /* PAIR on the ROUTER's monitor */
    unsigned *conn_gen;      /* owned; conn_cap entries */
    unsigned char *conn_up;  /* owned; a connection is open on the fd */
    uint64_t *conn_sent;     /* owned: reply bytes sent on the fd's connection */
    uint64_t *conn_pend;     /* owned: of those, not yet taken by the reader (last seen) */
    uint64_t pending_total;  /* the sum of conn_pend */
    char (*conn_key)[41];    /* owned: the CURVE key (Z85) a connection's messages carry */
    uint64_t revoked;        /* connections cut because their key left the allow-list */
    int conn_cap;
    /* the routing ids this daemon gave its broker connections (ZMQ_CONNECT_ROUTING_ID):
     * random, so that only a configured broker's messages are read as envelopes */
    unsigned char broker_id[SP_CONFIG_MAX_ENDPOINTS][17];
    int n_broker_ids;
    sp_stats stats;
    sp_job *inflight;      /* every admitted job until its reply is sent */
    int n_inflight;
    int draining, abandon, exit_code;
    /* reload: the loader thread writes loaded and load_err, the loop reads them after
     * pthread_join */
    int loading, reload_again;
    int load_abandoned;      /* the loader ran past reload_timeout_s: its result is dropped */
    double load_started;     /* monotonic s */
    ev_timer reload_timer;
    pthread_t loader;
    unsigned long load_generation;
    sp_modelset *loaded;
    sp_error load_err;
    int has_last_reload;
    sp_proto_reload last_reload;
    double t0_mono;
    uint64_t trimmed_at;     /* stats.received when memory was last handed back */
} server;

static double mono_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static double wall_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* A routing id for logs: as text when printable, else in hex. */
static const char *peer_name(const unsigned char *p, size_t n, char *buf, size_t cap)
{
    int printable = n > 0;
    for (size_t i = 0; i < n; i++)
        printable &= p[i] >= 0x21 && p[i] <= 0x7e;
    if (printable) {
        snprintf(buf, cap, "%.*s", (int)(n < 64 ? n : 64), (const char *)p);
    } else {
        size_t k = 0;
        buf[k++] = '0';
        buf[k++] = 'x';
        for (size_t i = 0; i < n && k + 3 < cap && i < 32; i++)
            k += (size_t)snprintf(buf + k, cap - k, "%02x", p[i]);
        buf[k] = '\0';
    }
    return buf;
}

/* ------------------------------------------------------------------ sending */

/* Who a reply goes back to. Straight from a client: [peer], or [peer, ""] when it sent the
 * empty delimiter. Through a broker (the daemon connected to its backend): [hop, peer, ""],
 * hop being the broker's routing id. The peer is the client: job ids, the reply cache and
 * the per-peer limit belong to it, whichever broker carried the request. */
typedef struct {
    const unsigned char *hop;
    size_t hop_len;          /* 0: no broker in between */
    const unsigned char *peer;
    size_t peer_len;
    int delimiter;
    unsigned char owner[SP_JOB_OWNER_MAX]; /* who sent it (read_envelope) */
    size_t owner_len;
    int conn_fd;             /* the connection it came on, -1 when not known */
    unsigned conn_gen;
} envelope;

/* ------------------------------------------------------------------ owners and connections
 *
 * A job belongs to its owner, never to a routing id alone: with CURVE the client's public
 * key (ZAP's User-Id, which zap.c sets to the key's Z85 text), through a configured broker
 * the client's routing id there (the broker is trusted to keep its clients apart), and
 * without CURVE the routing id (the trust model of a loopback or ipc daemon: PROTOCOL.md
 * section 1). Replies of jobs, cache hits, cancel and max_jobs_per_peer follow the owner.
 *
 * A reply goes back on the connection the job came in on (or the one its last identical
 * retry came in on), and only while that connection is open: ROUTER_HANDOVER is off, so
 * no second connection takes a routing id while its connection lives, and once it has
 * closed (the monitor's DISCONNECTED for its descriptor bumps the generation) the reply is
 * not sent to whoever holds the routing id now; it waits in the reply cache for its
 * owner's retry. Broker connections are exempt: their routing ids are the daemon's own. */
static void conn_note(server *s, int fd, int up)
{
    if (fd < 0)
        return;
    if (fd >= s->conn_cap) {
        int cap = s->conn_cap ? s->conn_cap : 1024;
        while (cap <= fd)
            cap *= 2;
        unsigned *g = realloc(s->conn_gen, (size_t)cap * sizeof *g);
        if (g)
            s->conn_gen = g;
        unsigned char *u = g ? realloc(s->conn_up, (size_t)cap) : NULL;
        if (u)
            s->conn_up = u;
        uint64_t *sent = u ? realloc(s->conn_sent, (size_t)cap * sizeof *sent) : NULL;
        if (sent)
            s->conn_sent = sent;
        uint64_t *pend = sent ? realloc(s->conn_pend, (size_t)cap * sizeof *pend) : NULL;
        if (pend)
            s->conn_pend = pend;
        char (*key)[41] = pend ? realloc(s->conn_key, (size_t)cap * sizeof *key) : NULL;
        if (!key) {
            sp_log(SP_LOG_ERROR, NULL, "no memory to track connection %d", fd);
            return;
        }
        s->conn_key = key;
        size_t add = (size_t)(cap - s->conn_cap);
        memset(s->conn_gen + s->conn_cap, 0, add * sizeof *g);
        memset(s->conn_up + s->conn_cap, 0, add);
        memset(s->conn_sent + s->conn_cap, 0, add * sizeof *sent);
        memset(s->conn_pend + s->conn_cap, 0, add * sizeof *pend);
        memset(s->conn_key + s->conn_cap, 0, add * sizeof *key);
        s->conn_cap = cap;
    }
    s->conn_gen[fd]++;
    s->conn_up[fd] = (unsigned char)up;
    s->pending_total -= s->conn_pend[fd];
    s->conn_pend[fd] = 0;
    s->conn_sent[fd] = 0;
    s->conn_key[fd][0] = '\0';
}

/* Revocation. libzmq asks ZAP only at a connection's handshake, so a key taken off the
 * allow-list would go on being served on connections it opened before. The daemon knows
 * each connection's key (the User-Id of its messages) and descriptor (ZMQ_SRCFD): it shuts
 * the socket down (shutdown, not close: the descriptor stays libzmq's, which then sees the
 * connection end, closes it and reports DISCONNECTED, so replies of its jobs are not sent
 * and the descriptor is not reused under libzmq). */
static void conn_cut(server *s, int fd, const char *why)
{
    if (shutdown(fd, SHUT_RDWR) == 0) {
        s->revoked++;
        sp_log(SP_LOG_WARN, NULL, "connection on descriptor %d closed: %s", fd, why);
    }
}

/* Replies waiting for slow readers. libzmq queues what the reader has not taken (its
 * SNDHWM counts messages, not bytes) and says nothing of it; the kernel does: TCP_INFO's
 * bytes_acked is what the peer's kernel has received. Reply bytes sent on a connection
 * less that are pending, held by libzmq or the send buffer (an estimate from below: the
 * acked count also holds ZMTP framing and heartbeats). Connections that are not tcp (ipc)
 * report nothing and are not bounded. */
static uint64_t conn_pending(server *s, int fd)
{
    if (fd < 0 || fd >= s->conn_cap)
        return 0;
    struct tcp_info ti;
    socklen_t len = sizeof ti;
    uint64_t pend = 0;
    if (s->conn_up[fd] && getsockopt(fd, IPPROTO_TCP, TCP_INFO, &ti, &len) == 0 &&
        len >= offsetof(struct tcp_info, tcpi_bytes_acked) + sizeof ti.tcpi_bytes_acked)
        pend = s->conn_sent[fd] > ti.tcpi_bytes_acked ? s->conn_sent[fd] - ti.tcpi_bytes_acked : 0;
    s->pending_total += pend - s->conn_pend[fd];
    s->conn_pend[fd] = pend;
    return pend;
}

static size_t msg_bytes(const sp_proto_msg *m)
{
    size_t n = 0;
    for (int i = 0; i < m->n; i++)
        n += m->f[i].size;
    return n;
}

/* Reads the monitor's events waiting: [event u16, value u32][address]. */
static void conn_events(server *s)
{
    while (s->mon) {
        zmq_msg_t ev, addr;
        zmq_msg_init(&ev);
        if (zmq_msg_recv(&ev, s->mon, ZMQ_DONTWAIT) < 0) {
            zmq_msg_close(&ev);
            return;
        }
        zmq_msg_init(&addr);
        if (zmq_msg_more(&ev))
            zmq_msg_recv(&addr, s->mon, 0);
        if (zmq_msg_size(&ev) >= 6) {
            uint16_t e;
            int32_t fd;
            memcpy(&e, zmq_msg_data(&ev), 2);
            memcpy(&fd, (const char *)zmq_msg_data(&ev) + 2, 4);
            if (e == ZMQ_EVENT_ACCEPTED || e == ZMQ_EVENT_CONNECTED)
                conn_note(s, fd, 1);
            else if (e == ZMQ_EVENT_DISCONNECTED)
                conn_note(s, fd, 0);
        }
        zmq_msg_close(&addr);
        zmq_msg_close(&ev);
    }
}

static int conn_open(server *s, int fd, unsigned gen)
{
    conn_events(s);
    return fd >= 0 && fd < s->conn_cap && s->conn_up[fd] && s->conn_gen[fd] == gen;
}

static int same_owner(const unsigned char *a, size_t na, const unsigned char *b, size_t nb)
{
    return na == nb && memcmp(a, b, na) == 0;
}

/* Sends frames behind the envelope. A peer that has gone (ROUTER_MANDATORY makes that an
 * error) or whose queue is full (HWM) costs its reply, which is logged and counted. */
static int send_frames(server *s, const envelope *env, const sp_proto_frame *f, int n,
                       const char *job)
{
    int rc = 0;
    if (env->hop_len)
        rc = zmq_send(s->sock, env->hop, env->hop_len, ZMQ_SNDMORE | ZMQ_DONTWAIT);
    if (rc >= 0)
        rc = zmq_send(s->sock, env->peer, env->peer_len, ZMQ_SNDMORE | ZMQ_DONTWAIT);
    if (rc >= 0 && env->delimiter)
        rc = zmq_send(s->sock, "", 0, ZMQ_SNDMORE | ZMQ_DONTWAIT);
    size_t bytes = 0;
    for (int i = 0; rc >= 0 && i < n; i++) {
        rc = zmq_send(s->sock, f[i].data, f[i].size, ZMQ_DONTWAIT | (i + 1 < n ? ZMQ_SNDMORE : 0));
        bytes += f[i].size;
    }
    if (rc >= 0 && !env->hop_len && env->conn_fd >= 0 && env->conn_fd < s->conn_cap &&
        env->conn_gen == s->conn_gen[env->conn_fd])
        s->conn_sent[env->conn_fd] += bytes;
    if (rc < 0) {
        int e = zmq_errno();
        char pn[80];
        s->stats.send_failed++;
        sp_log(SP_LOG_WARN, job, "reply to peer %s not sent: %s",
               peer_name(env->peer, env->peer_len, pn, sizeof pn),
               e == EHOSTUNREACH ? "the peer has gone"
               : e == EAGAIN     ? "the peer's queue is full (hwm)"
                                 : zmq_strerror(e));
        return -1;
    }
    return 0;
}

static int send_msg(server *s, const envelope *env, const sp_proto_msg *m, const char *job)
{
    return send_frames(s, env, m->f, m->n, job);
}

/* A job's reply: on the connection it belongs to, while that is open (see above). 0 when
 * sent. */
static int deliver(server *s, const envelope *env, const sp_proto_msg *m, const char *job)
{
    if (!env->hop_len && !conn_open(s, env->conn_fd, env->conn_gen)) {
        s->stats.send_failed++;
        sp_log(SP_LOG_INFO, job, "reply not sent: the connection the job came on has closed "
               "(a retry of its owner gets it from the reply cache)");
        return -1;
    }
    if (!env->hop_len) {
        /* The bounds on replies waiting for slow readers: one reply always goes out to a
         * connection with nothing pending (else a big one never could). */
        size_t bytes = msg_bytes(m);
        uint64_t pend = conn_pending(s, env->conn_fd);
        if (pend && pend + bytes > s->cfg->max_pending_reply_bytes) {
            s->stats.replies_dropped++;
            sp_log(SP_LOG_WARN, job, "reply of %zu bytes not sent: its reader has %llu bytes of "
                   "replies not yet taken, limit %zu (max_pending_reply_bytes); a retry gets it "
                   "from the reply cache", bytes, (unsigned long long)pend,
                   s->cfg->max_pending_reply_bytes);
            return -1;
        }
        if (s->pending_total + bytes > s->cfg->max_pending_reply_total) {
            for (int fd = 0; fd < s->conn_cap; fd++) /* the others' counts may be stale */
                if (s->conn_pend[fd])
                    conn_pending(s, fd);
            if (s->pending_total && s->pending_total + bytes > s->cfg->max_pending_reply_total) {
                s->stats.replies_dropped++;
                sp_log(SP_LOG_WARN, job, "reply of %zu bytes not sent: %llu bytes of replies wait "
                       "for slow readers, limit %zu (max_pending_reply_total); a retry gets it "
                       "from the reply cache", bytes, (unsigned long long)s->pending_total,
                       s->cfg->max_pending_reply_total);
                return -1;
            }
        }
    }
    int rc = send_msg(s, env, m, job);
    if (rc == 0 && !env->hop_len)
        conn_pending(s, env->conn_fd);
    return rc;
}

/* Encodes and sends an error reply; out (may be NULL) keeps the encoded message. */
static void send_error(server *s, const envelope *env, const char *job, int request_type,
                       int code, const char *message, sp_proto_msg *out)
{
    sp_proto_msg m = {0};
    sp_proto_error perr;
    int retry = code == SP_PROTO_BUSY ? s->cfg->busy_retry_ms : -1;
    if (sp_proto_encode_error(job, request_type, code, message, retry, &m, &perr)) {
        sp_log(SP_LOG_ERROR, job, "cannot encode an error reply: %s", perr.msg);
        return;
    }
    send_msg(s, env, &m, job);
    if (out)
        *out = m;
    else
        sp_proto_msg_clear(&m);
}

/* Refuses a request before it became a job: counted as busy or rejected, and logged. */
static void refuse(server *s, const envelope *env, const char *job, int request_type, int code,
                   const char *fmt, ...) __attribute__((format(printf, 6, 7)));

static void refuse(server *s, const envelope *env, const char *job, int request_type, int code,
                   const char *fmt, ...)
{
    char msg[SP_PROTO_MESSAGE_MAX];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    if (code == SP_PROTO_BUSY)
        s->stats.busy++;
    else
        s->stats.rejected++;
    char pn[80];
    sp_log(code == SP_PROTO_BUSY ? SP_LOG_DEBUG : SP_LOG_INFO, job, "refused %s from %s: %s: %s",
           request_type == SP_PROTO_T_NONE ? "a request" : sp_proto_type_name(request_type),
           peer_name(env->peer, env->peer_len, pn, sizeof pn),
           sp_proto_code_name(code), msg);
    send_error(s, env, job, request_type, code, msg, NULL);
}

/* ------------------------------------------------------------------ jobs in flight */

static void inflight_link(server *s, sp_job *j)
{
    j->prev = NULL;
    j->next = s->inflight;
    if (s->inflight)
        s->inflight->prev = j;
    s->inflight = j;
    s->n_inflight++;
}

static void inflight_unlink(server *s, sp_job *j)
{
    if (j->prev)
        j->prev->next = j->next;
    else
        s->inflight = j->next;
    if (j->next)
        j->next->prev = j->prev;
    j->prev = j->next = NULL;
    s->n_inflight--;
}

/* Jobs in flight are at most workers + queue_length (busy bounds them), so a scan is as
 * cheap as a table and has nothing to keep in step. */
static sp_job *inflight_find(server *s, const envelope *env, const char *job)
{
    for (sp_job *j = s->inflight; j; j = j->next)
        if (same_owner(j->owner, j->owner_len, env->owner, env->owner_len) &&
            strcmp(j->req.job, job) == 0)
            return j;
    return NULL;
}

static int inflight_of_owner(server *s, const envelope *env)
{
    int n = 0;
    for (sp_job *j = s->inflight; j; j = j->next)
        n += same_owner(j->owner, j->owner_len, env->owner, env->owner_len);
    return n;
}

static void job_free(sp_job *j)
{
    sp_proto_request_clear(&j->req);
    sp_proto_msg_clear(&j->out.reply);
    sp_modelset_unref(&j->models);
    free(j);
}

static envelope job_envelope(const sp_job *j)
{
    envelope e = {j->hop, j->hop_len, j->peer, j->peer_len, j->delimiter, {0}, j->owner_len,
                  j->conn_fd, j->conn_gen};
    memcpy(e.owner, j->owner, j->owner_len);
    return e;
}

/* Where a job's reply goes: the envelope and connection it came with (or, for a retry of
 * it, the retry's). */
static void job_bind(sp_job *j, const envelope *env)
{
    if (env->hop_len) /* no broker: env->hop is NULL, and memcpy wants a pointer even for 0 */
        memcpy(j->hop, env->hop, env->hop_len);
    j->hop_len = env->hop_len;
    memcpy(j->peer, env->peer, env->peer_len);
    j->peer_len = env->peer_len;
    j->delimiter = env->delimiter;
    j->conn_fd = env->conn_fd;
    j->conn_gen = env->conn_gen;
}

/* An error reply to an admitted job: on its own connection only (deliver). */
static void send_job_error(server *s, const sp_job *j, int code, const char *message)
{
    envelope env = job_envelope(j);
    sp_proto_msg m = {0};
    sp_proto_error perr;
    if (sp_proto_encode_error(j->req.job, j->req.type, code, message, -1, &m, &perr)) {
        sp_log(SP_LOG_ERROR, j->req.job, "cannot encode an error reply: %s", perr.msg);
        return;
    }
    deliver(s, &env, &m, j->req.job);
    sp_proto_msg_clear(&m);
}

static void maybe_finish(server *s)
{
    if (s->draining && s->n_inflight == 0) {
        sp_log(SP_LOG_INFO, NULL, "drained: every job answered");
        ev_break(s->loop, EVBREAK_ALL);
    }
}

static const char *cancel_message(server *s, int reason, char *buf, size_t cap)
{
    if (reason == SP_JOB_CANCEL_DRAIN)
        snprintf(buf, cap, "daemon stopping: the drain deadline of %g s passed",
                 s->cfg->drain_timeout_s);
    else
        snprintf(buf, cap, "canceled by request");
    return buf;
}

/* ------------------------------------------------------------------ deadlines */

/* A job past its deadline is answered timeout (not cached: the id may be tried again,
 * with a longer deadline_ms). where says what it was doing. */
static void answer_timeout(server *s, sp_job *j, const char *where)
{
    double ms = 1e3 * (mono_s() - j->t_received);
    double limit_ms = 1e3 * (j->deadline - j->t_received);
    char msg[SP_PROTO_MESSAGE_MAX];
    snprintf(msg, sizeof msg, "the job's deadline of %.0f ms passed (%s after %.0f ms); "
             "deadline_ms asks for more, up to %.0f ms", limit_ms, where, ms,
             1e3 * s->cfg->max_deadline_s);
    send_job_error(s, j, SP_PROTO_TIMEOUT, msg);
    s->stats.timed_out++;
    sp_log(SP_LOG_WARN, j->req.job, "%s timed out: %s", sp_proto_type_name(j->req.type), msg);
}

/* Keeps the one deadline timer at the earliest deadline of the jobs in flight that are
 * not stopping already. Jobs in flight are bounded (busy), so a scan is cheap. */
static void deadline_arm(server *s)
{
    double first = 0;
    for (sp_job *j = s->inflight; j; j = j->next)
        if (j->cancel_reason == SP_JOB_CANCEL_NONE && (first == 0 || j->deadline < first))
            first = j->deadline;
    if (first == s->deadline_armed)
        return;
    ev_timer_stop(s->loop, &s->deadline_timer);
    s->deadline_armed = first;
    if (first > 0) {
        double in = first - mono_s();
        ev_timer_set(&s->deadline_timer, in > 0 ? in : 0, 0);
        ev_timer_start(s->loop, &s->deadline_timer);
    }
}

static void on_deadline(struct ev_loop *loop, ev_timer *w, int revents)
{
    (void)loop;
    (void)revents;
    server *s = w->data;
    s->deadline_armed = 0;
    double now = mono_s();
    for (sp_job *j = s->inflight, *next; j; j = next) {
        next = j->next;
        if (j->cancel_reason != SP_JOB_CANCEL_NONE || j->deadline > now)
            continue;
        if (sp_pool_remove(s->pool, j) == 0) {
            /* never started: answered now */
            inflight_unlink(s, j);
            answer_timeout(s, j, "still queued");
            job_free(j);
        } else {
            /* running: the fitter stops within one generation; complete() answers */
            j->cancel_reason = SP_JOB_CANCEL_DEADLINE;
            sp_job_cancel(j);
            sp_log(SP_LOG_DEBUG, j->req.job, "deadline passed while running: stopping it");
        }
    }
    deadline_arm(s);
    maybe_finish(s);
}

/* The daemon's checks on a job's size before it is queued: its memory estimate (job.h)
 * against max_job_memory. 0 to go on; otherwise the request was refused. */
static int check_job_memory(server *s, const envelope *env, const sp_proto_request *req)
{
    size_t need = sp_job_memory_estimate(req, s->omp_threads);
    if (need <= s->cfg->max_job_memory)
        return 0;
    refuse(s, env, req->job, req->type, SP_PROTO_TOO_MUCH_MEMORY,
           "the job would need about %zu bytes (%zu points), over this daemon's max_job_memory "
           "of %zu bytes", need, req->n_points, s->cfg->max_job_memory);
    return -1;
}

/* A worker finished j: reply, cache, count, free. */
static void complete(server *s, sp_job *j)
{
    inflight_unlink(s, j);
    envelope env = job_envelope(j);
    const char *job = j->req.job;
    double ms = 1e3 * (mono_s() - j->t_received);
    int code = j->out.code;
    if (code == SP_PROTO_OK) {
        deliver(s, &env, &j->out.reply, job);
        sp_cache_put(s->cache, j->owner, j->owner_len, job, j->digest, &j->out.reply,
                     mono_s());
        s->stats.done++;
        sp_stats_latency(&s->stats, ms);
        sp_log(SP_LOG_INFO, job, "%s %s: %zu points, done in %.1f ms (models generation %lu)",
               sp_proto_type_name(j->req.type), j->req.template_name, j->req.n_points, ms,
               j->models->generation);
    } else if (code == SP_PROTO_CANCELED && j->cancel_reason == SP_JOB_CANCEL_DEADLINE) {
        answer_timeout(s, j, "running");
    } else if (code == SP_PROTO_CANCELED) {
        char msg[SP_PROTO_MESSAGE_MAX];
        send_job_error(s, j, code, cancel_message(s, j->cancel_reason, msg, sizeof msg));
        s->stats.canceled++;
        sp_log(SP_LOG_INFO, job, "%s canceled after %.1f ms: %s", sp_proto_type_name(j->req.type),
               ms, msg);
    } else {
        /* What the input decides again on a retry is cached like a result; a failure of the
         * daemon's own (no memory) is not, so that a retry may succeed. */
        sp_proto_msg m = {0};
        sp_proto_error perr;
        if (sp_proto_encode_error(job, j->req.type, code, j->out.message, -1, &m, &perr))
            sp_log(SP_LOG_ERROR, job, "cannot encode an error reply: %s", perr.msg);
        else
            deliver(s, &env, &m, job);
        if (code != SP_PROTO_INTERNAL && m.n)
            sp_cache_put(s->cache, j->owner, j->owner_len, job, j->digest, &m, mono_s());
        sp_proto_msg_clear(&m);
        s->stats.failed++;
        sp_log(SP_LOG_WARN, job, "%s failed after %.1f ms: %s: %s",
               sp_proto_type_name(j->req.type), ms, sp_proto_code_name(code), j->out.message);
    }
    job_free(j);
}

static void on_done(struct ev_loop *loop, ev_async *w, int revents)
{
    (void)loop;
    (void)revents;
    server *s = w->data;
    sp_job *j;
    while ((j = sp_pool_take_done(s->pool)))
        complete(s, j);
    maybe_finish(s);
}

static void wake_loop(void *arg)
{
    server *s = arg;
    ev_async_send(s->loop, &s->done_async);
}

/* ------------------------------------------------------------------ requests */

static void answer_ping(server *s, const envelope *env, const sp_proto_request *req)
{
    sp_proto_ping_reply r = {.protocol = SP_PROTO_VERSION};
    snprintf(r.server, sizeof r.server, "scanparsed");
    snprintf(r.version, sizeof r.version, "%s", SP_SCANPARSE_VERSION);
    sp_proto_msg m = {0};
    sp_proto_error perr;
    if (sp_proto_encode_ping_reply(req->job, &r, &m, &perr)) {
        send_error(s, env, req->job, req->type, perr.code, perr.msg, NULL);
        return;
    }
    send_msg(s, env, &m, req->job);
    sp_proto_msg_clear(&m);
}

static void answer_status(server *s, const envelope *env, const sp_proto_request *req)
{
    sp_proto_status_reply *r = calloc(1, sizeof *r);
    if (!r) {
        send_error(s, env, req->job, req->type, SP_PROTO_INTERNAL, "no memory for status", NULL);
        return;
    }
    snprintf(r->server, sizeof r->server, "scanparsed");
    snprintf(r->version, sizeof r->version, "%s", SP_SCANPARSE_VERSION);
    r->protocol = SP_PROTO_VERSION;
    r->pid = (long)getpid();
    r->uptime_s = mono_s() - s->t0_mono;
    r->draining = s->draining;
    r->workers = s->workers;
    r->omp_threads = s->omp_threads;
    r->queue_capacity = s->cfg->queue_length;
    sp_pool_counts(s->pool, &r->queued, &r->running);
    const sp_stats *st = &s->stats;
    r->received = st->received;
    r->accepted = st->accepted;
    r->done = st->done;
    r->failed = st->failed;
    r->rejected = st->rejected;
    r->busy = st->busy;
    r->cached = st->cached;
    r->canceled = st->canceled;
    r->latency_count = (int)st->n_latency;
    sp_stats_percentiles(st, &r->p50_ms, &r->p90_ms, &r->p99_ms, &r->max_ms);
    const sp_modelset *m = s->models;
    snprintf(r->models_dir, sizeof r->models_dir, "%s", m->dir);
    snprintf(r->models_version, sizeof r->models_version, "%s", m->version);
    r->models_generation = m->generation;
    r->models_files = m->n_files;
    r->models_templates = m->catalogue.n_templates;
    r->models_families = m->catalogue.n_families;
    r->models_loaded_at = m->loaded_at;
    r->has_last_reload = s->has_last_reload;
    r->last_reload = s->last_reload;
    r->max_points = s->cfg->max_points;
    r->max_message_bytes = s->cfg->max_message_bytes;
    r->max_jobs_per_peer = s->cfg->max_jobs_per_peer;
    r->reply_cache_s = s->cfg->reply_cache_s;
    r->job_deadline_s = s->cfg->job_deadline_s;
    r->max_deadline_s = s->cfg->max_deadline_s;
    r->max_job_memory = s->cfg->max_job_memory;
    r->timed_out = st->timed_out;
    r->replies_dropped = st->replies_dropped;
    r->pending_reply_bytes = s->pending_total;
    r->cache_entries = sp_cache_entries(s->cache);
    r->cache_bytes = sp_cache_bytes(s->cache);
    static const int types[] = {SP_PROTO_T_PING, SP_PROTO_T_STATUS, SP_PROTO_T_CANCEL,
                                SP_PROTO_T_FIT, SP_PROTO_T_PARSE, SP_PROTO_T_SCENE};
    for (size_t i = 0; i < sizeof types / sizeof types[0]; i++)
        if (types[i] <= SP_PROTO_T_CANCEL ||
            (sp_job_function(types[i]) &&
             ((types[i] != SP_PROTO_T_PARSE && types[i] != SP_PROTO_T_SCENE) || s->models->recovery)))
            r->capabilities[r->n_capabilities++] = types[i];
    sp_proto_msg msg = {0};
    sp_proto_error perr;
    if (sp_proto_encode_status_reply(req->job, r, &msg, &perr))
        send_error(s, env, req->job, req->type, perr.code, perr.msg, NULL);
    else
        send_msg(s, env, &msg, req->job);
    sp_proto_msg_clear(&msg);
    free(r);
}

static void answer_cancel(server *s, const envelope *env, const sp_proto_request *req)
{
    sp_proto_cancel_reply r = {.state = SP_PROTO_CANCEL_NOT_FOUND};
    sp_job *j = inflight_find(s, env, req->target);
    if (j && sp_pool_remove(s->pool, j) == 0) {
        /* Never started: answered now, under its own id, before the cancel reply. */
        inflight_unlink(s, j);
        send_job_error(s, j, SP_PROTO_CANCELED, "canceled by request before it started");
        s->stats.canceled++;
        sp_log(SP_LOG_INFO, j->req.job, "canceled while queued");
        job_free(j);
        r.state = SP_PROTO_CANCEL_QUEUED;
    } else if (j) {
        j->cancel_reason = SP_JOB_CANCEL_REQUEST;
        sp_job_cancel(j);
        sp_log(SP_LOG_INFO, j->req.job, "cancel requested while running");
        r.state = SP_PROTO_CANCEL_RUNNING;
    }
    sp_proto_msg m = {0};
    sp_proto_error perr;
    if (sp_proto_encode_cancel_reply(req->job, &r, &m, &perr))
        send_error(s, env, req->job, req->type, perr.code, perr.msg, NULL);
    else
        send_msg(s, env, &m, req->job);
    sp_proto_msg_clear(&m);
    maybe_finish(s);
}

/* A valid fit or parse request: the daemon's own checks (PROTOCOL.md section 5, in that
 * order), then the queue. req is moved into the job on success. */
static void admit(server *s, const envelope *env, sp_proto_request *req,
                  const sp_proto_frame *frames, int n_frames, double t_received)
{
    const char *job = req->job;
    uint64_t digest = sp_proto_digest(frames, n_frames);
    sp_cache_hit *hit = sp_cache_find(s->cache, env->owner, env->owner_len, job, mono_s());
    if (hit) {
        if (hit->digest != digest) {
            refuse(s, env, job, req->type, SP_PROTO_JOB_ID_REUSED,
                   "job id %s was used by this peer for a different request within the last "
                   "%g s; use a new id", job, s->cfg->reply_cache_s);
        } else if (send_msg(s, env, &hit->reply, job) == 0) {
            /* Asked again by its owner: answered again, also on the connection the first
             * copy went to (the client asks because it does not have it; our clients drop
             * a copy of a job they no longer wait for). A retry that comes while the job
             * is still running is bound to it instead (below), so a stalled daemon does
             * not answer twice. */
            s->stats.cached++;
            sp_log(SP_LOG_INFO, job, "answered from the reply cache (a retry)");
        }
        return;
    }
    sp_job *running = inflight_find(s, env, job);
    if (running && running->digest != digest) {
        refuse(s, env, job, req->type, SP_PROTO_JOB_ID_REUSED,
               "job %s of this peer is in flight for a different request (another digest); "
               "use a new id", job);
        return;
    }
    if (running) {
        /* the same request again (a retry): its reply goes where the retry came from */
        job_bind(running, env);
        refuse(s, env, job, req->type, SP_PROTO_JOB_RUNNING,
               "job %s of this peer is still in flight; its reply will follow", job);
        return;
    }
    if (s->draining) {
        refuse(s, env, job, req->type, SP_PROTO_SHUTTING_DOWN,
               "the daemon is stopping and takes no new jobs");
        return;
    }
    const sp_template *tmpl = NULL;
    if (req->type == SP_PROTO_T_FIT) {
        tmpl = sp_catalogue_template(&s->models->catalogue, req->template_name);
        if (!tmpl) {
            refuse(s, env, job, req->type, SP_PROTO_UNKNOWN_TEMPLATE,
                   "template \"%s\" is not in the catalogue (%d templates, models generation %lu)",
                   req->template_name, s->models->catalogue.n_templates, s->models->generation);
            return;
        }
    }
    if (req->type == SP_PROTO_T_PARSE && req->family[0] &&
        !sp_catalogue_family(&s->models->catalogue, req->family)) {
        refuse(s, env, job, req->type, SP_PROTO_UNKNOWN_FAMILY,
               "family \"%s\" is not in the catalogue (%d families)", req->family,
               s->models->catalogue.n_families);
        return;
    }
    for (int k = 0; req->type == SP_PROTO_T_SCENE && k < req->n_boxes; k++)
        if (req->boxes[k].family[0] && !sp_catalogue_family(&s->models->catalogue, req->boxes[k].family)) {
            refuse(s, env, job, req->type, SP_PROTO_UNKNOWN_FAMILY,
                   "boxes[%d].family \"%s\" is not in the catalogue (%d families)", k,
                   req->boxes[k].family, s->models->catalogue.n_families);
            return;
        }
    if ((req->type == SP_PROTO_T_PARSE || req->type == SP_PROTO_T_SCENE) && !s->models->recovery) {
        refuse(s, env, job, req->type, SP_PROTO_UNAVAILABLE,
               "the model set %s is a bare template folder: parse needs a model folder with "
               "clusters.db (make models; --models models)", s->models->dir);
        return;
    }
    sp_job_fn fn = sp_job_function(req->type);
    if (!fn) {
        refuse(s, env, job, req->type, SP_PROTO_UNAVAILABLE,
               "this daemon was built without the recovery stage: %s is not available (fit is)",
               sp_proto_type_name(req->type));
        return;
    }
    if (check_job_memory(s, env, req))
        return;
    int mine = inflight_of_owner(s, env);
    if (mine >= s->cfg->max_jobs_per_peer) {
        refuse(s, env, job, req->type, SP_PROTO_TOO_MANY_JOBS,
               "this peer has %d jobs in flight, limit %d", mine, s->cfg->max_jobs_per_peer);
        return;
    }
    if (s->n_inflight >= s->workers + s->cfg->queue_length) {
        refuse(s, env, job, req->type, SP_PROTO_BUSY,
               "the job queue is full (%d queued, %d workers busy)", s->cfg->queue_length,
               s->workers);
        return;
    }
    sp_job *j = calloc(1, sizeof *j);
    if (!j) {
        refuse(s, env, job, req->type, SP_PROTO_INTERNAL, "no memory for a job");
        return;
    }
    job_bind(j, env);
    memcpy(j->owner, env->owner, env->owner_len);
    j->owner_len = env->owner_len;
    j->digest = digest;
    j->t_received = t_received;
    j->deadline = t_received + (req->deadline_ms > 0 ? 1e-3 * (double)req->deadline_ms
                                                     : s->cfg->job_deadline_s);
    j->req = *req;
    req->xyz = NULL; /* moved */
    req->n_points = 0;
    j->models = sp_modelset_ref(s->models);
    j->tmpl = tmpl;
    j->fn = fn;
    inflight_link(s, j);
    s->stats.accepted++;
    sp_log(SP_LOG_DEBUG, j->req.job, "queued %s: %zu points (%d in flight)",
           sp_proto_type_name(j->req.type), j->req.n_points, s->n_inflight);
    sp_pool_submit(s->pool, j);
    deadline_arm(s);
}

typedef struct {
    zmq_msg_t part[MAX_PARTS];
    int n;          /* parts kept */
    int extra;      /* parts past MAX_PARTS, read and dropped */
    int dropped;    /* parts past max_message_bytes, read and dropped */
    size_t bytes;   /* of every part after the routing id */
    int fd;         /* the connection it came on (ZMQ_SRCFD), and its generation then */
    unsigned gen;
    char user[64];  /* ZAP's User-Id: the CURVE key (Z85); "" without CURVE */
} incoming;

/* Reads one whole message (all its parts). -1 when none was waiting. */
static int receive(server *s, incoming *in)
{
    in->n = in->extra = in->dropped = 0;
    in->bytes = 0;
    in->fd = -1;
    in->gen = 0;
    in->user[0] = '\0';
    int more = 1;
    while (more) {
        zmq_msg_t scratch, *m = in->n < MAX_PARTS ? &in->part[in->n] : &scratch;
        zmq_msg_init(m);
        if (zmq_msg_recv(m, s->sock, ZMQ_DONTWAIT) < 0) {
            zmq_msg_close(m);
            return in->n ? 0 : -1; /* a message arrives whole, so only the first can fail */
        }
        more = zmq_msg_more(m);
        if (in->n == 1) {
            /* The connection's metadata, from the first frame after the routing id (libzmq
             * leaves it off a routing id it prefetched for ZMQ_EVENTS): its descriptor,
             * and with CURVE the User-Id ZAP gave it. */
            const char *uid = zmq_msg_gets(m, "User-Id");
            snprintf(in->user, sizeof in->user, "%s", uid ? uid : "");
            in->fd = zmq_msg_get(m, ZMQ_SRCFD);
            conn_events(s); /* the connect event came before the message */
            in->gen = in->fd >= 0 && in->fd < s->conn_cap ? s->conn_gen[in->fd] : 0;
            if (in->user[0] && in->fd >= 0 && in->fd < s->conn_cap)
                snprintf(s->conn_key[in->fd], sizeof s->conn_key[0], "%.40s", in->user);
        }
        if (in->n > 0)
            in->bytes += zmq_msg_size(m);
        if (m != &scratch && in->n >= 4 && in->bytes > s->cfg->max_message_bytes) {
            /* past the limit: the rest of the message is counted and let go at once (what
             * is kept, the envelope and the header, still names the job in the refusal) */
            zmq_msg_close(m);
            in->dropped++;
            continue;
        }
        if (m == &scratch) {
            in->extra++;
            zmq_msg_close(m);
        } else {
            in->n++;
        }
    }
    return 0;
}

static void release(incoming *in)
{
    for (int i = 0; i < in->n; i++)
        zmq_msg_close(&in->part[i]);
    in->n = 0;
}

static int is_empty_part(const incoming *in, int i)
{
    return i < in->n && zmq_msg_size(&in->part[i]) == 0;
}

/* Splits the routing frames off a message; returns the index of its first frame after them.
 * A broker hop is only looked for when the daemon connects to brokers, and only where a
 * second routing id and the delimiter follow: a direct client's header frame is JSON and
 * never empty, so [peer, header, ...] cannot be taken for one. */
static int from_broker(const server *s, const zmq_msg_t *id)
{
    for (int i = 0; i < s->n_broker_ids; i++)
        if (zmq_msg_size((zmq_msg_t *)id) == sizeof s->broker_id[i] &&
            memcmp(zmq_msg_data((zmq_msg_t *)id), s->broker_id[i], sizeof s->broker_id[i]) == 0)
            return 1;
    return 0;
}

/* The owner (see "owners and connections"): kind byte, then the key or routing id. */
static void set_owner(envelope *env, char kind, const void *id, size_t n)
{
    if (n > SP_JOB_OWNER_MAX - 1)
        n = SP_JOB_OWNER_MAX - 1;
    env->owner[0] = (unsigned char)kind;
    memcpy(env->owner + 1, id, n);
    env->owner_len = n + 1;
}

/* A hop is only read from the daemon's own broker connections (their routing ids are
 * random and its own), and only where a second routing id and the delimiter follow; a
 * direct client that sends [id, "", header] the other way round is a direct client. */
static int read_envelope(const server *s, incoming *in, envelope *env)
{
    zmq_msg_t *p = in->part;
    memset(env, 0, sizeof *env);
    env->peer = zmq_msg_data(&p[0]);
    env->peer_len = zmq_msg_size(&p[0]);
    env->conn_fd = in->fd;
    env->conn_gen = in->gen;
    if (in->user[0])
        set_owner(env, 'k', in->user, strlen(in->user));
    else
        set_owner(env, 'd', env->peer, env->peer_len);
    if (is_empty_part(in, 1)) {
        env->delimiter = 1;
        return 2;
    }
    if (from_broker(s, &p[0]) && in->n > 2 && is_empty_part(in, 2) &&
        zmq_msg_size(&p[1]) <= sizeof ((sp_job *)0)->peer && zmq_msg_size(&p[1]) > 0) {
        env->hop = env->peer;
        env->hop_len = env->peer_len;
        env->peer = zmq_msg_data(&p[1]);
        env->peer_len = zmq_msg_size(&p[1]);
        env->delimiter = 1;
        set_owner(env, 'b', env->peer, env->peer_len);
        return 3;
    }
    return 1;
}

static void handle_message(server *s, incoming *in)
{
    double t_received = mono_s();
    s->stats.received++;
    if (s->zap && in->user[0] && !sp_zap_key_allowed(s->zap, in->user)) {
        /* a key taken off the allow-list after its connection was let in: not served */
        conn_cut(s, in->fd, "its CURVE key is no longer on the allow-list");
        return;
    }
    envelope env;
    int first = read_envelope(s, in, &env);
    sp_proto_frame frames[MAX_PARTS];
    int nf = 0;
    for (int i = first; i < in->n; i++)
        frames[nf++] = (sp_proto_frame){zmq_msg_data(&in->part[i]), zmq_msg_size(&in->part[i])};
    char job[SP_PROTO_JOB_MAX + 1] = "";
    int type = SP_PROTO_T_NONE;
    if (nf > 0)
        sp_proto_peek_request(&frames[0], job, &type);
    int total = nf + in->extra + in->dropped;
    if (total > SP_PROTO_MAX_FRAMES + 1) {
        refuse(s, &env, job, type, SP_PROTO_BAD_FRAMES, "%d frames, at most %d (a header and %d "
               "payload frames)", total, SP_PROTO_MAX_FRAMES + 1, SP_PROTO_MAX_FRAMES);
        return;
    }
    if (in->bytes > s->cfg->max_message_bytes) {
        refuse(s, &env, job, type, SP_PROTO_TOO_LARGE, "message of %zu bytes, limit %zu",
               in->bytes, s->cfg->max_message_bytes);
        return;
    }
    sp_proto_limits lim = {.max_points = s->cfg->max_points,
                           .max_deadline_ms = (long)(1e3 * s->cfg->max_deadline_s)};
    sp_proto_request req;
    sp_proto_error perr;
    if (sp_proto_decode_request(frames, nf, &lim, &req, &perr)) {
        refuse(s, &env, req.job, req.type, perr.code, "%s", perr.msg);
        return;
    }
    switch (req.type) {
    case SP_PROTO_T_PING:
        answer_ping(s, &env, &req);
        break;
    case SP_PROTO_T_STATUS:
        answer_status(s, &env, &req);
        break;
    case SP_PROTO_T_CANCEL:
        answer_cancel(s, &env, &req);
        break;
    default:
        admit(s, &env, &req, frames, nf, t_received);
        break;
    }
    sp_proto_request_clear(&req);
}

/* ------------------------------------------------------------------ the socket in libev */

static int zmq_events(server *s)
{
    int ev = 0;
    size_t len = sizeof ev;
    if (zmq_getsockopt(s->sock, ZMQ_EVENTS, &ev, &len))
        return 0;
    return ev;
}

static int mon_events(server *s)
{
    int ev = 0;
    size_t len = sizeof ev;
    if (!s->mon || zmq_getsockopt(s->mon, ZMQ_EVENTS, &ev, &len))
        return 0;
    return ev;
}

/* The monitor's events are read every pass as well: libzmq's I/O thread sends them and
 * would wait if they piled up (the monitor PAIR's queue is unbounded on this side, so it
 * does not, but a burst of connections is then memory until read). */
static void on_prepare(struct ev_loop *loop, ev_prepare *w, int revents)
{
    (void)revents;
    server *s = w->data;
    if ((zmq_events(s) & ZMQ_POLLIN) || (mon_events(s) & ZMQ_POLLIN)) {
        ev_idle_start(loop, &s->idle);
    } else {
        ev_io_start(loop, &s->io);
        if (s->mon)
            ev_io_start(loop, &s->mon_io);
    }
}

static void on_check(struct ev_loop *loop, ev_check *w, int revents)
{
    (void)revents;
    server *s = w->data;
    ev_io_stop(loop, &s->io);
    ev_io_stop(loop, &s->mon_io);
    ev_idle_stop(loop, &s->idle);
    conn_events(s);
    for (int budget = SP_SERVER_READ_BUDGET; budget > 0 && (zmq_events(s) & ZMQ_POLLIN); budget--) {
        incoming in;
        if (receive(s, &in))
            break;
        handle_message(s, &in);
        release(&in);
    }
}

/* These two only wake the loop; the check watcher does the work. */
static void on_idle(struct ev_loop *loop, ev_idle *w, int revents)
{
    (void)loop;
    (void)w;
    (void)revents;
}

static void on_io(struct ev_loop *loop, ev_io *w, int revents)
{
    (void)loop;
    (void)w;
    (void)revents;
}

/* ------------------------------------------------------------------ reload */

/* What a new model set would lose of the running one, or NULL: the recovery models, or
 * the classifier (a reload must not degrade parse silently, e.g. when net.weights went). */
static const char *lost_component(const sp_modelset *old, const sp_modelset *new_set)
{
    if (old->recovery && !new_set->recovery)
        return "the recovery models (clusters.db)";
    if (old->recovery && sp_models_has_classifier(old->recovery) &&
        !sp_models_has_classifier(new_set->recovery))
        return "the classifier (net.weights)";
    return NULL;
}

static void on_reload_deadline(struct ev_loop *loop, ev_timer *w, int revents)
{
    (void)loop;
    (void)revents;
    server *s = w->data;
    if (!s->loading || s->load_abandoned)
        return;
    s->load_abandoned = 1;
    s->has_last_reload = 1;
    s->last_reload.at = wall_s();
    s->last_reload.ok = 0;
    snprintf(s->last_reload.error, sizeof s->last_reload.error, "still loading after %g s "
             "(reload_timeout_s): given up; generation %lu keeps serving", s->cfg->reload_timeout_s,
             s->models->generation);
    sp_log(SP_LOG_ERROR, NULL, "reload of %s: %s", s->cfg->models, s->last_reload.error);
    sd_notifyf(0, "READY=1\nSTATUS=serving generation %lu; the last reload was given up",
               s->models->generation);
}

static void *loader_main(void *arg)
{
    server *s = arg;
    s->loaded = NULL;
    s->load_err.code = 0;
    s->load_err.msg[0] = '\0';
    sp_modelset_load(s->cfg->models, s->cfg->collection, s->load_generation, &s->loaded,
                     &s->load_err);
    ev_async_send(s->loop, &s->reload_async);
    return NULL;
}

static unsigned long long mono_usec(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (unsigned long long)ts.tv_sec * 1000000ull + (unsigned long long)ts.tv_nsec / 1000;
}

static void start_reload(server *s)
{
    s->load_generation = s->models->generation + 1;
    sd_notifyf(0, "RELOADING=1\nMONOTONIC_USEC=%llu\nSTATUS=loading models from %s", mono_usec(),
               s->cfg->models);
    sp_log(SP_LOG_INFO, NULL, "SIGHUP: loading models from %s beside generation %lu",
           s->cfg->models, s->models->generation);
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, &old);
    int rc = pthread_create(&s->loader, NULL, loader_main, s);
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (rc) {
        sp_log(SP_LOG_ERROR, NULL, "reload: cannot start the loader thread: %s", strerror(rc));
        sd_notify(0, "READY=1\nSTATUS=reload failed: no loader thread");
        return;
    }
    s->loading = 1;
    s->load_started = mono_s();
    ev_timer_set(&s->reload_timer, s->cfg->reload_timeout_s, 0);
    ev_timer_start(s->loop, &s->reload_timer);
}

static void on_reload_done(struct ev_loop *loop, ev_async *w, int revents)
{
    (void)loop;
    (void)revents;
    server *s = w->data;
    if (!s->loading)
        return;
    pthread_join(s->loader, NULL);
    s->loading = 0;
    ev_timer_stop(s->loop, &s->reload_timer);
    if (s->load_abandoned) {
        /* given up on at its deadline and answered then: what it loaded is not used */
        s->load_abandoned = 0;
        sp_log(SP_LOG_WARN, NULL, "the reload given up on after %.0f s has ended; its result "
               "is dropped", mono_s() - s->load_started);
        sp_modelset_unref(&s->loaded);
        if (s->reload_again) {
            s->reload_again = 0;
            start_reload(s);
        }
        return;
    }
    s->has_last_reload = 1;
    s->last_reload.at = wall_s();
    const char *lost = s->loaded ? lost_component(s->models, s->loaded) : NULL;
    if (lost && !s->cfg->allow_degraded_reload) {
        snprintf(s->load_err.msg, sizeof s->load_err.msg, "the new model set lacks %s, which "
                 "generation %lu has: not swapped in (allow_degraded_reload = true accepts "
                 "such a reload)", lost, s->models->generation);
        sp_modelset_unref(&s->loaded);
    } else if (lost) {
        sp_log(SP_LOG_WARN, NULL, "reload: the new model set lacks %s; taken as asked "
               "(allow_degraded_reload)", lost);
    }
    if (s->loaded) {
        sp_modelset *old = s->models;
        int holders = old->refs - 1;
        s->models = s->loaded;
        s->loaded = NULL;
        s->last_reload.ok = 1;
        s->last_reload.error[0] = '\0';
        sp_log(SP_LOG_INFO, NULL, "reloaded models from %s: generation %lu, %s, %d templates; "
               "%d job%s in flight finish on generation %lu", s->models->dir,
               s->models->generation, s->models->version, s->models->catalogue.n_templates,
               holders, holders == 1 ? "" : "s", old->generation);
        sp_modelset_unref(&old);
        sd_notifyf(0, "READY=1\nSTATUS=serving, models generation %lu (%s)", s->models->generation,
                   s->models->version);
    } else {
        s->last_reload.ok = 0;
        snprintf(s->last_reload.error, sizeof s->last_reload.error, "%s", s->load_err.msg);
        sp_log(SP_LOG_ERROR, NULL, "reload of %s failed; generation %lu (%s) keeps serving: %s",
               s->cfg->models, s->models->generation, s->models->version, s->load_err.msg);
        sd_notifyf(0, "READY=1\nSTATUS=serving generation %lu; the last reload failed: %s",
                   s->models->generation, s->load_err.msg);
    }
    if (s->reload_again) {
        s->reload_again = 0;
        start_reload(s);
    }
}

/* SIGHUP re-reads the CURVE allow-list too (a bad file keeps the old list). */
static void reload_allow_list(server *s)
{
    if (!s->zap)
        return;
    sp_error err = {0};
    size_t n;
    unsigned long a, d;
    if (sp_zap_reload(s->zap, &err)) {
        sp_log(SP_LOG_ERROR, NULL, "SIGHUP: the allow-list was not reloaded, the old one stays: "
               "%s", err.msg);
        return;
    }
    sp_zap_counts(s->zap, &n, &a, &d);
    sp_log(SP_LOG_INFO, NULL, "SIGHUP: allow-list %s reloaded: %zu key%s", s->cfg->curve_allow_file,
           n, n == 1 ? "" : "s");
    /* the connections of keys no longer on it are cut now, not at their next message */
    conn_events(s);
    int cut = 0;
    for (int fd = 0; fd < s->conn_cap; fd++)
        if (s->conn_up[fd] && s->conn_key[fd][0] && !sp_zap_key_allowed(s->zap, s->conn_key[fd])) {
            conn_cut(s, fd, "its CURVE key was taken off the allow-list (SIGHUP)");
            s->conn_key[fd][0] = '\0';
            cut++;
        }
    if (cut)
        sp_log(SP_LOG_INFO, NULL, "SIGHUP: %d connection%s of revoked keys closed", cut,
               cut == 1 ? "" : "s");
}

static void on_sighup(struct ev_loop *loop, ev_signal *w, int revents)
{
    (void)loop;
    (void)revents;
    server *s = w->data;
    reload_allow_list(s);
    if (s->loading) {
        s->reload_again = 1; /* the files may have changed after the loader read them */
        sp_log(SP_LOG_INFO, NULL, "SIGHUP: a reload is running (for %.0f s%s); another follows "
               "it", mono_s() - s->load_started, s->load_abandoned ? ", given up on" : "");
        return;
    }
    start_reload(s);
}

/* ------------------------------------------------------------------ stopping */

static void on_sigterm(struct ev_loop *loop, ev_signal *w, int revents)
{
    (void)revents;
    server *s = w->data;
    if (s->draining) {
        sp_log(SP_LOG_INFO, NULL, "%s again: still stopping, %d job%s in flight",
               w->signum == SIGINT ? "SIGINT" : "SIGTERM", s->n_inflight, s->n_inflight == 1 ? "" : "s");
        return;
    }
    s->draining = 1;
    sd_notify(0, "STOPPING=1");
    sp_log(SP_LOG_INFO, NULL, "%s: stopping; %d job%s in flight get %g s to finish",
           w->signum == SIGINT ? "SIGINT" : "SIGTERM", s->n_inflight, s->n_inflight == 1 ? "" : "s",
           s->cfg->drain_timeout_s);
    ev_timer_set(&s->drain_timer, s->cfg->drain_timeout_s, 0);
    ev_timer_start(loop, &s->drain_timer);
    maybe_finish(s);
}

static void on_drain_deadline(struct ev_loop *loop, ev_timer *w, int revents)
{
    (void)revents;
    server *s = w->data;
    sp_log(SP_LOG_WARN, NULL, "drain deadline (%g s) passed: canceling %d job%s",
           s->cfg->drain_timeout_s, s->n_inflight, s->n_inflight == 1 ? "" : "s");
    char msg[SP_PROTO_MESSAGE_MAX];
    cancel_message(s, SP_JOB_CANCEL_DRAIN, msg, sizeof msg);
    for (sp_job *j = s->inflight, *next; j; j = next) {
        next = j->next;
        if (sp_pool_remove(s->pool, j) == 0) {
            inflight_unlink(s, j);
            send_job_error(s, j, SP_PROTO_CANCELED, msg);
            s->stats.canceled++;
            job_free(j);
        } else {
            j->cancel_reason = SP_JOB_CANCEL_DRAIN;
            sp_job_cancel(j);
        }
    }
    ev_timer_set(&s->grace_timer, SP_SERVER_STOP_GRACE_S, 0);
    ev_timer_start(loop, &s->grace_timer);
    maybe_finish(s);
}

static void on_grace(struct ev_loop *loop, ev_timer *w, int revents)
{
    (void)revents;
    server *s = w->data;
    sp_log(SP_LOG_ERROR, NULL, "%d job%s did not stop within %g s of being canceled; exiting "
           "without them", s->n_inflight, s->n_inflight == 1 ? "" : "s", SP_SERVER_STOP_GRACE_S);
    s->abandon = 1;
    s->exit_code = 1;
    ev_break(loop, EVBREAK_ALL);
}

/* When idle after work, hands freed heap back to the system (glibc keeps it otherwise, in
 * every worker thread's arena), so that a burst of large jobs or connections does not
 * leave the daemon's resident memory at its peak for months. */
static void trim_idle_memory(server *s)
{
    if (s->n_inflight || s->loading || s->stats.received == s->trimmed_at)
        return;
    s->trimmed_at = s->stats.received;
    malloc_trim(0);
}

static void on_tick(struct ev_loop *loop, ev_timer *w, int revents)
{
    (void)loop;
    (void)revents;
    server *s = w->data;
    sp_cache_prune(s->cache, mono_s());
    trim_idle_memory(s);
    uint64_t usec;
    if (sd_watchdog_enabled(0, &usec) > 0)
        sd_notify(0, "WATCHDOG=1");
}

/* ------------------------------------------------------------------ setup */

/* CURVE on every endpoint of the socket, with the ZAP handler checking client keys
 * against the allow-list: set up before the first bind. The secret key is held only in
 * this function's buffers and wiped after libzmq copied it. */
static int setup_curve(server *s)
{
    const sp_config *c = s->cfg;
    if (!c->curve_secret_key_file[0])
        return 0;
    sp_key_z85 pub, sec;
    sp_proto_error perr;
    if (sp_keys_read_secret(c->curve_secret_key_file, pub, sec, &perr)) {
        sp_log(SP_LOG_ERROR, NULL, "CURVE: %s", perr.msg);
        return -1;
    }
    unsigned char key[32];
    int ok = sp_keys_z85_valid(sec, key);
    memset(sec, 0, sizeof sec);
    sp_error err = {0};
    s->zap = ok ? sp_zap_start(s->zctx, c->curve_allow_file, &err) : NULL;
    if (!s->zap) {
        memset(key, 0, sizeof key);
        sp_log(SP_LOG_ERROR, NULL, "CURVE: %s", ok ? err.msg : "bad secret key");
        return -1;
    }
    int one = 1;
    int rc = zmq_setsockopt(s->sock, ZMQ_CURVE_SERVER, &one, sizeof one) ||
             zmq_setsockopt(s->sock, ZMQ_CURVE_SECRETKEY, key, sizeof key) ||
             zmq_setsockopt(s->sock, ZMQ_ZAP_DOMAIN, SP_ZAP_DOMAIN, strlen(SP_ZAP_DOMAIN));
    memset(key, 0, sizeof key);
    if (rc) {
        sp_log(SP_LOG_ERROR, NULL, "CURVE: zmq_setsockopt: %s", zmq_strerror(zmq_errno()));
        return -1;
    }
    size_t n_keys;
    unsigned long a, d;
    sp_zap_counts(s->zap, &n_keys, &a, &d);
    sp_log(SP_LOG_INFO, NULL, "CURVE on every endpoint: server key from %s, %zu client key%s "
           "allowed (%s)", c->curve_secret_key_file, n_keys, n_keys == 1 ? "" : "s",
           c->curve_allow_file);
    return 0;
}

static int open_socket(server *s)
{
    const sp_config *c = s->cfg;
    /* libzmq starts its I/O thread with the first socket: with every signal blocked, so
     * that SIGHUP and SIGTERM reach the loop's thread. */
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, &old);
    s->zctx = zmq_ctx_new();
    /* libzmq's own table of sockets (not connections) is sized by this: the daemon's
     * ROUTER, the ZAP handler's and the monitor's need few, but the default (1023) is
     * also where libzmq stops; keep it in step with the descriptors the process has. */
    struct rlimit rl;
    if (s->zctx && getrlimit(RLIMIT_NOFILE, &rl) == 0) {
        int n = rl.rlim_cur > 65536 ? 65536 : (int)rl.rlim_cur;
        if (n > 1023)
            zmq_ctx_set(s->zctx, ZMQ_MAX_SOCKETS, n);
    }
    s->sock = s->zctx ? zmq_socket(s->zctx, ZMQ_ROUTER) : NULL;
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (!s->sock) {
        sp_log(SP_LOG_ERROR, NULL, "zmq: %s", zmq_strerror(zmq_errno()));
        return -1;
    }
    int one = 1, linger = c->linger_ms, hwm = c->hwm, handshake = c->handshake_ms;
    int unbounded = 0; /* the monitor's queue: libzmq's I/O thread must never wait on it */
    /* A frame over the whole message's limit and a little more (the smaller of the limit
     * and 1 MiB, so that a frame just over it is still answered too_large) drops the
     * connection: libzmq's guard, checked before the frame is allocated. Frames under it
     * are counted as they are read, and a message over the limit is let go part by part
     * and answered too_large. libzmq hands a message over only whole and its
     * ZMQ_MAXMSGSIZE bounds each frame, not the message: that is the bound there is. */
    size_t slack = c->max_message_bytes < ((size_t)1 << 20) ? c->max_message_bytes
                                                            : ((size_t)1 << 20);
    int64_t maxmsg = (int64_t)(c->max_message_bytes + slack);
    struct {
        int opt;
        const void *val;
        size_t len;
        const char *name;
    } opts[] = {
        {ZMQ_ROUTER_MANDATORY, &one, sizeof one, "ROUTER_MANDATORY"},
        {ZMQ_MAXMSGSIZE, &maxmsg, sizeof maxmsg, "MAXMSGSIZE"},
        {ZMQ_LINGER, &linger, sizeof linger, "LINGER"},
        {ZMQ_SNDHWM, &hwm, sizeof hwm, "SNDHWM"},
        {ZMQ_RCVHWM, &hwm, sizeof hwm, "RCVHWM"},
        {ZMQ_TCP_KEEPALIVE, &one, sizeof one, "TCP_KEEPALIVE"},
        /* a connection that has not finished its handshake by then is dropped: idle ones
         * cannot sit on descriptors that clients need */
        {ZMQ_HANDSHAKE_IVL, &handshake, sizeof handshake, "HANDSHAKE_IVL"},
    };
    for (size_t i = 0; i < sizeof opts / sizeof opts[0]; i++)
        if (zmq_setsockopt(s->sock, opts[i].opt, opts[i].val, opts[i].len)) {
            sp_log(SP_LOG_ERROR, NULL, "zmq_setsockopt %s: %s", opts[i].name,
                   zmq_strerror(zmq_errno()));
            return -1;
        }
    if (c->heartbeat_ms > 0) {
        int ivl = c->heartbeat_ms, timeout = 3 * c->heartbeat_ms;
        if (zmq_setsockopt(s->sock, ZMQ_HEARTBEAT_IVL, &ivl, sizeof ivl) ||
            zmq_setsockopt(s->sock, ZMQ_HEARTBEAT_TIMEOUT, &timeout, sizeof timeout)) {
            sp_log(SP_LOG_ERROR, NULL, "zmq_setsockopt HEARTBEAT: %s", zmq_strerror(zmq_errno()));
            return -1;
        }
    }
    if (setup_curve(s))
        return -1;
    /* ROUTER_HANDOVER stays off (libzmq's default): a second connection that presents a
     * routing id in use is refused while the first lives, so a routing id never moves to
     * another socket under a job's feet. The monitor tells the loop when connections come
     * and go (see "owners and connections"); it is watched before the first bind. */
    if (zmq_socket_monitor(s->sock, "inproc://scanparsed-monitor",
                           ZMQ_EVENT_ACCEPTED | ZMQ_EVENT_CONNECTED | ZMQ_EVENT_DISCONNECTED) ||
        !(s->mon = zmq_socket(s->zctx, ZMQ_PAIR)) ||
        zmq_setsockopt(s->mon, ZMQ_RCVHWM, &unbounded, sizeof unbounded) ||
        zmq_connect(s->mon, "inproc://scanparsed-monitor")) {
        sp_log(SP_LOG_ERROR, NULL, "zmq socket monitor: %s", zmq_strerror(zmq_errno()));
        return -1;
    }
    for (int i = 0; i < c->n_endpoints; i++)
        if (zmq_bind(s->sock, c->endpoints[i])) {
            sp_log(SP_LOG_ERROR, NULL, "cannot bind %s: %s", c->endpoints[i],
                   zmq_strerror(zmq_errno()));
            return -1;
        }
    /* A broker's backend: libzmq reconnects by itself when the broker restarts. */
    for (int i = 0; i < c->n_connects; i++) {
        unsigned char *id = s->broker_id[s->n_broker_ids];
        id[0] = 0xff; /* never a C client's "sp-", and random after it */
        if (getrandom(id + 1, sizeof s->broker_id[0] - 1, 0) != (ssize_t)sizeof s->broker_id[0] - 1 ||
            zmq_setsockopt(s->sock, ZMQ_CONNECT_ROUTING_ID, id, sizeof s->broker_id[0])) {
            sp_log(SP_LOG_ERROR, NULL, "broker connection %s: no routing id: %s", c->connects[i],
                   strerror(errno));
            return -1;
        }
        s->n_broker_ids++;
        if (zmq_connect(s->sock, c->connects[i])) {
            sp_log(SP_LOG_ERROR, NULL, "cannot connect to %s: %s", c->connects[i],
                   zmq_strerror(zmq_errno()));
            return -1;
        }
    }
    return 0;
}

static void close_socket(server *s)
{
    if (s->sock)
        zmq_socket_monitor(s->sock, NULL, 0);
    if (s->mon)
        zmq_close(s->mon);
    s->mon = NULL;
    if (s->sock)
        zmq_close(s->sock); /* waits up to linger_ms for the last replies to leave */
    if (s->zctx)
        zmq_ctx_term(s->zctx); /* ends the ZAP handler's wait too */
    s->sock = s->zctx = NULL;
    sp_zap_stop(&s->zap);
}

int sp_server_run(const sp_config *cfg)
{
    server *s = calloc(1, sizeof *s);
    if (!s) {
        sp_log(SP_LOG_ERROR, NULL, "no memory");
        return 1;
    }
    s->cfg = cfg;
    s->t0_mono = mono_s();
    int rc = 1;
    long cores = sysconf(_SC_NPROCESSORS_ONLN);
    if (cores < 1)
        cores = 1;
    s->workers = cfg->workers > 0 ? cfg->workers : (int)cores;
    s->omp_threads = cfg->omp_threads > 0 ? cfg->omp_threads
                                          : (int)(cores / s->workers > 0 ? cores / s->workers : 1);
    if ((long)s->workers * s->omp_threads > cores)
        sp_log(SP_LOG_WARN, NULL, "%d workers x %d OpenMP threads is more than the %ld cores",
               s->workers, s->omp_threads, cores);
    signal(SIGPIPE, SIG_IGN);
    /* Descriptors: every connection holds one, and the soft limit is often 1,024 (so
     * 1,100 idle connections would leave no room for a ping). Up to the hard limit. */
    struct rlimit rl;
    if (getrlimit(RLIMIT_NOFILE, &rl) == 0 && rl.rlim_cur < rl.rlim_max) {
        rlim_t was = rl.rlim_cur;
        rl.rlim_cur = rl.rlim_max;
        if (setrlimit(RLIMIT_NOFILE, &rl) == 0)
            sp_log(SP_LOG_INFO, NULL, "open files: the soft limit raised from %llu to the hard "
                   "limit, %llu", (unsigned long long)was, (unsigned long long)rl.rlim_max);
        else
            sp_log(SP_LOG_WARN, NULL, "open files: cannot raise the soft limit %llu: %s",
                   (unsigned long long)was, strerror(errno));
    }

    sp_error err = {0};
    if (sp_modelset_load(cfg->models, cfg->collection, 1, &s->models, &err)) {
        sp_log(SP_LOG_ERROR, NULL, "cannot load models: %s", err.msg);
        goto out;
    }
    s->cache = sp_cache_new(cfg->reply_cache_entries, cfg->reply_cache_bytes, cfg->reply_cache_s);
    if (!s->cache) {
        sp_log(SP_LOG_ERROR, NULL, "no memory for the reply cache");
        goto out;
    }
    if (open_socket(s))
        goto out;
    int fd;
    size_t fdlen = sizeof fd;
    if (zmq_getsockopt(s->sock, ZMQ_FD, &fd, &fdlen)) {
        sp_log(SP_LOG_ERROR, NULL, "zmq ZMQ_FD: %s", zmq_strerror(zmq_errno()));
        goto out;
    }
    s->loop = ev_default_loop(EVFLAG_AUTO);
    if (!s->loop) {
        sp_log(SP_LOG_ERROR, NULL, "libev: no event loop");
        goto out;
    }
    ev_prepare_init(&s->prepare, on_prepare);
    ev_check_init(&s->check, on_check);
    ev_idle_init(&s->idle, on_idle);
    ev_io_init(&s->io, on_io, fd, EV_READ);
    int mon_fd = -1;
    size_t mon_fdlen = sizeof mon_fd;
    if (zmq_getsockopt(s->mon, ZMQ_FD, &mon_fd, &mon_fdlen)) {
        sp_log(SP_LOG_ERROR, NULL, "zmq monitor ZMQ_FD: %s", zmq_strerror(zmq_errno()));
        goto out;
    }
    ev_io_init(&s->mon_io, on_io, mon_fd, EV_READ);
    ev_async_init(&s->done_async, on_done);
    ev_async_init(&s->reload_async, on_reload_done);
    ev_signal_init(&s->sig_hup, on_sighup, SIGHUP);
    ev_signal_init(&s->sig_term, on_sigterm, SIGTERM);
    ev_signal_init(&s->sig_int, on_sigterm, SIGINT);
    ev_timer_init(&s->drain_timer, on_drain_deadline, 0, 0);
    ev_timer_init(&s->grace_timer, on_grace, 0, 0);
    ev_timer_init(&s->deadline_timer, on_deadline, 0, 0);
    ev_timer_init(&s->reload_timer, on_reload_deadline, 0, 0);
    uint64_t wd_usec = 0;
    double tick = 1.0;
    if (sd_watchdog_enabled(0, &wd_usec) > 0 && wd_usec / 2 < 1000000)
        tick = (double)wd_usec / 2e6;
    ev_timer_init(&s->tick, on_tick, tick, tick);
    s->prepare.data = s->check.data = s->done_async.data = s->reload_async.data = s;
    s->sig_hup.data = s->sig_term.data = s->sig_int.data = s;
    s->drain_timer.data = s->grace_timer.data = s->tick.data = s->deadline_timer.data = s;
    s->reload_timer.data = s;
    ev_prepare_start(s->loop, &s->prepare);
    ev_check_start(s->loop, &s->check);
    ev_async_start(s->loop, &s->done_async);
    ev_async_start(s->loop, &s->reload_async);
    ev_signal_start(s->loop, &s->sig_hup);
    ev_signal_start(s->loop, &s->sig_term);
    ev_signal_start(s->loop, &s->sig_int);
    ev_timer_start(s->loop, &s->tick);

    s->pool = sp_pool_new(s->workers, s->omp_threads, wake_loop, s, &err);
    if (!s->pool) {
        sp_log(SP_LOG_ERROR, NULL, "%s", err.msg);
        goto out;
    }
    char eps[2 * SP_CONFIG_MAX_ENDPOINTS * (SP_CONFIG_ENDPOINT_MAX + 12)] = "";
    for (int i = 0; i < cfg->n_endpoints + cfg->n_connects; i++) {
        if (i)
            strcat(eps, ", ");
        if (i < cfg->n_endpoints) {
            strcat(eps, cfg->endpoints[i]);
        } else {
            strcat(eps, "broker ");
            strcat(eps, cfg->connects[i - cfg->n_endpoints]);
        }
    }
    sp_log(SP_LOG_INFO, NULL, "scanparsed %s: listening on %s; %d workers x %d OpenMP threads, "
           "queue %d; models %s generation 1, %s, %d templates; parse %s", SP_SCANPARSE_VERSION,
           eps, s->workers, s->omp_threads, cfg->queue_length, cfg->models, s->models->version,
           s->models->catalogue.n_templates,
           s->models->recovery ? "available" : "unavailable (a bare template folder)");
    sd_notifyf(0, "READY=1\nSTATUS=serving on %s, models generation 1 (%s)", eps,
               s->models->version);

    ev_run(s->loop, 0);
    rc = s->exit_code;
    if (s->loading && !s->abandon) {
        /* A loader still reading (a file that hangs) must not hold the exit: the jobs are
         * answered, the thread ends with the process. */
        sp_log(SP_LOG_WARN, NULL, "a model reload is still running after %.0f s; exiting "
               "without waiting for it", mono_s() - s->load_started);
        s->abandon = 1;
    }

    if (s->abandon) {
        /* Workers are stuck in jobs that ignore their cancel flag: the replies sent so far
         * get linger_ms to leave, and the process ends without joining them. */
        close_socket(s);
        fflush(stderr);
        _exit(rc);
    }
out:
    if (s->loading) {
        pthread_join(s->loader, NULL);
        sp_modelset_unref(&s->loaded);
    }
    sp_pool_destroy(&s->pool);
    while (s->inflight) { /* only when setup failed after admission could start: none */
        sp_job *j = s->inflight;
        inflight_unlink(s, j);
        job_free(j);
    }
    close_socket(s);
    if (s->loop) {
        ev_loop_destroy(s->loop);
        s->loop = NULL;
    }
    sp_cache_destroy(&s->cache);
    sp_modelset_unref(&s->models);
    free(s->conn_gen);
    free(s->conn_up);
    free(s->conn_sent);
    free(s->conn_pend);
    free(s->conn_key);
    if (rc == 0)
        sp_log(SP_LOG_INFO, NULL, "stopped: %llu jobs done, %llu failed, %llu canceled, %llu "
               "refused", (unsigned long long)s->stats.done, (unsigned long long)s->stats.failed,
               (unsigned long long)s->stats.canceled,
               (unsigned long long)(s->stats.rejected + s->stats.busy));
    free(s);
    return rc;
}
