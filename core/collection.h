/* collection.h - organising a shape collection by templates (paper sections 3.2-3.3):
 * every template of a shape's family fitted to the shape's surface samples, the best one
 * selected, then the shapes of each template clustered by their normalised parameters.
 *
 * Owns: nothing beyond what it writes into the caller's sp_cdb records. Promises: one
 * shape's fits depend only on its points, the seed and the starts it is given, never on
 * thread count or on which other shapes run beside it. */
#ifndef SP_COLLECTION_H
#define SP_COLLECTION_H

#include "clusterdb.h"
#include "fit.h"
#include "template.h"

#define SP_COLLECTION_CLUSTERS 10 /* per template, as in the paper */

/* Fits every template of `family` to one shape's points (xyz, n triples, canonical frame).
 * means[k] (NULL or a parameter vector of the family's k-th template) is an extra start,
 * the running family mean. opt gives starts, budget and seed; out->fits, best_fit are
 * filled (names and ids are the caller's), cluster is set to -1. */
int sp_collection_fit_shape(const sp_catalogue *c, const sp_family *family,
                            const float *xyz, size_t n, const double *const *means,
                            const sp_fit_options *opt, const sp_cdb *db, sp_cdb_shape *out,
                            sp_error *err);

/* Fills db's template table from the catalogue (all templates, catalogue order). */
int sp_collection_init_db(sp_cdb *db, const sp_catalogue *c, uint64_t seed, sp_error *err);

/* The mean of the best fits of template `template_index` over shapes [0, upto) of family;
 * returns the count averaged (0: mean untouched). */
int sp_collection_family_mean(const sp_cdb *db, const char *family, int template_index,
                              int upto, double *mean);

/* Clusters db's shapes: per template, the shapes whose best fit it is, k-means++ with at
 * most `k` clusters on parameters scaled to [0, 1] by their ranges. Replaces db->clusters
 * and every shape's cluster. */
int sp_collection_cluster(sp_cdb *db, const sp_catalogue *c, int k, uint64_t seed,
                          sp_error *err);

/* The cluster a shape outside the database belongs to: among db's clusters of the
 * shape's best template, the one whose mean is nearest its best fit's parameters, in the
 * space k-means used (parameters scaled to [0, 1] by their ranges). When that template has
 * no cluster (a structure no training shape has), the same for the best-scoring of the
 * shape's other fits whose template has one; -1 when none has. The truth of a held-out
 * shape's class. */
int sp_collection_nearest_cluster(const sp_cdb *db, const sp_catalogue *c,
                                  const sp_cdb_shape *s);

/* Index of a template name in db's table, or -1. */
int sp_cdb_template_index(const sp_cdb *db, const char *name);

#endif
