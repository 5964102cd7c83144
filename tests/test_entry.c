/* The entry points as a new user meets them (issue 16): the client binary, scanparse-local
 * and scanparse-models run as programs of this runner's build folder (so the ASan runner
 * runs the ASan programs), their exit status and messages checked. Tests that need a daemon
 * start the real one on a free loopback port. */
#include <errno.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/types.h>
#include <sys/wait.h>
#include <unistd.h>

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
