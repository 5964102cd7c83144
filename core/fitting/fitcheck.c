#include "fitcheck.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "rng.h"
#include "synth.h"

void sp_fitcheck_options_default(sp_fitcheck_options *o)
{
    memset(o, 0, sizeof *o);
    o->cases = 20;
    o->points = 4000;
    o->noise = 0.005;
    o->cut = 0.3;
    o->full_threshold = 0.85;
    o->partial_threshold = 0.75;
    o->seed = 2018;
    o->partial = 1;
    o->selection = 1;
    sp_fit_options_default(&o->fit);
}

static double now_ms(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return 1e3 * (double)ts.tv_sec + 1e-6 * (double)ts.tv_nsec;
}

/* A random instance as a scan would present it: drawn uniformly within the ranges, then
 * moved into the normalised frame (a real scan is always rescaled to diagonal 1), and
 * drawn again while that puts a value outside its range, since such an instance is not one
 * the template can represent. Returns the draws it took, or 0 when none of
 * FITCHECK_MAX_DRAWS fitted (the last draw is used then). */
#define FITCHECK_MAX_DRAWS 1000
static int random_params(const sp_template *t, sp_rng *r, double *p)
{
    double raw[SP_TEMPLATE_MAX_PARAMS];
    for (int draw = 1; draw <= FITCHECK_MAX_DRAWS; draw++) {
        for (int i = 0; i < t->n_params; i++)
            raw[i] = t->params[i].lo + (t->params[i].hi - t->params[i].lo) * sp_rng_uniform(r);
        if (sp_template_normalise_params(t, raw, p) == 1)
            return draw;
    }
    return 0;
}

/* Fits rivals of the family to the cloud; returns the index of a rival that beats
 * `score`, or -1 when none does. */
static int best_rival(const sp_catalogue *c, const sp_template *t, const sp_family *f,
                      const sp_cloud *cloud, const sp_fit_options *fo, double score,
                      long *evals, sp_error *err, int *rc)
{
    int winner = -1;
    double best = score;
    for (int k = 0; k < f->n_templates; k++) {
        const sp_template *r = &c->templates[f->templates[k]];
        if (r == t)
            continue;
        sp_fit_result res;
        if ((*rc = sp_fit_cloud(r, cloud, fo, &res, err)) != 0)
            return -1;
        *evals += res.evaluations;
        if (res.score < best) {
            best = res.score;
            winner = f->templates[k];
        }
    }
    return winner;
}

int sp_fitcheck_template(const sp_catalogue *c, const sp_template *t, const sp_family *family,
                         const sp_fitcheck_options *o, sp_fitcheck_stats *out, sp_error *err)
{
    int rc = 0;
    memset(out, 0, sizeof *out);
    float *xyz = malloc(3 * o->points * sizeof *xyz);
    int *wins = calloc((size_t)c->n_templates, sizeof *wins);
    if (!xyz || !wins) {
        rc = sp_fail(err, SP_ENOMEM, "fitcheck: no memory");
        goto done;
    }
    sp_rng r;
    sp_rng_seed(&r, o->seed ^ (uint64_t)strlen(t->name) * 1000003u ^ (uint64_t)t->n_params);
    for (int k = 0; k < family->n_templates; k++)
        out->rivals += &c->templates[family->templates[k]] != t;
    for (int cs = 0; cs < o->cases; cs++) {
        double p[SP_TEMPLATE_MAX_PARAMS];
        sp_box truth[SP_TEMPLATE_MAX_NODES];
        out->draws += random_params(t, &r, p);
        sp_template_instantiate(t, p, truth);
        uint64_t scan_seed = sp_rng_next(&r);
        for (int partial = 0; partial <= (o->partial ? 1 : 0); partial++) {
            size_t n = sp_synth_box_scan(truth, t->n_nodes, o->points, scan_seed, o->noise,
                                         partial ? o->cut : 0.0, xyz);
            sp_cloud cloud;
            if ((rc = sp_cloud_prepare(xyz, n, o->fit.max_points, o->fit.seed, &cloud, err)))
                goto done;
            sp_fit_result res;
            double t0 = now_ms();
            rc = sp_fit_cloud(t, &cloud, &o->fit, &res, err);
            double ms = now_ms() - t0;
            if (rc == 0 && !partial) {
                out->fit_ms_mean += ms / o->cases;
                if (o->selection) {
                    int w = best_rival(c, t, family, &cloud, &o->fit, res.score,
                                       &out->evaluations, err, &rc);
                    if (w < 0 && rc == 0)
                        out->selected++;
                    else if (w >= 0)
                        wins[w]++;
                }
            }
            sp_cloud_clear(&cloud);
            if (rc)
                goto done;
            out->evaluations += res.evaluations;
            double iou = sp_boxes_iou(res.boxes, (size_t)res.n_boxes, truth, (size_t)t->n_nodes);
            if (partial) {
                out->partial_iou_mean += iou / o->cases;
                out->partial_pass += iou >= o->partial_threshold;
            } else {
                out->full_iou_mean += iou / o->cases;
                out->full_pass += iou >= o->full_threshold;
            }
        }
        out->cases++;
    }
    int most = 0;
    for (int k = 0; k < c->n_templates; k++)
        if (wins[k] > most) {
            most = wins[k];
            snprintf(out->confused_with, sizeof out->confused_with, "%s", c->templates[k].name);
        }
done:
    free(xyz);
    free(wins);
    return rc;
}
