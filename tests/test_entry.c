/* The entry points as a new user meets them (issue 16): the client binary, scanparse-local
 * and scanparse-models run as programs of this runner's build folder (so the ASan runner
 * runs the ASan programs), their exit status and messages checked. Tests that need a daemon
 * start the real one on a free loopback port. */
#include <errno.h>
#include <limits.h>
#include <math.h>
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

#include <cJSON.h>

#include "clusterdb.h"
#include "fileio.h"
#include "harness.h"
#include "labelmap.h"
#include "mesh.h"
#include "meshio.h"
#include "net.h"
#include "pipeline.h"
#include "sample.h"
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
    /* the confidence map and the size table change answers too: adding one changes it */
    static const char *const results_files[] = {"calibration.json", "sizes.json"};
    for (int i = 0; i < 2; i++) {
        char from[PATH_MAX], to[PATH_MAX];
        snprintf(from, sizeof from, "models/%s", results_files[i]);
        snprintf(to, sizeof to, "%s/%s", a, results_files[i]);
        if (access(from, R_OK))
            continue;
        REQUIRE(harness_copy_file(from, to) == 0);
        version_of(a, ta, sizeof ta);
        CHECK(ta[0] && strcmp(ta, va) != 0);
        snprintf(va, sizeof va, "%s", ta);
    }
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
    snprintf(tj, sizeof tj, "%s/template.json", outdir);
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

/* ------------------------------------------------------------------ own collections */

/* An axis-aligned box of 12 triangles labelled `label` into m. */
static int add_box(sp_mesh *m, const char *label, const float lo[3], const float hi[3])
{
    static const int quads[6][4] = {{0, 2, 3, 1}, {4, 5, 7, 6}, {0, 1, 5, 4},
                                    {2, 6, 7, 3}, {0, 4, 6, 2}, {1, 3, 7, 5}};
    sp_error err = {0};
    int l = sp_mesh_label(m, label, &err);
    if (l < 0)
        return -1;
    uint32_t v0 = (uint32_t)m->n_vertices;
    for (int k = 0; k < 8; k++)
        if (sp_mesh_add_vertex(m, (k & 1) ? hi[0] : lo[0], (k & 2) ? hi[1] : lo[1],
                               (k & 4) ? hi[2] : lo[2], NULL, &err))
            return -1;
    for (int q = 0; q < 6; q++) {
        const int *c = quads[q];
        if (sp_mesh_add_face(m, v0 + c[0], v0 + c[1], v0 + c[2], l, &err) ||
            sp_mesh_add_face(m, v0 + c[0], v0 + c[2], v0 + c[3], l, &err))
            return -1;
    }
    return 0;
}

static int write_chair_as(const char *path, const char *back, float scale, int z_up);

/* A four-legged chair of boxes whose back is named `back` (an author's own name). */
static int write_chair(const char *path, const char *back)
{
    return write_chair_as(path, back, 1, 0);
}

/* The same chair in another unit (scale: units per metre) and, with z_up, turned +90
 * degrees about +X so that its height lies along +Z (as a Z-up modeller stores it). */
static int write_chair_as(const char *path, const char *back, float scale, int z_up)
{
    sp_mesh m;
    sp_mesh_init(&m);
    int rc = 0;
    float seat_lo[3] = {-0.22f, 0.42f, -0.22f}, seat_hi[3] = {0.22f, 0.47f, 0.22f};
    float back_lo[3] = {-0.22f, 0.47f, -0.22f}, back_hi[3] = {0.22f, 0.9f, -0.18f};
    rc |= add_box(&m, "seat", seat_lo, seat_hi);
    rc |= add_box(&m, back, back_lo, back_hi);
    for (int k = 0; k < 4; k++) {
        float x = (k & 1) ? 0.18f : -0.22f, z = (k & 2) ? 0.18f : -0.22f;
        float lo[3] = {x, 0, z}, hi[3] = {x + 0.04f, 0.42f, z + 0.04f};
        rc |= add_box(&m, "leg", lo, hi);
    }
    for (size_t i = 0; i < m.n_vertices; i++) {
        float *v = m.v + 3 * i, y = v[1], z = v[2];
        v[1] = z_up ? -z : y;
        v[2] = z_up ? y : z;
        for (int a = 0; a < 3; a++)
            v[a] *= scale;
    }
    sp_error err = {0};
    if (!rc && sp_mesh_write(path, &m, &err))
        rc = -1;
    sp_mesh_clear(&m);
    return rc;
}

TEST(entry_buildmodels_checks_part_names_and_the_output_folder_before_any_work)
{
    char dir[64], coll[128], mesh[192], out[16384];
    REQUIRE(temp_dir(dir, sizeof dir) == 0);
    snprintf(coll, sizeof coll, "%s/own", dir);
    snprintf(mesh, sizeof mesh, "%s/chair", coll);
    REQUIRE(mkdir(coll, 0755) == 0 && mkdir(mesh, 0755) == 0);
    snprintf(mesh, sizeof mesh, "%s/chair/c1.obj", coll);
    REQUIRE(write_chair(mesh, "Back_LP") == 0);
    char db[160];
    snprintf(db, sizeof db, "%s/clusters.db", dir);
    /* a group that is not one of the family's labels: refused at once, file and group named */
    const char *build[] = {"--collection", coll, "--out", db, "--points", "500", NULL};
    int rc = run_prog("tools/buildmodels", build, out, sizeof out);
    if (rc == -2) {
        rm_dir(dir);
        return;
    }
    CHECK_INT(rc, 1);
    CHECK(strstr(out, mesh) && strstr(out, "group \"Back_LP\"") &&
          strstr(out, "is not a part label of chair (back, seat, leg, arm)") &&
          strstr(out, "labels.json"));
    CHECK(strstr(out, "[fit]") == NULL && access(db, F_OK) != 0); /* nothing fitted */
    /* the output folder is checked first of all */
    char bad_out[192];
    snprintf(bad_out, sizeof bad_out, "%s/no/such/folder/clusters.db", dir);
    const char *nowhere[] = {"--collection", coll, "--out", bad_out, NULL};
    CHECK_INT(run_prog("tools/buildmodels", nowhere, out, sizeof out), 1);
    CHECK(strstr(out, "does not exist") != NULL);
    /* a malformed labels.json is named */
    char map[192];
    snprintf(map, sizeof map, "%s/labels.json", coll);
    REQUIRE(write_text_file(map, "{\"Back_LP\": 3}\n") == 0);
    CHECK_INT(run_prog("tools/buildmodels", build, out, sizeof out), 1);
    CHECK(strstr(out, "labels.json: entry \"Back_LP\"") != NULL);
    /* with the map the check passes (the fitting that follows is left out: --limit 0 is
     * all, so the run is stopped by an unreadable second shape instead) */
    REQUIRE(write_text_file(map, "{\"Back_LP\": \"back\"}\n") == 0);
    /* a family the templates do not know */
    char stool[192];
    snprintf(stool, sizeof stool, "%s/stool", coll);
    REQUIRE(mkdir(stool, 0755) == 0);
    snprintf(stool, sizeof stool, "%s/stool/s1.obj", coll);
    REQUIRE(write_chair(stool, "back") == 0);
    CHECK_INT(run_prog("tools/buildmodels", build, out, sizeof out), 1);
    CHECK(strstr(out, "family \"stool\" is not one of the templates'") != NULL);
    rm_dir(stool);
    char broken[192];
    snprintf(broken, sizeof broken, "%s/chair/zz_broken.obj", coll);
    REQUIRE(write_text_file(broken, "v 0 0 0\nf 1 2 3\n") == 0);
    CHECK_INT(run_prog("tools/buildmodels", build, out, sizeof out), 1);
    CHECK(strstr(out, "1 part names mapped") && !strstr(out, "Back_LP\" (") &&
          strstr(out, "zz_broken.obj"));
    rm_dir(dir);
}

/* buildmodels --check on DIR: its exit status, the output in out. */
static int check_collection(const char *dir, char *out, size_t cap)
{
    char db[PATH_MAX];
    snprintf(db, sizeof db, "%.3000s.db", dir);
    const char *args[] = {"--collection", dir, "--out", db, "--check", NULL};
    return run_prog("tools/buildmodels", args, out, cap);
}

/* DIR/chair/c1.obj and c2.obj, chairs in the given unit and facing. */
static int chair_collection(const char *dir, float scale, int z_up)
{
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%.3000s/chair", dir);
    if (mkdir(dir, 0755) || mkdir(path, 0755))
        return -1;
    for (int k = 1; k <= 2; k++) {
        snprintf(path, sizeof path, "%.3000s/chair/c%d.obj", dir, k);
        if (write_chair_as(path, "back", scale, z_up))
            return -1;
    }
    return 0;
}

/* "a chair measures LO .. HI m" from models/sizes.json, as buildmodels words it. */
static int chair_size_range(char *out, size_t cap)
{
    char *text = sp_read_file("models/sizes.json", 1 << 20, NULL, NULL);
    cJSON *root = text ? cJSON_Parse(text) : NULL;
    free(text);
    const cJSON *fams = cJSON_GetObjectItemCaseSensitive(root, "families");
    const cJSON *chair = cJSON_GetObjectItemCaseSensitive(fams, "chair");
    const cJSON *lo = cJSON_GetObjectItemCaseSensitive(chair, "min_m"),
                *hi = cJSON_GetObjectItemCaseSensitive(chair, "max_m");
    int rc = cJSON_IsNumber(lo) && cJSON_IsNumber(hi) ? 0 : -1;
    if (!rc)
        snprintf(out, cap, "a chair measures %.2f .. %.2f m", lo->valuedouble, hi->valuedouble);
    cJSON_Delete(root);
    return rc;
}

TEST(entry_buildmodels_warns_of_a_collection_in_millimetres_or_z_up_and_convert_fixes_it)
{
    char dir[64], metres[128], mm[128], zup[128], out[16384], fixed[128], file[192];
    REQUIRE(temp_dir(dir, sizeof dir) == 0);
    snprintf(metres, sizeof metres, "%s/metres", dir);
    snprintf(mm, sizeof mm, "%s/mm", dir);
    snprintf(zup, sizeof zup, "%s/zup", dir);
    REQUIRE(chair_collection(metres, 1, 0) == 0 && chair_collection(mm, 1000, 0) == 0 &&
            chair_collection(zup, 1, 1) == 0);
    /* metres, +Y up: checked, no warning */
    int rc = check_collection(metres, out, sizeof out);
    if (rc == -2) {
        rm_dir(dir);
        return;
    }
    CHECK_INT(rc, 0);
    CHECK(strstr(out, "2 shapes checked; nothing fitted (--check)") && !strstr(out, "warning"));
    /* millimetres: the folder, the family, a file, what was measured and expected (the
     * chair's range as the shipped models/sizes.json has it), the fix */
    char chair_range[96];
    REQUIRE(chair_size_range(chair_range, sizeof chair_range) == 0);
    CHECK_INT(check_collection(mm, out, sizeof out), 0);
    snprintf(file, sizeof file, "e.g. %s/chair/c1.obj", mm);
    CHECK(strstr(out, "warning: ") && strstr(out, mm) && strstr(out, "(family chair, 2 shapes") &&
          strstr(out, file) && strstr(out, "median bounding-box diagonal is 109") &&
          strstr(out, "2 of 2 outside") && strstr(out, chair_range) &&
          strstr(out, "sizes.json") && strstr(out, "they look like millimetres") &&
          strstr(out, "--units mm"));
    CHECK(strstr(out, "Z-up") == NULL);
    /* Z-up: the proportions and the fix */
    CHECK_INT(check_collection(zup, out, sizeof out), 0);
    CHECK(strstr(out, "warning: ") && strstr(out, "(family chair, 2 shapes") &&
          strstr(out, "height along z") && strstr(out, "the meshes look Z-up") &&
          strstr(out, "--up z") && !strstr(out, "millimetres"));
    /* the command the warnings name gives collections that pass, part labels kept */
    snprintf(fixed, sizeof fixed, "%s/mm-fixed", dir);
    const char *conv_mm[] = {"convert", mm, fixed, "--units", "mm", NULL};
    CHECK_INT(run_prog("tools/scanparse-models", conv_mm, out, sizeof out), 0);
    CHECK(strstr(out, "2 meshes from mm to metres") != NULL);
    CHECK_INT(check_collection(fixed, out, sizeof out), 0);
    CHECK(strstr(out, "2 shapes checked") && !strstr(out, "warning"));
    snprintf(fixed, sizeof fixed, "%s/zup-fixed", dir);
    const char *conv_up[] = {"convert", zup, fixed, "--up", "z", NULL};
    CHECK_INT(run_prog("tools/scanparse-models", conv_up, out, sizeof out), 0);
    CHECK_INT(check_collection(fixed, out, sizeof out), 0);
    CHECK(strstr(out, "2 shapes checked") && !strstr(out, "warning"));
    /* turned back exactly: the chair stands on y = 0 with its back at -z again */
    sp_mesh orig, back;
    sp_error err = {0};
    sp_mesh_init(&orig);
    sp_mesh_init(&back);
    snprintf(file, sizeof file, "%s/chair/c1.obj", metres);
    REQUIRE(sp_mesh_read(file, &orig, &err) == 0);
    snprintf(file, sizeof file, "%s/chair/c1.obj", fixed);
    REQUIRE(sp_mesh_read(file, &back, &err) == 0);
    CHECK(orig.n_vertices == back.n_vertices && orig.n_faces == back.n_faces &&
          orig.n_labels == back.n_labels);
    double worst = 0;
    for (size_t i = 0; i < 3 * orig.n_vertices && orig.n_vertices == back.n_vertices; i++)
        worst = fmax(worst, fabs((double)orig.v[i] - back.v[i]));
    CHECK(worst < 1e-5);
    sp_mesh_clear(&orig);
    sp_mesh_clear(&back);
    /* convert refuses what it cannot do: a folder that is there, an unknown unit or axis */
    CHECK_INT(run_prog("tools/scanparse-models", conv_up, out, sizeof out), 1);
    CHECK(strstr(out, "convert writes a new folder") != NULL);
    const char *bad_unit[] = {"convert", zup, "/nowhere", "--units", "ft", NULL};
    CHECK_INT(run_prog("tools/scanparse-models", bad_unit, out, sizeof out), 2);
    CHECK(strstr(out, "--units ft: one of m, cm, mm, in") != NULL);
    const char *same[] = {"convert", zup, "/nowhere", "--up", "z", "--front", "-z", NULL};
    CHECK_INT(run_prog("tools/scanparse-models", same, out, sizeof out), 2);
    CHECK(strstr(out, "the same axis") != NULL);
    rm_dir(dir);
}

TEST(entry_labelmap_maps_names_and_keeps_a_mesh_to_its_family_labels)
{
    char dir[64], path[128];
    REQUIRE(temp_dir(dir, sizeof dir) == 0);
    snprintf(path, sizeof path, "%s/labels.json", dir);
    REQUIRE(write_text_file(path, "{\"Back_LP\": \"back\", \"Screw\": null}\n") == 0);
    sp_labelmap *map = malloc(sizeof *map);
    REQUIRE(map);
    sp_error err = {0};
    REQUIRE(sp_labelmap_read(dir, map, &err) == 0);
    CHECK_INT(map->n, 2);
    sp_catalogue cat;
    REQUIRE(sp_catalogue_load("models/templates", &cat, &err) == 0);
    const sp_family *chair = sp_catalogue_family(&cat, "chair");
    REQUIRE(chair);
    sp_mesh m;
    sp_mesh_init(&m);
    float lo[3] = {0, 0, 0}, hi[3] = {1, 1, 1};
    REQUIRE(add_box(&m, "Back_LP", lo, hi) == 0 && add_box(&m, "Screw", lo, hi) == 0 &&
            add_box(&m, "Cushion", lo, hi) == 0 && add_box(&m, "seat", lo, hi) == 0);
    /* Cushion is neither mapped nor the family's: the check names it */
    CHECK(sp_labelmap_check(map, &m, chair, "x.obj", dir, &err) == SP_EINVAL);
    CHECK(strstr(err.msg, "group \"Cushion\"") != NULL);
    /* what the recovery code does with a retrieved mesh: every face label within the
     * family's range, the mapped ones on their family label */
    sp_labelmap_apply(map, &m);
    REQUIRE(sp_labelmap_restrict(&m, chair, &err) == 0);
    CHECK_INT(m.n_labels, chair->n_labels);
    for (size_t f = 0; f < m.n_faces; f++)
        CHECK(m.face_label[f] >= SP_LABEL_NONE && m.face_label[f] < chair->n_labels);
    CHECK(!strcmp(m.label_names[m.face_label[0]], "back"));   /* Back_LP */
    CHECK_INT(m.face_label[12], SP_LABEL_NONE);               /* Screw: no part */
    CHECK_INT(m.face_label[24], SP_LABEL_NONE);               /* Cushion: not chair's */
    CHECK(!strcmp(m.label_names[m.face_label[36]], "seat"));
    sp_mesh_clear(&m);
    sp_catalogue_clear(&cat);
    free(map);
    rm_dir(dir);
}

TEST(entry_parse_never_gives_a_mesh_label_outside_the_family)
{
    char dir[64], coll[128], mdir[128], mesh[192], cmd[1024], out[8192];
    REQUIRE(temp_dir(dir, sizeof dir) == 0);
    snprintf(coll, sizeof coll, "%s/own", dir);
    snprintf(mdir, sizeof mdir, "%s/models", dir);
    snprintf(mesh, sizeof mesh, "%s/chair", coll);
    REQUIRE(mkdir(coll, 0755) == 0 && mkdir(mesh, 0755) == 0 && mkdir(mdir, 0755) == 0);
    snprintf(mesh, sizeof mesh, "%s/chair/c1.obj", coll);
    REQUIRE(write_chair(mesh, "back") == 0);
    snprintf(cmd, sizeof cmd, "cp -R models/templates '%s/'", mdir);
    REQUIRE(system(cmd) == 0);
    char db[192];
    snprintf(db, sizeof db, "%s/clusters.db", mdir);
    const char *build[] = {"--collection", coll, "--out", db, "--points", "500", "--clusters",
                           "1", "--templates", "models/templates", NULL};
    int rc = run_prog("tools/buildmodels", build, out, sizeof out);
    if (rc == -2) {
        rm_dir(dir);
        return;
    }
    if (rc)
        printf("%s\n", out);
    REQUIRE(rc == 0);
    /* The mesh changes after the build (or the models came from an older buildmodels that
     * did not check): its back is "Back_LP" now, which chair does not have. */
    REQUIRE(write_chair(mesh, "Back_LP") == 0);
    sp_mesh m;
    sp_mesh_init(&m);
    sp_error err = {0};
    REQUIRE(sp_mesh_read(mesh, &m, &err) == 0);
    sp_samples smp;
    REQUIRE(sp_sample_surface(&m, 1500, 7, &smp, &err) == 0);
    sp_mesh_clear(&m);
    for (int pass = 0; pass < 2; pass++) {
        if (pass == 1) { /* and with the collection's labels.json: the back is back again */
            char map[192];
            snprintf(map, sizeof map, "%s/labels.json", coll);
            REQUIRE(write_text_file(map, "{\"Back_LP\": \"back\"}\n") == 0);
        }
        sp_models *models = sp_models_load(mdir, coll, &err);
        if (!models)
            printf("    %s\n", err.msg);
        REQUIRE(models);
        sp_scan_input scan = {.xyz = smp.xyz, .n = smp.n, .family = "chair"};
        sp_parse_options po;
        sp_parse_options_default(&po);
        po.top_k = 1;
        po.starts = 1;
        sp_parse_result r;
        rc = sp_parse(models, &scan, &po, &r, &err);
        if (rc)
            printf("    %s\n", err.msg);
        CHECK_INT(rc, 0);
        size_t backs = 0;
        CHECK(r.mesh.n_faces > 0);
        CHECK(r.mesh.n_labels <= r.n_labels);
        for (size_t f = 0; f < r.mesh.n_faces; f++) {
            int32_t l = r.mesh.face_label[f];
            CHECK(l >= SP_LABEL_NONE && l < r.n_labels);
            if (l >= 0 && !strcmp(r.label_names[l], "back"))
                backs++;
        }
        CHECK(pass == 0 ? backs == 0 : backs == 12); /* the back box's 12 triangles */
        sp_parse_result_clear(&r);
        sp_models_destroy(&models);
    }
    sp_samples_clear(&smp);
    rm_dir(dir);
}

/* ------------------------------------------------------------------ one result format */

#include <cJSON.h>
#include <dirent.h>

/* Whether a and b have the same keys at every level (arrays: their first elements), the
 * keys named in `skip` aside; the first difference is printed. */
static int same_keys(const cJSON *a, const cJSON *b, const char *where)
{
    if (cJSON_IsObject(a) != cJSON_IsObject(b) || cJSON_IsArray(a) != cJSON_IsArray(b)) {
        printf("    %s: an object or array in one, not in the other\n", where);
        return 0;
    }
    if (cJSON_IsArray(a))
        return !a->child || !b->child || same_keys(a->child, b->child, where);
    if (!cJSON_IsObject(a))
        return 1;
    for (int pass = 0; pass < 2; pass++) {
        const cJSON *x = pass ? b : a, *y = pass ? a : b;
        for (const cJSON *e = x->child; e; e = e->next) {
            char w[256];
            snprintf(w, sizeof w, "%.200s.%.40s", where, e->string);
            const cJSON *o = cJSON_GetObjectItemCaseSensitive(y, e->string);
            if (!o) {
                printf("    %s: only in the %s\n", w, pass ? "second" : "first");
                return 0;
            }
            if (!pass && !same_keys(e, o, w))
                return 0;
        }
    }
    return 1;
}

static cJSON *read_json(const char *dir, const char *name)
{
    char path[PATH_MAX];
    snprintf(path, sizeof path, "%s/%s", dir, name);
    size_t n;
    char *text = sp_read_file(path, 1 << 26, &n, NULL);
    cJSON *j = text ? cJSON_Parse(text) : NULL;
    free(text);
    return j;
}

/* The file names of dir, sorted, one string ("a b c"). */
static void file_list(const char *dir, char *out, size_t cap)
{
    char names[32][64];
    int n = 0;
    DIR *d = opendir(dir);
    struct dirent *e;
    while (d && (e = readdir(d)) && n < 32)
        if (e->d_name[0] != '.')
            snprintf(names[n++], sizeof names[0], "%.63s", e->d_name);
    if (d)
        closedir(d);
    qsort(names, (size_t)n, sizeof names[0], (int (*)(const void *, const void *))strcmp);
    out[0] = '\0';
    for (int i = 0; i < n; i++) {
        size_t len = strlen(out);
        snprintf(out + len, cap - len, "%s%s", i ? " " : "", names[i]);
    }
}

#define DEMO_BOX "-0.0003,-0.0022,-0.0002,0.456,0.739,0.478,1.5708"

TEST(entry_one_result_format_from_the_client_and_the_local_tool)
{
    char root[64], coll[128], cdir[160], ldir[160], out[16384], gen[PATH_MAX];
    if (entry_binary("tools/scanparse-gen", gen, sizeof gen))
        return;
    REQUIRE(temp_dir(root, sizeof root) == 0);
    snprintf(coll, sizeof coll, "%s/collection", root);
    char cmd[PATH_MAX * 2];
    snprintf(cmd, sizeof cmd, "%s --out %s --per-family 200 --seed 2018 --format ply "
             ">/dev/null 2>&1", gen, coll);
    REQUIRE(system(cmd) == 0);
    entry_daemon d;
    int rc = entry_daemon_start(&d, "models", coll, root);
    if (rc == 1) {
        rm_dir(root);
        return;
    }
    REQUIRE(rc == 0);
    /* parse: the same scan and flags through the daemon and locally */
    snprintf(cdir, sizeof cdir, "%s/client", root);
    snprintf(ldir, sizeof ldir, "%s/local", root);
    const char *client[] = {"parse", CHAIR, "--pose-box", DEMO_BOX, "--unscaled", "--seed", "3",
                            "--endpoint", d.endpoint, "--timeout", "60", "--out", cdir, NULL};
    CHECK_INT(run_prog("client/scanparse", client, out, sizeof out), 0);
    const char *local[] = {"parse", CHAIR, "--pose-box", DEMO_BOX, "--unscaled", "--seed", "3",
                           "--models", "models", "--collection", coll, "--out", ldir, NULL};
    CHECK_INT(run_prog("tools/scanparse-local", local, out, sizeof out), 0);
    char fc[512], fl[512];
    file_list(cdir, fc, sizeof fc);
    file_list(ldir, fl, sizeof fl);
    CHECK(strcmp(fc, "boxes.obj boxes.ply mesh.glb mesh.obj mesh.ply points.pcd points.ply "
                     "template.json") == 0);
    if (strcmp(fc, fl))
        printf("    client: %s\n    local:  %s\n", fc, fl);
    CHECK(strcmp(fc, fl) == 0);
    cJSON *a = read_json(cdir, "template.json"), *b = read_json(ldir, "template.json");
    CHECK(a && b && same_keys(a, b, "template.json"));
    if (a && b) {
        const cJSON *ta = cJSON_GetObjectItem(a, "template"), *tb = cJSON_GetObjectItem(b, "template");
        CHECK(ta && tb && cJSON_GetObjectItem(ta, "to_caller") && cJSON_GetObjectItem(ta, "boxes"));
        const char *na = cJSON_GetStringValue(cJSON_GetObjectItem(ta, "name"));
        const char *nb = cJSON_GetStringValue(cJSON_GetObjectItem(tb, "name"));
        printf("    client %s, local %s\n", na ? na : "?", nb ? nb : "?");
        CHECK(na && nb && !strcmp(na, nb));
    }
    cJSON_Delete(a);
    cJSON_Delete(b);
    /* both draw */
    const char *render_c[] = {"render", cdir, NULL}, *render_l[] = {"render", ldir, NULL};
    CHECK_INT(run_prog("client/scanparse", render_c, out, sizeof out), 0);
    CHECK_INT(run_prog("client/scanparse", render_l, out, sizeof out), 0);
    /* a scene: the same folder from both, each object with its fitted boxes */
    const char *boxes = "tests/data/scenes/table_scene_mug_stereo_textured.boxes.json";
    const char *frame = "tests/data/pcl-scans/table_scene_mug_stereo_textured.pcd";
    snprintf(cdir, sizeof cdir, "%s/scene-client", root);
    snprintf(ldir, sizeof ldir, "%s/scene-local", root);
    const char *cs[] = {"scene", frame, "--boxes", boxes, "--endpoint", d.endpoint, "--timeout",
                        "120", "--out", cdir, NULL};
    int crc = run_prog("client/scanparse", cs, out, sizeof out);
    const char *ls[] = {"scene", frame, "--boxes", boxes, "--models", "models", "--collection",
                        coll, "--out", ldir, NULL};
    int lrc = run_prog("tools/scanparse-local", ls, out, sizeof out);
    CHECK_INT(crc, lrc);
    file_list(cdir, fc, sizeof fc);
    file_list(ldir, fl, sizeof fl);
    CHECK(strcmp(fc, "frame.ply objects.json scene.obj scene.ply") == 0);
    CHECK(strcmp(fc, fl) == 0);
    a = read_json(cdir, "objects.json");
    b = read_json(ldir, "objects.json");
    CHECK(a && b && same_keys(a, b, "objects.json"));
    int with_boxes = 0;
    const cJSON *objs = a ? cJSON_GetObjectItem(a, "objects") : NULL, *o;
    cJSON_ArrayForEach(o, objs)
        with_boxes += cJSON_GetArraySize(cJSON_GetObjectItem(o, "boxes")) > 0;
    CHECK(with_boxes > 0);
    cJSON_Delete(a);
    cJSON_Delete(b);
    /* a box where the frame has no points: that object fails, and so does the exit status */
    char bad_boxes[200];
    snprintf(bad_boxes, sizeof bad_boxes, "%s/bad.boxes.json", root);
    REQUIRE(write_text_file(bad_boxes, "{\"boxes\": [{\"centre\": [40, 40, 40], \"size\": "
                                       "[0.3, 0.3, 0.3], \"name\": \"nothing here\"}]}\n") == 0);
    char bdir[200];
    snprintf(bdir, sizeof bdir, "%s/scene-bad", root);
    const char *cb[] = {"scene", frame, "--boxes", bad_boxes, "--endpoint", d.endpoint,
                        "--timeout", "120", "--out", bdir, NULL};
    CHECK_INT(run_prog("client/scanparse", cb, out, sizeof out), 1);
    CHECK(strstr(out, "not every box was parsed") != NULL);
    const char *lb[] = {"scene", frame, "--boxes", bad_boxes, "--models", "models",
                        "--collection", coll, "--out", bdir, NULL};
    CHECK_INT(run_prog("tools/scanparse-local", lb, out, sizeof out), 1);
    CHECK(strstr(out, "not every box was parsed") != NULL);
    /* render draws a scene folder: the frame grey, the objects' meshes and boxes in place */
    const char *rs[] = {"render", cdir, NULL};
    CHECK_INT(run_prog("client/scanparse", rs, out, sizeof out), 0);
    char png[200];
    snprintf(png, sizeof png, "%s/view.png", cdir);
    CHECK(access(png, F_OK) == 0);
    CHECK_INT(entry_daemon_stop(&d), 0);
    if (sp_test_failures())
        print_file(d.log);
    rm_dir(root);
}

/* ------------------------------------------------------------------ work in bulk */

TEST(entry_bulk_parse_of_a_folder_gives_a_folder_each_a_table_and_the_exit_status)
{
    char root[64], scans[128], p[256], out[32768], dst[160];
    REQUIRE(temp_dir(root, sizeof root) == 0);
    snprintf(scans, sizeof scans, "%s/scans", root);
    REQUIRE(mkdir(scans, 0755) == 0);
    size_t n;
    char *chair = sp_read_file(CHAIR, 1 << 20, &n, NULL);
    REQUIRE(chair);
    static const char *const names[] = {"a.pcd", "b.pcd"};
    for (int i = 0; i < 2; i++) {
        snprintf(p, sizeof p, "%s/%s", scans, names[i]);
        FILE *f = fopen(p, "wb");
        CHECK(f && fwrite(chair, 1, n, f) == n);
        if (f)
            fclose(f);
    }
    free(chair);
    snprintf(p, sizeof p, "%s/c.xyz", scans);
    REQUIRE(write_text_file(p, "1 2\n") == 0); /* unreadable: the run goes on, exit != 0 */
    snprintf(dst, sizeof dst, "%s/local", root);
    const char *local[] = {"parse", scans, "--no-mesh", "--out", dst, NULL};
    int rc = run_prog("tools/scanparse-local", local, out, sizeof out);
    if (rc != -2) {
        CHECK_INT(rc, 1);
        CHECK(strstr(out, "2 of 3 done, 1 failed") != NULL);
        for (int i = 0; i < 2; i++) {
            snprintf(p, sizeof p, "%s/%c/template.json", dst, 'a' + i);
            CHECK(access(p, F_OK) == 0);
        }
    }
    /* the client: the same over the daemon, fit and parse alike */
    entry_daemon d;
    rc = entry_daemon_start(&d, "models", root, root);
    if (rc == 1) {
        rm_dir(root);
        return;
    }
    REQUIRE(rc == 0);
    snprintf(dst, sizeof dst, "%s/client", root);
    const char *fit[] = {"fit", scans, "--template", "chair_four_legs", "--starts", "1",
                         "--max-evals", "300", "--endpoint", d.endpoint, "--out", dst, NULL};
    CHECK_INT(run_prog("client/scanparse", fit, out, sizeof out), 3); /* c.xyz: input */
    CHECK(strstr(out, "2 of 3 done, 1 failed") != NULL);
    CHECK(strstr(out, "chair_four_legs") != NULL);
    for (int i = 0; i < 2; i++) {
        snprintf(p, sizeof p, "%s/%c/points.pcd", dst, 'a' + i);
        CHECK(access(p, F_OK) == 0); /* PCD beside PLY */
    }
    /* two good files named one by one: exit 0 */
    char a[256], b[256];
    snprintf(a, sizeof a, "%s/a.pcd", scans);
    snprintf(b, sizeof b, "%s/b.pcd", scans);
    const char *two[] = {"fit", a, b, "--template", "chair_four_legs", "--starts", "1",
                         "--max-evals", "300", "--endpoint", d.endpoint, "--out", dst, NULL};
    CHECK_INT(run_prog("client/scanparse", two, out, sizeof out), 0);
    CHECK(strstr(out, "2 of 2 done, 0 failed") != NULL);
    /* a job longer than the client's timeout: the retry finds it still running. 32 starts
     * take about 5 s on the shared 2-core machine (8 starts converged in about 1 s, so the
     * old 0.3 s timeout raced the job under a full test run); a 1 s timeout leaves a
     * loaded daemon time to answer the retry with job_running. Under ASan the programs
     * are about ten times slower: 8 starts are long enough there, and 32 outlast the
     * daemon's job deadline. */
#ifdef __SANITIZE_ADDRESS__
    const char *starts = "8";
#else
    const char *starts = "32";
#endif
    const char *slow[] = {"fit", CHAIR, "--template", "chair_arms", "--starts", starts,
                          "--max-evals", "400000", "--endpoint", d.endpoint, "--timeout", "1",
                          "--retries", "1", "--out", dst, NULL};
    CHECK_INT(run_prog("client/scanparse", slow, out, sizeof out), 0);
    CHECK(strstr(out, "still running in the daemon") != NULL);
    CHECK_INT(entry_daemon_stop(&d), 0);
    /* nobody there: the first message says so */
    const char *dead[] = {"ping", "--endpoint", d.endpoint, "--timeout", "0.2", "--retries", "1",
                          NULL};
    CHECK_INT(run_prog("client/scanparse", dead, out, sizeof out), 4);
    char want[128];
    snprintf(want, sizeof want, "no daemon answering at %s", d.endpoint);
    const char *first = strstr(out, "scanparse: ");
    CHECK(first && strncmp(first + 11, want, strlen(want)) == 0);
    CHECK(strstr(out, "is scanparsed running?") != NULL);
    rm_dir(root);
}
