/* modelset.h - the model set a daemon serves: what loads at start and again on SIGHUP,
 * with its generation and reference count.
 *
 * A model folder as `make models` builds it (templates/, clusters.db, net.weights) is
 * core's model set (core/recovery/models.h: it loads the files, holds the catalogue and names the
 * content in one version string); a bare template folder (families.json inside) gives a
 * catalogue alone, which serves fit requests, and parse then answers `unavailable`.
 * Owns: sp_modelset and its reference count, core's set (recovery) or the bare
 * catalogue. Promises: a set that loaded is complete and never changes; it is freed when
 * its last reference goes. References are taken and dropped by the event-loop thread only
 * (jobs keep one from admission to reply), so the count needs no atomics; workers only
 * read the set. */
#ifndef SP_DAEMON_MODELSET_H
#define SP_DAEMON_MODELSET_H

#include "error.h"
#include "pipeline.h"
#include "template.h"

typedef struct {
    int refs;
    unsigned long generation;  /* 1 for the set loaded at start, +1 per successful reload */
    char dir[1024];
    char version[40];          /* "fnv1a64:" and 16 hex digits over every model file's
                                  content (core/io/modelhash.h) */
    int n_files;
    double loaded_at;          /* Unix time */
    const sp_catalogue *catalogue; /* the templates: recovery's own, or bare */
    sp_models *recovery;       /* NULL for a bare template folder */
    sp_catalogue bare;         /* a bare template folder's catalogue; empty otherwise */
} sp_modelset;

/* Loads dir as generation `generation`. The version (sp_model_files_version: templates,
 * clusters.db, net.weights and label_sources.json of a model folder, core's
 * sp_models_version; or the *.json of a bare template folder) is taken before and after
 * loading; when they differ (files changed during the load) the load fails, so a version
 * always names what was loaded. On success *out holds one reference. */
int sp_modelset_load(const char *dir, const char *collection, unsigned long generation,
                     sp_modelset **out, sp_error *err);

sp_modelset *sp_modelset_ref(sp_modelset *m);
void sp_modelset_unref(sp_modelset **m);  /* frees on the last reference; sets *m = NULL */

#endif
