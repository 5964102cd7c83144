/* pool.h - the worker pool: a bounded job queue served by pthreads.
 *
 * Owns: the worker threads, the queue of jobs waiting for them and the list of jobs
 * done. Promises: a submitted job is run exactly once (or taken back by
 * sp_pool_remove before it starts); when a job is done the pool calls wake(arg) from the
 * worker thread (the daemon passes an ev_async_send), and the job waits in the done list
 * until the loop takes it. Workers never touch anything but the job they run. Each worker
 * sets its OpenMP thread count once (workers x omp_threads <= cores is the caller's rule).
 * Worker threads start with every signal blocked, so signals reach the loop's thread. */
#ifndef SP_DAEMON_POOL_H
#define SP_DAEMON_POOL_H

#include "error.h"
#include "job.h"

typedef struct sp_pool sp_pool;

sp_pool *sp_pool_new(int workers, int omp_threads, void (*wake)(void *arg), void *arg,
                     sp_error *err);

/* Stops the workers once the queue is empty and joins them. Jobs still queued are run
 * first; the caller has drained before. */
void sp_pool_destroy(sp_pool **p);

/* Queues a job (state QUEUED). The queue is a list, so this never fails; the loop bounds
 * it (busy) before it submits. */
void sp_pool_submit(sp_pool *p, sp_job *j);

/* Takes a job off the queue if it has not started: 0 when removed, -1 when it is running
 * or done. */
int sp_pool_remove(sp_pool *p, sp_job *j);

/* The next finished job, or NULL. */
sp_job *sp_pool_take_done(sp_pool *p);

void sp_pool_counts(sp_pool *p, int *queued, int *running);

#endif
