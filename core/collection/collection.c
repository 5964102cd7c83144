#include "collection.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include <cJSON.h>

#include "cluster.h"
#include "fileio.h"
#include "orderstats.h"

int sp_cdb_template_index(const sp_cdb *db, const char *name)
{
    for (int t = 0; t < db->n_templates; t++)
        if (strcmp(db->template_names[t], name) == 0)
            return t;
    return -1;
}

int sp_collection_init_db(sp_cdb *db, const sp_catalogue *c, uint64_t seed, sp_error *err)
{
    sp_cdb_init(db);
    db->seed = seed;
    db->template_names = calloc((size_t)c->n_templates + 1, sizeof *db->template_names);
    db->template_params = calloc((size_t)c->n_templates + 1, sizeof *db->template_params);
    if (!db->template_names || !db->template_params) {
        sp_cdb_clear(db);
        return sp_fail(err, SP_ENOMEM, "no memory for the template table");
    }
    db->n_templates = c->n_templates;
    for (int t = 0; t < c->n_templates; t++) {
        snprintf(db->template_names[t], SP_NAME_MAX, "%s", c->templates[t].name);
        db->template_params[t] = c->templates[t].n_params;
    }
    return 0;
}

static double seconds_now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

int sp_collection_fit_shape(const sp_catalogue *c, const sp_family *family,
                            const float *xyz, size_t n, const double *const *means,
                            const sp_fit_options *opt, const sp_cdb *db, sp_cdb_shape *out,
                            sp_error *err)
{
    if (family->n_templates > SP_CDB_MAX_FITS)
        return sp_fail(err, SP_ELIMIT, "family %s has %d templates, limit %d", family->name,
                       family->n_templates, SP_CDB_MAX_FITS);
    sp_cloud cloud;
    int rc = sp_cloud_prepare(xyz, n, opt->max_points, opt->seed, &cloud, err);
    if (rc)
        return rc;
    out->n_fits = 0;
    out->best_fit = 0;
    out->cluster = -1;
    memcpy(out->frame_centre, cloud.frame.centre, sizeof out->frame_centre);
    out->frame_scale = cloud.frame.scale;
    for (int k = 0; k < family->n_templates && rc == 0; k++) {
        const sp_template *t = &c->templates[family->templates[k]];
        sp_fit_options o = *opt;
        o.inits = means && means[k] ? means[k] : NULL;
        o.n_inits = o.inits ? 1 : 0;
        sp_fit_result res;
        double t0 = seconds_now();
        rc = sp_fit_cloud(t, &cloud, &o, &res, err);
        if (rc)
            break;
        sp_cdb_fit *f = &out->fits[out->n_fits];
        f->template_index = sp_cdb_template_index(db, t->name);
        if (f->template_index < 0) {
            rc = sp_fail(err, SP_EINVAL, "template %s is not in the database's table", t->name);
            break;
        }
        f->energy = res.terms.total;
        f->score = (float)res.score;
        f->seconds = (float)(seconds_now() - t0);
        memcpy(f->params, res.params, (size_t)t->n_params * sizeof f->params[0]);
        if (out->n_fits == 0 || res.score < out->fits[out->best_fit].score)
            out->best_fit = out->n_fits;
        out->n_fits++;
    }
    sp_cloud_clear(&cloud);
    return rc;
}

int sp_collection_family_mean(const sp_cdb *db, const char *family, int template_index,
                              int upto, double *mean)
{
    int count = 0, np = db->template_params[template_index];
    double sum[SP_TEMPLATE_MAX_PARAMS] = {0};
    for (int i = 0; i < upto && i < db->n_shapes; i++) {
        const sp_cdb_shape *s = &db->shapes[i];
        if (strcmp(s->family, family) != 0 || s->n_fits == 0)
            continue;
        const sp_cdb_fit *f = &s->fits[s->best_fit];
        if (f->template_index != template_index)
            continue;
        for (int p = 0; p < np; p++)
            sum[p] += f->params[p];
        count++;
    }
    for (int p = 0; count && p < np; p++)
        mean[p] = sum[p] / count;
    return count;
}

int sp_collection_cluster_count(int n, int k, int members)
{
    int want = members > 0 ? (n + members / 2) / members : k;
    if (want > k)
        want = k;
    return want < 1 ? 1 : want;
}

/* One template's clusters appended to the list; returns 0 or an error code. */
static int cluster_template(sp_cdb *db, const sp_template *t, int ti, int k, int members,
                            uint64_t seed, sp_cdb_cluster **list, int *n_list, int *cap,
                            sp_error *err)
{
    int np = t->n_params, n = 0, rc = 0;
    int *who = malloc(((size_t)db->n_shapes + 1) * sizeof *who);
    double *x = malloc(((size_t)db->n_shapes + 1) * np * sizeof *x);
    sp_kmeans km = {0};
    if (!who || !x) {
        rc = sp_fail(err, SP_ENOMEM, "no memory to cluster %s", t->name);
        goto done;
    }
    for (int i = 0; i < db->n_shapes; i++) {
        const sp_cdb_shape *s = &db->shapes[i];
        const sp_cdb_fit *f = &s->fits[s->best_fit];
        if (s->n_fits == 0 || f->template_index != ti)
            continue;
        for (int p = 0; p < np; p++)
            x[(size_t)n * np + p] = (f->params[p] - t->params[p].lo) / (t->params[p].hi - t->params[p].lo);
        who[n++] = i;
    }
    if (n == 0)
        goto done;
    uint64_t tseed = seed ^ (uint64_t)(ti + 1) * 0x9e3779b97f4a7c15ull;
    if ((rc = sp_kmeans_run(x, n, np, sp_collection_cluster_count(n, k, members), tseed, 200,
                            &km, err)))
        goto done;
    if (*n_list + km.k > *cap) {
        int c2 = (*cap ? *cap * 2 : 64) + km.k;
        sp_cdb_cluster *q = realloc(*list, (size_t)c2 * sizeof *q);
        if (!q) {
            rc = sp_fail(err, SP_ENOMEM, "no memory for clusters");
            goto done;
        }
        *list = q;
        *cap = c2;
    }
    for (int j = 0; j < km.k; j++) {
        sp_cdb_cluster *cl = &(*list)[*n_list + j];
        memset(cl, 0, sizeof *cl);
        cl->template_index = ti;
        cl->members = malloc((size_t)km.sizes[j] * sizeof *cl->members);
        if (!cl->members) {
            for (int q = 0; q < j; q++)
                free((*list)[*n_list + q].members);
            rc = sp_fail(err, SP_ENOMEM, "no memory for cluster members");
            goto done;
        }
    }
    for (int i = 0; i < n; i++) {
        int j = km.assign[i];
        sp_cdb_cluster *cl = &(*list)[*n_list + j];
        const sp_cdb_shape *s = &db->shapes[who[i]];
        cl->members[cl->n_members++] = who[i];
        for (int p = 0; p < np; p++)
            cl->mean[p] += s->fits[s->best_fit].params[p];
        db->shapes[who[i]].cluster = *n_list + j;
    }
    for (int j = 0; j < km.k; j++) {
        sp_cdb_cluster *cl = &(*list)[*n_list + j];
        for (int p = 0; p < np; p++)
            cl->mean[p] /= cl->n_members;
    }
    *n_list += km.k;
done:
    sp_kmeans_clear(&km);
    free(who);
    free(x);
    return rc;
}

int sp_collection_cluster(sp_cdb *db, const sp_catalogue *c, int k, int members,
                          uint64_t seed, sp_error *err)
{
    for (int i = 0; i < db->n_clusters; i++)
        free(db->clusters[i].members);
    free(db->clusters);
    db->clusters = NULL;
    db->n_clusters = 0;
    for (int i = 0; i < db->n_shapes; i++)
        db->shapes[i].cluster = -1;
    sp_cdb_cluster *list = NULL;
    int n_list = 0, cap = 0;
    for (int ti = 0; ti < db->n_templates; ti++) {
        const sp_template *t = sp_catalogue_template(c, db->template_names[ti]);
        if (!t) {
            for (int q = 0; q < n_list; q++)
                free(list[q].members);
            free(list);
            return sp_fail(err, SP_EINVAL, "database template %s is not in the catalogue",
                           db->template_names[ti]);
        }
        int rc = cluster_template(db, t, ti, k, members, seed, &list, &n_list, &cap, err);
        if (rc) {
            for (int q = 0; q < n_list; q++)
                free(list[q].members);
            free(list);
            return rc;
        }
    }
    db->clusters = list;
    db->n_clusters = n_list;
    return 0;
}

/* The nearest cluster of template fit f's template, or -1 when it has none. */
static int nearest_of_fit(const sp_cdb *db, const sp_catalogue *c, const sp_cdb_fit *f)
{
    if (f->template_index < 0 || f->template_index >= db->n_templates)
        return -1;
    const sp_template *t = sp_catalogue_template(c, db->template_names[f->template_index]);
    if (!t)
        return -1;
    int best = -1;
    double best_d = 0;
    for (int j = 0; j < db->n_clusters; j++) {
        const sp_cdb_cluster *cl = &db->clusters[j];
        if (cl->template_index != f->template_index)
            continue;
        double d = 0;
        for (int p = 0; p < t->n_params; p++) {
            double w = t->params[p].hi - t->params[p].lo;
            double x = (f->params[p] - cl->mean[p]) / w;
            d += x * x;
        }
        if (best < 0 || d < best_d) {
            best = j;
            best_d = d;
        }
    }
    return best;
}

int sp_collection_nearest_cluster(const sp_cdb *db, const sp_catalogue *c,
                                  const sp_cdb_shape *s)
{
    if (s->n_fits < 1)
        return -1;
    int best = nearest_of_fit(db, c, &s->fits[s->best_fit]);
    if (best >= 0)
        return best;
    /* a structure no training shape has: the best-scoring of its other fits that has one */
    float best_score = 0;
    for (int k = 0; k < s->n_fits; k++) {
        int j = k == s->best_fit ? -1 : nearest_of_fit(db, c, &s->fits[k]);
        if (j >= 0 && (best < 0 || s->fits[k].score < best_score)) {
            best = j;
            best_score = s->fits[k].score;
        }
    }
    return best;
}

/* --- units and facing ------------------------------------------------------------------ */

int sp_sizes_read(const char *path, const sp_catalogue *c, double *lo_m, double *hi_m,
                  sp_error *err)
{
    for (int f = 0; f < c->n_families; f++)
        lo_m[f] = hi_m[f] = 0;
    size_t len = 0;
    char *text = sp_read_file(path, 1 << 20, &len, err);
    if (!text)
        return err->code;
    cJSON *root = cJSON_ParseWithLength(text, len); /* owner: this function */
    free(text);
    const cJSON *fams = cJSON_GetObjectItemCaseSensitive(root, "families");
    int rc = cJSON_IsObject(fams) ? 0 : sp_fail(err, SP_EFORMAT, "%s: no \"families\" object", path);
    for (int f = 0; !rc && f < c->n_families; f++) {
        const cJSON *it = cJSON_GetObjectItemCaseSensitive(fams, c->families[f].name);
        if (!it)
            continue; /* a family the sizes were not measured for: not judged */
        const cJSON *lo = cJSON_GetObjectItemCaseSensitive(it, "min_m"),
                    *hi = cJSON_GetObjectItemCaseSensitive(it, "max_m");
        if (!cJSON_IsNumber(lo) || !cJSON_IsNumber(hi) || !(lo->valuedouble > 0) ||
            !(hi->valuedouble >= lo->valuedouble) || !isfinite(hi->valuedouble))
            rc = sp_fail(err, SP_EFORMAT, "%s: families.%s: min_m and max_m must be numbers, "
                         "0 < min_m <= max_m", path, c->families[f].name);
        else
            lo_m[f] = lo->valuedouble, hi_m[f] = hi->valuedouble;
    }
    cJSON_Delete(root);
    return rc;
}

void sp_mesh_extent(const sp_mesh *m, float extent[3])
{
    float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
    for (size_t k = 0; k < 3 * m->n_faces; k++)
        for (int a = 0; a < 3; a++) {
            float x = m->v[3 * (size_t)m->f[k] + a];
            lo[a] = fminf(lo[a], x);
            hi[a] = fmaxf(hi[a], x);
        }
    for (int a = 0; a < 3; a++)
        extent[a] = m->n_faces ? hi[a] - lo[a] : 0;
}

/* A range is met with this much slack either way: it was measured on the generated
 * collection, and a user's chairs may be a little larger or smaller than any of those. */
#define SIZE_SLACK 1.5
/* A placement other than the stored one is named when its squared log distance to the
 * templates' proportions is smaller by this much: a Z-up chair scores about 0.6, a mug
 * (as tall as it is wide) under 0.1 whichever way it stands, so it is never called. */
#define FACING_MARGIN 0.15

int sp_collection_judge(const sp_catalogue *c, const sp_family *f, double lo_m, double hi_m,
                        const float *extents, int n, sp_collection_verdict *v, sp_error *err)
{
    memset(v, 0, sizeof *v);
    v->n = n;
    v->width = 0, v->up = 1, v->front = 2;
    v->unit = "m", v->scale = 1;
    double *x = malloc(((size_t)n + 1) * sizeof *x); /* owner: this function */
    if (!x)
        return sp_fail(err, SP_ENOMEM, "no memory to judge %d shapes", n);
    for (int i = 0; i < n; i++) {
        const float *e = extents + 3 * (size_t)i;
        x[i] = sqrt((double)e[0] * e[0] + (double)e[1] * e[1] + (double)e[2] * e[2]);
        v->n_outside += lo_m > 0 && (x[i] < lo_m || x[i] > hi_m);
    }
    v->diagonal = sp_median_in_place(x, (size_t)n);
    for (int a = 0; a < 3; a++) {
        int m = 0;
        for (int i = 0; i < n; i++) {
            const float *e = extents + 3 * (size_t)i;
            double d = sqrt((double)e[0] * e[0] + (double)e[1] * e[1] + (double)e[2] * e[2]);
            if (d > 0)
                x[m++] = e[a] / d;
        }
        v->proportions[a] = m ? sp_median_in_place(x, (size_t)m) : 0;
    }
    free(x);
    if (lo_m > 0 && !(v->diagonal >= lo_m / SIZE_SLACK && v->diagonal <= hi_m * SIZE_SLACK)) {
        /* the common unit whose reading falls in the range, nearest its middle (log) */
        static const struct { const char *name; double metres; } units[] = {
            {"cm", 0.01}, {"mm", 0.001}, {"in", 0.0254}};
        double mid = 0.5 * (log(lo_m) + log(hi_m)), best = INFINITY;
        v->unit = NULL, v->scale = 0;
        for (size_t u = 0; u < sizeof units / sizeof units[0]; u++) {
            double d = v->diagonal * units[u].metres;
            if (d >= lo_m / SIZE_SLACK && d <= hi_m * SIZE_SLACK && fabs(log(d) - mid) < best) {
                best = fabs(log(d) - mid);
                v->unit = units[u].name, v->scale = units[u].metres;
            }
        }
    }
    /* Facing: every placement of the stored axes as (width, height, depth) against the
     * nearest template's proportions at its start values. */
    static const int perms[6][3] = {{0, 1, 2}, {2, 1, 0}, {0, 2, 1}, {1, 2, 0}, {1, 0, 2}, {2, 0, 1}};
    double cost[6];
    for (int p = 0; p < 6; p++)
        cost[p] = INFINITY;
    for (int k = 0; k < f->n_templates; k++) {
        const sp_template *t = &c->templates[f->templates[k]];
        double params[SP_TEMPLATE_MAX_PARAMS], e[3];
        sp_box boxes[SP_TEMPLATE_MAX_NODES];
        sp_template_start(t, params);
        sp_template_instantiate(t, params, boxes);
        float lo[3] = {INFINITY, INFINITY, INFINITY}, hi[3] = {-INFINITY, -INFINITY, -INFINITY};
        for (int b = 0; b < t->n_nodes; b++)
            for (int a = 0; a < 3; a++) {
                lo[a] = fminf(lo[a], boxes[b].c[a] - 0.5f * boxes[b].s[a]);
                hi[a] = fmaxf(hi[a], boxes[b].c[a] + 0.5f * boxes[b].s[a]);
            }
        double d = 0;
        for (int a = 0; a < 3; a++)
            d += (double)(hi[a] - lo[a]) * (hi[a] - lo[a]);
        d = sqrt(d);
        for (int a = 0; a < 3; a++)
            e[a] = d > 0 ? (hi[a] - lo[a]) / d : 0;
        for (int p = 0; p < 6; p++) {
            double s = 0;
            for (int a = 0; a < 3; a++) {
                double m = v->proportions[perms[p][a]];
                s += m > 0 && e[a] > 0 ? log(m / e[a]) * log(m / e[a]) : INFINITY;
            }
            if (s < cost[p]) {
                cost[p] = s;
                if (p == 0)
                    memcpy(v->expected, e, sizeof e);
            }
        }
    }
    int best = 0;
    for (int p = 1; p < 6; p++)
        if (cost[p] < cost[best])
            best = p;
    v->placed = !(cost[best] + FACING_MARGIN < cost[0]);
    if (v->placed)
        return 0;
    /* what every placement about as good as the best agrees on; the rest is unknown (a
     * sofa about as tall as it is deep turned on its side: width known, up not) */
    v->width = perms[best][0], v->up = perms[best][1], v->front = perms[best][2];
    for (int p = 1; p < 6; p++) {
        if (!(cost[p] < cost[best] + FACING_MARGIN))
            continue;
        v->width = perms[p][0] == v->width ? v->width : -1;
        v->up = perms[p][1] == v->up ? v->up : -1;
        v->front = perms[p][2] == v->front ? v->front : -1;
    }
    return 0;
}
