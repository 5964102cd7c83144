/* Retrieval (core/recovery/retrieve.h): the nearest collection shape in a template's scaled
 * parameter space, and the collection's spacing there. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "retrieve.h"
#include "test.h"

/* A template "bar" of one parameter ranging over [0, 10]. */
static void make_template(sp_template *t)
{
    memset(t, 0, sizeof *t);
    strcpy(t->name, "bar");
    t->n_params = 1;
    t->params[0].lo = 0;
    t->params[0].hi = 10;
}

/* Shapes with one fit of "bar" each at values[i], and one more shape whose only fit is of
 * "lone" (a template of one shape). */
static void make_db(sp_cdb *db, const double *values, int n)
{
    sp_cdb_init(db);
    db->n_templates = 2;
    db->template_names = calloc(2, sizeof *db->template_names);
    db->template_params = calloc(2, sizeof *db->template_params);
    db->shapes = calloc((size_t)n + 1, sizeof *db->shapes);
    REQUIRE(db->template_names && db->template_params && db->shapes);
    strcpy(db->template_names[0], "lone");
    strcpy(db->template_names[1], "bar");
    db->template_params[0] = db->template_params[1] = 1;
    db->n_shapes = n + 1;
    for (int i = 0; i <= n; i++) {
        sp_cdb_shape *s = &db->shapes[i];
        s->n_fits = 1;
        s->fits[0].template_index = i < n ? 1 : 0;
        s->fits[0].params[0] = i < n ? values[i] : 5;
        s->cluster = -1;
    }
}

TEST(retrieve_spacing_is_the_median_nearest_neighbour_distance)
{
    sp_template bar, lone, absent;
    make_template(&bar);
    make_template(&lone);
    strcpy(lone.name, "lone");
    make_template(&absent);
    strcpy(absent.name, "absent");
    /* scaled by the range: 0, 0.1, 0.3, 0.7; nearest 0.1, 0.1, 0.2, 0.4; median 0.15 */
    const double values[] = {0, 1, 3, 7};
    sp_cdb db;
    make_db(&db, values, 4);
    sp_error err = {0};
    double spacing = 0;
    REQUIRE(sp_retrieve_spacing(&db, &bar, &spacing, &err) == 0);
    CHECK_NEAR(spacing, 0.15, 1e-12);
    /* one shape has no neighbour, and a template the database lacks has no shapes */
    REQUIRE(sp_retrieve_spacing(&db, &lone, &spacing, &err) == 0);
    CHECK(isnan(spacing));
    REQUIRE(sp_retrieve_spacing(&db, &absent, &spacing, &err) == 0);
    CHECK(isnan(spacing));
    /* an odd count takes the middle one: 0, 0.1, 0.3 have nearest 0.1, 0.1, 0.2 */
    sp_cdb_clear(&db);
    make_db(&db, values, 3);
    REQUIRE(sp_retrieve_spacing(&db, &bar, &spacing, &err) == 0);
    CHECK_NEAR(spacing, 0.1, 1e-12);
    sp_cdb_clear(&db);
}

TEST(retrieve_finds_the_nearest_fit_of_the_template_and_leaves_out_the_excluded)
{
    sp_template bar;
    make_template(&bar);
    const double values[] = {0, 1, 3, 7};
    sp_cdb db;
    make_db(&db, values, 4);
    double params[SP_TEMPLATE_MAX_PARAMS] = {2.6};
    sp_retrieval r = sp_retrieve(&db, &bar, params, NAN, NULL, 0, -1);
    CHECK_INT(r.shape, 2);
    CHECK_NEAR(r.distance, 0.04, 1e-9);
    /* the shape itself left out (as evaluation does): the next nearest */
    r = sp_retrieve(&db, &bar, params, NAN, NULL, 0, 2);
    CHECK_INT(r.shape, 1);
    CHECK_NEAR(r.distance, 0.16, 1e-9);
    /* the "lone" shape's fit is of another template: never retrieved for bar */
    params[0] = 5;
    r = sp_retrieve(&db, &bar, params, NAN, NULL, 0, -1);
    CHECK(r.shape != 4);
    sp_cdb_clear(&db);
}
