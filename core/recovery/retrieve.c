#include "retrieve.h"

#include <math.h>
#include <stdlib.h>

#include "collection.h"
#include "orderstats.h"

static double scaled_distance(const sp_template *t, const double *a, const double *b)
{
    double s = 0.0;
    for (int p = 0; p < t->n_params; p++) {
        double r = (double)t->params[p].hi - t->params[p].lo;
        double d = (a[p] - b[p]) / r;
        s += d * d;
    }
    return sqrt(s);
}

static void consider(const sp_cdb *db, const sp_template *t, int ti, const double *params,
                     double log_scale, int shape, int exclude, sp_retrieval *best)
{
    if (shape == exclude)
        return;
    const sp_cdb_shape *s = &db->shapes[shape];
    for (int f = 0; f < s->n_fits; f++) {
        if (s->fits[f].template_index != ti)
            continue;
        double d = scaled_distance(t, params, s->fits[f].params);
        if (isfinite(log_scale) && s->frame_scale > 0) {
            double r = log_scale - log((double)s->frame_scale);
            d = sqrt(d * d + r * r);
        }
        if (best->shape < 0 || d < best->distance ||
            (d == best->distance && shape < best->shape)) {
            best->shape = shape;
            best->fit = f;
            best->distance = d;
        }
    }
}

sp_retrieval sp_retrieve(const sp_cdb *db, const sp_template *t, const double *params,
                         double log_scale, const int *clusters, int n_clusters, int exclude)
{
    sp_retrieval best = {-1, -1, INFINITY};
    int ti = sp_cdb_template_index(db, t->name);
    if (ti < 0)
        return best;
    if (n_clusters == 0) {
        for (int i = 0; i < db->n_shapes; i++)
            consider(db, t, ti, params, log_scale, i, exclude, &best);
        return best;
    }
    for (int c = 0; c < n_clusters; c++) {
        if (clusters[c] < 0 || clusters[c] >= db->n_clusters)
            continue;
        const sp_cdb_cluster *cl = &db->clusters[clusters[c]];
        for (int m = 0; m < cl->n_members; m++)
            consider(db, t, ti, params, log_scale, cl->members[m], exclude, &best);
    }
    return best;
}

int sp_retrieve_spacing(const sp_cdb *db, const sp_template *t, double *spacing, sp_error *err)
{
    *spacing = NAN;
    int ti = sp_cdb_template_index(db, t->name), n = 0;
    if (ti < 0)
        return 0;
    /* each shape's fit of t (at most one counts: the first) */
    const double **fits = malloc(((size_t)db->n_shapes + 1) * sizeof *fits);
    double *nearest = malloc(((size_t)db->n_shapes + 1) * sizeof *nearest);
    if (!fits || !nearest) {
        free(fits);
        free(nearest);
        return sp_fail(err, SP_ENOMEM, "no memory for the spacing of %s", t->name);
    }
    for (int i = 0; i < db->n_shapes; i++) {
        const sp_cdb_shape *s = &db->shapes[i];
        for (int f = 0; f < s->n_fits; f++)
            if (s->fits[f].template_index == ti) {
                fits[n++] = s->fits[f].params;
                break;
            }
    }
    for (int i = 0; i < n; i++) {
        nearest[i] = INFINITY;
        for (int j = 0; j < n; j++)
            if (j != i)
                nearest[i] = fmin(nearest[i], scaled_distance(t, fits[i], fits[j]));
    }
    if (n >= 2)
        *spacing = sp_median_in_place(nearest, (size_t)n);
    free(fits);
    free(nearest);
    return 0;
}
