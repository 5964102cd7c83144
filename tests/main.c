/* main.c - runs every registered test, or those whose name contains an argument, and
 * ends with the line "N passed, N failed". Exit status 0 only when none failed. */
#include "test.h"

#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define MAX_TESTS 1024

static struct {
    const char *name;
    sp_test_fn fn;
} tests[MAX_TESTS];
static int n_tests;
static int current_failures;

void sp_test_register(const char *name, sp_test_fn fn)
{
    if (n_tests == MAX_TESTS) {
        fprintf(stderr, "too many tests (limit %d)\n", MAX_TESTS);
        exit(2);
    }
    tests[n_tests].name = name;
    tests[n_tests].fn = fn;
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

static int cmp_names(const void *a, const void *b)
{
    const char *const *x = a, *const *y = b;
    return strcmp(*x, *y);
}

static int selected(const char *name, int argc, char **argv)
{
    if (argc < 2)
        return 1;
    for (int i = 1; i < argc; i++)
        if (strstr(name, argv[i]))
            return 1;
    return 0;
}

int main(int argc, char **argv)
{
    int passed = 0, failed = 0;
    /* Registration order follows link order; sort so a run reads the same everywhere. */
    qsort(tests, n_tests, sizeof tests[0], cmp_names);
    setvbuf(stdout, NULL, _IOLBF, 0);
    for (int i = 0; i < n_tests; i++) {
        if (!selected(tests[i].name, argc, argv))
            continue;
        struct timespec t0, t1;
        clock_gettime(CLOCK_MONOTONIC, &t0);
        current_failures = 0;
        printf("... %s\n", tests[i].name);
        tests[i].fn();
        clock_gettime(CLOCK_MONOTONIC, &t1);
        double s = (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec);
        if (current_failures) {
            printf("FAIL %s (%.2f s)\n", tests[i].name, s);
            failed++;
        } else {
            printf("ok   %s (%.2f s)\n", tests[i].name, s);
            passed++;
        }
    }
    printf("%d passed, %d failed\n", passed, failed);
    return failed ? 1 : 0;
}
