/* labelmap.c - a collection's labels.json, and meshes held to their family's part labels
 * (labelmap.h). */
#include "labelmap.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cJSON.h>

#include "fileio.h"

/* A name no family has: what a label mapped to "" becomes. */
#define NO_PART "\x01no part"

int sp_labelmap_read(const char *collection_dir, sp_labelmap *out, sp_error *err)
{
    memset(out, 0, sizeof *out);
    char path[1200];
    snprintf(path, sizeof path, "%.1000s/labels.json", collection_dir);
    if (access(path, F_OK) != 0)
        return 0;
    char *text = sp_read_file(path, 1 << 20, NULL, err);
    if (!text)
        return err ? err->code : SP_EIO;
    cJSON *root = cJSON_Parse(text);
    free(text);
    int rc = 0;
    if (!cJSON_IsObject(root)) {
        rc = sp_fail(err, SP_EFORMAT, "%s: expected an object {\"their name\": \"family label\"}",
                     path);
        goto done;
    }
    for (const cJSON *e = root->child; e; e = e->next) {
        if (out->n == SP_LABELMAP_MAX) {
            rc = sp_fail(err, SP_ELIMIT, "%s: more than %d names", path, SP_LABELMAP_MAX);
            goto done;
        }
        if (!e->string || !e->string[0] || strlen(e->string) >= SP_LABEL_NAME_MAX ||
            !(cJSON_IsString(e) || cJSON_IsNull(e)) ||
            (cJSON_IsString(e) && strlen(e->valuestring) >= SP_LABEL_NAME_MAX)) {
            rc = sp_fail(err, SP_EFORMAT, "%s: entry \"%.60s\": expected a name (1 to %d "
                         "characters) mapped to a label name or null", path,
                         e->string ? e->string : "", SP_LABEL_NAME_MAX - 1);
            goto done;
        }
        snprintf(out->from[out->n], SP_LABEL_NAME_MAX, "%s", e->string);
        snprintf(out->to[out->n], SP_LABEL_NAME_MAX, "%s",
                 cJSON_IsString(e) ? e->valuestring : "");
        out->n++;
    }
done:
    cJSON_Delete(root);
    if (rc)
        memset(out, 0, sizeof *out);
    return rc;
}

void sp_labelmap_apply(const sp_labelmap *map, sp_mesh *m)
{
    for (int i = 0; i < m->n_labels; i++)
        for (int k = 0; k < map->n; k++)
            if (!strcmp(m->label_names[i], map->from[k])) {
                snprintf(m->label_names[i], SP_LABEL_NAME_MAX, "%s",
                         map->to[k][0] ? map->to[k] : NO_PART);
                break;
            }
}

static int family_has(const sp_family *f, const char *name)
{
    for (int l = 0; l < f->n_labels; l++)
        if (!strcmp(f->labels[l], name))
            return l;
    return -1;
}

int sp_labelmap_check(const sp_labelmap *map, const sp_mesh *m, const sp_family *f,
                      const char *path, const char *collection_dir, sp_error *err)
{
    size_t used[SP_MESH_MAX_LABELS] = {0};
    for (size_t i = 0; i < m->n_faces; i++)
        if (m->face_label[i] >= 0 && m->face_label[i] < SP_MESH_MAX_LABELS)
            used[m->face_label[i]]++;
    for (int i = 0; i < m->n_labels; i++) {
        if (!used[i])
            continue;
        const char *name = m->label_names[i];
        for (int k = 0; k < map->n; k++)
            if (!strcmp(name, map->from[k])) {
                name = map->to[k][0] ? map->to[k] : NULL;
                break;
            }
        if (!name || family_has(f, name) >= 0)
            continue;
        char list[512] = "";
        for (int l = 0; l < f->n_labels; l++) {
            size_t len = strlen(list);
            snprintf(list + len, sizeof list - len, "%s%s", l ? ", " : "", f->labels[l]);
        }
        int mapped = strcmp(name, m->label_names[i]) != 0;
        return sp_fail(err, SP_EINVAL,
                       "%s: group \"%s\"%s%s%s (%zu faces) is not a part label of %s (%s): "
                       "rename it, or map it in %s/labels.json, e.g. {\"%s\": \"%s\"}",
                       path, m->label_names[i], mapped ? " (mapped to \"" : "",
                       mapped ? name : "", mapped ? "\")" : "", used[i], f->name, list,
                       collection_dir, m->label_names[i], f->n_labels ? f->labels[0] : "");
    }
    return 0;
}

int sp_labelmap_restrict(sp_mesh *m, const sp_family *f, sp_error *err)
{
    if (f->n_labels > SP_MESH_MAX_LABELS)
        return sp_fail(err, SP_ELIMIT, "family %s: %d labels, a mesh holds %d", f->name,
                       f->n_labels, SP_MESH_MAX_LABELS);
    int to[SP_MESH_MAX_LABELS];
    for (int i = 0; i < m->n_labels; i++)
        to[i] = family_has(f, m->label_names[i]);
    for (size_t i = 0; i < m->n_faces; i++) {
        int32_t l = m->face_label[i];
        m->face_label[i] = l >= 0 && l < m->n_labels ? to[l] : SP_LABEL_NONE;
    }
    m->n_labels = f->n_labels;
    for (int l = 0; l < f->n_labels; l++)
        snprintf(m->label_names[l], SP_LABEL_NAME_MAX, "%s", f->labels[l]);
    return 0;
}
