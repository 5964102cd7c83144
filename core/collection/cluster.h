/* cluster.h - k-means++ clustering of parameter vectors (paper section 3.3: shapes of one
 * template are split into clusters of similar part dimensions).
 *
 * Owns: sp_kmeans (centres and assignments, owned by the struct). Promises: deterministic
 * from the seed (k-means++ seeding, Lloyd iterations, ties to the lower index); no state;
 * k larger than the number of points gives one cluster per distinct point instead. */
#ifndef SP_CLUSTER_H
#define SP_CLUSTER_H

#include <stdint.h>

#include "error.h"

typedef struct {
    int k;           /* clusters made (at most the k asked for) */
    int dim;
    double *centres; /* k * dim */
    int *assign;     /* n: the cluster of each point */
    int *sizes;      /* k: members per cluster, every one > 0 */
    double inertia;  /* sum of squared distances to the assigned centres */
    int iterations;
} sp_kmeans;

/* Clusters n points of dim values each (row-major x) into at most k clusters. On success
 * the caller owns *out (sp_kmeans_clear). */
int sp_kmeans_run(const double *x, int n, int dim, int k, uint64_t seed, int max_iter,
                  sp_kmeans *out, sp_error *err);
void sp_kmeans_clear(sp_kmeans *km);

#endif
