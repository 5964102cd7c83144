/* textscan.h - the line and token scanner of core's text file readers (OBJ, OFF and the
 * PLY header in meshio.c and ply.c; XYZ, OBJ points and the PCD header in pointio.c): a
 * whole file in memory read line by line, tokens separated by blanks (and, for CSV-like
 * point files, commas and semicolons), a comment character, and messages of the form
 * "path:line: what".
 *
 * Owns nothing: an sp_text points into the caller's buffer and never copies or frees it.
 * Promises: no allocation, no printing, no state outside the sp_text. */
#ifndef SP_TEXTSCAN_H
#define SP_TEXTSCAN_H

#include <stddef.h>

#include "error.h"
#include "fileio.h"

/* A text read line by line: [ls, le) is the current line, without its '\n'. */
typedef struct {
    const char *path;   /* for messages */
    const char *buf;
    size_t len, pos;    /* pos: start of the next line */
    size_t line;        /* number of the current line, from 1 (0 before the first) */
    const char *ls, *le;
    char comment;       /* the character that starts a comment, or 0 for none */
    int csv;            /* commas and semicolons separate tokens like blanks */
} sp_text;

/* Starts t before the first line of buf[0..len). */
void sp_text_init(sp_text *t, const char *path, const char *buf, size_t len, char comment);

/* Advances to the next line; 0 at the end of the text. */
int sp_text_next(sp_text *t);

/* The next token of the current line from *q: [*ts, *te), and *q moved past it; 0 at the
 * end of the line or at a comment. */
int sp_text_token(const sp_text *t, const char **q, const char **ts, const char **te);

/* Whether the rest of the current line from q holds no token. */
int sp_text_rest_blank(const sp_text *t, const char *q);

/* Advances to the next line holding a token; 0 at the end of the text. */
int sp_text_next_content(sp_text *t);

/* A count (a whole number 0..limit) from the token after *q; fails naming what. */
int sp_text_count(const sp_text *t, const char **q, const char *what, size_t limit,
                  size_t *n, sp_error *err);

/* Narrows [*s, *e) to drop the blanks (space, tab, CR, VT, FF) at both ends. */
void sp_text_trim(const char **s, const char **e);

/* Fails with "path:line: message" and returns code. */
int sp_text_fail(const sp_text *t, sp_error *err, int code, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

/* A token in a message, cut short so that the message keeps room for the path:
 * sp_text_fail(t, err, code, "bad " SP_TOK_FMT, SP_TOK_ARG(ts, te)). */
#define SP_TOK_FMT "'%.*s'"
#define SP_TOK_ARG(ts, te) (int)((te) - (ts) > 24 ? 24 : (te) - (ts)), (ts)

/* sp_read_input of at most max_bytes, refusing an empty file (SP_EFORMAT). The caller
 * owns the buffer (free). */
char *sp_text_load(const char *path, const sp_bytes *mem, size_t max_bytes, size_t *len,
                   sp_error *err);

/* SP_EFORMAT naming the byte when buf[from..len) holds a NUL byte (a binary file handed
 * to a text reader would otherwise fail later with a puzzling message); else 0. */
int sp_text_check(const char *path, const char *buf, size_t from, size_t len,
                  sp_error *err);

#endif
