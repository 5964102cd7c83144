/* main.c - runs every registered test, or those whose name contains an argument, and
 * ends with the line "N passed, N failed". Exit status 0 only when none failed.
 *
 * Each test runs in a process of its own (forked, in its own process group), as libuv's
 * runner does: a test that crashes or hangs is named and counted failed, and the run goes
 * on; no test sees what an earlier one left in memory. A test has SP_TEST_TIMEOUT seconds
 * (default 120), or the longer time it declares with TEST_TIMEOUT; one that runs past it
 * is killed with everything it started (its process group); SP_TEST_TIMEOUT_SCALE=N
 * multiplies every limit (the sanitizer runs). --no-fork (or
 * SP_TEST_NOFORK=1) runs the tests in this process instead, one after another, for a
 * debugger: no timeout then, and a crash ends the run. --list prints the names.
 *
 * Fixtures several tests read (a generated collection, small models) are built once per
 * run in a directory this runner makes, gives to the tests as $SP_TEST_RUN_DIR and
 * removes (tests/harness.h: harness_fixture). */
#include "test.h"

#include <errno.h>
#include <limits.h>
#include <signal.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#define MAX_TESTS 1024
#define DEFAULT_TIMEOUT_S 120
/* The exit status of a test process whose checks failed (a sanitizer's report, an exit()
 * inside the test and a crash read differently). */
#define EXIT_CHECKS_FAILED 3

static struct {
    const char *name;
    sp_test_fn fn;
    int timeout_s; /* 0: the run's default */
} tests[MAX_TESTS];
static int n_tests;
static int current_failures;
static char run_dir[64];

void sp_test_register(const char *name, sp_test_fn fn, int timeout_s)
{
    if (n_tests == MAX_TESTS) {
        fprintf(stderr, "too many tests (limit %d)\n", MAX_TESTS);
        exit(2);
    }
    tests[n_tests].name = name;
    tests[n_tests].fn = fn;
    tests[n_tests].timeout_s = timeout_s;
    n_tests++;
}

void sp_test_failf(const char *file, int line, const char *fmt, ...)
{
    va_list ap;
    fprintf(stdout, "    %s:%d: ", file, line);
    va_start(ap, fmt);
    vfprintf(stdout, fmt, ap);
    va_end(ap);
    fputc('\n', stdout);
    current_failures++;
}

int sp_test_failures(void)
{
    return current_failures;
}

int sp_test_quick(void)
{
    const char *q = getenv("SP_TEST_QUICK");
    return q && *q && strcmp(q, "0") != 0;
}

static void remove_run_dir(void)
{
    char cmd[128];
    if (!run_dir[0] || strncmp(run_dir, "/tmp/sp_tests_", 14) != 0)
        return;
    snprintf(cmd, sizeof cmd, "rm -rf '%s'", run_dir);
    if (system(cmd) != 0)
        fprintf(stderr, "run_tests: could not remove %s\n", run_dir);
}

static int cmp_names(const void *a, const void *b)
{
    const char *const *x = a, *const *y = b;
    return strcmp(*x, *y);
}

static int selected(const char *name, int n_filters, char **filters)
{
    if (n_filters == 0)
        return 1;
    for (int i = 0; i < n_filters; i++)
        if (strstr(name, filters[i]))
            return 1;
    return 0;
}

static double seconds_since(const struct timespec *t0)
{
    struct timespec t1;
    clock_gettime(CLOCK_MONOTONIC, &t1);
    return (double)(t1.tv_sec - t0->tv_sec) + 1e-9 * (double)(t1.tv_nsec - t0->tv_nsec);
}

/* The test's verdict, in the words the FAIL line gives (empty when it passed). */
typedef struct {
    int failed;
    char why[96];
} verdict;

static verdict run_in_process(int i)
{
    verdict v = {0, ""};
    current_failures = 0;
    tests[i].fn();
    v.failed = current_failures != 0;
    return v;
}

/* The test group being run, for the signal handler: an interrupted run takes it along. */
static volatile sig_atomic_t running_group;

static void on_interrupt(int sig)
{
    if (running_group > 0)
        kill(-(pid_t)running_group, SIGKILL);
    signal(sig, SIG_DFL);
    raise(sig);
}

/* Forks the test into a process group of its own and waits at most timeout_s for it.
 * SIGCHLD is blocked here and waited for with sigtimedwait, so the wait ends when the
 * test does, not on a polling tick. */
static verdict run_forked(int i, int timeout_s)
{
    verdict v = {1, ""};
    sigset_t chld, old;
    sigemptyset(&chld);
    sigaddset(&chld, SIGCHLD);
    sigprocmask(SIG_BLOCK, &chld, &old);
    fflush(stdout);
    fflush(stderr);
    pid_t pid = fork();
    if (pid < 0) {
        snprintf(v.why, sizeof v.why, "fork: %s", strerror(errno));
        sigprocmask(SIG_SETMASK, &old, NULL);
        return v;
    }
    if (pid == 0) {
        setpgid(0, 0);
        sigprocmask(SIG_SETMASK, &old, NULL);
        signal(SIGINT, SIG_DFL);
        signal(SIGTERM, SIG_DFL);
        signal(SIGHUP, SIG_DFL);
        current_failures = 0;
        tests[i].fn();
        /* exit, not _exit: the sanitizers' leak check runs at exit, once per test now. */
        exit(current_failures ? EXIT_CHECKS_FAILED : 0);
    }
    setpgid(pid, pid); /* as the child does, so that kill(-pid) works from now on */
    running_group = pid;
    struct timespec end;
    clock_gettime(CLOCK_MONOTONIC, &end);
    end.tv_sec += timeout_s;
    int status = 0, timed_out = 0;
    for (;;) {
        pid_t w = waitpid(pid, &status, WNOHANG);
        if (w == pid)
            break;
        if (w < 0 && errno != EINTR) {
            snprintf(v.why, sizeof v.why, "waitpid: %s", strerror(errno));
            status = -1;
            break;
        }
        struct timespec now, left;
        clock_gettime(CLOCK_MONOTONIC, &now);
        long long ns = (long long)(end.tv_sec - now.tv_sec) * 1000000000LL +
                       (end.tv_nsec - now.tv_nsec);
        if (ns <= 0) {
            timed_out = 1;
            kill(-pid, SIGKILL);
            waitpid(pid, &status, 0);
            break;
        }
        left.tv_sec = (time_t)(ns / 1000000000LL);
        left.tv_nsec = (long)(ns % 1000000000LL);
        sigtimedwait(&chld, NULL, &left); /* returns on SIGCHLD, the time left, or EINTR */
    }
    running_group = 0;
    /* Whatever the test started and left running (a daemon it did not stop) goes too. */
    kill(-pid, SIGKILL);
    sigprocmask(SIG_SETMASK, &old, NULL);
    if (status == -1)
        return v;
    if (timed_out)
        snprintf(v.why, sizeof v.why, "timed out after %d s", timeout_s);
    else if (WIFSIGNALED(status))
        snprintf(v.why, sizeof v.why, "crashed: signal %d, %s", WTERMSIG(status),
                 strsignal(WTERMSIG(status)));
    else if (WIFEXITED(status) && WEXITSTATUS(status) == 0)
        v.failed = 0;
    else if (WIFEXITED(status) && WEXITSTATUS(status) != EXIT_CHECKS_FAILED)
        snprintf(v.why, sizeof v.why, "exited with status %d", WEXITSTATUS(status));
    return v;
}

/* A whole number from 1 on in the environment variable name, or fallback when it is unset;
 * anything else ends the run with a message. */
static int env_count(const char *name, int fallback, const char *what)
{
    const char *s = getenv(name);
    if (!s || !*s)
        return fallback;
    char *end;
    errno = 0;
    long v = strtol(s, &end, 10);
    if (errno || *end || v < 1 || v > INT_MAX / 1000) {
        fprintf(stderr, "run_tests: %s=%s: expected %s, 1 or more\n", name, s, what);
        exit(2);
    }
    return (int)v;
}

static void usage(FILE *f)
{
    fprintf(f, "usage: run_tests [--no-fork] [--list] [SUBSTRING...]\n"
               "  runs the tests whose name contains a SUBSTRING (all without one), each in\n"
               "  its own process with SP_TEST_TIMEOUT seconds (default %d) unless the test\n"
               "  declares more (times SP_TEST_TIMEOUT_SCALE); --no-fork (or SP_TEST_NOFORK=1) runs them in this process\n"
               "  (for a debugger: no timeout), --list prints the names it would run\n",
            DEFAULT_TIMEOUT_S);
}

int main(int argc, char **argv)
{
    int passed = 0, failed = 0, list = 0, n_filters = 0;
    const char *nf = getenv("SP_TEST_NOFORK");
    int no_fork = nf && *nf && strcmp(nf, "0") != 0;
    char **filters = calloc((size_t)argc, sizeof *filters);
    if (!filters)
        return 2;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--no-fork")) {
            no_fork = 1;
        } else if (!strcmp(argv[i], "--list")) {
            list = 1;
        } else if (!strcmp(argv[i], "--help") || !strcmp(argv[i], "-h")) {
            usage(stdout);
            free(filters);
            return 0;
        } else if (argv[i][0] == '-' && argv[i][1] == '-') {
            fprintf(stderr, "run_tests: unknown option %s\n", argv[i]);
            usage(stderr);
            free(filters);
            return 2;
        } else {
            filters[n_filters++] = argv[i];
        }
    }
    int timeout_s = env_count("SP_TEST_TIMEOUT", DEFAULT_TIMEOUT_S, "whole seconds");
    /* The sanitizer runs multiply every limit, a test's own too. */
    int scale = env_count("SP_TEST_TIMEOUT_SCALE", 1, "a whole factor");
    /* Registration order follows link order; sort so a run reads the same everywhere. */
    qsort(tests, (size_t)n_tests, sizeof tests[0], cmp_names);
    setvbuf(stdout, NULL, _IOLBF, 0);
    if (list) {
        for (int i = 0; i < n_tests; i++)
            if (selected(tests[i].name, n_filters, filters))
                printf("%s\n", tests[i].name);
        free(filters);
        return 0;
    }
    snprintf(run_dir, sizeof run_dir, "/tmp/sp_tests_XXXXXX");
    if (!mkdtemp(run_dir)) {
        fprintf(stderr, "run_tests: mkdtemp %s: %s\n", run_dir, strerror(errno));
        free(filters);
        return 2;
    }
    setenv("SP_TEST_RUN_DIR", run_dir, 1);
    signal(SIGINT, on_interrupt);
    signal(SIGTERM, on_interrupt);
    signal(SIGHUP, on_interrupt);
    char *failures = NULL;
    size_t failures_len = 0;
    for (int i = 0; i < n_tests; i++) {
        if (!selected(tests[i].name, n_filters, filters))
            continue;
        struct timespec t0;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        printf("... %s\n", tests[i].name);
        int t = scale * (tests[i].timeout_s > timeout_s ? tests[i].timeout_s : timeout_s);
        verdict v = no_fork ? run_in_process(i) : run_forked(i, t);
        double s = seconds_since(&t0);
        if (v.failed) {
            if (v.why[0])
                printf("FAIL %s (%s; %.2f s)\n", tests[i].name, v.why, s);
            else
                printf("FAIL %s (%.2f s)\n", tests[i].name, s);
            size_t k = strlen(tests[i].name);
            char *grown = realloc(failures, failures_len + k + 2);
            if (grown) {
                failures = grown;
                memcpy(failures + failures_len, tests[i].name, k);
                failures_len += k;
                failures[failures_len++] = ' ';
                failures[failures_len] = '\0';
            }
            failed++;
        } else {
            printf("ok   %s (%.2f s)\n", tests[i].name, s);
            passed++;
        }
    }
    remove_run_dir();
    if (failures)
        printf("failed: %s\n", failures);
    printf("%d passed, %d failed\n", passed, failed);
    free(failures);
    free(filters);
    return failed ? 1 : 0;
}
