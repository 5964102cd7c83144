/* fit.h - template fitting and template selection (paper sections 3.2.1-3.2.2).
 *
 * Owns: sp_cloud (a scan prepared for fitting: validated, subsampled deterministically,
 * moved into the normalised object frame, stored as structure of arrays) and the fit
 * results. Promises: no I/O, no static state; one seed gives one result bit for bit
 * whatever the thread count; fits of different clouds or templates run side by side.
 *
 * The normalised frame (the frame of template parameters, models/templates/README.md):
 * p_norm = (p - centre) / scale, with centre the middle of the scan's bounding box and
 * scale its diagonal. Fitted boxes are returned in the caller's frame as well. */
#ifndef SP_FIT_H
#define SP_FIT_H

#include <stdatomic.h>
#include <stdint.h>

#include "energy.h"
#include "error.h"
#include "template.h"

#define SP_FIT_MIN_POINTS 8             /* fewer points carry no structure */
#define SP_FIT_DEFAULT_MAX_POINTS 2000
#define SP_FIT_MAX_STARTS 64
#define SP_FIT_COARSE_STRIDE 4
#define SP_FIT_COARSE_MIN_POINTS 250    /* no coarse stage below this many coarse points */
#define SP_FIT_COARSE_SHARE 0.6         /* of each start's evaluations spent coarse */
#define SP_FIT_SUPPORT_CAP 0.05f        /* support: gaps counted up to this (of the diagonal) */
#define SP_FIT_SUPPORT_SLACK 2.0f       /* support: gaps below this many point spacings are 0 */
#define SP_FIT_BOUNDS_TRIM 0.005        /* share of points ignored per side for the bounds */

typedef struct {
    float centre[3];
    float scale;
} sp_frame;

typedef struct {
    size_t n;         /* points kept (at most the budget) */
    size_t n_input;   /* points given */
    float *x, *y, *z; /* normalised frame, owned by the cloud */
    sp_bounds bounds; /* of the kept points, normalised frame, trimmed (SP_FIT_BOUNDS_TRIM) */
    float spacing;    /* median nearest-neighbour distance of the kept points */
    size_t n_coarse;  /* every SP_FIT_COARSE_STRIDE-th kept point, for the first stage of */
    float *xc, *yc, *zc; /* a fit; 0 and NULL when the cloud is too small to thin out */
    sp_frame frame;
} sp_cloud;

/* Validates xyz (n triples: no NaN or infinity, at least SP_FIT_MIN_POINTS, not all at
 * one spot), keeps at most max_points (0: the default) chosen by seed, and normalises.
 * On success the caller owns *out (sp_cloud_clear); on failure nothing is left. */
int sp_cloud_prepare(const float *xyz, size_t n, size_t max_points, uint64_t seed,
                     sp_cloud *out, sp_error *err);
void sp_cloud_clear(sp_cloud *c);
sp_points sp_cloud_points(const sp_cloud *c);

/* Boxes between frames. */
void sp_frame_box_to_caller(const sp_frame *f, const sp_box *in, sp_box *out);
void sp_frame_box_to_normalised(const sp_frame *f, const sp_box *in, sp_box *out);

typedef struct {
    sp_energy_config energy;
    int starts;             /* initialisations per fit, default 4 */
    const double *inits;    /* n_inits start vectors of n_params each (e.g. a family mean) */
    int n_inits;
    double jitter;          /* jittered starts: the default +- jitter * range, default 0.15 */
    double sigma0;          /* CMA-ES step as a fraction of each parameter's range */
    long max_evals;         /* per start; 0: 250 * n_params + 1000. Each start runs a
                               coarse stage (SP_FIT_COARSE_SHARE of it, on the coarse
                               points) then a fine one from the coarse optimum with a
                               quarter of the step: the same answer for half the work */
    int restarts;           /* IPOP restarts per start, default 0 */
    size_t max_points;      /* subsample budget (sp_fit only), default 2000 */
    uint64_t seed;
    float param_cost;       /* selection: score = energy * (1 + param_cost * parameters) */
    float support_weight;   /*   + support_weight * support (below); see sp_fit_result */
    int support_samples;    /* template surface samples for the support term, default 512 */
    const atomic_int *cancel; /* optional: non-zero stops the fit (SP_ECANCELED); polled
                                 once per CMA-ES generation of every start */
} sp_fit_options;

void sp_fit_options_default(sp_fit_options *o);

typedef struct {
    const sp_template *tmpl;
    int n_params;
    double params[SP_TEMPLATE_MAX_PARAMS]; /* normalised frame */
    int n_boxes;
    sp_box boxes[SP_TEMPLATE_MAX_NODES];   /* caller's frame, one per template node */
    sp_energy_terms terms;                 /* of the best start */
    float support;                         /* unsupported share of the template's exposed
                                              surface, in [0, 1] (sp_fit_support) */
    double score;                          /* what selection ranks: terms.total *
                                              (1 + param_cost * n_params) + support_weight
                                              * support. The penalty is relative, as in
                                              BIC's k log n: a richer template must lower
                                              the energy by a share, not an amount. */
    long evaluations;                      /* over all starts */
    int best_start;                        /* 0: template start, then inits, then jitters */
    sp_frame frame;
} sp_fit_result;

/* Fits one template to a prepared cloud: several CMA-ES starts, the lowest energy kept. */
int sp_fit_cloud(const sp_template *t, const sp_cloud *cloud, const sp_fit_options *opt,
                 sp_fit_result *out, sp_error *err);

/* Prepares xyz (n triples, caller's frame) and fits. */
int sp_fit(const sp_template *t, const float *xyz, size_t n, const sp_fit_options *opt,
           sp_fit_result *out, sp_error *err);

/* Fits every template and ranks them by score: results[k] is the fit of templates[k] and
 * order[0] the index of the winner. inits in opt apply only where n_params matches, so
 * callers pass per-template starts through sp_fit_cloud instead. */
int sp_select(const sp_template *const *templates, int n_templates, const float *xyz,
              size_t n, const sp_fit_options *opt, sp_fit_result *results, int *order,
              sp_error *err);

/* The support term of boxes (normalised frame) on a cloud: selection's evidence that
 * every box face the template claims is backed by scan points (a plinth where a dresser
 * stands on feet is not). Template surfaces are sampled deterministically; faces buried in
 * other boxes are skipped. Returns -1 without memory. */
float sp_fit_support(const sp_box *boxes, int n_boxes, const sp_cloud *cloud, int samples);

/* The energy of given parameters on a prepared cloud (for inspection and tests). */
int sp_fit_energy(const sp_template *t, const sp_cloud *cloud, const double *params,
                  const sp_energy_config *cfg, sp_energy_terms *out, sp_error *err);

#endif
