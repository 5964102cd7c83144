/* template.h - structure-aware box templates: loading, validation, compilation to a
 * parameter vector, and instantiation of parameters into boxes (paper section 3.1).
 *
 * Owns: sp_template (a plain value: fixed-size arrays, no pointers, safe to copy and to
 * share read-only between threads) and sp_catalogue (the families and their templates).
 * Promises: a template that loaded is valid: nodes are stored parents first, every
 * connector, pin and symmetry group is resolved, and sp_template_instantiate honours all
 * of them exactly for any parameter vector. The file format is models/templates/README.md. */
#ifndef SP_TEMPLATE_H
#define SP_TEMPLATE_H

#include "error.h"
#include "geometry.h"

#define SP_NAME_MAX 48
#define SP_TEMPLATE_MAX_NODES 32
#define SP_TEMPLATE_MAX_PARAMS 96
#define SP_TEMPLATE_MAX_FAMILIES 8

/* Where one size or offset value of a node comes from. */
enum {
    SP_SLOT_PARAM,  /* params[index] */
    SP_SLOT_CONST,  /* value (a pinned offset) */
    SP_SLOT_PARENT, /* the parent's size on this axis */
    SP_SLOT_NONE    /* not used (the offset along a child's face normal) */
};

typedef struct {
    int kind;
    int index;
    float value;
} sp_slot;

typedef struct {
    char name[SP_NAME_MAX];
    char label[SP_NAME_MAX];
    int parent;       /* node index, -1 for the root */
    int normal_axis;  /* face normal of the connector: 0 x, 1 y, 2 z (-1 for the root) */
    int normal_sign;  /* +1 for top, right, front; -1 for bottom, left, back */
    sp_slot size[3];
    sp_slot place[3]; /* root: centre per axis; child: offset u per in-face axis */
    int copy_of;      /* group member copying another node's size and offsets, else -1 */
    int flip[3];      /* for copies: offset u becomes 1 - u on these axes */
    int instance;     /* the node whose part instance this box is: itself, or the node
                         its file field "instance" names (a piece of that node's part) */
} sp_template_node;

enum { SP_PARAM_SIZE, SP_PARAM_CENTRE, SP_PARAM_OFFSET };

typedef struct {
    char name[SP_NAME_MAX + 16]; /* "node.size.x" */
    float lo, hi, start;
    int kind; /* SP_PARAM_SIZE, SP_PARAM_CENTRE (the root's) or SP_PARAM_OFFSET */
    int axis; /* 0 x, 1 y, 2 z */
} sp_template_param;

typedef struct {
    char name[SP_NAME_MAX];
    char families[SP_TEMPLATE_MAX_FAMILIES][SP_NAME_MAX];
    int n_families;
    int n_nodes;
    sp_template_node nodes[SP_TEMPLATE_MAX_NODES];
    int n_params;
    sp_template_param params[SP_TEMPLATE_MAX_PARAMS];
    int symmetric_x; /* every instance is mirror-symmetric about the root's x mid-plane */
} sp_template;

/* Parses and validates one template from JSON text; `where` names the source in errors
 * ("models/templates/chair.json"). Fills *out on success; on failure *out is unspecified
 * and err says file, template, node and field. */
int sp_template_parse(const char *json, const char *where, sp_template *out, sp_error *err);

/* Reads and parses a template file. */
int sp_template_load(const char *path, sp_template *out, sp_error *err);

/* Boxes for a parameter vector: one per node, in node order, in the normalised frame.
 * params holds t->n_params values; values outside their range are used as given (the
 * optimiser keeps them in range; callers exploring may not). */
void sp_template_instantiate(const sp_template *t, const double *params, sp_box *boxes);

/* The parameters of the same instance seen in the normalised frame (bounding box of the
 * boxes centred on the origin, diagonal 1): sizes and the root's centre move and scale,
 * offsets are ratios and stay. Returns 1 when every value lies in its range, 0 when not
 * (out is filled either way), -1 when the instance has no extent. */
int sp_template_normalise_params(const sp_template *t, const double *params, double *out);

/* The template's start vector (each parameter's start value). */
void sp_template_start(const sp_template *t, double *params);

/* Index of a node by name, or -1. */
int sp_template_node_index(const sp_template *t, const char *name);

/* Whether the template serves a family. */
int sp_template_serves(const sp_template *t, const char *family);

/* --- The catalogue: families.json plus every template it names. ----------------------- */

#define SP_CATALOGUE_MAX_FAMILIES 32
#define SP_CATALOGUE_MAX_TEMPLATES 128
#define SP_FAMILY_MAX_LABELS 16

typedef struct {
    char name[SP_NAME_MAX];
    int n_labels;
    char labels[SP_FAMILY_MAX_LABELS][SP_NAME_MAX];
    int n_templates;
    int templates[SP_CATALOGUE_MAX_TEMPLATES]; /* indices into sp_catalogue.templates */
} sp_family;

typedef struct {
    int n_families;
    sp_family families[SP_CATALOGUE_MAX_FAMILIES];
    int n_templates;
    sp_template *templates; /* n_templates, owned by the catalogue */
} sp_catalogue;

/* Loads dir/families.json and dir/<name>.json for every template it lists; checks that
 * every box label belongs to each family its template serves and that a template's
 * "families" agrees with the lists. On success the caller owns *out
 * (sp_catalogue_clear); on failure nothing is left to free. */
int sp_catalogue_load(const char *dir, sp_catalogue *out, sp_error *err);
void sp_catalogue_clear(sp_catalogue *c);

const sp_family *sp_catalogue_family(const sp_catalogue *c, const char *name);
const sp_template *sp_catalogue_template(const sp_catalogue *c, const char *name);

#endif
