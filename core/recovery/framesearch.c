/* framesearch.c - the frame search of a scan without a pose (framesearch.h). */
#include "framesearch.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "retrieve.h"

/* The search, in four steps; each step looks at fewer turns, and more closely.
 * 1. Views: the classifier sees every up candidate considered (sp_frame_up_considered: not
 *    one whose prior is far below the best's) at its four turns square to its footprint
 *    (on at most FRAME_FIELD_POINTS points; a half turn's field is the quarter's mirrored,
 *    sp_models_field_half_turn, so only two fields an up are built): which clusters each
 *    turn looks like. The classifier learnt objects facing +Z: a mug seen with its handle
 *    on the wrong side is no mug to it, so a half turn cannot borrow the other's view.
 * 2. Screening: each of those turns (and the two best ups at the four between, for round
 *    objects, which have no footprint direction; or, where the points seen along such an
 *    up are a circle with one thing sticking out, the four that put it on an axis:
 *    sp_frame_protrusion_yaw, taking the up's best view) whose prior times belief is at
 *    least BELIEF_SHARE of the best turn's gets a short fit of its view's most probable
 *    template (SCREEN_POINTS points, one start, a share of the budget).
 * 3. Close look: the CLOSE_TURNS best by the turn score (sp_frame_turn_score: fit energy,
 *    up prior, distance from the collection's shapes, classifier belief) are classified
 *    themselves and fitted again more closely (QUICK_POINTS, CLOSE_STARTS start, the whole
 *    budget).
 *    The best of them is then tried REFINE_DEG either way about its up (a round object's
 *    turns are 45 degrees apart, a footprint's yaw can be a little off).
 * 4. The unit is chosen on the best of them, and the best frame_fits distinct turns go to
 *    sp_parse's full fit, which decides between them by the same score.
 * The classifier was trained on upright scans and is as sure of many a lying turn, and a
 * box-like object fits a box template on any side: the fits, the collection and the
 * classifier together tell the upright turn. The step sizes and the score's weights were
 * chosen on evalposefree's calibration half (--half 0), never on the half it reports:
 * views of one turn per up lost 10 points of family accuracy there; the prior weight 3
 * and the classifier's 0.4 gained 5 points of up accuracy over 1 and 0.2. Views of all
 * four square turns, against two with the half turns borrowing them, raised conditions
 * b-d (567 scans) from family 0.963, up within 5 degrees 0.974, yaw within 20 0.872,
 * part IoU 76.4 to 0.972, 0.988, 0.903, 77.2; screening only the turns of at least half
 * the best belief then to 0.979, 0.995, 0.905, 77.5 (a share of 0.3 changed nothing, 0.7
 * lost yaw: 0.890), and it brought the search's time back to what two views an up took. */
/* The search looks at every n-th point, at most this many: the density of the classifier's
 * own scans (160 x 120 pixels: a few hundred to about 4,000 points) and of evalposefree's,
 * on which every step and weight here was chosen. A depth camera's full 640 x 480 cloud
 * (evalposefree --resolution full, calibration half b-d, 20 shapes per family) was found
 * as well on 4,000 of its points as on 20,000: family 0.951 / 0.949, up within 5 degrees
 * 0.970 / 0.970, yaw within 20 0.866 / 0.862, part IoU 77.6 / 77.0, for a sixth less time
 * per search (bench_posefree: parse_auto_vs_canonical 2.9 against 3.3-3.5). */
#define FRAME_FIELD_POINTS 4000
#define FRAME_MAX_HYP (SP_FRAME_MAX_UPS * SP_FRAME_YAWS + 8)
#define SCREEN_POINTS 250
#define SCREEN_EVAL_SHARE 0.12
#define SQUARE_TURNS 4           /* turns an up is classified and screened at */
#define ROUND_UPS 2              /* ups whose turns between the square ones are screened */
#define CLOSE_TURNS 3
#define CLOSE_STARTS 1
#define QUICK_POINTS 500
#define PRIOR_WEIGHT 3.0
#define DIST_WEIGHT 0.5
#define TOP_WEIGHT 0.4
#define BELIEF_SHARE 0.5         /* of the likeliest turn's prior x belief, to be screened */
#define REFINE_DEG 15.0f       /* the best turn is tried this far either way */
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

/* One turn of the scan: an up candidate and a yaw about it. */
typedef struct {
    int up;                 /* index into the up candidates */
    float yaw;
    int view;               /* the classified turn whose probabilities it uses (itself once
                               classified) */
    double log_diag;        /* log of the turned points' bounding-box diagonal (caller units) */
    float top_raw;          /* the view's belief in it (hypothesis_top) */
    double score;           /* sp_frame_turn_score of its latest fit */
} hypothesis;

static void make_level_pose(const sp_frame_candidates *fc, int up, float yaw, double scale,
                            const float *xyz, size_t n, float pose[16])
{
    float level[9];
    sp_frame_level(fc->up[up], level);
    sp_frame_pose(level, yaw, scale, xyz, n, pose);
}

/* The classifier's belief in a turn: the largest probability mass of one template's
 * allowed clusters of a plausible size under log_scale (of any size when none is). By
 * template, not by cluster: the net tells a template far better than a cluster within it
 * (reports/classifier.json: template top-1 0.86, cluster 0.36), and an upright airplane's
 * mass spread over its template's clusters lost to one cluster of a monitor seen in the
 * airplane lying on its side. On evalposefree's calibration half (conditions b-d, 8 shapes
 * per family) up within 5 degrees rose from 0.90 to 0.94 and yaw within 20 from 0.76 to
 * 0.80; family accuracy fell 0.904 to 0.891 (tables and desks share a template). */
static float hypothesis_top(const sp_models *m, const float *prob, const sp_scan_input *s,
                            double log_scale)
{
    int k = sp_net_n_outputs(m->net), n_t = m->db.n_templates;
    float plausible[SP_CATALOGUE_MAX_TEMPLATES] = {0}, any[SP_CATALOGUE_MAX_TEMPLATES] = {0};
    float top = 0, top_any = 0;
    for (int c = 0; c < k; c++) {
        int t = m->db.clusters[c].template_index;
        if (t < 0 || t >= SP_CATALOGUE_MAX_TEMPLATES || !sp_models_cluster_serves(m, c, s->family))
            continue;
        any[t] += prob[c];
        if (sp_models_size_plausible(m, c, log_scale))
            plausible[t] += prob[c];
    }
    for (int t = 0; t < n_t && t < SP_CATALOGUE_MAX_TEMPLATES; t++) {
        top = fmaxf(top, plausible[t]);
        top_any = fmaxf(top_any, any[t]);
    }
    return top > 0 ? top : top_any;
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

/* Classifies the turns list[0..n) of the scan (sub: at most FRAME_FIELD_POINTS of its
 * points; work: 3 n_sub floats; fields: n fields) into prob (K per turn, at the turn's
 * index); each becomes its own view. half_of[i] >= 0 says that turn list[i] is turn
 * list[half_of[i]] (an earlier one) turned half about the same up: its field is that one's
 * mirrored (sp_field_half_turn), not built again. half_of NULL: every field is built. */
static int classify_turns(const sp_models *m, const sp_frame_candidates *fc, hypothesis *hyp,
                          const int *list, const int *half_of, int n, const float *sub,
                          size_t n_sub, const float *sensor, float *work, float *fields,
                          float *prob, float *batch, sp_error *err)
{
    size_t ff = sp_models_field_floats(m);
    int k = sp_net_n_outputs(m->net);
    for (int i = 0; i < n; i++) {
        hypothesis *h = &hyp[list[i]];
        float pose[16], sens[3];
        if (half_of && half_of[i] >= 0) {
            sp_models_field_half_turn(m, fields + (size_t)half_of[i] * ff, fields + (size_t)i * ff);
            continue;
        }
        make_level_pose(fc, h->up, h->yaw, 1.0, sub, n_sub, pose);
        sp_affine_apply_points(pose, sub, n_sub, work);
        if (sensor)
            sp_affine_apply(pose, sensor, sens);
        int rc = sp_models_field(m, work, n_sub, sensor ? sens : NULL, fields + (size_t)i * ff, err);
        if (rc)
            return rc;
    }
    int rc = n ? sp_models_predict(m, fields, n, batch, err) : 0;
    for (int i = 0; !rc && i < n; i++) {
        memcpy(prob + (size_t)list[i] * k, batch + (size_t)i * k, (size_t)k * sizeof *prob);
        hyp[list[i]].view = list[i];
    }
    return rc;
}

/* A quick fit of turn h: the template of its view's most probable cluster (of the family
 * hint, of a plausible size under log_unit) from that cluster's mean, starts starts on
 * points points, each given eval_share of the fitter's default budget. Sets h->log_diag;
 * energy: the fit's total energy (INFINITY when no cluster qualifies); dist: how far the
 * fitted parameters lie from the nearest collection shape's fit of the template
 * (retrieve.h), which shows a turn that fits only by stretching the template into a shape
 * no member has (a dresser lying on its side, a table turned a quarter with its width and
 * depth swapped). */
static int quick_fit(const sp_models *m, const sp_frame_candidates *fc, hypothesis *h,
                     const float *prob, double log_unit, const sp_scan_input *scan,
                     const sp_parse_options *o, const float *sub, size_t n_sub, float *work,
                     size_t points, int starts, double eval_share, double *energy,
                     double *dist, sp_error *err)
{
    int k = sp_net_n_outputs(m->net), best_c = -1;
    *energy = INFINITY;
    *dist = 0;
    float pose[16];
    make_level_pose(fc, h->up, h->yaw, 1.0, sub, n_sub, pose);
    sp_affine_apply_points(pose, sub, n_sub, work);
    sp_bounds b = sp_bounds_of_points(work, n_sub);
    h->log_diag = log(fmax(sp_bounds_diagonal(&b), 1e-9));
    for (int c = 0; c < k; c++)
        if (sp_models_cluster_serves(m, c, scan->family) &&
            sp_models_size_gap(m, c, h->log_diag + log_unit) <= log(SP_MODELS_SIZE_GATE) &&
            (best_c < 0 || prob[c] > prob[best_c]))
            best_c = c;
    if (best_c < 0)
        return 0;
    const sp_template *t = sp_catalogue_template(
        &m->catalogue, m->db.template_names[m->db.clusters[best_c].template_index]);
    sp_fit_options fo;
    sp_fit_options_default(&fo);
    fo.starts = starts;
    fo.seed = o->seed;
    fo.cancel = o->cancel;
    fo.energy.isa = o->energy_isa;
    fo.inits = m->db.clusters[best_c].mean;
    fo.n_inits = 1;
    fo.max_evals = (long)(eval_share * (250.0 * t->n_params + 1000.0));
    sp_cloud cl = {0};
    sp_fit_result r;
    int rc = sp_cloud_prepare(work, n_sub, points, o->seed, &cl, err);
    if (!rc)
        rc = sp_fit_cloud(t, &cl, &fo, &r, err);
    sp_cloud_clear(&cl);
    if (rc)
        return rc;
    *energy = r.terms.total;
    *dist = sp_retrieve(&m->db, t, r.params, NAN, NULL, 0, o->exclude_shape).distance;
    return 0;
}

double sp_frame_turn_score(double energy, double dist, float prior, float top)
{
    if (!isfinite(energy))
        return INFINITY;
    return log(fmax(energy, 1e-9)) - PRIOR_WEIGHT * log(fmax(prior, 1e-3)) +
           DIST_WEIGHT * dist * dist - TOP_WEIGHT * log(fmax(top, 1e-3));
}

static void sort_by_score(int *turn, int n, const hypothesis *hyp)
{
    for (int i = 1; i < n; i++)
        for (int j = i; j > 0 && hyp[turn[j]].score < hyp[turn[j - 1]].score; j--) {
            int t = turn[j];
            turn[j] = turn[j - 1];
            turn[j - 1] = t;
        }
}

static float wrap_yaw(float yaw)
{
    return yaw > PI_F ? yaw - 2 * PI_F : yaw < -PI_F ? yaw + 2 * PI_F : yaw;
}

/* Scratch of one search, owned by sp_frame_search. */
typedef struct {
    float *sub, *work, *fields, *prob, *batch;
    hypothesis *hyp;
} search_scratch;

static void scratch_free(search_scratch *w)
{
    free(w->sub);
    free(w->work);
    free(w->fields);
    free(w->prob);
    free(w->batch);
    free(w->hyp);
}

/* Step 1 and the turns of step 2: the views of every up's four square turns (the half
 * turns' fields mirrored from the quarter's), then the two best ups' turns between
 * borrowing their best view. Returns the number of turns. */
static int propose_turns(const sp_models *m, const sp_frame_candidates *fc,
                         const sp_scan_input *scan, search_scratch *w,
                         size_t n_sub, int *n_turns, sp_error *err)
{
    int k = sp_net_n_outputs(m->net), nh = 0, n_list = 0;
    int list[SQUARE_TURNS * SP_FRAME_MAX_UPS], half_of[SQUARE_TURNS * SP_FRAME_MAX_UPS];
    hypothesis *hyp = w->hyp;
    /* an up not considered (frame.h) is neither looked at nor screened */
    for (int u = 0; u < fc->n; u++)
        for (int q = 0; q < SQUARE_TURNS; q++) {
            if (sp_frame_up_considered(fc, u)) {
                half_of[n_list] = q >= SQUARE_TURNS / 2 ? n_list - SQUARE_TURNS / 2 : -1;
                list[n_list++] = nh;
            } else {
                memset(w->prob + (size_t)nh * k, 0, (size_t)k * sizeof *w->prob);
            }
            hyp[nh] = (hypothesis){.up = u, .yaw = wrap_yaw(fc->yaw0[u] + q * PI_F / 2), .view = nh};
            nh++;
        }
    int rc = classify_turns(m, fc, hyp, list, half_of, n_list, w->sub, n_sub,
                            scan->has_sensor ? scan->sensor : NULL, w->work, w->fields, w->prob,
                            w->batch, err);
    if (rc)
        return rc;
    float up_top[SP_FRAME_MAX_UPS] = {0};
    int best_view[SP_FRAME_MAX_UPS];
    for (int u = 0; u < fc->n; u++)
        best_view[u] = SQUARE_TURNS * u;
    for (int h = 0; h < nh; h++) {
        hyp[h].top_raw = hypothesis_top(m, w->prob + (size_t)h * k, scan, NAN);
        float t = fc->prior[hyp[h].up] * hyp[h].top_raw;
        if (h % SQUARE_TURNS == 0 || t > up_top[hyp[h].up]) {
            up_top[hyp[h].up] = t;
            best_view[hyp[h].up] = h;
        }
    }
    for (int r = 0; r < ROUND_UPS && r < fc->n; r++) {
        int bu = 0;
        for (int u = 1; u < fc->n; u++)
            if (up_top[u] > up_top[bu])
                bu = u;
        up_top[bu] = -1;
        int v = best_view[bu];
        /* a round body with one thing sticking out (a mug's handle) is turned with it on
         * an axis instead of half a step from the footprint's yaw */
        int prot = fc->has_protrusion[bu] &&
                   sp_frame_yaw_error_deg(fc->yaw_protrusion[bu], fc->yaw0[bu], 4) > 7 &&
                   sp_frame_yaw_error_deg(fc->yaw_protrusion[bu], fc->yaw0[bu] + PI_F / 4, 4) > 7;
        float first = prot ? fc->yaw_protrusion[bu] : fc->yaw0[bu] + PI_F / 4;
        for (int q = 0; q < 4; q++)
            hyp[nh++] = (hypothesis){.up = bu, .yaw = wrap_yaw(first + q * PI_F / 2), .view = v,
                                     .top_raw = hyp[v].top_raw};
    }
    *n_turns = nh;
    return 0;
}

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
    size_t ff = sp_models_field_floats(m);
    search_scratch w = {
        .sub = malloc(3 * n_sub * sizeof *w.sub),
        .work = malloc(3 * n_sub * sizeof *w.work),
        .fields = malloc((size_t)SQUARE_TURNS * SP_FRAME_MAX_UPS * ff * sizeof *w.fields),
        .prob = malloc((size_t)FRAME_MAX_HYP * k * sizeof *w.prob),
        .batch = malloc((size_t)SQUARE_TURNS * SP_FRAME_MAX_UPS * k * sizeof *w.batch),
        .hyp = calloc(FRAME_MAX_HYP, sizeof *w.hyp),
    };
    hypothesis *hyp = w.hyp;
    if (!w.sub || !w.work || !w.fields || !w.prob || !w.batch || !hyp) {
        rc = sp_fail(err, SP_ENOMEM, "no memory for the frame hypotheses");
        goto done;
    }
    for (size_t i = 0, j = 0; i < n; i += step, j++)
        memcpy(w.sub + 3 * j, scan->xyz + 3 * i, 3 * sizeof *w.sub);
    float given[3];
    if (scan->has_up) {
        memcpy(given, scan->up, sizeof given);
        float l = sqrtf(given[0] * given[0] + given[1] * given[1] + given[2] * given[2]);
        for (int q = 0; q < 3; q++)
            given[q] /= l;
    }
    sp_frame_candidates fc;
    if ((rc = sp_frame_candidates_find(w.sub, n_sub, scan->has_up ? given : NULL,
                                       scan->has_sensor ? scan->sensor : NULL, &fc, err)))
        goto done;
    /* until the unit is chosen (after the turn), size is evidence only when given */
    double log_unit = o->unscaled || o->units == SP_UNITS_AUTO ? NAN : log(sp_units_scale(o->units));
    int nh = 0, turn[FRAME_MAX_HYP];
    if ((rc = propose_turns(m, &fc, scan, &w, n_sub, &nh, err)))
        goto done;
    /* a turn the classifier believes in far less than the likeliest one is not screened */
    float belief_floor = 0;
    for (int h = 0; h < nh; h++)
        if (sp_frame_up_considered(&fc, hyp[h].up))
            belief_floor = fmaxf(belief_floor, BELIEF_SHARE * fc.prior[hyp[h].up] * hyp[h].top_raw);
    for (int h = 0; h < nh; h++) {
        double e, d;
        turn[h] = h;
        if (!sp_frame_up_considered(&fc, hyp[h].up) ||
            fc.prior[hyp[h].up] * hyp[h].top_raw < belief_floor) {
            hyp[h].score = INFINITY;
            continue;
        }
        if (o->cancel && atomic_load_explicit(o->cancel, memory_order_relaxed)) {
            rc = sp_fail(err, SP_ECANCELED, "canceled in the frame search");
            goto done;
        }
        if ((rc = quick_fit(m, &fc, &hyp[h], w.prob + (size_t)hyp[h].view * k, log_unit, scan, o,
                            w.sub, n_sub, w.work, SCREEN_POINTS, 1, SCREEN_EVAL_SHARE, &e, &d, err)))
            goto done;
        hyp[h].score = sp_frame_turn_score(e, d, fc.prior[hyp[h].up], hyp[h].top_raw);
    }
    sort_by_score(turn, nh, hyp);
    /* step 3: the best few classified themselves and fitted closely */
    int n_close = nh < CLOSE_TURNS ? nh : CLOSE_TURNS, unseen[CLOSE_TURNS], n_unseen = 0;
    for (int i = 0; i < n_close; i++)
        if (hyp[turn[i]].view != turn[i])
            unseen[n_unseen++] = turn[i];
    if ((rc = classify_turns(m, &fc, hyp, unseen, NULL, n_unseen, w.sub, n_sub,
                             scan->has_sensor ? scan->sensor : NULL, w.work, w.fields, w.prob,
                             w.batch, err)))
        goto done;
    for (int i = 0; i < n_close; i++) {
        hypothesis *h = &hyp[turn[i]];
        double e, d;
        h->top_raw = hypothesis_top(m, w.prob + (size_t)turn[i] * k, scan, h->log_diag + log_unit);
        if ((rc = quick_fit(m, &fc, h, w.prob + (size_t)turn[i] * k, log_unit, scan, o, w.sub,
                            n_sub, w.work, QUICK_POINTS, CLOSE_STARTS, 1.0, &e, &d, err)))
            goto done;
        h->score = sp_frame_turn_score(e, d, fc.prior[h->up], h->top_raw);
    }
    sort_by_score(turn, n_close, hyp);
    /* step 3b: the best turn refined. Its yaw came from the footprint or, for round
     * objects, a step of 45 degrees: a handle or a screen half a step off is fitted
     * crooked, so the turns REFINE_DEG either way are fitted as closely */
    const int refined = turn[0];
    for (int side = -1; side <= 1; side += 2) {
        const hypothesis *b = &hyp[refined];
        hypothesis *h = &hyp[nh];
        *h = (hypothesis){.up = b->up, .yaw = wrap_yaw(b->yaw + side * REFINE_DEG * PI_F / 180),
                          .view = nh, .top_raw = b->top_raw};
        memcpy(w.prob + (size_t)nh * k, w.prob + (size_t)refined * k, (size_t)k * sizeof *w.prob);
        double e, d;
        if ((rc = quick_fit(m, &fc, h, w.prob + (size_t)nh * k, log_unit, scan, o, w.sub, n_sub,
                            w.work, QUICK_POINTS, CLOSE_STARTS, 1.0, &e, &d, err)))
            goto done;
        h->score = sp_frame_turn_score(e, d, fc.prior[h->up], h->top_raw);
        memmove(turn + 1, turn, (size_t)nh * sizeof *turn); /* into the close list's head */
        turn[0] = nh++;
        n_close++;
        sort_by_score(turn, n_close, hyp);
    }
    int want = o->frame_fits < 1 ? 1 : o->frame_fits > SP_FRAME_MAX_CHOICES ? SP_FRAME_MAX_CHOICES
                                                                             : o->frame_fits;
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
            mass[u] = plausible_mass(m, w.prob + (size_t)turn[0] * k, scan,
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
    for (int i = 0; i < n_close && *n_choices < want; i++) {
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
        c->top = h->top_raw;
        make_level_pose(&fc, h->up, h->yaw, scale, scan->xyz, n, c->pose);
        c->log_scale = h->log_diag + log_unit;
        memcpy(prob_out + (size_t)(*n_choices - 1) * k, w.prob + (size_t)turn[i] * k,
               (size_t)k * sizeof *w.prob);
    }
    /* margins: the best turn's score against the best of another up (more than 10 degrees
     * away) and of another yaw about the same up (more than 20 degrees), over the turns
     * fitted closely, or screened where none of the close ones is such */
    const hypothesis *b = &hyp[turn[0]];
    double other_up = INFINITY, other_yaw = INFINITY;
    for (int i = 1; i < nh; i++) {
        const hypothesis *h = &hyp[turn[i]];
        if (sp_frame_angle_deg(fc.up[h->up], fc.up[b->up]) > 10)
            other_up = fmin(other_up, h->score);
        else if (sp_frame_yaw_error_deg(h->yaw, b->yaw, 1) > 20)
            other_yaw = fmin(other_yaw, h->score);
    }
    fr->up_margin = isfinite(other_up) ? (float)(other_up - b->score) : NAN;
    fr->yaw_margin = isfinite(other_yaw) ? (float)(other_yaw - b->score) : NAN;
    fr->scale = o->unscaled ? 1 : scale;
    fr->n_ups = fc.n;
    fr->n_hypotheses = nh;
    fr->estimated = 1;
    snprintf(fr->up_source, sizeof fr->up_source, "%s", scan->has_up ? "given" : "data");
done:
    scratch_free(&w);
    return rc;
}
