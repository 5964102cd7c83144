/* modelhash.c - the content hash of a model folder (modelhash.h). */
#include "modelhash.h"

#include <dirent.h>
#include <errno.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "fileio.h"

#define MODEL_FILE_MAX ((size_t)1 << 31)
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

typedef struct {
    char **names; /* relative to the folder; owned */
    int n, cap;
} name_list;

static void names_clear(name_list *l)
{
    for (int i = 0; i < l->n; i++)
        free(l->names[i]);
    free(l->names);
    memset(l, 0, sizeof *l);
}

static int names_add(name_list *l, const char *prefix, const char *name, sp_error *err)
{
    if (l->n == MODEL_FILES_MAX)
        return sp_fail(err, SP_ELIMIT, "more than %d model files", MODEL_FILES_MAX);
    if (l->n == l->cap) {
        int cap = l->cap ? 2 * l->cap : 64;
        char **grown = realloc(l->names, (size_t)cap * sizeof *grown);
        if (!grown)
            return sp_fail(err, SP_ENOMEM, "no memory to list model files");
        l->names = grown;
        l->cap = cap;
    }
    size_t len = strlen(prefix) + strlen(name) + 1;
    if (!(l->names[l->n] = malloc(len)))
        return sp_fail(err, SP_ENOMEM, "no memory to list model files");
    snprintf(l->names[l->n++], len, "%s%s", prefix, name);
    return 0;
}

/* Every *.json of dir/sub (sub "" or "templates/") into l. */
static int list_json(const char *dir, const char *sub, name_list *l, sp_error *err)
{
    char path[1200];
    snprintf(path, sizeof path, "%.1000s/%.100s", dir, sub);
    DIR *d = opendir(path);
    if (!d)
        return sp_fail(err, SP_EIO, "%s: %s", path, strerror(errno));
    int rc = 0;
    struct dirent *e;
    while (!rc && (e = readdir(d))) {
        size_t len = strlen(e->d_name);
        if (e->d_name[0] != '.' && len >= 6 && strcmp(e->d_name + len - 5, ".json") == 0)
            rc = names_add(l, sub, e->d_name, err);
    }
    closedir(d);
    return rc;
}

int sp_model_files_version(const char *dir, char out[SP_MODEL_VERSION_MAX], int *n_files,
                           sp_error *err)
{
    name_list l = {0};
    char path[2200];
    snprintf(path, sizeof path, "%.1000s/templates/families.json", dir);
    int full = access(path, F_OK) == 0, rc;
    if ((rc = list_json(dir, full ? "templates/" : "", &l, err)))
        goto done;
    /* label_sources.json (where each family's labels come from), sizes.json (units: auto)
     * and calibration.json (confidence, match none) change results like the rest */
    static const char *const binaries[] = {"clusters.db", "net.weights", "label_sources.json",
                                           "sizes.json", "calibration.json"};
    for (int i = 0; full && i < (int)(sizeof binaries / sizeof binaries[0]) && !rc; i++) {
        snprintf(path, sizeof path, "%.1000s/%s", dir, binaries[i]);
        if (access(path, F_OK) == 0)
            rc = names_add(&l, "", binaries[i], err);
    }
    if (rc)
        goto done;
    qsort(l.names, (size_t)l.n, sizeof *l.names, cmp_names);
    uint64_t h = 0xcbf29ce484222325ull;
    for (int i = 0; i < l.n; i++) {
        snprintf(path, sizeof path, "%.1000s/%.1000s", dir, l.names[i]);
        size_t len;
        char *bytes = sp_read_file(path, MODEL_FILE_MAX, &len, err);
        if (!bytes) {
            rc = err && err->code ? err->code : sp_fail(err, SP_EIO, "%s: cannot be read", path);
            goto done;
        }
        uint64_t len64 = len;
        h = fnv(h, l.names[i], strlen(l.names[i]) + 1);
        h = fnv(h, &len64, sizeof len64);
        h = fnv(h, bytes, len);
        free(bytes);
    }
    snprintf(out, SP_MODEL_VERSION_MAX, "fnv1a64:%016llx", (unsigned long long)h);
    if (n_files)
        *n_files = l.n;
done:
    names_clear(&l);
    return rc;
}
