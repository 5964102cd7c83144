/* token.h - whole-token number parsing for the text readers (OBJ, OFF, PLY headers, PCD,
 * XYZ): a token is the byte range [ts, te) of a line, not NUL-terminated.
 *
 * Owns: nothing. Promises: pure functions; a token is a number only when all of it is. */
#ifndef SP_TOKEN_H
#define SP_TOKEN_H

/* Whether the token is exactly `word`. */
int sp_tok_is(const char *ts, const char *te, const char *word);

/* The token as a double (strtod's syntax, the whole token): 0, or -1 when it is not one
 * or is longer than 63 bytes. */
int sp_tok_double(const char *ts, const char *te, double *v);

/* The token as a decimal integer with an optional sign: 0, or -1 when it is not one or
 * would overflow a long long. */
int sp_tok_int(const char *ts, const char *te, long long *v);

#endif
