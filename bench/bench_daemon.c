/* bench_daemon - a load generator against a real scanparsed on loopback: 1, 4 and 16
 * concurrent clients (threads, each with its own connection and routing id) send parse
 * jobs of the shipped chair scan with the real client library (Lazy Pirate retries, busy
 * waits); jobs per second, latency median and 99th percentile per level, and the jobs not
 * answered. Prints `name: value` lines. Needs the daemon built, models/ and the collection
 * (make collection). Bounded: a fixed number of jobs per level. Last, 16 clients against
 * daemons of 1 and of 2 single-threaded workers: how throughput scales with workers. The
 * daemon runs the energy kernel's widest variant (it takes no SP_ENERGY_ISA). */
#include <math.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "client.h"
#include "pointio.h"
#include "proto.h"

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

typedef struct {
    const char *endpoint;
    const sp_cloud_file *scan;
    int jobs, answered, index;
    double *latency_ms;   /* jobs */
} worker;

static void *run(void *arg)
{
    worker *w = arg;
    sp_proto_error err;
    sp_client *c = sp_client_new(w->endpoint, &err);
    if (!c)
        return NULL;
    sp_client_options o;
    sp_client_options_default(&o);
    o.timeout_ms = 30000;
    o.busy_retries = 1000;
    for (int j = 0; j < w->jobs; j++) {
        char job[SP_PROTO_JOB_MAX + 1];
        sp_client_job_id(c, "bench", job);
        sp_proto_request req;
        sp_proto_request_init(&req, SP_PROTO_T_PARSE, job);
        req.xyz = w->scan->xyz;
        req.n_points = w->scan->n;
        req.parse.seed = (uint64_t)(w->index * 1000 + j);
        sp_proto_msg msg = {0};
        sp_proto_reply rep;
        sp_proto_reply_init(&rep);
        double t0 = now();
        if (sp_proto_encode_request(&req, &msg, &err) == 0 &&
            sp_client_call(c, &msg, job, &o, &rep, NULL, NULL, &err) == 0 &&
            rep.type == SP_PROTO_T_PARSE) {
            w->latency_ms[w->answered++] = 1e3 * (now() - t0);
        }
        sp_proto_reply_clear(&rep);
        sp_proto_msg_clear(&msg);
    }
    sp_client_destroy(&c);
    return NULL;
}

static int cmp(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

static double pct(double *v, int n, double p)
{
    if (n == 0)
        return NAN;
    qsort(v, (size_t)n, sizeof *v, cmp);
    int i = (int)ceil(p * n) - 1;
    return v[i < 0 ? 0 : i];
}

/* Runs one level; returns the jobs lost (and the rate in *rate when not NULL). Its lines
 * are named with prefix ("", "broker_", "workers1_", ...). */
static int level_rate(const char *prefix, const char *endpoint, const sp_cloud_file *scan,
                      int clients, int jobs_each, double *rate)
{
    worker w[16];
    pthread_t t[16];
    double *lat = calloc((size_t)clients * jobs_each, sizeof *lat);
    double t0 = now();
    for (int i = 0; i < clients; i++) {
        w[i] = (worker){endpoint, scan, jobs_each, 0, i, lat + (size_t)i * jobs_each};
        pthread_create(&t[i], NULL, run, &w[i]);
    }
    int answered = 0;
    for (int i = 0; i < clients; i++) {
        pthread_join(t[i], NULL);
        answered += w[i].answered;
    }
    double secs = now() - t0;
    double *all = calloc((size_t)answered + 1, sizeof *all);
    int k = 0;
    for (int i = 0; i < clients; i++)
        for (int j = 0; j < w[i].answered; j++)
            all[k++] = w[i].latency_ms[j];
    printf("%sjobs_per_s_c%d: %.2f\n", prefix, clients, answered / secs);
    if (rate)
        *rate = answered / secs;
    printf("%sp50_ms_c%d: %.1f\n", prefix, clients, pct(all, answered, 0.5));
    printf("%sp99_ms_c%d: %.1f\n", prefix, clients, pct(all, answered, 0.99));
    fflush(stdout);
    free(all);
    free(lat);
    return clients * jobs_each - answered;
}

static int level(const char *prefix, const char *endpoint, const sp_cloud_file *scan, int clients,
                 int jobs_each)
{
    return level_rate(prefix, endpoint, scan, clients, jobs_each, NULL);
}

/* One request of type (ping or status) with a short timeout; 0 when answered in kind. */
static int ask(const char *endpoint, int type, sp_proto_reply *rep)
{
    sp_proto_error err;
    sp_client *c = sp_client_new(endpoint, &err);
    sp_proto_request req;
    sp_proto_request_init(&req, type, "bench-ask");
    sp_proto_msg msg = {0};
    sp_proto_reply_init(rep);
    sp_client_options o;
    sp_client_options_default(&o);
    o.timeout_ms = 200;
    o.retries = 0;
    int ok = c && sp_proto_encode_request(&req, &msg, &err) == 0 &&
             sp_client_call(c, &msg, "bench-ask", &o, rep, NULL, NULL, &err) == 0 &&
             rep->type == type;
    sp_proto_msg_clear(&msg);
    sp_client_destroy(&c);
    return ok ? 0 : -1;
}

/* Ready when it answers a ping (a bound on tries, not a guess at a delay). */
static int wait_ready(const char *endpoint)
{
    for (int i = 0; i < 100; i++) {
        sp_proto_reply rep;
        int ok = ask(endpoint, SP_PROTO_T_PING, &rep) == 0;
        sp_proto_reply_clear(&rep);
        if (ok)
            return 0;
    }
    return -1;
}

static uint64_t jobs_done(const char *endpoint)
{
    sp_proto_reply rep;
    uint64_t done = ask(endpoint, SP_PROTO_T_STATUS, &rep) == 0 ? rep.status.done : 0;
    sp_proto_reply_clear(&rep);
    return done;
}

static pid_t start(const char *const *argv)
{
    pid_t pid = fork();
    if (pid == 0) {
        execv(argv[0], (char *const *)argv);
        _exit(127);
    }
    return pid;
}

static int stop(pid_t pid)
{
    int status = 0;
    kill(pid, SIGTERM);
    waitpid(pid, &status, 0);
    return WIFEXITED(status) && WEXITSTATUS(status) == 0 ? 0 : -1;
}

/* Scaling out: two daemons of one worker (one thread) each behind scanparse-broker,
 * against the one daemon of two workers above: the same cores, so the ratio shows what the
 * broker costs, not what a second machine would add. Each daemon also binds an endpoint of its
 * own, where the bench asks how many jobs it did. Returns the jobs lost, -1 if it could
 * not start. */
static int broker_level(const char *daemon, const char *broker, const char *collection,
                        const sp_cloud_file *scan, int base_port)
{
    char front[64], back[64], own[2][64];
    snprintf(front, sizeof front, "tcp://127.0.0.1:%d", base_port + 1);
    snprintf(back, sizeof back, "tcp://127.0.0.1:%d", base_port + 2);
    pid_t b = start((const char *const[]){broker, "--frontend", front, "--backend", back,
                                         "--log-level", "warn", NULL});
    pid_t d[2];
    for (int i = 0; i < 2; i++) {
        snprintf(own[i], sizeof own[i], "tcp://127.0.0.1:%d", base_port + 3 + i);
        d[i] = start((const char *const[]){daemon, "--endpoint", own[i], "--connect", back,
                                            "--workers", "1", "--omp-threads", "1",
                                            "--models", "models",
                                            "--collection", collection, "--log-level", "warn",
                                            NULL});
    }
    int lost = -1;
    if (wait_ready(own[0]) == 0 && wait_ready(own[1]) == 0 && wait_ready(front) == 0) {
        lost = level("broker_", front, scan, 16, 4);
        uint64_t n0 = jobs_done(own[0]), n1 = jobs_done(own[1]);
        double total = (double)(n0 + n1);
        printf("broker_lost_jobs: %d\n", lost);
        printf("broker_smaller_share: %.2f\n", total > 0 ? (double)(n0 < n1 ? n0 : n1) / total : 0);
    } else {
        fprintf(stderr, "bench_daemon: the broker or its daemons did not answer\n");
    }
    int clean = stop(d[0]) == 0 && stop(d[1]) == 0 && stop(b) == 0;
    return clean ? lost : -1;
}

/* Scaling up: one daemon of `workers` workers of one OpenMP thread each, 16 clients.
 * Returns the jobs lost, -1 if it could not start; the rate goes to *rate. */
static int workers_level(const char *daemon, const char *collection, const sp_cloud_file *scan,
                         int workers, int port, double *rate)
{
    char endpoint[64], prefix[32], nw[16];
    snprintf(endpoint, sizeof endpoint, "tcp://127.0.0.1:%d", port);
    snprintf(prefix, sizeof prefix, "workers%d_", workers);
    snprintf(nw, sizeof nw, "%d", workers);
    pid_t pid = start((const char *const[]){daemon, "--endpoint", endpoint, "--workers", nw,
                                             "--omp-threads", "1", "--models", "models",
                                             "--collection", collection, "--log-level", "warn",
                                             NULL});
    int lost = -1;
    if (wait_ready(endpoint) == 0)
        lost = level_rate(prefix, endpoint, scan, 16, 3, rate);
    else
        fprintf(stderr, "bench_daemon: the daemon of %d workers did not answer\n", workers);
    return stop(pid) == 0 ? lost : -1;
}

int main(int argc, char **argv)
{
    const char *daemon = argc > 1 ? argv[1] : "build/daemon/scanparsed";
    const char *collection = argc > 2 ? argv[2] : "build/collection";
    const char *broker = argc > 3 ? argv[3] : "build/broker/scanparse-broker";
    int port = 20000 + (int)(getpid() % 20000);
    char endpoint[64];
    snprintf(endpoint, sizeof endpoint, "tcp://127.0.0.1:%d", port);
    sp_cloud_file scan;
    sp_error e = {0};
    if (sp_points_read("tests/data/pcn-partial/chair.pcd", NULL, &scan, &e)) {
        fprintf(stderr, "bench_daemon: %s\n", e.msg);
        return 1;
    }
    pid_t pid = start((const char *const[]){daemon, "--endpoint", endpoint, "--models", "models",
                                             "--collection", collection, "--log-level", "warn",
                                             NULL});
    int lost = -1;
    if (wait_ready(endpoint) == 0) {
        lost = 0;
        lost += level("", endpoint, &scan, 1, 8);
        lost += level("", endpoint, &scan, 4, 6);
        lost += level("", endpoint, &scan, 16, 4);
        printf("lost_jobs: %d\n", lost);
    } else
        fprintf(stderr, "bench_daemon: the daemon did not answer (models built? make models)\n");
    int clean = stop(pid) == 0;
    int broker_lost = lost == 0 ? broker_level(daemon, broker, collection, &scan, port) : -1;
    double r1 = 0, r2 = 0;
    int scale_lost = lost == 0 ? workers_level(daemon, collection, &scan, 1, port + 10, &r1) : -1;
    if (scale_lost == 0)
        scale_lost = workers_level(daemon, collection, &scan, 2, port + 11, &r2);
    if (scale_lost == 0)
        printf("workers2_vs_workers1_c16: %.2f\n", r1 > 0 ? r2 / r1 : 0);
    sp_cloud_file_clear(&scan);
    return lost == 0 && broker_lost == 0 && scale_lost == 0 && clean ? 0 : 1;
}
