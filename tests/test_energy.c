/* test_energy.c - the projection kernel: every variant this CPU can run (sp_energy_isa)
 * against a plain scalar reference written here, bit for bit, and its distances on cases
 * whose answer is known. The reference follows the order of operations energy.c and
 * energy.h state (per pair, then the lane-wise sum), so equality is exact, not a tolerance. */
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "energy.h"
#include "rng.h"
#include "test.h"

static float ref_d2(const sp_box *b, float x, float y, float z)
{
    float qx = fabsf(x - b->c[0]) - 0.5f * b->s[0];
    float qy = fabsf(y - b->c[1]) - 0.5f * b->s[1];
    float qz = fabsf(z - b->c[2]) - 0.5f * b->s[2];
    float ox = qx > 0.0f ? qx : 0.0f, oy = qy > 0.0f ? qy : 0.0f, oz = qz > 0.0f ? qz : 0.0f;
    float qm = qx > qy ? qx : qy;
    qm = qm > qz ? qm : qz;
    float in = qm < 0.0f ? qm : 0.0f;
    return ox * ox + oy * oy + oz * oz + in * in;
}

/* Scalar: nearest box per point, then SP_ENERGY_SUM_LANES interleaved sums folded in halves. */
static float ref_projection(const sp_box *boxes, int nb, const sp_points *p)
{
    float acc[SP_ENERGY_SUM_LANES] = {0};
    for (size_t i = 0; i < p->n; i++) {
        float m = ref_d2(&boxes[0], p->x[i], p->y[i], p->z[i]);
        for (int j = 1; j < nb; j++) {
            float d2 = ref_d2(&boxes[j], p->x[i], p->y[i], p->z[i]);
            m = d2 < m ? d2 : m;
        }
        acc[i % SP_ENERGY_SUM_LANES] += sqrtf(m);
    }
    for (int w = SP_ENERGY_SUM_LANES / 2; w >= 1; w /= 2)
        for (int k = 0; k < w; k++)
            acc[k] += acc[k + w];
    return acc[0] / (float)p->n;
}

static int same_bits(float a, float b)
{
    return memcmp(&a, &b, sizeof a) == 0;
}

TEST(energy_every_isa_the_cpu_runs_matches_the_scalar_reference_bit_for_bit)
{
    enum { MAXN = 2003, NB = 12 };
    float *xyz = malloc(3 * MAXN * sizeof *xyz), *scratch = malloc(MAXN * sizeof *scratch);
    REQUIRE(xyz && scratch);
    float *x = xyz, *y = xyz + MAXN, *z = xyz + 2 * MAXN;
    sp_rng r;
    sp_rng_seed(&r, 14);
    sp_box boxes[NB];
    for (int j = 0; j < NB; j++)
        for (int k = 0; k < 3; k++) {
            boxes[j].c[k] = (float)sp_rng_uniform(&r) - 0.5f;
            boxes[j].s[k] = 0.02f + 0.4f * (float)sp_rng_uniform(&r);
        }
    boxes[3].s[1] = 0.0f;   /* a flat box: its surface is a rectangle */
    boxes[5].s[0] = -0.1f;  /* a negative size still counts as its degenerate surface */
    for (int i = 0; i < MAXN; i++) {
        x[i] = 1.2f * (float)sp_rng_uniform(&r) - 0.6f;
        y[i] = 1.2f * (float)sp_rng_uniform(&r) - 0.6f;
        z[i] = 1.2f * (float)sp_rng_uniform(&r) - 0.6f;
    }
    /* points exactly on a face, on an edge, at a centre */
    x[0] = boxes[0].c[0] + 0.5f * boxes[0].s[0];
    y[0] = boxes[0].c[1];
    z[0] = boxes[0].c[2];
    x[1] = boxes[1].c[0] - 0.5f * boxes[1].s[0];
    y[1] = boxes[1].c[1] + 0.5f * boxes[1].s[1];
    z[1] = boxes[1].c[2];
    x[2] = boxes[2].c[0];
    y[2] = boxes[2].c[1];
    z[2] = boxes[2].c[2];

    /* sizes around the block of 16: a tail alone, a block, a block and a tail, many */
    static const size_t sizes[] = {1, 7, 15, 16, 17, 31, 33, 2000, 2003};
    int ran[SP_ENERGY_ISA_COUNT] = {0};
    for (size_t t = 0; t < sizeof sizes / sizeof sizes[0]; t++) {
        sp_points p = {x, y, z, sizes[t]};
        for (int nb = 1; nb <= NB; nb += 5) {
            float want = ref_projection(boxes, nb, &p);
            for (int isa = SP_ENERGY_ISA_BASELINE; isa < SP_ENERGY_ISA_COUNT; isa++) {
                if (!sp_energy_isa_supported((sp_energy_isa)isa))
                    continue;
                float got = sp_energy_projection_isa((sp_energy_isa)isa, boxes, nb, &p, scratch);
                if (!same_bits(got, want))
                    sp_test_failf(__FILE__, __LINE__, "%s: n %zu, %d boxes: %.9g, reference %.9g",
                                  sp_energy_isa_name((sp_energy_isa)isa), sizes[t], nb,
                                  (double)got, (double)want);
                ran[isa]++;
            }
            CHECK(same_bits(sp_energy_projection(boxes, nb, &p, scratch), want));
        }
    }
    /* what this build must run everywhere: the baseline on x86-64, NEON on aarch64 */
#if defined(__x86_64__)
    CHECK(ran[SP_ENERGY_ISA_BASELINE] > 0);
#elif defined(__aarch64__)
    CHECK(ran[SP_ENERGY_ISA_NEON] > 0);
#endif
    CHECK(ran[sp_energy_isa_resolve(SP_ENERGY_ISA_AUTO)] > 0);
    free(xyz);
    free(scratch);
}

TEST(energy_eval_total_is_the_same_with_every_isa_forced)
{
    enum { N = 333 };
    float x[N], y[N], z[N], scratch[N];
    sp_rng r;
    sp_rng_seed(&r, 3);
    for (int i = 0; i < N; i++) {
        x[i] = (float)sp_rng_uniform(&r);
        y[i] = (float)sp_rng_uniform(&r);
        z[i] = 0.5f * (float)sp_rng_uniform(&r);
    }
    sp_points p = {x, y, z, N};
    sp_box b[3] = {{{0.5f, 0.5f, 0.25f}, {1, 1, 0.5f}}, {{0.2f, 0.8f, 0.1f}, {0.3f, 0.3f, 0.2f}},
                   {{0.7f, 0.2f, 0.3f}, {0.2f, 0.4f, 0.1f}}};
    sp_bounds sb = {{0, 0, 0}, {1, 1, 0.5f}};
    sp_energy_config cfg = sp_energy_default_config();
    CHECK_INT(cfg.isa, SP_ENERGY_ISA_AUTO);
    sp_energy_terms want, got;
    sp_energy_eval(b, 3, &p, &sb, &cfg, 0.5f, scratch, &want);
    CHECK(want.proj > 0 && isfinite(want.total));
    for (int isa = SP_ENERGY_ISA_BASELINE; isa < SP_ENERGY_ISA_COUNT; isa++) {
        if (!sp_energy_isa_supported((sp_energy_isa)isa))
            continue;
        cfg.isa = (sp_energy_isa)isa;
        sp_energy_eval(b, 3, &p, &sb, &cfg, 0.5f, scratch, &got);
        CHECK(same_bits(got.total, want.total));
        CHECK(same_bits(got.proj, want.proj));
    }
}

TEST(energy_projection_of_known_points_is_their_surface_distance)
{
    /* unit cube at the origin: a point 1 outside a face, one 0.5 inside (depth to the
     * nearest face 0.5 - 0.2 = 0.3), one at a corner's diagonal (sqrt 3 * 0.25) */
    float x[3] = {1.5f, 0.2f, 0.75f}, y[3] = {0, 0, 0.75f}, z[3] = {0, 0, 0.75f}, s[3];
    sp_box b = {{0, 0, 0}, {1, 1, 1}};
    for (int isa = SP_ENERGY_ISA_BASELINE; isa < SP_ENERGY_ISA_COUNT; isa++) {
        if (!sp_energy_isa_supported((sp_energy_isa)isa))
            continue;
        for (int i = 0; i < 3; i++) {
            sp_points p = {x + i, y + i, z + i, 1};
            float want = i == 0 ? 1.0f : i == 1 ? 0.3f : sqrtf(3.0f) * 0.25f;
            CHECK_NEAR(sp_energy_projection_isa((sp_energy_isa)isa, &b, 1, &p, s), want, 1e-6);
        }
    }
}

TEST(energy_isa_names_parse_and_an_isa_the_cpu_lacks_resolves_to_one_it_has)
{
    for (int isa = 0; isa < SP_ENERGY_ISA_COUNT; isa++) {
        sp_energy_isa back;
        CHECK_INT(sp_energy_isa_parse(sp_energy_isa_name((sp_energy_isa)isa), &back), 0);
        CHECK_INT(back, isa);
        CHECK(sp_energy_isa_supported(sp_energy_isa_resolve((sp_energy_isa)isa)));
        if (sp_energy_isa_supported((sp_energy_isa)isa) && isa != SP_ENERGY_ISA_AUTO)
            CHECK_INT(sp_energy_isa_resolve((sp_energy_isa)isa), isa);
    }
    sp_energy_isa out = SP_ENERGY_ISA_AVX2;
    CHECK_INT(sp_energy_isa_parse("sse9", &out), -1);
    CHECK_INT(sp_energy_isa_parse(NULL, &out), -1);
    CHECK_INT(out, SP_ENERGY_ISA_AVX2);
    CHECK(!strcmp(sp_energy_isa_name((sp_energy_isa)99), "?"));
    CHECK(sp_energy_isa_resolve(SP_ENERGY_ISA_AUTO) != SP_ENERGY_ISA_AUTO);
#if defined(__x86_64__)
    CHECK(!sp_energy_isa_supported(SP_ENERGY_ISA_NEON));
#elif defined(__aarch64__)
    CHECK(!sp_energy_isa_supported(SP_ENERGY_ISA_AVX2));
#endif
}
