/* k-means++: separated blobs are found, results repeat per seed, k above n is capped. */
#include <stdlib.h>

#include "cluster.h"
#include "rng.h"
#include "test.h"

TEST(kmeans_separates_three_blobs_and_repeats_per_seed)
{
    enum { N = 300, D = 4 };
    double x[N * D];
    sp_rng r;
    sp_rng_seed(&r, 4);
    for (int i = 0; i < N; i++)
        for (int t = 0; t < D; t++)
            x[i * D + t] = (i % 3) * 10.0 + 0.5 * sp_rng_gauss(&r);
    sp_kmeans a, b;
    sp_error err = {0};
    REQUIRE(sp_kmeans_run(x, N, D, 3, 9, 100, &a, &err) == 0);
    REQUIRE(sp_kmeans_run(x, N, D, 3, 9, 100, &b, &err) == 0);
    CHECK_INT(a.k, 3);
    int pure = 1;
    for (int i = 0; i < N; i++) {
        pure &= a.assign[i] == a.assign[i % 3];
        CHECK_INT(a.assign[i], b.assign[i]);
    }
    CHECK(pure);
    for (int j = 0; j < 3; j++)
        CHECK_INT(a.sizes[j], N / 3);
    CHECK(a.inertia < N * D * 0.5);
    sp_kmeans_clear(&a);
    sp_kmeans_clear(&b);
}

TEST(kmeans_caps_k_at_distinct_points_and_rejects_bad_input)
{
    double x[] = {0, 0, 1, 1, 0, 0};
    sp_kmeans km;
    sp_error err = {0};
    REQUIRE(sp_kmeans_run(x, 3, 2, 10, 1, 50, &km, &err) == 0);
    CHECK_INT(km.k, 2); /* two distinct points */
    CHECK(km.assign[0] == km.assign[2] && km.assign[0] != km.assign[1]);
    sp_kmeans_clear(&km);
    double bad[] = {0, NAN};
    CHECK_INT(sp_kmeans_run(bad, 1, 2, 1, 1, 50, &km, &err), SP_EINVAL);
    CHECK(err.msg[0] != 0);
    CHECK_INT(sp_kmeans_run(x, 0, 2, 1, 1, 50, &km, &err), SP_EINVAL);
}
