#include "pool.h"

#include <omp.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

typedef struct {
    sp_pool *pool;
    pthread_t thread;
} worker;

struct sp_pool {
    pthread_mutex_t lock;
    pthread_cond_t work;
    sp_job *head, *tail;        /* queued, oldest first */
    sp_job *done_head, *done_tail;
    int queued, running, stop;
    int n_workers, omp_threads;
    worker *workers;
    void (*wake)(void *arg);
    void *wake_arg;
};

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

static void *worker_main(void *arg)
{
    worker *w = arg;
    sp_pool *p = w->pool;
    omp_set_num_threads(p->omp_threads);
    pthread_mutex_lock(&p->lock);
    for (;;) {
        while (!p->head && !p->stop)
            pthread_cond_wait(&p->work, &p->lock);
        if (!p->head)
            break; /* stop, and nothing left to run */
        sp_job *j = p->head;
        p->head = j->qnext;
        if (!p->head)
            p->tail = NULL;
        j->qnext = NULL;
        j->state = SP_JOB_RUNNING;
        j->t_started = now_s();
        p->queued--;
        p->running++;
        pthread_mutex_unlock(&p->lock);

        sp_job_input in = {
            .req = &j->req, .models = j->models, .tmpl = j->tmpl, .cancel = &j->cancel,
            .queue_ms = 1e3 * (j->t_started - j->t_received),
        };
        memset(&j->out, 0, sizeof j->out);
        j->fn(&in, &j->out);

        pthread_mutex_lock(&p->lock);
        j->state = SP_JOB_DONE;
        p->running--;
        if (p->done_tail)
            p->done_tail->qnext = j;
        else
            p->done_head = j;
        p->done_tail = j;
        pthread_mutex_unlock(&p->lock);
        p->wake(p->wake_arg);
        pthread_mutex_lock(&p->lock);
    }
    pthread_mutex_unlock(&p->lock);
    return NULL;
}

sp_pool *sp_pool_new(int workers, int omp_threads, void (*wake)(void *arg), void *arg,
                     sp_error *err)
{
    sp_pool *p = calloc(1, sizeof *p);
    if (!p) {
        sp_fail(err, SP_ENOMEM, "no memory for the worker pool");
        return NULL;
    }
    p->workers = calloc((size_t)workers, sizeof *p->workers);
    if (!p->workers) {
        free(p);
        sp_fail(err, SP_ENOMEM, "no memory for %d workers", workers);
        return NULL;
    }
    pthread_mutex_init(&p->lock, NULL);
    pthread_cond_init(&p->work, NULL);
    p->omp_threads = omp_threads > 0 ? omp_threads : 1;
    p->wake = wake;
    p->wake_arg = arg;
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, &old);
    for (int i = 0; i < workers; i++) {
        p->workers[i].pool = p;
        int rc = pthread_create(&p->workers[i].thread, NULL, worker_main, &p->workers[i]);
        if (rc) {
            sp_fail(err, SP_ENOMEM, "worker %d of %d: pthread_create: %s", i + 1, workers,
                    strerror(rc));
            break;
        }
        p->n_workers++;
    }
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (p->n_workers < workers) {
        sp_pool_destroy(&p);
        return NULL;
    }
    return p;
}

void sp_pool_destroy(sp_pool **pp)
{
    sp_pool *p = *pp;
    if (!p)
        return;
    pthread_mutex_lock(&p->lock);
    p->stop = 1;
    pthread_cond_broadcast(&p->work);
    pthread_mutex_unlock(&p->lock);
    for (int i = 0; i < p->n_workers; i++)
        pthread_join(p->workers[i].thread, NULL);
    pthread_cond_destroy(&p->work);
    pthread_mutex_destroy(&p->lock);
    free(p->workers);
    free(p);
    *pp = NULL;
}

void sp_pool_submit(sp_pool *p, sp_job *j)
{
    pthread_mutex_lock(&p->lock);
    j->state = SP_JOB_QUEUED;
    j->qnext = NULL;
    if (p->tail)
        p->tail->qnext = j;
    else
        p->head = j;
    p->tail = j;
    p->queued++;
    pthread_cond_signal(&p->work);
    pthread_mutex_unlock(&p->lock);
}

int sp_pool_remove(sp_pool *p, sp_job *j)
{
    int rc = -1;
    pthread_mutex_lock(&p->lock);
    if (j->state == SP_JOB_QUEUED) {
        sp_job *prev = NULL;
        for (sp_job *q = p->head; q; prev = q, q = q->qnext)
            if (q == j) {
                if (prev)
                    prev->qnext = j->qnext;
                else
                    p->head = j->qnext;
                if (p->tail == j)
                    p->tail = prev;
                j->qnext = NULL;
                p->queued--;
                rc = 0;
                break;
            }
    }
    pthread_mutex_unlock(&p->lock);
    return rc;
}

sp_job *sp_pool_take_done(sp_pool *p)
{
    pthread_mutex_lock(&p->lock);
    sp_job *j = p->done_head;
    if (j) {
        p->done_head = j->qnext;
        if (!p->done_head)
            p->done_tail = NULL;
        j->qnext = NULL;
    }
    pthread_mutex_unlock(&p->lock);
    return j;
}

void sp_pool_counts(sp_pool *p, int *queued, int *running)
{
    pthread_mutex_lock(&p->lock);
    *queued = p->queued;
    *running = p->running;
    pthread_mutex_unlock(&p->lock);
}
