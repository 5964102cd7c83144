/* requests.c - the daemon's requests: one message read whole (its parts counted against
 * max_message_bytes), its routing frames and owner, the request decoded, then answered
 * (ping, status, cancel) or admitted as a job after the daemon's own checks (PROTOCOL.md
 * section 5). Only the loop's thread calls these (serverimpl.h). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <zmq.h>

#include "log.h"
#include "serverimpl.h"

/* identity, delimiter, header, payload frames: what a message may hold before the rest of
 * it is only counted */
#define MAX_PARTS (2 + SP_PROTO_MAX_FRAMES + 1)

/* The daemon's checks on a job's size before it is queued: its memory estimate (job.h)
 * against max_job_memory. 0 to go on; otherwise the request was refused. */
static int check_job_memory(server *s, const envelope *env, const sp_proto_request *req)
{
    size_t need = sp_job_memory_estimate(req, s->omp_threads);
    if (need <= s->cfg->max_job_memory)
        return 0;
    srv_refuse(s, env, req->job, req->type, SP_PROTO_TOO_MUCH_MEMORY,
               "the job would need about %zu bytes (%zu points), over this daemon's max_job_memory "
               "of %zu bytes", need, req->n_points, s->cfg->max_job_memory);
    return -1;
}


/* ------------------------------------------------------------------ requests */

static void answer_ping(server *s, const envelope *env, const sp_proto_request *req)
{
    sp_proto_ping_reply r = {.protocol = SP_PROTO_VERSION};
    snprintf(r.server, sizeof r.server, "scanparsed");
    snprintf(r.version, sizeof r.version, "%s", SP_SCANPARSE_VERSION);
    sp_proto_msg m = {0};
    sp_proto_error perr;
    if (sp_proto_encode_ping_reply(req->job, &r, &m, &perr)) {
        srv_send_error(s, env, req->job, req->type, perr.code, perr.msg, NULL);
        return;
    }
    srv_send_msg(s, env, &m, req->job);
    sp_proto_msg_clear(&m);
}

static void answer_status(server *s, const envelope *env, const sp_proto_request *req)
{
    sp_proto_status_reply *r = calloc(1, sizeof *r);
    if (!r) {
        srv_send_error(s, env, req->job, req->type, SP_PROTO_INTERNAL, "no memory for status",
                       NULL);
        return;
    }
    snprintf(r->server, sizeof r->server, "scanparsed");
    snprintf(r->version, sizeof r->version, "%s", SP_SCANPARSE_VERSION);
    r->protocol = SP_PROTO_VERSION;
    r->pid = (long)getpid();
    r->uptime_s = mono_s() - s->t0_mono;
    r->draining = s->draining;
    r->workers = s->workers;
    r->omp_threads = s->omp_threads;
    r->queue_capacity = s->cfg->queue_length;
    sp_pool_counts(s->pool, &r->queued, &r->running);
    const sp_stats *st = &s->stats;
    r->received = st->received;
    r->accepted = st->accepted;
    r->done = st->done;
    r->failed = st->failed;
    r->rejected = st->rejected;
    r->busy = st->busy;
    r->cached = st->cached;
    r->canceled = st->canceled;
    r->latency_count = (int)st->n_latency;
    sp_stats_percentiles(st, &r->p50_ms, &r->p90_ms, &r->p99_ms, &r->max_ms);
    const sp_modelset *m = s->models;
    snprintf(r->models_dir, sizeof r->models_dir, "%s", m->dir);
    snprintf(r->models_version, sizeof r->models_version, "%s", m->version);
    r->models_generation = m->generation;
    r->models_files = m->n_files;
    r->models_templates = m->catalogue->n_templates;
    r->models_families = m->catalogue->n_families;
    r->models_loaded_at = m->loaded_at;
    r->has_last_reload = s->has_last_reload;
    r->last_reload = s->last_reload;
    r->max_points = s->cfg->max_points;
    r->max_message_bytes = s->cfg->max_message_bytes;
    r->max_jobs_per_peer = s->cfg->max_jobs_per_peer;
    r->reply_cache_s = s->cfg->reply_cache_s;
    r->job_deadline_s = s->cfg->job_deadline_s;
    r->max_deadline_s = s->cfg->max_deadline_s;
    r->max_job_memory = s->cfg->max_job_memory;
    r->timed_out = st->timed_out;
    r->replies_dropped = st->replies_dropped;
    r->pending_reply_bytes = s->pending_total;
    r->cache_entries = sp_cache_entries(s->cache);
    r->cache_bytes = sp_cache_bytes(s->cache);
    static const int types[] = {SP_PROTO_T_PING, SP_PROTO_T_STATUS, SP_PROTO_T_CANCEL,
                                SP_PROTO_T_FIT, SP_PROTO_T_PARSE, SP_PROTO_T_SCENE};
    for (size_t i = 0; i < sizeof types / sizeof types[0]; i++)
        if (types[i] <= SP_PROTO_T_CANCEL ||
            (sp_job_function(types[i]) &&
             ((types[i] != SP_PROTO_T_PARSE && types[i] != SP_PROTO_T_SCENE) || s->models->recovery)))
            r->capabilities[r->n_capabilities++] = types[i];
    sp_proto_msg msg = {0};
    sp_proto_error perr;
    if (sp_proto_encode_status_reply(req->job, r, &msg, &perr))
        srv_send_error(s, env, req->job, req->type, perr.code, perr.msg, NULL);
    else
        srv_send_msg(s, env, &msg, req->job);
    sp_proto_msg_clear(&msg);
    free(r);
}

static void answer_cancel(server *s, const envelope *env, const sp_proto_request *req)
{
    sp_proto_cancel_reply r = {.state = SP_PROTO_CANCEL_NOT_FOUND};
    sp_job *j = srv_inflight_find(s, env, req->target);
    if (j && sp_pool_remove(s->pool, j) == 0) {
        /* Never started: answered now, under its own id, before the cancel reply. */
        srv_inflight_unlink(s, j);
        srv_send_job_error(s, j, SP_PROTO_CANCELED, "canceled by request before it started");
        s->stats.canceled++;
        sp_log(SP_LOG_INFO, j->req.job, "canceled while queued");
        srv_job_free(j);
        r.state = SP_PROTO_CANCEL_QUEUED;
    } else if (j) {
        j->cancel_reason = SP_JOB_CANCEL_REQUEST;
        sp_job_cancel(j);
        sp_log(SP_LOG_INFO, j->req.job, "cancel requested while running");
        r.state = SP_PROTO_CANCEL_RUNNING;
    }
    sp_proto_msg m = {0};
    sp_proto_error perr;
    if (sp_proto_encode_cancel_reply(req->job, &r, &m, &perr))
        srv_send_error(s, env, req->job, req->type, perr.code, perr.msg, NULL);
    else
        srv_send_msg(s, env, &m, req->job);
    sp_proto_msg_clear(&m);
    srv_maybe_finish(s);
}

/* A valid fit or parse request: the daemon's own checks (PROTOCOL.md section 5, in that
 * order), then the queue. req is moved into the job on success. */
static void admit(server *s, const envelope *env, sp_proto_request *req,
                  const sp_proto_frame *frames, int n_frames, double t_received)
{
    const char *job = req->job;
    uint64_t digest = sp_proto_digest(frames, n_frames);
    sp_cache_hit *hit = sp_cache_find(s->cache, env->owner, env->owner_len, job, mono_s());
    if (hit) {
        if (hit->digest != digest) {
            srv_refuse(s, env, job, req->type, SP_PROTO_JOB_ID_REUSED,
                       "job id %s was used by this peer for a different request within the last "
                       "%g s; use a new id", job, s->cfg->reply_cache_s);
        } else if (srv_send_msg(s, env, &hit->reply, job) == 0) {
            /* Asked again by its owner: answered again, also on the connection the first
             * copy went to (the client asks because it does not have it; our clients drop
             * a copy of a job they no longer wait for). A retry that comes while the job
             * is still running is bound to it instead (below), so a stalled daemon does
             * not answer twice. */
            s->stats.cached++;
            sp_log(SP_LOG_INFO, job, "answered from the reply cache (a retry)");
        }
        return;
    }
    sp_job *running = srv_inflight_find(s, env, job);
    if (running && running->digest != digest) {
        srv_refuse(s, env, job, req->type, SP_PROTO_JOB_ID_REUSED,
                   "job %s of this peer is in flight for a different request (another digest); "
                   "use a new id", job);
        return;
    }
    if (running) {
        /* the same request again (a retry): its reply goes where the retry came from */
        srv_job_bind(running, env);
        srv_refuse(s, env, job, req->type, SP_PROTO_JOB_RUNNING,
                   "job %s of this peer is still in flight; its reply will follow", job);
        return;
    }
    if (s->draining) {
        srv_refuse(s, env, job, req->type, SP_PROTO_SHUTTING_DOWN,
                   "the daemon is stopping and takes no new jobs");
        return;
    }
    const sp_template *tmpl = NULL;
    if (req->type == SP_PROTO_T_FIT) {
        tmpl = sp_catalogue_template(s->models->catalogue, req->template_name);
        if (!tmpl) {
            srv_refuse(s, env, job, req->type, SP_PROTO_UNKNOWN_TEMPLATE,
                       "template \"%s\" is not in the catalogue (%d templates, models "
                       "generation %lu)", req->template_name, s->models->catalogue->n_templates, s->models->generation);
            return;
        }
    }
    if (req->type == SP_PROTO_T_PARSE && req->family[0] &&
        !sp_catalogue_family(s->models->catalogue, req->family)) {
        srv_refuse(s, env, job, req->type, SP_PROTO_UNKNOWN_FAMILY,
                   "family \"%s\" is not in the catalogue (%d families)", req->family,
                   s->models->catalogue->n_families);
        return;
    }
    for (int k = 0; req->type == SP_PROTO_T_SCENE && k < req->n_boxes; k++)
        if (req->boxes[k].family[0] && !sp_catalogue_family(s->models->catalogue, req->boxes[k].family)) {
            srv_refuse(s, env, job, req->type, SP_PROTO_UNKNOWN_FAMILY,
                       "boxes[%d].family \"%s\" is not in the catalogue (%d families)", k,
                       req->boxes[k].family, s->models->catalogue->n_families);
            return;
        }
    if ((req->type == SP_PROTO_T_PARSE || req->type == SP_PROTO_T_SCENE) && !s->models->recovery) {
        srv_refuse(s, env, job, req->type, SP_PROTO_UNAVAILABLE,
                   "the model set %s is a bare template folder: parse needs a model folder with "
                   "clusters.db (make models; --models models)", s->models->dir);
        return;
    }
    sp_job_fn fn = sp_job_function(req->type);
    if (!fn) {
        srv_refuse(s, env, job, req->type, SP_PROTO_UNAVAILABLE,
                   "this daemon was built without the recovery stage: %s is not available (fit is)",
                   sp_proto_type_name(req->type));
        return;
    }
    if (check_job_memory(s, env, req))
        return;
    int mine = srv_inflight_of_owner(s, env);
    if (mine >= s->cfg->max_jobs_per_peer) {
        srv_refuse(s, env, job, req->type, SP_PROTO_TOO_MANY_JOBS,
                   "this peer has %d jobs in flight, limit %d", mine, s->cfg->max_jobs_per_peer);
        return;
    }
    if (s->n_inflight >= s->workers + s->cfg->queue_length) {
        srv_refuse(s, env, job, req->type, SP_PROTO_BUSY,
                   "the job queue is full (%d queued, %d workers busy)", s->cfg->queue_length,
                   s->workers);
        return;
    }
    sp_job *j = calloc(1, sizeof *j);
    if (!j) {
        srv_refuse(s, env, job, req->type, SP_PROTO_INTERNAL, "no memory for a job");
        return;
    }
    srv_job_bind(j, env);
    memcpy(j->owner, env->owner, env->owner_len);
    j->owner_len = env->owner_len;
    j->digest = digest;
    j->t_received = t_received;
    j->deadline = t_received + (req->deadline_ms > 0 ? 1e-3 * (double)req->deadline_ms
                                                     : s->cfg->job_deadline_s);
    j->req = *req;
    req->xyz = NULL; /* moved */
    req->n_points = 0;
    j->models = sp_modelset_ref(s->models);
    j->tmpl = tmpl;
    j->fn = fn;
    srv_inflight_link(s, j);
    s->stats.accepted++;
    sp_log(SP_LOG_DEBUG, j->req.job, "queued %s: %zu points (%d in flight)",
           sp_proto_type_name(j->req.type), j->req.n_points, s->n_inflight);
    sp_pool_submit(s->pool, j);
    srv_deadline_arm(s);
}

typedef struct {
    zmq_msg_t part[MAX_PARTS];
    int n;          /* parts kept */
    int extra;      /* parts past MAX_PARTS, read and dropped */
    int dropped;    /* parts past max_message_bytes, read and dropped */
    size_t bytes;   /* of every part after the routing id */
    int fd;         /* the connection it came on (ZMQ_SRCFD), and its generation then */
    unsigned gen;
    char user[64];  /* ZAP's User-Id: the CURVE key (Z85); "" without CURVE */
} incoming;

/* Reads one whole message (all its parts). -1 when none was waiting. */
static int receive(server *s, incoming *in)
{
    in->n = in->extra = in->dropped = 0;
    in->bytes = 0;
    in->fd = -1;
    in->gen = 0;
    in->user[0] = '\0';
    int more = 1;
    while (more) {
        zmq_msg_t scratch, *m = in->n < MAX_PARTS ? &in->part[in->n] : &scratch;
        zmq_msg_init(m);
        if (zmq_msg_recv(m, s->sock, ZMQ_DONTWAIT) < 0) {
            zmq_msg_close(m);
            return in->n ? 0 : -1; /* a message arrives whole, so only the first can fail */
        }
        more = zmq_msg_more(m);
        if (in->n == 1) {
            /* The connection's metadata, from the first frame after the routing id (libzmq
             * leaves it off a routing id it prefetched for ZMQ_EVENTS): its descriptor,
             * and with CURVE the User-Id ZAP gave it. */
            const char *uid = zmq_msg_gets(m, "User-Id");
            snprintf(in->user, sizeof in->user, "%s", uid ? uid : "");
            in->fd = zmq_msg_get(m, ZMQ_SRCFD);
            srv_conn_events(s); /* the connect event came before the message */
            in->gen = in->fd >= 0 && in->fd < s->conn_cap ? s->conn_gen[in->fd] : 0;
            if (in->user[0] && in->fd >= 0 && in->fd < s->conn_cap)
                snprintf(s->conn_key[in->fd], sizeof s->conn_key[0], "%.40s", in->user);
        }
        if (in->n > 0)
            in->bytes += zmq_msg_size(m);
        if (m != &scratch && in->n >= 4 && in->bytes > s->cfg->max_message_bytes) {
            /* past the limit: the rest of the message is counted and let go at once (what
             * is kept, the envelope and the header, still names the job in the refusal) */
            zmq_msg_close(m);
            in->dropped++;
            continue;
        }
        if (m == &scratch) {
            in->extra++;
            zmq_msg_close(m);
        } else {
            in->n++;
        }
    }
    return 0;
}

static void release(incoming *in)
{
    for (int i = 0; i < in->n; i++)
        zmq_msg_close(&in->part[i]);
    in->n = 0;
}

static int is_empty_part(const incoming *in, int i)
{
    return i < in->n && zmq_msg_size(&in->part[i]) == 0;
}

/* Splits the routing frames off a message; returns the index of its first frame after them.
 * A broker hop is only looked for when the daemon connects to brokers, and only where a
 * second routing id and the delimiter follow: a direct client's header frame is JSON and
 * never empty, so [peer, header, ...] cannot be taken for one. */
static int from_broker(const server *s, const zmq_msg_t *id)
{
    for (int i = 0; i < s->n_broker_ids; i++)
        if (zmq_msg_size((zmq_msg_t *)id) == sizeof s->broker_id[i] &&
            memcmp(zmq_msg_data((zmq_msg_t *)id), s->broker_id[i], sizeof s->broker_id[i]) == 0)
            return 1;
    return 0;
}

/* The owner (see "owners and connections"): kind byte, then the key or routing id. */
static void set_owner(envelope *env, char kind, const void *id, size_t n)
{
    if (n > SP_JOB_OWNER_MAX - 1)
        n = SP_JOB_OWNER_MAX - 1;
    env->owner[0] = (unsigned char)kind;
    memcpy(env->owner + 1, id, n);
    env->owner_len = n + 1;
}

/* A hop is only read from the daemon's own broker connections (their routing ids are
 * random and its own), and only where a second routing id and the delimiter follow; a
 * direct client that sends [id, "", header] the other way round is a direct client. */
static int read_envelope(const server *s, incoming *in, envelope *env)
{
    zmq_msg_t *p = in->part;
    memset(env, 0, sizeof *env);
    env->peer = zmq_msg_data(&p[0]);
    env->peer_len = zmq_msg_size(&p[0]);
    env->conn_fd = in->fd;
    env->conn_gen = in->gen;
    if (in->user[0])
        set_owner(env, 'k', in->user, strlen(in->user));
    else
        set_owner(env, 'd', env->peer, env->peer_len);
    if (is_empty_part(in, 1)) {
        env->delimiter = 1;
        return 2;
    }
    if (from_broker(s, &p[0]) && in->n > 2 && is_empty_part(in, 2) &&
        zmq_msg_size(&p[1]) <= sizeof ((sp_job *)0)->peer && zmq_msg_size(&p[1]) > 0) {
        env->hop = env->peer;
        env->hop_len = env->peer_len;
        env->peer = zmq_msg_data(&p[1]);
        env->peer_len = zmq_msg_size(&p[1]);
        env->delimiter = 1;
        set_owner(env, 'b', env->peer, env->peer_len);
        return 3;
    }
    return 1;
}

static void handle_message(server *s, incoming *in)
{
    double t_received = mono_s();
    s->stats.received++;
    if (s->zap && in->user[0] && !sp_zap_key_allowed(s->zap, in->user)) {
        /* a key taken off the allow-list after its connection was let in: not served */
        srv_conn_cut(s, in->fd, "its CURVE key is no longer on the allow-list");
        return;
    }
    envelope env;
    int first = read_envelope(s, in, &env);
    sp_proto_frame frames[MAX_PARTS];
    int nf = 0;
    for (int i = first; i < in->n; i++)
        frames[nf++] = (sp_proto_frame){zmq_msg_data(&in->part[i]), zmq_msg_size(&in->part[i])};
    char job[SP_PROTO_JOB_MAX + 1] = "";
    int type = SP_PROTO_T_NONE;
    if (nf > 0)
        sp_proto_peek_request(&frames[0], job, &type);
    int total = nf + in->extra + in->dropped;
    if (total > SP_PROTO_MAX_FRAMES + 1) {
        srv_refuse(s, &env, job, type, SP_PROTO_BAD_FRAMES, "%d frames, at most %d (a header "
                   "and %d payload frames)", total, SP_PROTO_MAX_FRAMES + 1, SP_PROTO_MAX_FRAMES);
        return;
    }
    if (in->bytes > s->cfg->max_message_bytes) {
        srv_refuse(s, &env, job, type, SP_PROTO_TOO_LARGE, "message of %zu bytes, limit %zu",
                   in->bytes, s->cfg->max_message_bytes);
        return;
    }
    sp_proto_limits lim = {.max_points = s->cfg->max_points,
                           .max_deadline_ms = (long)(1e3 * s->cfg->max_deadline_s)};
    sp_proto_request req;
    sp_proto_error perr;
    if (sp_proto_decode_request(frames, nf, &lim, &req, &perr)) {
        srv_refuse(s, &env, req.job, req.type, perr.code, "%s", perr.msg);
        return;
    }
    switch (req.type) {
    case SP_PROTO_T_PING:
        answer_ping(s, &env, &req);
        break;
    case SP_PROTO_T_STATUS:
        answer_status(s, &env, &req);
        break;
    case SP_PROTO_T_CANCEL:
        answer_cancel(s, &env, &req);
        break;
    default:
        admit(s, &env, &req, frames, nf, t_received);
        break;
    }
    sp_proto_request_clear(&req);
}

int srv_handle_one(server *s)
{
    incoming in;
    if (receive(s, &in))
        return -1;
    handle_message(s, &in);
    release(&in);
    return 0;
}
