#include "template.h"

#include <cJSON.h>
#include <ctype.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fileio.h"

#define TEMPLATE_FILE_MAX (1u << 20)
/* Largest magnitude of a range bound (models/templates/README.md). */
#define TEMPLATE_RANGE_MAX 1000.0

static const char *const axis_names[3] = {"x", "y", "z"};

/* The two in-face axes for a face normal, in the order the corners group flips them. */
static void face_axes(int normal, int *a, int *b)
{
    switch (normal) {
    case 0: *a = 1; *b = 2; break; /* left, right: y then z */
    case 1: *a = 0; *b = 2; break; /* top, bottom: x then z */
    default: *a = 0; *b = 1; break; /* front, back: x then y */
    }
}

static int parse_face(const char *s, int *axis, int *sign)
{
    static const struct { const char *name; int axis, sign; } faces[] = {
        {"top", 1, +1},  {"bottom", 1, -1}, {"front", 2, +1},
        {"back", 2, -1}, {"left", 0, -1},   {"right", 0, +1},
    };
    for (size_t i = 0; i < sizeof faces / sizeof faces[0]; i++)
        if (strcmp(s, faces[i].name) == 0) {
            *axis = faces[i].axis;
            *sign = faces[i].sign;
            return 0;
        }
    return -1;
}

/* A pin names an offset u along one axis; returns -1 when the name is unknown or does not
 * belong to the axis ("front" on x). */
static int parse_pin(const char *s, int axis, float *u)
{
    static const struct { const char *name; int axis; float u; } pins[] = {
        {"left", 0, 0.0f}, {"right", 0, 1.0f}, {"bottom", 1, 0.0f},
        {"top", 1, 1.0f},  {"back", 2, 0.0f},  {"front", 2, 1.0f},
    };
    if (strcmp(s, "centre") == 0 || strcmp(s, "center") == 0) {
        *u = 0.5f;
        return 0;
    }
    for (size_t i = 0; i < sizeof pins / sizeof pins[0]; i++)
        if (strcmp(s, pins[i].name) == 0 && pins[i].axis == axis) {
            *u = pins[i].u;
            return 0;
        }
    return -1;
}

/* Parsing context: where we are, for error messages that name file, template, node, field. */
typedef struct {
    const char *where;
    char template_name[SP_NAME_MAX];
    sp_error *err;
} ctx;

static int fail_at(ctx *c, const char *node, const char *field, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

static int fail_at(ctx *c, const char *node, const char *field, const char *fmt, ...)
{
    char what[160];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(what, sizeof what, fmt, ap);
    va_end(ap);
    char loc[160];
    int n = snprintf(loc, sizeof loc, "%s", c->where);
    if (c->template_name[0] && n < (int)sizeof loc)
        n += snprintf(loc + n, sizeof loc - n, ": template %s", c->template_name);
    if (node && n < (int)sizeof loc)
        n += snprintf(loc + n, sizeof loc - n, ": node %s", node);
    if (field && n < (int)sizeof loc)
        snprintf(loc + n, sizeof loc - n, ": field %s", field);
    return sp_fail(c->err, SP_EFORMAT, "%.150s: %.100s", loc, what);
}

static int check_keys(ctx *c, const cJSON *obj, const char *node, const char *const *allowed)
{
    for (const cJSON *it = obj->child; it; it = it->next) {
        /* cJSON keeps both copies of a repeated key and lookups see the first: refuse it
         * rather than ignore the second silently. */
        for (const cJSON *before = obj->child; before != it; before = before->next)
            if (strcmp(before->string, it->string) == 0)
                return fail_at(c, node, it->string, "given twice");
        int ok = 0;
        for (const char *const *a = allowed; *a; a++)
            if (strcmp(it->string, *a) == 0)
                ok = 1;
        if (!ok)
            return fail_at(c, node, it->string, "unknown field");
    }
    return 0;
}

static int copy_name(ctx *c, const char *node, const char *field, const cJSON *v, char *dst,
                     int need_identifier)
{
    if (!cJSON_IsString(v))
        return fail_at(c, node, field, "must be a string");
    size_t n = strlen(v->valuestring);
    if (n == 0 || n >= SP_NAME_MAX)
        return fail_at(c, node, field, "must have 1 to %d characters", SP_NAME_MAX - 1);
    if (need_identifier)
        for (size_t i = 0; i < n; i++) {
            unsigned char ch = (unsigned char)v->valuestring[i];
            if (!isalnum(ch) && ch != '_')
                return fail_at(c, node, field, "'%s': only letters, digits and _",
                               v->valuestring);
        }
    memcpy(dst, v->valuestring, n + 1);
    return 0;
}

/* Raw node as read, before parents are resolved and nodes ordered. */
typedef struct {
    const cJSON *json;
    char name[SP_NAME_MAX];
    char label[SP_NAME_MAX];
    char parent[SP_NAME_MAX];
    int has_parent;
    int normal_axis, normal_sign;
    int parent_index;
    int group_source; /* raw index of the member whose parameters it copies, else -1 */
    int flip[3];
    int in_group;
    int mirror_axis; /* second member of a mirror group: its axis, else -1 */
    char piece_of[SP_NAME_MAX]; /* "instance": the node whose part it is a piece of, or "" */
} raw_node;

static int read_node_header(ctx *c, const cJSON *j, raw_node *r)
{
    static const char *const allowed[] = {"name", "label", "parent", "face", "size",
                                          "centre", "offset", "instance", NULL};
    if (!cJSON_IsObject(j))
        return fail_at(c, NULL, "nodes", "each node must be an object");
    r->json = j;
    r->group_source = -1;
    r->mirror_axis = -1;
    if (copy_name(c, NULL, "name", cJSON_GetObjectItemCaseSensitive(j, "name"), r->name, 1))
        return c->err->code;
    if (check_keys(c, j, r->name, allowed))
        return c->err->code;
    if (copy_name(c, r->name, "label", cJSON_GetObjectItemCaseSensitive(j, "label"),
                  r->label, 1))
        return c->err->code;
    const cJSON *parent = cJSON_GetObjectItemCaseSensitive(j, "parent");
    const cJSON *face = cJSON_GetObjectItemCaseSensitive(j, "face");
    r->normal_axis = -1;
    r->normal_sign = 0;
    const cJSON *inst = cJSON_GetObjectItemCaseSensitive(j, "instance");
    if (inst && copy_name(c, r->name, "instance", inst, r->piece_of, 0))
        return c->err->code;
    int of_parent = inst && !strcmp(r->piece_of, "parent");
    if (!parent) {
        if (face)
            return fail_at(c, r->name, "face", "the root node has no parent face");
        if (of_parent)
            return fail_at(c, r->name, "instance", "the root node has no parent");
        return 0;
    }
    r->has_parent = 1;
    if (copy_name(c, r->name, "parent", parent, r->parent, 0))
        return c->err->code;
    if (of_parent)
        memcpy(r->piece_of, r->parent, sizeof r->piece_of);
    if (!cJSON_IsString(face))
        return fail_at(c, r->name, "face", "a child needs a face (top, bottom, front, "
                                           "back, left, right)");
    if (parse_face(face->valuestring, &r->normal_axis, &r->normal_sign) != 0)
        return fail_at(c, r->name, "face", "'%s' is not a face name (top, bottom, front, "
                       "back, left, right)", face->valuestring);
    return 0;
}

/* Orders nodes parents first (breadth first from the root); a node not reached lies on a
 * parent cycle. order[k] is the raw index of the k-th node. */
static int order_nodes(ctx *c, raw_node *raw, int n, int *order)
{
    int root = -1;
    for (int i = 0; i < n; i++) {
        for (int j = 0; j < i; j++)
            if (strcmp(raw[i].name, raw[j].name) == 0)
                return fail_at(c, raw[i].name, "name", "duplicate node name");
        if (!raw[i].has_parent) {
            if (root >= 0)
                return fail_at(c, raw[i].name, "parent", "a second root (node %s has no "
                               "parent either); exactly one node has no parent",
                               raw[root].name);
            root = i;
        }
    }
    if (root < 0)
        return fail_at(c, NULL, "nodes", "no root: every node has a parent, so the parents "
                       "form a cycle");
    for (int i = 0; i < n; i++) {
        raw[i].parent_index = -1;
        if (!raw[i].has_parent)
            continue;
        for (int j = 0; j < n; j++)
            if (strcmp(raw[i].parent, raw[j].name) == 0)
                raw[i].parent_index = j;
        if (raw[i].parent_index < 0)
            return fail_at(c, raw[i].name, "parent", "unknown parent '%s'", raw[i].parent);
        if (raw[i].parent_index == i)
            return fail_at(c, raw[i].name, "parent", "a node cannot be its own parent");
    }
    int placed[SP_TEMPLATE_MAX_NODES] = {0};
    int count = 0;
    order[count++] = root;
    placed[root] = 1;
    for (int k = 0; k < count; k++)
        for (int i = 0; i < n; i++)
            if (!placed[i] && raw[i].parent_index == order[k]) {
                order[count++] = i;
                placed[i] = 1;
            }
    if (count < n)
        for (int i = 0; i < n; i++)
            if (!placed[i])
                return fail_at(c, raw[i].name, "parent", "node is on a parent cycle "
                               "(%s -> %s -> ...) and never reaches the root", raw[i].name,
                               raw[i].parent);
    return 0;
}

static int member_index(raw_node *raw, int n, const char *name)
{
    for (int i = 0; i < n; i++)
        if (strcmp(raw[i].name, name) == 0)
            return i;
    return -1;
}

/* Mirror members with different parents need parents that are themselves a mirror pair
 * on the same axis, so that mirroring the child follows from mirroring the parent. */
static int check_mirrored_parents(ctx *c, const raw_node *raw, int n)
{
    for (int i = 0; i < n; i++) {
        const raw_node *b = &raw[i];
        if (b->mirror_axis < 0)
            continue;
        const raw_node *a = &raw[b->group_source];
        if (a->parent_index == b->parent_index)
            continue;
        const raw_node *pb = &raw[b->parent_index];
        if (pb->group_source != a->parent_index || pb->mirror_axis != b->mirror_axis)
            return fail_at(c, b->name, "parent", "mirrored with %s, so its parent %s must be "
                           "the mirror of %s on the same axis, or the two must share a parent",
                           a->name, pb->name, a->parent);
    }
    return 0;
}

static int read_group(ctx *c, const cJSON *g, int gi, raw_node *raw, int n)
{
    static const char *const allowed[] = {"type", "axis", "members", NULL};
    char field[32];
    snprintf(field, sizeof field, "groups[%d]", gi);
    if (!cJSON_IsObject(g))
        return fail_at(c, NULL, field, "each group must be an object");
    for (const cJSON *it = g->child; it; it = it->next) {
        int ok = 0;
        for (const char *const *a = allowed; *a; a++)
            ok |= strcmp(it->string, *a) == 0;
        if (!ok)
            return fail_at(c, NULL, field, "unknown field '%s'", it->string);
    }
    const cJSON *type = cJSON_GetObjectItemCaseSensitive(g, "type");
    const cJSON *members = cJSON_GetObjectItemCaseSensitive(g, "members");
    if (!cJSON_IsString(type))
        return fail_at(c, NULL, field, "type must be \"mirror\" or \"corners\"");
    int corners = strcmp(type->valuestring, "corners") == 0;
    if (!corners && strcmp(type->valuestring, "mirror") != 0)
        return fail_at(c, NULL, field, "unknown type '%s' (mirror, corners)",
                       type->valuestring);
    int want = corners ? 4 : 2;
    if (!cJSON_IsArray(members) || cJSON_GetArraySize(members) == 0)
        return fail_at(c, NULL, field, "empty group: members must list %d nodes", want);
    if (cJSON_GetArraySize(members) != want)
        return fail_at(c, NULL, field, "a %s group has %d members, not %d",
                       type->valuestring, want, cJSON_GetArraySize(members));
    int idx[4];
    for (int k = 0; k < want; k++) {
        const cJSON *m = cJSON_GetArrayItem(members, k);
        if (!cJSON_IsString(m))
            return fail_at(c, NULL, field, "members must be node names");
        idx[k] = member_index(raw, n, m->valuestring);
        if (idx[k] < 0)
            return fail_at(c, NULL, field, "unknown member '%s'", m->valuestring);
        raw_node *r = &raw[idx[k]];
        if (!r->has_parent)
            return fail_at(c, r->name, field, "the root cannot be in a group");
        if (r->in_group)
            return fail_at(c, r->name, field, "node is in two groups (or listed twice)");
        r->in_group = 1;
        /* Mirror pairs may also hang from a mirrored pair of parents (engines under
         * mirrored wings); that is checked once all groups are known. */
        if (corners && strcmp(r->parent, raw[idx[0]].parent) != 0)
            return fail_at(c, r->name, field, "corner members must share a parent (%s has "
                           "%s)", raw[idx[0]].name, raw[idx[0]].parent);
        if (k > 0 && (cJSON_GetObjectItemCaseSensitive(r->json, "size") ||
                      cJSON_GetObjectItemCaseSensitive(r->json, "offset")))
            return fail_at(c, r->name, field, "size and offset come from the first member "
                           "%s; remove them here", raw[idx[0]].name);
    }
    raw_node *first = &raw[idx[0]];
    if (corners) {
        int a, b;
        face_axes(first->normal_axis, &a, &b);
        for (int k = 1; k < 4; k++) {
            raw_node *r = &raw[idx[k]];
            if (r->normal_axis != first->normal_axis || r->normal_sign != first->normal_sign)
                return fail_at(c, r->name, "face", "corner members share one face");
            r->group_source = idx[0];
            r->flip[a] = (k == 1 || k == 3);
            r->flip[b] = (k == 2 || k == 3);
        }
        return 0;
    }
    const cJSON *axis = cJSON_GetObjectItemCaseSensitive(g, "axis");
    int ax = -1;
    for (int k = 0; k < 3; k++)
        if (cJSON_IsString(axis) && strcmp(axis->valuestring, axis_names[k]) == 0)
            ax = k;
    if (ax < 0)
        return fail_at(c, NULL, field, "a mirror group needs axis \"x\", \"y\" or \"z\"");
    raw_node *second = &raw[idx[1]];
    second->group_source = idx[0];
    second->mirror_axis = ax;
    if (first->normal_axis == ax) {
        if (second->normal_axis != ax || second->normal_sign != -first->normal_sign)
            return fail_at(c, second->name, "face", "mirrored across the face normal: "
                           "members use opposite faces");
    } else {
        if (second->normal_axis != first->normal_axis ||
            second->normal_sign != first->normal_sign)
            return fail_at(c, second->name, "face", "mirrored in the face plane: members "
                           "use the same face");
        second->flip[ax] = 1;
    }
    return 0;
}

/* A group copy reads its source's values, so the source must come first. Members sit at
 * one depth of the tree (they share a parent, or their parents are a mirror pair), and in
 * breadth-first order every node of one depth precedes all nodes of the next, so swapping
 * two members keeps every parent before its children. */
static void place_sources_first(const raw_node *raw, int n, int *order)
{
    for (int k = 0; k < n; k++) {
        int src = raw[order[k]].group_source;
        if (src < 0)
            continue;
        for (int j = k + 1; j < n; j++)
            if (order[j] == src) {
                order[j] = order[k];
                order[k] = src;
                break;
            }
    }
}

/* Each node's part instance (sp_template_node.instance): itself, or the node its
 * "instance" field names ("parent": its parent), which must carry the same label and be a
 * part of its own. raw in file order, order[k] the raw index of the k-th node. */
static int resolve_pieces(ctx *c, const raw_node *raw, const int *order, sp_template *t)
{
    for (int k = 0; k < t->n_nodes; k++) {
        const raw_node *r = &raw[order[k]];
        if (!r->piece_of[0])
            continue;
        int j = sp_template_node_index(t, r->piece_of);
        if (j < 0)
            return fail_at(c, r->name, "instance", "unknown node '%s'", r->piece_of);
        if (j == k || raw[order[j]].piece_of[0])
            return fail_at(c, r->name, "instance", "'%s' must be a part of its own (not "
                           "this node, nor a piece of another)", r->piece_of);
        if (strcmp(t->nodes[j].label, t->nodes[k].label) != 0)
            return fail_at(c, r->name, "instance", "a piece of %s's part has its label (%s), "
                           "not %s", r->piece_of, t->nodes[j].label, t->nodes[k].label);
        t->nodes[k].instance = j;
    }
    return 0;
}

/* Reads [lo, hi] or [lo, hi, start] into a new parameter. */
static int read_range(ctx *c, const char *node, const char *field, const cJSON *v,
                      int kind, int axis, sp_template *t, sp_slot *slot)
{
    int n = cJSON_GetArraySize(v);
    if (!cJSON_IsArray(v) || (n != 2 && n != 3))
        return fail_at(c, node, field, "a range is [lo, hi] or [lo, hi, start]");
    double x[3];
    for (int k = 0; k < n; k++) {
        const cJSON *e = cJSON_GetArrayItem(v, k);
        if (!cJSON_IsNumber(e) || !isfinite(e->valuedouble))
            return fail_at(c, node, field, "range values must be finite numbers");
        /* The unit is the object's diagonal: a bound past this is a typo, and would turn
         * into an infinite float (or an infinite box once added to its parent's). */
        if (fabs(e->valuedouble) > TEMPLATE_RANGE_MAX)
            return fail_at(c, node, field, "range value %g beyond +-%g (the unit is the "
                           "object's diagonal)", e->valuedouble, TEMPLATE_RANGE_MAX);
        x[k] = e->valuedouble;
    }
    /* Compared as stored: bounds a float cannot tell apart are an empty range too. */
    if (!((float)x[0] < (float)x[1]))
        return fail_at(c, node, field, "empty range [%g, %g]: lo must be below hi", x[0], x[1]);
    if (kind == SP_PARAM_SIZE && x[0] <= 0.0)
        return fail_at(c, node, field, "non-positive size range [%g, %g]: a size's lo "
                       "must be above 0", x[0], x[1]);
    if (n == 3 && (x[2] < x[0] || x[2] > x[1]))
        return fail_at(c, node, field, "start %g outside [%g, %g]", x[2], x[0], x[1]);
    if (t->n_params == SP_TEMPLATE_MAX_PARAMS)
        return fail_at(c, node, field, "more than %d parameters", SP_TEMPLATE_MAX_PARAMS);
    sp_template_param *p = &t->params[t->n_params];
    snprintf(p->name, sizeof p->name, "%s.%s", node, field);
    p->lo = (float)x[0];
    p->hi = (float)x[1];
    p->start = (float)(n == 3 ? x[2] : 0.5 * (x[0] + x[1]));
    p->kind = kind;
    p->axis = axis;
    slot->kind = SP_SLOT_PARAM;
    slot->index = t->n_params++;
    return 0;
}

static int read_sizes(ctx *c, const raw_node *r, sp_template *t, sp_template_node *out)
{
    const cJSON *size = cJSON_GetObjectItemCaseSensitive(r->json, "size");
    static const char *const allowed[] = {"x", "y", "z", NULL};
    if (!cJSON_IsObject(size))
        return fail_at(c, r->name, "size", "must be an object with x, y and z");
    if (check_keys(c, size, r->name, allowed))
        return c->err->code;
    for (int k = 0; k < 3; k++) {
        char field[16];
        snprintf(field, sizeof field, "size.%s", axis_names[k]);
        const cJSON *v = cJSON_GetObjectItemCaseSensitive(size, axis_names[k]);
        if (!v)
            return fail_at(c, r->name, field, "missing");
        if (cJSON_IsString(v)) {
            if (strcmp(v->valuestring, "parent") != 0)
                return fail_at(c, r->name, field, "'%s': a size is a range or \"parent\"",
                               v->valuestring);
            if (!r->has_parent)
                return fail_at(c, r->name, field, "the root has no parent size to copy");
            out->size[k].kind = SP_SLOT_PARENT;
            continue;
        }
        if (read_range(c, r->name, field, v, SP_PARAM_SIZE, k, t, &out->size[k]))
            return c->err->code;
    }
    return 0;
}

static int read_placement(ctx *c, const raw_node *r, sp_template *t, sp_template_node *out)
{
    static const char *const allowed[] = {"x", "y", "z", NULL};
    const char *key = r->has_parent ? "offset" : "centre";
    const cJSON *other = cJSON_GetObjectItemCaseSensitive(r->json,
                                                          r->has_parent ? "centre" : "offset");
    if (other)
        return fail_at(c, r->name, r->has_parent ? "centre" : "offset",
                       r->has_parent ? "only the root has a centre; children have offsets"
                                     : "the root has a centre, not an offset");
    const cJSON *obj = cJSON_GetObjectItemCaseSensitive(r->json, key);
    if (obj && !cJSON_IsObject(obj))
        return fail_at(c, r->name, key, "must be an object");
    if (obj && check_keys(c, obj, r->name, allowed))
        return c->err->code;
    if (!r->has_parent && !obj)
        return fail_at(c, r->name, "centre", "the root needs a centre range per axis");
    for (int k = 0; k < 3; k++) {
        char field[16];
        snprintf(field, sizeof field, "%s.%s", key, axis_names[k]);
        const cJSON *v = obj ? cJSON_GetObjectItemCaseSensitive(obj, axis_names[k]) : NULL;
        if (r->has_parent && k == r->normal_axis) {
            if (v)
                return fail_at(c, r->name, field, "the face normal's position follows from "
                               "the parent; it cannot be given");
            out->place[k].kind = SP_SLOT_NONE;
            continue;
        }
        if (!r->has_parent && !v)
            return fail_at(c, r->name, field, "missing");
        if (!v) {
            out->place[k].kind = SP_SLOT_CONST;
            out->place[k].value = 0.5f;
            continue;
        }
        if (cJSON_IsString(v)) {
            if (!r->has_parent)
                return fail_at(c, r->name, field, "the root's centre is a range");
            out->place[k].kind = SP_SLOT_CONST;
            if (parse_pin(v->valuestring, k, &out->place[k].value) != 0)
                return fail_at(c, r->name, field, "'%s' is not a pin for axis %s", v->valuestring,
                               axis_names[k]);
            continue;
        }
        if (read_range(c, r->name, field, v, r->has_parent ? SP_PARAM_OFFSET : SP_PARAM_CENTRE,
                       k, t, &out->place[k]))
            return c->err->code;
    }
    return 0;
}

static int read_families(ctx *c, const cJSON *fam, sp_template *t)
{
    if (!cJSON_IsArray(fam) || cJSON_GetArraySize(fam) == 0)
        return fail_at(c, NULL, "families", "must be a non-empty array of family names");
    if (cJSON_GetArraySize(fam) > SP_TEMPLATE_MAX_FAMILIES)
        return fail_at(c, NULL, "families", "more than %d families", SP_TEMPLATE_MAX_FAMILIES);
    for (const cJSON *f = fam->child; f; f = f->next)
        if (copy_name(c, NULL, "families", f, t->families[t->n_families++], 1))
            return c->err->code;
    return 0;
}

static int build(ctx *c, const cJSON *root, sp_template *t)
{
    static const char *const allowed[] = {"name", "families", "description", "nodes",
                                          "groups", NULL};
    raw_node raw[SP_TEMPLATE_MAX_NODES];
    int order[SP_TEMPLATE_MAX_NODES], rank[SP_TEMPLATE_MAX_NODES];
    memset(raw, 0, sizeof raw);
    if (!cJSON_IsObject(root))
        return fail_at(c, NULL, NULL, "a template file holds one JSON object");
    if (copy_name(c, NULL, "name", cJSON_GetObjectItemCaseSensitive(root, "name"), t->name, 1))
        return c->err->code;
    snprintf(c->template_name, sizeof c->template_name, "%s", t->name);
    if (check_keys(c, root, NULL, allowed))
        return c->err->code;
    if (read_families(c, cJSON_GetObjectItemCaseSensitive(root, "families"), t))
        return c->err->code;
    const cJSON *desc = cJSON_GetObjectItemCaseSensitive(root, "description");
    if (desc && !cJSON_IsString(desc))
        return fail_at(c, NULL, "description", "must be a string");
    const cJSON *nodes = cJSON_GetObjectItemCaseSensitive(root, "nodes");
    if (!cJSON_IsArray(nodes) || cJSON_GetArraySize(nodes) == 0)
        return fail_at(c, NULL, "nodes", "must be a non-empty array");
    int n = cJSON_GetArraySize(nodes);
    if (n > SP_TEMPLATE_MAX_NODES)
        return fail_at(c, NULL, "nodes", "%d nodes, limit %d", n, SP_TEMPLATE_MAX_NODES);
    for (int i = 0; i < n; i++)
        if (read_node_header(c, cJSON_GetArrayItem(nodes, i), &raw[i]))
            return c->err->code;
    if (order_nodes(c, raw, n, order))
        return c->err->code;
    const cJSON *groups = cJSON_GetObjectItemCaseSensitive(root, "groups");
    if (groups && !cJSON_IsArray(groups))
        return fail_at(c, NULL, "groups", "must be an array");
    int gi = 0;
    for (const cJSON *g = groups ? groups->child : NULL; g; g = g->next, gi++)
        if (read_group(c, g, gi, raw, n))
            return c->err->code;
    if (check_mirrored_parents(c, raw, n))
        return c->err->code;
    place_sources_first(raw, n, order);
    for (int k = 0; k < n; k++)
        rank[order[k]] = k;
    t->n_nodes = n;
    for (int k = 0; k < n; k++) {
        const raw_node *r = &raw[order[k]];
        sp_template_node *out = &t->nodes[k];
        memcpy(out->name, r->name, sizeof out->name);
        memcpy(out->label, r->label, sizeof out->label);
        out->parent = r->has_parent ? rank[r->parent_index] : -1;
        out->normal_axis = r->normal_axis;
        out->normal_sign = r->normal_sign;
        out->copy_of = r->group_source >= 0 ? rank[r->group_source] : -1;
        memcpy(out->flip, r->flip, sizeof out->flip);
        out->instance = k;
        if (out->copy_of >= 0)
            continue;
        if (read_sizes(c, r, t, out) || read_placement(c, r, t, out))
            return c->err->code;
    }
    return resolve_pieces(c, raw, order, t);
}

/* Whether the boxes are mirror images of each other across the plane x = root centre:
 * every box has a partner (itself, when centred) with mirrored centre and equal size. */
static int boxes_symmetric_x(const sp_box *b, int n)
{
    const float m = b[0].c[0], tol = 1e-5f;
    for (int i = 0; i < n; i++) {
        int found = 0;
        for (int j = 0; j < n && !found; j++)
            found = fabsf(b[j].c[0] - (2.0f * m - b[i].c[0])) < tol &&
                    fabsf(b[j].c[1] - b[i].c[1]) < tol && fabsf(b[j].c[2] - b[i].c[2]) < tol &&
                    fabsf(b[j].s[0] - b[i].s[0]) < tol && fabsf(b[j].s[1] - b[i].s[1]) < tol &&
                    fabsf(b[j].s[2] - b[i].s[2]) < tol;
        if (!found)
            return 0;
    }
    return 1;
}

/* Left-right symmetry is a property of the structure (pins and groups), so instances at a
 * few spread-out parameter vectors decide it: an asymmetric structure breaks it at almost
 * every vector, and low, high and interleaved corners of the box are among them. */
static int structure_symmetric_x(const sp_template *t)
{
    double p[SP_TEMPLATE_MAX_PARAMS];
    sp_box b[SP_TEMPLATE_MAX_NODES];
    for (int trial = 0; trial < 4; trial++) {
        for (int i = 0; i < t->n_params; i++) {
            const sp_template_param *q = &t->params[i];
            double w = trial == 0 ? 0.5 : trial == 1 ? 0.1 : trial == 2 ? 0.9
                                                                         : (i % 3) * 0.4 + 0.1;
            p[i] = q->lo + w * (q->hi - q->lo);
        }
        sp_template_instantiate(t, p, b);
        if (!boxes_symmetric_x(b, t->n_nodes))
            return 0;
    }
    return 1;
}

int sp_template_parse(const char *json, const char *where, sp_template *out, sp_error *err)
{
    sp_error local;
    ctx c = {.where = where ? where : "template", .template_name = "", .err = err ? err : &local};
    memset(out, 0, sizeof *out);
    const char *end = NULL;
    cJSON *root = cJSON_ParseWithOpts(json, &end, 0);
    const char *rest = end;
    while (root && rest && *rest && strchr(" \t\r\n", *rest))
        rest++;
    if (!root || (rest && *rest)) {
        /* cJSON stops at the first thing wrong, or after the value when text follows it
         * (a stray brace, a second object): both are an error, with the line. */
        const char *at = root ? rest : end;
        int line = 1;
        for (const char *p = json; at && p < at && *p; p++)
            line += *p == '\n';
        cJSON_Delete(root);
        return fail_at(&c, NULL, NULL, root ? "text after the JSON value (line %d)"
                                            : "not valid JSON (near line %d)", line);
    }
    int rc = build(&c, root, out);
    cJSON_Delete(root);
    if (rc == 0)
        out->symmetric_x = structure_symmetric_x(out);
    return rc;
}

int sp_template_load(const char *path, sp_template *out, sp_error *err)
{
    size_t len = 0;
    char *text = sp_read_file(path, TEMPLATE_FILE_MAX, &len, err);
    if (!text)
        return err ? err->code : SP_EIO;
    /* The parser reads to the first NUL: one inside the file would hide what follows. */
    const char *nul = memchr(text, '\0', len);
    if (nul) {
        int rc = sp_fail(err, SP_EFORMAT, "%s: byte %zu: NUL byte, not a text file", path,
                         (size_t)(nul - text));
        free(text);
        return rc;
    }
    int rc = sp_template_parse(text, path, out, err);
    free(text);
    return rc;
}

static float slot_value(const sp_slot *s, const double *params, float parent_value)
{
    switch (s->kind) {
    case SP_SLOT_PARAM: return (float)params[s->index];
    case SP_SLOT_CONST: return s->value;
    case SP_SLOT_PARENT: return parent_value;
    default: return 0.0f;
    }
}

void sp_template_instantiate(const sp_template *t, const double *params, sp_box *boxes)
{
    float u[SP_TEMPLATE_MAX_NODES][3];
    for (int i = 0; i < t->n_nodes; i++) {
        const sp_template_node *nd = &t->nodes[i];
        const sp_template_node *src = nd->copy_of >= 0 ? &t->nodes[nd->copy_of] : nd;
        sp_box *b = &boxes[i];
        const sp_box *parent = nd->parent >= 0 ? &boxes[nd->parent] : NULL;
        for (int k = 0; k < 3; k++)
            b->s[k] = nd->copy_of >= 0 ? boxes[nd->copy_of].s[k]
                                       : slot_value(&src->size[k], params,
                                                    parent ? parent->s[k] : 0.0f);
        if (!parent) {
            for (int k = 0; k < 3; k++)
                b->c[k] = slot_value(&nd->place[k], params, 0.0f);
            continue;
        }
        for (int k = 0; k < 3; k++) {
            if (k == nd->normal_axis) {
                b->c[k] = parent->c[k] + nd->normal_sign * 0.5f * (parent->s[k] + b->s[k]);
                continue;
            }
            float uk = nd->copy_of >= 0 ? u[nd->copy_of][k] : slot_value(&nd->place[k], params, 0);
            if (nd->flip[k])
                uk = 1.0f - uk;
            u[i][k] = uk;
            b->c[k] = parent->c[k] - 0.5f * parent->s[k] + 0.5f * b->s[k] +
                      uk * (parent->s[k] - b->s[k]);
        }
    }
}

int sp_template_normalise_params(const sp_template *t, const double *params, double *out)
{
    sp_box b[SP_TEMPLATE_MAX_NODES];
    sp_template_instantiate(t, params, b);
    sp_bounds r = sp_bounds_of_boxes(b, (size_t)t->n_nodes);
    double d = sp_bounds_diagonal(&r);
    if (!(d > 0.0))
        return -1;
    int inside = 1;
    for (int i = 0; i < t->n_params; i++) {
        const sp_template_param *q = &t->params[i];
        double c = 0.5 * ((double)r.lo[q->axis] + r.hi[q->axis]);
        out[i] = q->kind == SP_PARAM_SIZE     ? params[i] / d
                 : q->kind == SP_PARAM_CENTRE ? (params[i] - c) / d
                                              : params[i];
        inside &= out[i] >= q->lo && out[i] <= q->hi;
    }
    return inside;
}

void sp_template_start(const sp_template *t, double *params)
{
    for (int i = 0; i < t->n_params; i++)
        params[i] = t->params[i].start;
}

int sp_template_node_index(const sp_template *t, const char *name)
{
    for (int i = 0; i < t->n_nodes; i++)
        if (strcmp(t->nodes[i].name, name) == 0)
            return i;
    return -1;
}

int sp_template_serves(const sp_template *t, const char *family)
{
    for (int i = 0; i < t->n_families; i++)
        if (strcmp(t->families[i], family) == 0)
            return 1;
    return 0;
}

/* --- catalogue --------------------------------------------------------------------- */

#define CATALOGUE_FILE_MAX (1u << 20)

static int find_template(const sp_catalogue *c, const char *name)
{
    for (int i = 0; i < c->n_templates; i++)
        if (strcmp(c->templates[i].name, name) == 0)
            return i;
    return -1;
}

static int family_has_label(const sp_family *f, const char *label)
{
    for (int i = 0; i < f->n_labels; i++)
        if (strcmp(f->labels[i], label) == 0)
            return 1;
    return 0;
}

static int read_name_list(const cJSON *arr, const char *where, const char *what, int max,
                          char (*names)[SP_NAME_MAX], int *count, sp_error *err)
{
    if (!cJSON_IsArray(arr) || cJSON_GetArraySize(arr) == 0)
        return sp_fail(err, SP_EFORMAT, "%s: %s must be a non-empty array of names", where,
                       what);
    if (cJSON_GetArraySize(arr) > max)
        return sp_fail(err, SP_EFORMAT, "%s: %s: more than %d entries", where, what, max);
    *count = 0;
    for (const cJSON *e = arr->child; e; e = e->next) {
        if (!cJSON_IsString(e) || !e->valuestring[0] ||
            strlen(e->valuestring) >= SP_NAME_MAX)
            return sp_fail(err, SP_EFORMAT, "%s: %s: entries must be names of 1 to %d "
                           "characters", where, what, SP_NAME_MAX - 1);
        snprintf(names[(*count)++], SP_NAME_MAX, "%s", e->valuestring);
    }
    return 0;
}

/* Loads the template file of `name` unless it is loaded already; returns its index. */
static int catalogue_add_template(sp_catalogue *c, const char *dir, const char *name,
                                  sp_error *err)
{
    int i = find_template(c, name);
    if (i >= 0)
        return i;
    if (c->n_templates == SP_CATALOGUE_MAX_TEMPLATES) {
        sp_fail(err, SP_ELIMIT, "%s: more than %d templates", dir, SP_CATALOGUE_MAX_TEMPLATES);
        return -1;
    }
    char path[1024];
    if (strlen(dir) > 900) {
        sp_fail(err, SP_ELIMIT, "template folder path over 900 characters");
        return -1;
    }
    snprintf(path, sizeof path, "%.900s/%.47s.json", dir, name);
    sp_template *t = &c->templates[c->n_templates];
    if (sp_template_load(path, t, err) != 0)
        return -1;
    if (strcmp(t->name, name) != 0) {
        sp_fail(err, SP_EFORMAT, "%s: the file's template is named '%s', not '%s'", path,
                t->name, name);
        return -1;
    }
    return c->n_templates++;
}

static int read_family(sp_catalogue *c, const char *dir, const char *where, const cJSON *f,
                       sp_error *err)
{
    char ctx_[256];
    snprintf(ctx_, sizeof ctx_, "%.180s: family %.47s", where, f->string);
    if (c->n_families == SP_CATALOGUE_MAX_FAMILIES)
        return sp_fail(err, SP_ELIMIT, "%s: more than %d families", where,
                       SP_CATALOGUE_MAX_FAMILIES);
    if (!cJSON_IsObject(f))
        return sp_fail(err, SP_EFORMAT, "%s: must be an object with labels and templates",
                       ctx_);
    for (const cJSON *it = f->child; it; it = it->next)
        if (strcmp(it->string, "labels") != 0 && strcmp(it->string, "templates") != 0)
            return sp_fail(err, SP_EFORMAT, "%s: unknown field '%s'", ctx_, it->string);
    sp_family *fam = &c->families[c->n_families];
    memset(fam, 0, sizeof *fam);
    if (!f->string[0] || strlen(f->string) >= SP_NAME_MAX)
        return sp_fail(err, SP_EFORMAT, "%s: family names have 1 to %d characters", where,
                       SP_NAME_MAX - 1);
    snprintf(fam->name, sizeof fam->name, "%s", f->string);
    if (read_name_list(cJSON_GetObjectItemCaseSensitive(f, "labels"), ctx_, "labels",
                       SP_FAMILY_MAX_LABELS, fam->labels, &fam->n_labels, err))
        return err->code;
    char names[SP_CATALOGUE_MAX_TEMPLATES][SP_NAME_MAX];
    int n_names = 0;
    if (read_name_list(cJSON_GetObjectItemCaseSensitive(f, "templates"), ctx_, "templates",
                       SP_CATALOGUE_MAX_TEMPLATES, names, &n_names, err))
        return err->code;
    for (int i = 0; i < n_names; i++) {
        int ti = catalogue_add_template(c, dir, names[i], err);
        if (ti < 0)
            return err->code;
        const sp_template *t = &c->templates[ti];
        if (!sp_template_serves(t, fam->name))
            return sp_fail(err, SP_EFORMAT, "%s: template %s is listed but its file does not "
                           "name family %s in \"families\"", ctx_, t->name, fam->name);
        for (int k = 0; k < t->n_nodes; k++)
            if (!family_has_label(fam, t->nodes[k].label))
                return sp_fail(err, SP_EFORMAT, "%s: template %s: node %s: label '%s' is not "
                               "a label of the family", ctx_, t->name, t->nodes[k].name,
                               t->nodes[k].label);
        fam->templates[fam->n_templates++] = ti;
    }
    c->n_families++;
    return 0;
}

/* Every template must be listed by each family it claims, so no claim goes unchecked. */
static int check_claims(const sp_catalogue *c, const char *where, sp_error *err)
{
    for (int i = 0; i < c->n_templates; i++) {
        const sp_template *t = &c->templates[i];
        for (int k = 0; k < t->n_families; k++) {
            const sp_family *f = sp_catalogue_family(c, t->families[k]);
            int listed = 0;
            for (int j = 0; f && j < f->n_templates; j++)
                listed |= f->templates[j] == i;
            if (!listed)
                return sp_fail(err, SP_EFORMAT, "%s: template %s claims family %s, which does "
                               "not list it", where, t->name, t->families[k]);
        }
    }
    return 0;
}

int sp_catalogue_load(const char *dir, sp_catalogue *out, sp_error *err)
{
    sp_error local;
    if (!err)
        err = &local;
    char where[1024];
    if (strlen(dir) > 900)
        return sp_fail(err, SP_ELIMIT, "template folder path over 900 characters");
    snprintf(where, sizeof where, "%.900s/families.json", dir);
    memset(out, 0, sizeof *out);
    cJSON *root = NULL;
    char *text = sp_read_file(where, CATALOGUE_FILE_MAX, NULL, err);
    if (!text)
        return err->code;
    root = cJSON_Parse(text);
    if (!root) {
        sp_fail(err, SP_EFORMAT, "%s: not valid JSON", where);
        goto fail;
    }
    const cJSON *fams = cJSON_GetObjectItemCaseSensitive(root, "families");
    if (!cJSON_IsObject(root) || !cJSON_IsObject(fams) || !fams->child) {
        sp_fail(err, SP_EFORMAT, "%s: expected {\"families\": {name: {labels, templates}}}",
                where);
        goto fail;
    }
    out->templates = calloc(SP_CATALOGUE_MAX_TEMPLATES, sizeof *out->templates);
    if (!out->templates) {
        sp_fail(err, SP_ENOMEM, "%s: no memory for templates", where);
        goto fail;
    }
    for (const cJSON *f = fams->child; f; f = f->next) {
        if (sp_catalogue_family(out, f->string)) {
            sp_fail(err, SP_EFORMAT, "%s: family %s listed twice", where, f->string);
            goto fail;
        }
        if (read_family(out, dir, where, f, err))
            goto fail;
    }
    if (check_claims(out, where, err))
        goto fail;
    cJSON_Delete(root);
    free(text);
    return 0;
fail:
    cJSON_Delete(root);
    free(text);
    sp_catalogue_clear(out);
    return err->code;
}

void sp_catalogue_clear(sp_catalogue *c)
{
    free(c->templates);
    memset(c, 0, sizeof *c);
}

const sp_family *sp_catalogue_family(const sp_catalogue *c, const char *name)
{
    for (int i = 0; i < c->n_families; i++)
        if (strcmp(c->families[i].name, name) == 0)
            return &c->families[i];
    return NULL;
}

const sp_template *sp_catalogue_template(const sp_catalogue *c, const char *name)
{
    int i = find_template(c, name);
    return i >= 0 ? &c->templates[i] : NULL;
}
