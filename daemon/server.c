#include "server.h"

#include <errno.h>
#include <malloc.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/random.h>
#include <sys/resource.h>
#include <systemd/sd-daemon.h>
#include <unistd.h>
#include <zmq.h>

#include "keys.h"
#include "log.h"
#include "serverimpl.h"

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
    srv_conn_events(s);
    for (int budget = SP_SERVER_READ_BUDGET; budget > 0 && (zmq_events(s) & ZMQ_POLLIN); budget--) {
        if (srv_handle_one(s))
            break;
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
    srv_maybe_finish(s);
}

static void on_drain_deadline(struct ev_loop *loop, ev_timer *w, int revents)
{
    (void)revents;
    server *s = w->data;
    sp_log(SP_LOG_WARN, NULL, "drain deadline (%g s) passed: canceling %d job%s",
           s->cfg->drain_timeout_s, s->n_inflight, s->n_inflight == 1 ? "" : "s");
    char msg[SP_PROTO_MESSAGE_MAX];
    srv_cancel_message(s, SP_JOB_CANCEL_DRAIN, msg, sizeof msg);
    for (sp_job *j = s->inflight, *next; j; j = next) {
        next = j->next;
        if (sp_pool_remove(s->pool, j) == 0) {
            srv_inflight_unlink(s, j);
            srv_send_job_error(s, j, SP_PROTO_CANCELED, msg);
            s->stats.canceled++;
            srv_job_free(j);
        } else {
            j->cancel_reason = SP_JOB_CANCEL_DRAIN;
            sp_job_cancel(j);
        }
    }
    ev_timer_set(&s->grace_timer, SP_SERVER_STOP_GRACE_S, 0);
    ev_timer_start(loop, &s->grace_timer);
    srv_maybe_finish(s);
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
    ev_async_init(&s->done_async, srv_on_done);
    ev_async_init(&s->reload_async, srv_on_reload_done);
    ev_signal_init(&s->sig_hup, srv_on_sighup, SIGHUP);
    ev_signal_init(&s->sig_term, on_sigterm, SIGTERM);
    ev_signal_init(&s->sig_int, on_sigterm, SIGINT);
    ev_timer_init(&s->drain_timer, on_drain_deadline, 0, 0);
    ev_timer_init(&s->grace_timer, on_grace, 0, 0);
    ev_timer_init(&s->deadline_timer, srv_on_deadline, 0, 0);
    ev_timer_init(&s->reload_timer, srv_on_reload_deadline, 0, 0);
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

    s->pool = sp_pool_new(s->workers, s->omp_threads, srv_wake_loop, s, &err);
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
           s->models->catalogue->n_templates,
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
        srv_inflight_unlink(s, j);
        srv_job_free(j);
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
