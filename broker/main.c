/* scanparse-broker - one front endpoint for many scanparsed daemons (README, "Scaling out").
 *
 * Owns: a ZeroMQ context, a ROUTER socket clients talk to (the frontend), a DEALER socket
 * daemons connect to with `scanparsed --connect` (the backend), and libzmq's own
 * zmq_proxy_steerable between them. Requests go to the connected daemons in turn; each
 * reply finds its client by the routing ids the daemon echoes. Busy replies and the
 * clients' retries (the same job id) spread what one daemon cannot take.
 *
 * Promises: it holds no job state, so restarting it loses only what was on the wire (the
 * clients retry); SIGTERM or SIGINT stop the proxy cleanly and log how many messages went
 * each way. Signals are taken by a thread of their own with sigwait, which then steers
 * the proxy to terminate over an inproc control socket: no work in a signal handler. */
#include <errno.h>
#include <pthread.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <systemd/sd-daemon.h>
#include <zmq.h>

#include "log.h"
#include "proto.h"

#define CONTROL_ENDPOINT "inproc://scanparse-broker-control"
#define DEFAULT_FRONTEND "tcp://127.0.0.1:5557"
#define DEFAULT_BACKEND "tcp://127.0.0.1:5558"
#define ENDPOINT_MAX 256

typedef struct {
    const char *frontend, *backend;
    int hwm;
    int log_level;
} options;

static void usage(FILE *f)
{
    fprintf(f,
"usage: scanparse-broker [--frontend E] [--backend E] [--hwm N] [--log-level L] [--help]\n"
"                        [--version]\n"
"\n"
"Serves one front endpoint from many scanparsed daemons. Clients (scanparse, the client\n"
"library) connect to the frontend as they would to a daemon; daemons started with\n"
"`scanparsed --connect BACKEND` connect to the backend, from this machine or others,\n"
"and may come and go. Requests go to the daemons in turn; a daemon whose queue is full\n"
"answers busy and the client retries with the same job id.\n"
"\n"
"  --frontend E   bind E for clients: tcp://HOST:PORT or ipc://PATH (default %s)\n"
"  --backend E    bind E for daemons (default %s)\n"
"  --hwm N        messages queued per peer before the broker waits (default 1000)\n"
"  --log-level L  error, warn, info or debug (default info)\n"
"  --help, --version\n"
"\n"
"Exit status: 0 after SIGTERM or SIGINT, 1 when an endpoint cannot be bound, 2 for a bad\n"
"command line.\n",
            DEFAULT_FRONTEND, DEFAULT_BACKEND);
}

static int valid_endpoint(const char *e)
{
    size_t n = strlen(e);
    return n > 6 && n < ENDPOINT_MAX && (strncmp(e, "tcp://", 6) == 0 || strncmp(e, "ipc://", 6) == 0);
}

/* 0, or 2 after saying what is wrong (1 for --help and --version, which exit 0). */
static int parse_args(int argc, char **argv, options *o)
{
    *o = (options){DEFAULT_FRONTEND, DEFAULT_BACKEND, 1000, SP_LOG_INFO};
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (strcmp(a, "--help") == 0) {
            usage(stdout);
            return 1;
        }
        if (strcmp(a, "--version") == 0) {
            printf("scanparse-broker %s (protocol %d)\n", SP_SCANPARSE_VERSION, SP_PROTO_VERSION);
            return 1;
        }
        if (i + 1 >= argc) {
            fprintf(stderr, "scanparse-broker: %s: unknown, or without its value (see --help)\n", a);
            return 2;
        }
        const char *v = argv[++i];
        if (strcmp(a, "--frontend") == 0 || strcmp(a, "--backend") == 0) {
            if (!valid_endpoint(v)) {
                fprintf(stderr, "scanparse-broker: %s \"%s\": expected tcp://HOST:PORT or "
                        "ipc://PATH under %d characters\n", a, v, ENDPOINT_MAX);
                return 2;
            }
            if (a[2] == 'f')
                o->frontend = v;
            else
                o->backend = v;
        } else if (strcmp(a, "--hwm") == 0) {
            char *end;
            long n = strtol(v, &end, 10);
            if (*v == '\0' || *end != '\0' || n < 1 || n > 1000000) {
                fprintf(stderr, "scanparse-broker: --hwm \"%s\": expected 1 .. 1000000\n", v);
                return 2;
            }
            o->hwm = (int)n;
        } else if (strcmp(a, "--log-level") == 0) {
            o->log_level = sp_log_level_parse(v);
            if (o->log_level < 0) {
                fprintf(stderr, "scanparse-broker: --log-level \"%s\": expected error, warn, "
                        "info or debug\n", v);
                return 2;
            }
        } else {
            fprintf(stderr, "scanparse-broker: unknown option \"%s\" (see --help)\n", a);
            return 2;
        }
    }
    if (strcmp(o->frontend, o->backend) == 0) {
        fprintf(stderr, "scanparse-broker: frontend and backend are both %s\n", o->frontend);
        return 2;
    }
    return 0;
}

/* The frontend does not set ROUTER_MANDATORY: a reply for a client that has gone must be
 * dropped, not stop the proxy. ROUTER_HANDOVER stays off (as in the daemon): a second
 * connection that presents a routing id in use is not served, so that no socket takes
 * over another client's replies; a retrying client closes its old socket first. */
static void *open_socket(void *ctx, int type, const char *endpoint, int hwm, const char *role)
{
    void *sock = zmq_socket(ctx, type);
    int linger = 0;
    if (!sock) {
        sp_log(SP_LOG_ERROR, NULL, "%s socket: %s", role, zmq_strerror(zmq_errno()));
        return NULL;
    }
    if (zmq_setsockopt(sock, ZMQ_SNDHWM, &hwm, sizeof hwm) ||
        zmq_setsockopt(sock, ZMQ_RCVHWM, &hwm, sizeof hwm) ||
        zmq_setsockopt(sock, ZMQ_LINGER, &linger, sizeof linger)) {
        sp_log(SP_LOG_ERROR, NULL, "%s socket options: %s", role, zmq_strerror(zmq_errno()));
        goto fail;
    }
    if (zmq_bind(sock, endpoint)) {
        sp_log(SP_LOG_ERROR, NULL, "cannot bind %s %s: %s", role, endpoint,
               zmq_strerror(zmq_errno()));
        goto fail;
    }
    return sock;
fail:
    zmq_close(sock);
    return NULL;
}

typedef struct {
    void *ctx;
    sigset_t signals;
} steering;

/* Waits for SIGTERM or SIGINT, then tells the proxy to stop. */
static void *wait_for_signal(void *arg)
{
    steering *st = arg;
    int sig = 0;
    sigwait(&st->signals, &sig);
    void *control = zmq_socket(st->ctx, ZMQ_PAIR);
    if (control && zmq_connect(control, CONTROL_ENDPOINT) == 0) {
        sp_log(SP_LOG_INFO, NULL, "%s: stopping", sig == SIGINT ? "SIGINT" : "SIGTERM");
        zmq_send(control, "TERMINATE", 9, 0);
    }
    zmq_close(control);
    return NULL;
}

int main(int argc, char **argv)
{
    options o;
    int rc = parse_args(argc, argv, &o);
    if (rc)
        return rc == 1 ? 0 : 2;
    sp_log_program("scanparse-broker");
    sp_log_init(o.log_level);

    /* Blocked here, before any thread starts, so that only the signal thread takes them. */
    steering st;
    sigemptyset(&st.signals);
    sigaddset(&st.signals, SIGTERM);
    sigaddset(&st.signals, SIGINT);
    pthread_sigmask(SIG_BLOCK, &st.signals, NULL);

    int status = 1;
    pthread_t signal_thread;
    int have_thread = 0;
    void *front = NULL, *back = NULL, *control = NULL;
    st.ctx = zmq_ctx_new();
    if (!st.ctx) {
        sp_log(SP_LOG_ERROR, NULL, "zmq_ctx_new: %s", zmq_strerror(zmq_errno()));
        return 1;
    }
    front = open_socket(st.ctx, ZMQ_ROUTER, o.frontend, o.hwm, "frontend");
    back = front ? open_socket(st.ctx, ZMQ_DEALER, o.backend, o.hwm, "backend") : NULL;
    control = back ? zmq_socket(st.ctx, ZMQ_PAIR) : NULL;
    if (!control || zmq_bind(control, CONTROL_ENDPOINT))
        goto out;
    if (pthread_create(&signal_thread, NULL, wait_for_signal, &st)) {
        sp_log(SP_LOG_ERROR, NULL, "cannot start the signal thread");
        goto out;
    }
    have_thread = 1;
    sp_log(SP_LOG_INFO, NULL, "scanparse-broker %s: clients on %s, daemons on %s",
           SP_SCANPARSE_VERSION, o.frontend, o.backend);
    sd_notify(0, "READY=1");
    /* Returns when steered to TERMINATE (0 in libzmq 4.3) or on a context error. */
    if (zmq_proxy_steerable(front, back, NULL, control) < 0 && zmq_errno() != ETERM) {
        sp_log(SP_LOG_ERROR, NULL, "proxy stopped: %s", zmq_strerror(zmq_errno()));
        goto out;
    }
    sd_notify(0, "STOPPING=1");
    status = 0;
out:
    if (have_thread) {
        if (status) /* the proxy failed: wake the signal thread so it can be joined */
            pthread_kill(signal_thread, SIGTERM);
        pthread_join(signal_thread, NULL);
    }
    zmq_close(control);
    zmq_close(back);
    zmq_close(front);
    zmq_ctx_term(st.ctx);
    return status;
}
