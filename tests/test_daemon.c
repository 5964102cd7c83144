/* The daemon end to end (issue 6): each test starts the real build/daemon/scanparsed (the
 * build folder is the one this runner lives in, so the ASan runner starts the ASan daemon)
 * on a free loopback tcp port or an ipc path in a fresh mkdtemp folder, talks to it with
 * the client library (proto/client.h: the code build/client/scanparse runs) or, for the
 * exit codes, with the client binary itself, and stops it. Nothing waits on a guess: the
 * daemon's readiness, reloads and stopping come over a NOTIFY_SOCKET the test owns (the
 * daemon's sd_notify, as systemd would see it), job states come from `status`, and every
 * reply is awaited with a timeout that is only a failure bound. Jobs that must stay in
 * flight while the test acts are "holders": fits of ~70 s of work, canceled once the test
 * is done with them. The daemon's log is printed when a test fails. */
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <cJSON.h>

#include "client.h"
#include "fileio.h"
#include "meshio.h"
#include "pipeline.h"
#include "pointio.h"
#include "fit.h"
#include "label.h"
#include "proto.h"
#include "synth.h"
#include "template.h"
#include "test.h"

extern char **environ;

#define WAIT_MS 60000 /* a failure bound for any one reply or event (ASan runs are slow) */

/* ------------------------------------------------------------------ binaries and files */

/* The build folder: the runner is BUILD/tests/run_tests. */
static int build_dir(char *out, size_t cap)
{
    char exe[PATH_MAX];
    ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
    if (n <= 0)
        return -1;
    exe[n] = '\0';
    for (int i = 0; i < 2; i++) {
        char *slash = strrchr(exe, '/');
        if (!slash)
            return -1;
        *slash = '\0';
    }
    snprintf(out, cap, "%s", exe);
    return 0;
}

static int binary(const char *rel, char *out, size_t cap)
{
    char dir[PATH_MAX];
    if (build_dir(dir, sizeof dir))
        return -1;
    snprintf(out, cap, "%.3000s/%s", dir, rel);
    if (access(out, X_OK)) {
        printf("    skip: %s is not built (make builds it; make test-asan builds the ASan one)\n",
               out);
        return -1;
    }
    return 0;
}

static void rm_tree(const char *path)
{
    DIR *d = opendir(path);
    if (d) {
        struct dirent *e;
        while ((e = readdir(d))) {
            if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, ".."))
                continue;
            char sub[PATH_MAX];
            snprintf(sub, sizeof sub, "%.2000s/%.1000s", path, e->d_name);
            rm_tree(sub);
        }
        closedir(d);
        rmdir(path);
    } else {
        unlink(path);
    }
}

static int copy_file(const char *from, const char *to)
{
    FILE *in = fopen(from, "rb"), *out = in ? fopen(to, "wb") : NULL;
    int rc = in && out ? 0 : -1;
    char buf[8192];
    size_t n;
    while (!rc && (n = fread(buf, 1, sizeof buf, in)) > 0)
        if (fwrite(buf, 1, n, out) != n)
            rc = -1;
    if (in)
        fclose(in);
    if (out && fclose(out))
        rc = -1;
    return rc;
}

/* A copy of models/templates that a test may change. */
static int copy_models(const char *to)
{
    if (mkdir(to, 0700))
        return -1;
    DIR *d = opendir("models/templates");
    if (!d)
        return -1;
    struct dirent *e;
    int rc = 0;
    while (!rc && (e = readdir(d))) {
        if (e->d_name[0] == '.')
            continue;
        char a[PATH_MAX], b[PATH_MAX];
        snprintf(a, sizeof a, "models/templates/%.1000s", e->d_name);
        snprintf(b, sizeof b, "%.2000s/%.1000s", to, e->d_name);
        rc = copy_file(a, b);
    }
    closedir(d);
    return rc;
}

static int write_text(const char *path, const char *text, const char *mode)
{
    FILE *f = fopen(path, mode);
    if (!f)
        return -1;
    int rc = fputs(text, f) < 0;
    return fclose(f) || rc ? -1 : 0;
}

static long long now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

static void sleep_ms(int ms)
{
    struct timespec ts = {0, (long)ms * 1000000L};
    nanosleep(&ts, NULL);
}

/* A port nobody listens on now: the kernel's pick for port 0. */
static int free_port(void)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in a = {.sin_family = AF_INET, .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
    socklen_t len = sizeof a;
    int port = -1;
    if (fd >= 0 && bind(fd, (struct sockaddr *)&a, sizeof a) == 0 &&
        getsockname(fd, (struct sockaddr *)&a, &len) == 0)
        port = ntohs(a.sin_port);
    if (fd >= 0)
        close(fd);
    return port;
}

/* ------------------------------------------------------------------ the daemon process */

typedef struct {
    pid_t pid;
    int exited, status;
    char dir[64];
    char endpoint[PATH_MAX];
    char log[PATH_MAX];
    char models[PATH_MAX];
    int notify_fd;
    char notes[16384];      /* every sd_notify datagram received, in order */
    size_t notes_len, notes_read;
} daemon_t;

static void print_log(const daemon_t *d)
{
    FILE *f = fopen(d->log, "r");
    if (!f)
        return;
    printf("    --- daemon log (%s):\n", d->log);
    char line[1024];
    int n = 0;
    while (fgets(line, sizeof line, f) && n++ < 200)
        printf("    | %s", line);
    fclose(f);
}

static int log_has(const daemon_t *d, const char *text)
{
    FILE *f = fopen(d->log, "r");
    char line[1024];
    int found = 0;
    while (f && !found && fgets(line, sizeof line, f))
        found = strstr(line, text) != NULL;
    if (f)
        fclose(f);
    return found;
}

/* Reads any datagrams waiting (or waits up to ms for one). */
static void drain_notify(daemon_t *d, int ms)
{
    struct pollfd p = {.fd = d->notify_fd, .events = POLLIN};
    while (poll(&p, 1, ms) > 0) {
        char buf[2048];
        ssize_t n = recv(d->notify_fd, buf, sizeof buf - 1, 0);
        if (n <= 0)
            break;
        buf[n] = '\0';
        size_t room = sizeof d->notes - d->notes_len - 2;
        size_t k = (size_t)n < room ? (size_t)n : room;
        memcpy(d->notes + d->notes_len, buf, k);
        d->notes_len += k;
        d->notes[d->notes_len++] = '\n';
        d->notes[d->notes_len] = '\0';
        ms = 0;
    }
}

static int child_gone(daemon_t *d)
{
    if (d->exited)
        return 1;
    int st;
    if (waitpid(d->pid, &st, WNOHANG) == d->pid) {
        d->exited = 1;
        d->status = st;
        return 1;
    }
    return 0;
}

/* Waits until a notify line `what` arrives after those already consumed. */
static int wait_notify(daemon_t *d, const char *what, int timeout_ms)
{
    long long end = now_ms() + timeout_ms;
    for (;;) {
        char *hit = strstr(d->notes + d->notes_read, what);
        if (hit) {
            d->notes_read = (size_t)(hit - d->notes) + strlen(what);
            return 0;
        }
        long long left = end - now_ms();
        if (left <= 0 || child_gone(d))
            return -1;
        drain_notify(d, left > 100 ? 100 : (int)left);
    }
}

/* The test folder's notify socket, where the child's sd_notify lines arrive. */
static int open_notify(daemon_t *d, char *path, size_t cap)
{
    snprintf(path, cap, "%.60s/notify", d->dir);
    d->notify_fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    struct sockaddr_un sa = {.sun_family = AF_UNIX};
    snprintf(sa.sun_path, sizeof sa.sun_path, "%.100s", path);
    if (d->notify_fd < 0 || bind(d->notify_fd, (struct sockaddr *)&sa, sizeof sa))
        return -1;
    return 0;
}

/* The test's environment with NOTIFY_SOCKET pointing at path (buf holds that entry);
 * the array is the caller's to free, its strings are not. */
static char **child_env(const char *notify_path, char *buf, size_t cap)
{
    snprintf(buf, cap, "NOTIFY_SOCKET=%s", notify_path);
    int n_env = 0;
    while (environ[n_env])
        n_env++;
    char **envp = calloc((size_t)n_env + 2, sizeof *envp);
    if (!envp)
        return NULL;
    int k = 0;
    for (int i = 0; i < n_env; i++)
        if (strncmp(environ[i], "NOTIFY_SOCKET=", 14) && strncmp(environ[i], "JOURNAL_STREAM=", 15))
            envp[k++] = environ[i];
    envp[k++] = buf;
    return envp;
}

/* Starts exe with argv and envp, its stdout and stderr going to d->log. Everything the
 * child needs is built before: after fork it only dups and execs. */
static pid_t spawn(daemon_t *d, const char *exe, const char *const *argv, char **envp)
{
    int logfd = open(d->log, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
    fflush(stdout);
    pid_t pid = fork();
    if (pid == 0) {
        dup2(logfd, 2);
        dup2(logfd, 1);
        execve(exe, (char *const *)argv, envp);
        _exit(127);
    }
    close(logfd);
    return pid;
}

/* Starts the daemon with the given extra flags (NULL-terminated); ipc picks an ipc
 * endpoint in the test folder instead of tcp. Returns 0 once it said READY=1. */
static int daemon_start(daemon_t *d, int ipc, const char *models, const char *const *extra)
{
    memset(d, 0, sizeof *d);
    d->notify_fd = -1;
    char exe[PATH_MAX];
    if (binary("daemon/scanparsed", exe, sizeof exe))
        return 1; /* skipped, not failed */
    snprintf(d->dir, sizeof d->dir, "/tmp/sp-daemon-XXXXXX");
    if (!mkdtemp(d->dir))
        return -1;
    snprintf(d->log, sizeof d->log, "%s/daemon.log", d->dir);
    if (ipc)
        snprintf(d->endpoint, sizeof d->endpoint, "ipc://%s/scanparsed.sock", d->dir);
    else
        snprintf(d->endpoint, sizeof d->endpoint, "tcp://127.0.0.1:%d", free_port());
    if (models && strncmp(models, "path:", 5) == 0) {
        snprintf(d->models, sizeof d->models, "%s", models + 5); /* served as it is */
    } else if (models) {
        snprintf(d->models, sizeof d->models, "%s/models", d->dir);
        if (copy_models(d->models))
            return -1;
    } else {
        snprintf(d->models, sizeof d->models, "models/templates");
    }
    char notify_path[PATH_MAX];
    if (open_notify(d, notify_path, sizeof notify_path))
        return -1;

    /* Everything the child needs is built here: after fork it only dups and execs. */
    const char *argv[64];
    int a = 0;
    argv[a++] = exe;
    argv[a++] = "--endpoint";
    argv[a++] = d->endpoint;
    argv[a++] = "--models";
    argv[a++] = d->models;
    argv[a++] = "--log-level";
    argv[a++] = "debug";
    argv[a++] = "--linger-ms";
    argv[a++] = "5000";
    /* SP_TEST_DAEMON_FLAGS: flags every test daemon gets before the test's own (make
     * test-tsan gives --omp-threads 1: libgomp's thread team is invisible to TSan) */
    char env_flags[256] = "";
    const char *ef = getenv("SP_TEST_DAEMON_FLAGS");
    snprintf(env_flags, sizeof env_flags, "%s", ef ? ef : "");
    for (char *save = NULL, *tok = strtok_r(env_flags, " ", &save); tok && a < 40;
         tok = strtok_r(NULL, " ", &save))
        argv[a++] = tok;
    for (int i = 0; extra && extra[i] && a < 62; i++)
        argv[a++] = extra[i];
    argv[a] = NULL;
    char notify_env[PATH_MAX + 16];
    char **envp = child_env(notify_path, notify_env, sizeof notify_env);
    if (!envp)
        return -1;
    /* The port was free when chosen; should another process take it before the daemon
     * binds, the daemon says so and exits, and a new port is tried. */
    for (int attempt = 0; attempt < 5; attempt++) {
        if (attempt && !ipc)
            snprintf(d->endpoint, sizeof d->endpoint, "tcp://127.0.0.1:%d", free_port());
        pid_t pid = spawn(d, exe, argv, envp);
        if (pid < 0)
            break;
        d->pid = pid;
        d->exited = 0;
        if (wait_notify(d, "READY=1", WAIT_MS) == 0) {
            free(envp);
            return 0;
        }
        if (!child_gone(d) || !log_has(d, "cannot bind"))
            break;
    }
    free(envp);
    printf("    the daemon did not become ready\n");
    print_log(d);
    return -1;
}

/* Waits for the daemon to exit by itself; SIGKILL after timeout_ms. */
static int daemon_wait_exit(daemon_t *d, int timeout_ms)
{
    long long end = now_ms() + timeout_ms;
    while (!child_gone(d)) {
        if (now_ms() > end) {
            kill(d->pid, SIGKILL);
            waitpid(d->pid, &d->status, 0);
            d->exited = 1;
            return -1;
        }
        sleep_ms(10);
    }
    return 0;
}

/* SIGTERM, then the exit status (0 expected). */
static int daemon_stop(daemon_t *d)
{
    if (!d->pid || d->exited)
        return d->exited && WIFEXITED(d->status) ? WEXITSTATUS(d->status) : -1;
    kill(d->pid, SIGTERM);
    if (daemon_wait_exit(d, WAIT_MS))
        return -1;
    return WIFEXITED(d->status) ? WEXITSTATUS(d->status) : 128 + WTERMSIG(d->status);
}

/* Kills what is left and removes the folder; prints the log when the test failed. */
static void daemon_cleanup(daemon_t *d, int failed)
{
    if (d->pid && !d->exited) {
        kill(d->pid, SIGKILL);
        waitpid(d->pid, &d->status, 0);
        d->exited = 1;
    }
    if (failed)
        print_log(d);
    if (d->notify_fd >= 0)
        close(d->notify_fd);
    if (d->dir[0])
        rm_tree(d->dir);
}

/* ------------------------------------------------------------------ requests */

static float *chair_scan(size_t k, uint64_t seed, size_t *n, const sp_template **out_t,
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

typedef struct {
    float *xyz;
    size_t n;
    sp_catalogue cat;
} scan_t;

static int scan_make(scan_t *s, size_t k)
{
    s->xyz = chair_scan(k, 5, &s->n, NULL, &s->cat);
    return s->xyz ? 0 : -1;
}

static void scan_free(scan_t *s)
{
    free(s->xyz);
    sp_catalogue_clear(&s->cat);
}

/* A fit request; holder makes it ~70 s of work (canceled by the test when done with it). */
static void fit_request(sp_proto_request *r, const char *job, const scan_t *s, int holder)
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

static int encode(const sp_proto_request *r, sp_proto_msg *m)
{
    sp_proto_error e = {0};
    int rc = sp_proto_encode_request(r, m, &e);
    if (rc)
        printf("    encode: %s\n", e.msg);
    return rc;
}

/* Sends an encoded request without waiting. */
static int send_req(sp_client *c, const sp_proto_request *r)
{
    sp_proto_msg m = {0};
    if (encode(r, &m))
        return -1;
    sp_proto_error e = {0};
    int rc = sp_client_send(c, m.f, m.n, 0, &e);
    sp_proto_msg_clear(&m);
    return rc;
}

/* Receives the next reply on c (any job), decoded. */
static int recv_reply(sp_client *c, sp_proto_reply *r, sp_proto_msg *raw)
{
    sp_proto_msg m = {0};
    sp_proto_error e = {0};
    sp_proto_reply_init(r);
    int rc = sp_client_recv(c, WAIT_MS, &m, &e);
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

/* The reply to a given job id, from the next replies on c; others are kept in order in
 * *stash (up to 8) so a test may look at them after. */
typedef struct {
    int n;
    sp_proto_reply *r[8];
} stash_t;

static sp_proto_reply *take_stashed(stash_t *st, const char *job)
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

static sp_proto_reply *await(sp_client *c, stash_t *st, const char *job)
{
    sp_proto_reply *r = st ? take_stashed(st, job) : NULL;
    while (!r) {
        r = malloc(sizeof *r);
        if (recv_reply(c, r, NULL)) {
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

static void reply_free(sp_proto_reply *r)
{
    if (r) {
        sp_proto_reply_clear(r);
        free(r);
    }
}

static void stash_free(stash_t *st)
{
    while (st->n)
        reply_free(st->r[--st->n]);
}

/* One request, its reply (on a fresh job id per call site). */
static sp_proto_reply *ask(sp_client *c, const sp_proto_request *r)
{
    if (send_req(c, r))
        return NULL;
    return await(c, NULL, r->job);
}

static sp_proto_reply *ask_simple(sp_client *c, int type, const char *job, const char *target)
{
    sp_proto_request r;
    sp_proto_request_init(&r, type, job);
    if (target)
        snprintf(r.target, sizeof r.target, "%s", target);
    return ask(c, &r);
}

static int expect_error(sp_proto_reply *r, int code, const char *job, int line)
{
    int ok = r && r->type == SP_PROTO_T_ERROR && r->code == code && (!job || !strcmp(r->job, job));
    if (!ok)
        sp_test_failf(__FILE__, line, "expected error %s for job %s, got %s %s (%s)",
                      sp_proto_code_name(code), job ? job : "(null)",
                      r ? sp_proto_type_name(r->type) : "no reply",
                      r && r->type == SP_PROTO_T_ERROR ? sp_proto_code_name(r->code) : "",
                      r ? r->message : "");
    reply_free(r);
    return ok;
}

#define EXPECT_ERROR(r, code, job) expect_error((r), (code), (job), __LINE__)

static int expect_ok(sp_proto_reply *r, int type, int line)
{
    int ok = r && r->type == type;
    if (!ok)
        sp_test_failf(__FILE__, line, "expected a %s reply, got %s %s: %s",
                      sp_proto_type_name(type), r ? sp_proto_type_name(r->type) : "no reply",
                      r && r->type == SP_PROTO_T_ERROR ? sp_proto_code_name(r->code) : "",
                      r ? r->message : "");
    return ok;
}

#define EXPECT_OK(r, type) expect_ok((r), (type), __LINE__)

/* Sends a cancel and returns its reply; replies to other jobs that come first are kept. */
static sp_proto_reply *cancel_job(sp_client *c, stash_t *st, const char *id, const char *target)
{
    sp_proto_request r;
    sp_proto_request_init(&r, SP_PROTO_T_CANCEL, id);
    snprintf(r.target, sizeof r.target, "%s", target);
    if (send_req(c, &r))
        return NULL;
    return await(c, st, id);
}

static sp_proto_reply *status(sp_client *c)
{
    static unsigned long counter;
    char job[32];
    snprintf(job, sizeof job, "status-%lu", ++counter);
    return ask_simple(c, SP_PROTO_T_STATUS, job, NULL);
}

/* Polls status until queued and running are as given (a condition, not a delay). */
static int wait_queue(sp_client *c, int queued, int running)
{
    long long end = now_ms() + WAIT_MS;
    int q = -1, rn = -1;
    while (now_ms() < end) {
        sp_proto_reply *s = status(c);
        if (!s || s->type != SP_PROTO_T_STATUS) {
            reply_free(s);
            return -1;
        }
        q = s->status.queued;
        rn = s->status.running;
        reply_free(s);
        if (q == queued && rn == running)
            return 0;
        sleep_ms(5);
    }
    printf("    queue stayed at %d queued, %d running (waited for %d, %d)\n", q, rn, queued,
           running);
    return -1;
}

static sp_client *connect_to(const daemon_t *d)
{
    sp_proto_error e = {0};
    sp_client *c = sp_client_new(d->endpoint, &e);
    if (!c)
        printf("    client: %s\n", e.msg);
    return c;
}

static int ping_ok(sp_client *c)
{
    static unsigned long counter;
    char job[32];
    snprintf(job, sizeof job, "ping-%lu", ++counter);
    sp_proto_reply *r = ask_simple(c, SP_PROTO_T_PING, job, NULL);
    int ok = r && r->type == SP_PROTO_T_PING && !strcmp(r->ping.server, "scanparsed");
    reply_free(r);
    return ok;
}

/* ------------------------------------------------------------------ the tests */

TEST(daemon_tcp_fit_matches_the_library_call_and_retries_come_from_the_cache)
{
    daemon_t d;
    scan_t s = {0};
    sp_client *c = NULL;
    int before = 0;
    const char *extra[] = {"--workers", "2", NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    REQUIRE(scan_make(&s, 800) == 0);
    c = connect_to(&d);
    if (!c)
        goto out;
    CHECK(ping_ok(c));

    sp_proto_reply *st = status(c);
    if (EXPECT_OK(st, SP_PROTO_T_STATUS)) {
        CHECK_INT(st->status.workers, 2);
        CHECK_INT(st->status.models_generation, 1);
        CHECK(strncmp(st->status.models_version, "fnv1a64:", 8) == 0);
        CHECK_INT(st->status.models_templates, 22);
        CHECK_INT(st->status.draining, 0);
        CHECK_INT(st->status.n_capabilities, 4); /* ping status cancel fit; no parse yet */
        CHECK_INT(st->status.has_last_reload, 0);
    }
    reply_free(st);

    /* The daemon's fit against the library's, same scan and options: bit for bit. */
    sp_proto_request req;
    fit_request(&req, "round-trip-1", &s, 0);
    req.fit.starts = 2;
    req.fit.seed = 11;
    req.fit.max_evals = 0;
    sp_proto_msg sent = {0}, first = {0};
    REQUIRE(encode(&req, &sent) == 0);
    sp_proto_error e = {0};
    sp_proto_reply *r = malloc(sizeof *r);
    sp_client_options o = {.timeout_ms = WAIT_MS, .retries = 0, .busy_retries = 0};
    CHECK_INT(sp_client_call(c, &sent, req.job, &o, r, &first, NULL, &e), 0);
    if (EXPECT_OK(r, SP_PROTO_T_FIT)) {
        const sp_template *t = sp_catalogue_template(&s.cat, "chair_four_legs");
        sp_fit_options fo;
        sp_fit_options_default(&fo);
        fo.seed = 11;
        fo.starts = 2;
        sp_fit_result lib;
        sp_error err = {0};
        REQUIRE(sp_fit(t, s.xyz, s.n, &fo, &lib, &err) == 0);
        const sp_proto_fit_reply *f = &r->fit;
        CHECK_INT(f->n_points, s.n);
        CHECK(strcmp(f->template_name, "chair_four_legs") == 0);
        CHECK_INT(f->n_boxes, t->n_nodes);
        CHECK(f->energy.total == lib.terms.total);
        CHECK(f->energy.proj == lib.terms.proj);
        CHECK_INT(f->evaluations, lib.evaluations);
        CHECK_INT(f->n_params, t->n_params);
        for (int i = 0; i < t->n_params; i++)
            CHECK(f->params[i] == lib.params[i]);
        for (int b = 0; b < t->n_nodes; b++) {
            CHECK(memcmp(f->boxes[b].centre, lib.boxes[b].c, 12) == 0);
            CHECK(memcmp(f->boxes[b].size, lib.boxes[b].s, 12) == 0);
            CHECK(strcmp(f->boxes[b].node, t->nodes[b].name) == 0);
        }
        int ids[SP_TEMPLATE_MAX_NODES], *near = malloc(s.n * sizeof *near);
        for (int b = 0; b < t->n_nodes; b++)
            ids[b] = b;
        sp_label_by_boxes(lib.boxes, ids, t->n_nodes, s.xyz, s.n, near);
        int same = 1;
        for (size_t i = 0; i < s.n; i++) {
            same &= f->point_boxes[i] == near[i];
            same &= strcmp(f->labels[f->point_labels[i]], t->nodes[near[i]].label) == 0;
        }
        CHECK(same);
        free(near);
        CHECK_INT(f->models.generation, 1);
    }
    reply_free(r);

    /* A retry (same routing id, same bytes) is answered from the cache, byte for byte. */
    st = status(c);
    if (EXPECT_OK(st, SP_PROTO_T_STATUS))
        before = (int)st->status.accepted;
    reply_free(st);
    REQUIRE(sp_client_reconnect(c, &e) == 0); /* as a Lazy Pirate retry does */
    sp_proto_msg again = {0};
    r = malloc(sizeof *r);
    CHECK_INT(sp_client_call(c, &sent, req.job, &o, r, &again, NULL, &e), 0);
    EXPECT_OK(r, SP_PROTO_T_FIT);
    reply_free(r);
    CHECK_INT(again.n, first.n);
    for (int i = 0; i < again.n && i < first.n; i++)
        CHECK(again.f[i].size == first.f[i].size &&
              memcmp(again.f[i].data, first.f[i].data, first.f[i].size) == 0);
    st = status(c);
    if (EXPECT_OK(st, SP_PROTO_T_STATUS)) {
        CHECK_INT(st->status.accepted, before); /* not computed twice */
        CHECK_INT(st->status.cached, 1);
        CHECK_INT(st->status.done, 1);
        CHECK_INT(st->status.latency_count, 1);
        CHECK(st->status.p50_ms > 0);
        CHECK_INT(st->status.cache_entries, 1);
    }
    reply_free(st);
    /* The same id for a different request is refused. */
    req.fit.seed = 12;
    EXPECT_ERROR(ask(c, &req), SP_PROTO_JOB_ID_REUSED, "round-trip-1");
    sp_proto_msg_clear(&sent);
    sp_proto_msg_clear(&first);
    sp_proto_msg_clear(&again);
    CHECK_INT(daemon_stop(&d), 0);
    drain_notify(&d, 0);
    CHECK(strstr(d.notes, "STOPPING=1") != NULL);
out:
    sp_client_destroy(&c);
    scan_free(&s);
    daemon_cleanup(&d, 0);
}

TEST(daemon_ipc_endpoint_serves_ping_status_and_fit)
{
    daemon_t d;
    scan_t s = {0};
    const char *extra[] = {"--workers", "1", NULL};
    int rc = daemon_start(&d, 1, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    CHECK(strncmp(d.endpoint, "ipc://", 6) == 0);
    sp_client *c = connect_to(&d);
    REQUIRE(c);
    REQUIRE(scan_make(&s, 300) == 0);
    CHECK(ping_ok(c));
    sp_proto_request req;
    fit_request(&req, "ipc-fit", &s, 0);
    sp_proto_reply *r = ask(c, &req);
    if (EXPECT_OK(r, SP_PROTO_T_FIT))
        CHECK(r->fit.energy.total > 0);
    reply_free(r);
    reply_free(status(c));
    CHECK_INT(daemon_stop(&d), 0);
    sp_client_destroy(&c);
    scan_free(&s);
    daemon_cleanup(&d, 0);
}

/* Sends raw frames (n of them, frames[i] of sizes[i]); returns the reply. */
static sp_proto_reply *ask_raw(sp_client *c, const void *const *data, const size_t *sizes, int n,
                               int raw_envelope)
{
    sp_proto_frame f[16];
    for (int i = 0; i < n; i++)
        f[i] = (sp_proto_frame){(void *)data[i], sizes[i]};
    sp_proto_error e = {0};
    if (sp_client_send(c, f, n, raw_envelope, &e))
        return NULL;
    sp_proto_reply *r = malloc(sizeof *r);
    if (recv_reply(c, r, NULL)) {
        free(r);
        return NULL;
    }
    return r;
}

static sp_proto_reply *ask_text(sp_client *c, const char *header, const void *payload,
                                size_t size, int n_payload)
{
    const void *data[12] = {header};
    size_t sizes[12] = {strlen(header)};
    for (int i = 0; i < n_payload; i++) {
        data[1 + i] = payload;
        sizes[1 + i] = size;
    }
    return ask_raw(c, data, sizes, 1 + n_payload, 0);
}

TEST(daemon_answers_every_kind_of_bad_request_with_its_code_and_keeps_serving)
{
    daemon_t d;
    scan_t s = {0};
    const char *extra[] = {"--workers", "1", "--queue-length", "4", "--max-points", "1000",
                           "--max-message-bytes", "64K", "--max-jobs-per-peer", "2", NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = connect_to(&d), *c2 = connect_to(&d);
    REQUIRE(c && c2);
    REQUIRE(scan_make(&s, 900) == 0);
    REQUIRE(s.n <= 1000);
    int kinds = 0;
    char h[512];
    size_t bytes = 12 * s.n;
#define FIT_HEADER(job, extra_fields)                                                      \
    (snprintf(h, sizeof h, "{\"v\":1,\"type\":\"fit\",\"job\":\"%s\",\"template\":"          \
              "\"chair_four_legs\",\"points\":%zu%s}", job, s.n, extra_fields), h)
#define BAD(reply, code, job)                           \
    do {                                                \
        kinds += EXPECT_ERROR((reply), (code), (job));  \
        CHECK(ping_ok(c));                              \
    } while (0)

    BAD(ask_text(c, "this is not json", NULL, 0, 0), SP_PROTO_MALFORMED, "");
    BAD(ask_text(c, "{\"v\":2,\"type\":\"ping\",\"job\":\"b-version\"}", NULL, 0, 0),
        SP_PROTO_BAD_VERSION, "b-version");
    BAD(ask_text(c, "{\"v\":1,\"type\":\"teleport\",\"job\":\"b-type\"}", NULL, 0, 0),
        SP_PROTO_UNKNOWN_TYPE, "b-type");
    BAD(ask_text(c, "{\"v\":1,\"type\":\"fit\",\"job\":\"b-missing\",\"points\":9}", NULL, 0, 0),
        SP_PROTO_MISSING_FIELD, "b-missing");
    BAD(ask_text(c, FIT_HEADER("b-unknown", ",\"colour\":\"red\""), s.xyz, bytes, 1),
        SP_PROTO_UNKNOWN_FIELD, "b-unknown");
    BAD(ask_text(c, FIT_HEADER("b-field", ",\"options\":{\"starts\":0}"), s.xyz, bytes, 1),
        SP_PROTO_BAD_FIELD, "b-field");
    BAD(ask_text(c, FIT_HEADER("b-size", ""), s.xyz, bytes - 12, 1), SP_PROTO_SIZE_MISMATCH,
        "b-size");
    float *nan_pts = malloc(bytes);
    memcpy(nan_pts, s.xyz, bytes);
    nan_pts[3 * 17 + 1] = NAN;
    BAD(ask_text(c, FIT_HEADER("b-nan", ""), nan_pts, bytes, 1), SP_PROTO_BAD_POINTS, "b-nan");
    free(nan_pts);
    BAD(ask_text(c, "{\"v\":1,\"type\":\"fit\",\"job\":\"b-zero\",\"template\":\"chair_arms\","
                    "\"points\":0}", "", 0, 1), SP_PROTO_TOO_FEW_POINTS, "b-zero");
    float *many = calloc(3 * 1001, sizeof *many);
    BAD(ask_text(c, "{\"v\":1,\"type\":\"fit\",\"job\":\"b-many\",\"template\":\"chair_arms\","
                    "\"points\":1001}", many, 12 * 1001, 1), SP_PROTO_TOO_MANY_POINTS, "b-many");
    free(many);
    size_t big = 80 * 1024;
    char *huge = calloc(1, big);
    BAD(ask_text(c, "{\"v\":1,\"type\":\"fit\",\"job\":\"b-large\",\"template\":\"chair_arms\","
                    "\"points\":6826}", huge, big, 1), SP_PROTO_TOO_LARGE, "b-large");
    free(huge);
    BAD(ask_text(c, FIT_HEADER("b-extra", ""), s.xyz, bytes, 2), SP_PROTO_BAD_FRAMES, "b-extra");
    BAD(ask_text(c, FIT_HEADER("b-noframe", ""), NULL, 0, 0), SP_PROTO_BAD_FRAMES, "b-noframe");
    BAD(ask_text(c, "{\"v\":1,\"type\":\"ping\",\"job\":\"b-frames9\"}", "x", 1, 9),
        SP_PROTO_BAD_FRAMES, "b-frames9");
    {   /* a binary frame where the header should be: the points first */
        const void *data[2] = {s.xyz, FIT_HEADER("b-binary", "")};
        size_t sizes[2] = {bytes, strlen(h)};
        BAD(ask_raw(c, data, sizes, 2, 0), SP_PROTO_MALFORMED, "");
    }
    {   /* an envelope with no header at all */
        const void *data[1] = {""};
        size_t sizes[1] = {0};
        BAD(ask_raw(c, data, sizes, 1, 0), SP_PROTO_MALFORMED, "");
    }
    {   /* between the bad ones, a good one is served */
        sp_proto_reply *good = ask_text(c, FIT_HEADER("b-good", ",\"options\":{\"starts\":1}"),
                                        s.xyz, bytes, 1);
        EXPECT_OK(good, SP_PROTO_T_FIT);
        reply_free(good);
    }
    BAD(ask_text(c, "{\"v\":1,\"type\":\"fit\",\"job\":\"b-tmpl\",\"template\":\"chair_rocking\","
                    "\"points\":9}", s.xyz, 108, 1), SP_PROTO_UNKNOWN_TEMPLATE, "b-tmpl");
    snprintf(h, sizeof h, "{\"v\":1,\"type\":\"parse\",\"job\":\"b-family\",\"points\":%zu,"
             "\"family\":\"spaceship\"}", s.n);
    BAD(ask_text(c, h, s.xyz, bytes, 1), SP_PROTO_UNKNOWN_FAMILY, "b-family");
    snprintf(h, sizeof h, "{\"v\":1,\"type\":\"parse\",\"job\":\"b-parse\",\"points\":%zu,"
             "\"family\":\"chair\"}", s.n);
    BAD(ask_text(c, h, s.xyz, bytes, 1), SP_PROTO_UNAVAILABLE, "b-parse");

    /* While a holder runs: the same id again, then the per-peer limit. */
    sp_proto_request hold, hold2, third, dup;
    fit_request(&hold, "b-holder", &s, 1);
    fit_request(&hold2, "b-holder-2", &s, 1);
    fit_request(&third, "b-third", &s, 0);
    fit_request(&dup, "b-holder", &s, 0);
    CHECK(send_req(c, &hold) == 0);
    CHECK(wait_queue(c2, 0, 1) == 0);
    BAD(ask(c, &dup), SP_PROTO_JOB_RUNNING, "b-holder");
    CHECK(send_req(c, &hold2) == 0);
    CHECK(wait_queue(c2, 1, 1) == 0);
    BAD(ask(c, &third), SP_PROTO_TOO_MANY_JOBS, "b-third");
    /* ...but another peer is not limited by this one's jobs, and a busy daemon still pings */
    sp_proto_request other;
    fit_request(&other, "b-other-peer", &s, 0);
    CHECK(send_req(c2, &other) == 0);
    stash_t st = {0};
    sp_proto_reply *cr = cancel_job(c, &st, "b-cancel-2", "b-holder-2");
    if (EXPECT_OK(cr, SP_PROTO_T_CANCEL))
        CHECK_INT(cr->cancel.state, SP_PROTO_CANCEL_QUEUED);
    reply_free(cr);
    /* the queued holder's own reply came first (canceled), then the cancel's */
    EXPECT_ERROR(await(c, &st, "b-holder-2"), SP_PROTO_CANCELED, "b-holder-2");
    cr = cancel_job(c, &st, "b-cancel-1", "b-holder");
    if (EXPECT_OK(cr, SP_PROTO_T_CANCEL))
        CHECK_INT(cr->cancel.state, SP_PROTO_CANCEL_RUNNING);
    reply_free(cr);
    EXPECT_ERROR(await(c, &st, "b-holder"), SP_PROTO_CANCELED, "b-holder");
    sp_proto_reply *orr = await(c2, NULL, "b-other-peer");
    EXPECT_OK(orr, SP_PROTO_T_FIT);
    reply_free(orr);
    cr = cancel_job(c, &st, "b-cancel-3", "b-holder");
    if (EXPECT_OK(cr, SP_PROTO_T_CANCEL))
        CHECK_INT(cr->cancel.state, SP_PROTO_CANCEL_NOT_FOUND);
    reply_free(cr);
    stash_free(&st);

    /* A request with no envelope delimiter (a raw DEALER) is answered the same way. */
    {
        const char *hdr = "{\"v\":1,\"type\":\"ping\",\"job\":\"no-delim\"}";
        const void *data[1] = {hdr};
        size_t sizes[1] = {strlen(hdr)};
        sp_proto_reply *pr = ask_raw(c, data, sizes, 1, 1);
        if (EXPECT_OK(pr, SP_PROTO_T_PING))
            CHECK(strcmp(pr->job, "no-delim") == 0);
        reply_free(pr);
    }
    printf("    %d kinds of bad request answered with their codes\n", kinds);
    CHECK(kinds >= 12);
    sp_proto_reply *fin = status(c);
    if (EXPECT_OK(fin, SP_PROTO_T_STATUS)) {
        CHECK_INT(fin->status.canceled, 2);
        CHECK(fin->status.rejected >= 12);
        CHECK_INT(fin->status.failed, 0);
    }
    reply_free(fin);
    CHECK_INT(daemon_stop(&d), 0);
    sp_client_destroy(&c);
    sp_client_destroy(&c2);
    scan_free(&s);
    daemon_cleanup(&d, 0);
#undef BAD
#undef FIT_HEADER
}

TEST(daemon_answers_busy_at_once_when_the_queue_is_full)
{
    daemon_t d;
    scan_t s = {0};
    const char *extra[] = {"--workers", "1", "--queue-length", "1", "--busy-retry-ms", "321", NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = connect_to(&d);
    REQUIRE(c);
    REQUIRE(scan_make(&s, 400) == 0);
    sp_proto_request a, b, x;
    fit_request(&a, "busy-holder", &s, 1);
    fit_request(&b, "busy-queued", &s, 0);
    fit_request(&x, "busy-refused", &s, 0);
    /* In order on one socket: the holder takes the worker, the next fills the queue of
     * one, the third finds it full. The holder runs for a minute, so this is no race. */
    CHECK(send_req(c, &a) == 0);
    CHECK(send_req(c, &b) == 0);
    CHECK(send_req(c, &x) == 0);
    stash_t st = {0};
    sp_proto_reply *r = await(c, &st, "busy-refused");
    if (r && r->type == SP_PROTO_T_ERROR)
        CHECK_INT(r->retry_after_ms, 321);
    EXPECT_ERROR(r, SP_PROTO_BUSY, "busy-refused");
    CHECK_INT(st.n, 0); /* nothing else was answered before it */
    /* The worker takes the holder when its thread next runs: wait for that, not a guess. */
    CHECK(wait_queue(c, 1, 1) == 0);
    sp_proto_reply *sr = status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.queue_capacity, 1);
        CHECK_INT(sr->status.busy, 1);
    }
    reply_free(sr);
    sp_proto_reply *cr = cancel_job(c, &st, "busy-cancel", "busy-holder");
    if (EXPECT_OK(cr, SP_PROTO_T_CANCEL))
        CHECK_INT(cr->cancel.state, SP_PROTO_CANCEL_RUNNING);
    reply_free(cr);
    EXPECT_ERROR(await(c, &st, "busy-holder"), SP_PROTO_CANCELED, "busy-holder");
    r = await(c, &st, "busy-queued");
    EXPECT_OK(r, SP_PROTO_T_FIT);
    reply_free(r);
    stash_free(&st);
    CHECK_INT(daemon_stop(&d), 0);
    sp_client_destroy(&c);
    scan_free(&s);
    daemon_cleanup(&d, 0);
}

TEST(daemon_sighup_with_jobs_in_flight_swaps_models_and_drops_nothing)
{
    daemon_t d;
    scan_t s = {0};
    const char *extra[] = {"--workers", "1", "--queue-length", "4", NULL};
    int rc = daemon_start(&d, 0, "copy", extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = connect_to(&d);
    REQUIRE(c);
    REQUIRE(scan_make(&s, 400) == 0);
    char v1[40] = "";
    sp_proto_reply *sr = status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS))
        snprintf(v1, sizeof v1, "%s", sr->status.models_version);
    reply_free(sr);
    sp_proto_request a, b, x;
    fit_request(&a, "hup-holder", &s, 1);
    fit_request(&b, "hup-queued-1", &s, 0);
    fit_request(&x, "hup-queued-2", &s, 0);
    CHECK(send_req(c, &a) == 0);
    CHECK(send_req(c, &b) == 0);
    CHECK(send_req(c, &x) == 0);
    CHECK(wait_queue(c, 2, 1) == 0);
    /* A new model set: the same templates, one file changed (and so the version). */
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%.3000s/families.json", d.models);
    CHECK(write_text(path, "\n", "a") == 0);
    kill(d.pid, SIGHUP);
    CHECK(wait_notify(&d, "RELOADING=1", WAIT_MS) == 0);
    CHECK(wait_notify(&d, "READY=1", WAIT_MS) == 0);
    sr = status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.models_generation, 2);
        CHECK(strcmp(sr->status.models_version, v1) != 0);
        CHECK_INT(sr->status.has_last_reload, 1);
        CHECK_INT(sr->status.last_reload.ok, 1);
        CHECK_INT(sr->status.running, 1); /* the jobs were in flight through the reload */
        CHECK_INT(sr->status.queued, 2);
    }
    reply_free(sr);
    stash_t st = {0};
    reply_free(cancel_job(c, &st, "hup-cancel", "hup-holder"));
    EXPECT_ERROR(await(c, &st, "hup-holder"), SP_PROTO_CANCELED, "hup-holder");
    /* Jobs admitted before the reload finish on the set they were admitted under. */
    const char *queued[2] = {"hup-queued-1", "hup-queued-2"};
    for (int i = 0; i < 2; i++) {
        sp_proto_reply *r = await(c, &st, queued[i]);
        if (EXPECT_OK(r, SP_PROTO_T_FIT)) {
            CHECK_INT(r->fit.models.generation, 1);
            CHECK(strcmp(r->fit.models.version, v1) == 0);
        }
        reply_free(r);
    }
    sp_proto_request after;
    fit_request(&after, "hup-after", &s, 0);
    CHECK(send_req(c, &after) == 0);
    sp_proto_reply *r = await(c, &st, "hup-after");
    if (EXPECT_OK(r, SP_PROTO_T_FIT))
        CHECK_INT(r->fit.models.generation, 2);
    reply_free(r);
    sr = status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS))
        CHECK_INT(sr->status.failed, 0);
    reply_free(sr);
    stash_free(&st);
    CHECK_INT(daemon_stop(&d), 0);
    sp_client_destroy(&c);
    scan_free(&s);
    daemon_cleanup(&d, 0);
}

TEST(daemon_sighup_with_a_broken_model_dir_keeps_the_old_set_serving)
{
    daemon_t d;
    scan_t s = {0};
    const char *extra[] = {"--workers", "1", NULL};
    int rc = daemon_start(&d, 0, "copy", extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = connect_to(&d);
    REQUIRE(c);
    REQUIRE(scan_make(&s, 300) == 0);
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%.3000s/chair_four_legs.json", d.models);
    CHECK(write_text(path, "{ \"name\": \"chair_four_legs\", broken", "w") == 0);
    kill(d.pid, SIGHUP);
    CHECK(wait_notify(&d, "RELOADING=1", WAIT_MS) == 0);
    CHECK(wait_notify(&d, "READY=1", WAIT_MS) == 0);
    sp_proto_reply *sr = status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.models_generation, 1);
        CHECK_INT(sr->status.has_last_reload, 1);
        CHECK_INT(sr->status.last_reload.ok, 0);
        CHECK(strstr(sr->status.last_reload.error, "chair_four_legs.json") != NULL);
    }
    reply_free(sr);
    /* the broken template still fits: from the old set */
    sp_proto_request req;
    fit_request(&req, "broken-still-fits", &s, 0);
    sp_proto_reply *r = ask(c, &req);
    if (EXPECT_OK(r, SP_PROTO_T_FIT))
        CHECK_INT(r->fit.models.generation, 1);
    reply_free(r);
    /* and once the folder is mended, the next reload takes it */
    char good[PATH_MAX];
    snprintf(good, sizeof good, "models/templates/chair_four_legs.json");
    CHECK(copy_file(good, path) == 0);
    kill(d.pid, SIGHUP);
    CHECK(wait_notify(&d, "RELOADING=1", WAIT_MS) == 0);
    CHECK(wait_notify(&d, "READY=1", WAIT_MS) == 0);
    sr = status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.models_generation, 2);
        CHECK_INT(sr->status.last_reload.ok, 1);
    }
    reply_free(sr);
    CHECK_INT(daemon_stop(&d), 0);
    FILE *f = fopen(d.log, "r");
    char line[1024];
    int logged = 0;
    while (f && fgets(line, sizeof line, f))
        logged |= strstr(line, "reload of") && strstr(line, "failed") &&
                  strstr(line, "chair_four_legs.json");
    if (f)
        fclose(f);
    CHECK(logged);
    sp_client_destroy(&c);
    scan_free(&s);
    daemon_cleanup(&d, 0);
}

TEST(daemon_sigterm_with_jobs_in_flight_answers_them_all_and_exits_0)
{
    daemon_t d;
    scan_t s = {0};
    const char *extra[] = {"--workers", "1", "--queue-length", "4", NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = connect_to(&d);
    REQUIRE(c);
    REQUIRE(scan_make(&s, 400) == 0);
    sp_proto_request a, b, x, late;
    fit_request(&a, "term-holder", &s, 1);
    fit_request(&b, "term-1", &s, 0);
    fit_request(&x, "term-2", &s, 0);
    fit_request(&late, "term-late", &s, 0);
    CHECK(send_req(c, &a) == 0);
    CHECK(send_req(c, &b) == 0);
    CHECK(send_req(c, &x) == 0);
    CHECK(wait_queue(c, 2, 1) == 0);
    kill(d.pid, SIGTERM);
    CHECK(wait_notify(&d, "STOPPING=1", WAIT_MS) == 0);
    /* Draining: new jobs are refused, ping and status still answer. */
    stash_t st = {0};
    send_req(c, &late);
    EXPECT_ERROR(await(c, &st, "term-late"), SP_PROTO_SHUTTING_DOWN, "term-late");
    CHECK(ping_ok(c));
    sp_proto_reply *sr = status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.draining, 1);
        CHECK_INT(sr->status.running + sr->status.queued, 3);
    }
    reply_free(sr);
    CHECK(!child_gone(&d));
    reply_free(cancel_job(c, &st, "term-cancel", "term-holder"));
    EXPECT_ERROR(await(c, &st, "term-holder"), SP_PROTO_CANCELED, "term-holder");
    const char *jobs[2] = {"term-1", "term-2"};
    for (int i = 0; i < 2; i++) {
        sp_proto_reply *r = await(c, &st, jobs[i]);
        EXPECT_OK(r, SP_PROTO_T_FIT);
        reply_free(r);
    }
    stash_free(&st);
    CHECK(daemon_wait_exit(&d, WAIT_MS) == 0);
    CHECK(WIFEXITED(d.status) && WEXITSTATUS(d.status) == 0);
    sp_client_destroy(&c);
    scan_free(&s);
    daemon_cleanup(&d, 0);
}

TEST(daemon_drain_deadline_cancels_what_would_not_finish_and_exits_0)
{
    daemon_t d;
    scan_t s = {0};
    const char *extra[] = {"--workers", "1", "--queue-length", "4", "--drain-timeout-s", "0.3",
                           NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = connect_to(&d);
    REQUIRE(c);
    REQUIRE(scan_make(&s, 400) == 0);
    sp_proto_request a, b;
    fit_request(&a, "deadline-holder", &s, 1);
    fit_request(&b, "deadline-queued", &s, 1);
    CHECK(send_req(c, &a) == 0);
    CHECK(send_req(c, &b) == 0);
    CHECK(wait_queue(c, 1, 1) == 0);
    kill(d.pid, SIGTERM);
    stash_t st = {0};
    sp_proto_reply *r = await(c, &st, "deadline-holder");
    if (r && r->type == SP_PROTO_T_ERROR)
        CHECK(strstr(r->message, "drain deadline") != NULL);
    EXPECT_ERROR(r, SP_PROTO_CANCELED, "deadline-holder");
    EXPECT_ERROR(await(c, &st, "deadline-queued"), SP_PROTO_CANCELED, "deadline-queued");
    stash_free(&st);
    CHECK(daemon_wait_exit(&d, WAIT_MS) == 0);
    CHECK(WIFEXITED(d.status) && WEXITSTATUS(d.status) == 0);
    sp_client_destroy(&c);
    scan_free(&s);
    daemon_cleanup(&d, 0);
}

/* Runs the client binary; returns its exit status, with stdout+stderr in out. */
static int run_client(const char *const *args, char *out, size_t cap)
{
    char exe[PATH_MAX];
    if (binary("client/scanparse", exe, sizeof exe))
        return -2;
    char tmpl[] = "/tmp/sp-client-out-XXXXXX";
    int fd = mkstemp(tmpl);
    if (fd < 0)
        return -1;
    const char *argv[32];
    int a = 0;
    argv[a++] = exe;
    for (int i = 0; args[i] && a < 31; i++)
        argv[a++] = args[i];
    argv[a] = NULL;
    fflush(stdout);
    pid_t pid = fork();
    if (pid == 0) {
        dup2(fd, 1);
        dup2(fd, 2);
        execve(exe, (char *const *)argv, environ);
        _exit(127);
    }
    int st = -1;
    if (pid > 0)
        waitpid(pid, &st, 0);
    lseek(fd, 0, SEEK_SET);
    ssize_t n = read(fd, out, cap - 1);
    out[n > 0 ? n : 0] = '\0';
    close(fd);
    unlink(tmpl);
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

TEST(daemon_client_binary_reads_scans_writes_results_and_exits_with_its_codes)
{
    daemon_t d;
    char exe[PATH_MAX];
    if (binary("client/scanparse", exe, sizeof exe))
        return;
    const char *extra[] = {"--workers", "2", NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    char out[8192], outdir[PATH_MAX];
    snprintf(outdir, sizeof outdir, "%s/out", d.dir);
    const char *ping[] = {"ping", "--endpoint", d.endpoint, NULL};
    CHECK_INT(run_client(ping, out, sizeof out), 0);
    CHECK(strstr(out, "pong: scanparsed") != NULL);
    const char *status_args[] = {"status", "--endpoint", d.endpoint, NULL};
    CHECK_INT(run_client(status_args, out, sizeof out), 0);
    CHECK(strstr(out, "capabilities: ping status cancel fit") != NULL);
    /* the real chair scan that ships in tests/data */
    const char *fit[] = {"fit", "tests/data/pcn-partial/chair.pcd", "--template", "chair_four_legs",
                         "--endpoint", d.endpoint, "--out", outdir, "--starts", "2", NULL};
    CHECK_INT(run_client(fit, out, sizeof out), 0);
    const char *files[] = {"template.json", "points.ply", "boxes.obj", "boxes.ply"};
    for (int i = 0; i < 4; i++) {
        char p[PATH_MAX + 64];
        snprintf(p, sizeof p, "%s/%s", outdir, files[i]);
        struct stat sb;
        CHECK(stat(p, &sb) == 0 && sb.st_size > 0);
        CHECK(strstr(out, p) != NULL); /* listed as a `wrote:` line */
    }
    CHECK(strstr(out, "fit chair_four_legs: 1193 points") != NULL);
    /* an XYZ file written here, and parse, which this build answers unavailable */
    char xyz[PATH_MAX];
    snprintf(xyz, sizeof xyz, "%s/scan.xyz", d.dir);
    scan_t s = {0};
    REQUIRE(scan_make(&s, 200) == 0);
    FILE *f = fopen(xyz, "w");
    for (size_t i = 0; f && i < s.n; i++)
        fprintf(f, "%.9g %.9g %.9g\n", s.xyz[3 * i], s.xyz[3 * i + 1], s.xyz[3 * i + 2]);
    if (f)
        fclose(f);
    scan_free(&s);
    const char *parse[] = {"parse", xyz, "--endpoint", d.endpoint, "--family", "chair", NULL};
    CHECK_INT(run_client(parse, out, sizeof out), 1);
    CHECK(strstr(out, "unavailable") != NULL);
    const char *bad_tmpl[] = {"fit", xyz, "--template", "no_such", "--endpoint", d.endpoint, NULL};
    CHECK_INT(run_client(bad_tmpl, out, sizeof out), 1);
    CHECK(strstr(out, "unknown_template") != NULL);
    const char *missing[] = {"fit", "/nonexistent/scan.ply", "--template", "chair_arms",
                             "--endpoint", d.endpoint, NULL};
    CHECK_INT(run_client(missing, out, sizeof out), 3);
    CHECK(strstr(out, "/nonexistent/scan.ply") != NULL);
    const char *usage[] = {"fit", xyz, NULL};
    CHECK_INT(run_client(usage, out, sizeof out), 2);
    const char *cmd[] = {"teleport", NULL};
    CHECK_INT(run_client(cmd, out, sizeof out), 2);
    CHECK_INT(daemon_stop(&d), 0);
    /* nobody there now: the client retries (Lazy Pirate), then gives up with 4 */
    const char *dead[] = {"ping", "--endpoint", d.endpoint, "--timeout", "0.2", "--retries", "2",
                          NULL};
    long long t0 = now_ms();
    CHECK_INT(run_client(dead, out, sizeof out), 4);
    CHECK(now_ms() - t0 >= 600); /* three tries of 0.2 s */
    CHECK(strstr(out, "after 3 tries") != NULL);
    daemon_cleanup(&d, 0);
}

TEST(daemon_reply_lost_on_a_dropped_connection_is_resent_from_the_cache)
{
    daemon_t d;
    scan_t s = {0};
    const char *extra[] = {"--workers", "1", NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = connect_to(&d), *watch = connect_to(&d);
    REQUIRE(c && watch);
    REQUIRE(scan_make(&s, 300) == 0);
    sp_proto_request req;
    fit_request(&req, "lost-reply", &s, 0);
    sp_proto_msg m = {0};
    REQUIRE(encode(&req, &m) == 0);
    sp_proto_error e = {0};
    CHECK(sp_client_send(c, m.f, m.n, 0, &e) == 0);
    /* The job finishes and its reply goes to a connection that then drops it unread. */
    long long end = now_ms() + WAIT_MS;
    int done = 0;
    while (!done && now_ms() < end) {
        sp_proto_reply *sr = status(watch);
        done = sr && sr->type == SP_PROTO_T_STATUS && sr->status.done == 1;
        reply_free(sr);
        if (!done)
            sleep_ms(5);
    }
    CHECK(done);
    CHECK(sp_client_reconnect(c, &e) == 0);
    sp_proto_reply *r = malloc(sizeof *r);
    sp_client_options o = {.timeout_ms = WAIT_MS, .retries = 1, .busy_retries = 0};
    CHECK_INT(sp_client_call(c, &m, req.job, &o, r, NULL, NULL, &e), 0);
    EXPECT_OK(r, SP_PROTO_T_FIT);
    reply_free(r);
    sp_proto_reply *sr = status(watch);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.accepted, 1);
        CHECK_INT(sr->status.cached, 1);
    }
    reply_free(sr);
    sp_proto_msg_clear(&m);
    CHECK_INT(daemon_stop(&d), 0);
    sp_client_destroy(&c);
    sp_client_destroy(&watch);
    scan_free(&s);
    daemon_cleanup(&d, 0);
}

TEST(daemon_refuses_bad_settings_and_a_missing_model_dir_at_start)
{
    char exe[PATH_MAX];
    if (binary("daemon/scanparsed", exe, sizeof exe))
        return;
    const char *cases[][6] = {
        {"--workers", "-3", NULL},
        {"--no-such-setting", "1", NULL},
        {"--endpoint", "http://x", NULL},
        {"--connect", "udp://broker:5558", NULL},
        {"--queue-length", NULL},
    };
    for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
        pid_t pid = fork();
        if (pid == 0) {
            const char *argv[8] = {exe};
            int a = 1;
            for (int k = 0; cases[i][k]; k++)
                argv[a++] = cases[i][k];
            argv[a] = NULL;
            int devnull = open("/dev/null", O_WRONLY);
            dup2(devnull, 2);
            execve(exe, (char *const *)argv, environ);
            _exit(127);
        }
        int st;
        waitpid(pid, &st, 0);
        CHECK(WIFEXITED(st) && WEXITSTATUS(st) == 2);
    }
    pid_t pid = fork();
    if (pid == 0) {
        const char *argv[] = {exe, "--models", "/nonexistent/models", "--check", NULL};
        int devnull = open("/dev/null", O_WRONLY);
        dup2(devnull, 1);
        dup2(devnull, 2);
        execve(exe, (char *const *)argv, environ);
        _exit(127);
    }
    int st;
    waitpid(pid, &st, 0);
    CHECK(WIFEXITED(st) && WEXITSTATUS(st) == 1);
}

TEST(daemon_lazy_pirate_retries_of_a_long_job_wait_for_it_and_compute_it_once)
{
    daemon_t d;
    scan_t s = {0};
    const char *extra[] = {"--workers", "1", NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = connect_to(&d), *watch = connect_to(&d);
    REQUIRE(c && watch);
    REQUIRE(scan_make(&s, 800) == 0);
    /* About half a second of work (several seconds under ASan) against a 25 ms timeout:
     * the client gives up on its first try many times over, reconnects with the same
     * routing id and resends; the daemon answers job_running and, when the job is done,
     * sends the one result to the newest connection (ROUTER_HANDOVER). */
    sp_proto_request req;
    fit_request(&req, "pirate", &s, 0);
    req.fit.restarts = 5;
    req.fit.max_evals = 10000000;
    sp_proto_msg m = {0};
    REQUIRE(encode(&req, &m) == 0);
    sp_proto_reply *r = malloc(sizeof *r);
    sp_client_options o = {.timeout_ms = 25, .retries = 2000, .busy_retries = 0};
    sp_proto_error e = {0};
    int tries = 0;
    CHECK_INT(sp_client_call(c, &m, req.job, &o, r, NULL, &tries, &e), 0);
    if (EXPECT_OK(r, SP_PROTO_T_FIT))
        CHECK(r->fit.evaluations > 10000);
    reply_free(r);
    printf("    answered after %d tries\n", tries);
    CHECK(tries >= 2);
    sp_proto_reply *sr = status(watch);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.accepted, 1);   /* computed once */
        CHECK_INT(sr->status.done, 1);
        CHECK(sr->status.rejected + sr->status.cached >= 1); /* job_running, or the cache */
    }
    reply_free(sr);
    sp_proto_msg_clear(&m);
    CHECK_INT(daemon_stop(&d), 0);
    sp_client_destroy(&c);
    sp_client_destroy(&watch);
    scan_free(&s);
    daemon_cleanup(&d, 0);
}

/* parse over the wire against the library call on the same scan and the same models: the
 * shipped model folder (models/), with the default collection regenerated into the
 * daemon's folder by the generator of this build (the cluster database names its meshes). */
/* The default collection regenerated into dir/collection by this build's generator, and a
 * daemon of one worker serving models/ with it. 0 when it is ready, 1 when a binary is not
 * built (dir is then removed), -1 on failure. */
static int start_parse_daemon(daemon_t *d, const char *dir, char *collection, size_t cap)
{
    char gen[PATH_MAX], cmd[PATH_MAX * 3];
    if (binary("tools/scanparse-gen", gen, sizeof gen)) {
        rm_tree(dir);
        return 1;
    }
    snprintf(collection, cap, "%s/collection", dir);
    snprintf(cmd, sizeof cmd, "%s --out %s --per-family 200 --seed 2018 --format ply >/dev/null 2>&1",
             gen, collection);
    if (system(cmd) != 0)
        return -1;
    const char *extra[] = {"--workers", "1", "--collection", collection, NULL};
    int rc = daemon_start(d, 0, "path:models", extra);
    if (rc > 0)
        rm_tree(dir);
    return rc;
}

TEST(daemon_parse_matches_the_library_call_on_a_real_scan)
{
    char collection[PATH_MAX + 16];
    daemon_t d;
    char dir[] = "/tmp/sp-parse-XXXXXX";
    REQUIRE(mkdtemp(dir));
    int rc = start_parse_daemon(&d, dir, collection, sizeof collection);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = connect_to(&d);
    REQUIRE(c);
    sp_cloud_file cf;
    sp_error err = {0};
    REQUIRE(sp_points_read("tests/data/pcn-partial/chair.pcd", NULL, &cf, &err) == 0);
    sp_proto_request req;
    sp_proto_request_init(&req, SP_PROTO_T_PARSE, "parse-chair");
    req.xyz = cf.xyz;
    req.n_points = cf.n;
    req.parse.seed = 7;
    sp_proto_reply *r = ask(c, &req);
    sp_models *m = sp_models_load("models", collection, &err);
    REQUIRE(m);
    sp_scan_input in = {.xyz = cf.xyz, .n = cf.n};
    sp_parse_options po;
    sp_parse_options_default(&po);
    po.seed = 7;
    sp_parse_result lib;
    REQUIRE(sp_parse(m, &in, &po, &lib, &err) == 0);
    if (EXPECT_OK(r, SP_PROTO_T_PARSE)) {
        printf("    daemon: %s (%s), retrieved %s; library: %s (%s), retrieved %s\n",
               r->parse.template_name, r->parse.family, r->parse.retrieved_shape,
               lib.template_name, lib.family, lib.shape_id);
        CHECK(strcmp(r->parse.template_name, lib.template_name) == 0);
        CHECK(strcmp(r->parse.retrieved_shape, lib.shape_id) == 0);
        CHECK_NEAR(r->parse.energy.total, lib.terms.total, 1e-6 + 1e-4 * fabs(lib.terms.total));
        CHECK_INT(r->parse.n_faces, lib.mesh.n_faces);
        int same = 0;
        for (size_t i = 0; r->parse.point_labels && i < cf.n; i++)
            same += r->parse.point_labels[i] == lib.point_labels[i];
        CHECK_INT(same, cf.n);
    }
    reply_free(r);
    sp_parse_result_clear(&lib);
    sp_cloud_file_clear(&cf);

    /* PCN's scans are normalised, not metres: `unscaled` reaches the library call. */
    REQUIRE(sp_points_read("tests/data/pcn-partial/airplane.pcd", NULL, &cf, &err) == 0);
    sp_proto_request_init(&req, SP_PROTO_T_PARSE, "parse-airplane");
    req.xyz = cf.xyz;
    req.n_points = cf.n;
    req.parse.seed = 7;
    req.parse.unscaled = 1;
    req.parse.mesh = 0;
    r = ask(c, &req);
    po.unscaled = 1;
    po.want_mesh = 0;
    in = (sp_scan_input){.xyz = cf.xyz, .n = cf.n};
    REQUIRE(sp_parse(m, &in, &po, &lib, &err) == 0);
    if (EXPECT_OK(r, SP_PROTO_T_PARSE)) {
        printf("    unscaled airplane: daemon %s (%s), library %s (%s)\n", r->parse.template_name,
               r->parse.family, lib.template_name, lib.family);
        CHECK(strcmp(r->parse.template_name, lib.template_name) == 0);
        CHECK_NEAR(r->parse.energy.total, lib.terms.total, 1e-6 + 1e-4 * fabs(lib.terms.total));
    }
    reply_free(r);
    sp_parse_result_clear(&lib);
    sp_models_destroy(&m);
    sp_cloud_file_clear(&cf);
    CHECK_INT(daemon_stop(&d), 0);
    sp_client_destroy(&c);
    daemon_cleanup(&d, 0);
    rm_tree(dir);
}

/* ------------------------------------------------------------------ per-job limits (issue 7) */

TEST(daemon_deadline_stops_running_and_queued_jobs_with_timeout)
{
    daemon_t d;
    scan_t s = {0};
    /* The daemon's default deadline is long; the jobs ask for short ones themselves. */
    const char *extra[] = {"--workers", "1", "--omp-threads", "1", "--job-deadline-s", "120",
                           "--max-deadline-s", "600", NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = connect_to(&d), *c2 = connect_to(&d);
    REQUIRE(c && c2);
    REQUIRE(scan_make(&s, 600) == 0);
    /* A holder (~70 s of work) that asks for 400 ms, and a job queued behind it that asks
     * for 150 ms: the queued one times out before it starts, the holder while it runs. */
    sp_proto_request hold, queued;
    fit_request(&hold, "dl-holder", &s, 1);
    hold.deadline_ms = 400;
    fit_request(&queued, "dl-queued", &s, 0);
    queued.deadline_ms = 150;
    long long t0 = now_ms();
    CHECK(send_req(c, &hold) == 0);
    CHECK(wait_queue(c2, 0, 1) == 0);
    CHECK(send_req(c, &queued) == 0);
    stash_t st = {0};
    sp_proto_reply *q = await(c, &st, "dl-queued");
    if (q && q->type == SP_PROTO_T_ERROR)
        CHECK(strstr(q->message, "still queued") != NULL);
    EXPECT_ERROR(q, SP_PROTO_TIMEOUT, "dl-queued");
    sp_proto_reply *h = await(c, &st, "dl-holder");
    if (h && h->type == SP_PROTO_T_ERROR)
        CHECK(strstr(h->message, "running") != NULL);
    EXPECT_ERROR(h, SP_PROTO_TIMEOUT, "dl-holder");
    long long took = now_ms() - t0;
    printf("    the 400 ms holder was answered timeout after %lld ms (70 s of work)\n", took);
    CHECK(took < 30000); /* stopped long before its work was done */
    /* A deadline over the daemon's maximum is refused before anything runs. */
    sp_proto_request over;
    fit_request(&over, "dl-over", &s, 0);
    over.deadline_ms = 700000;
    EXPECT_ERROR(ask(c, &over), SP_PROTO_BAD_FIELD, "dl-over");
    /* The worker is free again: a job with a generous deadline is served, and a timed-out
     * id may be sent again (timeouts are not cached). */
    sp_proto_request again;
    fit_request(&again, "dl-queued", &s, 0);
    again.deadline_ms = 600000;
    sp_proto_reply *ok = ask(c, &again);
    EXPECT_OK(ok, SP_PROTO_T_FIT);
    reply_free(ok);
    CHECK(ping_ok(c2));
    sp_proto_reply *sr = status(c2);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS)) {
        CHECK_INT(sr->status.timed_out, 2);
        CHECK_NEAR(sr->status.job_deadline_s, 120, 0);
        CHECK_NEAR(sr->status.max_deadline_s, 600, 0);
        CHECK_INT(sr->status.queued, 0);
        CHECK_INT(sr->status.running, 0);
    }
    reply_free(sr);
    stash_free(&st);
    CHECK_INT(daemon_stop(&d), 0);
    sp_client_destroy(&c);
    sp_client_destroy(&c2);
    scan_free(&s);
    daemon_cleanup(&d, sp_test_failures() > 0);
}

TEST(daemon_default_deadline_applies_when_the_request_sets_none)
{
    daemon_t d;
    scan_t s = {0};
    const char *extra[] = {"--workers", "1", "--job-deadline-s", "0.3", NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = connect_to(&d);
    REQUIRE(c);
    REQUIRE(scan_make(&s, 400) == 0);
    sp_proto_request hold;
    fit_request(&hold, "dd-holder", &s, 1);
    EXPECT_ERROR(ask(c, &hold), SP_PROTO_TIMEOUT, "dd-holder");
    CHECK(ping_ok(c));
    CHECK_INT(daemon_stop(&d), 0);
    sp_client_destroy(&c);
    scan_free(&s);
    daemon_cleanup(&d, sp_test_failures() > 0);
}

TEST(daemon_refuses_a_job_whose_memory_estimate_is_over_the_limit)
{
    daemon_t d;
    scan_t s = {0}, big = {0};
    const char *extra[] = {"--workers", "1", "--max-job-memory", "2M", NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    sp_client *c = connect_to(&d);
    REQUIRE(c);
    REQUIRE(scan_make(&s, 400) == 0);
    REQUIRE(scan_make(&big, 40000) == 0);
    sp_proto_request r;
    fit_request(&r, "mem-big", &big, 0);
    sp_proto_reply *x = ask(c, &r);
    if (x && x->type == SP_PROTO_T_ERROR) {
        printf("    %zu points: %s\n", big.n, x->message);
        CHECK(strstr(x->message, "max_job_memory") != NULL);
    }
    EXPECT_ERROR(x, SP_PROTO_TOO_MUCH_MEMORY, "mem-big");
    fit_request(&r, "mem-small", &s, 0);
    sp_proto_reply *ok = ask(c, &r);
    EXPECT_OK(ok, SP_PROTO_T_FIT);
    reply_free(ok);
    sp_proto_reply *sr = status(c);
    if (EXPECT_OK(sr, SP_PROTO_T_STATUS))
        CHECK_INT(sr->status.max_job_memory, (size_t)2 << 20);
    reply_free(sr);
    CHECK_INT(daemon_stop(&d), 0);
    sp_client_destroy(&c);
    scan_free(&s);
    scan_free(&big);
    daemon_cleanup(&d, sp_test_failures() > 0);
}

/* ------------------------------------------------------------------ security (issue 7) */

/* Runs the daemon binary with args (NULL-terminated) to its exit; the exit status. */
static int run_daemon_to_exit(const char *const *args)
{
    char exe[PATH_MAX];
    if (binary("daemon/scanparsed", exe, sizeof exe))
        return -1;
    const char *argv[16] = {exe};
    int a = 1;
    for (int k = 0; args[k] && a < 15; k++)
        argv[a++] = args[k];
    argv[a] = NULL;
    fflush(stdout);
    pid_t pid = fork();
    if (pid == 0) {
        int devnull = open("/dev/null", O_WRONLY);
        dup2(devnull, 1);
        dup2(devnull, 2);
        execve(exe, (char *const *)argv, environ);
        _exit(127);
    }
    int st;
    waitpid(pid, &st, 0);
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

TEST(daemon_refuses_a_network_endpoint_without_curve_unless_insecure)
{
    char exe[PATH_MAX];
    if (binary("daemon/scanparsed", exe, sizeof exe))
        return;
    /* --check stops after the settings and models: nothing is bound */
    const char *wild[] = {"--endpoint", "tcp://0.0.0.0:5999", "--models", "models/templates",
                          "--check", NULL};
    const char *iface[] = {"--endpoint", "tcp://eth0:5999", "--models", "models/templates",
                           "--check", NULL};
    const char *insecure[] = {"--endpoint", "tcp://0.0.0.0:5999", "--insecure", "--models",
                              "models/templates", "--check", NULL};
    const char *loop[] = {"--endpoint", "tcp://127.0.0.1:5999", "--endpoint",
                          "tcp://[::1]:5999", "--models", "models/templates", "--check", NULL};
    const char *half[] = {"--curve-allow-file", "/nonexistent", "--models", "models/templates",
                          "--check", NULL};
    CHECK_INT(run_daemon_to_exit(wild), 2);
    CHECK_INT(run_daemon_to_exit(iface), 2);
    CHECK_INT(run_daemon_to_exit(insecure), 0);
    CHECK_INT(run_daemon_to_exit(loop), 0);
    CHECK_INT(run_daemon_to_exit(half), 2);
}

/* Key files for a CURVE test: a server pair and two client pairs, A on the allow-list. */
typedef struct {
    char dir[64];
    char server_key[PATH_MAX], allow[PATH_MAX];
    sp_client_curve a, b;   /* a: allowed; b: a stranger */
    sp_key_z85 server_secret;
} curve_keys;

static int curve_keys_make(curve_keys *k)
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
    return write_text(k->allow, line, "w");
}

/* Whether a ping on c is answered within ms (a refused client never is). */
static int ping_within(sp_client *c, int ms)
{
    sp_proto_request r;
    sp_proto_request_init(&r, SP_PROTO_T_PING, "curve-ping");
    sp_proto_msg m = {0}, raw = {0};
    sp_proto_error e;
    if (encode(&r, &m))
        return 0;
    sp_client_options o = {.timeout_ms = ms, .retries = 0, .busy_retries = 0};
    sp_proto_reply rep;
    sp_proto_reply_init(&rep);
    int rc = sp_client_call(c, &m, "curve-ping", &o, &rep, &raw, NULL, &e);
    int ok = rc == 0 && rep.type == SP_PROTO_T_PING;
    sp_proto_reply_clear(&rep);
    sp_proto_msg_clear(&raw);
    sp_proto_msg_clear(&m);
    return ok;
}

TEST(daemon_curve_lets_in_allowed_keys_only_and_logs_no_key_material)
{
    curve_keys k;
    REQUIRE(curve_keys_make(&k) == 0);
    daemon_t d;
    const char *extra[] = {"--curve-secret-key-file", k.server_key, "--curve-allow-file", k.allow,
                           NULL};
    int rc = daemon_start(&d, 0, NULL, extra);
    if (rc > 0) {
        rm_tree(k.dir);
        return;
    }
    REQUIRE(rc == 0);
    sp_proto_error e;
    sp_client *a = sp_client_new_curve(d.endpoint, &k.a, &e);
    sp_client *b = sp_client_new_curve(d.endpoint, &k.b, &e);
    sp_client *plain = connect_to(&d);
    REQUIRE(a && b && plain);
    /* the allowed key is served, encrypted: a ping and a fit */
    CHECK(ping_within(a, WAIT_MS));
    scan_t s = {0};
    REQUIRE(scan_make(&s, 400) == 0);
    sp_proto_request fr;
    fit_request(&fr, "curve-fit", &s, 0);
    sp_proto_reply *fit = ask(a, &fr);
    EXPECT_OK(fit, SP_PROTO_T_FIT);
    reply_free(fit);
    /* a stranger's key and a client without CURVE are never answered */
    CHECK(!ping_within(b, 1500));
    CHECK(!ping_within(plain, 500));
    CHECK(log_has(&d, "is not in the allow-list"));
    /* SIGHUP re-reads the allow-list: with B's key added, a new B client is let in */
    char line[128];
    snprintf(line, sizeof line, "public = %s\n", k.b.public_key);
    CHECK(write_text(k.allow, line, "a") == 0);
    kill(d.pid, SIGHUP);
    CHECK(wait_notify(&d, "READY=1", WAIT_MS) == 0);
    sp_client_destroy(&b);
    b = sp_client_new_curve(d.endpoint, &k.b, &e);
    CHECK(b && ping_within(b, WAIT_MS));
    CHECK(ping_within(a, WAIT_MS));
    CHECK_INT(daemon_stop(&d), 0);
    /* no key material in the log: neither secret, nor the public keys themselves */
    CHECK(!log_has(&d, k.server_secret));
    CHECK(!log_has(&d, k.a.secret_key));
    CHECK(!log_has(&d, k.b.secret_key));
    CHECK(!log_has(&d, k.a.public_key));
    CHECK(!log_has(&d, k.a.server_public));
    sp_client_destroy(&a);
    sp_client_destroy(&b);
    sp_client_destroy(&plain);
    scan_free(&s);
    daemon_cleanup(&d, sp_test_failures() > 0);
    rm_tree(k.dir);
}

TEST(keys_files_round_trip_and_bad_ones_are_refused_by_name)
{
    char dir[] = "/tmp/sp-keyfiles-XXXXXX";
    REQUIRE(mkdtemp(dir));
    char base[128], path[160];
    snprintf(base, sizeof base, "%s/k", dir);
    sp_key_z85 pub, sec, pub2, sec2;
    sp_proto_error e;
    REQUIRE(sp_keys_generate(pub, sec, &e) == 0);
    REQUIRE(sp_keys_write_pair(base, pub, sec, &e) == 0);
    CHECK(sp_keys_write_pair(base, pub, sec, &e) != 0); /* never overwritten */
    snprintf(path, sizeof path, "%s.key", base);
    struct stat st;
    CHECK(stat(path, &st) == 0 && (st.st_mode & 0777) == 0600);
    CHECK(sp_keys_read_secret(path, pub2, sec2, &e) == 0);
    CHECK(strcmp(pub, pub2) == 0 && strcmp(sec, sec2) == 0);
    chmod(path, 0644);
    CHECK(sp_keys_read_secret(path, pub2, sec2, &e) != 0);
    CHECK(strstr(e.msg, "chmod 600") != NULL);
    CHECK(strstr(e.msg, sec) == NULL);
    snprintf(path, sizeof path, "%s.pub", base);
    CHECK(sp_keys_read_public(path, pub2, &e) == 0 && strcmp(pub, pub2) == 0);
    CHECK(sp_keys_read_secret(path, pub2, sec2, &e) != 0); /* a .pub has no secret */
    /* allow-lists: keys in either form, names after them; bad lines named by number */
    snprintf(path, sizeof path, "%s/allow", dir);
    char text[256];
    snprintf(text, sizeof text, "# ok\n%s robot-1\n\npublic = %s\n", pub, pub);
    CHECK(write_text(path, text, "w") == 0);
    unsigned char (*keys)[32] = NULL;
    size_t n = 0;
    CHECK(sp_keys_read_allow(path, 10, &keys, &n, &e) == 0 && n == 2);
    free(keys);
    CHECK(write_text(path, "not-a-key\n", "w") == 0);
    CHECK(sp_keys_read_allow(path, 10, &keys, &n, &e) != 0 && strstr(e.msg, ":1:") != NULL);
    CHECK(write_text(path, "# nobody\n", "w") == 0);
    CHECK(sp_keys_read_allow(path, 10, &keys, &n, &e) != 0);
    snprintf(text, sizeof text, "secret = %s\n", sec);
    CHECK(write_text(path, text, "w") == 0);
    CHECK(sp_keys_read_allow(path, 10, &keys, &n, &e) != 0 && strstr(e.msg, sec) == NULL);
    rm_tree(dir);
}

/* scene over the wire on two real sensor frames (PCL's test data, tests/data/pcl-scans/),
 * with the boxes placed by hand in tests/data/scenes/ and no family hints: the client
 * binary writes the merged scene, which opens again, and the families that come out right
 * are checked (tests/data/scenes/README.md says which do not, and why). */
static const char *scene_family(const char *json_path, int index)
{
    static char family[64];
    family[0] = '\0';
    size_t n = 0;
    sp_error err = {0};
    char *text = sp_read_file(json_path, (size_t)16 << 20, &n, &err);
    cJSON *root = text ? cJSON_Parse(text) : NULL;
    cJSON *objs = cJSON_GetObjectItemCaseSensitive(root, "objects");
    cJSON *o = cJSON_GetArrayItem(objs, index);
    cJSON *f = cJSON_GetObjectItemCaseSensitive(o, "family");
    if (cJSON_IsString(f))
        snprintf(family, sizeof family, "%s", f->valuestring);
    cJSON_Delete(root);
    free(text);
    return family;
}

TEST(daemon_scene_parses_real_frames_and_the_client_writes_the_merged_scene)
{
    const char *frames[2] = {"tests/data/pcl-scans/office1.pcd",
                             "tests/data/pcl-scans/table_scene_mug_stereo_textured.pcd"};
    const char *boxes[2] = {"tests/data/scenes/office1.boxes.nofamily.json",
                            "tests/data/scenes/table_scene_mug_stereo_textured.boxes.json"};
    REQUIRE(access(frames[0], R_OK) == 0 && access(frames[1], R_OK) == 0);
    char exe[PATH_MAX], cmd[PATH_MAX * 4], collection[PATH_MAX + 16];
    if (binary("client/scanparse", exe, sizeof exe))
        return;
    daemon_t d;
    char dir[] = "/tmp/sp-scene-d-XXXXXX";
    REQUIRE(mkdtemp(dir));
    int rc = start_parse_daemon(&d, dir, collection, sizeof collection);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    for (int s = 0; s < 2; s++) {
        char out[PATH_MAX + 16], path[PATH_MAX + 64];
        snprintf(out, sizeof out, "%s/scene%d", dir, s);
        snprintf(cmd, sizeof cmd, "%s scene %s --boxes %s --out %s --endpoint %s --timeout 120 "
                 "--complete", exe, frames[s], boxes[s], out, d.endpoint);
        CHECK(system(cmd) == 0);
        snprintf(path, sizeof path, "%s/scene.ply", out);
        sp_cloud_file cf;
        sp_error err = {0};
        CHECK(sp_points_read(path, NULL, &cf, &err) == 0);
        if (!err.code) {
            CHECK(cf.n > 100000); /* the background points and the objects' meshes */
            sp_cloud_file_clear(&cf);
        }
        snprintf(path, sizeof path, "%s/scene.obj", out);
        sp_mesh m;
        CHECK(sp_mesh_read(path, &m, &err) == 0);
        if (!err.code) {
            CHECK(m.n_faces > 100);
            sp_mesh_clear(&m);
        }
        snprintf(path, sizeof path, "%s/completed.ply", out);
        CHECK(access(path, R_OK) == 0);
        snprintf(path, sizeof path, "%s/objects.json", out);
        if (s == 0) {
            const char *want[6] = {"chair", "monitor", "lamp", "desk", "dresser", "dresser"};
            for (int k = 0; k < 6; k++)
                printf("    office1 box %d: %s (true %s)\n", k, scene_family(path, k), want[k]);
            CHECK(strcmp(scene_family(path, 1), "monitor") == 0);
            CHECK(strcmp(scene_family(path, 3), "desk") == 0);
        } else {
            printf("    mug scene box 0: %s\n", scene_family(path, 0));
            CHECK(strcmp(scene_family(path, 0), "mug") == 0);
        }
    }
    CHECK_INT(daemon_stop(&d), 0);
    daemon_cleanup(&d, 0);
    rm_tree(dir);
}

/* ------------------------------------------------------------------ scaling out */

/* Starts scanparse-broker on two free loopback ports: b->endpoint is its frontend, backend
 * receives the endpoint daemons connect to. 0 once it said READY=1, 1 when not built. */
static int broker_start(daemon_t *b, char *backend, size_t cap)
{
    memset(b, 0, sizeof *b);
    b->notify_fd = -1;
    char exe[PATH_MAX], notify_path[PATH_MAX], notify_env[PATH_MAX + 16];
    if (binary("broker/scanparse-broker", exe, sizeof exe))
        return 1;
    snprintf(b->dir, sizeof b->dir, "/tmp/sp-broker-XXXXXX");
    if (!mkdtemp(b->dir) || open_notify(b, notify_path, sizeof notify_path))
        return -1;
    snprintf(b->log, sizeof b->log, "%s/broker.log", b->dir);
    int front = free_port(), back = free_port();
    while (back == front)
        back = free_port();
    snprintf(b->endpoint, sizeof b->endpoint, "tcp://127.0.0.1:%d", front);
    snprintf(backend, cap, "tcp://127.0.0.1:%d", back);
    const char *argv[] = {exe, "--frontend", b->endpoint, "--backend", backend, NULL};
    char **envp = child_env(notify_path, notify_env, sizeof notify_env);
    if (!envp)
        return -1;
    b->pid = spawn(b, exe, argv, envp);
    free(envp);
    if (b->pid < 0 || wait_notify(b, "READY=1", WAIT_MS)) {
        printf("    the broker did not become ready\n");
        print_log(b);
        return -1;
    }
    return 0;
}

/* Asks status through the front until every daemon has answered one (each names its pid):
 * then all of them are connected to the broker. */
static int wait_all_behind(sp_client *front, const daemon_t *d, int n)
{
    int seen[8] = {0}, left = n;
    long long end = now_ms() + WAIT_MS;
    while (left > 0 && now_ms() < end) {
        sp_proto_reply *r = status(front);
        if (!r || r->type != SP_PROTO_T_STATUS) {
            reply_free(r);
            return -1;
        }
        for (int i = 0; i < n; i++)
            if (!seen[i] && r->status.pid == (long)d[i].pid) {
                seen[i] = 1;
                left--;
            }
        reply_free(r);
    }
    return left == 0 ? 0 : -1;
}

TEST(broker_serves_one_front_endpoint_from_two_daemons)
{
    daemon_t b, d[2];
    scan_t s = {0};
    sp_client *front = NULL, *direct[2] = {NULL, NULL};
    stash_t st = {0};
    char backend[64];
    int started = 0, answered = 0;
    memset(d, 0, sizeof d);
    int rc = broker_start(&b, backend, sizeof backend);
    if (rc > 0)
        return;
    REQUIRE(rc == 0);
    /* Each daemon also binds its own endpoint, so the test can ask it how much it did. */
    const char *extra[] = {"--workers", "1", "--connect", backend, NULL};
    for (; started < 2; started++)
        if (daemon_start(&d[started], 0, NULL, extra))
            break;
    if (started < 2 || scan_make(&s, 300))
        goto out;
    front = sp_client_new(b.endpoint, NULL);
    direct[0] = connect_to(&d[0]);
    direct[1] = connect_to(&d[1]);
    if (!front || !direct[0] || !direct[1])
        goto out;
    CHECK(ping_ok(front));
    if (wait_all_behind(front, d, 2)) {
        sp_test_failf(__FILE__, __LINE__, "both daemons never answered through the broker");
        goto out;
    }
    /* Eight jobs at once: the broker deals them out in turn, so both daemons get some. */
    enum { JOBS = 8 };
    char ids[JOBS][24];
    for (int k = 0; k < JOBS; k++) {
        sp_proto_request req;
        snprintf(ids[k], sizeof ids[k], "spread-%d", k);
        fit_request(&req, ids[k], &s, 0);
        CHECK(send_req(front, &req) == 0);
    }
    for (int k = 0; k < JOBS; k++) {
        sp_proto_reply *r = await(front, &st, ids[k]);
        if (EXPECT_OK(r, SP_PROTO_T_FIT))
            answered++;
        reply_free(r);
    }
    CHECK_INT(answered, JOBS);
    uint64_t done[2] = {0, 0};
    for (int i = 0; i < 2; i++) {
        sp_proto_reply *r = status(direct[i]);
        if (EXPECT_OK(r, SP_PROTO_T_STATUS))
            done[i] = r->status.done;
        reply_free(r);
    }
    printf("    jobs done behind the broker: %llu and %llu\n", (unsigned long long)done[0],
           (unsigned long long)done[1]);
    CHECK(done[0] > 0 && done[1] > 0);
    CHECK_INT((int)(done[0] + done[1]), JOBS);
    for (int i = 0; i < 2; i++)
        CHECK_INT(daemon_stop(&d[i]), 0);
    kill(b.pid, SIGTERM);
    CHECK(daemon_wait_exit(&b, WAIT_MS) == 0 && WIFEXITED(b.status) && WEXITSTATUS(b.status) == 0);
out:
    CHECK_INT(started, 2);
    stash_free(&st);
    sp_client_destroy(&front);
    sp_client_destroy(&direct[0]);
    sp_client_destroy(&direct[1]);
    scan_free(&s);
    for (int i = 0; i < started; i++)
        daemon_cleanup(&d[i], sp_test_failures() > 0);
    daemon_cleanup(&b, sp_test_failures() > 0);
}
