/* datadir.c - default data folders (datadir.h). */
#include "datadir.h"

#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

#ifndef SP_DATADIR
#define SP_DATADIR "/usr/local/share/scanparse"
#endif

const char *sp_datadir_compiled(void)
{
    return SP_DATADIR;
}

static const char *datadir(void)
{
    const char *env = getenv("SCANPARSE_DATADIR");
    return env && *env ? env : SP_DATADIR;
}

void sp_datadir_models(char *out, size_t cap)
{
    if (access("models/templates/families.json", F_OK) == 0)
        snprintf(out, cap, "models");
    else
        snprintf(out, cap, "%s/models", datadir());
}

void sp_datadir_collection(char *out, size_t cap)
{
    if (access("build/collection", F_OK) == 0)
        snprintf(out, cap, "build/collection");
    else
        snprintf(out, cap, "%s/collection", datadir());
}
