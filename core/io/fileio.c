#include "fileio.h"

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static const char *file_kind(mode_t m)
{
    return S_ISFIFO(m)  ? "a FIFO"
           : S_ISDIR(m) ? "a directory"
           : S_ISCHR(m) ? "a character device"
           : S_ISBLK(m) ? "a block device"
           : S_ISSOCK(m) ? "a socket"
                         : "not a regular file";
}

/* Only regular files are read: a FIFO (or a device) would block the reader, or feed it
 * without end, so the file is opened without blocking and looked at (fstat) before a
 * byte is read; the size cap holds whatever the file claims, the read stops at it. */
char *sp_read_file(const char *path, size_t max_bytes, size_t *len, sp_error *err)
{
    char *buf = NULL;
    int fd = open(path, O_RDONLY | O_NONBLOCK | O_CLOEXEC);
    if (fd < 0) {
        sp_fail(err, SP_EIO, "%s: %s", path, strerror(errno));
        return NULL;
    }
    struct stat st;
    if (fstat(fd, &st) != 0) {
        sp_fail(err, SP_EIO, "%s: cannot stat: %s", path, strerror(errno));
        goto fail;
    }
    if (!S_ISREG(st.st_mode)) {
        sp_fail(err, SP_EIO, "%s: %s, not a regular file: not read", path, file_kind(st.st_mode));
        goto fail;
    }
    if ((unsigned long long)st.st_size > max_bytes) {
        sp_fail(err, SP_ELIMIT, "%s: %lld bytes, limit %zu", path, (long long)st.st_size,
                max_bytes);
        goto fail;
    }
    size_t size = (size_t)st.st_size, got = 0;
    buf = malloc(size + 1);
    if (!buf) {
        sp_fail(err, SP_ENOMEM, "%s: no memory for %zu bytes", path, size);
        goto fail;
    }
    while (got < size) {
        ssize_t r = read(fd, buf + got, size - got);
        if (r < 0 && errno == EINTR)
            continue;
        if (r <= 0) {
            sp_fail(err, SP_EIO, "%s: short read (%zu of %zu bytes)%s%s", path, got, size,
                    r < 0 ? ": " : "", r < 0 ? strerror(errno) : "");
            goto fail;
        }
        got += (size_t)r;
    }
    buf[size] = '\0';
    if (len)
        *len = size;
    close(fd);
    return buf;
fail:
    free(buf);
    close(fd);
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

FILE *sp_file_create(const char *path, sp_error *err)
{
    FILE *f = fopen(path, "wb");
    if (!f)
        sp_fail(err, SP_EIO, "%s: cannot open for writing: %s", path, strerror(errno));
    return f;
}

int sp_file_close(FILE *f, const char *path, int rc, sp_error *err)
{
    int bad = ferror(f);
    int saved = errno;
    if (fclose(f) != 0 && !bad) {
        bad = 1;
        saved = errno;
    }
    if (!rc && bad)
        rc = sp_fail(err, SP_EIO, "%s: write failed: %s", path, strerror(saved));
    if (rc)
        remove(path);
    return rc;
}
