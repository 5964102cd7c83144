/* error.h - error codes and the error message buffer every scanparse call fills.
 *
 * Owns: the sp_error struct and the code numbers. Promises: a function that fails
 * returns a non-zero code and, when given an sp_error, leaves a message there that
 * says what was wrong and where; a function that succeeds leaves err untouched. */
#ifndef SP_ERROR_H
#define SP_ERROR_H

enum {
    SP_OK = 0,
    SP_EINVAL = 1,    /* an argument or input value is out of its domain */
    SP_ENOMEM = 2,    /* an allocation failed */
    SP_EIO = 3,       /* a file could not be opened, read or written */
    SP_EFORMAT = 4,   /* a file or message does not follow its format */
    SP_ELIMIT = 5,    /* a size or count is over its documented limit */
    SP_ECANCELED = 6  /* the caller asked the computation to stop */
};

typedef struct {
    int code;
    char msg[256];
} sp_error;

/* Fills err (when not NULL) with code and a printf-style message; returns code so that
 * callers can write `return sp_fail(err, SP_EINVAL, "...")`. */
int sp_fail(sp_error *err, int code, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* Prefixes err's message with a context string ("file.json: "), keeping the code. */
void sp_error_prefix(sp_error *err, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));

/* A short name for a code ("invalid", "no memory", ...), for logs and error replies. */
const char *sp_error_name(int code);

#endif
