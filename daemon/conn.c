/* conn.c - the daemon's owners, connections and sending: who a job belongs to, which
 * connection its reply may go back on, the bounds on replies waiting for slow readers,
 * revocation of connections whose CURVE key left the allow-list, and the error replies.
 * The owner and connection rules are in the comment below ("owners and connections").
 * Only the loop's thread calls these (serverimpl.h). */
#include <errno.h>
#include <linux/tcp.h> /* struct tcp_info with tcpi_bytes_acked (glibc's lacks it) */
#include <netinet/in.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <zmq.h>

#include "log.h"
#include "serverimpl.h"

/* A routing id for logs: as text when printable, else in hex. */
const char *srv_peer_name(const unsigned char *p, size_t n, char *buf, size_t cap)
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
void srv_conn_cut(server *s, int fd, const char *why)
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
void srv_conn_events(server *s)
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
    srv_conn_events(s);
    return fd >= 0 && fd < s->conn_cap && s->conn_up[fd] && s->conn_gen[fd] == gen;
}

int srv_same_owner(const unsigned char *a, size_t na, const unsigned char *b, size_t nb)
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
               srv_peer_name(env->peer, env->peer_len, pn, sizeof pn),
               e == EHOSTUNREACH ? "the peer has gone"
               : e == EAGAIN     ? "the peer's queue is full (hwm)"
                                 : zmq_strerror(e));
        return -1;
    }
    return 0;
}

int srv_send_msg(server *s, const envelope *env, const sp_proto_msg *m, const char *job)
{
    return send_frames(s, env, m->f, m->n, job);
}

/* A job's reply: on the connection it belongs to, while that is open (see above). 0 when
 * sent. */
int srv_deliver(server *s, const envelope *env, const sp_proto_msg *m, const char *job)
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
    int rc = srv_send_msg(s, env, m, job);
    if (rc == 0 && !env->hop_len)
        conn_pending(s, env->conn_fd);
    return rc;
}

/* Encodes and sends an error reply; out (may be NULL) keeps the encoded message. */
void srv_send_error(server *s, const envelope *env, const char *job, int request_type,
                    int code, const char *message, sp_proto_msg *out)
{
    sp_proto_msg m = {0};
    sp_proto_error perr;
    int retry = code == SP_PROTO_BUSY ? s->cfg->busy_retry_ms : -1;
    if (sp_proto_encode_error(job, request_type, code, message, retry, &m, &perr)) {
        sp_log(SP_LOG_ERROR, job, "cannot encode an error reply: %s", perr.msg);
        return;
    }
    srv_send_msg(s, env, &m, job);
    if (out)
        *out = m;
    else
        sp_proto_msg_clear(&m);
}

/* Refuses a request before it became a job: counted as busy or rejected, and logged. */
void srv_refuse(server *s, const envelope *env, const char *job, int request_type, int code,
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
           srv_peer_name(env->peer, env->peer_len, pn, sizeof pn),
           sp_proto_code_name(code), msg);
    srv_send_error(s, env, job, request_type, code, msg, NULL);
}
