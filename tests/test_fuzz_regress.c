/* test_fuzz_regress - every input the fuzz targets (fuzz/) found that crashed, hung,
 * leaked or blew up memory, fed back through the same public readers a user calls (the
 * file path API on the committed bytes in tests/fuzz-regress/, or inline bytes), with the
 * clear error each must now give. Each test fails without its fix. */
#include <stdlib.h>
#include <string.h>

#include "clusterdb.h"
#include "test.h"

#define REGRESS "tests/fuzz-regress/"

/* A cluster database whose header claims a million shapes and 100,000 clusters in a
 * 1.2 kB file (checksum valid): the loader allocated 13 GB before reading a shape. It must
 * refuse the counts against the bytes left, naming the offset. */
TEST(fuzz_clusterdb_counts_are_checked_against_the_file_before_allocating)
{
    sp_cdb db;
    sp_error e = {0};
    CHECK_INT(sp_cdb_read(REGRESS "clusterdb_huge_counts.db", &db, &e), SP_EFORMAT);
    CHECK(strstr(e.msg, "byte 32: 2 templates, 1000000 shapes and 100000 clusters need at "
                        "least") != NULL);
    CHECK_INT(db.n_shapes, 0);
    CHECK(db.shapes == NULL);
}
