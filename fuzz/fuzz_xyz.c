/* fuzz_xyz - the XYZ text point reader (core/io/pointio.c) on arbitrary bytes, through the in-memory entry point
 * (the same code as a file read). A read that succeeds must give a consistent cloud:
 * n <= n_file, finite coordinates; anything else aborts, as does any sanitizer report. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#include "pointio.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static const sp_points_options keep = {.keep_nan = 1};
    sp_cloud_file *c = malloc(sizeof *c);
    if (!c)
        return 0;
    for (int pass = 0; pass < 2; pass++) {
        sp_error err;
        if (sp_points_read_mem("fuzz.xyz", data, size, pass ? &keep : NULL, c, &err) == 0) {
            if (c->n > c->n_file || c->n_nan > c->n_file)
                abort();
            for (size_t i = 0; i < 3 * c->n; i++)
                if (isinf(c->xyz[i]) || (!pass && isnan(c->xyz[i])))
                    abort();
            sp_cloud_file_clear(c);
        }
    }
    free(c);
    return 0;
}
