#include "gen.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

#include "family.h"

static const sp_gen_family *const families[] = {
    &sp_gen_chair,   &sp_gen_sofa,    &sp_gen_bench, &sp_gen_table, &sp_gen_desk,
    &sp_gen_dresser, &sp_gen_monitor, &sp_gen_mug,   &sp_gen_lamp,  &sp_gen_airplane,
};
#define N_FAMILIES ((int)(sizeof families / sizeof families[0]))

/* Shapes of no family (issue 13: objects a parse must answer "none" to). Reachable by name
 * (sp_gen_family_find) at indices from N_FAMILIES on, but not counted by
 * sp_gen_family_count, so nothing that walks the families (the default collection, and
 * so the models) ever makes one unless asked for by name. */
static const sp_gen_family *const extras[] = {&sp_gen_unknown};
#define N_EXTRAS ((int)(sizeof extras / sizeof extras[0]))

static const sp_gen_family *family_at(int i)
{
    return i >= 0 && i < N_FAMILIES ? families[i]
           : i >= N_FAMILIES && i < N_FAMILIES + N_EXTRAS ? extras[i - N_FAMILIES]
                                                          : NULL;
}

int sp_gen_family_count(void)
{
    return N_FAMILIES;
}

const char *sp_gen_family_name(int i)
{
    return family_at(i) ? family_at(i)->name : NULL;
}

int sp_gen_family_find(const char *name)
{
    for (int i = 0; name && i < N_FAMILIES + N_EXTRAS; i++)
        if (strcmp(family_at(i)->name, name) == 0)
            return i;
    return -1;
}

int sp_gen_family_labels(int family, const char *const **labels)
{
    if (!family_at(family))
        return 0;
    if (labels)
        *labels = family_at(family)->labels;
    return family_at(family)->n_labels;
}

int sp_gen_style_count(int family)
{
    return family_at(family) ? family_at(family)->n_styles : 0;
}

const sp_gen_style *sp_gen_style_at(int family, int i)
{
    if (!family_at(family) || i < 0 || i >= family_at(family)->n_styles)
        return NULL;
    return &family_at(family)->styles[i];
}

const char *sp_gen_style_mirror(int family, int i)
{
    const sp_gen_family *f = family_at(family);
    if (!f || !f->mirror_structures || i < 0 || i >= f->n_styles)
        return NULL;
    return f->mirror_structures[i];
}

int sp_gen_pick(sp_gen_ctx *g, const double *w, int n)
{
    double sum = 0;
    for (int i = 0; i < n; i++)
        sum += w[i];
    double u = sp_rng_uniform(g->rng) * sum;
    for (int i = 0; i < n; i++) {
        if (u < w[i])
            return i;
        u -= w[i];
    }
    return n - 1; /* rounding left u a hair above the last weight */
}

/* splitmix64's finaliser: a bijection that spreads neighbouring inputs apart. */
static uint64_t mix64(uint64_t z)
{
    z += 0x9e3779b97f4a7c15ULL;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
    return z ^ (z >> 31);
}

static uint64_t fnv1a(const char *s)
{
    uint64_t h = 0xcbf29ce484222325ULL;
    for (; *s; s++)
        h = (h ^ (unsigned char)*s) * 0x100000001b3ULL;
    return h;
}

int sp_gen_shape(int family, int index, uint64_t seed, const char *style, sp_mesh *out,
                 sp_gen_info *info, sp_error *err)
{
    sp_mesh_init(out);
    if (!family_at(family))
        return sp_fail(err, SP_EINVAL, "gen: family %d out of range (%d families)", family,
                       N_FAMILIES);
    const sp_gen_family *fam = family_at(family);
    if (index < 0)
        return sp_fail(err, SP_EINVAL, "gen: %s: index %d is negative", fam->name, index);
    int forced = -1;
    if (style) {
        for (int i = 0; i < fam->n_styles; i++)
            if (strcmp(fam->styles[i].name, style) == 0)
                forced = i;
        if (forced < 0)
            return sp_fail(err, SP_EINVAL, "gen: %s has no style \"%s\"", fam->name, style);
    }
    /* The stream depends on the family's name, the index and the seed only. */
    sp_rng rng;
    sp_rng_seed(&rng, mix64(mix64(seed ^ fnv1a(fam->name)) + (uint64_t)index));
    sp_gen_ctx g = {.rng = &rng};
    sp_prim_init(&g.prim, out, err);
    for (int k = 0; k < fam->n_labels; k++) {
        int l = sp_mesh_label(out, fam->labels[k], err);
        if (l != k) {
            sp_mesh_clear(out);
            if (l < 0)
                return err ? err->code : SP_ELIMIT;
            return sp_fail(err, SP_EINVAL, "gen: %s: label \"%s\" listed twice", fam->name,
                           fam->labels[k]);
        }
    }
    double w[SP_GEN_MAX_STYLES];
    for (int i = 0; i < fam->n_styles && i < SP_GEN_MAX_STYLES; i++)
        w[i] = fam->styles[i].weight;
    int s =
        sp_gen_pick(&g, w, fam->n_styles < SP_GEN_MAX_STYLES ? fam->n_styles : SP_GEN_MAX_STYLES);
    /* (drawn even when a style is forced, so that the rest of the stream is the same) */
    if (forced >= 0)
        s = forced;
    fam->build(&g, s);
    if (g.prim.rc) {
        sp_error_prefix(err, "gen: %s %d (%s): ", fam->name, index, fam->styles[s].name);
        sp_mesh_clear(out);
        return g.prim.rc;
    }
    if (out->n_faces == 0) {
        sp_mesh_clear(out);
        return sp_fail(err, SP_EINVAL, "gen: %s %d (%s) came out empty", fam->name, index,
                       fam->styles[s].name);
    }
    for (size_t f = 0; f < out->n_faces; f++)
        if (out->face_label[f] < 0 || out->face_label[f] >= fam->n_labels) {
            sp_mesh_clear(out);
            return sp_fail(err, SP_EINVAL, "gen: %s %d (%s): face %zu has no family label",
                           fam->name, index, fam->styles[s].name, f);
        }
    /* Rest on the floor, centred in x and z. */
    sp_bounds b = sp_mesh_bounds(out);
    float dx = -0.5f * (b.lo[0] + b.hi[0]), dy = -b.lo[1], dz = -0.5f * (b.lo[2] + b.hi[2]);
    for (size_t i = 0; i < out->n_vertices; i++) {
        out->v[3 * i] += dx;
        out->v[3 * i + 1] += dy;
        out->v[3 * i + 2] += dz;
    }
    if (info) {
        memset(info, 0, sizeof *info);
        snprintf(info->family, sizeof info->family, "%s", fam->name);
        info->index = index;
        info->seed = seed;
        snprintf(info->structure, sizeof info->structure, "%s",
                 g.structure ? g.structure : fam->styles[s].structure);
        snprintf(info->style, sizeof info->style, "%s", fam->styles[s].name);
        info->exact = fam->styles[s].exact;
    }
    return 0;
}
