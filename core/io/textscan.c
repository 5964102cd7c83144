/* textscan.c - the line and token scanner of core's text readers (textscan.h). */
#include "textscan.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "token.h"

void sp_text_init(sp_text *t, const char *path, const char *buf, size_t len, char comment)
{
    memset(t, 0, sizeof *t);
    t->path = path;
    t->buf = buf;
    t->len = len;
    t->comment = comment;
}

int sp_text_next(sp_text *t)
{
    if (t->pos >= t->len)
        return 0;
    const char *s = t->buf + t->pos;
    const char *nl = memchr(s, '\n', t->len - t->pos);
    t->ls = s;
    t->le = nl ? nl : t->buf + t->len;
    t->pos = (size_t)(t->le - t->buf) + (nl ? 1 : 0);
    t->line++;
    return 1;
}

static int is_blank(char c)
{
    return c == ' ' || c == '\t' || c == '\r' || c == '\v' || c == '\f';
}

static int is_sep(const sp_text *t, char c)
{
    return is_blank(c) || (t->csv && (c == ',' || c == ';'));
}

int sp_text_token(const sp_text *t, const char **q, const char **ts, const char **te)
{
    const char *p = *q;
    while (p < t->le && is_sep(t, *p))
        p++;
    if (p == t->le || (t->comment && *p == t->comment)) {
        *q = p;
        return 0;
    }
    *ts = p;
    while (p < t->le && !is_sep(t, *p) && !(t->comment && *p == t->comment))
        p++;
    *te = p;
    *q = p;
    return 1;
}

int sp_text_rest_blank(const sp_text *t, const char *q)
{
    const char *ts, *te;
    return !sp_text_token(t, &q, &ts, &te);
}

int sp_text_next_content(sp_text *t)
{
    while (sp_text_next(t))
        if (!sp_text_rest_blank(t, t->ls))
            return 1;
    return 0;
}

int sp_text_count(const sp_text *t, const char **q, const char *what, size_t limit,
                  size_t *n, sp_error *err)
{
    const char *ts, *te;
    long long v;
    if (!sp_text_token(t, q, &ts, &te))
        return sp_text_fail(t, err, SP_EFORMAT, "missing %s count", what);
    if (sp_tok_int(ts, te, &v) || v < 0)
        return sp_text_fail(t, err, SP_EFORMAT, "%s count " SP_TOK_FMT " is not a count", what,
                            SP_TOK_ARG(ts, te));
    if ((unsigned long long)v > limit)
        return sp_text_fail(t, err, SP_ELIMIT, "%s count %lld over the limit %zu", what, v,
                            limit);
    *n = (size_t)v;
    return 0;
}

void sp_text_trim(const char **s, const char **e)
{
    while (*s < *e && is_blank(**s))
        (*s)++;
    while (*e > *s && is_blank((*e)[-1]))
        (*e)--;
}

int sp_text_fail(const sp_text *t, sp_error *err, int code, const char *fmt, ...)
{
    char msg[256];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof msg, fmt, ap);
    va_end(ap);
    return sp_fail(err, code, "%s:%zu: %s", t->path, t->line, msg);
}

char *sp_text_load(const char *path, const sp_bytes *mem, size_t max_bytes, size_t *len,
                   sp_error *err)
{
    char *buf = sp_read_input(path, mem, max_bytes, len, err);
    if (buf && *len == 0) {
        sp_fail(err, SP_EFORMAT, "%s: empty file", path);
        free(buf);
        return NULL;
    }
    return buf;
}

int sp_text_check(const char *path, const char *buf, size_t from, size_t len,
                  sp_error *err)
{
    const char *nul = memchr(buf + from, '\0', len - from);
    if (nul)
        return sp_fail(err, SP_EFORMAT, "%s: byte %zu: NUL byte, not a text file", path,
                       (size_t)(nul - buf));
    return 0;
}
