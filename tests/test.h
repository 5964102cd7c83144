/* test.h - the one small test framework of scanparse.
 *
 * A test is `TEST(name) { ... }` in any tests/test_*.c file; it registers itself at
 * start-up and tests/main.c runs every registered test (or those whose name contains an
 * argument), each in a process of its own with a time limit (SP_TEST_TIMEOUT seconds,
 * default 120); `TEST_TIMEOUT(name, seconds) { ... }` declares a longer one for a test
 * that needs it. CHECK records a failure and goes on, REQUIRE records it and leaves the
 * test. sp_test_quick() is true under SP_TEST_QUICK=1 (the sanitizer run): statistical
 * tests then run fewer cases, with the same assertions.
 *
 * Tests share nothing in memory (each is a fresh fork of the runner). What several tests
 * read and is slow to make is a fixture of the run (harness_fixture in tests/harness.h):
 * built in the run's directory by the first test that needs it, removed when the run
 * ends. */
#ifndef SP_TEST_H
#define SP_TEST_H

#include <math.h>
#include <stddef.h>
#include <stdio.h>

typedef void (*sp_test_fn)(void);

/* timeout_s: the test's own limit in seconds, 0 for the run's default. */
void sp_test_register(const char *name, sp_test_fn fn, int timeout_s);
void sp_test_failf(const char *file, int line, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
int sp_test_quick(void);
int sp_test_failures(void); /* failures of the running test so far */

#define TEST_TIMEOUT(name, seconds)                                       \
    static void name(void);                                               \
    __attribute__((constructor)) static void name##_register(void)        \
    {                                                                     \
        sp_test_register(#name, name, (seconds));                         \
    }                                                                     \
    static void name(void)

#define TEST(name) TEST_TIMEOUT(name, 0)

#define CHECK(cond)                                                       \
    do {                                                                  \
        if (!(cond))                                                      \
            sp_test_failf(__FILE__, __LINE__, "CHECK(%s)", #cond);        \
    } while (0)

#define REQUIRE(cond)                                                     \
    do {                                                                  \
        if (!(cond)) {                                                    \
            sp_test_failf(__FILE__, __LINE__, "REQUIRE(%s)", #cond);      \
            return;                                                       \
        }                                                                 \
    } while (0)

#define CHECK_NEAR(a, b, tol)                                             \
    do {                                                                  \
        double a_ = (a), b_ = (b);                                        \
        if (!(fabs(a_ - b_) <= (tol)))                                    \
            sp_test_failf(__FILE__, __LINE__, "%s = %g, expected %g +- %g", \
                          #a, a_, b_, (double)(tol));                     \
    } while (0)

#define CHECK_INT(a, b)                                                   \
    do {                                                                  \
        long a_ = (long)(a), b_ = (long)(b);                              \
        if (a_ != b_)                                                     \
            sp_test_failf(__FILE__, __LINE__, "%s = %ld, expected %ld",   \
                          #a, a_, b_);                                    \
    } while (0)

#endif
