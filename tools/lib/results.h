/* results.h - a parse written as files people can open: template.json (the fitted template,
 * candidates, retrieved shape, timings), points.ply (the scan with a part label, a part
 * instance (`part`: the template node, named in `comment part` lines) and a colour per
 * point), mesh.obj and mesh.ply (the deformed retrieved mesh, parts as groups / face
 * labels) and mesh.glb (the same as glTF binary in the object's frame, core/io/gltf.h).
 * Written by scanparse-local and the evaluators; `scanparse render DIR` draws them.
 *
 * Owns: nothing. */
#ifndef SP_RESULTS_H
#define SP_RESULTS_H

#include "pipeline.h"

/* Writes the files into dir (created when missing). xyz are the scan's points (n), in the
 * caller's frame, as given to sp_parse. */
int sp_results_write(const char *dir, const sp_parse_result *r, const float *xyz, size_t n,
                     sp_error *err);

/* The template part as JSON text (caller frees). */
char *sp_results_json(const sp_parse_result *r);

#endif
