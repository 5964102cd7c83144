/* wire.c - the daemon tests' requests and replies (wire.h); moved from tests/test_daemon.c. */
#include "wire.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "synth.h"
#include "test.h"

float *wire_chair_scan(size_t k, uint64_t seed, size_t *n, const sp_template **out_t,
                         sp_catalogue *cat)
{
    sp_error err = {0};
    if (sp_catalogue_load("models/templates", cat, &err)) {
        printf("    %s\n", err.msg);
        return NULL;
    }
    const sp_template *t = sp_catalogue_template(cat, "chair_four_legs");
    double p[SP_TEMPLATE_MAX_PARAMS];
    sp_box boxes[SP_TEMPLATE_MAX_NODES];
    sp_template_start(t, p);
    sp_template_instantiate(t, p, boxes);
    float *xyz = malloc(12 * k);
    *n = sp_synth_box_scan(boxes, t->n_nodes, k, seed, 0.005, 0.2, xyz);
    if (out_t)
        *out_t = t;
    return xyz;
}

int wire_scan_make(wire_scan *s, size_t k)
{
    s->xyz = wire_chair_scan(k, 5, &s->n, NULL, &s->cat);
    return s->xyz ? 0 : -1;
}

void wire_scan_free(wire_scan *s)
{
    free(s->xyz);
    sp_catalogue_clear(&s->cat);
}

/* A fit request; holder makes it ~70 s of work (canceled by the test when done with it). */
void wire_fit_request(sp_proto_request *r, const char *job, const wire_scan *s, int holder)
{
    sp_proto_request_init(r, SP_PROTO_T_FIT, job);
    strcpy(r->template_name, "chair_four_legs");
    r->xyz = s->xyz;
    r->n_points = s->n;
    if (holder) {
        r->fit.starts = 64;
        r->fit.restarts = 8;
        r->fit.max_evals = 10000000;
    } else {
        r->fit.starts = 1;
        r->fit.max_evals = 3000;
    }
}

int wire_encode(const sp_proto_request *r, sp_proto_msg *m)
{
    sp_proto_error e = {0};
    int rc = sp_proto_encode_request(r, m, &e);
    if (rc)
        printf("    encode: %s\n", e.msg);
    return rc;
}

/* Sends an encoded request without waiting. */
int wire_send(sp_client *c, const sp_proto_request *r)
{
    sp_proto_msg m = {0};
    if (wire_encode(r, &m))
        return -1;
    sp_proto_error e = {0};
    int rc = sp_client_send(c, m.f, m.n, 0, &e);
    sp_proto_msg_clear(&m);
    return rc;
}

/* Receives the next reply on c (any job), decoded. */
int wire_recv(sp_client *c, sp_proto_reply *r, sp_proto_msg *raw)
{
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    sp_proto_reply_init(r);
    int rc = sp_client_recv(c, HARNESS_WAIT_MS, &m, &e);
    if (rc) {
        printf("    recv: %s\n", e.msg);
        return rc;
    }
    rc = sp_proto_decode_reply(m.f, m.n, r, &e);
    if (rc)
        printf("    decode: %s: %s\n", sp_proto_code_name(rc), e.msg);
    if (raw)
        *raw = m;
    else
        sp_proto_msg_clear(&m);
    return rc;
}

static sp_proto_reply *take_stashed(wire_stash *st, const char *job)
{
    for (int i = 0; i < st->n; i++)
        if (strcmp(st->r[i]->job, job) == 0) {
            sp_proto_reply *r = st->r[i];
            memmove(&st->r[i], &st->r[i + 1], (size_t)(st->n - i - 1) * sizeof st->r[0]);
            st->n--;
            return r;
        }
    return NULL;
}

sp_proto_reply *wire_await(sp_client *c, wire_stash *st, const char *job)
{
    sp_proto_reply *r = st ? take_stashed(st, job) : NULL;
    while (!r) {
        r = malloc(sizeof *r);
        if (wire_recv(c, r, NULL)) {
            free(r);
            return NULL;
        }
        if (strcmp(r->job, job) != 0) {
            if (st && st->n < 8) {
                st->r[st->n++] = r;
            } else {
                sp_proto_reply_clear(r);
                free(r);
            }
            r = NULL;
        }
    }
    return r;
}

void wire_reply_free(sp_proto_reply *r)
{
    if (r) {
        sp_proto_reply_clear(r);
        free(r);
    }
}

void wire_stash_free(wire_stash *st)
{
    while (st->n)
        wire_reply_free(st->r[--st->n]);
}

/* One request, its reply (on a fresh job id per call site). */
sp_proto_reply *wire_ask(sp_client *c, const sp_proto_request *r)
{
    if (wire_send(c, r))
        return NULL;
    return wire_await(c, NULL, r->job);
}

sp_proto_reply *wire_ask_simple(sp_client *c, int type, const char *job, const char *target)
{
    sp_proto_request r;
    sp_proto_request_init(&r, type, job);
    if (target)
        snprintf(r.target, sizeof r.target, "%s", target);
    return wire_ask(c, &r);
}

int wire_expect_error(sp_proto_reply *r, int code, const char *job, int line)
{
    int ok = r && r->type == SP_PROTO_T_ERROR && r->code == code && (!job || !strcmp(r->job, job));
    if (!ok)
        sp_test_failf(__FILE__, line, "expected error %s for job %s, got %s %s (%s)",
                      sp_proto_code_name(code), job ? job : "(null)",
                      r ? sp_proto_type_name(r->type) : "no reply",
                      r && r->type == SP_PROTO_T_ERROR ? sp_proto_code_name(r->code) : "",
                      r ? r->message : "");
    wire_reply_free(r);
    return ok;
}


int wire_expect_ok(sp_proto_reply *r, int type, int line)
{
    int ok = r && r->type == type;
    if (!ok)
        sp_test_failf(__FILE__, line, "expected a %s reply, got %s %s: %s",
                      sp_proto_type_name(type), r ? sp_proto_type_name(r->type) : "no reply",
                      r && r->type == SP_PROTO_T_ERROR ? sp_proto_code_name(r->code) : "",
                      r ? r->message : "");
    return ok;
}


/* Sends a cancel and returns its reply; replies to other jobs that come first are kept. */
sp_proto_reply *wire_cancel(sp_client *c, wire_stash *st, const char *id, const char *target)
{
    sp_proto_request r;
    sp_proto_request_init(&r, SP_PROTO_T_CANCEL, id);
    snprintf(r.target, sizeof r.target, "%s", target);
    if (wire_send(c, &r))
        return NULL;
    return wire_await(c, st, id);
}

sp_proto_reply *wire_status(sp_client *c)
{
    static unsigned long counter;
    char job[32];
    snprintf(job, sizeof job, "status-%lu", ++counter);
    return wire_ask_simple(c, SP_PROTO_T_STATUS, job, NULL);
}

/* Polls status until queued and running are as given (a condition, not a delay). */
int wire_wait_queue(sp_client *c, int queued, int running)
{
    long long end = harness_now_ms() + HARNESS_WAIT_MS;
    int q = -1, rn = -1;
    while (harness_now_ms() < end) {
        sp_proto_reply *s = wire_status(c);
        if (!s || s->type != SP_PROTO_T_STATUS) {
            wire_reply_free(s);
            return -1;
        }
        q = s->status.queued;
        rn = s->status.running;
        wire_reply_free(s);
        if (q == queued && rn == running)
            return 0;
        harness_sleep_ms(5);
    }
    printf("    queue stayed at %d queued, %d running (waited for %d, %d)\n", q, rn, queued,
           running);
    return -1;
}

sp_client *wire_connect(const harness_daemon *d)
{
    sp_proto_error e = {0};
    sp_client *c = sp_client_new(d->endpoint, &e);
    if (!c)
        printf("    client: %s\n", e.msg);
    return c;
}

int wire_ping_ok(sp_client *c)
{
    static unsigned long counter;
    char job[32];
    snprintf(job, sizeof job, "ping-%lu", ++counter);
    sp_proto_reply *r = wire_ask_simple(c, SP_PROTO_T_PING, job, NULL);
    int ok = r && r->type == SP_PROTO_T_PING && !strcmp(r->ping.server, "scanparsed");
    wire_reply_free(r);
    return ok;
}

int wire_reconnect(sp_client *c)
{
    sp_proto_error e = {0};
    int connections = 0;
    int rc = sp_client_reconnect_served(c, HARNESS_WAIT_MS, &connections, &e);
    if (rc) {
        printf("    reconnect: %s\n", e.msg);
        return -1;
    }
    if (connections > 1) /* what a single reconnect would have lost: worth seeing in the log */
        printf("    reconnect: answered on connection %d (the earlier ones were parked)\n",
               connections);
    return 0;
}

/* Sends raw frames (n of them, frames[i] of sizes[i]); returns the reply. */
sp_proto_reply *wire_ask_raw(sp_client *c, const void *const *data, const size_t *sizes, int n,
                               int raw_envelope)
{
    sp_proto_frame f[16];
    for (int i = 0; i < n; i++)
        f[i] = (sp_proto_frame){(void *)data[i], sizes[i]};
    sp_proto_error e = {0};
    if (sp_client_send(c, f, n, raw_envelope, &e))
        return NULL;
    sp_proto_reply *r = malloc(sizeof *r);
    if (wire_recv(c, r, NULL)) {
        free(r);
        return NULL;
    }
    return r;
}

sp_proto_reply *wire_ask_text(sp_client *c, const char *header, const void *payload,
                                size_t size, int n_payload)
{
    const void *data[12] = {header};
    size_t sizes[12] = {strlen(header)};
    for (int i = 0; i < n_payload; i++) {
        data[1 + i] = payload;
        sizes[1 + i] = size;
    }
    return wire_ask_raw(c, data, sizes, 1 + n_payload, 0);
}

int curve_keys_make(curve_keys *k)
{
    memset(k, 0, sizeof *k);
    snprintf(k->dir, sizeof k->dir, "/tmp/sp-keys-XXXXXX");
    if (!mkdtemp(k->dir))
        return -1;
    sp_key_z85 spub;
    sp_proto_error e;
    char base[PATH_MAX];
    snprintf(base, sizeof base, "%s/server", k->dir);
    if (sp_keys_generate(spub, k->server_secret, &e) ||
        sp_keys_write_pair(base, spub, k->server_secret, &e) ||
        sp_keys_generate(k->a.public_key, k->a.secret_key, &e) ||
        sp_keys_generate(k->b.public_key, k->b.secret_key, &e)) {
        printf("    keys: %s\n", e.msg);
        return -1;
    }
    snprintf(k->server_key, sizeof k->server_key, "%s/server.key", k->dir);
    snprintf(k->allow, sizeof k->allow, "%s/allowed", k->dir);
    /* the server's .pub file is what clients are given */
    snprintf(base, sizeof base, "%s/server.pub", k->dir);
    if (sp_keys_read_public(base, k->a.server_public, &e)) {
        printf("    keys: %s\n", e.msg);
        return -1;
    }
    memcpy(k->b.server_public, k->a.server_public, sizeof k->b.server_public);
    char line[128];
    snprintf(line, sizeof line, "# the clients let in\n%s robot-a\n", k->a.public_key);
    return harness_write_text(k->allow, line, "w");
}
