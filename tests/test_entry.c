/* The entry points as a new user meets them (issue 16): the client binary, scanparse-local
 * and scanparse-models run as programs of this runner's build folder (so the ASan runner
 * runs the ASan programs), their exit status and messages checked. Tests that need a daemon
 * start the real one on a free loopback port. */
#include <errno.h>
#include <limits.h>
#include <netinet/in.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "clusterdb.h"
#include "fileio.h"
#include "net.h"
#include "pipeline.h"
#include "test.h"

extern char **environ;

/* ------------------------------------------------------------------ running programs */

/* The build folder: the runner is BUILD/tests/run_tests. */
static int entry_build_dir(char *out, size_t cap)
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

static int entry_binary(const char *rel, char *out, size_t cap)
{
    char dir[PATH_MAX];
    if (entry_build_dir(dir, sizeof dir))
        return -1;
    snprintf(out, cap, "%.3000s/%s", dir, rel);
    if (access(out, X_OK)) {
        printf("    skip: %s is not built\n", out);
        return -1;
    }
    return 0;
}

/* Runs BUILD/rel with args; returns its exit status (128 + signal when a signal ended it,
 * so a crash never reads as a refusal), stdout+stderr in out; -2 when it is not built. */
static int run_prog(const char *rel, const char *const *args, char *out, size_t cap)
{
    char exe[PATH_MAX];
    if (entry_binary(rel, exe, sizeof exe))
        return -2;
    char tmpl[] = "/tmp/sp-entry-out-XXXXXX";
    int fd = mkstemp(tmpl);
    if (fd < 0)
        return -1;
    const char *argv[64];
    int a = 0;
    argv[a++] = exe;
    for (int i = 0; args[i] && a < 63; i++)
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
    if (WIFSIGNALED(st))
        return 128 + WTERMSIG(st);
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

#define CHAIR "tests/data/pcn-partial/chair.pcd"
/* Never contacted: every request below is refused before it is sent. */
#define NOWHERE "tcp://127.0.0.1:9"

/* One refusal: exit status 2 (bad usage: the request was not sent) and the message. */
static void expect_refused(const char *const *args, const char *message, int line)
{
    char out[8192];
    int rc = run_prog("client/scanparse", args, out, sizeof out);
    if (rc == -2)
        return;
    if (rc != 2 || !strstr(out, message))
        sp_test_failf(__FILE__, line, "exit %d, expected 2 with \"%s\"; output:\n%s", rc,
                      message, out);
}

TEST(entry_client_refuses_bad_poses_before_sending_without_crashing)
{
    const char *yaw[] = {"parse", CHAIR, "--endpoint", NOWHERE, "--timeout", "0.2",
                         "--pose-box", "0,0.4,0,0.5,0.8,0.5,90", NULL};
    expect_refused(yaw, "pose.box.yaw: 90 is outside", __LINE__);
    const char *size[] = {"parse", CHAIR, "--endpoint", NOWHERE, "--timeout", "0.2",
                          "--pose-box", "0,0.4,0,-0.5,0.8,0.5,0", NULL};
    expect_refused(size, "pose.box.size", __LINE__);
    const char *mirror[] = {"parse", CHAIR, "--endpoint", NOWHERE, "--timeout", "0.2",
                            "--pose-matrix", "-1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1", NULL};
    expect_refused(mirror, "a mirror is not a pose", __LINE__);
    const char *scaled[] = {"parse", CHAIR, "--endpoint", NOWHERE, "--timeout", "0.2",
                            "--pose-matrix", "2,0,0,0,0,2,0,0,0,0,2,0,0,0,0,1", NULL};
    expect_refused(scaled, "not orthonormal", __LINE__);
}

/* A temporary folder of this test's own (removed by rm_dir). */
static int temp_dir(char *out, size_t cap)
{
    snprintf(out, cap, "/tmp/sp-entry-XXXXXX");
    return mkdtemp(out) ? 0 : -1;
}

static void rm_dir(const char *dir)
{
    char cmd[PATH_MAX + 16];
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", dir);
    if (system(cmd) != 0)
        printf("    could not remove %s\n", dir);
}

static int write_text_file(const char *path, const char *text)
{
    FILE *f = fopen(path, "w");
    if (!f)
        return -1;
    int bad = fputs(text, f) < 0;
    return fclose(f) || bad ? -1 : 0;
}

TEST(entry_client_scene_refuses_a_degrees_yaw_before_sending_without_crashing)
{
    char dir[64], boxes[128];
    REQUIRE(temp_dir(dir, sizeof dir) == 0);
    snprintf(boxes, sizeof boxes, "%s/boxes.json", dir);
    REQUIRE(write_text_file(boxes, "{\"boxes\": [{\"centre\": [0, 0.4, 0], \"size\": [0.5, 0.8, "
                                   "0.5], \"yaw\": 90}]}\n") == 0);
    const char *yaw[] = {"scene", CHAIR, "--boxes", boxes, "--endpoint", NOWHERE,
                         "--timeout", "0.2", "--out", dir, NULL};
    expect_refused(yaw, "yaw: 90 is outside", __LINE__);
    rm_dir(dir);
}

/* The text of out from its first "bad_field: " to the end of that line ("" when none). */
static void refusal_of(const char *out, char *msg, size_t cap)
{
    const char *p = strstr(out, "bad_field: ");
    size_t n = 0;
    if (p)
        while (p[n] && p[n] != '\n')
            n++;
    snprintf(msg, cap, "%.*s", (int)n, p ? p : "");
}

TEST(entry_local_tool_refuses_what_the_daemon_refuses_with_the_same_message)
{
    char out[8192], cout[8192];
    /* flag values, each refused by the protocol's decoder, given to both programs */
    static const char *const flags[][2] = {
        {"--pose-box", "0,0.4,0,0.5,0.8,0.5,90"},   /* degrees where radians are meant */
        {"--box", "0,0.4,0,0.5,0.8,0.5,-400"},      /* the older spelling, same unit */
        {"--pose-box", "0,0.4,0,-0.5,0.8,0.5,0"},   /* negative size */
        {"--pose-matrix", "-1,0,0,0,0,1,0,0,0,0,1,0,0,0,0,1"},
        {"--pose-matrix", "2,0,0,0,0,2,0,0,0,0,2,0,0,0,0,1"},
        {"--top-k", "-3"},
        {"--top-k", "11"},
    };
    for (size_t i = 0; i < sizeof flags / sizeof flags[0]; i++) {
        const char *local[] = {"parse", CHAIR, flags[i][0], flags[i][1], "--out", "/nonexistent",
                               NULL};
        int rc = run_prog("tools/scanparse-local", local, out, sizeof out);
        if (rc == -2)
            return;
        const char *client[] = {"parse", CHAIR, flags[i][0], flags[i][1], "--endpoint", NOWHERE,
                                NULL};
        int crc = run_prog("client/scanparse", client, cout, sizeof cout);
        char lm[512], cm[512];
        refusal_of(out, lm, sizeof lm);
        refusal_of(cout, cm, sizeof cm);
        if (rc != 2 || crc != 2 || !lm[0] || strcmp(lm, cm))
            printf("    %s %s: local exit %d \"%s\", client exit %d \"%s\"\n", flags[i][0],
                   flags[i][1], rc, lm, crc, cm);
        CHECK_INT(rc, 2);
        CHECK_INT(crc, 2);
        CHECK(lm[0] && strcmp(lm, cm) == 0);
    }
    /* the yaw message names the unit and what 90 degrees would be */
    const char *yaw[] = {"parse", CHAIR, "--pose-box", "0,0.4,0,0.5,0.8,0.5,90", NULL};
    CHECK_INT(run_prog("tools/scanparse-local", yaw, out, sizeof out), 2);
    CHECK(strstr(out, "radians; 90 degrees would be 1.5708") != NULL);
    /* integers the protocol cannot even carry, and the local-only --threads */
    const char *seed[] = {"parse", CHAIR, "--seed", "-1", NULL};
    CHECK_INT(run_prog("tools/scanparse-local", seed, out, sizeof out), 2);
    CHECK(strstr(out, "--seed -1: expected an integer 0 .. 9007199254740991") != NULL);
    const char *seed_text[] = {"parse", CHAIR, "--seed", "7x", NULL};
    CHECK_INT(run_prog("tools/scanparse-local", seed_text, out, sizeof out), 2);
    const char *threads[] = {"scene", CHAIR, "--boxes", "tests/data/scenes/office1.boxes.json",
                             "--threads", "-2", NULL};
    CHECK_INT(run_prog("tools/scanparse-local", threads, out, sizeof out), 2);
    CHECK(strstr(out, "--threads -2") != NULL);
    /* a boxes file whose yaw is in degrees: refused as the daemon's scene decoder does */
    char dir[64], boxes[128];
    REQUIRE(temp_dir(dir, sizeof dir) == 0);
    snprintf(boxes, sizeof boxes, "%s/boxes.json", dir);
    REQUIRE(write_text_file(boxes, "{\"boxes\": [{\"centre\": [0, 0.4, 0], \"size\": [0.5, 0.8, "
                                   "0.5], \"yaw\": 90}]}\n") == 0);
    const char *scene[] = {"scene", CHAIR, "--boxes", boxes, "--out", dir, NULL};
    CHECK_INT(run_prog("tools/scanparse-local", scene, out, sizeof out), 2);
    CHECK(strstr(out, "boxes[0].yaw: 90 is outside") != NULL);
    rm_dir(dir);
}

TEST(entry_help_of_every_tool_says_angles_are_radians_and_knows_both_spellings)
{
    char out[16384];
    const char *help[] = {"--help", NULL};
    static const char *const progs[] = {"client/scanparse", "tools/scanparse-local"};
    for (int i = 0; i < 2; i++) {
        int rc = run_prog(progs[i], help, out, sizeof out);
        if (rc == -2)
            continue;
        CHECK_INT(rc, 0);
        CHECK(strstr(out, "RADIANS") != NULL);
        CHECK(strstr(out, "--pose-box") && strstr(out, "--box"));
        CHECK(strstr(out, "--sensor-origin") && strstr(out, "--sensor"));
    }
}

/* ------------------------------------------------------------------ model versions */

/* A copy of models/ (templates, clusters.db, net.weights) in dir. */
static int copy_models(const char *dir)
{
    char cmd[PATH_MAX * 2];
    snprintf(cmd, sizeof cmd, "mkdir -p '%s' && cp -R models/templates '%s/' && "
             "cp models/clusters.db models/net.weights '%s/'", dir, dir, dir);
    return system(cmd) == 0 ? 0 : -1;
}

/* sp_models_version of the folder, into out ("" when it does not load). */
static void version_of(const char *dir, char *out, size_t cap)
{
    sp_error err = {0};
    sp_models *m = sp_models_load(dir, ".", &err);
    snprintf(out, cap, "%s", m ? sp_models_version(m) : "");
    if (!m)
        printf("    %s: %s\n", dir, err.msg);
    sp_models_destroy(&m);
}

/* The "version: V" line of scanparse-models info DIR, into out ("" when none). */
static void info_version(const char *dir, char *out, size_t cap)
{
    char text[16384];
    const char *args[] = {"info", dir, NULL};
    out[0] = '\0';
    if (run_prog("tools/scanparse-models", args, text, sizeof text) != 0)
        return;
    const char *v = strstr(text, "version: ");
    char word[64];
    if (v && sscanf(v + 9, "%63s", word) == 1)
        snprintf(out, cap, "%s", word);
}

/* Re-saves dir/net.weights with other metadata: the same network, other bytes (and a
 * valid CRC of its own). */
static int resave_net(const char *dir, const char *note)
{
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%s/net.weights", dir);
    sp_error err = {0};
    sp_net *net = sp_net_load(path, &err);
    if (!net)
        return -1;
    int rc = sp_net_set_meta(net, note, &err) || sp_net_save(net, path, &err) ? -1 : 0;
    sp_net_destroy(&net);
    return rc;
}

TEST(entry_model_version_changes_with_any_model_file_and_info_says_the_same)
{
    char root[64], a[128], b[128], c[128], va[64], vb[64], vc[64], ia[64], ib[64], ic[64];
    REQUIRE(temp_dir(root, sizeof root) == 0);
    snprintf(a, sizeof a, "%s/a", root);
    snprintf(b, sizeof b, "%s/b", root);
    snprintf(c, sizeof c, "%s/c", root);
    REQUIRE(copy_models(a) == 0 && copy_models(b) == 0 && copy_models(c) == 0);
    /* b: the same network saved with other metadata; c: the cluster database with another
     * seed; both files valid (their own CRC trailer right), so both load */
    REQUIRE(resave_net(b, "note: another training run") == 0);
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%s/clusters.db", c);
    sp_cdb db;
    sp_error err = {0};
    REQUIRE(sp_cdb_read(path, &db, &err) == 0);
    db.seed += 1;
    CHECK(sp_cdb_write(&db, path, &err) == 0);
    sp_cdb_clear(&db);
    version_of(a, va, sizeof va);
    version_of(b, vb, sizeof vb);
    version_of(c, vc, sizeof vc);
    printf("    versions: %s | %s | %s\n", va, vb, vc);
    CHECK(va[0] && vb[0] && vc[0]);
    CHECK(strcmp(va, vb) != 0); /* the weights changed */
    CHECK(strcmp(va, vc) != 0); /* the cluster database changed */
    CHECK(strcmp(vb, vc) != 0);
    /* a template file changed by one byte (a space) */
    char tpl[PATH_MAX], ta[64];
    snprintf(tpl, sizeof tpl, "%s/templates/mug_plain.json", a);
    FILE *f = fopen(tpl, "a");
    CHECK(f && fputc(' ', f) == ' ');
    if (f)
        fclose(f);
    version_of(a, ta, sizeof ta);
    CHECK(ta[0] && strcmp(ta, va) != 0);
    snprintf(va, sizeof va, "%s", ta);
    /* scanparse-models info prints the very same strings */
    info_version(a, ia, sizeof ia);
    info_version(b, ib, sizeof ib);
    info_version(c, ic, sizeof ic);
    if (ia[0] || ib[0] || ic[0]) {
        CHECK(strcmp(ia, va) == 0);
        CHECK(strcmp(ib, vb) == 0);
        CHECK(strcmp(ic, vc) == 0);
    }
    rm_dir(root);
}

/* ------------------------------------------------------------------ a daemon */

typedef struct {
    pid_t pid;
    char endpoint[64];
    char log[PATH_MAX];
} entry_daemon;

static int entry_free_port(void)
{
    int s = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in sa = {.sin_family = AF_INET, .sin_addr.s_addr = htonl(INADDR_LOOPBACK)};
    socklen_t len = sizeof sa;
    int port = -1;
    if (s >= 0 && bind(s, (struct sockaddr *)&sa, sizeof sa) == 0 &&
        getsockname(s, (struct sockaddr *)&sa, &len) == 0)
        port = ntohs(sa.sin_port);
    if (s >= 0)
        close(s);
    return port;
}

/* Starts BUILD/daemon/scanparsed on a free loopback port with models and collection and
 * waits until it answers ping. 0, 1 when it is not built (skip), -1 when it fails. */
static int entry_daemon_start(entry_daemon *d, const char *models, const char *collection,
                              const char *logdir)
{
    char exe[PATH_MAX], client[PATH_MAX];
    if (entry_binary("daemon/scanparsed", exe, sizeof exe) ||
        entry_binary("client/scanparse", client, sizeof client))
        return 1;
    int port = entry_free_port();
    if (port < 0)
        return -1;
    snprintf(d->endpoint, sizeof d->endpoint, "tcp://127.0.0.1:%d", port);
    snprintf(d->log, sizeof d->log, "%s/daemon.log", logdir);
    fflush(stdout);
    d->pid = fork();
    if (d->pid == 0) {
        FILE *lf = freopen(d->log, "w", stderr);
        (void)lf;
        execl(exe, exe, "--endpoint", d->endpoint, "--models", models, "--collection",
              collection, "--workers", "1", (char *)NULL);
        _exit(127);
    }
    if (d->pid < 0)
        return -1;
    char out[4096];
    const char *ping[] = {"ping", "--endpoint", d->endpoint, "--timeout", "0.5", "--retries", "0",
                          NULL};
    for (int i = 0; i < 240; i++) {
        if (run_prog("client/scanparse", ping, out, sizeof out) == 0)
            return 0;
        int st;
        if (waitpid(d->pid, &st, WNOHANG) == d->pid) {
            d->pid = -1;
            return -1;
        }
    }
    return -1;
}

static int entry_daemon_stop(entry_daemon *d)
{
    if (d->pid <= 0)
        return -1;
    kill(d->pid, SIGTERM);
    int st = -1;
    waitpid(d->pid, &st, 0);
    d->pid = -1;
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

static void print_file(const char *path)
{
    size_t n;
    char *text = sp_read_file(path, 1 << 20, &n, NULL);
    if (text)
        printf("%s\n", text);
    free(text);
}

/* The client's status output, into out; 0 when it answered. */
static int status_text(const entry_daemon *d, char *out, size_t cap)
{
    const char *args[] = {"status", "--endpoint", d->endpoint, "--timeout", "5", NULL};
    return run_prog("client/scanparse", args, out, cap);
}

TEST(entry_daemon_status_and_replies_report_the_models_content_version)
{
    char root[64], dir[128], vi[64], v2[64];
    REQUIRE(temp_dir(root, sizeof root) == 0);
    snprintf(dir, sizeof dir, "%s/models", root);
    REQUIRE(copy_models(dir) == 0);
    info_version(dir, vi, sizeof vi);
    entry_daemon d;
    int rc = entry_daemon_start(&d, dir, root, root);
    if (rc == 1) {
        rm_dir(root);
        return;
    }
    if (rc)
        print_file(d.log);
    REQUIRE(rc == 0);
    char out[16384];
    CHECK_INT(status_text(&d, out, sizeof out), 0);
    CHECK(vi[0] && strstr(out, vi) != NULL); /* status says what info says */
    /* a fit reply carries it too */
    char outdir[160];
    snprintf(outdir, sizeof outdir, "%s/fit", root);
    const char *fit[] = {"fit", CHAIR, "--template", "chair_four_legs", "--starts", "1",
                         "--max-evals", "200", "--endpoint", d.endpoint, "--out", outdir, NULL};
    CHECK_INT(run_prog("client/scanparse", fit, out, sizeof out), 0);
    char tj[PATH_MAX];
    snprintf(tj, sizeof tj, "%s/chair.template.json", outdir);
    size_t n;
    char *json = sp_read_file(tj, 1 << 22, &n, NULL);
    CHECK(json && vi[0] && strstr(json, vi));
    free(json);
    /* new weights, a reload: the version moves, status and info agree again */
    REQUIRE(resave_net(dir, "note: retrained") == 0);
    info_version(dir, v2, sizeof v2);
    CHECK(v2[0] && strcmp(v2, vi) != 0);
    kill(d.pid, SIGHUP);
    int moved = 0;
    for (int i = 0; i < 200 && !moved; i++) {
        if (status_text(&d, out, sizeof out) == 0 && strstr(out, "generation 2"))
            moved = 1;
        else
            nanosleep(&(struct timespec){0, 100000000}, NULL);
    }
    CHECK(moved);
    CHECK(strstr(out, v2) != NULL);
    CHECK_INT(entry_daemon_stop(&d), 0);
    if (sp_test_failures())
        print_file(d.log);
    rm_dir(root);
}
