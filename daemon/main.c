/* scanparsed - the scanparse daemon: reads its settings (defaults, then the config file,
 * then flags) and runs the server (server.h). */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "config.h"
#include "log.h"
#include "modelset.h"
#include "proto.h"
#include "server.h"

static void usage(FILE *f)
{
    fprintf(f,
"usage: scanparsed [--config FILE] [--SETTING VALUE ...] [--check] [--help] [--version]\n"
"\n"
"The scanparse daemon: loads the models once, binds a ZeroMQ ROUTER socket and answers\n"
"jobs (protocol: proto/PROTOCOL.md) on a pool of worker threads. Logs go to stderr.\n"
"\n"
"Settings come from the defaults, then the config file, then the flags. Every setting of\n"
"the config file is also a flag, with dashes for underscores (--queue-length 8 or\n"
"--queue-length=8); the first --endpoint (--connect) flag replaces the file's endpoints\n"
"(connects), more add to them. Sizes take K, M or G; times are seconds.\n"
"\n"
"  --config FILE             read settings from FILE (example: systemd/scanparsed.conf)\n"
"  --endpoint E              bind E: tcp://HOST:PORT or ipc://PATH (default %s;\n"
"                            up to %d)\n"
"  --connect E               connect to a broker's backend E (scanparse-broker) and serve\n"
"                            the jobs it hands on; with only --connect, nothing is bound\n"
"  --models DIR              the model folder: templates/, clusters.db and net.weights as\n"
"                            `make models` builds them (default: ./models when there, else\n"
"                            DATADIR/models: DATADIR is $SCANPARSE_DATADIR or the install\n"
"                            prefix's share/scanparse, compiled in); a bare template\n"
"                            folder serves fit requests only\n"
"  --collection DIR          the collection's meshes, for parse (default: ./build/collection\n"
"                            when there, else DATADIR/collection)\n"
"  --workers N               worker threads (default 0: one per core)\n"
"  --omp-threads N           OpenMP threads per worker (default 0: cores / workers)\n"
"  --queue-length N          jobs that may wait for a worker; more are answered busy (64)\n"
"  --max-points N            points per job (default %d)\n"
"  --max-message-bytes N     bytes per request, all frames (default 16M)\n"
"  --max-jobs-per-peer N     jobs in flight per client (default 8)\n"
"  --reply-cache-s S         how long replies are kept for retries (default 60)\n"
"  --reply-cache-entries N   (default 1024)   --reply-cache-bytes N (default 64M)\n"
"  --drain-timeout-s S       SIGTERM: time for jobs in flight to finish (default 30)\n"
"  --busy-retry-ms N         the retry hint in busy replies (default 200)\n"
"  --hwm N                   ZeroMQ send and receive high-water marks (default 1000)\n"
"  --linger-ms N             time to flush the last replies at exit (default 2000)\n"
"  --heartbeat-ms N          ZMTP heartbeat interval, 0 off (default 10000)\n"
"  --log-level L             error, warn, info or debug (default info)\n"
"  --job-deadline-s S        a job's deadline from its arrival; past it the job is\n"
"                            stopped and answered `timeout` (default 300)\n"
"  --max-deadline-s S        the most a request's deadline_ms may ask (default 3600)\n"
"  --max-job-memory N        a job whose memory estimate is over N is refused\n"
"                            `too_much_memory` before it is queued (default 1G)\n"
"  --max-pending-reply-bytes N  reply bytes sent and not yet read per connection;\n"
"                            past it a reply is dropped (logged, counted) and waits in\n"
"                            the reply cache for a retry (default 64M)\n"
"  --max-pending-reply-total N  the same over all connections (default 256M)\n"
"  --handshake-ms N          drop connections whose handshake takes longer (5000)\n"
"  --allow-degraded-reload B a reload may lose the classifier (default false)\n"
"  --reload-timeout-s S      a reload still loading after S is given up (default 120)\n"
"  --curve-secret-key-file F the server's CURVE key pair (scanparse keygen); with\n"
"  --curve-allow-file F      the client public keys let in (one a line): every\n"
"                            endpoint then needs CURVE and an allowed key (ZAP)\n"
"  --insecure                serve a non-loopback tcp endpoint without CURVE (refused\n"
"                            otherwise; config: insecure = true)\n"
"  --check                   load the settings and models, print the settings, exit\n"
"  --help, --version\n"
"\n"
"Signals: SIGHUP reloads the models beside the old set and swaps when they loaded\n"
"cleanly (a bad set is logged and the old one keeps serving); SIGTERM or SIGINT stops\n"
"taking jobs, lets those in flight finish (canceling them at the drain deadline),\n"
"answers them and exits 0. Readiness, reloads and stopping go to systemd (sd_notify).\n"
"Exit status: 0 after a clean stop, 1 when it cannot start, 2 for bad usage.\n",
            SP_DEFAULT_ENDPOINT, SP_CONFIG_MAX_ENDPOINTS, SP_PROTO_DEFAULT_MAX_POINTS);
}

static void print_line(const char *text, void *arg)
{
    fprintf(arg, "%s\n", text);
}

int main(int argc, char **argv)
{
    sp_config cfg;
    sp_config_default(&cfg);
    sp_error err = {0};
    const char *config_path = NULL;
    int check = 0;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--help") == 0 || strcmp(argv[i], "-h") == 0) {
            usage(stdout);
            return 0;
        }
        if (strcmp(argv[i], "--version") == 0) {
            printf("scanparsed %s (protocol %d)\n", SP_SCANPARSE_VERSION, SP_PROTO_VERSION);
            return 0;
        }
        if (strcmp(argv[i], "--config") == 0 && i + 1 < argc)
            config_path = argv[++i];
        else if (strncmp(argv[i], "--config=", 9) == 0)
            config_path = argv[i] + 9;
    }
    if (config_path && sp_config_load(config_path, &cfg, &err)) {
        fprintf(stderr, "scanparsed: %s\n", err.msg);
        return 2;
    }
    int flag_endpoints = 0, flag_connects = 0;
    for (int i = 1; i < argc; i++) {
        const char *a = argv[i];
        if (strcmp(a, "--check") == 0) {
            check = 1;
            continue;
        }
        /* --insecure alone says true (the one boolean flag that reads as a switch) */
        if (strcmp(a, "--insecure") == 0 && (i + 1 >= argc || strncmp(argv[i + 1], "--", 2) == 0)) {
            cfg.insecure = 1;
            continue;
        }
        if (strncmp(a, "--", 2) != 0) {
            fprintf(stderr, "scanparsed: unexpected argument \"%s\" (see --help)\n", a);
            return 2;
        }
        char key[64];
        const char *value;
        const char *eq = strchr(a, '=');
        size_t klen = eq ? (size_t)(eq - a - 2) : strlen(a + 2);
        if (klen == 0 || klen >= sizeof key) {
            fprintf(stderr, "scanparsed: bad flag \"%s\" (see --help)\n", a);
            return 2;
        }
        memcpy(key, a + 2, klen);
        key[klen] = '\0';
        if (eq) {
            value = eq + 1;
        } else if (i + 1 < argc) {
            value = argv[++i];
        } else {
            fprintf(stderr, "scanparsed: %s needs a value (see --help)\n", a);
            return 2;
        }
        for (char *p = key; *p; p++)
            if (*p == '-')
                *p = '_';
        if (strcmp(key, "config") == 0)
            continue;
        if (strcmp(key, "endpoint") == 0 && !flag_endpoints++)
            cfg.n_endpoints = 0;
        if (strcmp(key, "connect") == 0 && !flag_connects++)
            cfg.n_connects = 0;
        char where[80];
        snprintf(where, sizeof where, "--%.60s", a + 2);
        if (eq)
            where[2 + klen] = '\0';
        if (sp_config_set(&cfg, key, value, where, &err)) {
            fprintf(stderr, "scanparsed: %s (see --help)\n", err.msg);
            return 2;
        }
    }
    /* A daemon behind brokers binds nothing unless told to. */
    if (cfg.n_connects > 0 && cfg.endpoints_default)
        cfg.n_endpoints = 0;
    if (cfg.n_endpoints == 0 && cfg.n_connects == 0) {
        fprintf(stderr, "scanparsed: no endpoint to bind or connect to\n");
        return 2;
    }
    if (sp_config_validate(&cfg, &err)) {
        fprintf(stderr, "scanparsed: %s\n", err.msg);
        return 2;
    }
    sp_log_init(cfg.log_level);
    if (check) {
        sp_modelset *m;
        if (sp_modelset_load(cfg.models, cfg.collection, 1, &m, &err)) {
            fprintf(stderr, "scanparsed: cannot load models: %s\n", err.msg);
            return 1;
        }
        sp_config_print(&cfg, print_line, stdout);
        printf("# models: %d templates, %d families, %d files, %s\n", m->catalogue->n_templates,
               m->catalogue->n_families, m->n_files, m->version);
        sp_modelset_unref(&m);
        return 0;
    }
    return sp_server_run(&cfg);
}
