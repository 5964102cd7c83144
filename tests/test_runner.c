/* The test runner itself (tests/main.c): run_selftest, the runner linked with
 * tests/selftest/selftest.c, is started with a short default limit, and what it says of a
 * crashing, a hanging, a failing and a passing test is checked, with the final count, the
 * exit status, the substring filter and the in-process mode. */
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include "harness.h"
#include "test.h"

/* Runs run_selftest with args and the environment prefix env; its output into out (cap
 * bytes). Returns its exit status, or -1. */
static int run_selftest(const char *env, const char *args, char *out, size_t cap)
{
    char bin[4096], cmd[8192];
    if (harness_binary("tests/selftest/run_selftest", bin, sizeof bin))
        return -1;
    /* This run's own limits and mode (a sanitizer run's scale) are not the selftest's. */
    snprintf(cmd, sizeof cmd,
             "env -u SP_TEST_TIMEOUT -u SP_TEST_TIMEOUT_SCALE -u SP_TEST_NOFORK %s '%s' %s 2>&1",
             env, bin, args);
    FILE *p = popen(cmd, "r");
    if (!p)
        return -1;
    size_t n = fread(out, 1, cap - 1, p);
    out[n] = '\0';
    int st = pclose(p);
    return st == -1 || !WIFEXITED(st) ? -1 : WEXITSTATUS(st);
}

TEST(runner_names_the_test_that_crashed_or_hung_and_goes_on)
{
    static char out[65536];
    int rc = run_selftest("SP_TEST_TIMEOUT=1", "", out, sizeof out);
    CHECK_INT(rc, 1);
    CHECK(strstr(out, "ok   selftest_passes ("));
    CHECK(strstr(out, "FAIL selftest_fails_a_check ("));
    CHECK(strstr(out, "selftest.c:"));               /* the failed check's place */
    CHECK(strstr(out, "FAIL selftest_crashes (crashed: signal 11"));
    CHECK(strstr(out, "FAIL selftest_hangs (timed out after 1 s"));
    CHECK(strstr(out, "ok   selftest_slow_within_its_own_limit ("));
    CHECK(strstr(out, "ok   selftest_b_sees_fresh_memory ("));
    CHECK(strstr(out, "failed: selftest_crashes selftest_fails_a_check selftest_hangs \n"));
    const char *last = strstr(out, "4 passed, 3 failed\n");
    CHECK(last && last[strlen("4 passed, 3 failed\n")] == '\0');
    if (sp_test_failures())
        printf("    run_selftest said:\n%s", out);
}

TEST(runner_filters_by_substring_and_runs_in_process_on_request)
{
    static char out[16384];
    CHECK_INT(run_selftest("", "passes fresh", out, sizeof out), 0);
    CHECK(strstr(out, "2 passed, 0 failed\n"));
    CHECK(!strstr(out, "selftest_crashes"));
    /* In one process, memory is shared, as a debugger session would see it. */
    CHECK_INT(run_selftest("", "--no-fork selftest_a selftest_b", out, sizeof out), 1);
    CHECK(strstr(out, "FAIL selftest_b_sees_fresh_memory"));
    CHECK(strstr(out, "1 passed, 1 failed\n"));
    CHECK_INT(run_selftest("SP_TEST_TIMEOUT=soon", "passes", out, sizeof out), 2);
    CHECK(strstr(out, "SP_TEST_TIMEOUT=soon: expected whole seconds"));
    CHECK_INT(run_selftest("SP_TEST_TIMEOUT_SCALE=0", "passes", out, sizeof out), 2);
    CHECK_INT(run_selftest("", "--list hangs", out, sizeof out), 0);
    CHECK(!strcmp(out, "selftest_hangs\n"));
    if (sp_test_failures())
        printf("    run_selftest said:\n%s", out);
}
