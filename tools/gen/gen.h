/* gen.h - the procedural shape collection: deterministic, labelled meshes of the ten
 * families (DESIGN.md section 5), in real-world sizes and the canonical object frame.
 *
 * Owns: the family and style tables (static, read-only) and nothing else; the meshes it
 * builds belong to the caller. Promises: one (family, index, seed) gives one mesh, bit for
 * bit, whatever else is generated, in whatever order or on however many threads; no I/O,
 * no global mutable state.
 *
 * Every shape is metres, +Y up, its front towards +Z, resting on y = 0 and centred on the
 * origin in x and z (bounding-box centre). Each face carries a part label of its family's
 * label set (models/templates/families.json order, all of them registered in that order,
 * so label index k means the same in every shape of a family). Each shape records its
 * structural type: the name of the template whose structure it has, the ground truth of
 * template selection. Styles that no template captures exactly (a three-legged stool, a
 * sled-base chair, an L-shaped desk ...) record the nearest template and exact = 0; the
 * style name tells them apart. */
#ifndef SP_GEN_H
#define SP_GEN_H

#include <stdint.h>

#include "error.h"
#include "mesh.h"

#define SP_GEN_NAME_MAX 48

/* One style of a family: how often it is drawn and what it is, structurally. */
typedef struct {
    const char *name; /* "swivel_star", "stool_three_legs", ... */
    const char *structure; /* a template name of the family */
    int exact; /* 1: that template's structure exactly; 0: the nearest one */
    double weight; /* share of the family (a family's weights sum to 1) */
    const char *note; /* one line for people: what it looks like */
} sp_gen_style;

/* What a generated shape is. */
typedef struct {
    char family[SP_GEN_NAME_MAX];
    int index;
    uint64_t seed;
    char structure[SP_GEN_NAME_MAX];
    char style[SP_GEN_NAME_MAX];
    int exact;
} sp_gen_info;

int sp_gen_family_count(void);
/* The name of family i (0 <= i < count), or NULL. */
const char *sp_gen_family_name(int i);
/* The index of a family by name, or -1. */
int sp_gen_family_find(const char *name);
/* The family's part labels (families.json order) through *labels; returns their count,
 * 0 for a bad family. */
int sp_gen_family_labels(int family, const char *const **labels);
int sp_gen_style_count(int family);
/* Style i of a family, or NULL. */
const sp_gen_style *sp_gen_style_at(int family, int i);
/* The template a shape of style i has when drawn the other way round (a desk's single
 * pedestal under its left end instead of its right; the shape's structure then names it),
 * or NULL when the style has no such draw. */
const char *sp_gen_style_mirror(int family, int i);

/* Builds shape `index` (>= 0) of a family from seed into *out, which need not be
 * initialised and belongs to the caller afterwards (sp_mesh_clear); any old content is not
 * freed. style NULL draws the style from the family's shares; a style name forces it (the
 * rest of the shape is then drawn as usual). On failure *out is empty and err says why.
 * info (may be NULL) says what was built. */
int sp_gen_shape(int family, int index, uint64_t seed, const char *style, sp_mesh *out,
                 sp_gen_info *info, sp_error *err);

#endif
