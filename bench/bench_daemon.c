/* bench_daemon - a load generator against a real scanparsed on loopback: 1, 4 and 16
 * concurrent clients (threads, each with its own connection and routing id) send parse
 * jobs of the shipped chair scan with the real client library (Lazy Pirate retries, busy
 * waits); jobs per second, latency median and 99th percentile per level, and the jobs not
 * answered. Prints `name: value` lines. Needs the daemon built, models/ and the collection
 * (make collection). Bounded: a fixed number of jobs per level. */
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

/* Runs one level; returns the jobs lost. */
static int level(const char *endpoint, const sp_cloud_file *scan, int clients, int jobs_each)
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
    printf("jobs_per_s_c%d: %.2f\n", clients, answered / secs);
    printf("p50_ms_c%d: %.1f\n", clients, pct(all, answered, 0.5));
    printf("p99_ms_c%d: %.1f\n", clients, pct(all, answered, 0.99));
    fflush(stdout);
    free(all);
    free(lat);
    return clients * jobs_each - answered;
}

int main(int argc, char **argv)
{
    const char *daemon = argc > 1 ? argv[1] : "build/daemon/scanparsed";
    const char *collection = argc > 2 ? argv[2] : "build/collection";
    char endpoint[64];
    snprintf(endpoint, sizeof endpoint, "tcp://127.0.0.1:%d", 20000 + (int)(getpid() % 20000));
    sp_cloud_file scan;
    sp_error e = {0};
    if (sp_points_read("tests/data/pcn-partial/chair.pcd", NULL, &scan, &e)) {
        fprintf(stderr, "bench_daemon: %s\n", e.msg);
        return 1;
    }
    pid_t pid = fork();
    if (pid == 0) {
        execl(daemon, daemon, "--endpoint", endpoint, "--models", "models", "--collection",
              collection, "--log-level", "warn", (char *)NULL);
        _exit(127);
    }
    /* ready when it answers a ping */
    sp_proto_error err;
    sp_client *c = sp_client_new(endpoint, &err);
    int ready = 0;
    for (int i = 0; c && i < 100 && !ready; i++) {
        sp_proto_request req;
        sp_proto_request_init(&req, SP_PROTO_T_PING, "ready");
        sp_proto_msg msg = {0};
        sp_proto_reply rep;
        sp_proto_reply_init(&rep);
        sp_client_options o;
        sp_client_options_default(&o);
        o.timeout_ms = 200;
        o.retries = 0;
        ready = sp_proto_encode_request(&req, &msg, &err) == 0 &&
                sp_client_call(c, &msg, "ready", &o, &rep, NULL, NULL, &err) == 0 &&
                rep.type == SP_PROTO_T_PING;
        sp_proto_reply_clear(&rep);
        sp_proto_msg_clear(&msg);
    }
    sp_client_destroy(&c);
    int lost = -1;
    if (ready) {
        lost = 0;
        lost += level(endpoint, &scan, 1, 8);
        lost += level(endpoint, &scan, 4, 6);
        lost += level(endpoint, &scan, 16, 4);
        printf("lost_jobs: %d\n", lost);
    } else
        fprintf(stderr, "bench_daemon: the daemon did not answer (models built? make models)\n");
    kill(pid, SIGTERM);
    int status = 0;
    waitpid(pid, &status, 0);
    sp_cloud_file_clear(&scan);
    return lost == 0 && WIFEXITED(status) && WEXITSTATUS(status) == 0 ? 0 : 1;
}
