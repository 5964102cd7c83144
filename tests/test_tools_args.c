/* The offline tools' numeric options (tools/lib/args.h): checked values where atoi made
 * "abc" a 0, and a tool refusing one by name. */
#include <limits.h>
#include <string.h>

#include "args.h"
#include "harness.h"
#include "test.h"

TEST(tool_args_take_whole_numbers_in_range_and_refuse_the_rest)
{
    int n = 7;
    long l = 7;
    uint64_t u = 7;
    float f = 7;
    double d = 7;
    CHECK_INT(sp_arg_int("t", "--n", "12", 0, 100, &n), 0);
    CHECK_INT(n, 12);
    CHECK_INT(sp_arg_int("t", "--n", "abc", 0, 100, &n), -1);
    CHECK_INT(sp_arg_int("t", "--n", "12x", 0, 100, &n), -1);
    CHECK_INT(sp_arg_int("t", "--n", "", 0, 100, &n), -1);
    CHECK_INT(sp_arg_int("t", "--n", "101", 0, 100, &n), -1);
    CHECK_INT(sp_arg_int("t", "--n", "-1", 0, 100, &n), -1);
    CHECK_INT(sp_arg_int("t", "--n", "99999999999", 0, INT_MAX, &n), -1);
    CHECK_INT(n, 12); /* left as it was */
    CHECK_INT(sp_arg_long("t", "--l", "-5", -10, 10, &l), 0);
    CHECK_INT(l, -5);
    CHECK_INT(sp_arg_u64("t", "--seed", "18446744073709551615", &u), 0);
    CHECK(u == UINT64_MAX);
    CHECK_INT(sp_arg_u64("t", "--seed", "-1", &u), -1);
    CHECK_INT(sp_arg_u64("t", "--seed", "18446744073709551616", &u), -1);
    CHECK_INT(sp_arg_float("t", "--lr", "0.25", 0, 1, &f), 0);
    CHECK_NEAR(f, 0.25, 0);
    CHECK_INT(sp_arg_float("t", "--lr", "nan", -1e30, 1e30, &f), -1);
    CHECK_INT(sp_arg_double("t", "--sigma", "1e400", -1e30, 1e30, &d), -1);
    CHECK_INT(sp_arg_double("t", "--sigma", "0.5 ", -1e30, 1e30, &d), -1);
    CHECK_NEAR(d, 7, 0);
}

TEST(tool_with_a_word_for_a_number_fails_naming_the_option)
{
    static char out[4096];
    const char *args[] = {"--per-family", "abc", NULL};
    int rc = harness_run_built("tools/evalrecovery", args, out, sizeof out);
    if (rc == -2)
        return;
    CHECK_INT(rc, 2);
    CHECK(strstr(out, "evalrecovery: --per-family abc: expected a whole number") != NULL);
}
