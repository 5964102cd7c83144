/* Templates: the loader's errors, exact connectors and groups, and the shipped catalogue. */
#include <stdlib.h>
#include <string.h>

#include "rng.h"
#include "template.h"
#include "test.h"

/* A small chair: seat, back glued on top at the back edge, four corner legs, two arms. */
static const char *chair_json =
    "{\"name\": \"t_chair\", \"families\": [\"chair\"], \"nodes\": ["
    " {\"name\": \"seat\", \"label\": \"seat\","
    "  \"size\": {\"x\": [0.2, 0.6], \"y\": [0.02, 0.1], \"z\": [0.2, 0.6]},"
    "  \"centre\": {\"x\": [-0.1, 0.1], \"y\": [-0.2, 0.2], \"z\": [-0.1, 0.1]}},"
    " {\"name\": \"back\", \"label\": \"back\", \"parent\": \"seat\", \"face\": \"top\","
    "  \"size\": {\"x\": \"parent\", \"y\": [0.1, 0.5], \"z\": [0.02, 0.1]},"
    "  \"offset\": {\"z\": \"back\"}},"
    " {\"name\": \"leg_rf\", \"label\": \"leg\", \"parent\": \"seat\", \"face\": \"bottom\"},"
    " {\"name\": \"leg_lb\", \"label\": \"leg\", \"parent\": \"seat\", \"face\": \"bottom\","
    "  \"size\": {\"x\": [0.01, 0.08], \"y\": [0.1, 0.5], \"z\": [0.01, 0.08]},"
    "  \"offset\": {\"x\": [0, 0.3], \"z\": [0, 0.3]}},"
    " {\"name\": \"leg_rb\", \"label\": \"leg\", \"parent\": \"seat\", \"face\": \"bottom\"},"
    " {\"name\": \"leg_lf\", \"label\": \"leg\", \"parent\": \"seat\", \"face\": \"bottom\"},"
    " {\"name\": \"arm_l\", \"label\": \"arm\", \"parent\": \"seat\", \"face\": \"top\","
    "  \"size\": {\"x\": [0.02, 0.08], \"y\": [0.05, 0.3], \"z\": [0.1, 0.5]},"
    "  \"offset\": {\"x\": \"left\", \"z\": [0.3, 1.0]}},"
    " {\"name\": \"arm_r\", \"label\": \"arm\", \"parent\": \"seat\", \"face\": \"top\"}"
    "], \"groups\": ["
    " {\"type\": \"corners\", \"members\": [\"leg_lb\", \"leg_rb\", \"leg_lf\", \"leg_rf\"]},"
    " {\"type\": \"mirror\", \"axis\": \"x\", \"members\": [\"arm_l\", \"arm_r\"]}"
    "]}";

static void random_params(const sp_template *t, sp_rng *r, double *p)
{
    for (int i = 0; i < t->n_params; i++)
        p[i] = t->params[i].lo + (t->params[i].hi - t->params[i].lo) * sp_rng_uniform(r);
}

TEST(template_compiles_free_values_to_named_ranged_parameters)
{
    sp_template t;
    sp_error err = {0};
    REQUIRE(sp_template_parse(chair_json, "inline", &t, &err) == 0);
    CHECK_INT(t.n_nodes, 8);
    /* seat 3 sizes + 3 centre; back 2 sizes; legs 3 sizes + 2 offsets; arms 3 + 1 */
    CHECK_INT(t.n_params, 6 + 2 + 5 + 4);
    CHECK(strcmp(t.params[0].name, "seat.size.x") == 0);
    CHECK_NEAR(t.params[0].start, 0.4, 1e-6);
    CHECK(t.nodes[0].parent == -1);
    for (int i = 1; i < t.n_nodes; i++)
        CHECK(t.nodes[i].parent >= 0 && t.nodes[i].parent < i);
    for (int i = 0; i < t.n_nodes; i++)
        CHECK(t.nodes[i].copy_of < i);
}

TEST(instantiate_honours_connectors_pins_and_groups_exactly)
{
    sp_template t;
    sp_error err = {0};
    REQUIRE(sp_template_parse(chair_json, "inline", &t, &err) == 0);
    int seat = sp_template_node_index(&t, "seat"), back = sp_template_node_index(&t, "back");
    int lb = sp_template_node_index(&t, "leg_lb"), rb = sp_template_node_index(&t, "leg_rb");
    int lf = sp_template_node_index(&t, "leg_lf"), rf = sp_template_node_index(&t, "leg_rf");
    int al = sp_template_node_index(&t, "arm_l"), ar = sp_template_node_index(&t, "arm_r");
    sp_rng r;
    sp_rng_seed(&r, 3);
    for (int trial = 0; trial < 50; trial++) {
        double p[SP_TEMPLATE_MAX_PARAMS];
        sp_box b[SP_TEMPLATE_MAX_NODES];
        random_params(&t, &r, p);
        sp_template_instantiate(&t, p, b);
        const sp_box *s = &b[seat];
        float seat_top = s->c[1] + 0.5f * s->s[1], seat_bottom = s->c[1] - 0.5f * s->s[1];
        /* back: on the top face, same width, flush with the seat's back (-z) side */
        CHECK_NEAR(b[back].c[1] - 0.5f * b[back].s[1], seat_top, 1e-6);
        CHECK_NEAR(b[back].s[0], s->s[0], 0);
        CHECK_NEAR(b[back].c[2] - 0.5f * b[back].s[2], s->c[2] - 0.5f * s->s[2], 1e-6);
        /* legs: hang from the bottom face, same size, mirrored across both mid-planes */
        int legs[4] = {lb, rb, lf, rf};
        for (int k = 0; k < 4; k++) {
            CHECK_NEAR(b[legs[k]].c[1] + 0.5f * b[legs[k]].s[1], seat_bottom, 1e-6);
            for (int a = 0; a < 3; a++)
                CHECK_NEAR(b[legs[k]].s[a], b[lb].s[a], 0);
        }
        CHECK_NEAR(b[rb].c[0] - s->c[0], -(b[lb].c[0] - s->c[0]), 1e-6);
        CHECK_NEAR(b[rb].c[2], b[lb].c[2], 0);
        CHECK_NEAR(b[lf].c[2] - s->c[2], -(b[lb].c[2] - s->c[2]), 1e-6);
        CHECK_NEAR(b[rf].c[0] - s->c[0], -(b[lb].c[0] - s->c[0]), 1e-6);
        CHECK_NEAR(b[rf].c[2] - s->c[2], -(b[lb].c[2] - s->c[2]), 1e-6);
        CHECK(b[lb].c[0] < s->c[0] && b[lb].c[2] < s->c[2]); /* left is -x, back is -z */
        /* arms: pinned to the left edge, the right one mirrored */
        CHECK_NEAR(b[al].c[0] - 0.5f * b[al].s[0], s->c[0] - 0.5f * s->s[0], 1e-6);
        CHECK_NEAR(b[ar].c[0] + 0.5f * b[ar].s[0], s->c[0] + 0.5f * s->s[0], 1e-6);
        CHECK_NEAR(b[ar].c[2], b[al].c[2], 0);
        CHECK_NEAR(b[ar].c[1], b[al].c[1], 0);
    }
}

TEST(mirror_across_the_face_normal_uses_opposite_faces)
{
    const char *plane =
        "{\"name\": \"t_plane\", \"families\": [\"airplane\"], \"nodes\": ["
        " {\"name\": \"body\", \"label\": \"body\","
        "  \"size\": {\"x\": [0.05, 0.2], \"y\": [0.05, 0.2], \"z\": [0.5, 0.9]},"
        "  \"centre\": {\"x\": [-0.1, 0.1], \"y\": [-0.1, 0.1], \"z\": [-0.1, 0.1]}},"
        " {\"name\": \"wing_l\", \"label\": \"wing\", \"parent\": \"body\", \"face\": \"left\","
        "  \"size\": {\"x\": [0.2, 0.4], \"y\": [0.01, 0.03], \"z\": [0.05, 0.2]},"
        "  \"offset\": {\"y\": [0, 1], \"z\": [0.3, 0.7]}},"
        " {\"name\": \"wing_r\", \"label\": \"wing\", \"parent\": \"body\", \"face\": \"right\"}"
        "], \"groups\": [{\"type\": \"mirror\", \"axis\": \"x\", \"members\": [\"wing_l\", \"wing_r\"]}]}";
    sp_template t;
    sp_error err = {0};
    REQUIRE(sp_template_parse(plane, "inline", &t, &err) == 0);
    double p[SP_TEMPLATE_MAX_PARAMS];
    sp_box b[SP_TEMPLATE_MAX_NODES];
    sp_template_start(&t, p);
    sp_template_instantiate(&t, p, b);
    CHECK_NEAR(b[1].c[0] + 0.5f * b[1].s[0], b[0].c[0] - 0.5f * b[0].s[0], 1e-6);
    CHECK_NEAR(b[2].c[0] - 0.5f * b[2].s[0], b[0].c[0] + 0.5f * b[0].s[0], 1e-6);
    CHECK_NEAR(b[1].c[2], b[2].c[2], 0);
    CHECK_NEAR(b[1].c[1], b[2].c[1], 0);
}

TEST(mirror_pairs_may_hang_from_mirrored_parents)
{
    const char *plane =
        "{\"name\": \"t_jet\", \"families\": [\"airplane\"], \"nodes\": ["
        " {\"name\": \"body\", \"label\": \"body\","
        "  \"size\": {\"x\": [0.05, 0.2], \"y\": [0.05, 0.2], \"z\": [0.5, 0.9]},"
        "  \"centre\": {\"x\": [-0.1, 0.1], \"y\": [-0.1, 0.1], \"z\": [-0.1, 0.1]}},"
        " {\"name\": \"eng_r\", \"label\": \"engine\", \"parent\": \"wing_r\", \"face\": \"bottom\"},"
        " {\"name\": \"wing_l\", \"label\": \"wing\", \"parent\": \"body\", \"face\": \"left\","
        "  \"size\": {\"x\": [0.2, 0.4], \"y\": [0.01, 0.03], \"z\": [0.05, 0.2]},"
        "  \"offset\": {\"y\": [0, 1], \"z\": [0.3, 0.7]}},"
        " {\"name\": \"wing_r\", \"label\": \"wing\", \"parent\": \"body\", \"face\": \"right\"},"
        " {\"name\": \"eng_l\", \"label\": \"engine\", \"parent\": \"wing_l\", \"face\": \"bottom\","
        "  \"size\": {\"x\": [0.02, 0.06], \"y\": [0.02, 0.06], \"z\": [0.05, 0.15]},"
        "  \"offset\": {\"x\": [0.2, 0.8], \"z\": [0.2, 0.8]}}"
        "], \"groups\": [{\"type\": \"mirror\", \"axis\": \"x\", \"members\": [\"eng_l\", \"eng_r\"]},"
        " {\"type\": \"mirror\", \"axis\": \"x\", \"members\": [\"wing_l\", \"wing_r\"]}]}";
    sp_template t;
    sp_error err = {0};
    int rc = sp_template_parse(plane, "inline", &t, &err);
    if (rc)
        printf("    %s\n", err.msg);
    REQUIRE(rc == 0);
    CHECK_INT(t.n_params, 6 + 5 + 5);
    int body = sp_template_node_index(&t, "body");
    int el = sp_template_node_index(&t, "eng_l"), er = sp_template_node_index(&t, "eng_r");
    sp_rng r;
    sp_rng_seed(&r, 9);
    for (int trial = 0; trial < 20; trial++) {
        double p[SP_TEMPLATE_MAX_PARAMS];
        sp_box b[SP_TEMPLATE_MAX_NODES];
        random_params(&t, &r, p);
        sp_template_instantiate(&t, p, b);
        CHECK_NEAR(b[er].c[0] - b[body].c[0], -(b[el].c[0] - b[body].c[0]), 1e-5);
        CHECK_NEAR(b[er].c[1], b[el].c[1], 0);
        CHECK_NEAR(b[er].c[2], b[el].c[2], 0);
        CHECK_NEAR(b[er].s[0], b[el].s[0], 0);
    }
    /* engines under wings that are not a mirror pair are refused (the wing group removed) */
    const char *from = "{\"type\": \"mirror\", \"axis\": \"x\", \"members\": [\"wing_l\", \"wing_r\"]}";
    const char *at = strstr(plane, from);
    REQUIRE(at);
    char bad[4096];
    snprintf(bad, sizeof bad, "%.*s%s", (int)(at - plane) - 2, plane, at + strlen(from));
    CHECK_INT(sp_template_parse(bad, "bad.json", &t, &err), SP_EFORMAT);
    CHECK(strstr(err.msg, "node eng_r") && strstr(err.msg, "mirror of wing_l"));
}

/* Replaces the first occurrence of `from` in chair_json by `to` and parses the result;
 * the parse must fail with SP_EFORMAT and a message containing every given fragment. */
static void expect_error(const char *from, const char *to, const char *frag1, const char *frag2)
{
    const char *at = strstr(chair_json, from);
    if (!at) {
        sp_test_failf(__FILE__, __LINE__, "fixture lacks '%s'", from);
        return;
    }
    size_t n = strlen(chair_json) + strlen(to) + 1;
    char *json = malloc(n);
    if (!json)
        return;
    size_t head = (size_t)(at - chair_json);
    memcpy(json, chair_json, head);
    strcpy(json + head, to);
    strcat(json, at + strlen(from));
    sp_template t;
    sp_error err = {0};
    int rc = sp_template_parse(json, "bad.json", &t, &err);
    if (rc != SP_EFORMAT)
        sp_test_failf(__FILE__, __LINE__, "'%s' -> '%s': rc %d, expected a format error", from,
                      to, rc);
    else if (!strstr(err.msg, "bad.json") || !strstr(err.msg, frag1) ||
             (frag2 && !strstr(err.msg, frag2)))
        sp_test_failf(__FILE__, __LINE__, "message '%s' lacks '%s'/'%s'", err.msg, frag1,
                      frag2 ? frag2 : "");
    free(json);
}

TEST(loader_names_file_template_node_and_field_of_each_error)
{
    expect_error("\"label\": \"back\", \"parent\": \"seat\"", "\"label\": \"back\", \"parent\": \"sat\"",
                 "node back", "unknown parent 'sat'");
    expect_error("\"face\": \"top\",  \"size\": {\"x\": \"parent\"",
                 "\"face\": \"upside\",  \"size\": {\"x\": \"parent\"", "node back", "face");
    expect_error("\"y\": [0.02, 0.1]", "\"y\": [0.0, 0.1]", "node seat",
                 "non-positive size range");
    expect_error("\"y\": [0.02, 0.1]", "\"y\": [-0.1, -0.05]", "field size.y",
                 "non-positive size range");
    expect_error("\"y\": [0.02, 0.1]", "\"y\": [0.1, 0.02]", "field size.y", "empty range");
    expect_error("\"members\": [\"arm_l\", \"arm_r\"]", "\"members\": []", "groups[1]",
                 "empty group");
    expect_error("\"members\": [\"arm_l\", \"arm_r\"]", "\"members\": [\"arm_l\", \"arm_x\"]",
                 "groups[1]", "unknown member 'arm_x'");
    expect_error("\"name\": \"t_chair\"", "\"name\": \"t chair\"", "field name", "letters");
    expect_error("\"offset\": {\"z\": \"back\"}", "\"offset\": {\"z\": \"left\"}", "node back",
                 "not a pin for axis z");
    expect_error("\"offset\": {\"z\": \"back\"}", "\"offset\": {\"y\": [0, 1]}", "offset.y",
                 "face normal");
    expect_error("\"label\": \"arm\", \"parent\": \"seat\", \"face\": \"top\"}",
                 "\"label\": \"arm\", \"parent\": \"seat\", \"face\": \"bottom\"}", "node arm_r",
                 "same face");
    expect_error("\"centre\": {", "\"colour\": 1, \"centre\": {", "node seat",
                 "unknown field");
    expect_error("\"name\": \"leg_rf\"", "\"name\": \"leg_rf\", \"size\": {}", "node leg_rf",
                 "remove them");
}

TEST(a_box_marked_a_piece_of_another_node_is_that_node_s_part_instance)
{
    /* the chair's back declared a piece of the seat (labelled seat, as it must be) */
    const char *from = "\"name\": \"back\", \"label\": \"back\", \"parent\": \"seat\"";
    const char *to = "\"name\": \"back\", \"label\": \"seat\", \"parent\": \"seat\", "
                     "\"instance\": \"parent\"";
    const char *at = strstr(chair_json, from);
    REQUIRE(at);
    char json[4096];
    snprintf(json, sizeof json, "%.*s%s%s", (int)(at - chair_json), chair_json, to,
             at + strlen(from));
    sp_template t;
    sp_error err = {0};
    REQUIRE(sp_template_parse(json, "piece.json", &t, &err) == 0);
    int seat = sp_template_node_index(&t, "seat"), back = sp_template_node_index(&t, "back");
    int leg = sp_template_node_index(&t, "leg_lb");
    CHECK_INT(t.nodes[back].instance, seat);
    CHECK_INT(t.nodes[seat].instance, seat);
    CHECK_INT(t.nodes[leg].instance, leg);
    /* a piece with a label of its own, a root piece, and a value other than "parent" */
    expect_error(from, "\"name\": \"back\", \"label\": \"back\", \"parent\": \"seat\", "
                       "\"instance\": \"parent\"", "node back", "has its label (seat)");
    expect_error("\"name\": \"seat\", \"label\": \"seat\",",
                 "\"name\": \"seat\", \"label\": \"seat\", \"instance\": \"parent\",",
                 "node seat", "root node");
    expect_error(from, "\"name\": \"back\", \"label\": \"seat\", \"parent\": \"seat\", "
                       "\"instance\": \"own\"", "node back", "unknown node 'own'");
    /* by name: one leg a piece of another (same label), but not of a piece itself */
    expect_error("\"name\": \"leg_rf\", \"label\": \"leg\",",
                 "\"name\": \"leg_rf\", \"label\": \"leg\", \"instance\": \"leg_rf\",",
                 "node leg_rf", "part of its own");
}

TEST(loader_reports_cycles_second_roots_and_broken_json)
{
    /* seat's parent is back and back's parent is seat: no root at all */
    expect_error("{\"name\": \"seat\", \"label\": \"seat\",",
                 "{\"name\": \"seat\", \"label\": \"seat\", \"parent\": \"back\", \"face\": \"bottom\",",
                 "no root", NULL);
    /* the legs hang from a leg that hangs from another leg: a cycle away from the root */
    const char *cyc =
        "{\"name\": \"t_cycle\", \"families\": [\"chair\"], \"nodes\": ["
        " {\"name\": \"seat\", \"label\": \"seat\","
        "  \"size\": {\"x\": [0.2, 0.6], \"y\": [0.02, 0.1], \"z\": [0.2, 0.6]},"
        "  \"centre\": {\"x\": [-0.1, 0.1], \"y\": [-0.2, 0.2], \"z\": [-0.1, 0.1]}},"
        " {\"name\": \"a\", \"label\": \"leg\", \"parent\": \"b\", \"face\": \"bottom\","
        "  \"size\": {\"x\": [0.01, 0.1], \"y\": [0.01, 0.1], \"z\": [0.01, 0.1]}},"
        " {\"name\": \"b\", \"label\": \"leg\", \"parent\": \"a\", \"face\": \"bottom\","
        "  \"size\": {\"x\": [0.01, 0.1], \"y\": [0.01, 0.1], \"z\": [0.01, 0.1]}}]}";
    sp_template t;
    sp_error err = {0};
    CHECK_INT(sp_template_parse(cyc, "cyc.json", &t, &err), SP_EFORMAT);
    CHECK(strstr(err.msg, "cycle") && strstr(err.msg, "cyc.json") && strstr(err.msg, "t_cycle"));
    expect_error("\"name\": \"back\", \"label\": \"back\", \"parent\": \"seat\", \"face\": \"top\",",
                 "\"name\": \"back\", \"label\": \"back\", \"centre\": {\"x\": [0,1], \"y\": [0,1], \"z\": [0,1]},",
                 "second root", NULL);
    CHECK_INT(sp_template_parse("{\"name\": \"x\", ", "trunc.json", &t, &err), SP_EFORMAT);
    CHECK(strstr(err.msg, "trunc.json") && strstr(err.msg, "not valid JSON"));
    CHECK_INT(sp_template_load("/nonexistent/t.json", &t, &err), SP_EIO);
    CHECK(strstr(err.msg, "/nonexistent/t.json") != NULL);
}

TEST(catalogue_loads_every_family_with_valid_labels)
{
    sp_catalogue c;
    sp_error err = {0};
    int rc = sp_catalogue_load("models/templates", &c, &err);
    if (rc)
        printf("    %s\n", err.msg);
    REQUIRE(rc == 0);
    static const char *const families[] = {"chair", "sofa", "bench", "table", "desk",
                                           "dresser", "monitor", "mug", "lamp", "airplane"};
    for (size_t i = 0; i < sizeof families / sizeof families[0]; i++) {
        const sp_family *f = sp_catalogue_family(&c, families[i]);
        CHECK(f != NULL);
        if (f)
            CHECK(f->n_templates >= 1);
    }
    CHECK(c.n_templates >= 18 && c.n_templates <= 30);
    printf("    %d families, %d templates\n", c.n_families, c.n_templates);
    /* every template instantiates to finite boxes with positive sizes at its start */
    for (int i = 0; i < c.n_templates; i++) {
        double p[SP_TEMPLATE_MAX_PARAMS];
        sp_box b[SP_TEMPLATE_MAX_NODES];
        sp_template_start(&c.templates[i], p);
        sp_template_instantiate(&c.templates[i], p, b);
        for (int k = 0; k < c.templates[i].n_nodes; k++)
            CHECK(sp_box_volume(&b[k]) > 0 && isfinite(b[k].c[0]) && isfinite(b[k].c[1]));
    }
    sp_catalogue_clear(&c);
}

TEST(catalogue_errors_name_the_folder)
{
    sp_catalogue c;
    sp_error err = {0};
    CHECK_INT(sp_catalogue_load("/nonexistent", &c, &err), SP_EIO);
    CHECK(strstr(err.msg, "/nonexistent/families.json") != NULL);
    CHECK(c.templates == NULL);
}

TEST(normalised_parameters_give_the_same_instance_scaled_to_diagonal_one)
{
    sp_template t;
    sp_error err = {0};
    REQUIRE(sp_template_parse(chair_json, "inline", &t, &err) == 0);
    sp_rng r;
    sp_rng_seed(&r, 21);
    int inside = 0;
    for (int trial = 0; trial < 30; trial++) {
        double p[SP_TEMPLATE_MAX_PARAMS], q[SP_TEMPLATE_MAX_PARAMS];
        sp_box a[SP_TEMPLATE_MAX_NODES], b[SP_TEMPLATE_MAX_NODES];
        random_params(&t, &r, p);
        int rc = sp_template_normalise_params(&t, p, q);
        REQUIRE(rc >= 0);
        inside += rc;
        sp_template_instantiate(&t, p, a);
        sp_template_instantiate(&t, q, b);
        sp_bounds ra = sp_bounds_of_boxes(a, (size_t)t.n_nodes);
        sp_bounds rb = sp_bounds_of_boxes(b, (size_t)t.n_nodes);
        float d = sp_bounds_diagonal(&ra);
        CHECK_NEAR(sp_bounds_diagonal(&rb), 1.0, 1e-5);
        for (int k = 0; k < 3; k++)
            CHECK_NEAR(rb.lo[k] + rb.hi[k], 0.0, 1e-5);
        for (int i = 0; i < t.n_nodes; i++)
            for (int k = 0; k < 3; k++) {
                float ca = 0.5f * (ra.lo[k] + ra.hi[k]);
                CHECK_NEAR(b[i].c[k], (a[i].c[k] - ca) / d, 1e-5);
                CHECK_NEAR(b[i].s[k], a[i].s[k] / d, 1e-5);
            }
    }
    CHECK(inside > 0 && inside < 30); /* some draws fall outside the ranges once scaled */
}
