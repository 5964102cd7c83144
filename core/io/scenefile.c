#include "scenefile.h"

#include <cJSON.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "fileio.h"

#define MAX_FILE ((size_t)4 << 20)

static int numbers(const cJSON *a, int n, float *out, const char *what, int box, sp_error *err)
{
    if (!cJSON_IsArray(a) || cJSON_GetArraySize(a) != n)
        return box >= 0 ? sp_fail(err, SP_EFORMAT, "box %d: %s must be an array of %d numbers",
                                  box, what, n)
                        : sp_fail(err, SP_EFORMAT, "%s must be an array of %d numbers", what, n);
    int i = 0;
    for (const cJSON *v = a->child; v; v = v->next, i++) {
        if (!cJSON_IsNumber(v) || !isfinite(v->valuedouble))
            return sp_fail(err, SP_EFORMAT, "box %d: %s[%d] is not a finite number", box, what, i);
        out[i] = (float)v->valuedouble;
    }
    return 0;
}

int sp_scene_boxes_parse(const char *text, size_t len, sp_scene_boxes *out, sp_error *err)
{
    memset(out, 0, sizeof *out);
    cJSON *root = cJSON_ParseWithLength(text, len);
    int rc = 0;
    if (!cJSON_IsObject(root)) {
        rc = sp_fail(err, SP_EFORMAT, "not a JSON object (syntax error near byte %ld)",
                     root ? 0L : (long)(cJSON_GetErrorPtr() ? cJSON_GetErrorPtr() - text : 0));
        goto done;
    }
    const cJSON *boxes = NULL;
    for (const cJSON *it = root->child; it; it = it->next) {
        if (!strcmp(it->string, "up")) {
            if ((rc = numbers(it, 3, out->up, "up", -1, err)))
                goto done;
            out->has_up = 1;
        } else if (!strcmp(it->string, "boxes")) {
            boxes = it;
        } else if (strcmp(it->string, "note") != 0) {
            rc = sp_fail(err, SP_EFORMAT, "unknown member \"%.40s\" (expected up, boxes, note)",
                         it->string);
            goto done;
        }
    }
    if (!cJSON_IsArray(boxes)) {
        rc = sp_fail(err, SP_EFORMAT, "\"boxes\" must be an array of boxes");
        goto done;
    }
    if (cJSON_GetArraySize(boxes) > SP_SCENE_MAX_BOXES) {
        rc = sp_fail(err, SP_ELIMIT, "%d boxes, limit %d", cJSON_GetArraySize(boxes),
                     SP_SCENE_MAX_BOXES);
        goto done;
    }
    for (const cJSON *b = boxes->child; b; b = b->next) {
        int k = out->n;
        sp_scene_box *x = &out->boxes[k];
        int has_c = 0, has_s = 0, has_yaw = 0;
        if (!cJSON_IsObject(b)) {
            rc = sp_fail(err, SP_EFORMAT, "box %d: not an object", k);
            goto done;
        }
        for (const cJSON *it = b->child; it; it = it->next) {
            const char *key = it->string;
            if (!strcmp(key, "centre")) {
                rc = numbers(it, 3, x->centre, "centre", k, err);
                has_c = 1;
            } else if (!strcmp(key, "size")) {
                rc = numbers(it, 3, x->size, "size", k, err);
                has_s = 1;
            } else if (!strcmp(key, "yaw") || !strcmp(key, "yaw_deg")) {
                if (has_yaw++)
                    rc = sp_fail(err, SP_EFORMAT, "box %d: give yaw or yaw_deg, once", k);
                else if (!cJSON_IsNumber(it) || !isfinite(it->valuedouble))
                    rc = sp_fail(err, SP_EFORMAT, "box %d: %s is not a finite number", k, key);
                else
                    x->yaw = (float)(it->valuedouble * (key[3] ? 3.14159265358979 / 180 : 1));
            } else if (!strcmp(key, "family") || !strcmp(key, "name")) {
                char *dst = key[0] == 'f' ? x->family : out->names[k];
                size_t cap = key[0] == 'f' ? sizeof x->family : sizeof out->names[k];
                if (!cJSON_IsString(it) || strlen(it->valuestring) >= cap)
                    rc = sp_fail(err, SP_EFORMAT, "box %d: %s must be a string of at most %zu "
                                 "characters", k, key, cap - 1);
                else
                    snprintf(dst, cap, "%s", it->valuestring);
            } else {
                rc = sp_fail(err, SP_EFORMAT, "box %d: unknown member \"%.40s\" (expected centre, "
                             "size, yaw or yaw_deg, family, name)", k, key);
            }
            if (rc)
                goto done;
        }
        if (!has_c || !has_s) {
            rc = sp_fail(err, SP_EFORMAT, "box %d: missing %s", k, has_c ? "size" : "centre");
            goto done;
        }
        out->n++;
    }
done:
    cJSON_Delete(root);
    return rc;
}

int sp_scene_boxes_read(const char *path, sp_scene_boxes *out, sp_error *err)
{
    size_t n = 0;
    char *text = sp_read_file(path, MAX_FILE, &n, err);
    if (!text) {
        memset(out, 0, sizeof *out);
        return err ? err->code : SP_EIO;
    }
    int rc = sp_scene_boxes_parse(text, n, out, err);
    if (rc)
        sp_error_prefix(err, "%s: ", path);
    free(text);
    return rc;
}
