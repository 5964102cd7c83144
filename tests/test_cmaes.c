/* test_cmaes.c - acceptance tests of the CMA-ES optimiser (core/fitting/cmaes) and the seeded
 * generator it samples with (core/base/rng).
 *
 * The evaluation-count tests compare against the reference of DESIGN.md section 4:
 * median evaluations to reach f < 1e-8 over 11 seeds, default population, sigma0 = 0.5,
 * x0 = all ones (sphere, ellipsoid with condition 1e6) or all zeros (Rosenbrock),
 * measured with two public CMA-ES implementations. A run must stay within 1.25 times it. */
#include "test.h"

#include <limits.h>
#include <math.h>
#include <omp.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "cmaes.h"
#include "error.h"
#include "rng.h"

typedef struct {
    int n;
} problem;

static double sphere(const double *x, void *ctx, int worker)
{
    (void)worker;
    const problem *p = ctx;
    double f = 0.0;
    for (int i = 0; i < p->n; i++)
        f += x[i] * x[i];
    return f;
}

static double ellipsoid(const double *x, void *ctx, int worker)
{
    (void)worker;
    const problem *p = ctx;
    double f = 0.0;
    for (int i = 0; i < p->n; i++)
        f += pow(10.0, 6.0 * i / (p->n - 1)) * x[i] * x[i];
    return f;
}

static double rosenbrock(const double *x, void *ctx, int worker)
{
    (void)worker;
    const problem *p = ctx;
    double f = 0.0;
    for (int i = 0; i < p->n - 1; i++) {
        double a = x[i] * x[i] - x[i + 1], b = 1.0 - x[i];
        f += 100.0 * a * a + b * b;
    }
    return f;
}

/* Evaluations until best f < 1e-8 (target_f = 1e-8), or LONG_MAX when the run ended
 * elsewhere (Rosenbrock's local optimum, without restarts). The loop is ask/tell on one
 * thread: the counts are the same for any thread count (see the determinism test), and
 * cheap functions under OpenMP slow down badly when the machine is shared. */
static long evals_to_target(sp_cmaes_fn fn, int n, double x0_value, double sigma0,
                            uint64_t seed, int max_restarts, int *restarts)
{
    double x0[64];
    for (int i = 0; i < n; i++)
        x0[i] = x0_value;
    problem p = { n };
    sp_cmaes_options o = {
        .dim = n, .x0 = x0, .sigma0 = sigma0, .seed = seed, .target_f = 1e-8,
        .max_restarts = max_restarts,
    };
    sp_cmaes *s = sp_cmaes_new(&o, NULL);
    if (!s)
        return LONG_MAX;
    double *f = NULL;
    int rc = SP_CMAES_RUNNING;
    while (rc == SP_CMAES_RUNNING) {
        const double *x = sp_cmaes_ask(s);
        int lambda = sp_cmaes_lambda(s);
        double *grown = realloc(f, lambda * sizeof *f);   /* lambda grows on restarts */
        if (!grown)
            break;
        f = grown;
        for (int k = 0; k < lambda; k++)
            f[k] = fn(x + (size_t)k * n, &p, 0);
        rc = sp_cmaes_tell(s, f);
    }
    long e = rc == SP_CMAES_TARGET && sp_cmaes_best(s, NULL) <= 1e-8 ? sp_cmaes_evaluations(s)
                                                                    : LONG_MAX;
    if (restarts)
        *restarts = sp_cmaes_restarts(s);
    free(f);
    sp_cmaes_destroy(&s);
    return e;
}

static int compare_longs(const void *a, const void *b)
{
    long x = *(const long *)a, y = *(const long *)b;
    return (x > y) - (x < y);
}

static int n_seeds(void)
{
    return sp_test_quick() ? 5 : 11;
}

static long median_evals(sp_cmaes_fn fn, int n, double x0_value)
{
    long e[11];
    int k = n_seeds();
    for (int s = 0; s < k; s++)
        e[s] = evals_to_target(fn, n, x0_value, 0.5, 1000 + s, 0, NULL);
    qsort(e, k, sizeof e[0], compare_longs);
    return e[k / 2];
}

/* Prints the measured median and its ratio to the reference, one figure per line. */
static void check_median(const char *name, sp_cmaes_fn fn, int n, double x0_value,
                         long reference)
{
    long m = median_evals(fn, n, x0_value);
    if (m == LONG_MAX)
        printf("    %s_n%d_median_evals: never\n", name, n);
    else
        printf("    %s_n%d_median_evals: %ld\n    %s_n%d_ratio_to_reference: %.3f\n", name, n,
               m, name, n, (double)m / reference);
    CHECK(m <= 1.25 * reference);
}

TEST(cmaes_sphere_median_evaluations_within_125pct_of_reference)
{
    check_median("sphere", sphere, 10, 1.0, 1340);
    check_median("sphere", sphere, 20, 1.0, 2520);
}

TEST(cmaes_ellipsoid_median_evaluations_within_125pct_of_reference)
{
    check_median("ellipsoid", ellipsoid, 10, 1.0, 6360);
    check_median("ellipsoid", ellipsoid, 20, 1.0, 20088);
}

TEST(cmaes_rosenbrock_median_evaluations_within_125pct_of_reference)
{
    check_median("rosenbrock", rosenbrock, 10, 0.0, 6440);
    check_median("rosenbrock", rosenbrock, 20, 0.0, 20700);
}

/* Runs n_seeds() IPOP runs (max_restarts 9); checks that every one reaches f < 1e-8 and
 * prints how many restarts they took in all. Returns that number. */
static int check_ipop(const char *name, sp_cmaes_fn fn, int n, double x0_value, double sigma0,
                      uint64_t first_seed)
{
    int reached = 0, restarts = 0;
    for (int s = 0; s < n_seeds(); s++) {
        int r = 0;
        reached += evals_to_target(fn, n, x0_value, sigma0, first_seed + s, 9, &r) != LONG_MAX;
        restarts += r;
    }
    printf("    %s_ipop_n%d_runs_reaching_target: %d of %d\n", name, n, reached, n_seeds());
    printf("    %s_ipop_n%d_restarts_in_all_runs: %d\n", name, n, restarts);
    CHECK_INT(reached, n_seeds());
    return restarts;
}

/* Seeds 3000.. : with the code as written, seed 3003 at N = 10 and 3001 at N = 20 end in
 * the local optimum near (-1, 1, ..., 1) without restarts, so the restarts printed here
 * are the rescue. (Should the code change, the assertion stays valid; the count shows
 * whether it still exercises a restart.) */
TEST(cmaes_rosenbrock_with_ipop_restarts_reaches_target_in_every_run)
{
    check_ipop("rosenbrock", rosenbrock, 10, 0.0, 0.5, 3000);
    check_ipop("rosenbrock", rosenbrock, 20, 0.0, 0.5, 3000);
}

static double rastrigin(const double *x, void *ctx, int worker)
{
    (void)worker;
    const problem *p = ctx;
    double f = 10.0 * p->n;
    for (int i = 0; i < p->n; i++)
        f += x[i] * x[i] - 10.0 * cos(6.283185307179586 * x[i]);
    return f;
}

/* Rosenbrock's local optimum is rare (about 1 run in 60 from zeros): Rastrigin, with a
 * local optimum in every unit cell, shows that restarts with growing populations are what
 * finds the global one. */
TEST(cmaes_ipop_restarts_take_rastrigin_to_its_global_optimum)
{
    int restarts = check_ipop("rastrigin", rastrigin, 5, 3.0, 2.0, 1000);
    CHECK(restarts >= n_seeds());
}

/* ---- determinism ---------------------------------------------------------------- */

static int run_with_threads(int threads, uint64_t seed, double *x, sp_cmaes_result *r)
{
    int n = 8;
    double x0[8];
    for (int i = 0; i < n; i++)
        x0[i] = 1.0;
    problem p = { n };
    sp_cmaes_options o = {
        .dim = n, .x0 = x0, .sigma0 = 0.5, .seed = seed, .target_f = -INFINITY,
        .max_evals = 3000, .max_restarts = 2,
    };
    int saved = omp_get_max_threads();
    omp_set_num_threads(threads);
    int rc = sp_cmaes_minimize(&o, rosenbrock, &p, x, r, NULL);
    omp_set_num_threads(saved);
    return rc;
}

TEST(cmaes_same_seed_gives_bit_identical_result_with_1_and_2_threads)
{
    double x1[8], x2[8];
    sp_cmaes_result r1, r2;
    REQUIRE(run_with_threads(1, 42, x1, &r1) == 0);
    REQUIRE(run_with_threads(2, 42, x2, &r2) == 0);
    CHECK(memcmp(x1, x2, sizeof x1) == 0);
    CHECK(memcmp(&r1.f, &r2.f, sizeof r1.f) == 0);
    CHECK_INT(r1.evaluations, r2.evaluations);
    CHECK_INT(r1.stop, r2.stop);
}

TEST(cmaes_different_seeds_give_different_results)
{
    double x1[8], x2[8];
    sp_cmaes_result r1, r2;
    REQUIRE(run_with_threads(2, 42, x1, &r1) == 0);
    REQUIRE(run_with_threads(2, 43, x2, &r2) == 0);
    CHECK(memcmp(x1, x2, sizeof x1) != 0);
    CHECK(r1.f != r2.f);
}

/* ---- bounds --------------------------------------------------------------------- */

/* sum (x_i - c_i)^2 / w_i^2 with the centre and the scales in ctx. */
typedef struct {
    int n;
    const double *c, *w;
} shifted;

static double shifted_sphere(const double *x, void *ctx, int worker)
{
    (void)worker;
    const shifted *p = ctx;
    double f = 0.0;
    for (int i = 0; i < p->n; i++) {
        double d = (x[i] - p->c[i]) / p->w[i];
        f += d * d;
    }
    return f;
}

TEST(cmaes_optimum_outside_box_ends_on_the_bound_with_every_candidate_inside)
{
    enum { N = 4 };
    /* the optimum lies below the lower bound in coordinates 0, 1, above the upper bound
     * in 2, inside in 3; the box widths differ by 1000 */
    double lo[N] = { 0, -5, 10, 0 }, hi[N] = { 1, 5, 1010, 1 };
    double c[N] = { -1, -7, 2000, 0.25 }, w[N] = { 1, 10, 1000, 1 };
    double x0[N] = { 0.5, 0, 500, 1.0 };   /* x0[3] on the upper bound is allowed */
    shifted p = { N, c, w };
    sp_cmaes_options o = {
        .dim = N, .x0 = x0, .sigma0 = 0.3, .lower = lo, .upper = hi, .seed = 7,
        .target_f = -INFINITY,
    };
    sp_error err = {0};
    sp_cmaes *s = sp_cmaes_new(&o, &err);
    REQUIRE(s);
    long outside = 0;
    double f[64];
    while (sp_cmaes_stop(s) == SP_CMAES_RUNNING) {
        const double *x = sp_cmaes_ask(s);
        int lambda = sp_cmaes_lambda(s);
        REQUIRE(x && lambda <= 64);
        for (int k = 0; k < lambda; k++) {
            for (int i = 0; i < N; i++)
                outside += !(x[k * N + i] >= lo[i] && x[k * N + i] <= hi[i]);
            f[k] = shifted_sphere(x + k * N, &p, 0);
        }
        sp_cmaes_tell(s, f);
    }
    double xb[N];
    sp_cmaes_best(s, xb);
    CHECK_INT(outside, 0);
    CHECK(sp_cmaes_stop(s) != SP_CMAES_BUDGET);
    CHECK_NEAR(xb[0], 0.0, 1e-6);
    CHECK_NEAR(xb[1], -5.0, 1e-5);
    CHECK_NEAR(xb[2], 1010.0, 1e-3);
    CHECK_NEAR(xb[3], 0.25, 1e-5);
    sp_cmaes_destroy(&s);
    CHECK(s == NULL);
}

TEST(cmaes_optimum_inside_box_of_mixed_widths_is_found)
{
    enum { N = 6 };
    double lo[N] = { 0, 0, -100, 0, 1, -1 }, hi[N] = { 1, 1000, 100, 0.01, 2, 1 };
    double c[N] = { 0.3, 700, -42, 0.004, 1.01, 0.99 };
    double w[N] = { 1, 1000, 200, 0.01, 1, 2 };   /* scale f to the box widths */
    double x0[N] = { 0.5, 500, 0, 0.005, 1.5, 0 };
    shifted p = { N, c, w };
    sp_cmaes_options o = {
        .dim = N, .x0 = x0, .sigma0 = 0.2, .lower = lo, .upper = hi, .seed = 3,
        .target_f = 1e-14,
    };
    double x[N];
    sp_cmaes_result r;
    REQUIRE(sp_cmaes_minimize(&o, shifted_sphere, &p, x, &r, NULL) == 0);
    CHECK_INT(r.stop, SP_CMAES_TARGET);
    for (int i = 0; i < N; i++)
        CHECK_NEAR(x[i], c[i], 1e-6 * w[i]);
}

/* ---- options and the ask/tell protocol ------------------------------------------ */

/* Expects sp_cmaes_new to fail with code and a message containing field. */
static void expect_rejected(const sp_cmaes_options *o, int code, const char *field)
{
    sp_error err = {0};
    sp_cmaes *s = sp_cmaes_new(o, &err);
    CHECK(s == NULL);
    CHECK_INT(err.code, code);
    if (!strstr(err.msg, field))
        sp_test_failf(__FILE__, __LINE__, "message \"%s\" does not name %s", err.msg, field);
    sp_cmaes_destroy(&s);
}

TEST(cmaes_bad_options_fail_with_the_field_named)
{
    double x0[2] = { 0.5, 0.5 }, lo[2] = { 0, 0 }, hi[2] = { 1, 1 };
    double nan_x0[2] = { 0.5, NAN }, out_x0[2] = { 0.5, 1.5 }, bad_hi[2] = { 1, 0 };
    const sp_cmaes_options good = { .dim = 2, .x0 = x0, .sigma0 = 0.3, .lower = lo, .upper = hi };
    sp_cmaes_options o;

    expect_rejected(NULL, SP_EINVAL, "options");
    o = good, o.dim = 0;
    expect_rejected(&o, SP_EINVAL, "dim");
    o = good, o.dim = SP_CMAES_MAX_DIM + 1;
    expect_rejected(&o, SP_ELIMIT, "dim");
    o = good, o.x0 = NULL;
    expect_rejected(&o, SP_EINVAL, "x0");
    o = good, o.x0 = nan_x0;
    expect_rejected(&o, SP_EINVAL, "x0[1]");
    o = good, o.sigma0 = 0;
    expect_rejected(&o, SP_EINVAL, "sigma0");
    o = good, o.sigma0 = NAN;
    expect_rejected(&o, SP_EINVAL, "sigma0");
    o = good, o.upper = NULL;
    expect_rejected(&o, SP_EINVAL, "upper");
    o = good, o.upper = bad_hi;
    expect_rejected(&o, SP_EINVAL, "lower[1]");
    o = good, o.x0 = out_x0;
    expect_rejected(&o, SP_EINVAL, "x0[1]");
    o = good, o.lambda = 1;
    expect_rejected(&o, SP_EINVAL, "lambda");
    o = good, o.lambda = -3;
    expect_rejected(&o, SP_EINVAL, "lambda");
    o = good, o.max_evals = -1;
    expect_rejected(&o, SP_EINVAL, "max_evals");
    o = good, o.max_evals = 3;       /* less than the default lambda of 6 */
    expect_rejected(&o, SP_EINVAL, "max_evals");
    o = good, o.target_f = NAN;
    expect_rejected(&o, SP_EINVAL, "target_f");
    o = good, o.tol_fun = -1;
    expect_rejected(&o, SP_EINVAL, "tol_fun");
    o = good, o.tol_x = NAN;
    expect_rejected(&o, SP_EINVAL, "tol_x");
    o = good, o.max_restarts = -1;
    expect_rejected(&o, SP_EINVAL, "max_restarts");

    sp_error err = {0};
    sp_cmaes *s = sp_cmaes_new(&good, &err);
    CHECK(s != NULL);
    CHECK_INT(err.code, 0);
    CHECK_INT(sp_cmaes_lambda(s), 4 + (int)floor(3 * log(2.0)));
    sp_cmaes_destroy(&s);
    sp_cmaes_destroy(&s);            /* NULL-safe */
    sp_cmaes_destroy(NULL);
}

TEST(cmaes_ask_tell_used_directly_minimizes_and_keeps_its_protocol)
{
    enum { N = 5 };
    double x0[N] = { 3, -2, 1, 0, 2 };
    problem p = { N };
    sp_cmaes_options o = { .dim = N, .x0 = x0, .sigma0 = 1.0, .lambda = 12, .seed = 11,
                           .target_f = 1e-10 };
    sp_cmaes *s = sp_cmaes_new(&o, NULL);
    REQUIRE(s);
    CHECK(sp_cmaes_best(s, NULL) == INFINITY);
    CHECK_INT(sp_cmaes_lambda(s), 12);
    CHECK_INT(sp_cmaes_tell(s, (double[12]){0}), SP_CMAES_RUNNING);   /* no ask: ignored */
    CHECK_INT(sp_cmaes_evaluations(s), 0);

    double f[12], prev_best = INFINITY;
    int rc = SP_CMAES_RUNNING, monotone = 1;
    while (rc == SP_CMAES_RUNNING) {
        const double *x = sp_cmaes_ask(s);
        REQUIRE(x);
        CHECK(sp_cmaes_ask(s) == x);            /* asking again: the same candidates */
        for (int k = 0; k < 12; k++)
            f[k] = sphere(x + k * N, &p, 0);
        rc = sp_cmaes_tell(s, f);
        double b = sp_cmaes_best(s, NULL);
        monotone &= b <= prev_best;
        prev_best = b;
    }
    CHECK_INT(rc, SP_CMAES_TARGET);
    CHECK(monotone);
    double xb[N];
    double fb = sp_cmaes_best(s, xb);
    CHECK(fb <= 1e-10);
    CHECK_NEAR(sphere(xb, &p, 0), fb, 0.0);
    CHECK_INT(sp_cmaes_evaluations(s) % 12, 0);
    CHECK(sp_cmaes_ask(s) == NULL);             /* stopped: nothing more to ask */
    CHECK_INT(sp_cmaes_tell(s, f), SP_CMAES_TARGET);
    CHECK(strcmp(sp_cmaes_stop_name(rc), "target") == 0);
    CHECK(strcmp(sp_cmaes_stop_name(SP_CMAES_CANCELED), "canceled") == 0);
    sp_cmaes_destroy(&s);
}

TEST(cmaes_nan_fitness_counts_as_worst)
{
    enum { N = 3 };
    double x0[N] = { 1, 1, 1 };
    problem p = { N };
    sp_cmaes_options o = { .dim = N, .x0 = x0, .sigma0 = 0.5, .seed = 5, .target_f = 1e-10 };
    sp_cmaes *s = sp_cmaes_new(&o, NULL);
    REQUIRE(s);
    double f[64];
    int rc = SP_CMAES_RUNNING;
    while (rc == SP_CMAES_RUNNING) {
        const double *x = sp_cmaes_ask(s);
        for (int k = 0; k < sp_cmaes_lambda(s); k++)   /* x_0 > 0 is "infeasible" */
            f[k] = x[k * N] > 0.5 ? NAN : sphere(x + k * N, &p, 0);
        rc = sp_cmaes_tell(s, f);
    }
    CHECK_INT(rc, SP_CMAES_TARGET);
    CHECK(!isnan(sp_cmaes_best(s, NULL)));
    sp_cmaes_destroy(&s);
}

static double cancel_after_100(const double *x, void *ctx, int worker)
{
    (void)worker;
    atomic_int *flag = ctx;
    if (atomic_fetch_add(&flag[1], 1) + 1 >= 100)
        atomic_store(&flag[0], 1);
    return x[0] * x[0] + x[1] * x[1];
}

TEST(cmaes_cancel_flag_stops_with_canceled)
{
    double x0[2] = { 1, 1 };
    atomic_int flag[2] = { 0, 0 };
    sp_cmaes_options o = { .dim = 2, .x0 = x0, .sigma0 = 0.5, .seed = 1,
                           .target_f = -INFINITY, .cancel = &flag[0] };

    /* ask/tell: the tell after the flag is set stops */
    sp_cmaes *s = sp_cmaes_new(&o, NULL);
    REQUIRE(s);
    double f[64] = {0};
    sp_cmaes_ask(s);
    CHECK_INT(sp_cmaes_tell(s, f), SP_CMAES_RUNNING);
    atomic_store(&flag[0], 1);
    sp_cmaes_ask(s);
    CHECK_INT(sp_cmaes_tell(s, f), SP_CMAES_CANCELED);
    CHECK_INT(sp_cmaes_stop(s), SP_CMAES_CANCELED);
    sp_cmaes_destroy(&s);

    /* the driver: returns SP_ECANCELED, still with the best point so far */
    atomic_store(&flag[0], 0);
    sp_error err = {0};
    sp_cmaes_result r;
    double x[2];
    int rc = sp_cmaes_minimize(&o, cancel_after_100, (void *)flag, x, &r, &err);
    CHECK_INT(rc, SP_ECANCELED);
    CHECK_INT(err.code, SP_ECANCELED);
    CHECK_INT(r.stop, SP_CMAES_CANCELED);
    CHECK(r.evaluations >= 100 && r.evaluations < 200);
    CHECK(isfinite(r.f));
    CHECK_NEAR(x[0] * x[0] + x[1] * x[1], r.f, 0.0);
}

TEST(cmaes_budget_stop_never_exceeds_max_evals)
{
    enum { N = 10 };
    double x0[N];
    for (int i = 0; i < N; i++)
        x0[i] = 1.0;
    problem p = { N };
    sp_cmaes_options o = { .dim = N, .x0 = x0, .sigma0 = 0.5, .seed = 9, .target_f = -INFINITY,
                           .max_evals = 1005, .max_restarts = 5 };
    sp_cmaes_result r;
    REQUIRE(sp_cmaes_minimize(&o, ellipsoid, &p, NULL, &r, NULL) == 0);
    CHECK_INT(r.stop, SP_CMAES_BUDGET);
    CHECK(r.evaluations <= 1005);
    CHECK(r.evaluations > 1005 - 10);   /* lambda = 10: the last population that fits ran */
}

/* A constant f ends each run on TolFun after 10 + 30 n / lambda generations; every IPOP
 * restart must double the population, and the last run's local reason is final. */
static double constant(const double *x, void *ctx, int worker)
{
    (void)x, (void)ctx, (void)worker;
    return 1.0;
}

TEST(cmaes_ipop_restarts_double_lambda_until_restarts_are_used)
{
    double x0[3] = { 0, 0, 0 };
    sp_cmaes_options o = { .dim = 3, .x0 = x0, .sigma0 = 1, .seed = 2, .target_f = -INFINITY,
                           .max_restarts = 3 };
    sp_cmaes *s = sp_cmaes_new(&o, NULL);
    REQUIRE(s);
    int lambda0 = sp_cmaes_lambda(s), rc = SP_CMAES_RUNNING;
    double f[1024];
    while (rc == SP_CMAES_RUNNING) {
        int restarts = sp_cmaes_restarts(s);
        REQUIRE(sp_cmaes_lambda(s) == lambda0 << restarts);
        const double *x = sp_cmaes_ask(s);
        for (int k = 0; k < sp_cmaes_lambda(s); k++)
            f[k] = constant(x + 3 * k, NULL, 0);
        rc = sp_cmaes_tell(s, f);
    }
    CHECK_INT(rc, SP_CMAES_TOLFUN);
    CHECK_INT(sp_cmaes_restarts(s), 3);
    CHECK_INT(sp_cmaes_lambda(s), lambda0 * 8);
    sp_cmaes_destroy(&s);
}

/* ---- local stop criteria -------------------------------------------------------- */

typedef struct {
    int n;
    sp_rng rng;
} noise;

static double first_coordinate_only(const double *x, void *ctx, int worker)
{
    (void)ctx, (void)worker;
    return x[0] * x[0];
}

static double pure_noise(const double *x, void *ctx, int worker)
{
    (void)x, (void)worker;
    return sp_rng_uniform(&((noise *)ctx)->rng);
}

/* Runs one ask/tell loop without restarts; returns the stop reason, and the generations. */
static int stop_reason(sp_cmaes_fn fn, void *ctx, int n, double tol_fun, double tol_x,
                       long *gens)
{
    double x0[8] = { 1, 1, 1, 1, 1, 1, 1, 1 }, f[64];
    sp_cmaes_options o = { .dim = n, .x0 = x0, .sigma0 = 0.5, .seed = 21,
                           .target_f = -INFINITY, .tol_fun = tol_fun, .tol_x = tol_x };
    sp_cmaes *s = sp_cmaes_new(&o, NULL);
    if (!s)
        return -1;
    int rc = SP_CMAES_RUNNING;
    *gens = 0;
    while (rc == SP_CMAES_RUNNING) {
        const double *x = sp_cmaes_ask(s);
        for (int k = 0; k < sp_cmaes_lambda(s); k++)
            f[k] = fn(x + k * n, ctx, 0);
        rc = sp_cmaes_tell(s, f);
        ++*gens;
    }
    sp_cmaes_destroy(&s);
    return rc;
}

TEST(cmaes_local_criteria_tolx_tolfun_condition_and_stagnation_each_end_a_run)
{
    problem p = { 4 };
    long g;
    /* sphere: f spans 1e-12 once x ~ 1e-6, so a tol_x of 1e-4 comes first, and the
     * default tol_x (5e-13) comes after tol_fun */
    CHECK_INT(stop_reason(sphere, &p, 4, 0, 1e-4, &g), SP_CMAES_TOLX);
    CHECK_INT(stop_reason(sphere, &p, 4, 0, 0, &g), SP_CMAES_TOLFUN);
    /* only x_0 matters: sigma shrinks on it while the x_1 spread stays, so C's condition
     * grows past 1e14 before f (tol_fun 1e-300) stops changing */
    CHECK_INT(stop_reason(first_coordinate_only, NULL, 2, 1e-300, 1e-300, &g),
              SP_CMAES_CONDITION);
    /* noise: nothing improves; not before the rule's 120 + 30 n / lambda generations */
    noise nz = { .n = 4 };
    sp_rng_seed(&nz.rng, 8);
    CHECK_INT(stop_reason(pure_noise, &nz, 4, 0, 0, &g), SP_CMAES_STAGNATION);
    CHECK(g >= 120 + 30 * 4 / 8);
}

/* ---- the eigensolver ------------------------------------------------------------ */

static void check_eigen(int n, const double *a, double tol)
{
    double *w = malloc(n * sizeof *w), *v = malloc(n * n * sizeof *v);
    double *work = malloc((n * n + 3 * n) * sizeof *work);
    REQUIRE(w && v && work);
    CHECK_INT(sp_cmaes_symeig(n, a, w, v, work), 0);
    double scale = 0, worst_av = 0, worst_vtv = 0;
    for (int i = 0; i < n * n; i++)
        scale = fmax(scale, fabs(a[i]));
    for (int j = 0; j < n; j++) {
        if (j > 0)
            CHECK(w[j - 1] <= w[j]);
        for (int i = 0; i < n; i++) {           /* A v_j = w_j v_j */
            double av = 0;
            for (int k = 0; k < n; k++)
                av += a[i * n + k] * v[k * n + j];
            worst_av = fmax(worst_av, fabs(av - w[j] * v[i * n + j]));
        }
        for (int k = 0; k < n; k++) {           /* V^T V = I */
            double d = 0;
            for (int i = 0; i < n; i++)
                d += v[i * n + j] * v[i * n + k];
            worst_vtv = fmax(worst_vtv, fabs(d - (j == k)));
        }
    }
    CHECK(worst_av <= tol * scale);
    CHECK(worst_vtv <= tol);
    free(w);
    free(v);
    free(work);
}

TEST(cmaes_symeig_diagonalises_random_and_ill_conditioned_matrices)
{
    sp_rng r;
    sp_rng_seed(&r, 17);
    static const int sizes[] = { 1, 2, 3, 7, 20, 40 };
    for (int t = 0; t < 6; t++) {
        int n = sizes[t];
        double *a = malloc(n * n * sizeof *a);
        REQUIRE(a);
        for (int i = 0; i < n; i++)
            for (int j = 0; j <= i; j++)
                a[i * n + j] = a[j * n + i] = sp_rng_gauss(&r);
        check_eigen(n, a, 1e-12);
        free(a);
    }
    /* already diagonal (the reduction has nothing to do), repeated eigenvalues, and
     * entries whose squares would underflow */
    double id[9] = { 2, 0, 0, 0, 2, 0, 0, 0, 2 }, rep[9] = { 2, 1, 1, 1, 2, 1, 1, 1, 2 };
    double tiny[9] = { 3e-200, 1e-200, 0, 1e-200, 2e-200, 1e-200, 0, 1e-200, 1e-200 };
    check_eigen(3, id, 1e-15);
    check_eigen(3, rep, 1e-14);
    check_eigen(3, tiny, 1e-14);

    /* diag(1, 1e4, ..., 1e12) seen through a rotation: eigenvalues must keep their
     * relative accuracy, the smallest included */
    enum { N = 4 };
    double d[N] = { 1e12, 1e8, 1e4, 1 }, a[N * N] = {0}, w[N], v[N * N], work[N * N + 3 * N];
    double c = cos(0.3), s = sin(0.3);
    double q[N * N] = { c, -s, 0, 0, s, c, 0, 0, 0, 0, c, -s, 0, 0, s, c };
    for (int i = 0; i < N; i++)
        for (int j = 0; j < N; j++)
            for (int k = 0; k < N; k++)
                a[i * N + j] += q[i * N + k] * d[k] * q[j * N + k];
    CHECK_INT(sp_cmaes_symeig(N, a, w, v, work), 0);
    CHECK_NEAR(w[0], 1.0, 1e-3);
    CHECK_NEAR(w[3] / 1e12, 1.0, 1e-12);
}

/* ---- rng ------------------------------------------------------------------------ */

TEST(rng_same_seed_gives_same_stream_and_neighbouring_seeds_differ)
{
    sp_rng a, b, c;
    sp_rng_seed(&a, 0);
    sp_rng_seed(&b, 0);
    sp_rng_seed(&c, 1);
    int same = 1, differ = 0;
    for (int i = 0; i < 1000; i++) {
        uint64_t x = sp_rng_next(&a), y = sp_rng_next(&b), z = sp_rng_next(&c);
        same &= x == y;
        differ += x != z;
    }
    CHECK(same);
    CHECK(differ >= 999);
    sp_rng_seed(&a, 5);
    double g1 = sp_rng_gauss(&a);
    sp_rng_seed(&a, 5);                    /* reseeding drops the cached Box-Muller spare */
    CHECK(sp_rng_gauss(&a) == g1);
}

TEST(rng_uniform_is_in_unit_interval_with_mean_one_half)
{
    sp_rng r;
    sp_rng_seed(&r, 123);
    int n = 200000, inside = 1;
    double sum = 0;
    for (int i = 0; i < n; i++) {
        double u = sp_rng_uniform(&r);
        inside &= u >= 0.0 && u < 1.0;
        sum += u;
    }
    CHECK(inside);
    CHECK_NEAR(sum / n, 0.5, 5 * sqrt(1.0 / 12 / n));
    long counts[7] = {0};
    for (int i = 0; i < 70000; i++) {
        uint64_t k = sp_rng_below(&r, 7);
        REQUIRE(k < 7);
        counts[k]++;
    }
    for (int k = 0; k < 7; k++)
        CHECK_NEAR(counts[k], 10000, 500);
    CHECK_INT(sp_rng_below(&r, 0), 0);
}

TEST(rng_gauss_has_mean_zero_variance_one_and_normal_tails)
{
    sp_rng r;
    sp_rng_seed(&r, 99);
    int n = 200000;
    double sum = 0, sum2 = 0, sum4 = 0;
    long beyond2 = 0;
    for (int i = 0; i < n; i++) {
        double z = sp_rng_gauss(&r);
        sum += z;
        sum2 += z * z;
        sum4 += z * z * z * z;
        beyond2 += fabs(z) > 2.0;
    }
    CHECK_NEAR(sum / n, 0.0, 5 / sqrt(n));
    CHECK_NEAR(sum2 / n, 1.0, 5 * sqrt(2.0 / n));
    CHECK_NEAR(sum4 / n, 3.0, 5 * sqrt(96.0 / n));        /* kurtosis of N(0, 1) */
    CHECK_NEAR((double)beyond2 / n, 0.0455, 0.003);       /* P(|z| > 2) */
}
