/* job.h - a job, and the job-function interface the worker pool runs.
 *
 * A job is one admitted fit, parse or scene request. The event loop owns it from admission to
 * reply: it decodes the request, resolves what the model set must supply, takes a model
 * reference and hands the job to the pool; a worker calls the job function, which reads
 * only its input and writes only its output (it never sees the socket, the cache or the
 * counters); the loop sends the reply and frees the job.
 *
 * The job function is where each request type's library call goes, its result mapped to
 * the reply and its error code through one mapping (job.c code_of): `fit` is the one call
 * sp_fit_scan (core/fitting/fitscan.h: the fit of the named template and every point's label),
 * `parse` sp_parse (core/recovery/pipeline.h), `scene` sp_scene_parse (core/recovery/scene.h). A model set without
 * recovery models (a bare template folder) has parse answered `unavailable` at admission. */
#ifndef SP_DAEMON_JOB_H
#define SP_DAEMON_JOB_H

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

#include "modelset.h"
#include "proto.h"
#include "template.h"

typedef struct {
    const sp_proto_request *req;    /* decoded and validated */
    const sp_modelset *models;        /* the set the job was admitted under (read-only) */
    const sp_template *tmpl;        /* fit: the template, resolved in models at admission */
    const atomic_int *cancel;       /* non-zero: stop as soon as possible */
    double queue_ms;                /* admission to start */
} sp_job_input;

typedef struct {
    int code;                       /* SP_PROTO_OK, or the error to answer with */
    char message[SP_PROTO_MESSAGE_MAX];
    sp_proto_msg reply;             /* the encoded reply when code is SP_PROTO_OK */
} sp_job_output;

typedef void (*sp_job_fn)(const sp_job_input *in, sp_job_output *out);

/* The function that runs a request type on a worker, or NULL when this build has none. */
sp_job_fn sp_job_function(int type);

enum { SP_JOB_QUEUED, SP_JOB_RUNNING, SP_JOB_DONE };

/* A job's owner: a kind byte ('k' a CURVE key, 'b' a client behind a trusted broker, 'd' a
 * direct client's routing id) and up to 255 bytes. */
#define SP_JOB_OWNER_MAX 256
enum { SP_JOB_CANCEL_NONE, SP_JOB_CANCEL_REQUEST, SP_JOB_CANCEL_DRAIN, SP_JOB_CANCEL_DEADLINE };

typedef struct sp_job {
    /* event-loop thread only */
    struct sp_job *prev, *next;     /* jobs in flight */
    unsigned char hop[256];         /* the broker's routing id, when one came in between */
    size_t hop_len;
    unsigned char peer[256];        /* the client's routing id */
    size_t peer_len;
    int delimiter;                  /* the request came with an empty delimiter frame */
    unsigned char owner[SP_JOB_OWNER_MAX]; /* who the job belongs to (conn.c: the CURVE
                                       key, or the routing id without CURVE) */
    size_t owner_len;
    int conn_fd;                    /* the connection the reply goes back on, and its */
    unsigned conn_gen;              /* generation: another connection on the same fd (or
                                       the routing id taken over) never gets the reply */
    uint64_t digest;
    double t_received;              /* monotonic seconds */
    double deadline;                /* monotonic seconds: past it the job is stopped and
                                       answered timeout */
    int cancel_reason;              /* SP_JOB_CANCEL_* */
    sp_proto_request req;
    sp_modelset *models;              /* one reference */
    const sp_template *tmpl;
    sp_job_fn fn;
    /* handed between threads under the pool's lock */
    struct sp_job *qnext;
    int state;                      /* SP_JOB_* */
    double t_started;
    /* written by the loop (cancel, deadline), read by the worker once per optimiser
     * generation: an atomic, so the store is seen whole and without a data race */
    atomic_int cancel;
    /* written by the worker, read by the loop after the job is DONE */
    sp_job_output out;
} sp_job;

/* Tells a running job to stop: sets the atomic flag the optimiser polls once per
 * generation (core/fitting/cmaes.h). Called by the loop thread for a cancel request, the drain
 * deadline and the job's own deadline. */
void sp_job_cancel(sp_job *j);

/* An upper estimate of the bytes a fit, parse or scene job of this request holds at its
 * peak on a worker, from its point count and options (threads: the worker's OpenMP
 * threads, the objects a scene parses at once): the decoded points, the fitter's kept
 * cloud and per-start scratch, the labels, the reply and its encoding, for parse the
 * distance field, the recovery's copies and a mesh allowance, and for scene the frame's
 * arrays, the objects parsed at once and what each keeps until the merge. The daemon refuses a job
 * over max_job_memory (too_much_memory) before it is queued. */
size_t sp_job_memory_estimate(const sp_proto_request *req, int threads);

#endif
