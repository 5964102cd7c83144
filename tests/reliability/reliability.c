/* reliability - the load, soak and fault campaigns of issue 7 against the real daemon, and
 * the report `make reliability` writes (reports/reliability.json) and prints.
 *
 *   build/tests/reliability/reliability [--build DIR] [--out FILE] [--soak-jobs N] [--quick]
 *                                       [--sanitizer]
 *
 * --quick sends fewer jobs per campaign; --sanitizer is for a daemon built with ASan (make
 * reliability-asan): its exit status then also says there was no memory error or leak,
 * and resident memory is reported but not judged (ASan's quarantine keeps freed blocks).
 *
 * Every campaign starts build/daemon/scanparsed (of --build) on a loopback tcp port with a
 * copy of models/templates, talks to it with the client library (proto/client.h) and stops
 * it. Clients send small `fit` jobs and keep a ledger per job id: a job ends with one
 * final reply (a result, or an error with its code); `busy` is retried after its
 * retry_after_ms (a few times; then it is the final answer), `job_running` means wait, and
 * no reply within the per-try timeout means reconnect with the same routing id and send
 * the same bytes again (Lazy Pirate). A job with no final reply after every try is lost; a
 * job id with more than one final reply was answered twice. Both must be 0.
 *
 * Campaigns: concurrent clients; clients that send and vanish; a client that never reads
 * its replies; a burst beyond the queue; ten SIGHUP reloads under load; kill -9 under load
 * and a restart, the clients retrying with the same job ids; a model file corrupted on
 * disk before a reload; the bad inputs (protocol messages and point files, each answered
 * with its code); and the soak (10,000 jobs by default) with the daemon's resident memory
 * and open descriptors before and after. Each campaign checks that ping still answers and
 * that the descriptors (and memory, within 10% or 4 MiB) return to where they were.
 *
 * "Exactly once" across kill -9: the reply cache dies with the process, so a job that ran
 * before the crash and whose reply was lost with it runs again after the restart (the
 * computation is at least once); what holds is that every job id ends with exactly one
 * final reply received by its client, which is what the ledger checks.
 *
 * Per fuzz target the report takes build/fuzz/<target>.json ({target, executions, seconds,
 * crashes}) where the fuzzing run left them, and says "not run" otherwise. The whole run
 * takes about two to four minutes on two cores. Exit status 0 when every check held. */
#include <cJSON.h>
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <netinet/in.h>
#include <pthread.h>
#include <signal.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>
#include <zmq.h>

#include "client.h"
#include "harness.h"
#include "proto.h"
#include "synth.h"
#include "template.h"

extern char **environ;

#define MAX_CLIENTS 32

/* ------------------------------------------------------------------ small things */

static long proc_rss_kb(pid_t pid)
{
    char path[64], line[256];
    snprintf(path, sizeof path, "/proc/%d/status", (int)pid);
    FILE *f = fopen(path, "r");
    long kb = -1;
    while (f && fgets(line, sizeof line, f))
        if (strncmp(line, "VmRSS:", 6) == 0)
            kb = strtol(line + 6, NULL, 10);
    if (f)
        fclose(f);
    return kb;
}

/* The peak resident memory (VmHWM), KiB. */
static long proc_hwm_kb(pid_t pid)
{
    char path[64], line[256];
    snprintf(path, sizeof path, "/proc/%d/status", (int)pid);
    FILE *f = fopen(path, "r");
    long kb = -1;
    while (f && fgets(line, sizeof line, f))
        if (strncmp(line, "VmHWM:", 6) == 0)
            kb = strtol(line + 6, NULL, 10);
    if (f)
        fclose(f);
    return kb;
}

static long proc_fds(pid_t pid)
{
    char path[64];
    snprintf(path, sizeof path, "/proc/%d/fd", (int)pid);
    DIR *d = opendir(path);
    if (!d)
        return -1;
    long n = 0;
    struct dirent *e;
    while ((e = readdir(d)))
        n += e->d_name[0] != '.';
    closedir(d);
    return n;
}

/* ------------------------------------------------------------------ the daemon */

static char g_build[PATH_MAX] = "build";
static char g_work[PATH_MAX];   /* BUILD/reliability: logs, model copies, bad files */
static int g_quick;
static int g_sanitizer; /* --sanitizer: the daemon is an ASan build, whose quarantine keeps
                           freed memory resident: RSS is reported, not judged */

typedef struct {
    pid_t pid;
    char endpoint[128];
    char models[PATH_MAX];
    char log[PATH_MAX];
    const char *extra[24];
    int n_extra;
} daemon_t;

static int ping_once(const char *endpoint, int timeout_ms)
{
    sp_proto_error e;
    sp_client *c = sp_client_new(endpoint, &e);
    if (!c)
        return 0;
    sp_proto_request r;
    sp_proto_request_init(&r, SP_PROTO_T_PING, "rel-ping");
    sp_proto_msg m = {0};
    int ok = 0;
    if (sp_proto_encode_request(&r, &m, &e) == 0) {
        sp_client_options o = {.timeout_ms = timeout_ms, .retries = 0, .busy_retries = 0};
        sp_proto_reply *rep = calloc(1, sizeof *rep);
        sp_proto_reply_init(rep);
        ok = sp_client_call(c, &m, "rel-ping", &o, rep, NULL, NULL, &e) == 0 &&
             rep->type == SP_PROTO_T_PING;
        sp_proto_reply_clear(rep);
        free(rep);
    }
    sp_proto_msg_clear(&m);
    sp_client_destroy(&c);
    return ok;
}

/* The status reply, or NULL. */
static sp_proto_reply *get_status(const char *endpoint)
{
    sp_proto_error e;
    sp_client *c = sp_client_new(endpoint, &e);
    if (!c)
        return NULL;
    sp_proto_request r;
    sp_proto_request_init(&r, SP_PROTO_T_STATUS, "rel-status");
    sp_proto_msg m = {0};
    sp_proto_reply *rep = calloc(1, sizeof *rep);
    sp_proto_reply_init(rep);
    int ok = sp_proto_encode_request(&r, &m, &e) == 0;
    sp_client_options o = {.timeout_ms = 10000, .retries = 1, .busy_retries = 0};
    ok = ok && sp_client_call(c, &m, "rel-status", &o, rep, NULL, NULL, &e) == 0 &&
         rep->type == SP_PROTO_T_STATUS;
    sp_proto_msg_clear(&m);
    sp_client_destroy(&c);
    if (!ok) {
        sp_proto_reply_clear(rep);
        free(rep);
        return NULL;
    }
    return rep;
}

static void status_free(sp_proto_reply *r)
{
    if (r) {
        sp_proto_reply_clear(r);
        free(r);
    }
}

/* Starts (or restarts, same endpoint and folder) the daemon; 0 once it answers ping. */
static int daemon_start(daemon_t *d)
{
    char exe[PATH_MAX];
    snprintf(exe, sizeof exe, "%.4000s/daemon/scanparsed", g_build);
    const char *argv[48];
    int a = 0;
    argv[a++] = exe;
    argv[a++] = "--endpoint";
    argv[a++] = d->endpoint;
    argv[a++] = "--models";
    argv[a++] = d->models;
    argv[a++] = "--omp-threads";
    argv[a++] = "1";
    argv[a++] = "--log-level";
    argv[a++] = "info";
    /* The reply cache is bounded by design (entries, bytes, lifetime); capped at 128 here
     * so that the warm-up fills it and it does not show as growth between measurements. */
    argv[a++] = "--reply-cache-entries";
    argv[a++] = "128";
    for (int i = 0; i < d->n_extra && a < 46; i++)
        argv[a++] = d->extra[i];
    argv[a] = NULL;
    pid_t pid = harness_spawn(d->log, 1, exe, argv, environ);
    if (pid < 0)
        return -1;
    d->pid = pid;
    long long end = harness_now_ms() + 30000;
    while (harness_now_ms() < end) {
        int st;
        if (waitpid(pid, &st, WNOHANG) == pid) {
            d->pid = 0;
            fprintf(stderr, "reliability: the daemon exited at start (log %s)\n", d->log);
            return -1;
        }
        if (ping_once(d->endpoint, 200))
            return 0;
    }
    fprintf(stderr, "reliability: the daemon did not answer ping (log %s)\n", d->log);
    return -1;
}

static int daemon_new(daemon_t *d, const char *name, const char *const *extra)
{
    memset(d, 0, sizeof *d);
    snprintf(d->endpoint, sizeof d->endpoint, "tcp://127.0.0.1:%d", harness_free_port());
    snprintf(d->models, sizeof d->models, "%.3000s/%s-models", g_work, name);
    snprintf(d->log, sizeof d->log, "%.3000s/%s.log", g_work, name);
    unlink(d->log);
    if (harness_copy_templates(d->models))
        return -1;
    for (int i = 0; extra && extra[i] && d->n_extra < 24; i++)
        d->extra[d->n_extra++] = extra[i];
    return daemon_start(d);
}

/* SIGTERM and the exit status. */
static int daemon_stop(daemon_t *d)
{
    if (!d->pid)
        return -1;
    kill(d->pid, SIGTERM);
    int st;
    long long end = harness_now_ms() + 60000;
    while (waitpid(d->pid, &st, WNOHANG) != d->pid) {
        if (harness_now_ms() > end) {
            kill(d->pid, SIGKILL);
            waitpid(d->pid, &st, 0);
            d->pid = 0;
            return -1;
        }
        harness_sleep_ms(10);
    }
    d->pid = 0;
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

/* ------------------------------------------------------------------ the ledger */

typedef struct {
    long sent, answered, lost, twice, resends, vanished;
    long refused[SP_PROTO_N_CODES];
} tally;

static void tally_add(tally *to, const tally *from)
{
    to->sent += from->sent;
    to->answered += from->answered;
    to->lost += from->lost;
    to->twice += from->twice;
    to->resends += from->resends;
    to->vanished += from->vanished;
    for (int i = 0; i < SP_PROTO_N_CODES; i++)
        to->refused[i] += from->refused[i];
}

static long tally_refused(const tally *t)
{
    long n = 0;
    for (int i = 0; i < SP_PROTO_N_CODES; i++)
        n += t->refused[i];
    return n;
}

/* ------------------------------------------------------------------ the scan */

static float *g_xyz;
static size_t g_n;

static int make_scan(size_t k)
{
    sp_catalogue cat;
    sp_error err = {0};
    if (sp_catalogue_load("models/templates", &cat, &err)) {
        fprintf(stderr, "reliability: %s\n", err.msg);
        return -1;
    }
    const sp_template *t = sp_catalogue_template(&cat, "chair_four_legs");
    double p[SP_TEMPLATE_MAX_PARAMS];
    sp_box boxes[SP_TEMPLATE_MAX_NODES];
    sp_template_start(t, p);
    sp_template_instantiate(t, p, boxes);
    g_xyz = malloc(12 * k);
    g_n = sp_synth_box_scan(boxes, t->n_nodes, k, 11, 0.005, 0.2, g_xyz);
    sp_catalogue_clear(&cat);
    return g_n >= 8 ? 0 : -1;
}

/* ------------------------------------------------------------------ a client's jobs */

typedef struct {
    const char *endpoint;
    int jobs;              /* < 0: until *stop */
    atomic_int *stop;
    atomic_long *progress; /* final replies, all clients */
    int timeout_ms, max_tries, busy_retries;
    int max_evals;
    char prefix[24];
    tally t;
    pthread_t thread;
} worker;

static int job_index(const char *prefix, const char *job)
{
    size_t k = strlen(prefix);
    if (strncmp(job, prefix, k) || job[k] != '-')
        return -1;
    return atoi(job + k + 1);
}

static int encode_job(const worker *w, int k, sp_proto_msg *m, char *job)
{
    sp_proto_request r;
    snprintf(job, SP_PROTO_JOB_MAX + 1, "%s-%d", w->prefix, k);
    sp_proto_request_init(&r, SP_PROTO_T_FIT, job);
    snprintf(r.template_name, sizeof r.template_name, "chair_four_legs");
    r.xyz = g_xyz;
    r.n_points = g_n;
    r.fit.starts = 1;
    r.fit.max_evals = w->max_evals;
    r.fit.max_points = 200;
    sp_proto_error e;
    return sp_proto_encode_request(&r, m, &e);
}

static void *worker_main(void *arg)
{
    worker *w = arg;
    sp_proto_error e;
    sp_client *c = sp_client_new(w->endpoint, &e);
    if (!c)
        return NULL;
    size_t cap = 1024;
    unsigned char *final = calloc(cap, 1);
    sp_proto_reply *r = calloc(1, sizeof *r);
    for (int k = 0;; k++) {
        if (w->jobs >= 0 ? k >= w->jobs : atomic_load(w->stop) != 0)
            break;
        if ((size_t)k >= cap) {
            final = realloc(final, 2 * cap);
            memset(final + cap, 0, cap);
            cap *= 2;
        }
        sp_proto_msg m = {0};
        char job[SP_PROTO_JOB_MAX + 1];
        if (encode_job(w, k, &m, job))
            break;
        w->t.sent++;
        int tries = 1, busy = 0;
        sp_client_send(c, m.f, m.n, 0, &e);
        long long deadline = harness_now_ms() + w->timeout_ms;
        for (;;) {
            long long left = deadline - harness_now_ms();
            if (left <= 0) {
                if (tries >= w->max_tries) {
                    w->t.lost++;
                    break;
                }
                /* as sp_client_call retries: the same bytes on a new connection, once a
                 * ping shows the daemon reads it (proto/client.c, "a served reconnect");
                 * a probe that got no answer within the timeout was this try */
                tries++;
                if (sp_client_reconnect_served(c, w->timeout_ms, NULL, &e)) {
                    deadline = harness_now_ms();
                    continue;
                }
                sp_client_send(c, m.f, m.n, 0, &e);
                w->t.resends++;
                deadline = harness_now_ms() + w->timeout_ms;
                continue;
            }
            sp_proto_msg in = {0};
            if (sp_client_recv(c, (int)left, &in, &e))
                continue;
            sp_proto_reply_init(r);
            int bad = sp_proto_decode_reply(in.f, in.n, r, &e);
            sp_proto_msg_clear(&in);
            if (bad)
                continue; /* counted as no reply: the retry asks again */
            int idx = job_index(w->prefix, r->job);
            if (idx != k) {
                if (idx >= 0 && idx < k && final[idx])
                    w->t.twice++;
                sp_proto_reply_clear(r);
                continue;
            }
            if (r->type == SP_PROTO_T_ERROR && r->code == SP_PROTO_BUSY && busy < w->busy_retries) {
                busy++;
                harness_sleep_ms(r->retry_after_ms > 0 && r->retry_after_ms < 50 ? r->retry_after_ms : 20);
                sp_client_send(c, m.f, m.n, 0, &e);
                w->t.resends++;
                deadline = harness_now_ms() + w->timeout_ms;
                sp_proto_reply_clear(r);
                continue;
            }
            if (r->type == SP_PROTO_T_ERROR && r->code == SP_PROTO_JOB_RUNNING) {
                deadline = harness_now_ms() + w->timeout_ms;
                sp_proto_reply_clear(r);
                continue;
            }
            final[k] = 1;
            if (r->type == SP_PROTO_T_ERROR)
                w->t.refused[r->code]++;
            else
                w->t.answered++;
            if (w->progress)
                atomic_fetch_add(w->progress, 1);
            sp_proto_reply_clear(r);
            break;
        }
        sp_proto_msg_clear(&m);
    }
    /* Late replies to jobs already answered would be second answers. */
    sp_proto_msg in = {0};
    while (sp_client_recv(c, 200, &in, &e) == 0) {
        sp_proto_reply_init(r);
        if (sp_proto_decode_reply(in.f, in.n, r, &e) == 0) {
            int idx = job_index(w->prefix, r->job);
            if (idx >= 0 && (size_t)idx < cap && final[idx] &&
                !(r->type == SP_PROTO_T_ERROR && r->code == SP_PROTO_JOB_RUNNING))
                w->t.twice++;
            sp_proto_reply_clear(r);
        }
        sp_proto_msg_clear(&in);
    }
    free(r);
    free(final);
    sp_client_destroy(&c);
    return NULL;
}

typedef struct {
    int n;
    worker w[MAX_CLIENTS];
    atomic_int stop;
    atomic_long progress;
} crowd;

static void crowd_start(crowd *cr, const char *endpoint, int clients, int jobs, const char *name,
                        int timeout_ms, int max_tries, int busy_retries, int max_evals)
{
    memset(cr, 0, sizeof *cr);
    cr->n = clients;
    for (int i = 0; i < clients; i++) {
        worker *w = &cr->w[i];
        w->endpoint = endpoint;
        w->jobs = jobs;
        w->stop = &cr->stop;
        w->progress = &cr->progress;
        w->timeout_ms = timeout_ms;
        w->max_tries = max_tries;
        w->busy_retries = busy_retries;
        w->max_evals = max_evals;
        snprintf(w->prefix, sizeof w->prefix, "%.10s-c%d", name, i);
        pthread_create(&w->thread, NULL, worker_main, w);
    }
}

static void crowd_join(crowd *cr, tally *into)
{
    for (int i = 0; i < cr->n; i++) {
        pthread_join(cr->w[i].thread, NULL);
        tally_add(into, &cr->w[i].t);
    }
}

/* ------------------------------------------------------------------ campaign records */

typedef struct {
    const char *name;
    const char *what;
    tally t;
    int ping_after;
    long rss_before, rss_after, fds_before, fds_after;
    long rss_mid;  /* after the first of two identical rounds (0: one round): the working set */
    int daemon_exit;
    int reloads, reload_failures, reloads_refused_as_expected;
    char note[256];
    char why[160]; /* when not ok: the checks that failed, for the summary's last lines */
    int ok;
} campaign;

#define N_CAMPAIGNS 12
static campaign g_c[N_CAMPAIGNS];
static int g_nc;

/* Descriptors are back when the clients' connections have closed: waits up to 5 s for
 * the count to come down to the baseline. */
static void measure_after(campaign *c, const daemon_t *d)
{
    long long end = harness_now_ms() + 5000;
    do {
        c->fds_after = proc_fds(d->pid);
        if (c->fds_after <= c->fds_before)
            break;
        harness_sleep_ms(50);
    } while (harness_now_ms() < end);
    /* the daemon hands freed memory back once a second when idle: up to 3 s for that */
    end = harness_now_ms() + 3000;
    do {
        c->rss_after = proc_rss_kb(d->pid);
        if (c->rss_after <= c->rss_before + c->rss_before / 10)
            break;
        harness_sleep_ms(100);
    } while (harness_now_ms() < end);
    c->ping_after = ping_once(d->endpoint, 5000);
}

static void measure_now(campaign *c, const daemon_t *d)
{
    c->fds_before = proc_fds(d->pid);
    c->rss_before = proc_rss_kb(d->pid);
}

static void crowd_start(crowd *cr, const char *endpoint, int clients, int jobs, const char *name,
                        int timeout_ms, int max_tries, int busy_retries, int max_evals);
static void crowd_join(crowd *cr, tally *into);

/* The baseline after a warm-up of 200 jobs from 4 clients (not in the ledger), so that the
 * allocator's per-thread arenas and the first connections' buffers are in it. */
static void measure_before(campaign *c, const daemon_t *d)
{
    crowd cr;
    tally warm = {0};
    crowd_start(&cr, d->endpoint, 4, 50, "warm", 20000, 3, 500, 300);
    crowd_join(&cr, &warm);
    long long end = harness_now_ms() + 5000;
    long fds = proc_fds(d->pid), base = -1;
    while (harness_now_ms() < end && fds != base) { /* until the warm-up's connections are gone */
        base = fds;
        harness_sleep_ms(100);
        fds = proc_fds(d->pid);
    }
    measure_now(c, d);
}

/* Descriptors back to the baseline; memory back within share (+ slack) of the baseline,
 * or, for a campaign run in two identical rounds, of what the first round left (the load's
 * working set: 16 connections' buffers, thread arenas): a leak grows again in round two. */
static int resources_back(const campaign *c, double share, long slack_kb)
{
    long base = c->rss_mid > 0 ? c->rss_mid : c->rss_before;
    if (g_sanitizer)
        return c->fds_after <= c->fds_before;
    return c->fds_after <= c->fds_before &&
           c->rss_after <= base + (long)(share * (double)base) + slack_kb;
}

/* Appends one failed check's name to c->why. */
static void add_why(campaign *c, const char *what)
{
    size_t k = strlen(c->why);
    snprintf(c->why + k, sizeof c->why - k, "%s%s", k ? ", " : "", what);
}

/* The checks every campaign shares, each failure named in c->why; 1 when all held. */
static int common_checks(campaign *c, int extra_ok, int judge_rss)
{
    if (!extra_ok && !c->why[0]) /* a campaign may have named its own failed check */
        add_why(c, "its own check (see its note)");
    if (c->t.lost)
        add_why(c, "jobs lost");
    if (c->t.twice)
        add_why(c, "jobs answered twice");
    if (!c->ping_after)
        add_why(c, "no ping after");
    if (c->daemon_exit)
        add_why(c, "daemon exit status not 0");
    if (c->fds_after > c->fds_before)
        add_why(c, "descriptors not back");
    if (judge_rss && !resources_back(c, 0.10, 1024))
        add_why(c, "memory not back within 10% + 1 MiB");
    return c->why[0] == '\0';
}

static void finish(campaign *c, int extra_ok)
{
    c->ok = common_checks(c, extra_ok, 1);
    char mid[32] = "";
    if (c->rss_mid)
        snprintf(mid, sizeof mid, " -> %ld", c->rss_mid);
    printf("  %-12s %s: sent %ld, answered %ld, refused %ld, lost %ld, twice %ld; rss %ld%s -> %ld "
           "KiB, fds %ld -> %ld%s%s\n", c->name, c->ok ? "ok" : "FAILED", c->t.sent, c->t.answered,
           tally_refused(&c->t), c->t.lost, c->t.twice, c->rss_before, mid, c->rss_after,
           c->fds_before, c->fds_after, c->note[0] ? "; " : "", c->note);
    fflush(stdout);
}

static campaign *new_campaign(const char *name, const char *what)
{
    campaign *c = &g_c[g_nc++];
    memset(c, 0, sizeof *c);
    c->name = name;
    c->what = what;
    return c;
}

/* ------------------------------------------------------------------ campaigns */

static void run_concurrent(void)
{
    campaign *c = new_campaign("concurrent", "16 clients at once, 40 jobs each, busy retried; "
                               "two rounds");
    daemon_t d;
    const char *extra[] = {"--workers", "2", "--queue-length", "16", "--busy-retry-ms", "10", NULL};
    if (daemon_new(&d, c->name, extra))
        return;
    measure_before(c, &d);
    for (int round = 0; round < 2; round++) {
        crowd cr;
        crowd_start(&cr, d.endpoint, 16, g_quick ? 10 : 40, round ? "conc2" : "conc", 20000, 3,
                    200, 300);
        crowd_join(&cr, &c->t);
        measure_after(c, &d);
        if (!round)
            c->rss_mid = c->rss_after;
    }
    c->daemon_exit = daemon_stop(&d);
    finish(c, c->t.answered + tally_refused(&c->t) == c->t.sent);
}

/* Clients that send a job and close at once: the reply has nowhere to go. */
static void run_vanish(void)
{
    campaign *c = new_campaign("vanish", "60 clients each send a job and close before the reply");
    daemon_t d;
    const char *extra[] = {"--workers", "2", NULL};
    if (daemon_new(&d, c->name, extra))
        return;
    measure_before(c, &d);
    worker tmpl = {.max_evals = 20000};
    snprintf(tmpl.prefix, sizeof tmpl.prefix, "vanish");
    sp_proto_reply *s0 = get_status(d.endpoint);
    unsigned long long accepted0 = s0 ? s0->status.accepted : 0;
    status_free(s0);
    for (int i = 0; i < 60; i++) {
        sp_proto_error e;
        sp_client *cl = sp_client_new(d.endpoint, &e);
        sp_proto_msg m = {0}, ping = {0}, in = {0};
        char job[SP_PROTO_JOB_MAX + 1];
        sp_proto_request pr;
        sp_proto_request_init(&pr, SP_PROTO_T_PING, "vanish-ping");
        /* the job, then a ping on the same connection: the ping's answer (or the job's)
         * coming back says the job has arrived; then the client is gone */
        if (cl && encode_job(&tmpl, i, &m, job) == 0 && sp_proto_encode_request(&pr, &ping, &e) == 0 &&
            sp_client_send(cl, m.f, m.n, 0, &e) == 0 && sp_client_send(cl, ping.f, ping.n, 0, &e) == 0 &&
            sp_client_recv(cl, 10000, &in, &e) == 0) {
            c->t.sent++;
            c->t.vanished++;
        }
        sp_proto_msg_clear(&m);
        sp_proto_msg_clear(&ping);
        sp_proto_msg_clear(&in);
        sp_client_destroy(&cl);
    }
    /* The daemon finishes what reached it, then idles: the queue empties. */
    long long end = harness_now_ms() + 60000;
    int idle = 0;
    while (!idle && harness_now_ms() < end) {
        sp_proto_reply *s = get_status(d.endpoint);
        idle = s && s->status.queued == 0 && s->status.running == 0;
        status_free(s);
        if (!idle)
            harness_sleep_ms(50);
    }
    sp_proto_reply *s = get_status(d.endpoint);
    unsigned long long ran = s ? s->status.accepted - accepted0 : 0;
    if (s)
        snprintf(c->note, sizeof c->note, "%ld clients vanished before their reply; the daemon "
                 "took %llu of their jobs and the queue emptied: %s", c->t.vanished, ran,
                 idle ? "yes" : "no");
    status_free(s);
    /* and a client that stays is served as usual */
    crowd cr;
    crowd_start(&cr, d.endpoint, 2, 10, "vanish-after", 20000, 3, 50, 300);
    crowd_join(&cr, &c->t);
    measure_after(c, &d);
    c->daemon_exit = daemon_stop(&d);
    finish(c, idle && ran == (unsigned long long)c->t.vanished && c->t.answered == 20);
}

/* A client that sends and never reads: its replies pile up to the high-water marks and
 * are then dropped by the daemon; everyone else is served meanwhile. */
static void run_no_reader(void)
{
    campaign *c = new_campaign("no_reader", "one client sends 400 jobs and never reads; 3 others served");
    daemon_t d;
    const char *extra[] = {"--workers", "2", "--hwm", "50", "--max-jobs-per-peer", "4", NULL};
    if (daemon_new(&d, c->name, extra))
        return;
    measure_before(c, &d);
    sp_proto_error e;
    sp_client *deaf = sp_client_new(d.endpoint, &e);
    worker tmpl = {.max_evals = 300};
    snprintf(tmpl.prefix, sizeof tmpl.prefix, "deaf");
    long sent = 0;
    for (int i = 0; deaf && i < 400; i++) {
        sp_proto_msg m = {0};
        char job[SP_PROTO_JOB_MAX + 1];
        if (encode_job(&tmpl, i, &m, job) == 0 && sp_client_send(deaf, m.f, m.n, 0, &e) == 0)
            sent++;
        sp_proto_msg_clear(&m);
    }
    crowd cr;
    crowd_start(&cr, d.endpoint, 3, g_quick ? 10 : 30, "reader", 20000, 3, 100, 300);
    crowd_join(&cr, &c->t);
    int ping_during = ping_once(d.endpoint, 5000);
    sp_client_destroy(&deaf);
    snprintf(c->note, sizeof c->note, "%ld jobs from the client that never reads (not in the "
             "ledger); ping while it was connected: %s", sent, ping_during ? "yes" : "no");
    /* its jobs still in flight finish before the resources are measured */
    long long end = harness_now_ms() + 60000;
    int idle = 0;
    while (!idle && harness_now_ms() < end) {
        sp_proto_reply *s = get_status(d.endpoint);
        idle = s && s->status.queued == 0 && s->status.running == 0;
        status_free(s);
        if (!idle)
            harness_sleep_ms(50);
    }
    measure_after(c, &d);
    c->daemon_exit = daemon_stop(&d);
    finish(c, ping_during && idle && c->t.answered + tally_refused(&c->t) == c->t.sent);
}

/* More jobs at once than workers + queue: the excess is answered busy at once. */
static void run_burst(void)
{
    campaign *c = new_campaign("burst", "24 clients x 8 jobs at once into 1 worker + queue 8; busy final");
    daemon_t d;
    const char *extra[] = {"--workers", "1", "--queue-length", "8", NULL};
    if (daemon_new(&d, c->name, extra))
        return;
    measure_before(c, &d);
    crowd cr;
    crowd_start(&cr, d.endpoint, 24, 8, "burst", 30000, 2, 0, 800);
    crowd_join(&cr, &c->t);
    measure_after(c, &d);
    c->daemon_exit = daemon_stop(&d);
    long busy = c->t.refused[SP_PROTO_BUSY];
    snprintf(c->note, sizeof c->note, "%ld answered busy", busy);
    long other = tally_refused(&c->t) - busy;
    finish(c, busy > 0 && other == 0 && c->t.answered + busy == c->t.sent);
}

static int wait_generation(const char *endpoint, unsigned long gen, double after_at, int *ok)
{
    long long end = harness_now_ms() + 30000;
    while (harness_now_ms() < end) {
        sp_proto_reply *s = get_status(endpoint);
        if (s && s->status.has_last_reload && s->status.last_reload.at > after_at) {
            *ok = s->status.last_reload.ok && s->status.models_generation == gen;
            status_free(s);
            return 0;
        }
        status_free(s);
        harness_sleep_ms(20);
    }
    return -1;
}

static double last_reload_at(const char *endpoint)
{
    sp_proto_reply *s = get_status(endpoint);
    double at = s && s->status.has_last_reload ? s->status.last_reload.at : 0;
    status_free(s);
    return at;
}

static void run_reloads(void)
{
    campaign *c = new_campaign("reloads", "ten SIGHUP reloads while 6 clients send jobs; two "
                               "rounds");
    daemon_t d;
    const char *extra[] = {"--workers", "2", "--queue-length", "16", "--busy-retry-ms", "10", NULL};
    if (daemon_new(&d, c->name, extra))
        return;
    measure_before(c, &d);
    for (int round = 0; round < 2; round++) {
        crowd cr;
        crowd_start(&cr, d.endpoint, 6, -1, round ? "reload2" : "reload", 20000, 3, 500, 1500);
        for (int i = 0; i < 10; i++) {
            double at = last_reload_at(d.endpoint);
            while (atomic_load(&cr.progress) < 10L * (i + 1))
                harness_sleep_ms(5);
            kill(d.pid, SIGHUP);
            int ok = 0;
            if (wait_generation(d.endpoint, (unsigned long)(c->reloads + 2), at, &ok) || !ok)
                c->reload_failures++;
            c->reloads++;
        }
        atomic_store(&cr.stop, 1);
        crowd_join(&cr, &c->t);
        if (!round) {
            measure_after(c, &d);
            c->rss_mid = c->rss_after;
        }
    }
    sp_proto_reply *s = get_status(d.endpoint);
    snprintf(c->note, sizeof c->note, "%d reloads, %d failed; models generation now %lu",
             c->reloads, c->reload_failures, s ? s->status.models_generation : 0);
    status_free(s);
    measure_after(c, &d);
    c->daemon_exit = daemon_stop(&d);
    finish(c, c->reloads == 20 && c->reload_failures == 0 &&
                  c->t.answered + tally_refused(&c->t) == c->t.sent);
}

static void run_kill9(void)
{
    campaign *c = new_campaign("kill9", "kill -9 under load, restart; 6 clients retry the same "
                               "job ids; a second round on the new process");
    daemon_t d;
    const char *extra[] = {"--workers", "2", "--queue-length", "16", "--busy-retry-ms", "10", NULL};
    if (daemon_new(&d, c->name, extra))
        return;
    crowd cr;
    /* per-try timeout 1 s, up to 60 tries: a client outlives the restart */
    crowd_start(&cr, d.endpoint, 6, g_quick ? 20 : 50, "kill9", 1000, 60, 500, 1500);
    while (atomic_load(&cr.progress) < 60)
        harness_sleep_ms(5);
    long done_before = atomic_load(&cr.progress);
    kill(d.pid, SIGKILL);
    int st;
    waitpid(d.pid, &st, 0);
    d.pid = 0;
    int restarted = daemon_start(&d) == 0;
    if (restarted)
        measure_now(c, &d); /* the new process, its clients already retrying */
    crowd_join(&cr, &c->t);
    snprintf(c->note, sizeof c->note, "killed after %ld final replies, restarted: %s; %ld resends",
             done_before, restarted ? "yes" : "no", c->t.resends);
    if (restarted) {
        /* The baseline was read as the new process came up, before its load's working set
         * (connections, thread arenas) existed: memory is judged on a second, identical
         * round against what the first left, as in the two-round campaigns. */
        measure_after(c, &d);
        c->rss_mid = c->rss_after;
        crowd_start(&cr, d.endpoint, 6, g_quick ? 20 : 50, "kill9b", 1000, 60, 500, 1500);
        crowd_join(&cr, &c->t);
        measure_after(c, &d);
        c->daemon_exit = daemon_stop(&d);
    }
    finish(c, restarted && c->t.answered + tally_refused(&c->t) == c->t.sent);
}

static void run_corrupt(void)
{
    campaign *c = new_campaign("corrupt", "a template file corrupted on disk, SIGHUP under load, then repaired");
    daemon_t d;
    const char *extra[] = {"--workers", "2", "--queue-length", "16", "--busy-retry-ms", "10", NULL};
    if (daemon_new(&d, c->name, extra))
        return;
    measure_before(c, &d);
    crowd cr;
    crowd_start(&cr, d.endpoint, 4, -1, "corrupt", 20000, 3, 500, 1500);
    char path[PATH_MAX + 32], saved[PATH_MAX + 40];
    snprintf(path, sizeof path, "%s/chair_arms.json", d.models);
    snprintf(saved, sizeof saved, "%s.saved", path);
    harness_copy_file(path, saved);
    /* truncated in the middle of an object, as a half-written copy would be */
    FILE *f = fopen(path, "r+");
    if (f) {
        fseek(f, 0, SEEK_END);
        long size = ftell(f);
        fclose(f);
        truncate(path, size / 2);
    }
    while (atomic_load(&cr.progress) < 20)
        harness_sleep_ms(5);
    double at = last_reload_at(d.endpoint);
    kill(d.pid, SIGHUP);
    int ok = 1;
    int waited = wait_generation(d.endpoint, 2, at, &ok);
    sp_proto_reply *s = get_status(d.endpoint);
    int kept = s && s->status.models_generation == 1 && !s->status.last_reload.ok;
    char why[160] = "";
    if (s)
        snprintf(why, sizeof why, "%.150s", s->status.last_reload.error);
    status_free(s);
    c->reloads++;
    int refused_as_expected = waited == 0 && !ok && kept;
    c->reloads_refused_as_expected = refused_as_expected;
    /* repaired: the next reload takes */
    rename(saved, path);
    at = last_reload_at(d.endpoint);
    kill(d.pid, SIGHUP);
    ok = 0;
    if (wait_generation(d.endpoint, 2, at, &ok) || !ok)
        c->reload_failures++;
    c->reloads++;
    atomic_store(&cr.stop, 1);
    crowd_join(&cr, &c->t);
    snprintf(c->note, sizeof c->note, "corrupt reload refused, generation 1 kept: %s (%.90s); "
             "repaired reload ok: %s", refused_as_expected ? "yes" : "no", why,
             c->reload_failures ? "no" : "yes");
    measure_after(c, &d);
    c->daemon_exit = daemon_stop(&d);
    finish(c, refused_as_expected && c->reload_failures == 0 &&
                  c->t.answered + tally_refused(&c->t) == c->t.sent);
}

/* ------------------------------------------------------------------ bad inputs */

typedef struct {
    char kind[64];
    const char *layer;       /* protocol or file */
    char expected[32];
    char answered[48];
    char message[160];
    int ok;
} bad_input;

#define MAX_BAD 96
static bad_input g_bad[MAX_BAD];
static int g_nbad;

/* Sends frames (after the delimiter) on a fresh client and returns the first reply's
 * code name ("ok:TYPE" for a non-error), or "no reply". */
static void probe(const char *endpoint, const char *kind, const char *expected,
                  const sp_proto_frame *f, int n)
{
    bad_input *b = &g_bad[g_nbad++];
    snprintf(b->kind, sizeof b->kind, "%s", kind);
    b->layer = "protocol";
    snprintf(b->expected, sizeof b->expected, "%s", expected);
    sp_proto_error e;
    sp_client *c = sp_client_new(endpoint, &e);
    snprintf(b->answered, sizeof b->answered, "no reply");
    sp_proto_msg in = {0};
    if (c && sp_client_send(c, f, n, 0, &e) == 0 && sp_client_recv(c, 10000, &in, &e) == 0) {
        sp_proto_reply *r = calloc(1, sizeof *r);
        sp_proto_reply_init(r);
        if (sp_proto_decode_reply(in.f, in.n, r, &e))
            snprintf(b->answered, sizeof b->answered, "undecodable reply");
        else if (r->type == SP_PROTO_T_ERROR) {
            snprintf(b->answered, sizeof b->answered, "%s", sp_proto_code_name(r->code));
            snprintf(b->message, sizeof b->message, "%.150s", r->message);
        } else
            snprintf(b->answered, sizeof b->answered, "ok:%s", sp_proto_type_name(r->type));
        sp_proto_reply_clear(r);
        free(r);
    }
    sp_proto_msg_clear(&in);
    sp_client_destroy(&c);
    b->ok = strcmp(b->answered, b->expected) == 0;
}

static void probe_header(const char *endpoint, const char *kind, const char *expected,
                         const char *header, const void *payload, size_t bytes, int n_payload)
{
    sp_proto_frame f[12];
    f[0] = (sp_proto_frame){(void *)header, strlen(header)};
    for (int i = 0; i < n_payload && i < 11; i++)
        f[1 + i] = (sp_proto_frame){(void *)payload, bytes};
    probe(endpoint, kind, expected, f, 1 + n_payload);
}

static void run_bad_protocol(campaign *c, const daemon_t *d)
{
    const char *E = d->endpoint;
    size_t n = g_n, bytes = 12 * n;
    char h[70000];
#define FIT(job, more) \
    (snprintf(h, sizeof h, "{\"v\":1,\"type\":\"fit\",\"job\":\"%s\",\"template\":" \
              "\"chair_four_legs\",\"points\":%zu%s}", job, n, more), h)
    probe_header(E, "not JSON", "malformed", "this is not json", NULL, 0, 0);
    probe_header(E, "JSON array, not an object", "malformed", "[1,2,3]", NULL, 0, 0);
    probe_header(E, "empty header frame", "malformed", "", NULL, 0, 0);
    {
        char nul[] = "{\"v\":1,\"type\":\"ping\",\"job\":\"x\"}";
        nul[5] = '\0';
        sp_proto_frame f = {nul, sizeof nul - 1};
        probe(E, "NUL byte in the header", "malformed", &f, 1);
    }
    probe_header(E, "invalid UTF-8", "malformed", "{\"v\":1,\"type\":\"ping\",\"job\":\"\xff\xfe\"}",
                 NULL, 0, 0);
    probe_header(E, "field given twice", "malformed",
                 "{\"v\":1,\"v\":1,\"type\":\"ping\",\"job\":\"dup\"}", NULL, 0, 0);
    probe_header(E, "protocol version 2", "bad_version", "{\"v\":2,\"type\":\"ping\",\"job\":\"v2\"}",
                 NULL, 0, 0);
    probe_header(E, "no version", "missing_field", "{\"type\":\"ping\",\"job\":\"nov\"}", NULL, 0, 0);
    probe_header(E, "unknown request type", "unknown_type",
                 "{\"v\":1,\"type\":\"teleport\",\"job\":\"t\"}", NULL, 0, 0);
    probe_header(E, "no job id", "missing_field", "{\"v\":1,\"type\":\"ping\"}", NULL, 0, 0);
    probe_header(E, "job id with bad characters", "bad_field",
                 "{\"v\":1,\"type\":\"ping\",\"job\":\"a b/c\"}", NULL, 0, 0);
    probe_header(E, "job id of 65 characters", "bad_field",
                 "{\"v\":1,\"type\":\"ping\",\"job\":\"aaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaaa\"}",
                 NULL, 0, 0);
    probe_header(E, "null field", "bad_field", "{\"v\":1,\"type\":\"ping\",\"job\":null}", NULL, 0, 0);
    probe_header(E, "unknown top-level field", "unknown_field", FIT("uf", ",\"colour\":1"), g_xyz,
                 bytes, 1);
    probe_header(E, "unknown option", "unknown_field", FIT("uo", ",\"options\":{\"speed\":1}"),
                 g_xyz, bytes, 1);
    probe_header(E, "no template", "missing_field",
                 "{\"v\":1,\"type\":\"fit\",\"job\":\"nt\",\"points\":9}", g_xyz, 108, 1);
    probe_header(E, "points as a string", "bad_field",
                 "{\"v\":1,\"type\":\"fit\",\"job\":\"ps\",\"template\":\"chair_arms\",\"points\":\"9\"}",
                 g_xyz, 108, 1);
    probe_header(E, "fractional point count", "bad_field",
                 "{\"v\":1,\"type\":\"fit\",\"job\":\"pf\",\"template\":\"chair_arms\",\"points\":9.5}",
                 g_xyz, 108, 1);
    probe_header(E, "option out of range", "bad_field", FIT("or", ",\"options\":{\"starts\":0}"),
                 g_xyz, bytes, 1);
    probe_header(E, "zero points", "too_few_points",
                 "{\"v\":1,\"type\":\"fit\",\"job\":\"p0\",\"template\":\"chair_arms\",\"points\":0}",
                 "", 0, 1);
    {
        float *many = calloc(3 * 5001, sizeof *many);
        probe_header(E, "points over max_points", "too_many_points",
                     "{\"v\":1,\"type\":\"fit\",\"job\":\"pm\",\"template\":\"chair_arms\","
                     "\"points\":5001}", many, 12 * 5001, 1);
        free(many);
    }
    probe_header(E, "payload 12 bytes short", "size_mismatch", FIT("sm", ""), g_xyz, bytes - 12, 1);
    {
        float *bad = malloc(bytes);
        memcpy(bad, g_xyz, bytes);
        bad[3 * 5 + 2] = NAN;
        probe_header(E, "NaN coordinate", "bad_points", FIT("nan", ""), bad, bytes, 1);
        memcpy(bad, g_xyz, bytes);
        bad[3 * 7] = INFINITY;
        probe_header(E, "infinite coordinate", "bad_points", FIT("inf", ""), bad, bytes, 1);
        for (size_t i = 0; i < 3 * n; i++)
            bad[i] = 0.25f;
        probe_header(E, "every point at one spot", "bad_points", FIT("one", ""), bad, bytes, 1);
        free(bad);
    }
    probe_header(E, "an extra payload frame", "bad_frames", FIT("xf", ""), g_xyz, bytes, 2);
    probe_header(E, "no payload frame", "bad_frames", FIT("nf", ""), NULL, 0, 0);
    probe_header(E, "ten frames", "bad_frames", "{\"v\":1,\"type\":\"ping\",\"job\":\"f10\"}", "x",
                 1, 9);
    {
        size_t big = (size_t)1100 << 10; /* over max_message_bytes (1 MiB), under the frame cap */
        char *huge = calloc(1, big);
        probe_header(E, "message over max_message_bytes", "too_large",
                     "{\"v\":1,\"type\":\"fit\",\"job\":\"big\",\"template\":\"chair_arms\","
                     "\"points\":93866}", huge, big, 1);
        free(huge);
    }
    {
        memset(h, ' ', sizeof h);
        const char *pre = "{\"v\":1,\"type\":\"ping\",\"job\":\"hb\"";
        memcpy(h, pre, strlen(pre));
        h[66000] = '}';
        h[66001] = '\0';
        probe_header(E, "header over 64 KiB", "too_large", h, NULL, 0, 0);
    }
    {
        /* a frame over the socket's MAXMSGSIZE: libzmq drops the connection, no reply */
        size_t giant = (size_t)3 << 20;
        char *g = calloc(1, giant);
        probe_header(E, "frame over MAXMSGSIZE (connection dropped)", "no reply",
                     "{\"v\":1,\"type\":\"ping\",\"job\":\"giant\"}", g, giant, 1);
        free(g);
    }
    probe_header(E, "unknown template", "unknown_template",
                 "{\"v\":1,\"type\":\"fit\",\"job\":\"ut\",\"template\":\"chair_rocking\",\"points\":9}",
                 g_xyz, 108, 1);
    snprintf(h, sizeof h, "{\"v\":1,\"type\":\"parse\",\"job\":\"uf2\",\"points\":%zu,"
             "\"family\":\"spaceship\"}", n);
    probe_header(E, "unknown family", "unknown_family", h, g_xyz, bytes, 1);
    snprintf(h, sizeof h, "{\"v\":1,\"type\":\"parse\",\"job\":\"pm2\",\"points\":%zu,\"pose\":"
             "{\"matrix\":[2,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1]}}", n);
    probe_header(E, "pose matrix not rigid", "bad_field", h, g_xyz, bytes, 1);
    probe_header(E, "deadline over max_deadline_s", "bad_field",
                 FIT("dl", ",\"deadline_ms\":99999999"), g_xyz, bytes, 1);
    probe_header(E, "deadline of 0 ms", "bad_field", FIT("dl0", ",\"deadline_ms\":0"), g_xyz, bytes, 1);
    {
        float *many = calloc(3 * 4000, sizeof *many);
        for (size_t i = 0; i < 4000; i++)
            memcpy(many + 3 * i, g_xyz + 3 * (i % n), 12);
        probe_header(E, "memory estimate over max_job_memory", "too_much_memory",
                     "{\"v\":1,\"type\":\"fit\",\"job\":\"mem\",\"template\":\"chair_arms\","
                     "\"points\":4000}", many, 12 * 4000, 1);
        free(many);
    }
    probe_header(E, "a deadline the job cannot meet", "timeout",
                 FIT("tmo", ",\"deadline_ms\":1,\"options\":{\"starts\":64,\"max_evals\":10000000}"),
                 g_xyz, bytes, 1);
    {
        /* the same id for a different request within the cache's lifetime */
        sp_proto_error e;
        sp_client *cl = sp_client_new(E, &e);
        FIT("reused", ",\"options\":{\"starts\":1,\"max_evals\":200}");
        sp_proto_frame f[2] = {{h, strlen(h)}, {g_xyz, bytes}};
        sp_proto_msg in = {0};
        int first_ok = cl && sp_client_send(cl, f, 2, 0, &e) == 0 &&
                       sp_client_recv(cl, 10000, &in, &e) == 0;
        sp_proto_msg_clear(&in);
        bad_input *b = &g_bad[g_nbad++];
        snprintf(b->kind, sizeof b->kind, "job id reused for a different request");
        b->layer = "protocol";
        snprintf(b->expected, sizeof b->expected, "job_id_reused");
        snprintf(b->answered, sizeof b->answered, "no reply");
        FIT("reused", ",\"options\":{\"starts\":2,\"max_evals\":200}");
        f[0] = (sp_proto_frame){h, strlen(h)};
        if (first_ok && sp_client_send(cl, f, 2, 0, &e) == 0 &&
            sp_client_recv(cl, 10000, &in, &e) == 0) {
            sp_proto_reply *r = calloc(1, sizeof *r);
            sp_proto_reply_init(r);
            if (sp_proto_decode_reply(in.f, in.n, r, &e) == 0)
                snprintf(b->answered, sizeof b->answered, "%s",
                         r->type == SP_PROTO_T_ERROR ? sp_proto_code_name(r->code) : "ok");
            snprintf(b->message, sizeof b->message, "%.150s", r->message);
            sp_proto_reply_clear(r);
            free(r);
        }
        sp_proto_msg_clear(&in);
        b->ok = strcmp(b->answered, b->expected) == 0;
        sp_client_destroy(&cl);
    }
    /* issue 18: strings read whole, points float can normalise */
    probe_header(E, "escaped NUL in the job id", "bad_field",
                 "{\"v\":1,\"type\":\"ping\",\"job\":\"ab\\u0000cd\"}", NULL, 0, 0);
    probe_header(E, "escaped NUL in the type", "bad_field",
                 "{\"v\":1,\"type\":\"ping\\u0000x\",\"job\":\"nt0\"}", NULL, 0, 0);
    probe_header(E, "escaped NUL in a field name", "bad_field",
                 FIT("nk0", ",\"options\\u0000typo\":{}"), g_xyz, bytes, 1);
    probe_header(E, "escaped NUL in the template name", "bad_field",
                 "{\"v\":1,\"type\":\"fit\",\"job\":\"tn0\",\"template\":\"chair_arms\\u0000x\","
                 "\"points\":9}", g_xyz, 108, 1);
    probe_header(E, "escaped NUL in a cancel target", "bad_field",
                 "{\"v\":1,\"type\":\"cancel\",\"job\":\"ct0\",\"target\":\"robot\\u0000X\"}",
                 NULL, 0, 0);
    {
        float *far = malloc(bytes);
        memcpy(far, g_xyz, bytes);
        for (size_t i = n / 2; i < n; i++)
            far[3 * i] += 1e30f;
        probe_header(E, "points 1e30 apart", "bad_points", FIT("far30", ""), far, bytes, 1);
        for (size_t i = 0; i < 3 * n; i++)
            far[i] = (i % 2 ? -1 : 1) * 3.4e38f;
        probe_header(E, "points near FLT_MAX", "bad_points", FIT("fltmax", ""), far, bytes, 1);
        memcpy(far, g_xyz, bytes);
        far[3 * (n - 1) + 1] = 1e20f;
        probe_header(E, "one outlier 1e20 away", "bad_points", FIT("out20", ""), far, bytes, 1);
        free(far);
    }
    probe_header(E, "cancel of an unknown job", "ok:cancel",
                 "{\"v\":1,\"type\":\"cancel\",\"job\":\"cx\",\"target\":\"nobody\"}", NULL, 0, 0);
    {
        sp_proto_frame f[2] = {{g_xyz, bytes}, {(void *)"{}", 2}};
        probe(E, "binary frame where the header belongs", "malformed", f, 2);
    }
#undef FIT
    (void)c;
}

/* A point file the client reads: the answer is its exit status and first error line. */
static void probe_file(const daemon_t *d, const char *kind, const char *name, const void *data,
                       size_t n, int expected_exit)
{
    bad_input *b = &g_bad[g_nbad++];
    snprintf(b->kind, sizeof b->kind, "%s", kind);
    b->layer = "file";
    snprintf(b->expected, sizeof b->expected, "exit %d", expected_exit);
    char path[PATH_MAX + 64], errpath[PATH_MAX + 64], exe[PATH_MAX];
    snprintf(path, sizeof path, "%s/bad-%s", g_work, name);
    snprintf(errpath, sizeof errpath, "%s/bad-%s.err", g_work, name);
    snprintf(exe, sizeof exe, "%.4000s/client/scanparse", g_build);
    if (data)
        harness_write_bytes(path, data, n);
    else
        unlink(path);
    fflush(stdout);
    pid_t pid = fork();
    if (pid == 0) {
        int fd = open(errpath, O_WRONLY | O_CREAT | O_TRUNC, 0600);
        int devnull = open("/dev/null", O_WRONLY);
        dup2(fd, 2);
        dup2(devnull, 1);
        const char *argv[] = {exe, "fit", path, "--template", "chair_four_legs", "--endpoint",
                              d->endpoint, "--timeout", "10", "--retries", "0", "--quiet",
                              "--out", g_work, NULL};
        execve(exe, (char *const *)argv, environ);
        _exit(127);
    }
    int st = 0;
    waitpid(pid, &st, 0);
    int code = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
    snprintf(b->answered, sizeof b->answered, "exit %d", code);
    FILE *f = fopen(errpath, "r");
    if (f) {
        if (fgets(b->message, sizeof b->message, f))
            b->message[strcspn(b->message, "\n")] = '\0';
        fclose(f);
    }
    b->ok = code == expected_exit && b->message[0];
}

static void run_bad_files(const daemon_t *d)
{
    probe_file(d, "empty PLY file", "empty.ply", "", 0, 3);
    const char *ply_trunc = "ply\nformat binary_little_endian 1.0\nelement vertex 100\n"
                            "property float x\nproperty float y\nproperty float z\nend_header\n"
                            "\x01\x02\x03\x04\x05\x06";
    probe_file(d, "binary PLY truncated", "trunc.ply", ply_trunc, strlen(ply_trunc), 3);
    const char *ply_junk = "ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\n"
                           "end_header\n1\n2\n3\n";
    probe_file(d, "PLY without y and z", "noyz.ply", ply_junk, strlen(ply_junk), 3);
    const char *ply_huge = "ply\nformat binary_little_endian 1.0\nelement vertex 4000000000\n"
                           "property float x\nproperty float y\nproperty float z\nend_header\n";
    probe_file(d, "PLY claiming 4e9 vertices", "huge.ply", ply_huge, strlen(ply_huge), 3);
    const char *ply_fmt = "ply\nformat sideways 9.0\nelement vertex 1\nend_header\n";
    probe_file(d, "PLY with an unknown format", "fmt.ply", ply_fmt, strlen(ply_fmt), 3);
    const char *pcd_bin = "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                          "WIDTH 50\nHEIGHT 1\nPOINTS 50\nDATA binary\n\x00\x00\x80\x3f";
    probe_file(d, "PCD binary truncated", "trunc.pcd", pcd_bin, strlen(pcd_bin) + 3, 3);
    const char *pcd_fields = "VERSION .7\nFIELDS a b c\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                             "WIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n";
    probe_file(d, "PCD without x y z fields", "fields.pcd", pcd_fields, strlen(pcd_fields), 3);
    const char *pcd_lzf = "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                          "WIDTH 10\nHEIGHT 1\nPOINTS 10\nDATA binary_compressed\n"
                          "\x10\x00\x00\x00\x78\x00\x00\x00\xe0\xff\xff\xff\xff\xff\xff\xff"
                          "\xff\xff\xff\xff\xff\xff\xff\xff";
    probe_file(d, "PCD binary_compressed with a bad LZF stream", "lzf.pcd", pcd_lzf,
               strlen(pcd_lzf) + 20, 3);
    const char *pcd_wh = "VERSION .7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                         "WIDTH 3\nHEIGHT 2\nPOINTS 5\nDATA ascii\n1 2 3\n";
    probe_file(d, "PCD whose POINTS is not WIDTH x HEIGHT", "wh.pcd", pcd_wh, strlen(pcd_wh), 3);
    const char *xyz_word = "0 0 0\n1 1 1\n1 zebra 2\n";
    probe_file(d, "XYZ with a word for a number", "word.xyz", xyz_word, strlen(xyz_word), 3);
    const char *xyz_inf = "0 0 0\n1 1 1\ninf 2 3\n";
    probe_file(d, "XYZ with an infinite coordinate", "inf.xyz", xyz_inf, strlen(xyz_inf), 3);
    const char *obj_none = "# no vertices\nf 1 2 3\n";
    probe_file(d, "OBJ with no vertices", "none.obj", obj_none, strlen(obj_none), 3);
    const char bin[] = {'\x7f', 'E', 'L', 'F', '\0', '\1', '\2'};
    probe_file(d, "binary junk as XYZ text", "junk.xyz", bin, sizeof bin, 3);
    probe_file(d, "unknown extension", "cloud.foo", "1 2 3\n", 6, 3);
    probe_file(d, "file that does not exist", "missing.ply", NULL, 0, 3);
    /* well-formed files with too few points: the client's own encoder refuses to send */
    const char *xyz_few = "0 0 0\n1 0 0\n0 1 0\n";
    probe_file(d, "XYZ of 3 points (client: too_few_points)", "few.xyz", xyz_few,
               strlen(xyz_few), 2);
    /* well-formed points the daemon refuses: exit 1 with its code */
    char flat[4096];
    size_t k = 0;
    for (int i = 0; i < 40; i++)
        k += (size_t)snprintf(flat + k, sizeof flat - k, "0.5 0.5 0.5\n");
    probe_file(d, "XYZ with every point at one spot (daemon: bad_points)", "flat.xyz", flat, k, 1);
}

static void run_bad_inputs(void)
{
    campaign *c = new_campaign("bad_input", "every kind of bad message and point file, each once");
    daemon_t d;
    const char *extra[] = {"--workers", "1", "--max-points", "5000", "--max-message-bytes", "1M",
                           "--max-job-memory", "512K", "--max-deadline-s", "600", NULL};
    if (daemon_new(&d, c->name, extra))
        return;
    measure_before(c, &d);
    run_bad_protocol(c, &d);
    run_bad_files(&d);
    int good = 0;
    for (int i = 0; i < g_nbad; i++)
        good += g_bad[i].ok;
    /* ...and a good job is still served */
    crowd cr;
    crowd_start(&cr, d.endpoint, 1, 5, "after-bad", 20000, 3, 50, 300);
    crowd_join(&cr, &c->t);
    snprintf(c->note, sizeof c->note, "%d kinds of bad input, %d answered as expected", g_nbad, good);
    measure_after(c, &d);
    c->daemon_exit = daemon_stop(&d);
    if (good != g_nbad)
        add_why(c, "a bad input answered other than expected (UNEXPECTED below)");
    finish(c, good == g_nbad && g_nbad >= 30 && c->t.answered == 5);
}

/* ------------------------------------------------------------------ issue 18 */

/* SIGSTOP for 2 s under load, then SIGCONT: clients time out and retry (Lazy Pirate) while
 * the daemon is stopped; afterwards every job id must have one final reply, never two. */
static void run_stop_cont(void)
{
    campaign *c = new_campaign("stop_cont", "SIGSTOP 2 s under load, SIGCONT; 6 clients retry "
                               "every 300 ms: one reply per job id");
    daemon_t d;
    const char *extra[] = {"--workers", "2", "--queue-length", "16", "--busy-retry-ms", "10", NULL};
    if (daemon_new(&d, c->name, extra))
        return;
    measure_before(c, &d);
    crowd cr;
    crowd_start(&cr, d.endpoint, 6, g_quick ? 30 : 80, "stopcont", 300, 40, 500, 1500);
    while (atomic_load(&cr.progress) < 40)
        harness_sleep_ms(5);
    kill(d.pid, SIGSTOP);
    harness_sleep_ms(1000);
    harness_sleep_ms(1000);
    kill(d.pid, SIGCONT);
    crowd_join(&cr, &c->t);
    snprintf(c->note, sizeof c->note, "%ld resends across the stop; answered twice %ld",
             c->t.resends, c->t.twice);
    measure_after(c, &d);
    c->daemon_exit = daemon_stop(&d);
    finish(c, c->t.answered + tally_refused(&c->t) == c->t.sent);
}

/* 1,100 connections that never finish a handshake, from a daemon started under a soft
 * limit of 1,024 descriptors: pings and jobs are still served, fast. */
static void run_idle_fds(void)
{
    campaign *c = new_campaign("idle_fds", "1,100 idle tcp connections under a soft limit of "
                               "1,024: ping within 100 ms, jobs served, idle ones dropped");
    struct rlimit mine, low;
    if (getrlimit(RLIMIT_NOFILE, &mine) == 0 && mine.rlim_max < 4096) {
        struct rlimit raised = {.rlim_cur = mine.rlim_cur, .rlim_max = 4096};
        if (setrlimit(RLIMIT_NOFILE, &raised) == 0) /* root may; CI runs as root */
            mine = raised;
    }
    if (getrlimit(RLIMIT_NOFILE, &mine) || mine.rlim_max < 4096) {
        snprintf(c->note, sizeof c->note, "not run: the hard limit on open files is too low");
        add_why(c, "not run: the hard limit on open files is under 4096");
        return;
    }
    low = mine;
    low.rlim_cur = 1024;
    setrlimit(RLIMIT_NOFILE, &low);
    daemon_t d;
    const char *extra[] = {"--workers", "2", "--handshake-ms", "2000", NULL};
    int rc = daemon_new(&d, c->name, extra);
    setrlimit(RLIMIT_NOFILE, &mine);
    if (rc)
        return;
    measure_before(c, &d);
    enum { IDLE = 1100 };
    int *fds = malloc(IDLE * sizeof *fds), opened = 0;
    int port = atoi(strrchr(d.endpoint, ':') + 1);
    struct sockaddr_in a = {.sin_family = AF_INET, .sin_port = htons((uint16_t)port),
                            .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
    while (fds && opened < IDLE) {
        int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
        if (fd < 0 || connect(fd, (struct sockaddr *)&a, sizeof a)) {
            if (fd >= 0)
                close(fd);
            break;
        }
        fds[opened++] = fd;
    }
    harness_sleep_ms(300);
    long long worst = 0;
    int pings = 0;
    for (int i = 0; i < 20; i++) {
        long long t0 = harness_now_ms();
        pings += ping_once(d.endpoint, 2000);
        long long dt = harness_now_ms() - t0;
        worst = dt > worst ? dt : worst;
    }
    crowd cr;
    crowd_start(&cr, d.endpoint, 4, g_quick ? 10 : 25, "idlefds", 20000, 3, 200, 300);
    crowd_join(&cr, &c->t);
    for (int i = 0; i < opened; i++)
        close(fds[i]);
    free(fds);
    snprintf(c->note, sizeof c->note, "%d idle connections; %d of 20 pings (each a new client, "
             "connect included) answered, the slowest in %lld ms", opened, pings, worst);
    measure_after(c, &d);
    c->daemon_exit = daemon_stop(&d);
    if (opened != IDLE)
        add_why(c, "fewer idle connections opened than asked");
    if (pings != 20)
        add_why(c, "a ping went unanswered");
    if (worst >= 100)
        add_why(c, "the slowest ping took 100 ms or more");
    finish(c, opened == IDLE && pings == 20 && worst < 100 &&
                  c->t.answered + tally_refused(&c->t) == c->t.sent);
}

/* The daemon's status, 0 when it came. */
static int status_of(sp_client *c, sp_proto_status_reply *out)
{
    sp_proto_request r;
    sp_proto_request_init(&r, SP_PROTO_T_STATUS, "totals-status");
    sp_proto_msg m = {0}, raw = {0};
    sp_proto_error e;
    sp_proto_reply *rep = calloc(1, sizeof *rep);
    sp_client_options o = {.timeout_ms = 5000, .retries = 2, .busy_retries = 0};
    int rc = rep && sp_proto_encode_request(&r, &m, &e) == 0 &&
                     sp_client_call(c, &m, "totals-status", &o, rep, &raw, NULL, &e) == 0 &&
                     rep->type == SP_PROTO_T_STATUS
                 ? 0
                 : -1;
    if (rc == 0)
        *out = rep->status;
    if (rep)
        sp_proto_reply_clear(rep);
    free(rep);
    sp_proto_msg_clear(&m);
    sp_proto_msg_clear(&raw);
    return rc;
}

/* The whole message and the replies waiting: a 40 x 24 MiB message, and 200k-point
 * replies for a reader that never reads. */
static void run_totals(void)
{
    campaign *c = new_campaign("totals", "a message of 40 frames of 24 MiB; 200k-point replies "
                               "to a reader that never reads");
    daemon_t d;
    const char *extra[] = {"--workers", "2", "--max-pending-reply-bytes", "16M",
                           "--max-pending-reply-total", "32M", "--max-jobs-per-peer", "300",
                           "--queue-length", "300", NULL};
    if (daemon_new(&d, c->name, extra))
        return;
    measure_before(c, &d);
    int good = 0;
    long hwm0 = proc_hwm_kb(d.pid);
    void *ctx = zmq_ctx_new(), *s = zmq_socket(ctx, ZMQ_DEALER);
    int linger = 0, one = 1, small = 64 << 10;
    zmq_setsockopt(s, ZMQ_LINGER, &linger, sizeof linger);
    const size_t frame = (size_t)24 << 20;
    char *buf = calloc(1, frame);
    long peak = hwm0;
    if (buf && zmq_connect(s, d.endpoint) == 0) {
        zmq_send(s, "", 0, ZMQ_SNDMORE);
        const char *hdr = "{\"v\":1,\"type\":\"ping\",\"job\":\"huge\"}";
        zmq_send(s, hdr, strlen(hdr), ZMQ_SNDMORE);
        for (int i = 0; i < 40; i++)
            zmq_send_const(s, buf, frame, i + 1 < 40 ? ZMQ_SNDMORE : 0);
        for (int i = 0; i < 15; i++)
            harness_sleep_ms(100);
        peak = proc_hwm_kb(d.pid);
    }
    zmq_close(s);
    /* the reader that never reads: it takes one message, its kernel little more */
    s = zmq_socket(ctx, ZMQ_DEALER);
    zmq_setsockopt(s, ZMQ_LINGER, &linger, sizeof linger);
    zmq_setsockopt(s, ZMQ_RCVHWM, &one, sizeof one);
    zmq_setsockopt(s, ZMQ_RCVBUF, &small, sizeof small);
    const size_t n = 200000;
    const int jobs = g_quick ? 40 : 240;
    float *xyz = malloc(12 * n);
    int sent = 0;
    if (xyz && zmq_connect(s, d.endpoint) == 0) {
        for (size_t i = 0; i < n; i++)
            for (int k = 0; k < 3; k++)
                xyz[3 * i + k] = g_xyz[3 * (i % g_n) + k] + 1e-4f * (float)((i * 7 + k) % 13);
        sp_proto_error e;
        sp_client *st = sp_client_new(d.endpoint, &e);
        sp_proto_status_reply s0 = {0};
        if (st && status_of(st, &s0)) /* the warm-up's jobs are in the counters already */
            sp_client_destroy(&st);
        long done0 = (long)(s0.done + s0.failed);
        for (; st && sent < jobs; sent++) {
            char h[256];
            snprintf(h, sizeof h, "{\"v\":1,\"type\":\"fit\",\"job\":\"unread-%d\",\"template\":"
                     "\"chair_four_legs\",\"points\":%zu,\"options\":{\"starts\":1,"
                     "\"max_evals\":200,\"max_points\":500}}", sent, n);
            zmq_send(s, "", 0, ZMQ_SNDMORE);
            zmq_send(s, h, strlen(h), ZMQ_SNDMORE);
            zmq_send(s, xyz, 12 * n, 0);
            if (sent % 8 == 7 || sent + 1 == jobs) { /* a few in the queue at a time */
                long long end = harness_now_ms() + 60000;
                while (harness_now_ms() < end) {
                    sp_proto_status_reply sr;
                    if (status_of(st, &sr) == 0 && (long)(sr.done + sr.failed) - done0 >= sent + 1) {
                        c->t.sent = sent + 1;
                        c->t.answered = (long)(sr.done + sr.failed) - done0;
                        break;
                    }
                    harness_sleep_ms(20);
                }
            }
        }
        sp_proto_status_reply sr = {0};
        if (st)
            status_of(st, &sr);
        long rss = proc_rss_kb(d.pid);
        snprintf(c->note, sizeof c->note, "40 x 24 MiB message: peak RSS %ld -> %ld KiB; %d "
                 "unread replies of 200k points: %llu dropped, %.1f MiB pending, RSS %ld KiB",
                 hwm0, peak, jobs, (unsigned long long)sr.replies_dropped,
                 (double)sr.pending_reply_bytes / 1048576.0, rss);
        good = peak - hwm0 < 32 * 1024 && sr.replies_dropped >= (uint64_t)(jobs - 24) &&
               sr.pending_reply_bytes <= (uint64_t)18 << 20;
        sp_client_destroy(&st);
    }
    zmq_close(s);
    zmq_ctx_term(ctx);
    free(buf);
    free(xyz);
    c->ping_after = ping_once(d.endpoint, 5000);
    c->fds_after = proc_fds(d.pid);
    c->rss_after = proc_rss_kb(d.pid);
    c->daemon_exit = daemon_stop(&d);
    /* the replies held until the reader went are not a leak: judged by extra_ok above */
    c->ok = common_checks(c, good, 0);
    printf("  %-12s %s: %s\n", c->name, c->ok ? "ok" : "FAILED", c->note);
}

/* ------------------------------------------------------------------ the soak */

static struct {
    long jobs, rss_before, rss_after, fds_before, fds_after;
    double seconds;
    int ok;
} g_soak;

static void run_soak(long jobs)
{
    campaign *c = new_campaign("soak", "the 10,000-job soak: resident memory and descriptors");
    daemon_t d;
    /* the reply cache filled by the warm-up so that both measurements see it full */
    const char *extra[] = {"--workers", "2", "--queue-length", "16", "--busy-retry-ms", "5", NULL};
    if (daemon_new(&d, c->name, extra))
        return;
    crowd cr;
    tally warm = {0};
    crowd_start(&cr, d.endpoint, 4, 250, "warm", 20000, 3, 500, 100);
    crowd_join(&cr, &warm);
    measure_before(c, &d);
    long long t0 = harness_now_ms();
    int clients = 4;
    crowd_start(&cr, d.endpoint, clients, (int)(jobs / clients), "soak", 20000, 3, 1000, 100);
    crowd_join(&cr, &c->t);
    g_soak.seconds = 1e-3 * (double)(harness_now_ms() - t0);
    measure_after(c, &d);
    c->daemon_exit = daemon_stop(&d);
    g_soak.jobs = c->t.sent;
    g_soak.rss_before = c->rss_before;
    g_soak.rss_after = c->rss_after;
    g_soak.fds_before = c->fds_before;
    g_soak.fds_after = c->fds_after;
    snprintf(c->note, sizeof c->note, "%ld jobs in %.1f s after a 1,000-job warm-up", c->t.sent,
             g_soak.seconds);
    /* within 10%, no absolute slack */
    g_soak.ok = c->fds_after <= c->fds_before &&
                (g_sanitizer || (double)c->rss_after <= 1.10 * (double)c->rss_before);
    finish(c, g_soak.ok && c->t.answered == c->t.sent);
}

/* ------------------------------------------------------------------ fuzz summaries */

static cJSON *fuzz_section(int *n_run, long *crashes)
{
    cJSON *out = cJSON_CreateObject();
    *n_run = 0;
    *crashes = 0;
    DIR *dir = opendir("build/fuzz");
    struct dirent *e;
    while (dir && (e = readdir(dir))) {
        size_t len = strlen(e->d_name);
        if (len < 6 || strcmp(e->d_name + len - 5, ".json"))
            continue;
        char path[PATH_MAX];
        snprintf(path, sizeof path, "build/fuzz/%.1000s", e->d_name);
        FILE *f = fopen(path, "rb");
        if (!f)
            continue;
        char buf[8192];
        size_t n = fread(buf, 1, sizeof buf - 1, f);
        fclose(f);
        buf[n] = '\0';
        cJSON *j = cJSON_Parse(buf);
        const cJSON *t = cJSON_GetObjectItemCaseSensitive(j, "target");
        const cJSON *x = cJSON_GetObjectItemCaseSensitive(j, "executions");
        const cJSON *s = cJSON_GetObjectItemCaseSensitive(j, "seconds");
        const cJSON *c = cJSON_GetObjectItemCaseSensitive(j, "crashes");
        if (cJSON_IsString(t) && cJSON_IsNumber(x) && cJSON_IsNumber(c)) {
            cJSON *o = cJSON_CreateObject();
            cJSON_AddNumberToObject(o, "executions", x->valuedouble);
            cJSON_AddNumberToObject(o, "seconds", cJSON_IsNumber(s) ? s->valuedouble : 0);
            cJSON_AddNumberToObject(o, "crashes", c->valuedouble);
            cJSON_AddItemToObject(out, t->valuestring, o);
            (*n_run)++;
            *crashes += (long)c->valuedouble;
        }
        cJSON_Delete(j);
    }
    if (dir)
        closedir(dir);
    return out;
}

/* ------------------------------------------------------------------ the report */

static cJSON *tally_json(const tally *t)
{
    cJSON *o = cJSON_CreateObject();
    cJSON_AddNumberToObject(o, "jobs_sent", (double)t->sent);
    cJSON_AddNumberToObject(o, "answered", (double)t->answered);
    cJSON *r = cJSON_CreateObject();
    for (int i = 0; i < SP_PROTO_N_CODES; i++)
        if (t->refused[i])
            cJSON_AddNumberToObject(r, sp_proto_code_name(i), (double)t->refused[i]);
    cJSON_AddNumberToObject(o, "refused_total", (double)tally_refused(t));
    cJSON_AddItemToObject(o, "refused", r);
    cJSON_AddNumberToObject(o, "lost", (double)t->lost);
    cJSON_AddNumberToObject(o, "answered_twice", (double)t->twice);
    cJSON_AddNumberToObject(o, "resends", (double)t->resends);
    cJSON_AddNumberToObject(o, "vanished", (double)t->vanished);
    return o;
}

/* What failed, at the end of the output, where a CI log's tail shows it. */
static void print_failures(long fuzz_crashes)
{
    int any = 0;
    for (int i = 0; i < g_nc; i++)
        if (!g_c[i].ok) {
            printf("%sFAILED %s: %s\n", any++ ? "" : "\n", g_c[i].name,
                   g_c[i].why[0] ? g_c[i].why : "did not finish (its daemon did not start? "
                                                "see stderr above and build/reliability)");
        }
    if (g_nc != N_CAMPAIGNS)
        printf("%sFAILED: %d of %d campaigns ran\n", any++ ? "" : "\n", g_nc, N_CAMPAIGNS);
    if (fuzz_crashes)
        printf("%sFAILED fuzzing: %ld crashes in build/fuzz/*.json\n", any++ ? "" : "\n",
               fuzz_crashes);
}

static int write_report(const char *out_path)
{
    tally all = {0};
    int reloads = 0, reload_failures = 0, all_ok = 1;
    for (int i = 0; i < g_nc; i++) {
        tally_add(&all, &g_c[i].t);
        reloads += g_c[i].reloads;
        reload_failures += g_c[i].reload_failures;
        all_ok &= g_c[i].ok;
    }
    all_ok &= g_nc == N_CAMPAIGNS;
    int n_fuzz;
    long fuzz_crashes;
    cJSON *fuzz = fuzz_section(&n_fuzz, &fuzz_crashes);
    all_ok &= fuzz_crashes == 0;
    int bad_ok = 0;
    for (int i = 0; i < g_nbad; i++)
        bad_ok += g_bad[i].ok;

    cJSON *root = cJSON_CreateObject();
    cJSON *ov = tally_json(&all);
    cJSON_AddNumberToObject(ov, "campaigns", g_nc);
    cJSON_AddNumberToObject(ov, "campaigns_ok", 0);
    int n_ok = 0;
    for (int i = 0; i < g_nc; i++)
        n_ok += g_c[i].ok;
    cJSON_ReplaceItemInObject(ov, "campaigns_ok", cJSON_CreateNumber(n_ok));
    cJSON_AddNumberToObject(ov, "reloads_under_load", reloads);
    cJSON_AddNumberToObject(ov, "reload_failures", reload_failures);
    cJSON_AddNumberToObject(ov, "bad_input_kinds", g_nbad);
    cJSON_AddNumberToObject(ov, "bad_input_answered_as_expected", bad_ok);
    cJSON_AddNumberToObject(ov, "fuzz_targets_run", n_fuzz);
    cJSON_AddNumberToObject(ov, "fuzz_crashes", (double)fuzz_crashes);
    cJSON_AddBoolToObject(ov, "sanitizer_build", g_sanitizer);
    cJSON_AddBoolToObject(ov, "ok", all_ok);
    cJSON_AddItemToObject(root, "overall", ov);

    cJSON *camps = cJSON_CreateObject();
    for (int i = 0; i < g_nc; i++) {
        campaign *c = &g_c[i];
        cJSON *o = tally_json(&c->t);
        cJSON_AddStringToObject(o, "what", c->what);
        cJSON_AddBoolToObject(o, "ping_after", c->ping_after);
        cJSON_AddNumberToObject(o, "rss_kb_before", (double)c->rss_before);
        if (c->rss_mid)
            cJSON_AddNumberToObject(o, "rss_kb_after_first_round", (double)c->rss_mid);
        cJSON_AddNumberToObject(o, "rss_kb_after", (double)c->rss_after);
        cJSON_AddNumberToObject(o, "fds_before", (double)c->fds_before);
        cJSON_AddNumberToObject(o, "fds_after", (double)c->fds_after);
        cJSON_AddNumberToObject(o, "daemon_exit", c->daemon_exit);
        if (c->reloads) {
            cJSON_AddNumberToObject(o, "reloads", c->reloads);
            cJSON_AddNumberToObject(o, "reload_failures", c->reload_failures);
        }
        cJSON_AddStringToObject(o, "note", c->note);
        cJSON_AddBoolToObject(o, "ok", c->ok);
        cJSON_AddItemToObject(camps, c->name, o);
    }
    cJSON_AddItemToObject(root, "campaigns", camps);

    cJSON *bad = cJSON_CreateArray();
    for (int i = 0; i < g_nbad; i++) {
        cJSON *o = cJSON_CreateObject();
        cJSON_AddStringToObject(o, "kind", g_bad[i].kind);
        cJSON_AddStringToObject(o, "layer", g_bad[i].layer);
        cJSON_AddStringToObject(o, "expected", g_bad[i].expected);
        cJSON_AddStringToObject(o, "answered", g_bad[i].answered);
        cJSON_AddStringToObject(o, "message", g_bad[i].message);
        cJSON_AddBoolToObject(o, "ok", g_bad[i].ok);
        cJSON_AddItemToArray(bad, o);
    }
    cJSON_AddItemToObject(root, "bad_inputs", bad);

    cJSON *soak = cJSON_CreateObject();
    cJSON_AddNumberToObject(soak, "jobs", (double)g_soak.jobs);
    cJSON_AddNumberToObject(soak, "seconds", g_soak.seconds);
    cJSON_AddNumberToObject(soak, "rss_kb_before", (double)g_soak.rss_before);
    cJSON_AddNumberToObject(soak, "rss_kb_after", (double)g_soak.rss_after);
    cJSON_AddNumberToObject(soak, "rss_growth",
                            g_soak.rss_before > 0 ? (double)(g_soak.rss_after - g_soak.rss_before) /
                                                        (double)g_soak.rss_before : 0);
    cJSON_AddNumberToObject(soak, "fds_before", (double)g_soak.fds_before);
    cJSON_AddNumberToObject(soak, "fds_after", (double)g_soak.fds_after);
    cJSON_AddBoolToObject(soak, "within_10_percent", g_soak.ok);
    cJSON_AddItemToObject(root, "soak", soak);
    cJSON_AddItemToObject(root, "fuzz", fuzz);

    char *text = cJSON_Print(root);
    int rc = text && harness_write_text(out_path, text, "w") == 0 ? 0 : -1;
    free(text);
    FILE *f = fopen(out_path, "a");
    if (f) {
        fputc('\n', f);
        fclose(f);
    }

    /* the table */
    printf("\n%-12s %7s %8s %8s %5s %6s %8s  %s\n", "campaign", "sent", "answered", "refused",
           "lost", "twice", "vanished", "refused by code");
    for (int i = 0; i <= g_nc; i++) {
        const tally *t = i < g_nc ? &g_c[i].t : &all;
        char codes[256] = "";
        size_t k = 0;
        for (int j = 0; j < SP_PROTO_N_CODES && k < sizeof codes - 40; j++)
            if (t->refused[j])
                k += (size_t)snprintf(codes + k, sizeof codes - k, "%s%s %ld", k ? ", " : "",
                                      sp_proto_code_name(j), t->refused[j]);
        printf("%-12s %7ld %8ld %8ld %5ld %6ld %8ld  %s\n", i < g_nc ? g_c[i].name : "overall",
               t->sent, t->answered, tally_refused(t), t->lost, t->twice, t->vanished, codes);
    }
    printf("\nreloads under load: %d, failed: %d\n", reloads, reload_failures);
    printf("soak: %ld jobs in %.1f s; rss %ld -> %ld KiB (%+.1f%%), fds %ld -> %ld: %s\n",
           g_soak.jobs, g_soak.seconds, g_soak.rss_before, g_soak.rss_after,
           g_soak.rss_before > 0 ? 100.0 * (double)(g_soak.rss_after - g_soak.rss_before) /
                                       (double)g_soak.rss_before : 0,
           g_soak.fds_before, g_soak.fds_after, g_soak.ok ? "within 10%" : "NOT within 10%");
    printf("\nfuzz targets (build/fuzz/*.json):%s\n", n_fuzz ? "" : " not run");
    for (cJSON *o = fuzz->child; o; o = o->next)
        printf("  %-24s executions %.0f, crashes %.0f\n", o->string,
               cJSON_GetObjectItem(o, "executions")->valuedouble,
               cJSON_GetObjectItem(o, "crashes")->valuedouble);
    printf("\nbad input (%d kinds, %d answered as expected):\n", g_nbad, bad_ok);
    for (int i = 0; i < g_nbad; i++)
        printf("  %-8s %-46s -> %-18s %s\n", g_bad[i].layer, g_bad[i].kind, g_bad[i].answered,
               g_bad[i].ok ? "" : "(UNEXPECTED)");
    print_failures(fuzz_crashes);
    printf("\nreliability: %s; wrote %s\n", all_ok ? "every check held" : "FAILED", out_path);
    cJSON_Delete(root);
    return rc ? -1 : all_ok ? 0 : 1;
}

int main(int argc, char **argv)
{
    const char *out = "reports/reliability.json";
    long soak_jobs = 10000;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--build") == 0 && i + 1 < argc)
            snprintf(g_build, sizeof g_build, "%s", argv[++i]);
        else if (strcmp(argv[i], "--out") == 0 && i + 1 < argc)
            out = argv[++i];
        else if (strcmp(argv[i], "--soak-jobs") == 0 && i + 1 < argc)
            soak_jobs = atol(argv[++i]);
        else if (strcmp(argv[i], "--quick") == 0)
            g_quick = 1;
        else if (strcmp(argv[i], "--sanitizer") == 0)
            g_sanitizer = 1;
        else {
            fprintf(stderr, "usage: reliability [--build DIR] [--out FILE] [--soak-jobs N] "
                    "[--quick] [--sanitizer]\n");
            return 2;
        }
    }
    signal(SIGPIPE, SIG_IGN);
    snprintf(g_work, sizeof g_work, "%.4000s/reliability", g_build);
    mkdir(g_work, 0700);
    if (make_scan(300))
        return 1;
    printf("reliability: campaigns against %s/daemon/scanparsed (logs in %s)\n", g_build, g_work);
    run_concurrent();
    run_vanish();
    run_no_reader();
    run_burst();
    run_reloads();
    run_kill9();
    run_corrupt();
    run_bad_inputs();
    run_stop_cont();
    run_idle_fds();
    run_totals();
    run_soak(soak_jobs);
    int rc = write_report(out);
    free(g_xyz);
    return rc;
}
