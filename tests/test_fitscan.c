/* sp_fit_scan: the fit request as one library call (core/fitting/fitscan.h): the same fit as
 * sp_fit, every point labelled by its nearest box, and whose fault a failure is. */
#include <stdlib.h>
#include <string.h>

#include "fit.h"
#include "fitscan.h"
#include "label.h"
#include "synth.h"
#include "template.h"
#include "test.h"

#define N_POINTS 1500

static const char *table_json =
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

/* A table instance at the middle of every parameter range, scanned with a little noise. */
static size_t table_scan(sp_template *t, float *xyz)
{
    sp_error err = {0};
    if (sp_template_parse(table_json, "inline", t, &err)) {
        printf("    %s\n", err.msg);
        return 0;
    }
    double p[SP_TEMPLATE_MAX_PARAMS];
    for (int i = 0; i < t->n_params; i++)
        p[i] = 0.5;
    sp_box boxes[SP_TEMPLATE_MAX_NODES];
    sp_template_instantiate(t, p, boxes);
    return sp_synth_box_scan(boxes, t->n_nodes, N_POINTS, 3, 0.003, 0, xyz);
}

TEST(fit_scan_is_sp_fit_with_every_point_labelled_by_its_nearest_box)
{
    sp_template t;
    float *xyz = malloc(3 * N_POINTS * sizeof(float));
    REQUIRE(xyz);
    size_t n = table_scan(&t, xyz);
    REQUIRE(n > 100);
    sp_fit_options o;
    sp_fit_options_default(&o);
    o.starts = 2;
    o.max_evals = 1500;
    o.seed = 7;
    sp_fit_scan_result r;
    sp_fit_result lib;
    int *nearest = malloc(n * sizeof *nearest);
    sp_error err = {0};
    REQUIRE(nearest);
    REQUIRE(sp_fit(&t, xyz, n, &o, &lib, &err) == 0);
    REQUIRE(sp_fit_scan(&t, xyz, n, &o, &r, &err) == 0);
    /* the same fit, bit for bit */
    CHECK(r.fit.terms.total == lib.terms.total);
    CHECK_INT(r.fit.evaluations, lib.evaluations);
    CHECK_INT(r.fit.n_params, t.n_params);
    for (int i = 0; i < t.n_params; i++)
        CHECK(r.fit.params[i] == lib.params[i]);
    CHECK(memcmp(r.fit.boxes, lib.boxes, (size_t)t.n_nodes * sizeof lib.boxes[0]) == 0);
    /* labels: the distinct node labels in node order, each box's index among them */
    CHECK_INT(r.n_labels, 2);
    CHECK(strcmp(r.labels[0], "top") == 0 && strcmp(r.labels[1], "leg") == 0);
    CHECK_INT(r.box_label[0], 0);
    for (int i = 1; i < t.n_nodes; i++)
        CHECK_INT(r.box_label[i], 1);
    /* every input point: its nearest fitted box, and that box's label */
    CHECK_INT(r.n_points, n);
    sp_label_nearest_box(lib.boxes, t.n_nodes, xyz, n, nearest);
    size_t legs = 0;
    for (size_t i = 0; i < n; i++) {
        CHECK_INT(r.point_boxes[i], nearest[i]);
        CHECK_INT(r.point_labels[i], r.box_label[nearest[i]]);
        legs += r.point_labels[i] == 1;
    }
    CHECK(legs > 0 && legs < n);
    CHECK(r.fit_s >= 0 && r.label_s >= 0);
    sp_fit_scan_result_clear(&r);
    CHECK(r.point_boxes == NULL && r.point_labels == NULL && r.n_points == 0);
    free(nearest);
    free(xyz);
}

TEST(fit_scan_says_whether_the_points_or_the_fitter_refused)
{
    sp_template t;
    float *xyz = malloc(3 * N_POINTS * sizeof(float));
    REQUIRE(xyz);
    size_t n = table_scan(&t, xyz);
    REQUIRE(n > 100);
    sp_fit_scan_result r;
    sp_error err = {0};
    /* too few points: the points' fault */
    CHECK_INT(sp_fit_scan(&t, xyz, 3, NULL, &r, &err), SP_EINVAL);
    CHECK_INT(r.points_refused, 1);
    CHECK(r.point_boxes == NULL && r.point_labels == NULL);
    /* all at one spot: the points' fault too */
    float *same = malloc(3 * 50 * sizeof(float));
    REQUIRE(same);
    for (int i = 0; i < 150; i++)
        same[i] = 0.25f;
    CHECK_INT(sp_fit_scan(&t, same, 50, NULL, &r, &err), SP_EINVAL);
    CHECK_INT(r.points_refused, 1);
    /* a template with nothing to fit: the fitter's */
    sp_template fixed = t;
    fixed.n_params = 0;
    err = (sp_error){0};
    CHECK(sp_fit_scan(&fixed, xyz, n, NULL, &r, &err) != 0);
    CHECK_INT(r.points_refused, 0);
    CHECK(strstr(err.msg, "no free parameters") != NULL);
    CHECK(r.point_boxes == NULL && r.point_labels == NULL);
    free(same);
    free(xyz);
}
