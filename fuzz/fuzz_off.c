/* fuzz_off - the OFF mesh reader (core/io/meshio.c: OFF, COFF, NOFF, CNOFF) on arbitrary bytes, through the in-memory entry point (the same code as
 * a file read). A mesh that reads must be valid: every face index below the vertex
 * count, every face label a label of the mesh or none; anything else aborts, as does any
 * sanitizer report. */
#include <stdint.h>
#include <stdlib.h>

#include "meshio.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    sp_error err;
    sp_mesh *m = malloc(sizeof *m);
    if (!m)
        goto done;
    if (sp_mesh_read_mem("fuzz.off", data, size, m, &err) == 0) {
        for (size_t i = 0; i < 3 * m->n_faces; i++)
            if (m->f[i] >= m->n_vertices)
                abort();
        for (size_t i = 0; i < m->n_faces; i++)
            if (m->face_label[i] != SP_LABEL_NONE &&
                (m->face_label[i] < 0 || m->face_label[i] >= m->n_labels))
                abort();
        sp_mesh_clear(m);
    }
done:
    free(m);
    return 0;
}
