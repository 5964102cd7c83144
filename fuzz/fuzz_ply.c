/* fuzz_ply - the one PLY codec (core/io/meshio.c: ascii, binary little and big endian) on
 * arbitrary bytes, through both of its users' in-memory entry points: the point reader
 * (pointio, NaN allowed) and the mesh reader (faces, labels). A mesh that reads must be
 * valid: every face index below the vertex count, every face label a label of the mesh or
 * none; anything else aborts, as does any sanitizer report. */
#include <math.h>
#include <stdint.h>
#include <stdlib.h>

#include "meshio.h"
#include "pointio.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    sp_error err;
    sp_cloud_file *c = malloc(sizeof *c);
    sp_mesh *m = malloc(sizeof *m);
    if (!c || !m)
        goto done;
    if (sp_points_read_mem("fuzz.ply", data, size, NULL, c, &err) == 0) {
        if (c->n > c->n_file)
            abort();
        sp_cloud_file_clear(c);
    }
    if (sp_mesh_read_mem("fuzz.ply", data, size, m, &err) == 0) {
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
    free(c);
    free(m);
    return 0;
}
