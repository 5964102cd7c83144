/* config.h - the daemon's settings: defaults, the config file, and the command line.
 *
 * Owns: sp_config (a plain value). The config file is lines of `key = value`; `#` starts a
 * comment; blank lines are skipped; `endpoint` (bind) and `connect` (a broker's backend) may
 * be given several times (each adds one); the built-in default endpoint is dropped when only
 * `connect` endpoints are given;
 * every other key once per source. Sizes take a K, M or G suffix (powers of 1024), times
 * are in seconds (decimals allowed). Every key is also a command-line flag: `--key value`
 * with dashes for underscores (`--queue-length 8`); flags win over the file, and the first
 * --endpoint (--connect) flag replaces the file's endpoints (connects). systemd/scanparsed.conf documents every
 * key with its default. Promises: an unknown key, a value out of its range or a malformed
 * line fails with the file and line (or flag) named. */
#ifndef SP_DAEMON_CONFIG_H
#define SP_DAEMON_CONFIG_H

#include <stddef.h>

#include "error.h"

#define SP_CONFIG_MAX_ENDPOINTS 8
#define SP_CONFIG_ENDPOINT_MAX 256
#define SP_CONFIG_PATH_MAX 1024
#define SP_DEFAULT_ENDPOINT "tcp://127.0.0.1:5557"

typedef struct {
    int n_endpoints;
    char endpoints[SP_CONFIG_MAX_ENDPOINTS][SP_CONFIG_ENDPOINT_MAX];
    int endpoints_default;            /* endpoints[] still holds only the built-in default */
    int n_connects;                   /* brokers' backends to connect to (scale out) */
    char connects[SP_CONFIG_MAX_ENDPOINTS][SP_CONFIG_ENDPOINT_MAX];
    char models[SP_CONFIG_PATH_MAX];  /* a model folder (templates/, clusters.db, net.weights)
                                         or a bare template catalogue folder (fit only) */
    char collection[SP_CONFIG_PATH_MAX]; /* the collection's meshes, for parse */
    int workers;                      /* 0: one per core */
    int omp_threads;                  /* OpenMP threads per worker; 0: cores / workers */
    int queue_length;                 /* jobs waiting for a worker */
    size_t max_points;
    size_t max_message_bytes;
    int max_jobs_per_peer;
    double reply_cache_s;
    int reply_cache_entries;
    size_t reply_cache_bytes;
    double drain_timeout_s;           /* SIGTERM: jobs in flight get this long to finish */
    int busy_retry_ms;                /* the hint in busy replies */
    int hwm;                          /* ZMQ_SNDHWM and ZMQ_RCVHWM (messages) */
    int linger_ms;                    /* ZMQ_LINGER at exit: time to flush the last replies */
    int heartbeat_ms;                 /* ZMTP heartbeats to notice dead peers; 0: off */
    int log_level;                    /* SP_LOG_* */
    /* per-job limits (issue 7) */
    double job_deadline_s;            /* a job's deadline from its arrival, unless it asks */
    double max_deadline_s;            /* the most a request's deadline_ms may ask for */
    size_t max_job_memory;            /* a job's memory estimate (job.h) must be under this */
    /* security (issue 7): CURVE with ZAP authentication against an allow-list */
    char curve_secret_key_file[SP_CONFIG_PATH_MAX]; /* "" : no CURVE */
    char curve_allow_file[SP_CONFIG_PATH_MAX];      /* client public keys, one a line */
    int insecure;                     /* allow a non-loopback tcp endpoint without CURVE */
    /* totals (issue 18) */
    size_t max_pending_reply_bytes;   /* replies sent and not yet read, per connection */
    size_t max_pending_reply_total;   /* the same over all connections */
    int handshake_ms;                 /* ZMQ_HANDSHAKE_IVL: a connection that has not
                                         finished its handshake by then is dropped */
    int allow_degraded_reload;        /* a reload may drop a component the running set has
                                         (the classifier); off: such a reload fails */
    double reload_timeout_s;          /* a reload that has not finished by then is given up */
} sp_config;

void sp_config_default(sp_config *c);

/* Sets one key from its text value; where names the source in errors ("file:12",
 * "--workers"). */
int sp_config_set(sp_config *c, const char *key, const char *value, const char *where,
                  sp_error *err);

/* Reads a config file on top of *c. */
int sp_config_load(const char *path, sp_config *c, sp_error *err);
/* The same over len bytes at data (not kept); name stands for the path in messages. */
int sp_config_load_mem(const char *name, const void *data, size_t len, sp_config *c,
                       sp_error *err);

/* The checks across keys, after every source was read: CURVE needs both the secret key
 * file and the allow-list; a bound tcp endpoint on anything but a loopback address needs
 * CURVE unless insecure is set (connect endpoints, to a broker, are not listened on). The message names the endpoint or key. */
int sp_config_validate(const sp_config *c, sp_error *err);

/* Whether a tcp:// endpoint's host is a loopback address (127.0.0.0/8, ::1, localhost);
 * ipc:// is local too (1). */
int sp_config_endpoint_local(const char *endpoint);

/* Writes the settings as a config file would hold them (for --check and the log). */
void sp_config_print(const sp_config *c, void (*line)(const char *text, void *arg), void *arg);

#endif
