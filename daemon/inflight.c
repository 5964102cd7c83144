/* inflight.c - the daemon's jobs in flight: the list of admitted jobs until their replies
 * are sent, where each reply goes (the job's envelope and connection), the one deadline
 * timer at the earliest deadline, and a finished job's reply, cache entry and counters.
 * Only the loop's thread calls these (serverimpl.h); workers hand jobs back through
 * srv_wake_loop's ev_async. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "log.h"
#include "serverimpl.h"

/* ------------------------------------------------------------------ jobs in flight */

void srv_inflight_link(server *s, sp_job *j)
{
    j->prev = NULL;
    j->next = s->inflight;
    if (s->inflight)
        s->inflight->prev = j;
    s->inflight = j;
    s->n_inflight++;
}

void srv_inflight_unlink(server *s, sp_job *j)
{
    if (j->prev)
        j->prev->next = j->next;
    else
        s->inflight = j->next;
    if (j->next)
        j->next->prev = j->prev;
    j->prev = j->next = NULL;
    s->n_inflight--;
}

/* Jobs in flight are at most workers + queue_length (busy bounds them), so a scan is as
 * cheap as a table and has nothing to keep in step. */
sp_job *srv_inflight_find(server *s, const envelope *env, const char *job)
{
    for (sp_job *j = s->inflight; j; j = j->next)
        if (srv_same_owner(j->owner, j->owner_len, env->owner, env->owner_len) &&
            strcmp(j->req.job, job) == 0)
            return j;
    return NULL;
}

int srv_inflight_of_owner(server *s, const envelope *env)
{
    int n = 0;
    for (sp_job *j = s->inflight; j; j = j->next)
        n += srv_same_owner(j->owner, j->owner_len, env->owner, env->owner_len);
    return n;
}

void srv_job_free(sp_job *j)
{
    sp_proto_request_clear(&j->req);
    sp_proto_msg_clear(&j->out.reply);
    sp_modelset_unref(&j->models);
    free(j);
}

static envelope job_envelope(const sp_job *j)
{
    envelope e = {j->hop, j->hop_len, j->peer, j->peer_len, j->delimiter, {0}, j->owner_len,
                  j->conn_fd, j->conn_gen};
    memcpy(e.owner, j->owner, j->owner_len);
    return e;
}

/* Where a job's reply goes: the envelope and connection it came with (or, for a retry of
 * it, the retry's). */
void srv_job_bind(sp_job *j, const envelope *env)
{
    if (env->hop_len) /* no broker: env->hop is NULL, and memcpy wants a pointer even for 0 */
        memcpy(j->hop, env->hop, env->hop_len);
    j->hop_len = env->hop_len;
    memcpy(j->peer, env->peer, env->peer_len);
    j->peer_len = env->peer_len;
    j->delimiter = env->delimiter;
    j->conn_fd = env->conn_fd;
    j->conn_gen = env->conn_gen;
}

/* An error reply to an admitted job: on its own connection only (srv_deliver). */
void srv_send_job_error(server *s, const sp_job *j, int code, const char *message)
{
    envelope env = job_envelope(j);
    sp_proto_msg m = {0};
    sp_proto_error perr;
    if (sp_proto_encode_error(j->req.job, j->req.type, code, message, -1, &m, &perr)) {
        sp_log(SP_LOG_ERROR, j->req.job, "cannot encode an error reply: %s", perr.msg);
        return;
    }
    srv_deliver(s, &env, &m, j->req.job);
    sp_proto_msg_clear(&m);
}

void srv_maybe_finish(server *s)
{
    if (s->draining && s->n_inflight == 0) {
        sp_log(SP_LOG_INFO, NULL, "drained: every job answered");
        ev_break(s->loop, EVBREAK_ALL);
    }
}

const char *srv_cancel_message(server *s, int reason, char *buf, size_t cap)
{
    if (reason == SP_JOB_CANCEL_DRAIN)
        snprintf(buf, cap, "daemon stopping: the drain deadline of %g s passed",
                 s->cfg->drain_timeout_s);
    else
        snprintf(buf, cap, "canceled by request");
    return buf;
}

/* ------------------------------------------------------------------ deadlines */

/* A job past its deadline is answered timeout (not cached: the id may be tried again,
 * with a longer deadline_ms). where says what it was doing. */
static void answer_timeout(server *s, sp_job *j, const char *where)
{
    double ms = 1e3 * (mono_s() - j->t_received);
    double limit_ms = 1e3 * (j->deadline - j->t_received);
    char msg[SP_PROTO_MESSAGE_MAX];
    snprintf(msg, sizeof msg, "the job's deadline of %.0f ms passed (%s after %.0f ms); "
             "deadline_ms asks for more, up to %.0f ms", limit_ms, where, ms,
             1e3 * s->cfg->max_deadline_s);
    srv_send_job_error(s, j, SP_PROTO_TIMEOUT, msg);
    s->stats.timed_out++;
    sp_log(SP_LOG_WARN, j->req.job, "%s timed out: %s", sp_proto_type_name(j->req.type), msg);
}

/* Keeps the one deadline timer at the earliest deadline of the jobs in flight that are
 * not stopping already. Jobs in flight are bounded (busy), so a scan is cheap. */
void srv_deadline_arm(server *s)
{
    double first = 0;
    for (sp_job *j = s->inflight; j; j = j->next)
        if (j->cancel_reason == SP_JOB_CANCEL_NONE && (first == 0 || j->deadline < first))
            first = j->deadline;
    if (first == s->deadline_armed)
        return;
    ev_timer_stop(s->loop, &s->deadline_timer);
    s->deadline_armed = first;
    if (first > 0) {
        double in = first - mono_s();
        ev_timer_set(&s->deadline_timer, in > 0 ? in : 0, 0);
        ev_timer_start(s->loop, &s->deadline_timer);
    }
}

void srv_on_deadline(struct ev_loop *loop, ev_timer *w, int revents)
{
    (void)loop;
    (void)revents;
    server *s = w->data;
    s->deadline_armed = 0;
    double now = mono_s();
    for (sp_job *j = s->inflight, *next; j; j = next) {
        next = j->next;
        if (j->cancel_reason != SP_JOB_CANCEL_NONE || j->deadline > now)
            continue;
        if (sp_pool_remove(s->pool, j) == 0) {
            /* never started: answered now */
            srv_inflight_unlink(s, j);
            answer_timeout(s, j, "still queued");
            srv_job_free(j);
        } else {
            /* running: the fitter stops within one generation; complete() answers */
            j->cancel_reason = SP_JOB_CANCEL_DEADLINE;
            sp_job_cancel(j);
            sp_log(SP_LOG_DEBUG, j->req.job, "deadline passed while running: stopping it");
        }
    }
    srv_deadline_arm(s);
    srv_maybe_finish(s);
}


/* A worker finished j: reply, cache, count, free. */
static void complete(server *s, sp_job *j)
{
    srv_inflight_unlink(s, j);
    envelope env = job_envelope(j);
    const char *job = j->req.job;
    double ms = 1e3 * (mono_s() - j->t_received);
    int code = j->out.code;
    if (code == SP_PROTO_OK) {
        srv_deliver(s, &env, &j->out.reply, job);
        sp_cache_put(s->cache, j->owner, j->owner_len, job, j->digest, &j->out.reply,
                     mono_s());
        s->stats.done++;
        sp_stats_latency(&s->stats, ms);
        sp_log(SP_LOG_INFO, job, "%s %s: %zu points, done in %.1f ms (models generation %lu)",
               sp_proto_type_name(j->req.type), j->req.template_name, j->req.n_points, ms,
               j->models->generation);
    } else if (code == SP_PROTO_CANCELED && j->cancel_reason == SP_JOB_CANCEL_DEADLINE) {
        answer_timeout(s, j, "running");
    } else if (code == SP_PROTO_CANCELED) {
        char msg[SP_PROTO_MESSAGE_MAX];
        srv_send_job_error(s, j, code, srv_cancel_message(s, j->cancel_reason, msg, sizeof msg));
        s->stats.canceled++;
        sp_log(SP_LOG_INFO, job, "%s canceled after %.1f ms: %s", sp_proto_type_name(j->req.type),
               ms, msg);
    } else {
        /* What the input decides again on a retry is cached like a result; a failure of the
         * daemon's own (no memory) is not, so that a retry may succeed. */
        sp_proto_msg m = {0};
        sp_proto_error perr;
        if (sp_proto_encode_error(job, j->req.type, code, j->out.message, -1, &m, &perr))
            sp_log(SP_LOG_ERROR, job, "cannot encode an error reply: %s", perr.msg);
        else
            srv_deliver(s, &env, &m, job);
        if (code != SP_PROTO_INTERNAL && m.n)
            sp_cache_put(s->cache, j->owner, j->owner_len, job, j->digest, &m, mono_s());
        sp_proto_msg_clear(&m);
        s->stats.failed++;
        sp_log(SP_LOG_WARN, job, "%s failed after %.1f ms: %s: %s",
               sp_proto_type_name(j->req.type), ms, sp_proto_code_name(code), j->out.message);
    }
    srv_job_free(j);
}

void srv_on_done(struct ev_loop *loop, ev_async *w, int revents)
{
    (void)loop;
    (void)revents;
    server *s = w->data;
    sp_job *j;
    while ((j = sp_pool_take_done(s->pool)))
        complete(s, j);
    srv_maybe_finish(s);
}

void srv_wake_loop(void *arg)
{
    server *s = arg;
    ev_async_send(s->loop, &s->done_async);
}
