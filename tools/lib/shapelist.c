/* shapelist.c - a shape collection's list of shapes (shapelist.h). */
#include "shapelist.h"

#include <cJSON.h>
#include <dirent.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <unistd.h>

#include "fileio.h"

static int add_entry(sp_shape_list *l, const sp_shape_entry *e)
{
    if (l->n == l->cap) {
        int c = l->cap ? 2 * l->cap : 256;
        sp_shape_entry *q = realloc(l->e, (size_t)c * sizeof *q);
        if (!q)
            return -1;
        l->e = q;
        l->cap = c;
    }
    l->e[l->n++] = *e;
    return 0;
}

static void copy_field(char *dst, size_t n, const cJSON *obj, const char *a, const char *b)
{
    const cJSON *v = cJSON_GetObjectItemCaseSensitive(obj, a);
    if (!cJSON_IsString(v) && b)
        v = cJSON_GetObjectItemCaseSensitive(obj, b);
    dst[0] = '\0';
    if (cJSON_IsString(v))
        snprintf(dst, n, "%s", v->valuestring);
}

/* collection.json: {"shapes": [{id, family, type, style, file}, ...]} (or a bare array). */
static int read_manifest(const char *dir, sp_shape_list *out, sp_error *err)
{
    char path[1024];
    snprintf(path, sizeof path, "%.1000s/collection.json", dir);
    char *text = sp_read_file(path, (size_t)1 << 28, NULL, err);
    if (!text)
        return err->code;
    cJSON *root = cJSON_Parse(text);
    free(text);
    const cJSON *shapes = cJSON_IsArray(root) ? root : cJSON_GetObjectItemCaseSensitive(root, "shapes");
    if (!cJSON_IsArray(shapes)) {
        cJSON_Delete(root);
        return sp_fail(err, SP_EFORMAT, "%s: expected an array of shapes (or {\"shapes\": [...]})",
                       path);
    }
    int i = 0;
    for (const cJSON *s = shapes->child; s; s = s->next, i++) {
        sp_shape_entry e;
        copy_field(e.id, sizeof e.id, s, "id", NULL);
        copy_field(e.source, sizeof e.source, s, "file", "path");
        copy_field(e.family, sizeof e.family, s, "family", NULL);
        copy_field(e.type, sizeof e.type, s, "type", "structural_type");
        copy_field(e.style, sizeof e.style, s, "style", NULL);
        if (!e.id[0] || !e.source[0] || !e.family[0]) {
            cJSON_Delete(root);
            return sp_fail(err, SP_EFORMAT, "%s: shape %d: needs id, file and family", path, i);
        }
        if (add_entry(out, &e)) {
            cJSON_Delete(root);
            return sp_fail(err, SP_ENOMEM, "no memory for %d shapes", i);
        }
    }
    cJSON_Delete(root);
    return 0;
}

static int mesh_extension(const char *name)
{
    const char *dot = strrchr(name, '.');
    return dot && (!strcasecmp(dot, ".obj") || !strcasecmp(dot, ".off") || !strcasecmp(dot, ".ply"));
}

static int cmp_entry(const void *a, const void *b)
{
    const sp_shape_entry *x = a, *y = b;
    int c = strcmp(x->family, y->family);
    return c ? c : strcmp(x->source, y->source);
}

/* A user's folder: DIR/<family>/<shape>.{obj,off,ply}; the family is the folder's name. */
static int scan_folders(const char *dir, sp_shape_list *out, sp_error *err)
{
    DIR *d = opendir(dir);
    if (!d)
        return sp_fail(err, SP_EIO, "%s: %s", dir, strerror(errno));
    struct dirent *fe;
    while ((fe = readdir(d))) {
        if (fe->d_name[0] == '.')
            continue;
        char sub[1024];
        snprintf(sub, sizeof sub, "%.700s/%.200s", dir, fe->d_name);
        DIR *s = opendir(sub);
        if (!s)
            continue;
        struct dirent *me;
        while ((me = readdir(s))) {
            if (!mesh_extension(me->d_name))
                continue;
            sp_shape_entry e = {0};
            snprintf(e.family, sizeof e.family, "%.47s", fe->d_name);
            snprintf(e.source, sizeof e.source, "%.47s/%.200s", fe->d_name, me->d_name);
            snprintf(e.id, sizeof e.id, "%.20s/%.40s", fe->d_name, me->d_name);
            if (add_entry(out, &e)) {
                closedir(s);
                closedir(d);
                return sp_fail(err, SP_ENOMEM, "no memory for shapes");
            }
        }
        closedir(s);
    }
    closedir(d);
    qsort(out->e, (size_t)out->n, sizeof *out->e, cmp_entry);
    if (out->n == 0)
        return sp_fail(err, SP_EINVAL, "%s: no collection.json and no <family>/<mesh> files", dir);
    return 0;
}

int sp_shape_list_read(const char *dir, sp_shape_list *out, sp_error *err)
{
    char path[1024];
    snprintf(path, sizeof path, "%.1000s/collection.json", dir);
    return access(path, R_OK) == 0 ? read_manifest(dir, out, err) : scan_folders(dir, out, err);
}

void sp_shape_list_clear(sp_shape_list *out)
{
    free(out->e);
    out->e = NULL;
    out->n = out->cap = 0;
}
