#include "modelset.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "modelhash.h"

/* A model folder has templates/ inside; a bare template folder has families.json. */
static int is_model_folder(const char *dir)
{
    char path[1200];
    snprintf(path, sizeof path, "%.1000s/templates/families.json", dir);
    return access(path, R_OK) == 0;
}

int sp_modelset_load(const char *root, const char *collection, unsigned long generation,
                     sp_modelset **out, sp_error *err)
{
    *out = NULL;
    int full = is_model_folder(root);
    sp_modelset *m = calloc(1, sizeof *m);
    if (!m)
        return sp_fail(err, SP_ENOMEM, "no memory for a model set");
    if (strlen(root) >= sizeof m->dir) {
        free(m);
        return sp_fail(err, SP_ELIMIT, "model folder path over %zu characters", sizeof m->dir);
    }
    strcpy(m->dir, root);
    /* The content hash of every model file (core/io/modelhash.h) before loading, against the
     * one taken after: when they differ the files changed during the load, which fails, so
     * a version always names what was loaded. A model folder's is core's own (sp_models
     * takes it after loading); a bare template folder's (its *.json) is taken here. */
    char before[SP_MODEL_VERSION_MAX];
    int rc;
    if ((rc = sp_model_files_version(root, before, &m->n_files, err))) {
        free(m);
        return rc;
    }
    if (full) {
        if (!(m->recovery = sp_models_load(root, collection, err))) {
            free(m);
            return err->code;
        }
        m->catalogue = sp_models_catalogue(m->recovery);
        snprintf(m->version, sizeof m->version, "%s", sp_models_version(m->recovery));
    } else {
        if ((rc = sp_catalogue_load(root, &m->bare, err))) {
            free(m);
            return rc;
        }
        m->catalogue = &m->bare;
        rc = sp_model_files_version(root, m->version, NULL, err);
    }
    if (rc || strcmp(before, m->version)) {
        if (!rc)
            rc = sp_fail(err, SP_EIO, "%s: model files changed while loading; try again", root);
        sp_models_destroy(&m->recovery);
        sp_catalogue_clear(&m->bare);
        free(m);
        return rc;
    }
    m->generation = generation;
    m->refs = 1;
    m->loaded_at = (double)time(NULL);
    *out = m;
    return 0;
}

sp_modelset *sp_modelset_ref(sp_modelset *m)
{
    m->refs++;
    return m;
}

void sp_modelset_unref(sp_modelset **pm)
{
    sp_modelset *m = *pm;
    if (!m)
        return;
    *pm = NULL;
    if (--m->refs > 0)
        return;
    sp_models_destroy(&m->recovery);
    sp_catalogue_clear(&m->bare);
    free(m);
}
