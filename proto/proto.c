/* proto.c - what both halves of the codec share: codes, types, frames, digests. */
#include "proto.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static const char *const code_names[SP_PROTO_N_CODES] = {
    [SP_PROTO_OK] = "ok",
    [SP_PROTO_MALFORMED] = "malformed",
    [SP_PROTO_BAD_VERSION] = "bad_version",
    [SP_PROTO_UNKNOWN_TYPE] = "unknown_type",
    [SP_PROTO_MISSING_FIELD] = "missing_field",
    [SP_PROTO_UNKNOWN_FIELD] = "unknown_field",
    [SP_PROTO_BAD_FIELD] = "bad_field",
    [SP_PROTO_BAD_FRAMES] = "bad_frames",
    [SP_PROTO_SIZE_MISMATCH] = "size_mismatch",
    [SP_PROTO_BAD_POINTS] = "bad_points",
    [SP_PROTO_TOO_FEW_POINTS] = "too_few_points",
    [SP_PROTO_TOO_MANY_POINTS] = "too_many_points",
    [SP_PROTO_TOO_LARGE] = "too_large",
    [SP_PROTO_UNKNOWN_TEMPLATE] = "unknown_template",
    [SP_PROTO_UNKNOWN_FAMILY] = "unknown_family",
    [SP_PROTO_JOB_RUNNING] = "job_running",
    [SP_PROTO_JOB_ID_REUSED] = "job_id_reused",
    [SP_PROTO_TOO_MANY_JOBS] = "too_many_jobs",
    [SP_PROTO_BUSY] = "busy",
    [SP_PROTO_SHUTTING_DOWN] = "shutting_down",
    [SP_PROTO_UNAVAILABLE] = "unavailable",
    [SP_PROTO_CANCELED] = "canceled",
    [SP_PROTO_FIT_FAILED] = "fit_failed",
    [SP_PROTO_INTERNAL] = "internal",
    [SP_PROTO_TIMEOUT] = "timeout",
    [SP_PROTO_TOO_MUCH_MEMORY] = "too_much_memory",
};

const char *sp_proto_code_name(int code)
{
    if (code < 0 || code >= SP_PROTO_N_CODES)
        return "unknown";
    return code_names[code];
}

int sp_proto_code_parse(const char *name)
{
    for (int i = 0; i < SP_PROTO_N_CODES; i++)
        if (strcmp(name, code_names[i]) == 0)
            return i;
    return -1;
}

static const char *const type_names[] = {
    [SP_PROTO_T_NONE] = "none",     [SP_PROTO_T_PING] = "ping", [SP_PROTO_T_STATUS] = "status",
    [SP_PROTO_T_CANCEL] = "cancel", [SP_PROTO_T_FIT] = "fit",   [SP_PROTO_T_PARSE] = "parse",
    [SP_PROTO_T_SCENE] = "scene",   [SP_PROTO_T_ERROR] = "error",
};

const char *sp_proto_type_name(int type)
{
    if (type < 0 || type > SP_PROTO_T_ERROR)
        return "none";
    return type_names[type];
}

int sp_proto_type_parse(const char *name)
{
    for (int t = SP_PROTO_T_PING; t <= SP_PROTO_T_SCENE; t++)
        if (strcmp(name, type_names[t]) == 0)
            return t;
    return SP_PROTO_T_NONE;
}

int sp_proto_fail(sp_proto_error *err, int code, const char *fmt, ...)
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

int sp_proto_job_char(int c)
{
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') ||
           c == '.' || c == '_' || c == ':' || c == '-';
}

int sp_proto_job_valid(const char *s)
{
    size_t n = s ? strlen(s) : 0;
    if (n == 0 || n > SP_PROTO_JOB_MAX)
        return 0;
    for (size_t i = 0; i < n; i++)
        if (!sp_proto_job_char((unsigned char)s[i]))
            return 0;
    return 1;
}

void sp_proto_msg_clear(sp_proto_msg *m)
{
    for (int i = 0; i < m->n; i++) {
        free(m->f[i].data);
        m->f[i].data = NULL;
        m->f[i].size = 0;
    }
    m->n = 0;
}

int sp_proto_msg_take(sp_proto_msg *m, void *data, size_t size)
{
    if (m->n >= (int)(sizeof m->f / sizeof m->f[0])) {
        free(data);
        return -1;
    }
    m->f[m->n].data = data;
    m->f[m->n].size = size;
    m->n++;
    return 0;
}

int sp_proto_msg_add(sp_proto_msg *m, const void *data, size_t size)
{
    /* malloc(0) may return NULL: keep one byte so that an empty frame is still owned. */
    void *copy = malloc(size ? size : 1);
    if (!copy)
        return -1;
    if (size)
        memcpy(copy, data, size);
    return sp_proto_msg_take(m, copy, size);
}

size_t sp_proto_msg_bytes(const sp_proto_msg *m)
{
    size_t n = 0;
    for (int i = 0; i < m->n; i++)
        n += m->f[i].size;
    return n;
}

uint64_t sp_proto_digest(const sp_proto_frame *frames, int n)
{
    uint64_t h = 0xcbf29ce484222325ull;
    for (int i = 0; i < n; i++) {
        uint64_t size = frames[i].size;
        for (int b = 0; b < 8; b++) {
            h ^= (size >> (8 * b)) & 0xff;
            h *= 0x100000001b3ull;
        }
        const unsigned char *p = frames[i].data;
        for (size_t k = 0; k < frames[i].size; k++) {
            h ^= p[k];
            h *= 0x100000001b3ull;
        }
    }
    return h;
}
