#include "modelset.h"

#include <dirent.h>
#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>
#include <time.h>

#include "fileio.h"

#define MODEL_FILE_MAX ((size_t)1 << 30)
#define MODEL_FILES_MAX 4096

static int cmp_names(const void *a, const void *b)
{
    return strcmp(*(char *const *)a, *(char *const *)b);
}

static uint64_t fnv(uint64_t h, const void *data, size_t n)
{
    const unsigned char *p = data;
    for (size_t i = 0; i < n; i++) {
        h ^= p[i];
        h *= 0x100000001b3ull;
    }
    return h;
}

/* FNV-1a 64 over (name, NUL, size, bytes) of every *.json in dir, names sorted. */
static int checksum_dir(const char *dir, uint64_t *out, int *n_files, sp_error *err)
{
    DIR *d = opendir(dir);
    if (!d)
        return sp_fail(err, SP_EIO, "%s: %s", dir, strerror(errno));
    char **names = NULL;
    int n = 0, cap = 0, rc = 0;
    struct dirent *e;
    while ((e = readdir(d))) {
        size_t len = strlen(e->d_name);
        if (e->d_name[0] == '.' || len < 6 || strcmp(e->d_name + len - 5, ".json") != 0)
            continue;
        if (n == MODEL_FILES_MAX) {
            rc = sp_fail(err, SP_ELIMIT, "%s: more than %d model files", dir, MODEL_FILES_MAX);
            goto done;
        }
        if (n == cap) {
            cap = cap ? 2 * cap : 64;
            char **grown = realloc(names, (size_t)cap * sizeof *names);
            if (!grown) {
                rc = sp_fail(err, SP_ENOMEM, "no memory to list %s", dir);
                goto done;
            }
            names = grown;
        }
        if (!(names[n] = strdup(e->d_name))) {
            rc = sp_fail(err, SP_ENOMEM, "no memory to list %s", dir);
            goto done;
        }
        n++;
    }
    qsort(names, (size_t)n, sizeof *names, cmp_names);
    uint64_t h = 0xcbf29ce484222325ull;
    for (int i = 0; i < n && !rc; i++) {
        char path[2048];
        snprintf(path, sizeof path, "%.1000s/%.1000s", dir, names[i]);
        size_t len;
        char *bytes = sp_read_file(path, MODEL_FILE_MAX, &len, err);
        if (!bytes) {
            rc = err ? err->code : SP_EIO;
            break;
        }
        uint64_t len64 = len;
        h = fnv(h, names[i], strlen(names[i]) + 1);
        h = fnv(h, &len64, sizeof len64);
        h = fnv(h, bytes, len);
        free(bytes);
    }
    *out = h;
    *n_files = n;
done:
    for (int i = 0; i < n; i++)
        free(names[i]);
    free(names);
    closedir(d);
    return rc;
}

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
    char tdir[1200];
    int full = is_model_folder(root);
    snprintf(tdir, sizeof tdir, full ? "%.1000s/templates" : "%.1000s", root);
    const char *dir = tdir;
    sp_modelset *m = calloc(1, sizeof *m);
    if (!m)
        return sp_fail(err, SP_ENOMEM, "no memory for a model set");
    if (strlen(dir) >= sizeof m->dir) {
        free(m);
        return sp_fail(err, SP_ELIMIT, "model folder path over %zu characters", sizeof m->dir);
    }
    strcpy(m->dir, root);
    uint64_t before, after;
    int n_before, rc;
    if ((rc = checksum_dir(dir, &before, &n_before, err))) {
        free(m);
        return rc;
    }
    if ((rc = sp_catalogue_load(dir, &m->catalogue, err))) {
        free(m);
        return rc;
    }
    if (full && !(m->recovery = sp_models_load(root, collection, err))) {
        sp_catalogue_clear(&m->catalogue);
        free(m);
        return err->code;
    }
    if ((rc = checksum_dir(dir, &after, &m->n_files, err)) || before != after) {
        if (!rc)
            rc = sp_fail(err, SP_EIO, "%s: model files changed while loading; try again", dir);
        sp_models_destroy(&m->recovery);
        sp_catalogue_clear(&m->catalogue);
        free(m);
        return rc;
    }
    /* The templates' checksum, and for a model folder the recovery models' own versions
     * (cluster database and weights CRCs), so a new clusters.db shows as a new version. */
    if (m->recovery) {
        uint32_t h = 2166136261u;
        for (const char *p = sp_models_version(m->recovery); *p; p++)
            h = (h ^ (unsigned char)*p) * 16777619u;
        snprintf(m->version, sizeof m->version, "fnv1a64:%016llx+%08x",
                 (unsigned long long)after, h);
    } else
        snprintf(m->version, sizeof m->version, "fnv1a64:%016llx", (unsigned long long)after);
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
    sp_catalogue_clear(&m->catalogue);
    free(m);
}
