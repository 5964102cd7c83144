/* The frame search (core/recovery/framesearch.h) and the model set's calibration (core/recovery/models.h):
 * the turn score's directions, the calibration file's validation, loading without it, a
 * frame search that gives the same frame twice, and the evaluation's symmetry of a shape. */
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "framesearch.h"
#include "models.h"
#include "clusterdb.h"
#include "pointio.h"
#include "posefree.h"
#include "test.h"

TEST(framesearch_turn_score_prefers_low_energy_likely_ups_familiar_shapes_and_belief)
{
    double base = sp_frame_turn_score(0.01, 0.3, 1.0f, 0.8f);
    CHECK(isfinite(base));
    CHECK(sp_frame_turn_score(0.02, 0.3, 1.0f, 0.8f) > base);  /* worse fit */
    CHECK(sp_frame_turn_score(0.01, 0.3, 0.5f, 0.8f) > base);  /* less likely up */
    CHECK(sp_frame_turn_score(0.01, 0.9, 1.0f, 0.8f) > base);  /* a shape no member has */
    CHECK(sp_frame_turn_score(0.01, 0.3, 1.0f, 0.2f) > base);  /* the classifier doubts it */
    CHECK(isinf(sp_frame_turn_score(INFINITY, 0.3, 1.0f, 0.8f))); /* no template qualified */
    /* a zero energy or probability is floored, not a log of zero */
    CHECK(isfinite(sp_frame_turn_score(0, 0, 1.0f, 0.0f)));
}

/* --- the calibration file --------------------------------------------------------------- */

static int have_models(void)
{
    return access("models/net.weights", R_OK) == 0 && access("models/clusters.db", R_OK) == 0;
}

/* A model folder of links to the shipped models' files, with calibration.json as given
 * (NULL: none); path gets the folder. */
static int model_dir_with(const char *calibration, char *path, size_t size)
{
    const char *run = getenv("SP_TEST_RUN_DIR");
    static int serial;
    char cwd[PATH_MAX];
    if (!getcwd(cwd, sizeof cwd))
        return -1;
    snprintf(path, size, "%s/cal_models_%d_%d", run ? run : "/tmp", (int)getpid(), serial++);
    char cmd[3 * PATH_MAX];
    snprintf(cmd, sizeof cmd,
             "mkdir -p '%s' && for f in templates clusters.db net.weights sizes.json "
             "label_sources.json; do ln -s '%s/models/'$f '%s/'$f; done",
             path, cwd, path);
    if (system(cmd) != 0)
        return -1;
    if (!calibration)
        return 0;
    char file[PATH_MAX + 32];
    snprintf(file, sizeof file, "%s/calibration.json", path);
    FILE *f = fopen(file, "w");
    if (!f)
        return -1;
    fputs(calibration, f);
    return fclose(f);
}

static void load_fails_saying(const char *calibration, const char *words)
{
    char dir[PATH_MAX];
    REQUIRE(model_dir_with(calibration, dir, sizeof dir) == 0);
    sp_error e = {0};
    sp_models *m = sp_models_load(dir, NULL, &e);
    CHECK(m == NULL);
    CHECK(strstr(e.msg, "calibration.json") != NULL);
    if (!strstr(e.msg, words))
        CHECK(!"the message names the problem");
    printf("    %s\n", e.msg);
    sp_models_destroy(&m);
    /* without its calibration the same folder loads, and says it has none */
    m = sp_models_load_uncalibrated(dir, NULL, &e);
    REQUIRE(m);
    CHECK_INT(sp_models_has_calibration(m), 0);
    sp_models_destroy(&m);
}

#define MAP "{\"weights\": [1, 2, 3, 4, 5, 6, 7], \"bias\": -1}"

TEST(models_calibration_file_is_checked_and_a_bad_one_named)
{
    if (!have_models())
        return;
    /* older files (one map, four features; two maps over six) */
    load_fails_saying("{\"version\": 2, \"none_threshold\": 0.1}", "version must be 4");
    load_fails_saying("{\"version\": 1, \"weights\": [1, 2, 3, 4], \"bias\": 0, "
                      "\"none_threshold\": 0.1}", "version must be 4");
    load_fails_saying("[1, 2]", "not a JSON object");
    load_fails_saying("{\"version\": 4, \"none_threshold\": 0.1, \"up_margin_not_searched\": 1, "
                      "\"confidence\": " MAP "}", "in_catalogue");
    load_fails_saying("{\"version\": 4, \"none_threshold\": 0.1, \"up_margin_not_searched\": 1, "
                      "\"in_catalogue\": " MAP ", "
                      "\"confidence\": {\"weights\": [1, 2, 3], \"bias\": 0}}",
                      "confidence needs weights (7 numbers)");
    load_fails_saying("{\"version\": 4, \"none_threshold\": 1.5, \"up_margin_not_searched\": 1, "
                      "\"confidence\": " MAP ", \"in_catalogue\": " MAP "}", "none_threshold");
    load_fails_saying("{\"version\": 4, \"none_threshold\": 0.1, \"up_margin_not_searched\": 1, "
                      "\"confidence\": " MAP ", \"in_catalogue\": "
                      "{\"weights\": [1, 2, 3, 4, 5, 6, \"x\"], \"bias\": 0}}",
                      "in_catalogue.weights[6]");
    /* the version 3 file had no neutral up margin (a constant in the code then) */
    load_fails_saying("{\"version\": 3, \"none_threshold\": 0.1, \"confidence\": " MAP
                      ", \"in_catalogue\": " MAP "}", "version must be 4");
    load_fails_saying("{\"version\": 4, \"none_threshold\": 0.1, \"confidence\": " MAP
                      ", \"in_catalogue\": " MAP "}", "up_margin_not_searched");
    load_fails_saying("{\"version\": 4, \"none_threshold\": 0.1, \"up_margin_not_searched\": -1, "
                      "\"confidence\": " MAP ", \"in_catalogue\": " MAP "}", "[0, 3]");
    /* a good one loads, and its maps are the logistic of the features */
    char dir[PATH_MAX];
    REQUIRE(model_dir_with("{\"version\": 4, \"none_threshold\": 0.25, "
                           "\"up_margin_not_searched\": 0.8, \"confidence\": " MAP
                           ", \"in_catalogue\": " MAP "}", dir, sizeof dir) == 0);
    sp_error e = {0};
    sp_models *m = sp_models_load(dir, NULL, &e);
    REQUIRE(m);
    CHECK_INT(sp_models_has_calibration(m), 1);
    double x[CAL_FEATURES] = {0.5, 0, 0, 0, 0, 0, 0};
    CHECK_NEAR(sp_models_logistic(&m->cal.confidence, x), 1 / (1 + exp(-(-1 + 0.5))), 1e-12);
    CHECK_NEAR(m->cal.none_threshold, 0.25, 1e-12);
    CHECK_NEAR(m->cal.up_margin_not_searched, 0.8, 1e-12);
    sp_models_destroy(&m);
}

TEST(models_measure_each_templates_spacing_at_load)
{
    if (!have_models())
        return;
    sp_error e = {0};
    sp_models *m = sp_models_load_uncalibrated("models", NULL, &e);
    REQUIRE(m);
    /* every template of the database has one, and they differ as the collection does: the
     * four-engined airplanes lie far apart in their space, the plain mugs close together */
    for (int k = 0; k < m->db.n_templates; k++) {
        double s = sp_models_template_spacing(m, m->db.template_names[k]);
        CHECK(s > 0 && isfinite(s));
    }
    double airplane = sp_models_template_spacing(m, "airplane_engines");
    double mug = sp_models_template_spacing(m, "mug_plain");
    printf("    spacing airplane_engines %.3f, mug_plain %.3f\n", airplane, mug);
    CHECK(airplane > 3 * mug);
    CHECK_NEAR(sp_models_template_spacing(m, "no_such_template"), 1.0, 0);
    sp_models_destroy(&m);
}

/* --- the search on a real scan ---------------------------------------------------------- */

TEST_TIMEOUT(framesearch_gives_the_same_frame_twice, 300)
{
    if (!have_models())
        return;
    sp_error e = {0};
    sp_models *m = sp_models_load_uncalibrated("models", NULL, &e);
    REQUIRE(m);
    sp_cloud_file cf;
    REQUIRE(sp_points_read("tests/data/pcn-partial/chair.pcd", NULL, &cf, &e) == 0);
    sp_scan_input in = {.xyz = cf.xyz, .n = cf.n};
    sp_parse_options po;
    sp_parse_options_default(&po);
    po.frame = SP_FRAME_AUTO;
    po.unscaled = 1;
    sp_parse_frame fr[2];
    sp_frame_choice ch[2][SP_FRAME_MAX_CHOICES];
    int n[2];
    float *prob = malloc((size_t)SP_FRAME_MAX_CHOICES * 4096 * sizeof *prob);
    REQUIRE(prob);
    for (int run = 0; run < 2; run++) {
        memset(&fr[run], 0, sizeof fr[run]);
        REQUIRE(sp_frame_search(m, &in, &po, &fr[run], ch[run], &n[run], prob, &e) == 0);
    }
    CHECK(n[0] >= 1 && n[0] == n[1]);
    CHECK(memcmp(ch[0], ch[1], (size_t)n[0] * sizeof ch[0][0]) == 0);
    CHECK(fr[0].n_ups >= 1 && fr[0].n_hypotheses >= 4 * fr[0].n_ups);
    CHECK(fr[0].estimated == 1);
    free(prob);
    sp_cloud_file_clear(&cf);
    sp_models_destroy(&m);
}

/* --- the evaluation's symmetry of a shape (tools/lib/posefree.h) ------------------------- */

TEST(posefree_shape_fold_finds_the_symmetric_instances_and_no_others)
{
    if (!have_models())
        return;
    sp_error e = {0};
    sp_models *m = sp_models_load_uncalibrated("models", NULL, &e);
    REQUIRE(m);
    sp_cdb db;
    REQUIRE(sp_cdb_read("models/clusters.db", &db, &e) == 0);
    const sp_catalogue *cat = sp_models_catalogue(m);
    int chairs = 0, chair_folds = 0, round = 0, round_folds = 0, dressers = 0, dresser_2 = 0;
    for (int i = 0; i < db.n_shapes; i++) {
        const sp_cdb_shape *s = &db.shapes[i];
        int fold = sp_pf_shape_fold(cat, &db, s);
        CHECK(fold == 0 || fold == 1 || fold == 2 || fold == 4);
        if (!strcmp(s->family, "chair") && strcmp(s->type, "chair_stool")) {
            /* a back on one side: never symmetric (a stool has none: round, below) */
            chairs++;
            chair_folds += fold != 1;
        }
        if (sp_pf_yaw_fold(s->type) == 0) { /* round structures stay any-turn */
            round++;
            round_folds += fold != 0;
        }
        if (!strcmp(s->type, "dresser_legs")) {
            dressers++;
            dresser_2 += fold == 2;
        }
    }
    printf("    %d chairs (%d not fold 1), %d round (%d not fold 0), dresser_legs %d of %d fold 2\n",
           chairs, chair_folds, round, round_folds, dresser_2, dressers);
    CHECK(chairs > 0 && chair_folds == 0);
    CHECK(round > 0 && round_folds == 0);
    CHECK(dressers > 0 && dresser_2 * 2 > dressers); /* a box on four legs, front as back */
    /* the lathed lamps, standing or hanging, have no front; a jointed arm has one */
    CHECK_INT(sp_pf_yaw_fold("lamp_straight"), 0);
    CHECK_INT(sp_pf_yaw_fold("lamp_pendant"), 0);
    CHECK_INT(sp_pf_yaw_fold("lamp_arm"), 1);
    CHECK_INT(sp_pf_yaw_fold("chair_stool"), 0); /* three legs at any phase, no back */
    sp_cdb_clear(&db);
    sp_models_destroy(&m);
}
