/* serverimpl.h - what the daemon's event loop shares between its files, private to them:
 * server.c (setup, the socket in libev, stopping), conn.c (owners, connections and
 * sending), inflight.c (the jobs in flight, their deadlines and completion), requests.c
 * (reading a message, ping, status, cancel, admission) and reload.c (SIGHUP).
 *
 * Owns: the types of the loop's state (server, envelope) and the declarations of the
 * functions those files call across each other (prefix srv_). Promises what server.h
 * promises: only the loop's thread calls any of them. Nothing outside those five files
 * includes it. */
#ifndef SP_DAEMON_SERVERIMPL_H
#define SP_DAEMON_SERVERIMPL_H

#include <ev.h>
#include <pthread.h>
#include <stddef.h>
#include <stdint.h>
#include <time.h>

#include "cache.h"
#include "config.h"
#include "job.h"
#include "modelset.h"
#include "pool.h"
#include "proto.h"
#include "stats.h"
#include "zap.h"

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
    /* Connections (see "owners and connections" in conn.c): the socket monitor's events
     * keep a generation per descriptor, bumped at every connect and disconnect. */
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

static inline double mono_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

/* conn.c: owners, connections, sending */
const char *srv_peer_name(const unsigned char *p, size_t n, char *buf, size_t cap);
void srv_conn_events(server *s);
void srv_conn_cut(server *s, int fd, const char *why);
int srv_same_owner(const unsigned char *a, size_t na, const unsigned char *b, size_t nb);
int srv_send_msg(server *s, const envelope *env, const sp_proto_msg *m, const char *job);
int srv_deliver(server *s, const envelope *env, const sp_proto_msg *m, const char *job);
void srv_send_error(server *s, const envelope *env, const char *job, int request_type,
                    int code, const char *message, sp_proto_msg *out);
void srv_refuse(server *s, const envelope *env, const char *job, int request_type, int code,
                const char *fmt, ...) __attribute__((format(printf, 6, 7)));

/* inflight.c: the jobs in flight, deadlines, completion */
void srv_inflight_link(server *s, sp_job *j);
void srv_inflight_unlink(server *s, sp_job *j);
sp_job *srv_inflight_find(server *s, const envelope *env, const char *job);
int srv_inflight_of_owner(server *s, const envelope *env);
void srv_job_free(sp_job *j);
void srv_job_bind(sp_job *j, const envelope *env);
void srv_send_job_error(server *s, const sp_job *j, int code, const char *message);
void srv_maybe_finish(server *s);
const char *srv_cancel_message(server *s, int reason, char *buf, size_t cap);
void srv_deadline_arm(server *s);
void srv_on_deadline(struct ev_loop *loop, ev_timer *w, int revents);
void srv_on_done(struct ev_loop *loop, ev_async *w, int revents);
void srv_wake_loop(void *arg);

/* requests.c: one message read and answered or admitted; -1 when none was waiting */
int srv_handle_one(server *s);

/* reload.c: SIGHUP (the model set beside the running one, the allow-list) */
void srv_on_reload_deadline(struct ev_loop *loop, ev_timer *w, int revents);
void srv_on_reload_done(struct ev_loop *loop, ev_async *w, int revents);
void srv_on_sighup(struct ev_loop *loop, ev_signal *w, int revents);

#endif
