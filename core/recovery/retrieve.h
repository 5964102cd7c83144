/* retrieve.h - retrieval of a collection shape for a fitted scan (paper section 4.2): the
 * nearest shape, in template-parameter space scaled to [0, 1] per parameter by its range,
 * among the shapes of the given clusters that have a fit of the winning template; with the
 * scan's size known, the squared log ratio of the sizes (normalised-frame scales, that is
 * bounding-box diagonals in metres) is added to the squared distance, so a 10 cm cup does
 * not retrieve a 1 m cabinet of the same proportions.
 *
 * Owns: nothing. Promises: pure functions of the database; ties go to the lower index. */
#ifndef SP_RETRIEVE_H
#define SP_RETRIEVE_H

#include "clusterdb.h"
#include "error.h"
#include "template.h"

typedef struct {
    int shape;           /* index into db->shapes, -1 when nothing qualified */
    int fit;             /* index into that shape's fits: its fit of the template */
    double distance;     /* in scaled parameter space */
} sp_retrieval;

/* Searches the shapes of clusters[0..n_clusters) (all shapes when n_clusters == 0) for
 * the one whose fit of template t is nearest to params. log_scale is the log of the scan's
 * frame scale (NAN: sizes ignored). exclude (or -1) is a shape to leave out, as
 * evaluation does for the scanned shape itself. */
sp_retrieval sp_retrieve(const sp_cdb *db, const sp_template *t, const double *params,
                         double log_scale, const int *clusters, int n_clusters, int exclude);

/* The spacing of the collection in template t's parameter space: the median, over the
 * shapes of db with a fit of t, of the distance (as sp_retrieve measures it, sizes ignored)
 * to the nearest other shape's fit of t. Templates differ by several times here (in
 * the shipped models 0.66 for airplane_engines, 0.14 for mug_handle, 0.05 for mug_plain), so a
 * distance in spacings says how unusual a fit is for its template. *spacing is NAN when
 * fewer than two shapes have a fit of t. 0; SP_ENOMEM. */
int sp_retrieve_spacing(const sp_cdb *db, const sp_template *t, double *spacing, sp_error *err);

#endif
