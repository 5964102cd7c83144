#include "config.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "datadir.h"
#include "fileio.h"
#include "log.h"
#include "proto.h"

#define CONFIG_FILE_MAX (1u << 20)

void sp_config_default(sp_config *c)
{
    memset(c, 0, sizeof *c);
    c->n_endpoints = 1;
    snprintf(c->endpoints[0], sizeof c->endpoints[0], "%s", SP_DEFAULT_ENDPOINT);
    c->endpoints_default = 1;
    /* ./models and ./build/collection in a checkout, the installed ones otherwise */
    sp_datadir_models(c->models, sizeof c->models);
    sp_datadir_collection(c->collection, sizeof c->collection);
    c->workers = 0;
    c->omp_threads = 0;
    c->queue_length = 64;
    c->max_points = SP_PROTO_DEFAULT_MAX_POINTS;
    c->max_message_bytes = SP_PROTO_DEFAULT_MAX_MESSAGE;
    c->max_jobs_per_peer = 8;
    c->reply_cache_s = 60;
    c->reply_cache_entries = 1024;
    c->reply_cache_bytes = (size_t)64 << 20;
    c->drain_timeout_s = 30;
    c->busy_retry_ms = 200;
    c->hwm = 1000;
    c->linger_ms = 2000;
    c->heartbeat_ms = 10000;
    c->log_level = SP_LOG_INFO;
    c->job_deadline_s = 300;
    c->max_deadline_s = 3600;
    c->max_job_memory = (size_t)1 << 30;
    c->insecure = 0;
    c->max_pending_reply_bytes = (size_t)64 << 20;
    c->max_pending_reply_total = (size_t)256 << 20;
    c->handshake_ms = 5000;
    c->allow_degraded_reload = 0;
    c->reload_timeout_s = 120;
}

static int parse_long(const char *v, long lo, long hi, long *out)
{
    char *end;
    errno = 0;
    long x = strtol(v, &end, 10);
    if (errno || end == v || *end || x < lo || x > hi)
        return -1;
    *out = x;
    return 0;
}

static int parse_size(const char *v, size_t lo, size_t hi, size_t *out)
{
    char *end;
    errno = 0;
    unsigned long long x = strtoull(v, &end, 10);
    if (errno || end == v || *v == '-')
        return -1;
    unsigned long long mult = 1;
    if (*end == 'K' || *end == 'k')
        mult = 1ull << 10, end++;
    else if (*end == 'M' || *end == 'm')
        mult = 1ull << 20, end++;
    else if (*end == 'G' || *end == 'g')
        mult = 1ull << 30, end++;
    if (*end || x > (unsigned long long)hi / mult || x * mult < lo)
        return -1;
    *out = (size_t)(x * mult);
    return 0;
}

static int parse_seconds(const char *v, double lo, double hi, double *out)
{
    char *end;
    errno = 0;
    double x = strtod(v, &end);
    if (errno || end == v || *end || !isfinite(x) || x < lo || x > hi)
        return -1;
    *out = x;
    return 0;
}

/* Appends a tcp:// or ipc:// endpoint to list (endpoint or connect). */
static int add_endpoint(char list[][SP_CONFIG_ENDPOINT_MAX], int *n, const char *key,
                        const char *value, const char *where, sp_error *err)
{
    if (*n >= SP_CONFIG_MAX_ENDPOINTS)
        return sp_fail(err, SP_ELIMIT, "%s: more than %d %s endpoints", where,
                       SP_CONFIG_MAX_ENDPOINTS, key);
    size_t len = strlen(value);
    if (len == 0 || len >= SP_CONFIG_ENDPOINT_MAX ||
        (strncmp(value, "tcp://", 6) && strncmp(value, "ipc://", 6)))
        return sp_fail(err, SP_EINVAL, "%s: %s \"%s\": expected tcp://HOST:PORT or "
                       "ipc://PATH under %d characters", where, key, value, SP_CONFIG_ENDPOINT_MAX);
    memcpy(list[(*n)++], value, len + 1);
    return 0;
}

int sp_config_set(sp_config *c, const char *key, const char *value, const char *where,
                  sp_error *err)
{
    long n;
    size_t z;
    double d;
#define RANGE_INT(name, field, lo, hi)                                                      \
    if (strcmp(key, name) == 0) {                                                           \
        if (parse_long(value, lo, hi, &n))                                                  \
            return sp_fail(err, SP_EINVAL, "%s: %s = \"%s\": expected an integer %ld .. %ld", \
                           where, key, value, (long)(lo), (long)(hi));                      \
        c->field = (int)n;                                                                  \
        return 0;                                                                           \
    }
#define RANGE_SIZE(name, field, lo, hi)                                                     \
    if (strcmp(key, name) == 0) {                                                           \
        if (parse_size(value, lo, hi, &z))                                                  \
            return sp_fail(err, SP_EINVAL, "%s: %s = \"%s\": expected a size %zu .. %zu "    \
                           "(K, M, G suffixes allowed)", where, key, value, (size_t)(lo),   \
                           (size_t)(hi));                                                   \
        c->field = z;                                                                       \
        return 0;                                                                           \
    }
#define RANGE_SECONDS(name, field, lo, hi)                                                  \
    if (strcmp(key, name) == 0) {                                                           \
        if (parse_seconds(value, lo, hi, &d))                                               \
            return sp_fail(err, SP_EINVAL, "%s: %s = \"%s\": expected seconds %g .. %g",     \
                           where, key, value, (double)(lo), (double)(hi));                  \
        c->field = d;                                                                       \
        return 0;                                                                           \
    }
    if (strcmp(key, "endpoint") == 0) {
        if (add_endpoint(c->endpoints, &c->n_endpoints, key, value, where, err))
            return err ? err->code : SP_EINVAL;
        c->endpoints_default = 0;
        return 0;
    }
    if (strcmp(key, "connect") == 0)
        return add_endpoint(c->connects, &c->n_connects, key, value, where, err);
    if (strcmp(key, "models") == 0) {
        size_t len = strlen(value);
        if (len == 0 || len >= sizeof c->models)
            return sp_fail(err, SP_EINVAL, "%s: models: a folder path under %zu characters",
                           where, sizeof c->models);
        memcpy(c->models, value, len + 1);
        return 0;
    }
    if (strcmp(key, "collection") == 0) {
        size_t len = strlen(value);
        if (len == 0 || len >= sizeof c->collection)
            return sp_fail(err, SP_EINVAL, "%s: collection: a folder path under %zu characters",
                           where, sizeof c->collection);
        memcpy(c->collection, value, len + 1);
        return 0;
    }
    if (strcmp(key, "log_level") == 0) {
        int level = sp_log_level_parse(value);
        if (level < 0)
            return sp_fail(err, SP_EINVAL, "%s: log_level = \"%s\": expected error, warn, info "
                           "or debug", where, value);
        c->log_level = level;
        return 0;
    }
    if (strcmp(key, "curve_secret_key_file") == 0 || strcmp(key, "curve_allow_file") == 0) {
        char *dst = key[6] == 's' ? c->curve_secret_key_file : c->curve_allow_file;
        size_t len = strlen(value);
        if (len >= SP_CONFIG_PATH_MAX)
            return sp_fail(err, SP_EINVAL, "%s: %s: a file path under %d characters", where, key,
                           SP_CONFIG_PATH_MAX);
        memcpy(dst, value, len + 1); /* "" (from a flag) turns CURVE off again */
        return 0;
    }
    if (strcmp(key, "insecure") == 0 || strcmp(key, "allow_degraded_reload") == 0) {
        if (strcmp(value, "true") && strcmp(value, "false") && strcmp(value, "1") &&
            strcmp(value, "0"))
            return sp_fail(err, SP_EINVAL, "%s: %s = \"%s\": expected true or false", where,
                           key, value);
        *(key[0] == 'i' ? &c->insecure : &c->allow_degraded_reload) =
            value[0] == 't' || value[0] == '1';
        return 0;
    }
    RANGE_SIZE("max_pending_reply_bytes", max_pending_reply_bytes, (size_t)64 << 10,
               (size_t)1 << 40)
    RANGE_SIZE("max_pending_reply_total", max_pending_reply_total, (size_t)64 << 10,
               (size_t)1 << 42)
    RANGE_INT("handshake_ms", handshake_ms, 0, 3600000)
    RANGE_SECONDS("reload_timeout_s", reload_timeout_s, 0.1, 86400)
    RANGE_SECONDS("job_deadline_s", job_deadline_s, 0.001, 86400)
    RANGE_SECONDS("max_deadline_s", max_deadline_s, 0.001, 86400)
    RANGE_SIZE("max_job_memory", max_job_memory, (size_t)64 << 10, (size_t)1 << 40)
    RANGE_INT("workers", workers, 0, 256)
    RANGE_INT("omp_threads", omp_threads, 0, 256)
    RANGE_INT("queue_length", queue_length, 0, 100000)
    RANGE_SIZE("max_points", max_points, SP_PROTO_MIN_POINTS, (size_t)1 << 30)
    RANGE_SIZE("max_message_bytes", max_message_bytes, 4096, (size_t)1 << 34)
    RANGE_INT("max_jobs_per_peer", max_jobs_per_peer, 1, 100000)
    RANGE_SECONDS("reply_cache_s", reply_cache_s, 0, 86400)
    RANGE_INT("reply_cache_entries", reply_cache_entries, 0, 1000000)
    RANGE_SIZE("reply_cache_bytes", reply_cache_bytes, 0, (size_t)1 << 40)
    RANGE_SECONDS("drain_timeout_s", drain_timeout_s, 0, 86400)
    RANGE_INT("busy_retry_ms", busy_retry_ms, 0, 600000)
    RANGE_INT("hwm", hwm, 1, 10000000)
    RANGE_INT("linger_ms", linger_ms, 0, 600000)
    RANGE_INT("heartbeat_ms", heartbeat_ms, 0, 3600000)
#undef RANGE_INT
#undef RANGE_SIZE
#undef RANGE_SECONDS
    return sp_fail(err, SP_EINVAL, "%s: unknown setting \"%s\"", where, key);
}

static char *trim(char *s)
{
    while (isspace((unsigned char)*s))
        s++;
    size_t n = strlen(s);
    while (n && isspace((unsigned char)s[n - 1]))
        s[--n] = '\0';
    return s;
}

static int load(const char *path, const sp_bytes *mem, sp_config *c, sp_error *err)
{
    size_t len = 0;
    char *text = sp_read_input(path, mem, CONFIG_FILE_MAX, &len, err);
    if (!text)
        return err ? err->code : SP_EIO;
    /* A NUL byte would end the text early and drop the lines after it unseen. */
    const char *nul = memchr(text, '\0', len);
    if (nul) {
        int line = 1;
        for (const char *p = text; p < nul; p++)
            line += *p == '\n';
        int rc = sp_fail(err, SP_EFORMAT, "%.1000s:%d: NUL byte at byte %zu: not a text file",
                         path, line, (size_t)(nul - text));
        free(text);
        return rc;
    }
    /* The file's endpoints replace the defaults; several endpoint lines add up. */
    int file_endpoints = 0;
    int rc = 0, line_no = 0;
    char seen[32][32];
    int n_seen = 0;
    for (char *line = text, *next; line && *line; line = next) {
        line_no++;
        next = strchr(line, '\n');
        if (next)
            *next++ = '\0';
        char *hash = strchr(line, '#');
        if (hash)
            *hash = '\0';
        char *s = trim(line);
        if (!*s)
            continue;
        char where[SP_CONFIG_PATH_MAX + 16];
        snprintf(where, sizeof where, "%.1000s:%d", path, line_no);
        char *eq = strchr(s, '=');
        if (!eq) {
            rc = sp_fail(err, SP_EFORMAT, "%s: expected `key = value`", where);
            break;
        }
        *eq = '\0';
        char *key = trim(s), *value = trim(eq + 1);
        if (!*key || !*value) {
            rc = sp_fail(err, SP_EFORMAT, "%s: expected `key = value`", where);
            break;
        }
        if (strcmp(key, "endpoint") == 0) {
            if (!file_endpoints++)
                c->n_endpoints = 0;
        } else if (strcmp(key, "connect") != 0) {
            int dup = 0;
            for (int i = 0; i < n_seen; i++)
                dup |= strcmp(seen[i], key) == 0;
            if (dup) {
                rc = sp_fail(err, SP_EFORMAT, "%s: %s given twice", where, key);
                break;
            }
            if (n_seen < 32 && strlen(key) < sizeof seen[0])
                strcpy(seen[n_seen++], key);
        }
        if ((rc = sp_config_set(c, key, value, where, err)))
            break;
    }
    free(text);
    return rc;
}

int sp_config_load(const char *path, sp_config *c, sp_error *err)
{
    return load(path, NULL, c, err);
}

int sp_config_load_mem(const char *name, const void *data, size_t len, sp_config *c,
                       sp_error *err)
{
    sp_bytes mem = {.data = data, .len = len};
    return load(name, &mem, c, err);
}

void sp_config_print(const sp_config *c, void (*line)(const char *text, void *arg), void *arg)
{
    char buf[SP_CONFIG_PATH_MAX + 64];
    for (int i = 0; i < c->n_endpoints; i++) {
        snprintf(buf, sizeof buf, "endpoint = %s", c->endpoints[i]);
        line(buf, arg);
    }
    for (int i = 0; i < c->n_connects; i++) {
        snprintf(buf, sizeof buf, "connect = %s", c->connects[i]);
        line(buf, arg);
    }
#define P(fmt, ...) (snprintf(buf, sizeof buf, fmt, __VA_ARGS__), line(buf, arg))
    P("models = %s", c->models);
    P("collection = %s", c->collection);
    P("workers = %d", c->workers);
    P("omp_threads = %d", c->omp_threads);
    P("queue_length = %d", c->queue_length);
    P("max_points = %zu", c->max_points);
    P("max_message_bytes = %zu", c->max_message_bytes);
    P("max_jobs_per_peer = %d", c->max_jobs_per_peer);
    P("reply_cache_s = %g", c->reply_cache_s);
    P("reply_cache_entries = %d", c->reply_cache_entries);
    P("reply_cache_bytes = %zu", c->reply_cache_bytes);
    P("drain_timeout_s = %g", c->drain_timeout_s);
    P("busy_retry_ms = %d", c->busy_retry_ms);
    P("hwm = %d", c->hwm);
    P("linger_ms = %d", c->linger_ms);
    P("heartbeat_ms = %d", c->heartbeat_ms);
    P("log_level = %s", sp_log_level_name(c->log_level));
    P("job_deadline_s = %g", c->job_deadline_s);
    P("max_deadline_s = %g", c->max_deadline_s);
    P("max_job_memory = %zu", c->max_job_memory);
    /* paths only: the key files' contents never reach a log or a listing */
    P("curve_secret_key_file = %s", c->curve_secret_key_file[0] ? c->curve_secret_key_file : "(none)");
    P("curve_allow_file = %s", c->curve_allow_file[0] ? c->curve_allow_file : "(none)");
    P("insecure = %s", c->insecure ? "true" : "false");
    P("max_pending_reply_bytes = %zu", c->max_pending_reply_bytes);
    P("max_pending_reply_total = %zu", c->max_pending_reply_total);
    P("handshake_ms = %d", c->handshake_ms);
    P("allow_degraded_reload = %s", c->allow_degraded_reload ? "true" : "false");
    P("reload_timeout_s = %g", c->reload_timeout_s);
#undef P
}

int sp_config_endpoint_local(const char *e)
{
    if (strncmp(e, "ipc://", 6) == 0 || strncmp(e, "inproc://", 9) == 0)
        return 1;
    if (strncmp(e, "tcp://", 6) != 0)
        return 0;
    const char *h = e + 6;
    /* tcp://SOURCE;HOST:PORT binds are not ours to read: a source makes it non-local. */
    if (strchr(h, ';'))
        return 0;
    char host[SP_CONFIG_ENDPOINT_MAX];
    size_t len;
    if (*h == '[') {
        const char *close = strchr(h, ']');
        if (!close)
            return 0;
        len = (size_t)(close - h - 1);
        h++;
    } else {
        const char *colon = strrchr(h, ':');
        len = colon ? (size_t)(colon - h) : strlen(h);
    }
    if (len == 0 || len >= sizeof host)
        return 0;
    memcpy(host, h, len);
    host[len] = '\0';
    if (strcmp(host, "localhost") == 0 || strcmp(host, "::1") == 0 || strcmp(host, "lo") == 0)
        return 1;
    /* 127.0.0.0/8 as four decimal parts */
    unsigned a, b, cc, d;
    char tail;
    if (sscanf(host, "%u.%u.%u.%u%c", &a, &b, &cc, &d, &tail) == 4 && a == 127 && b < 256 &&
        cc < 256 && d < 256)
        return 1;
    return 0;
}

int sp_config_validate(const sp_config *c, sp_error *err)
{
    int curve = c->curve_secret_key_file[0] != '\0';
    if (curve != (c->curve_allow_file[0] != '\0'))
        return sp_fail(err, SP_EINVAL, "CURVE needs both curve_secret_key_file and "
                       "curve_allow_file (%s is set, %s is not)",
                       curve ? "curve_secret_key_file" : "curve_allow_file",
                       curve ? "curve_allow_file" : "curve_secret_key_file");
    if (c->job_deadline_s > c->max_deadline_s)
        return sp_fail(err, SP_EINVAL, "job_deadline_s = %g is over max_deadline_s = %g",
                       c->job_deadline_s, c->max_deadline_s);
    /* `connect` endpoints (a broker's backend) are not checked: nobody but the broker can
     * reach the daemon through them, and the broker's frontend is where clients come in. */
    for (int i = 0; i < c->n_endpoints; i++)
        if (!curve && !c->insecure && !sp_config_endpoint_local(c->endpoints[i]))
            return sp_fail(err, SP_EINVAL, "endpoint %s is not loopback or ipc: refusing to serve "
                           "it without CURVE (set curve_secret_key_file and curve_allow_file, or "
                           "--insecure true to accept unauthenticated clients from the network)",
                           c->endpoints[i]);
    return 0;
}
