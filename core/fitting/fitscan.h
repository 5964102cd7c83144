/* fitscan.h - fitting one named template to a scan and labelling its points: what a fit
 * request asks for, as one library call beside sp_parse (pipeline.h), so that a caller
 * (the daemon's fit job, a tool) maps the result instead of assembling the fitter, the
 * cloud preparation and the labelling itself.
 *
 * Owns: sp_fit_scan_result (the fit, the labels and the per-point arrays it allocates).
 * Promises: no I/O, no static state; one seed gives one result bit for bit, as sp_fit. */
#ifndef SP_FITSCAN_H
#define SP_FITSCAN_H

#include <stddef.h>
#include <stdint.h>

#include "error.h"
#include "fit.h"
#include "template.h"

typedef struct {
    sp_fit_result fit;          /* boxes in the caller's frame, parameters, energy, frame */
    /* The template's distinct node labels in node order; each points into the template,
     * which must outlive the result. */
    int n_labels;
    const char *labels[SP_TEMPLATE_MAX_NODES];
    int box_label[SP_TEMPLATE_MAX_NODES];  /* per box (template node): index into labels */
    size_t n_points;
    int32_t *point_boxes;       /* n_points: each point's nearest box (sp_label_nearest_box) */
    int32_t *point_labels;      /* n_points: that box's index into labels */
    double fit_s, label_s;      /* seconds: preparing and fitting, and labelling */
    int points_refused;         /* on failure: 1 when the points themselves were refused
                                   (empty, too few, not finite, all at one spot), 0 when the
                                   fitter was (the template, the options, no memory) */
} sp_fit_scan_result;

void sp_fit_scan_result_init(sp_fit_scan_result *r);
void sp_fit_scan_result_clear(sp_fit_scan_result *r);  /* frees the arrays; init state */

/* Fits t to the n points xyz (caller's frame) with opt (NULL: defaults; opt->max_points
 * is the subsample budget, opt->cancel stops it with SP_ECANCELED), then labels every
 * input point by its nearest fitted box. On success *out (initialised or cleared first)
 * holds the result, owned by the caller (sp_fit_scan_result_clear); on failure its arrays
 * are freed, points_refused says whose fault it was and err what. */
int sp_fit_scan(const sp_template *t, const float *xyz, size_t n, const sp_fit_options *opt,
                sp_fit_scan_result *out, sp_error *err);

#endif
