/* client.h - the client side of the wire protocol: one DEALER socket to a scanparsed
 * endpoint, requests with the Lazy Pirate retry pattern (PROTOCOL.md section 6).
 *
 * Owns: the ZeroMQ context and socket of one sp_client, and the client's routing id (made
 * once, kept across reconnects: without CURVE it is the owner of the client's jobs, whose
 * reply cache entries and running jobs a retry must find). Promises: a call either returns a reply whose job id is the one asked for, or
 * says why not (no reply after all tries, an undecodable reply, a socket failure); replies
 * to earlier tries are dropped; nothing is printed. One sp_client belongs to one thread.
 *
 * With keys.c (CURVE key pairs: zmq_curve_keypair, the Z85 codec) this is the part of
 * proto/ that uses libzmq; the codec (proto.h) needs cJSON only. It lives here so that the
 * command-line client, the tests and later tools share it. */
#ifndef SP_CLIENT_H
#define SP_CLIENT_H

#include "keys.h"
#include "proto.h"

/* Return values of sp_client_call and sp_client_recv besides 0 (a reply came). */
enum {
    SP_CLIENT_ENOREPLY = -1,  /* no reply within the timeout, after every try */
    SP_CLIENT_EBADREPLY = -2, /* a reply came that does not follow the protocol */
    SP_CLIENT_ESOCKET = -3    /* ZeroMQ failed (bad endpoint, ...) */
};

typedef struct sp_client sp_client;

/* What sp_client_call tells a caller that wants to say it (the command-line client does;
 * the library prints nothing): a try timed out and the request is sent again (tries: the
 * tries so far), the daemon answered that the job is still running there (and the call
 * waits on), or a retry's new connection went unserved (no ping answered on it: the
 * daemon had not let go of the old one; tries: the connections opened for this retry)
 * and another is opened. */
enum { SP_CLIENT_EV_TIMEOUT = 1, SP_CLIENT_EV_RUNNING, SP_CLIENT_EV_UNSERVED };

typedef struct {
    int timeout_ms;  /* per try; default 10000 */
    int retries;     /* tries after the first; default 2. A daemon that answers a retry with
                        job_running is alive and working: the count starts again, so a job
                        longer than the timeout is waited for (the daemon's job deadline
                        bounds it), while a dead daemon still fails after retries + 1 tries */
    int busy_retries;/* extra tries spent on busy replies; default 5 */
    void (*progress)(void *arg, int event, const char *job, int tries); /* or NULL */
    void *progress_arg;
} sp_client_options;

void sp_client_options_default(sp_client_options *o);

/* Connects to endpoint (tcp://host:port, ipc://path). The connection is made in the
 * background, so an unreachable daemon shows only as ENOREPLY later. NULL with err filled
 * when the endpoint is malformed or ZeroMQ fails. */
sp_client *sp_client_new(const char *endpoint, sp_proto_error *err);

/* CURVE (a daemon with curve_secret_key_file): the daemon's public key and this client's
 * key pair (keys.h; the pair's public half must be on the daemon's allow-list). */
typedef struct {
    sp_key_z85 server_public;
    sp_key_z85 public_key, secret_key;
} sp_client_curve;

/* As sp_client_new, encrypted and authenticated with CURVE when curve is not NULL (a copy
 * is kept for reconnects and wiped by sp_client_destroy). A daemon that refuses the key
 * never answers: that shows as ENOREPLY. */
sp_client *sp_client_new_curve(const char *endpoint, const sp_client_curve *curve,
                               sp_proto_error *err);
void sp_client_destroy(sp_client **c);
const char *sp_client_routing_id(const sp_client *c);

/* Sends an encoded request (req->f[0] the header) and waits for the reply with the given
 * job id, retrying as PROTOCOL.md section 6 says: on a timeout the socket is reopened with
 * the same routing id as sp_client_reconnect_served does (a ping answered on the new
 * connection first, within timeout_ms; a probe that gets none counts as a try without an
 * answer) and the same bytes are sent again; a busy reply is retried after its
 * retry_after_ms; job_running means wait on without resending. Returns 0 with *reply
 * decoded (an error reply included: see reply->type) and, when raw is not NULL, the
 * reply's frames in *raw (owned by the caller); or a SP_CLIENT_E* value with err filled.
 * *tries gets the number of times the request was sent (may be NULL). */
int sp_client_call(sp_client *c, const sp_proto_msg *req, const char *job,
                   const sp_client_options *o, sp_proto_reply *reply, sp_proto_msg *raw,
                   int *tries, sp_proto_error *err);

/* The building blocks, for tests and tools that send things a caller would not: sends the
 * frames as one message behind an empty delimiter (raw_envelope 0), or exactly as given
 * (raw_envelope 1: no delimiter added). Returns 0 or SP_CLIENT_ESOCKET. */
int sp_client_send(sp_client *c, const sp_proto_frame *frames, int n, int raw_envelope,
                   sp_proto_error *err);
/* Waits up to timeout_ms for one message and returns its frames after the delimiter in
 * *out (owned by the caller). 0, SP_CLIENT_ENOREPLY or SP_CLIENT_ESOCKET. */
int sp_client_recv(sp_client *c, int timeout_ms, sp_proto_msg *out, sp_proto_error *err);

/* Closes and reopens the socket with the same routing id, and nothing more: the daemon
 * may leave the new connection unread for good (client.c, "a served reconnect"). For
 * tests that need exactly that; a retry uses sp_client_reconnect_served. */
int sp_client_reconnect(sp_client *c, sp_proto_error *err);
/* What a retry does: sp_client_reconnect, then a ping on the new connection; no answer
 * within 100 ms (then 200, 400, ...: the whole within wait_ms) and it opens another. 0 once
 * a ping was answered (the daemon reads this connection); SP_CLIENT_ENOREPLY when none was
 * within wait_ms; SP_CLIENT_ESOCKET. *connections (may be NULL) gets how many connections
 * were opened: more than 1 means the earlier ones went unserved. Each probe takes a job id
 * of sp_client_job_id ("probe-..."). */
int sp_client_reconnect_served(sp_client *c, int wait_ms, int *connections,
                               sp_proto_error *err);

/* A job id that is unique with high probability: prefix, the routing id's random part and
 * a counter ("fit-3f2a9c1e0b7d4a55-7"). */
void sp_client_job_id(sp_client *c, const char *prefix, char out[SP_PROTO_JOB_MAX + 1]);

#endif
