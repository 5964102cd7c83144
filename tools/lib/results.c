#include "results.h"

#include <cJSON.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

#include "gltf.h"
#include "label.h"
#include "meshio.h"
#include "pointio.h"

static cJSON *vec3(const float *v)
{
    double d[3] = {v[0], v[1], v[2]};
    return cJSON_CreateDoubleArray(d, 3);
}

char *sp_results_json(const sp_parse_result *r)
{
    cJSON *root = cJSON_CreateObject();
    cJSON_AddStringToObject(root, "template", r->template_name);
    cJSON_AddStringToObject(root, "family", r->family);
    cJSON *boxes = cJSON_AddArrayToObject(root, "boxes");
    for (int i = 0; i < r->n_boxes; i++) {
        cJSON *b = cJSON_CreateObject();
        cJSON_AddStringToObject(b, "node", r->box_names[i]);
        cJSON_AddStringToObject(b, "label", r->box_labels[i]);
        cJSON_AddItemToObject(b, "centre", vec3(r->box_centre_caller[i]));
        cJSON_AddItemToObject(b, "size", vec3(r->boxes[i].s));
        cJSON_AddItemToObject(b, "centre_canonical", vec3(r->boxes[i].c));
        cJSON_AddItemToArray(boxes, b);
    }
    double m[16];
    for (int k = 0; k < 16; k++)
        m[k] = r->to_caller[k];
    cJSON_AddItemToObject(root, "canonical_to_caller", cJSON_CreateDoubleArray(m, 16));
    cJSON_AddItemToObject(root, "parameters", cJSON_CreateDoubleArray(r->params, r->n_params));
    cJSON *e = cJSON_AddObjectToObject(root, "energy");
    cJSON_AddNumberToObject(e, "total", r->terms.total);
    cJSON_AddNumberToObject(e, "projection", r->terms.proj);
    cJSON_AddNumberToObject(e, "bbox", r->terms.bbox);
    cJSON_AddNumberToObject(e, "minimal", r->terms.min);
    cJSON_AddNumberToObject(e, "disentangle", r->terms.disent);
    cJSON_AddNumberToObject(e, "score", r->score);
    cJSON *cands = cJSON_AddArrayToObject(root, "clusters");
    for (int i = 0; i < r->n_candidates; i++) {
        cJSON *c = cJSON_CreateObject();
        cJSON_AddNumberToObject(c, "cluster", r->candidates[i].cluster);
        cJSON_AddNumberToObject(c, "probability", r->candidates[i].probability);
        cJSON_AddStringToObject(c, "template", r->candidates[i].template_name);
        cJSON_AddNumberToObject(c, "energy", r->candidates[i].energy);
        cJSON_AddItemToArray(cands, c);
    }
    cJSON *shape = cJSON_AddObjectToObject(root, "retrieved");
    cJSON_AddStringToObject(shape, "id", r->shape_id);
    cJSON_AddStringToObject(shape, "family", r->shape_family);
    cJSON_AddStringToObject(root, "label_source", sp_label_source_name(r->label_source));
    cJSON *labels = cJSON_AddArrayToObject(root, "labels");
    for (int i = 0; i < r->n_labels; i++)
        cJSON_AddItemToArray(labels, cJSON_CreateString(r->label_names[i]));
    cJSON *t = cJSON_AddObjectToObject(root, "seconds");
    cJSON_AddNumberToObject(t, "classify", r->seconds.classify);
    cJSON_AddNumberToObject(t, "fit", r->seconds.fit);
    cJSON_AddNumberToObject(t, "retrieve", r->seconds.retrieve);
    cJSON_AddNumberToObject(t, "deform", r->seconds.deform);
    cJSON_AddNumberToObject(t, "label", r->seconds.label);
    cJSON_AddNumberToObject(t, "total", r->seconds.total);
    char *text = cJSON_Print(root);
    cJSON_Delete(root);
    return text;
}

int sp_results_write(const char *dir, const sp_parse_result *r, const float *xyz, size_t n,
                     sp_error *err)
{
    char path[1200];
    if (mkdir(dir, 0755) != 0 && errno != EEXIST)
        return sp_fail(err, SP_EIO, "%s: %s", dir, strerror(errno));
    char *text = sp_results_json(r);
    snprintf(path, sizeof path, "%.1000s/template.json", dir);
    FILE *f = fopen(path, "w");
    int ok = f && text && fputs(text, f) >= 0 && fputc('\n', f) != EOF;
    if (f)
        ok &= fclose(f) == 0;
    free(text);
    if (!ok)
        return sp_fail(err, SP_EIO, "%s: cannot write", path);
    const char *names[16], *parts[SP_TEMPLATE_MAX_NODES];
    for (int i = 0; i < r->n_labels; i++)
        names[i] = r->label_names[i];
    for (int i = 0; i < r->n_boxes; i++)
        parts[i] = r->box_names[i];
    snprintf(path, sizeof path, "%.1000s/points.ply", dir);
    int rc = sp_points_write_ply_parts(path, xyz, n, r->point_labels, r->point_parts, names,
                                       r->n_labels, parts, r->n_boxes, err);
    if (rc || r->mesh.n_faces == 0)
        return rc;
    snprintf(path, sizeof path, "%.1000s/mesh.obj", dir);
    if ((rc = sp_mesh_write(path, &r->mesh, err)))
        return rc;
    snprintf(path, sizeof path, "%.1000s/mesh.ply", dir);
    if ((rc = sp_mesh_write(path, &r->mesh, err)))
        return rc;
    snprintf(path, sizeof path, "%.1000s/mesh.glb", dir);
    return sp_gltf_write(path, &r->mesh, r->to_caller, err);
}
