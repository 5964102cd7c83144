/* collection.h - organising a shape collection by templates (paper sections 3.2-3.3):
 * every template of a shape's family fitted to the shape's surface samples, the best one
 * selected, then the shapes of each template clustered by their normalised parameters.
 *
 * Also judges a collection's units and facing against the family's size range.
 *
 * Owns: nothing beyond what it writes into the caller's sp_cdb records. Promises: one
 * shape's fits depend only on its points, the seed and the starts it is given, never on
 * thread count or on which other shapes run beside it. */
#ifndef SP_COLLECTION_H
#define SP_COLLECTION_H

#include "clusterdb.h"
#include "fit.h"
#include "mesh.h"
#include "template.h"

#define SP_COLLECTION_CLUSTERS 10 /* per template (at most), as in the paper */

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

/* Clusters db's shapes: per template, the shapes whose best fit it is, k-means++ on
 * parameters scaled to [0, 1] by their ranges, into sp_collection_cluster_count of them.
 * Replaces db->clusters and every shape's cluster. */
int sp_collection_cluster(sp_cdb *db, const sp_catalogue *c, int k, int members,
                          uint64_t seed, sp_error *err);

/* How many clusters a template of n shapes gets: one per `members` shapes (rounded, at
 * least one), at most k; members 0: k (the paper's rule, 10 for every template). */
int sp_collection_cluster_count(int n, int k, int members);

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

/* --- Units and facing of a user's collection --------------------------------------------
 * A collection's meshes must be in the canonical frame (metres, +Y up, front +Z). A
 * family's shapes, gathered as their bounding boxes' sizes, are judged against the
 * family's real-world size range (sizes.json, the bounding-box diagonal in metres, as
 * tools/calibrate measures it on the collection) and against the proportions of the
 * family's templates at their start values (height along y, width x, depth z), so that
 * chairs in millimetres or meshes made Z-up are named before an hour of fitting rather
 * than served at the wrong size or lying on their backs. */

/* Reads sizes.json ({"families": {"chair": {"min_m", "max_m"}, ...}}) into lo_m[f], hi_m[f]
 * for the catalogue's families f (0, 0 for a family it does not list). */
int sp_sizes_read(const char *path, const sp_catalogue *c, double *lo_m, double *hi_m,
                  sp_error *err);

/* The size of m's bounding box (over the vertices its faces use) along x, y and z. */
void sp_mesh_extent(const sp_mesh *m, float extent[3]);

typedef struct {
    int n;                 /* shapes judged */
    double diagonal;       /* their median bounding-box diagonal, as stored */
    int n_outside;         /* shapes whose diagonal lies outside [lo_m, hi_m] */
    const char *unit;      /* the unit the median reads as: "m" when it fits the range
                            * (or no range is known), "cm", "mm" or "in" when that unit
                            * brings it into the range, NULL when no common unit does */
    double scale;          /* the unit in metres (1, 0.01, 0.001, 0.0254; 0 with NULL) */
    double proportions[3]; /* their median extents over the diagonal, x, y, z as stored */
    double expected[3];    /* the nearest template's, x (width), y (height), z (depth) */
    int placed;            /* 1: the meshes' proportions fit +Y up, front +Z as well as
                            * any other placement (or nearly); 0: another fits clearly
                            * better, and width, up and front say which */
    int width, up, front;  /* the stored axes (0 x, 1 y, 2 z) holding width, height and
                            * depth: 0, 1, 2 when placed; else what every placement about
                            * as good as the best agrees on, -1 where they differ (a sofa
                            * about as tall as it is deep, lying on its back). The sign
                            * cannot be seen. A family about as tall as it is deep and wide
                            * (a mug) is placed whichever way its meshes stand:
                            * proportions cannot tell. */
} sp_collection_verdict;

/* Judges n >= 1 shapes of family f: extents holds 3 sizes per shape (sp_mesh_extent),
 * lo_m and hi_m the family's range (0, 0: sizes not judged). Reads only; fails only for
 * want of memory (a median's copy). */
int sp_collection_judge(const sp_catalogue *c, const sp_family *f, double lo_m, double hi_m,
                        const float *extents, int n, sp_collection_verdict *v, sp_error *err);

#endif
