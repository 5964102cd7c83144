/* fitscan.c - one template fitted to a scan and its points labelled (fitscan.h). */
#include "fitscan.h"

#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "label.h"

static double now(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

void sp_fit_scan_result_init(sp_fit_scan_result *r)
{
    memset(r, 0, sizeof *r);
}

void sp_fit_scan_result_clear(sp_fit_scan_result *r)
{
    free(r->point_boxes);
    free(r->point_labels);
    sp_fit_scan_result_init(r);
}

int sp_fit_scan(const sp_template *t, const float *xyz, size_t n, const sp_fit_options *opt,
                sp_fit_scan_result *out, sp_error *err)
{
    sp_fit_options defaults;
    if (!opt) {
        sp_fit_options_default(&defaults);
        opt = &defaults;
    }
    sp_fit_scan_result_init(out);
    double t0 = now();
    sp_cloud cloud;
    int rc = sp_cloud_prepare(xyz, n, opt->max_points, opt->seed, &cloud, err);
    if (rc) {
        out->points_refused = 1;
        return rc;
    }
    int *nearest = malloc((n ? n : 1) * sizeof *nearest);
    out->point_boxes = malloc((n ? n : 1) * sizeof *out->point_boxes);
    out->point_labels = malloc((n ? n : 1) * sizeof *out->point_labels);
    if (!nearest || !out->point_boxes || !out->point_labels) {
        rc = sp_fail(err, SP_ENOMEM, "no memory to label %zu points", n);
        goto done;
    }
    if ((rc = sp_fit_cloud(t, &cloud, opt, &out->fit, err)))
        goto done;
    double t1 = now();

    /* Part labels: the distinct node labels in node order; each box's index among them. */
    for (int i = 0; i < t->n_nodes; i++) {
        int k = 0;
        while (k < out->n_labels && strcmp(out->labels[k], t->nodes[i].label) != 0)
            k++;
        if (k == out->n_labels)
            out->labels[out->n_labels++] = t->nodes[i].label;
        out->box_label[i] = k;
    }
    sp_label_nearest_box(out->fit.boxes, t->n_nodes, xyz, n, nearest);
    for (size_t p = 0; p < n; p++) {
        out->point_boxes[p] = nearest[p];
        out->point_labels[p] = nearest[p] >= 0 ? out->box_label[nearest[p]] : -1;
    }
    out->n_points = n;
    out->fit_s = t1 - t0;
    out->label_s = now() - t1;
done:
    sp_cloud_clear(&cloud);
    free(nearest);
    if (rc) {
        free(out->point_boxes);
        free(out->point_labels);
        out->point_boxes = out->point_labels = NULL;
    }
    return rc;
}
