/* framesearch.c - the frame search of a scan without a pose (framesearch.h). */
#include "framesearch.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Frame hypotheses (core/frame.h proposes them). The classifier sees every up at four
 * yaws square to its footprint, and its three best ups at the four between (on at most
 * FRAME_FIELD_POINTS points); the best REFINE_BEST turns are tried again REFINE_DEG either
 * side. Every classified turn then gets a quick fit (its top cluster's template, two
 * starts, QUICK_POINTS points), whose energy divided by the up's prior ranks the turns:
 * the classifier was trained on upright scans and is as sure of many a lying turn, while
 * a template fits its own upright shape best. The unit is chosen on the best turn, and the
 * best frame_fits distinct turns get the full fit (top-k clusters); the lowest energy over
 * prior wins. */
#define FRAME_FIELD_POINTS 20000
#define FRAME_MAX_HYP (SP_FRAME_MAX_UPS * SP_FRAME_YAWS + 8)
#define REFINE_BEST 2
#define QUICK_POINTS 500         /* points of a quick fit */
#define QUICK_UPS SP_FRAME_MAX_UPS /* ups whose turns get a quick fit: all */
#define REFINE_DEG 15.0f
#define PI_F 3.14159265358979f

void sp_frame_of_pose(const float to_caller[16], sp_parse_frame *f)
{
    float up[3] = {to_caller[1], to_caller[5], to_caller[9]};
    float front[3] = {to_caller[2], to_caller[6], to_caller[10]};
    float l = sqrtf(up[0] * up[0] + up[1] * up[1] + up[2] * up[2]);
    for (int k = 0; k < 3; k++)
        f->up[k] = l > 0 ? up[k] / l : 0;
    float level[9];
    sp_frame_level(f->up, level);
    float x = level[0] * front[0] + level[1] * front[1] + level[2] * front[2];
    float z = level[6] * front[0] + level[7] * front[1] + level[8] * front[2];
    f->yaw = atan2f(x, z);
}

/* One turn of the scan the classifier looks at. */
typedef struct {
    int up;                 /* index into the up candidates */
    float yaw;
    double log_diag;        /* log of the turned points' bounding-box diagonal (caller units) */
    float top;              /* best allowed, plausible cluster probability */
} hypothesis;


static void make_level_pose(const sp_frame_candidates *fc, int up, float yaw, double scale,
                            const float *xyz, size_t n, float pose[16])
{
    float level[9];
    sp_frame_level(fc->up[up], level);
    sp_frame_pose(level, yaw, scale, xyz, n, pose);
}

static float hypothesis_top(const sp_models *m, const float *prob, const sp_scan_input *s,
                            double log_scale)
{
    int k = sp_net_n_outputs(m->net);
    float top = 0, any = 0;
    for (int c = 0; c < k; c++) {
        if (!sp_models_cluster_serves(m, c, s->family))
            continue;
        any = fmaxf(any, prob[c]);
        if (sp_models_size_plausible(m, c, log_scale))
            top = fmaxf(top, prob[c]);
    }
    return top > 0 ? top : any;
}

static double plausible_mass(const sp_models *m, const float *prob, const sp_scan_input *s,
                             double log_scale)
{
    int k = sp_net_n_outputs(m->net);
    double mass = 0;
    for (int c = 0; c < k; c++)
        if (sp_models_cluster_serves(m, c, s->family) && sp_models_size_plausible(m, c, log_scale))
            mass += prob[c];
    return mass;
}

/* Classifies the turns hyp[from..to) of the scan (sub: at most FRAME_FIELD_POINTS of its
 * points; work: 3 n_sub floats) into prob (K per turn). */
static int classify_turns(const sp_models *m, const sp_frame_candidates *fc, hypothesis *hyp,
                          int from, int to, const float *sub, size_t n_sub, const float *sensor,
                          float *work, float *fields, float *prob, sp_error *err)
{
    size_t ff = sp_models_field_floats(m);
    int k = sp_net_n_outputs(m->net);
    for (int h = from; h < to; h++) {
        float pose[16], sens[3];
        make_level_pose(fc, hyp[h].up, hyp[h].yaw, 1.0, sub, n_sub, pose);
        sp_affine_apply_points(pose, sub, n_sub, work);
        if (sensor)
            sp_affine_apply(pose, sensor, sens);
        sp_bounds b = sp_bounds_of_points(work, n_sub);
        hyp[h].log_diag = log(fmax(sp_bounds_diagonal(&b), 1e-9));
        int rc = sp_models_field(m, work, n_sub, sensor ? sens : NULL, fields + (size_t)(h - from) * ff, err);
        if (rc)
            return rc;
    }
    return sp_models_predict(m, fields, to - from, prob + (size_t)from * k, err);
}

/* The frame of a scan without a pose (core/frame.h): up candidates, yaw hypotheses ranked
 * by the classifier, a refinement of the best, the scale by plausible mass; the caller
 * fits the best few (choices, n_choices, best first). prob_out: the K probabilities of
 * each choice. */
int sp_frame_search(const sp_models *m, const sp_scan_input *scan, const sp_parse_options *o,
                    sp_parse_frame *fr, sp_frame_choice *choices, int *n_choices,
                    float *prob_out, sp_error *err)
{
    int k = sp_net_n_outputs(m->net), rc = 0;
    size_t n = scan->n, n_sub = n, step = 1;
    if (n > FRAME_FIELD_POINTS) {
        step = (n + FRAME_FIELD_POINTS - 1) / FRAME_FIELD_POINTS;
        n_sub = (n + step - 1) / step;
    }
    float *sub = malloc(3 * n_sub * sizeof *sub), *work = malloc(3 * n_sub * sizeof *work);
    size_t ff = sp_models_field_floats(m);
    float *fields = malloc((size_t)FRAME_MAX_HYP * ff * sizeof *fields);
    float *prob = malloc((size_t)FRAME_MAX_HYP * k * sizeof *prob);
    hypothesis *hyp = calloc(FRAME_MAX_HYP, sizeof *hyp);
    if (!sub || !work || !fields || !prob || !hyp) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for the frame hypotheses");
        goto done;
    }
    for (size_t i = 0, j = 0; i < n; i += step, j++)
        memcpy(sub + 3 * j, scan->xyz + 3 * i, 3 * sizeof *sub);
    float given[3];
    if (scan->has_up) {
        memcpy(given, scan->up, sizeof given);
        float l = sqrtf(given[0] * given[0] + given[1] * given[1] + given[2] * given[2]);
        for (int q = 0; q < 3; q++)
            given[q] /= l;
    }
    sp_frame_candidates fc;
    if ((rc = sp_frame_candidates_find(sub, n_sub, scan->has_up ? given : NULL,
                                       scan->has_sensor ? scan->sensor : NULL, &fc, err)))
        goto done;
    /* every up at four yaws square to its footprint, then the best three ups at the four
     * between (round objects have no footprint direction) */
    int nh = 0;
    for (int u = 0; u < fc.n; u++)
        for (int y = 0; y < SP_FRAME_YAWS; y += 2) {
            float yaw = fc.yaw0[u] + 2 * PI_F * (float)y / SP_FRAME_YAWS;
            hyp[nh++] = (hypothesis){.up = u, .yaw = yaw > PI_F ? yaw - 2 * PI_F : yaw};
        }
    const float *sensor = scan->has_sensor ? scan->sensor : NULL;
    if ((rc = classify_turns(m, &fc, hyp, 0, nh, sub, n_sub, sensor, work, fields, prob, err)))
        goto done;
    {
        float up_top[SP_FRAME_MAX_UPS] = {0};
        for (int h = 0; h < nh; h++)
            up_top[hyp[h].up] = fmaxf(up_top[hyp[h].up], fc.prior[hyp[h].up] *
                                      hypothesis_top(m, prob + (size_t)h * k, scan, NAN));
        int n1 = nh;
        for (int r = 0; r < 3 && r < fc.n; r++) {
            int bu = 0;
            for (int u = 1; u < fc.n; u++)
                if (up_top[u] > up_top[bu])
                    bu = u;
            up_top[bu] = -1;
            for (int y = 1; y < SP_FRAME_YAWS; y += 2) {
                float yaw = fc.yaw0[bu] + 2 * PI_F * (float)y / SP_FRAME_YAWS;
                hyp[nh++] = (hypothesis){.up = bu, .yaw = yaw > PI_F ? yaw - 2 * PI_F : yaw};
            }
        }
        if ((rc = classify_turns(m, &fc, hyp, n1, nh, sub, n_sub, sensor, work, fields, prob, err)))
            goto done;
    }
    /* until the unit is chosen (after the turn), size is evidence only when given */
    double log_unit = o->unscaled || o->units == SP_UNITS_AUTO ? NAN : log(sp_units_scale(o->units));

    for (int h = 0; h < nh; h++)
        hyp[h].top = fc.prior[hyp[h].up] *
                     hypothesis_top(m, prob + (size_t)h * k, scan, hyp[h].log_diag + log_unit);
    /* refinement: the best turns again, REFINE_DEG either side */
    int order[FRAME_MAX_HYP];
    int n0 = nh;
    for (int r = 0; r < REFINE_BEST && nh + 2 <= FRAME_MAX_HYP; r++) {
        int best = -1;
        for (int h = 0; h < n0; h++) {
            int taken = 0;
            for (int q = 0; q < r; q++)
                taken |= order[q] == h;
            if (!taken && (best < 0 || hyp[h].top > hyp[best].top))
                best = h;
        }
        if (best < 0)
            break;
        order[r] = best;
        for (int sgn = -1; sgn <= 1; sgn += 2)
            hyp[nh++] = (hypothesis){.up = hyp[best].up,
                                     .yaw = hyp[best].yaw + sgn * REFINE_DEG * PI_F / 180};
    }
    if ((rc = classify_turns(m, &fc, hyp, n0, nh, sub, n_sub, sensor, work, fields, prob, err)))
        goto done;
    for (int h = n0; h < nh; h++)
        hyp[h].top = fc.prior[hyp[h].up] *
                     hypothesis_top(m, prob + (size_t)h * k, scan, hyp[h].log_diag + log_unit);
    /* the best distinct turns, best first */
    for (int h = 0; h < nh; h++)
        order[h] = h;
    for (int i = 1; i < nh; i++)
        for (int j = i; j > 0 && hyp[order[j]].top > hyp[order[j - 1]].top; j--) {
            int t = order[j];
            order[j] = order[j - 1];
            order[j - 1] = t;
        }
    int want = o->frame_fits < 1 ? 1 : o->frame_fits > SP_FRAME_MAX_CHOICES ? SP_FRAME_MAX_CHOICES : o->frame_fits;
    /* the yaw about the best up by a quick fit of each turn's top cluster (two starts,
     * 800 points): the fit's energy tells a chair's front from its side where the
     * classifier, trained on upright scans at any yaw, often does not */
    int ups[QUICK_UPS], n_qu = 0, n_turns = 0, turn[FRAME_MAX_HYP];
    for (int i = 0; i < nh && n_qu < QUICK_UPS; i++) {
        int seen = 0;
        for (int q = 0; q < n_qu; q++)
            seen |= ups[q] == hyp[order[i]].up;
        if (!seen)
            ups[n_qu++] = hyp[order[i]].up;
    }
    double quick[FRAME_MAX_HYP];
    /* the best ups' turns; between ups the energy is weighed by the up's prior */
    for (int i = 0; i < nh; i++)
        for (int q = 0; q < n_qu; q++)
            if (hyp[order[i]].up == ups[q])
                turn[n_turns++] = order[i];
    for (int i = 0; i < n_turns; i++) {
        const hypothesis *h = &hyp[turn[i]];
        const float *ph = prob + (size_t)turn[i] * k;
        int best_c = -1;
        for (int c = 0; c < k; c++)
            if (sp_models_cluster_serves(m, c, scan->family) &&
                sp_models_size_gap(m, c, h->log_diag + log_unit) <= log(SP_MODELS_SIZE_GATE) &&
                (best_c < 0 || ph[c] > ph[best_c]))
                best_c = c;
        quick[turn[i]] = INFINITY;
        if (best_c < 0)
            continue;
        const sp_template *t = sp_catalogue_template(
            &m->catalogue, m->db.template_names[m->db.clusters[best_c].template_index]);
        float pose[16];
        make_level_pose(&fc, h->up, h->yaw, 1.0, sub, n_sub, pose);
        sp_affine_apply_points(pose, sub, n_sub, work);
        sp_cloud cl = {0};
        sp_fit_options fo;
        sp_fit_options_default(&fo);
        fo.starts = 2;
        fo.seed = o->seed;
        fo.cancel = o->cancel;
        fo.inits = m->db.clusters[best_c].mean;
        fo.n_inits = 1;
        sp_fit_result r;
        if ((rc = sp_cloud_prepare(work, n_sub, QUICK_POINTS, o->seed, &cl, err)))
            goto done;
        rc = sp_fit_cloud(t, &cl, &fo, &r, err);
        sp_cloud_clear(&cl);
        if (rc)
            goto done;
        quick[turn[i]] = r.terms.total / fc.prior[h->up];
    }
    for (int i = 1; i < n_turns; i++)
        for (int j = i; j > 0 && quick[turn[j]] < quick[turn[j - 1]]; j--) {
            int t = turn[j];
            turn[j] = turn[j - 1];
            turn[j - 1] = t;
        }
    /* the scale: the unit under which the chosen turn's plausible mass is largest */
    double scale = 1, mass[4] = {0, 0, 0, 0};
    int chosen_unit = SP_UNITS_M;
    if (o->unscaled) {
        snprintf(fr->units, sizeof fr->units, "unscaled");
        snprintf(fr->units_source, sizeof fr->units_source, "given");
    } else if (o->units != SP_UNITS_AUTO) {
        scale = sp_units_scale(o->units);
        chosen_unit = o->units;
        snprintf(fr->units, sizeof fr->units, "%s", sp_units_name(o->units));
        snprintf(fr->units_source, sizeof fr->units_source, "given");
    } else {
        /* on the chosen turn: a wrong turn's probabilities say little about the size */
        for (int u = SP_UNITS_M; u <= SP_UNITS_MM; u++)
            mass[u] = plausible_mass(m, prob + (size_t)turn[0] * k, scan,
                                     hyp[turn[0]].log_diag + log(sp_units_scale((sp_units)u)));
        /* metres win ties: the unit of every ROS message and most files */
        for (int u = SP_UNITS_CM; u <= SP_UNITS_MM; u++)
            if (mass[u] > mass[chosen_unit] + 1e-6)
                chosen_unit = u;
        double second = 0;
        for (int u = SP_UNITS_M; u <= SP_UNITS_MM; u++)
            if (u != chosen_unit)
                second = fmax(second, mass[u]);
        fr->scale_margin = (float)(mass[chosen_unit] - second);
        scale = sp_units_scale((sp_units)chosen_unit);
        snprintf(fr->units, sizeof fr->units, "%s", sp_units_name((sp_units)chosen_unit));
        snprintf(fr->units_source, sizeof fr->units_source, "auto");
    }
    log_unit = o->unscaled ? NAN : log(scale);
    *n_choices = 0;
    int chosen_hyp[SP_FRAME_MAX_CHOICES];
    for (int i = 0; i < n_turns && *n_choices < want; i++) {
        const hypothesis *h = &hyp[turn[i]];
        int near = 0;
        for (int c = 0; c < *n_choices; c++)
            near |= hyp[chosen_hyp[c]].up == h->up &&
                    sp_frame_yaw_error_deg(hyp[chosen_hyp[c]].yaw, h->yaw, 1) < 20;
        if (near)
            continue;
        chosen_hyp[*n_choices] = turn[i];
        sp_frame_choice *c = &choices[(*n_choices)++];
        c->prior = fc.prior[h->up];
        make_level_pose(&fc, h->up, h->yaw, scale, scan->xyz, n, c->pose);
        c->log_scale = h->log_diag + log_unit;
        memcpy(prob_out + (size_t)(*n_choices - 1) * k, prob + (size_t)turn[i] * k,
               (size_t)k * sizeof *prob);
    }
    /* margins against the best of the others */
    const hypothesis *b = &hyp[order[0]];
    float other_up = 0, other_yaw = 0;
    for (int h = 0; h < nh; h++) {
        if (sp_frame_angle_deg(fc.up[hyp[h].up], fc.up[b->up]) > 10)
            other_up = fmaxf(other_up, hyp[h].top);
        else if (sp_frame_yaw_error_deg(hyp[h].yaw, b->yaw, 1) > 20)
            other_yaw = fmaxf(other_yaw, hyp[h].top);
    }
    fr->up_margin = fc.n > 1 ? b->top - other_up : 1;
    fr->yaw_margin = b->top - other_yaw;
    fr->scale = o->unscaled ? 1 : scale;
    fr->n_ups = fc.n;
    fr->n_hypotheses = nh;
    fr->estimated = 1;
    snprintf(fr->up_source, sizeof fr->up_source, "%s", scan->has_up ? "given" : "data");
done:
    free(sub);
    free(work);
    free(fields);
    free(prob);
    free(hyp);
    return rc;
}
