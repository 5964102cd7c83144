#include "zap.h"

#include <pthread.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <zmq.h>

#include "keys.h"
#include "log.h"

struct sp_zap {
    void *zctx;
    void *sock;               /* REP, the handler thread's only */
    pthread_t thread;
    int started;
    char path[1024];
    pthread_mutex_t lock;     /* guards keys, n_keys and the counters */
    unsigned char (*keys)[32];/* owned */
    size_t n_keys;
    unsigned long allowed, denied;
};

/* Refusals are logged at most once a second (a refused client reconnects every 100 ms by
 * default); the lines left out are counted in the next one. Handler thread only. */
static int log_refusal_now(unsigned long *suppressed)
{
    static __thread time_t last; /* the handler thread's own, not shared state */
    static __thread unsigned long skipped;
    time_t now = time(NULL);
    if (now == last) {
        skipped++;
        return 0;
    }
    last = now;
    *suppressed = skipped;
    skipped = 0;
    return 1;
}

static uint32_t fingerprint(const unsigned char *key, size_t n)
{
    uint32_t h = 2166136261u;
    for (size_t i = 0; i < n; i++)
        h = (h ^ key[i]) * 16777619u;
    return h;
}

static int allowed_key(sp_zap *z, const unsigned char *key)
{
    int found = 0;
    pthread_mutex_lock(&z->lock);
    for (size_t i = 0; i < z->n_keys && !found; i++)
        found = memcmp(z->keys[i], key, 32) == 0;
    if (found)
        z->allowed++;
    else
        z->denied++;
    pthread_mutex_unlock(&z->lock);
    return found;
}

/* Reads one multipart message into at most max parts; the rest are dropped. -1 on ETERM. */
static int recv_parts(void *sock, zmq_msg_t *parts, int max, int *n)
{
    *n = 0;
    int more = 1;
    while (more) {
        zmq_msg_t scratch, *m = *n < max ? &parts[*n] : &scratch;
        zmq_msg_init(m);
        if (zmq_msg_recv(m, sock, 0) < 0) {
            zmq_msg_close(m);
            for (int i = 0; i < *n; i++)
                zmq_msg_close(&parts[i]);
            *n = 0;
            return -1;
        }
        more = zmq_msg_more(m);
        if (m == &scratch)
            zmq_msg_close(m);
        else
            (*n)++;
    }
    return 0;
}

static void send_reply(void *sock, const zmq_msg_t *request_id, const char *code,
                       const char *text, const char *user)
{
    zmq_send(sock, "1.0", 3, ZMQ_SNDMORE);
    zmq_send(sock, zmq_msg_data((zmq_msg_t *)request_id), zmq_msg_size((zmq_msg_t *)request_id),
             ZMQ_SNDMORE);
    zmq_send(sock, code, strlen(code), ZMQ_SNDMORE);
    zmq_send(sock, text, strlen(text), ZMQ_SNDMORE);
    zmq_send(sock, user, strlen(user), ZMQ_SNDMORE);
    zmq_send(sock, "", 0, 0);
}

/* RFC 27 request: version, request id, domain, address, identity, mechanism, credentials. */
static void *zap_main(void *arg)
{
    sp_zap *z = arg;
    for (;;) {
        zmq_msg_t p[8];
        int n;
        if (recv_parts(z->sock, p, 8, &n))
            break; /* the context is terminating */
        if (n < 6) {
            /* not a ZAP request: REP must still answer something */
            for (int i = 0; i < n; i++)
                zmq_msg_close(&p[i]);
            zmq_send(z->sock, "", 0, 0);
            continue;
        }
        char address[64] = "", mech[16] = "";
        snprintf(address, sizeof address, "%.*s", (int)(zmq_msg_size(&p[3]) < 63 ? zmq_msg_size(&p[3]) : 63),
                 (const char *)zmq_msg_data(&p[3]));
        snprintf(mech, sizeof mech, "%.*s", (int)(zmq_msg_size(&p[5]) < 15 ? zmq_msg_size(&p[5]) : 15),
                 (const char *)zmq_msg_data(&p[5]));
        int version_ok = zmq_msg_size(&p[0]) == 3 && memcmp(zmq_msg_data(&p[0]), "1.0", 3) == 0;
        int is_curve = strcmp(mech, "CURVE") == 0 && n >= 7 && zmq_msg_size(&p[6]) == 32;
        if (!version_ok || !is_curve) {
            pthread_mutex_lock(&z->lock);
            z->denied++;
            pthread_mutex_unlock(&z->lock);
            unsigned long more;
            if (log_refusal_now(&more))
                sp_log(SP_LOG_WARN, NULL, "refused a %s client from %s: only CURVE with an "
                       "allowed key is served here (%lu more refusals not logged)",
                       mech[0] ? mech : "(unknown)", address, more);
            send_reply(z->sock, &p[1], "400", "CURVE only", "");
        } else {
            const unsigned char *key = zmq_msg_data(&p[6]);
            char user[16], id[41];
            snprintf(user, sizeof user, "%08x", (unsigned)fingerprint(key, 32));
            if (allowed_key(z, key) && zmq_z85_encode(id, key, 32)) {
                /* The User-Id every message of this connection carries: the whole public
                 * key (Z85), which the daemon makes the owner of the client's jobs. A
                 * fingerprint would let two keys share an owner. */
                sp_log(SP_LOG_DEBUG, NULL, "CURVE client from %s let in (key %s)", address, user);
                send_reply(z->sock, &p[1], "200", "OK", id);
            } else {
                unsigned long more;
                if (log_refusal_now(&more))
                    sp_log(SP_LOG_WARN, NULL, "refused a CURVE client from %s: its public key "
                           "(fingerprint %s) is not in the allow-list %s (%lu more refusals not "
                           "logged)", address, user, z->path, more);
                send_reply(z->sock, &p[1], "400", "key not allowed", "");
            }
        }
        for (int i = 0; i < n; i++)
            zmq_msg_close(&p[i]);
    }
    zmq_close(z->sock);
    z->sock = NULL;
    return NULL;
}

static int load_list(sp_zap *z, sp_error *err)
{
    unsigned char (*keys)[32];
    size_t n;
    sp_proto_error perr;
    if (sp_keys_read_allow(z->path, SP_ZAP_MAX_KEYS, &keys, &n, &perr))
        return sp_fail(err, SP_EINVAL, "allow-list: %s", perr.msg);
    pthread_mutex_lock(&z->lock);
    free(z->keys);
    z->keys = keys;
    z->n_keys = n;
    pthread_mutex_unlock(&z->lock);
    return 0;
}

sp_zap *sp_zap_start(void *zctx, const char *allow_path, sp_error *err)
{
    sp_zap *z = calloc(1, sizeof *z);
    if (!z) {
        sp_fail(err, SP_ENOMEM, "no memory for the ZAP handler");
        return NULL;
    }
    z->zctx = zctx;
    pthread_mutex_init(&z->lock, NULL);
    snprintf(z->path, sizeof z->path, "%s", allow_path);
    if (load_list(z, err))
        goto fail;
    z->sock = zmq_socket(zctx, ZMQ_REP);
    int linger = 0;
    if (!z->sock || zmq_setsockopt(z->sock, ZMQ_LINGER, &linger, sizeof linger) ||
        zmq_bind(z->sock, "inproc://zeromq.zap.01")) {
        sp_fail(err, SP_EIO, "ZAP handler: %s", zmq_strerror(zmq_errno()));
        goto fail;
    }
    sigset_t all, old;
    sigfillset(&all);
    pthread_sigmask(SIG_BLOCK, &all, &old);
    int rc = pthread_create(&z->thread, NULL, zap_main, z);
    pthread_sigmask(SIG_SETMASK, &old, NULL);
    if (rc) {
        sp_fail(err, SP_EIO, "ZAP handler: no thread");
        goto fail;
    }
    z->started = 1;
    return z;
fail:
    if (z->sock)
        zmq_close(z->sock);
    free(z->keys);
    pthread_mutex_destroy(&z->lock);
    free(z);
    return NULL;
}

int sp_zap_key_allowed(sp_zap *z, const char *z85)
{
    unsigned char key[32];
    if (strlen(z85) != 40 || !zmq_z85_decode(key, z85))
        return 0;
    int found = 0;
    pthread_mutex_lock(&z->lock);
    for (size_t i = 0; i < z->n_keys && !found; i++)
        found = memcmp(z->keys[i], key, 32) == 0;
    pthread_mutex_unlock(&z->lock);
    return found;
}

int sp_zap_reload(sp_zap *z, sp_error *err)
{
    return load_list(z, err);
}

void sp_zap_counts(sp_zap *z, size_t *keys, unsigned long *allowed, unsigned long *denied)
{
    pthread_mutex_lock(&z->lock);
    *keys = z->n_keys;
    *allowed = z->allowed;
    *denied = z->denied;
    pthread_mutex_unlock(&z->lock);
}

void sp_zap_stop(sp_zap **pz)
{
    sp_zap *z = *pz;
    if (!z)
        return;
    if (z->started)
        pthread_join(z->thread, NULL);
    free(z->keys);
    pthread_mutex_destroy(&z->lock);
    free(z);
    *pz = NULL;
}
