/* fuzz_config - the daemon's config file parser (daemon/config.c: `key = value` lines,
 * sizes with K/M/G, times in seconds) on arbitrary bytes, read on top of the defaults as
 * the daemon does. A config that loads must print (sp_config_print, as --check does) and
 * hold at least one endpoint, and a file holding a NUL byte must be refused (it used to end
 * the text there, dropping the lines after it unseen); anything else aborts, as does any
 * sanitizer report. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "config.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

static void count_line(const char *text, void *arg)
{
    *(size_t *)arg += strlen(text) + 1;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    sp_config *c = malloc(sizeof *c);
    if (!c)
        return 0;
    sp_config_default(c);
    sp_error err;
    int rc = sp_config_load_mem("fuzz.conf", data, size, c, &err);
    if (rc == 0 && memchr(data, '\0', size))
        abort(); /* a NUL byte hid the rest of the file */
    if (rc == 0) {
        if (c->n_endpoints < 1 || c->n_endpoints > SP_CONFIG_MAX_ENDPOINTS)
            abort();
        size_t bytes = 0;
        sp_config_print(c, count_line, &bytes);
        if (bytes == 0)
            abort();
    }
    free(c);
    return 0;
}
