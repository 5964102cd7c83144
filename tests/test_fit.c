/* Fitting and selection: bad input, parameter recovery on complete and cut scans of
 * every catalogue template, and template selection within each family (issue 2). */
#include <stdlib.h>
#include <string.h>

#include <omp.h>

#include "fit.h"
#include "fitcheck.h"
#include "rng.h"
#include "synth.h"
#include "template.h"
#include "test.h"

#define SCAN_POINTS 4000

static const char *box_json =
    "{\"name\": \"t_table\", \"families\": [\"table\"], \"nodes\": ["
    " {\"name\": \"top\", \"label\": \"top\","
    "  \"size\": {\"x\": [0.3, 0.8], \"y\": [0.02, 0.1], \"z\": [0.3, 0.8]},"
    "  \"centre\": {\"x\": [-0.1, 0.1], \"y\": [0.0, 0.4], \"z\": [-0.1, 0.1]}},"
    " {\"name\": \"leg\", \"label\": \"leg\", \"parent\": \"top\", \"face\": \"bottom\","
    "  \"size\": {\"x\": [0.02, 0.1], \"y\": [0.2, 0.6], \"z\": [0.02, 0.1]},"
    "  \"offset\": {\"x\": [0, 0.3], \"z\": [0, 0.3]}},"
    " {\"name\": \"leg2\", \"label\": \"leg\", \"parent\": \"top\", \"face\": \"bottom\"},"
    " {\"name\": \"leg3\", \"label\": \"leg\", \"parent\": \"top\", \"face\": \"bottom\"},"
    " {\"name\": \"leg4\", \"label\": \"leg\", \"parent\": \"top\", \"face\": \"bottom\"}"
    "], \"groups\": [{\"type\": \"corners\", \"members\": [\"leg\", \"leg2\", \"leg3\", \"leg4\"]}]}";

static int load_inline(sp_template *t)
{
    sp_error err = {0};
    int rc = sp_template_parse(box_json, "inline", t, &err);
    if (rc)
        printf("    %s\n", err.msg);
    return rc;
}

static size_t synth_scan(const sp_box *boxes, int n, uint64_t seed, double noise_frac,
                         double cut_frac, float *xyz)
{
    return sp_synth_box_scan(boxes, n, SCAN_POINTS, seed, noise_frac, cut_frac, xyz);
}

/* A random instance the template can represent in the normalised frame (see fitcheck.h). */
static void random_instance(const sp_template *t, sp_rng *r, double *p, sp_box *boxes)
{
    double raw[SP_TEMPLATE_MAX_PARAMS];
    do {
        for (int i = 0; i < t->n_params; i++)
            raw[i] = t->params[i].lo + (t->params[i].hi - t->params[i].lo) * sp_rng_uniform(r);
    } while (sp_template_normalise_params(t, raw, p) != 1);
    sp_template_instantiate(t, p, boxes);
}

/* ---------------------------------------------------------------- bad input */

static void expect_cloud_error(const float *xyz, size_t n, const char *fragment)
{
    sp_template t;
    if (load_inline(&t))
        return;
    sp_fit_result res;
    sp_error err = {0};
    int rc = sp_fit(&t, xyz, n, NULL, &res, &err);
    if (rc != SP_EINVAL || !strstr(err.msg, fragment))
        sp_test_failf(__FILE__, __LINE__, "n=%zu: rc %d, message '%s', expected '%s'", n, rc,
                      err.msg, fragment);
}

TEST(fit_rejects_empty_tiny_nonfinite_and_coincident_clouds)
{
    float pts[3 * 32];
    for (int i = 0; i < 3 * 32; i++)
        pts[i] = (float)((i * 37) % 11) * 0.1f;
    expect_cloud_error(NULL, 0, "empty");
    expect_cloud_error(pts, 0, "empty");
    expect_cloud_error(pts, 1, "1 point");
    float nan_pts[3 * 32];
    memcpy(nan_pts, pts, sizeof pts);
    nan_pts[3 * 5 + 1] = NAN;
    expect_cloud_error(nan_pts, 32, "point 5: coordinate y is NaN");
    nan_pts[3 * 5 + 1] = 0;
    nan_pts[3 * 9] = INFINITY;
    expect_cloud_error(nan_pts, 32, "point 9: coordinate x is infinite");
    float same[3 * 32];
    for (int i = 0; i < 32; i++) {
        same[3 * i] = 1;
        same[3 * i + 1] = 2;
        same[3 * i + 2] = 3;
    }
    expect_cloud_error(same, 32, "one spot");
}

TEST(select_rejects_no_templates)
{
    float pts[30] = {0, 0, 0, 1, 1, 1};
    sp_error err = {0};
    CHECK_INT(sp_select(NULL, 0, pts, 10, NULL, NULL, NULL, &err), SP_EINVAL);
    CHECK(strstr(err.msg, "no templates") != NULL);
}

/* ---------------------------------------------------------------- basic behaviour */

TEST(fit_recovers_a_table_and_reports_terms_and_frame)
{
    sp_template t;
    REQUIRE(load_inline(&t) == 0);
    sp_rng r;
    sp_rng_seed(&r, 11);
    double p[SP_TEMPLATE_MAX_PARAMS];
    sp_box truth[SP_TEMPLATE_MAX_NODES];
    random_instance(&t, &r, p, truth);
    /* place it in metres, away from the origin, to exercise the frame round trip */
    for (int i = 0; i < t.n_nodes; i++)
        for (int k = 0; k < 3; k++) {
            truth[i].c[k] = truth[i].c[k] * 1.7f + (k == 0 ? 3.0f : 0.5f);
            truth[i].s[k] *= 1.7f;
        }
    float *xyz = malloc(3 * SCAN_POINTS * sizeof(float));
    REQUIRE(xyz);
    size_t n = synth_scan(truth, t.n_nodes, 5, 0.005, 0, xyz);
    sp_fit_options o;
    sp_fit_options_default(&o);
    sp_fit_result res;
    sp_error err = {0};
    REQUIRE(sp_fit(&t, xyz, n, &o, &res, &err) == 0);
    double iou = sp_boxes_iou(res.boxes, (size_t)res.n_boxes, truth, (size_t)t.n_nodes);
    printf("    iou %.3f energy %.5f (proj %.5f bbox %.5f min %.5f disent %.5f) evals %ld\n",
           iou, res.terms.total, res.terms.proj, res.terms.bbox, res.terms.min,
           res.terms.disent, res.evaluations);
    CHECK(iou > 0.85);
    CHECK(res.evaluations > 0);
    CHECK_NEAR(res.terms.total, o.energy.proj * res.terms.proj + o.energy.bbox * res.terms.bbox +
                                    o.energy.min * res.terms.min + o.energy.disent * res.terms.disent,
               1e-6);
    CHECK(res.terms.proj < 0.02);
    free(xyz);
}

TEST(fit_is_deterministic_from_the_seed_across_thread_counts)
{
    sp_template t;
    REQUIRE(load_inline(&t) == 0);
    sp_rng r;
    sp_rng_seed(&r, 12);
    double p[SP_TEMPLATE_MAX_PARAMS];
    sp_box truth[SP_TEMPLATE_MAX_NODES];
    random_instance(&t, &r, p, truth);
    float *xyz = malloc(3 * SCAN_POINTS * sizeof(float));
    REQUIRE(xyz);
    size_t n = synth_scan(truth, t.n_nodes, 6, 0.005, 0, xyz);
    sp_fit_options o;
    sp_fit_options_default(&o);
    o.max_points = 1000; /* exercise the subsampling as well */
    sp_fit_result a, b, c;
    sp_error err = {0};
    int threads = omp_get_max_threads();
    omp_set_num_threads(1);
    REQUIRE(sp_fit(&t, xyz, n, &o, &a, &err) == 0);
    omp_set_num_threads(2);
    REQUIRE(sp_fit(&t, xyz, n, &o, &b, &err) == 0);
    o.seed = 99;
    REQUIRE(sp_fit(&t, xyz, n, &o, &c, &err) == 0);
    omp_set_num_threads(threads);
    CHECK(memcmp(a.params, b.params, sizeof a.params) == 0);
    CHECK(a.terms.total == b.terms.total && a.evaluations == b.evaluations);
    CHECK(memcmp(a.params, c.params, sizeof a.params) != 0);
    free(xyz);
}

TEST(fit_stops_when_canceled)
{
    sp_template t;
    REQUIRE(load_inline(&t) == 0);
    float *xyz = malloc(3 * SCAN_POINTS * sizeof(float));
    REQUIRE(xyz);
    double p[SP_TEMPLATE_MAX_PARAMS];
    sp_box truth[SP_TEMPLATE_MAX_NODES];
    sp_template_start(&t, p);
    sp_template_instantiate(&t, p, truth);
    size_t n = synth_scan(truth, t.n_nodes, 7, 0.005, 0, xyz);
    atomic_int cancel = 1;
    sp_fit_options o;
    sp_fit_options_default(&o);
    o.cancel = &cancel;
    sp_fit_result res;
    sp_error err = {0};
    CHECK_INT(sp_fit(&t, xyz, n, &o, &res, &err), SP_ECANCELED);
    CHECK(strstr(err.msg, "canceled") != NULL);
    free(xyz);
}

/* ---------------------------------------------------------------- the catalogue */

/* Issue 2's acceptance figures: per template 20 random representable instances, 4,000
 * points on the exposed surfaces, noise 0.5% of the diagonal, fitted from the template's
 * own start. Complete scans: IoU >= 0.85 in at least 90% of each template's cases;
 * selection among the family's templates: the generating one first in at least 90% of each
 * template's cases. Cut by a plane (30% removed): IoU >= 0.75 in at least 80% of all cases
 * (the issue asks for the figures and that share; per template the shares are printed,
 * and some templates fall below it, see the closing note). Under SP_TEST_QUICK
 * (the sanitizer run) every template runs 3 cases and all shares are asserted pooled.
 * The slowest test of the run (minutes on a busy machine, more under a sanitizer): it
 * declares half an hour rather than the runner's default limit. */
TEST_TIMEOUT(catalogue_fits_recover_boxes_and_select_the_generating_template, 1800)
{
    sp_catalogue c;
    sp_error err = {0};
    REQUIRE(sp_catalogue_load("models/templates", &c, &err) == 0);
    sp_fitcheck_options o;
    sp_fitcheck_options_default(&o);
    int quick = sp_test_quick();
    o.cases = quick ? 3 : 20;
    int cases = 0, full = 0, part = 0, sel = 0;
    printf("    %-22s %6s %6s %6s\n", "template", ">=.85", ">=.75", "select");
    for (int k = 0; k < c.n_templates; k++) {
        const sp_template *t = &c.templates[k];
        const sp_family *f = sp_catalogue_family(&c, t->families[0]);
        sp_fitcheck_stats s;
        if (sp_fitcheck_template(&c, t, f, &o, &s, &err) != 0) {
            sp_test_failf(__FILE__, __LINE__, "%s: %s", t->name, err.msg);
            break;
        }
        printf("    %-22s %6.2f %6.2f %6.2f %s\n", t->name, (double)s.full_pass / s.cases,
               (double)s.partial_pass / s.cases, (double)s.selected / s.cases,
               s.confused_with);
        cases += s.cases;
        full += s.full_pass;
        part += s.partial_pass;
        sel += s.selected;
        if (quick)
            continue;
        if (s.full_pass < 0.9 * s.cases)
            sp_test_failf(__FILE__, __LINE__, "%s: complete-scan IoU >= 0.85 in %d of %d",
                          t->name, s.full_pass, s.cases);
        if (s.selected < 0.9 * s.cases)
            sp_test_failf(__FILE__, __LINE__, "%s: selected in %d of %d (lost to %s)", t->name,
                          s.selected, s.cases, s.confused_with);
    }
    printf("    pooled over %d cases: %.3f complete, %.3f cut, %.3f selection\n", cases,
           (double)full / cases, (double)part / cases, (double)sel / cases);
    CHECK(full >= 0.9 * cases);
    CHECK(part >= 0.8 * cases);
    CHECK(sel >= 0.9 * cases);
    sp_catalogue_clear(&c);
}
