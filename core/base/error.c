#include "error.h"

#include <stdarg.h>
#include <stdio.h>
#include <string.h>

int sp_fail(sp_error *err, int code, const char *fmt, ...)
{
    if (err) {
        va_list ap;
        va_start(ap, fmt);
        vsnprintf(err->msg, sizeof err->msg, fmt, ap);
        va_end(ap);
        err->code = code;
    }
    return code;
}

void sp_error_prefix(sp_error *err, const char *fmt, ...)
{
    if (!err)
        return;
    char prefix[sizeof err->msg];
    char old[sizeof err->msg];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(prefix, sizeof prefix, fmt, ap);
    va_end(ap);
    memcpy(old, err->msg, sizeof old);
    /* Truncation is fine here: the message stays a valid, shortened string. */
    size_t n = strlen(prefix);
    if (n >= sizeof err->msg)
        n = sizeof err->msg - 1;
    memcpy(err->msg, prefix, n);
    size_t room = sizeof err->msg - 1 - n;
    size_t m = strlen(old);
    if (m > room)
        m = room;
    memcpy(err->msg + n, old, m);
    err->msg[n + m] = '\0';
}

const char *sp_error_name(int code)
{
    switch (code) {
    case SP_OK: return "ok";
    case SP_EINVAL: return "invalid";
    case SP_ENOMEM: return "no memory";
    case SP_EIO: return "i/o";
    case SP_EFORMAT: return "format";
    case SP_ELIMIT: return "limit";
    case SP_ECANCELED: return "canceled";
    default: return "unknown";
    }
}
