/* framesearch.h - the frame of a scan that came without a pose (DESIGN.md 7b): which
 * of the up candidates (core/recovery/frame.h) is up, where the front faces about it, and the unit,
 * chosen with what the method has: the classifier over the turned field and quick fits of
 * the templates.
 *
 * Owns: nothing beyond its scratch (freed before return). Promises: a pure function of the
 * models, the scan and the options (the fits are seeded from the options), so two runs give
 * the same frame; reads the models only, shares nothing between calls. core/recovery/frame.c
 * proposes the hypotheses; this module chooses among them; sp_parse fits the best few. */
#ifndef SP_FRAMESEARCH_H
#define SP_FRAMESEARCH_H

#include "pipeline.h"

#define SP_FRAME_MAX_CHOICES 8

/* One frame hypothesis handed to the full fit. */
typedef struct {
    float pose[16];         /* caller -> canonical (scaled to metres), row-major */
    double log_scale;       /* log of the turned points' diagonal in metres (NAN unscaled) */
    float prior;            /* of its up (core/recovery/frame.h); 1 for a given pose */
    float top;              /* the classifier's belief there: its likeliest template's mass */
} sp_frame_choice;

/* The best distinct turns of the scan (choices, best first, at most o->frame_fits and
 * SP_FRAME_MAX_CHOICES), the frame's up, unit, margins and counts in fr, and the classifier's
 * K probabilities of each choice in prob_out (SP_FRAME_MAX_CHOICES times K floats). Needs a
 * classifier. SP_EINVAL for a scan whose points give no frame; SP_ENOMEM; SP_ECANCELED. */
int sp_frame_search(const sp_models *m, const sp_scan_input *scan, const sp_parse_options *o,
                    sp_parse_frame *fr, sp_frame_choice *choices, int *n_choices,
                    float *prob_out, sp_error *err);

/* How well a turn explains the scan, lower is better: from a fit's energy there, the
 * distance of the fitted parameters from the nearest collection shape's fit of the same
 * template (core/recovery/retrieve.h), the up's prior and the classifier's belief (top). The
 * frame search ranks its quick fits with it and sp_parse its full fits. */
double sp_frame_turn_score(double energy, double dist, float prior, float top);

/* The direction of canonical +Y and the yaw of canonical +Z about it, in the caller's
 * frame, from to_caller (canonical -> caller), into f->up and f->yaw. */
void sp_frame_of_pose(const float to_caller[16], sp_parse_frame *f);

#endif
