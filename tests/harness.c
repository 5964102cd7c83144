/* harness.c - the processes and files of the tests that start programs (harness.h).
 * Moved here from tests/test_daemon.c, whose copies reliability.c, test_fuzz_regress.c,
 * test_man.c and test_models_path.c had made in part. */
#include "harness.h"

#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/un.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

extern char **environ;

/* The build folder: this program is BUILD/tests/run_tests, or one folder deeper
 * (BUILD/tests/reliability/reliability, BUILD/tests/selftest/run_selftest). */
int harness_build_dir(char *out, size_t cap)
{
    char exe[PATH_MAX];
    ssize_t n = readlink("/proc/self/exe", exe, sizeof exe - 1);
    if (n <= 0)
        return -1;
    exe[n] = '\0';
    for (int up = 0; up < 3; up++) {
        char *slash = strrchr(exe, '/');
        if (!slash)
            return -1;
        *slash = '\0';
        slash = strrchr(exe, '/');
        if (slash && !strcmp(slash + 1, "tests")) {
            *slash = '\0';
            if ((size_t)snprintf(out, cap, "%s", exe) >= cap)
                return -1;
            return 0;
        }
    }
    return -1;
}

int harness_binary(const char *rel, char *out, size_t cap)
{
    char dir[PATH_MAX];
    if (harness_build_dir(dir, sizeof dir))
        return -1;
    snprintf(out, cap, "%.3000s/%s", dir, rel);
    if (access(out, X_OK)) {
        printf("    skip: %s is not built (make builds it; make test-asan builds the ASan one)\n",
               out);
        return -1;
    }
    return 0;
}

void harness_rm_tree(const char *path)
{
    DIR *d = opendir(path);
    if (d) {
        struct dirent *e;
        while ((e = readdir(d))) {
            if (!strcmp(e->d_name, ".") || !strcmp(e->d_name, ".."))
                continue;
            char sub[PATH_MAX];
            snprintf(sub, sizeof sub, "%.2000s/%.1000s", path, e->d_name);
            harness_rm_tree(sub);
        }
        closedir(d);
        rmdir(path);
    } else {
        unlink(path);
    }
}

int harness_copy_file(const char *from, const char *to)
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
int harness_copy_templates(const char *to)
{
    if (mkdir(to, 0700) && errno != EEXIST) /* a restarted daemon's copy is refreshed */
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
        rc = harness_copy_file(a, b);
    }
    closedir(d);
    return rc;
}

int harness_write_text(const char *path, const char *text, const char *mode)
{
    FILE *f = fopen(path, mode);
    if (!f)
        return -1;
    int rc = fputs(text, f) < 0;
    return fclose(f) || rc ? -1 : 0;
}

long long harness_now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (long long)ts.tv_sec * 1000 + ts.tv_nsec / 1000000;
}

void harness_sleep_ms(int ms)
{
    struct timespec ts = {ms / 1000, (long)(ms % 1000) * 1000000L};
    while (nanosleep(&ts, &ts) && errno == EINTR) {
    }
}

/* A port nobody listens on now: the kernel's pick for port 0. */
int harness_free_port(void)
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

/* ------------------------------------------------------------------ a child process */


void harness_print_log(const harness_daemon *d)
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

int harness_log_has(const harness_daemon *d, const char *text)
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
void harness_drain_notify(harness_daemon *d, int ms)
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

int harness_exited(harness_daemon *d)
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
int harness_wait_notify(harness_daemon *d, const char *what, int timeout_ms)
{
    long long end = harness_now_ms() + timeout_ms;
    for (;;) {
        char *hit = strstr(d->notes + d->notes_read, what);
        if (hit) {
            d->notes_read = (size_t)(hit - d->notes) + strlen(what);
            return 0;
        }
        long long left = end - harness_now_ms();
        if (left <= 0 || harness_exited(d))
            return -1;
        harness_drain_notify(d, left > 100 ? 100 : (int)left);
    }
}

/* The test folder's notify socket, where the child's sd_notify lines arrive. */
int harness_open_notify(harness_daemon *d, char *path, size_t cap)
{
    snprintf(path, cap, "%.60s/notify", d->dir);
    d->notify_fd = socket(AF_UNIX, SOCK_DGRAM | SOCK_CLOEXEC, 0);
    struct sockaddr_un sa = {.sun_family = AF_UNIX};
    snprintf(sa.sun_path, sizeof sa.sun_path, "%.100s", path);
    if (d->notify_fd < 0 || bind(d->notify_fd, (struct sockaddr *)&sa, sizeof sa))
        return -1;
    return 0;
}

char **harness_child_env(const char *notify_path, char *buf, size_t cap)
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

/* Forks exe with argv and envp, its stdout and stderr on fd. */
static pid_t spawn_to(int fd, const char *exe, const char *const *argv, char **envp)
{
    fflush(stdout);
    pid_t pid = fork();
    if (pid == 0) {
        dup2(fd, 2);
        dup2(fd, 1);
        execve(exe, (char *const *)argv, envp);
        _exit(127);
    }
    return pid;
}

pid_t harness_spawn(const char *log, int append, const char *exe, const char *const *argv,
                    char **envp)
{
    int logfd = open(log, O_WRONLY | O_CREAT | (append ? O_APPEND : O_TRUNC) | O_CLOEXEC, 0600);
    if (logfd < 0)
        return -1;
    pid_t pid = spawn_to(logfd, exe, argv, envp);
    close(logfd);
    return pid;
}

int harness_daemon_start(harness_daemon *d, int ipc, const char *models, const char *const *extra)
{
    memset(d, 0, sizeof *d);
    d->notify_fd = -1;
    char exe[PATH_MAX];
    if (harness_binary("daemon/scanparsed", exe, sizeof exe))
        return 1; /* skipped, not failed */
    snprintf(d->dir, sizeof d->dir, "/tmp/sp-daemon-XXXXXX");
    if (!mkdtemp(d->dir))
        return -1;
    snprintf(d->log, sizeof d->log, "%s/daemon.log", d->dir);
    if (ipc)
        snprintf(d->endpoint, sizeof d->endpoint, "ipc://%s/scanparsed.sock", d->dir);
    else
        snprintf(d->endpoint, sizeof d->endpoint, "tcp://127.0.0.1:%d", harness_free_port());
    if (models && strncmp(models, "path:", 5) == 0) {
        snprintf(d->models, sizeof d->models, "%s", models + 5); /* served as it is */
    } else if (models) {
        snprintf(d->models, sizeof d->models, "%s/models", d->dir);
        if (harness_copy_templates(d->models))
            return -1;
    } else {
        snprintf(d->models, sizeof d->models, "models/templates");
    }
    char notify_path[PATH_MAX];
    if (harness_open_notify(d, notify_path, sizeof notify_path))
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
    char **envp = harness_child_env(notify_path, notify_env, sizeof notify_env);
    if (!envp)
        return -1;
    /* The port was free when chosen; should another process take it before the daemon
     * binds, the daemon says so and exits, and a new port is tried. */
    for (int attempt = 0; attempt < 5; attempt++) {
        if (attempt && !ipc)
            snprintf(d->endpoint, sizeof d->endpoint, "tcp://127.0.0.1:%d", harness_free_port());
        pid_t pid = harness_spawn(d->log, 0, exe, argv, envp);
        if (pid < 0)
            break;
        d->pid = pid;
        d->exited = 0;
        if (harness_wait_notify(d, "READY=1", HARNESS_WAIT_MS) == 0) {
            free(envp);
            return 0;
        }
        if (!harness_exited(d) || !harness_log_has(d, "cannot bind"))
            break;
    }
    free(envp);
    printf("    the daemon did not become ready\n");
    harness_print_log(d);
    return -1;
}

/* Waits for the daemon to exit by itself; SIGKILL after timeout_ms. */
int harness_daemon_wait_exit(harness_daemon *d, int timeout_ms)
{
    long long end = harness_now_ms() + timeout_ms;
    while (!harness_exited(d)) {
        if (harness_now_ms() > end) {
            kill(d->pid, SIGKILL);
            waitpid(d->pid, &d->status, 0);
            d->exited = 1;
            return -1;
        }
        harness_sleep_ms(10);
    }
    return 0;
}

/* SIGTERM, then the exit status (0 expected). */
int harness_daemon_stop(harness_daemon *d)
{
    if (!d->pid || d->exited)
        return d->exited && WIFEXITED(d->status) ? WEXITSTATUS(d->status) : -1;
    kill(d->pid, SIGTERM);
    if (harness_daemon_wait_exit(d, HARNESS_WAIT_MS))
        return -1;
    return WIFEXITED(d->status) ? WEXITSTATUS(d->status) : 128 + WTERMSIG(d->status);
}

/* Kills what is left and removes the folder; prints the log when the test failed. */
void harness_daemon_cleanup(harness_daemon *d, int failed)
{
    if (d->pid && !d->exited) {
        kill(d->pid, SIGKILL);
        waitpid(d->pid, &d->status, 0);
        d->exited = 1;
    }
    if (failed)
        harness_print_log(d);
    if (d->notify_fd >= 0)
        close(d->notify_fd);
    if (d->dir[0])
        harness_rm_tree(d->dir);
}

int harness_run(const char *exe, const char *const *args, char *out, size_t cap)
{
    char tmpl[] = "/tmp/sp-run-out-XXXXXX";
    int fd = mkstemp(tmpl);
    if (fd < 0)
        return -1;
    unlink(tmpl);
    const char *argv[64];
    int a = 0;
    argv[a++] = exe;
    for (int i = 0; args && args[i] && a < 63; i++)
        argv[a++] = args[i];
    argv[a] = NULL;
    pid_t pid = spawn_to(fd, exe, argv, environ);
    int st = -1;
    if (pid > 0 && waitpid(pid, &st, 0) != pid)
        st = -1;
    if (out && cap) {
        lseek(fd, 0, SEEK_SET);
        ssize_t n = read(fd, out, cap - 1);
        out[n > 0 ? n : 0] = '\0';
    }
    close(fd);
    if (pid < 0 || st == -1)
        return -1;
    return WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
}

int harness_run_built(const char *rel, const char *const *args, char *out, size_t cap)
{
    char exe[PATH_MAX];
    if (harness_binary(rel, exe, sizeof exe))
        return -2;
    return harness_run(exe, args, out, cap);
}

int harness_write_bytes(const char *path, const void *data, size_t n)
{
    FILE *f = fopen(path, "wb");
    if (!f)
        return -1;
    int rc = fwrite(data, 1, n, f) != n;
    return fclose(f) || rc ? -1 : 0;
}

/* ------------------------------------------------------------------ fixtures of a run */

int harness_fixture(const char *name, char *path, size_t cap)
{
    const char *run = getenv("SP_TEST_RUN_DIR");
    if (!run || !*run || (size_t)snprintf(path, cap, "%s/%s", run, name) >= cap)
        return -1;
    char ready[PATH_MAX];
    if ((size_t)snprintf(ready, sizeof ready, "%s/.ready", path) >= sizeof ready)
        return -1;
    if (access(ready, F_OK) == 0)
        return 1;
    /* Not ready: nothing yet, or what a test that crashed while building it left. */
    harness_rm_tree(path);
    return mkdir(path, 0755) == 0 ? 0 : -1;
}

int harness_fixture_ready(const char *path)
{
    char ready[PATH_MAX];
    snprintf(ready, sizeof ready, "%s/.ready", path);
    return harness_write_text(ready, "", "w");
}

int harness_default_collection(char *out, size_t cap)
{
    char gen[PATH_MAX], cmd[PATH_MAX * 3];
    if (harness_binary("tools/scanparse-gen", gen, sizeof gen))
        return 1;
    int state = harness_fixture("default-collection", out, cap);
    if (state != 0)
        return state > 0 ? 0 : -1;
    snprintf(cmd, sizeof cmd,
             "'%s' --out '%s' --per-family 200 --seed 2018 --format ply >'%s.log' 2>&1", gen,
             out, out);
    if (system(cmd) != 0) {
        printf("    %s failed (log %s.log)\n", gen, out);
        return -1;
    }
    return harness_fixture_ready(out);
}

/* ------------------------------------------------------------------ the broker */

int harness_broker_start(harness_daemon *b, char *backend, size_t cap)
{
    memset(b, 0, sizeof *b);
    b->notify_fd = -1;
    char exe[PATH_MAX], notify_path[PATH_MAX], notify_env[PATH_MAX + 16];
    if (harness_binary("broker/scanparse-broker", exe, sizeof exe))
        return 1;
    snprintf(b->dir, sizeof b->dir, "/tmp/sp-broker-XXXXXX");
    if (!mkdtemp(b->dir) || harness_open_notify(b, notify_path, sizeof notify_path))
        return -1;
    snprintf(b->log, sizeof b->log, "%s/broker.log", b->dir);
    int front = harness_free_port(), back = harness_free_port();
    while (back == front)
        back = harness_free_port();
    snprintf(b->endpoint, sizeof b->endpoint, "tcp://127.0.0.1:%d", front);
    snprintf(backend, cap, "tcp://127.0.0.1:%d", back);
    const char *argv[] = {exe, "--frontend", b->endpoint, "--backend", backend, NULL};
    char **envp = harness_child_env(notify_path, notify_env, sizeof notify_env);
    if (!envp)
        return -1;
    b->pid = harness_spawn(b->log, 0, exe, argv, envp);
    free(envp);
    if (b->pid < 0 || harness_wait_notify(b, "READY=1", HARNESS_WAIT_MS)) {
        printf("    the broker did not become ready\n");
        harness_print_log(b);
        return -1;
    }
    return 0;
}
