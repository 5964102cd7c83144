/* cmaes.h - the CMA-ES optimiser (Hansen's covariance matrix adaptation evolution
 * strategy), with box bounds and IPOP restarts.
 *
 * Owns: the search distribution (mean, step size, covariance and its eigensystem), its
 * own seeded generator, the population buffers, the best point ever evaluated and the
 * restart schedule. Promises: no I/O, no static or global state, no exits or aborts;
 * one seed gives one result bit for bit, whatever the number of threads that evaluate
 * candidates (all sampling is serial inside ask, fitness values are taken by index).
 *
 * The algorithm is the (mu/mu_w, lambda)-CMA-ES of Hansen's tutorial ("The CMA
 * Evolution Strategy: A Tutorial", 2016) with its default parameters: mu = lambda/2
 * positive log weights, cumulation paths p_sigma and p_c with the h_sigma stall,
 * rank-one and rank-mu covariance updates, cumulative step-size adaptation, and an
 * eigendecomposition of C refreshed whenever lambda/((c1+cmu)*dim*10) evaluations have
 * passed since the last one (the tutorial's schedule, O(dim^2) work per candidate).
 * As in Hansen's reference code, one generation changes sigma by at most a factor e, and
 * sigma grows by exp(0.2 + c_sigma/d_sigma) when the best quarter of a population shares
 * one f value (flat fitness: selection then says nothing).
 *
 * Bounds are handled by a smooth transformation (Hansen's boundary transformation, as
 * in his reference code): CMA-ES runs unconstrained in a genotype space in which every
 * bounded coordinate is scaled so that [lower, upper] becomes [0, 1]; a genotype value
 * g maps to the phenotype by a map that is the identity on [0.05, 0.95], quadratic on
 * the 5 % margins (reaching the bound with slope zero) and periodic, mirrored, beyond.
 * Every candidate ask returns is therefore inside [lower, upper]. With bounds, sigma0
 * and tol_x are fractions of the box width (upper - lower) of each coordinate, so one
 * sigma0 fits coordinates of very different ranges; without bounds they are in units
 * of x.
 *
 * Use either the ask/tell pair (the caller evaluates candidates, from any number of
 * threads) or sp_cmaes_minimize, which does the loop and evaluates with OpenMP. One
 * sp_cmaes is called from one thread at a time; separate ones are independent. */
#ifndef SP_CMAES_H
#define SP_CMAES_H

#include <stdatomic.h>
#include <stdint.h>

#include "error.h"

/* Guards against sizes whose buffers cannot be allocated or whose counts overflow int. */
#define SP_CMAES_MAX_DIM 10000
#define SP_CMAES_MAX_LAMBDA (1 << 20)

typedef struct sp_cmaes sp_cmaes;

/* Options. Zero is the documented default for every field marked so; set the rest.
 * A zero-initialised struct has target_f = 0, a real target (stop when f <= 0): use
 * -INFINITY for no target. */
typedef struct {
    int dim;                 /* number of variables, 1 .. SP_CMAES_MAX_DIM (required) */
    const double *x0;        /* start point, dim finite values, within bounds (required) */
    double sigma0;           /* initial step size > 0, finite; with bounds a fraction of
                                (upper - lower) per coordinate, else in units of x */
    const double *lower;     /* optional bounds: both NULL, or both dim finite values with */
    const double *upper;     /* lower[i] < upper[i]; x0 may lie on a bound */
    int lambda;              /* population size >= 2; 0 = default 4 + floor(3 ln dim) */
    uint64_t seed;           /* any value, 0 included */
    long max_evals;          /* total evaluation budget over all restarts, >= lambda;
                                0 = default 1000 * (dim + 3)^2. Never exceeded: a run
                                stops with SP_CMAES_BUDGET when the next population would
                                not fit, and a restart whose population would not fit
                                is not made */
    double target_f;         /* stop when best f <= target_f; -INFINITY for none */
    double tol_fun;          /* >= 0; 0 = default 1e-12: a run ends (TOLFUN) when the best
                                f of the last 10 + ceil(30 dim / lambda) generations and
                                all f of the current one span less than tol_fun */
    double tol_x;            /* >= 0; 0 = default 1e-12 * sigma0 (same units as sigma0): a
                                run ends (TOLX) when sigma * sqrt(C_ii) and sigma * |p_c,i|
                                are below tol_x in every coordinate */
    int max_restarts;        /* >= 0; IPOP restarts, each doubling lambda; 0 = none */
    const atomic_int *cancel; /* optional: when *cancel != 0, tell() stops with
                                 SP_CMAES_CANCELED; another thread may set it (a
                                 daemon's cancel request or deadline), so it is atomic
                                 and read with a relaxed load once per generation */
} sp_cmaes_options;

/* Stop reasons. TOLFUN, TOLX, STAGNATION and CONDITION end a run locally and lead to an
 * IPOP restart while restarts and budget remain; TARGET, BUDGET and CANCELED are final.
 * STAGNATION (Hansen's rule): over the last 20 % of the run's generations, but at least
 * 120 + 30 dim / lambda and at most 20000, neither the best nor the median f of the most
 * recent 30 % is better than that of the oldest 30 %. CONDITION: the condition number of
 * C exceeds 1e14. */
enum { SP_CMAES_RUNNING = 0, SP_CMAES_TARGET, SP_CMAES_TOLFUN, SP_CMAES_TOLX, SP_CMAES_STAGNATION,
       SP_CMAES_CONDITION, SP_CMAES_BUDGET, SP_CMAES_CANCELED };

/* Returns a new optimiser, owned by the caller (free with sp_cmaes_destroy), or NULL with
 * err filled in: SP_EINVAL (message naming the field) for bad options, SP_ELIMIT for dim
 * or lambda over their limits, SP_ENOMEM. The options and the arrays they point to are
 * copied; the caller may free them afterwards (except *cancel, which is read in tell). */
sp_cmaes *sp_cmaes_new(const sp_cmaes_options *opt, sp_error *err);
void sp_cmaes_destroy(sp_cmaes **self);          /* frees, sets *self = NULL; NULL-safe */

int sp_cmaes_lambda(const sp_cmaes *s);          /* current population size (grows on restarts) */
int sp_cmaes_dim(const sp_cmaes *s);

/* Returns lambda * dim candidates, row-major, each inside the bounds; owned by s, valid
 * until the next tell or destroy. Asking again before tell returns the same candidates.
 * Returns NULL once the optimiser has stopped. */
const double *sp_cmaes_ask(sp_cmaes *s);

/* Takes the lambda f values of the last ask, by index (f may be any buffer, even one the
 * caller reuses; NaN counts as +INFINITY, the worst value). Returns SP_CMAES_RUNNING or a
 * final stop reason. Restarts (IPOP) happen inside tell when a run ends on a local
 * criterion and restarts and budget remain: then it returns RUNNING and the next ask
 * gives the new, doubled population, sampled again from x0 with sigma0 (C = I); the best
 * point ever seen is kept. A call without a pending ask, with f == NULL, or after a final
 * stop changes nothing and returns the current state. */
int sp_cmaes_tell(sp_cmaes *s, const double *f);

int sp_cmaes_stop(const sp_cmaes *s);            /* SP_CMAES_RUNNING or the final reason */
double sp_cmaes_best(const sp_cmaes *s, double *x); /* best f ever seen (INFINITY before the
                                                       first tell); copies its x (dim values;
                                                       x0 before the first tell) when x != NULL */
long sp_cmaes_evaluations(const sp_cmaes *s);    /* f values told, over all restarts */
int sp_cmaes_restarts(const sp_cmaes *s);        /* IPOP restarts made so far */
double sp_cmaes_sigma(const sp_cmaes *s);        /* current step size (genotype units) */
const char *sp_cmaes_stop_name(int reason);      /* "running", "target", "tolfun", ... */

/* Convenience driver: ask, evaluate the population in parallel with OpenMP
 * (#pragma omp parallel for, schedule(static)), tell, until stop. fn is called from several
 * threads at once; worker is omp_get_thread_num() (in [0, omp_get_max_threads())) so
 * callers can index per-thread scratch. Returns 0 when the run ended on any reason but
 * cancel, SP_ECANCELED (with err filled) when the cancel flag stopped it, or the error
 * of sp_cmaes_new (SP_EINVAL also for fn == NULL). Except on an error of sp_cmaes_new, x_best (dim values) and res receive
 * the best point found, even when canceled; either may be NULL. */
typedef double (*sp_cmaes_fn)(const double *x, void *ctx, int worker);
typedef struct { double f; long evaluations; int restarts; int stop; } sp_cmaes_result;
int sp_cmaes_minimize(const sp_cmaes_options *opt, sp_cmaes_fn fn, void *ctx, double *x_best,
                      sp_cmaes_result *res, sp_error *err);

/* The symmetric eigensolver CMA-ES uses (Householder tridiagonalisation, then implicit
 * QR steps with Wilkinson shifts, in double), public so that tests can check it and other
 * modules can use it. a is n*n row-major and symmetric (only read); on return w holds the
 * n eigenvalues, ascending, and column j of v (n*n row-major) the unit eigenvector of
 * w[j]. work needs n*n + 3n doubles. No allocation. Returns 0, or -1 when the QR steps did
 * not converge within 50 n steps (not seen for finite input). */
int sp_cmaes_symeig(int n, const double *a, double *w, double *v, double *work);

#endif
