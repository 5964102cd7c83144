/* resultreply.h - what a reply says about a result of the method: core's sp_parse_result
 * and sp_scene_result as the protocol's sp_proto_parse_reply and sp_proto_scene_reply.
 *
 * The one mapping between the two, used by the daemon's workers and by scanparse-local
 * (which links this file), so that a result is written the same from either (the one
 * result format, client/resultdir.h). Owns: nothing beyond what the functions say.
 * Promises: no I/O, no state. */
#ifndef SP_DAEMON_RESULTREPLY_H
#define SP_DAEMON_RESULTREPLY_H

#include "pipeline.h"
#include "proto.h"
#include "scene.h"

/* Where a result came from: the models' version and generation, and the time the job
 * waited before it ran. */
typedef struct {
    const char *models_version;
    unsigned long models_generation;
    double queue_ms;
} sp_reply_origin;

/* Fills *r (zeroed first) from res, a parse of n_points points with template t. With
 * labels the per-point labels, with mesh (and a mesh in res) the mesh are copied into
 * arrays r owns (free them with sp_parse_reply_free). SP_ENOMEM with err filled. */
int sp_parse_reply_fill(const sp_parse_result *res, const sp_template *t, size_t n_points,
                        int labels, int mesh, const sp_reply_origin *from,
                        sp_proto_parse_reply *r, sp_error *err);
void sp_parse_reply_free(sp_proto_parse_reply *r); /* the arrays fill made; r stays */

/* Fills *r (zeroed first) from a scene of n_points frame points. The arrays are borrowed
 * from res (encode before res is cleared); r->objects is owned (sp_scene_reply_free). */
int sp_scene_reply_fill(const sp_scene_result *res, size_t n_points, int mesh,
                        const sp_reply_origin *from, double total_ms, sp_proto_scene_reply *r,
                        sp_error *err);
void sp_scene_reply_free(sp_proto_scene_reply *r);

#endif
