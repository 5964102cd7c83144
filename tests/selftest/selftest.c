/* selftest.c - the tests of tests/test_runner.c's subject: a runner (tests/main.c) linked
 * with these instead of the real tests, run as BUILD/tests/selftest/run_selftest. One test
 * passes, one fails a check, one crashes, one hangs, one sleeps past the default limit it
 * declared more than, and two show that a test does not see the memory an earlier one
 * changed. tests/test_runner.c reads what the runner says of each. */
#include "test.h"

#include <signal.h>
#include <time.h>
#include <unistd.h>

static int touched; /* set by selftest_a_changes_memory; the next test must see 0 */

TEST(selftest_a_changes_memory)
{
    touched = 1;
    CHECK(touched == 1);
}

TEST(selftest_b_sees_fresh_memory)
{
    CHECK(touched == 0);
}

TEST(selftest_passes)
{
    CHECK(1 + 1 == 2);
}

TEST(selftest_fails_a_check)
{
    CHECK(1 + 1 == 3);
}

/* The default action, not a sanitizer's handler: the process dies of the signal. */
TEST(selftest_crashes)
{
    signal(SIGSEGV, SIG_DFL);
    raise(SIGSEGV);
}

TEST(selftest_hangs)
{
    for (;;)
        pause();
}

/* Longer than the 1 s the test gives the run's default, shorter than its own 10 s. */
TEST_TIMEOUT(selftest_slow_within_its_own_limit, 10)
{
    struct timespec t = {1, 500000000L};
    while (nanosleep(&t, &t)) {
    }
    CHECK(1);
}
