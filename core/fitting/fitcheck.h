/* fitcheck.h - how well fitting recovers known structure: random instances of a template,
 * synthetic scans of them (complete and cut by a plane), fits, and the volumetric IoU of
 * the fitted boxes against the true ones, plus whether selection among the family's
 * templates picks the generating template. Instances are drawn uniformly within the
 * ranges and kept when they are representable in the normalised frame (every value still
 * in range once the instance is scaled to diagonal 1). The measurement behind issue 2's acceptance
 * tests and tools/fitcheck.
 *
 * Owns: nothing beyond the stats it fills. Promises: deterministic from the seed. */
#ifndef SP_FITCHECK_H
#define SP_FITCHECK_H

#include "fit.h"
#include "template.h"

typedef struct {
    int cases;
    double full_iou_mean, partial_iou_mean;
    int full_pass;       /* cases with IoU >= full_threshold on the complete scan */
    int partial_pass;    /* cases with IoU >= partial_threshold on the cut scan */
    int selected;        /* cases whose complete scan selects the generating template */
    int rivals;          /* other templates of the family competed against */
    double fit_ms_mean;  /* one fit of the generating template, wall clock */
    long evaluations;    /* energy evaluations over all fits */
    char confused_with[SP_NAME_MAX]; /* the rival that won most often, if any */
    long draws;          /* random vectors drawn to get `cases` representable instances */
} sp_fitcheck_stats;

typedef struct {
    int cases;                 /* instances per template (issue 2: 20) */
    size_t points;             /* samples per scan (4000) */
    double noise;              /* of the diagonal (0.005) */
    double cut;                /* share cut away for the partial case (0.3) */
    double full_threshold;     /* 0.85 */
    double partial_threshold;  /* 0.75 */
    uint64_t seed;
    int partial, selection;    /* which parts to run */
    sp_fit_options fit;
} sp_fitcheck_options;

void sp_fitcheck_options_default(sp_fitcheck_options *o);

/* Runs the check for template t against the templates of `family` in catalogue c. */
int sp_fitcheck_template(const sp_catalogue *c, const sp_template *t, const sp_family *family,
                         const sp_fitcheck_options *o, sp_fitcheck_stats *out, sp_error *err);

#endif
