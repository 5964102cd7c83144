/* wire.h - requests and replies of the tests that talk to a test daemon (harness.h) with
 * the client library (proto/client.h: the code build/client/scanparse runs): a synthetic
 * chair scan, fit requests (quick, or "holders" of ~70 s of work that a test cancels when
 * done with them), sending, awaiting a job's reply while keeping the others in order, and
 * the checks EXPECT_OK / EXPECT_ERROR that name the reply that came instead.
 *
 * Owns: nothing global but the job-id counters of wire_status and wire_ping_ok. A reply
 * returned is the caller's, freed with wire_reply_free. Runner-only (it records failures
 * with test.h). */
#ifndef SP_TEST_WIRE_H
#define SP_TEST_WIRE_H

#include <stddef.h>
#include <stdint.h>

#include "client.h"
#include "harness.h"
#include "keys.h"
#include "proto.h"
#include "template.h"

/* A scan of the chair_four_legs template's start instance, k points, and the catalogue it
 * came from (the caller's, with the points). */
typedef struct {
    float *xyz;
    size_t n;
    sp_catalogue cat;
} wire_scan;

float *wire_chair_scan(size_t k, uint64_t seed, size_t *n, const sp_template **out_t,
                       sp_catalogue *cat);
int wire_scan_make(wire_scan *s, size_t k);
void wire_scan_free(wire_scan *s);
/* A fit request of s; holder makes it ~70 s of work (canceled by the test when done). */
void wire_fit_request(sp_proto_request *r, const char *job, const wire_scan *s, int holder);

int wire_encode(const sp_proto_request *r, sp_proto_msg *m);
int wire_send(sp_client *c, const sp_proto_request *r); /* without waiting */
/* The next reply on c (any job), decoded; the raw frames into raw unless NULL. */
int wire_recv(sp_client *c, sp_proto_reply *r, sp_proto_msg *raw);

/* Replies to other jobs that came while one was awaited, in order (up to 8). */
typedef struct {
    int n;
    sp_proto_reply *r[8];
} wire_stash;

/* The reply to job, from the stash or the next replies on c (others go to st when given). */
sp_proto_reply *wire_await(sp_client *c, wire_stash *st, const char *job);
void wire_reply_free(sp_proto_reply *r);
void wire_stash_free(wire_stash *st);
/* One request and its reply. */
sp_proto_reply *wire_ask(sp_client *c, const sp_proto_request *r);
sp_proto_reply *wire_ask_simple(sp_client *c, int type, const char *job, const char *target);
/* Sends raw frames (data[i] of sizes[i]) and returns the reply. */
sp_proto_reply *wire_ask_raw(sp_client *c, const void *const *data, const size_t *sizes, int n,
                             int raw_envelope);
/* A header text and n_payload copies of one payload frame. */
sp_proto_reply *wire_ask_text(sp_client *c, const char *header, const void *payload, size_t size,
                              int n_payload);
/* A cancel of target; replies to other jobs that come first go to st. */
sp_proto_reply *wire_cancel(sp_client *c, wire_stash *st, const char *id, const char *target);
sp_proto_reply *wire_status(sp_client *c);
/* Polls status until queued and running are as given (a condition, not a delay). */
int wire_wait_queue(sp_client *c, int queued, int running);
sp_client *wire_connect(const harness_daemon *d);
int wire_ping_ok(sp_client *c);
/* A Lazy Pirate reconnect under the same routing id, done so that the daemon reads the
 * new connection: sp_client_reconnect_served (what sp_client_call's retries do: a ping
 * answered on the new connection, another connection while none is), with
 * HARNESS_WAIT_MS for it all. 0 once a ping was answered; -1 (with a failure message
 * printed) when none was. Prints when it took more than one connection. */
int wire_reconnect(sp_client *c);

/* Both free r, and record a failure at line when it is not what was expected. */
int wire_expect_error(sp_proto_reply *r, int code, const char *job, int line);
int wire_expect_ok(sp_proto_reply *r, int type, int line); /* does not free r */
#define EXPECT_ERROR(r, code, job) wire_expect_error((r), (code), (job), __LINE__)
#define EXPECT_OK(r, type) wire_expect_ok((r), (type), __LINE__)

/* Key files for a CURVE test: a server pair and two client pairs, A on the allow-list. */
typedef struct {
    char dir[64];
    char server_key[PATH_MAX], allow[PATH_MAX];
    sp_client_curve a, b;   /* a: allowed; b: a stranger */
    sp_key_z85 server_secret;
} curve_keys;
/* Makes fresh key files in a new /tmp folder (the caller removes k->dir); 0 or -1 with a
 * line printed. */
int curve_keys_make(curve_keys *k);

#endif
