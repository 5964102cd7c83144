/* daemon/pool.c, the worker pool, on its own with job functions of the test's: every job
 * runs once and wakes the loop once, a queued job can be taken back and a running one
 * cannot, destroy runs what is queued first, and a worker runs with every signal blocked
 * and the OpenMP thread count it was given. */
#include <omp.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "harness.h"
#include "job.h"
#include "pool.h"
#include "test.h"

#define N_JOBS 16

/* What the job functions saw (this test's process only: each test runs in its own). */
static atomic_int runs[N_JOBS], wakes, gate_open, signals_blocked, omp_seen;

static void count_run(const sp_job_input *in, sp_job_output *out)
{
    int i = atoi(in->req->job);
    atomic_fetch_add(&runs[i], 1);
    sigset_t now;
    pthread_sigmask(SIG_BLOCK, NULL, &now);
    if (sigismember(&now, SIGTERM) && sigismember(&now, SIGHUP) && sigismember(&now, SIGINT))
        atomic_fetch_add(&signals_blocked, 1);
    atomic_store(&omp_seen, omp_get_max_threads());
    out->code = 100 + i;
}

/* Runs until the test opens the gate: a job that is RUNNING for as long as the test needs. */
static void wait_for_gate(const sp_job_input *in, sp_job_output *out)
{
    while (!atomic_load(&gate_open))
        harness_sleep_ms(1);
    count_run(in, out);
}

static void wake(void *arg)
{
    (void)arg;
    atomic_fetch_add(&wakes, 1);
}

static sp_job *new_job(int i, sp_job_fn fn)
{
    sp_job *j = calloc(1, sizeof *j);
    if (j) {
        snprintf(j->req.job, sizeof j->req.job, "%d", i);
        j->fn = fn;
        j->state = SP_JOB_QUEUED;
    }
    return j;
}

/* Takes finished jobs until n came (or the bound passed); they go into done[]. */
static int take_done(sp_pool *p, sp_job **done, int n)
{
    int got = 0;
    long long end = harness_now_ms() + HARNESS_WAIT_MS;
    while (got < n && harness_now_ms() < end) {
        sp_job *j = sp_pool_take_done(p);
        if (j)
            done[got++] = j;
        else
            harness_sleep_ms(1);
    }
    return got;
}

TEST(pool_runs_every_job_once_and_wakes_the_loop_once_per_job)
{
    sp_error err = {0};
    sp_pool *p = sp_pool_new(3, 2, wake, NULL, &err);
    REQUIRE(p);
    sp_job *jobs[N_JOBS], *done[N_JOBS];
    for (int i = 0; i < N_JOBS; i++) {
        jobs[i] = new_job(i, count_run);
        REQUIRE(jobs[i]);
        sp_pool_submit(p, jobs[i]);
    }
    CHECK_INT(take_done(p, done, N_JOBS), N_JOBS);
    CHECK(sp_pool_take_done(p) == NULL);
    int queued = -1, running = -1;
    sp_pool_counts(p, &queued, &running);
    CHECK_INT(queued, 0);
    CHECK_INT(running, 0);
    for (int i = 0; i < N_JOBS; i++) {
        CHECK_INT(atomic_load(&runs[i]), 1);
        CHECK_INT(jobs[i]->state, SP_JOB_DONE);
        CHECK_INT(jobs[i]->out.code, 100 + i);
    }
    CHECK_INT(atomic_load(&wakes), N_JOBS);
    CHECK_INT(atomic_load(&signals_blocked), N_JOBS);
    CHECK_INT(atomic_load(&omp_seen), 2);
    sp_pool_destroy(&p);
    CHECK(p == NULL);
    for (int i = 0; i < N_JOBS; i++)
        free(jobs[i]);
}

TEST(pool_gives_back_a_queued_job_but_not_a_running_one)
{
    sp_error err = {0};
    sp_pool *p = sp_pool_new(1, 1, wake, NULL, &err);
    REQUIRE(p);
    sp_job *a = new_job(0, wait_for_gate), *b = new_job(1, count_run), *done[2];
    REQUIRE(a && b);
    sp_pool_submit(p, a);
    sp_pool_submit(p, b);
    int queued = -1, running = -1;
    long long end = harness_now_ms() + HARNESS_WAIT_MS;
    do {
        sp_pool_counts(p, &queued, &running);
    } while (running != 1 && harness_now_ms() < end);
    CHECK_INT(running, 1);
    CHECK_INT(queued, 1);
    CHECK_INT(sp_pool_remove(p, a), -1); /* running */
    CHECK_INT(sp_pool_remove(p, b), 0);  /* still queued: taken back */
    sp_pool_counts(p, &queued, &running);
    CHECK_INT(queued, 0);
    atomic_store(&gate_open, 1);
    CHECK_INT(take_done(p, done, 1), 1);
    CHECK(done[0] == a);
    sp_pool_destroy(&p);
    CHECK_INT(atomic_load(&runs[0]), 1);
    CHECK_INT(atomic_load(&runs[1]), 0);
    free(a);
    free(b);
}

TEST(pool_destroy_runs_what_is_queued_before_the_workers_stop)
{
    sp_error err = {0};
    sp_pool *p = sp_pool_new(1, 1, wake, NULL, &err);
    REQUIRE(p);
    sp_job *jobs[5];
    for (int i = 0; i < 5; i++) {
        jobs[i] = new_job(i, count_run);
        REQUIRE(jobs[i]);
        sp_pool_submit(p, jobs[i]);
    }
    sp_pool_destroy(&p);
    for (int i = 0; i < 5; i++) {
        CHECK_INT(atomic_load(&runs[i]), 1);
        CHECK_INT(jobs[i]->state, SP_JOB_DONE);
        free(jobs[i]);
    }
    CHECK_INT(atomic_load(&wakes), 5);
}
