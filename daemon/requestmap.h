/* requestmap.h - what a request asks of the method: the protocol's sp_proto_request as
 * core's inputs and options (sp_fit_options, sp_scan_input + sp_parse_options,
 * sp_scene_input + sp_scene_options).
 *
 * The one mapping from a request to a core call, used by the daemon's workers (job.c) and
 * by scanparse-local (which links this file), so that a request is run the same by either;
 * resultreply.h is the way back. It lives in daemon/ because it needs both proto/ and
 * core/ types, and proto/ knows no core type (docs/ARCHITECTURE.md); the local tool may
 * include daemon/ headers for this and resultreply.h only (Makefile, LOCAL_SHARED).
 *
 * Owns: nothing. The inputs borrow from req (its points, family, up): req outlives them.
 * Promises: no I/O, no state; the names in req (frame, units) were checked by the decoder
 * (sp_proto_request_check), so a name it does not know leaves core's default. */
#ifndef SP_DAEMON_REQUESTMAP_H
#define SP_DAEMON_REQUESTMAP_H

#include "fit.h"
#include "pipeline.h"
#include "proto.h"
#include "scene.h"

/* A fit request's options: core's defaults, then the request's seed, starts, restarts,
 * max_evals and (when set) max_points. The cancel flag is the caller's. */
void sp_request_fit_options(const sp_proto_request *req, sp_fit_options *opt);

/* A parse request as its scan and options: the points and family, the pose (a matrix or a
 * box), the sensor origin and up (an up asks for the rest of the frame to be found), then
 * top_k, seed, max_points, mesh, unscaled, frame and units. The cancel flag is the
 * caller's. */
void sp_request_parse_input(const sp_proto_request *req, sp_scan_input *scan,
                            sp_parse_options *po);

/* A scene request as its input and options: boxes (req->n_boxes of them, the caller's
 * array) filled from the request's, the frame's points, size and up; top_k, seed,
 * max_points, a mesh when asked for one or for completion, the yaw hypotheses and
 * completion. The cancel flag is the caller's. */
void sp_request_scene_input(const sp_proto_request *req, sp_scene_box *boxes,
                            sp_scene_input *si, sp_scene_options *so);

#endif
