#include "fileio.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

char *sp_read_file(const char *path, size_t max_bytes, size_t *len, sp_error *err)
{
    char *buf = NULL;
    FILE *f = fopen(path, "rb");
    if (!f) {
        sp_fail(err, SP_EIO, "%s: %s", path, strerror(errno));
        return NULL;
    }
    if (fseek(f, 0, SEEK_END) != 0) {
        sp_fail(err, SP_EIO, "%s: cannot seek: %s", path, strerror(errno));
        goto fail;
    }
    long size = ftell(f);
    if (size < 0) {
        sp_fail(err, SP_EIO, "%s: cannot tell size: %s", path, strerror(errno));
        goto fail;
    }
    if ((size_t)size > max_bytes) {
        sp_fail(err, SP_ELIMIT, "%s: %ld bytes, limit %zu", path, size, max_bytes);
        goto fail;
    }
    rewind(f);
    buf = malloc((size_t)size + 1);
    if (!buf) {
        sp_fail(err, SP_ENOMEM, "%s: no memory for %ld bytes", path, size);
        goto fail;
    }
    if (fread(buf, 1, (size_t)size, f) != (size_t)size) {
        sp_fail(err, SP_EIO, "%s: short read", path);
        goto fail;
    }
    buf[size] = '\0';
    if (len)
        *len = (size_t)size;
    fclose(f);
    return buf;
fail:
    free(buf);
    fclose(f);
    return NULL;
}

char *sp_read_input(const char *path, const sp_bytes *mem, size_t max_bytes, size_t *len,
                    sp_error *err)
{
    if (!mem)
        return sp_read_file(path, max_bytes, len, err);
    if (mem->len > max_bytes) {
        sp_fail(err, SP_ELIMIT, "%s: %zu bytes, limit %zu", path, mem->len, max_bytes);
        return NULL;
    }
    char *buf = malloc(mem->len + 1);
    if (!buf) {
        sp_fail(err, SP_ENOMEM, "%s: no memory for %zu bytes", path, mem->len);
        return NULL;
    }
    if (mem->len)
        memcpy(buf, mem->data, mem->len);
    buf[mem->len] = '\0';
    if (len)
        *len = mem->len;
    return buf;
}
