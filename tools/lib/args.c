/* args.c - checked numeric option values of the offline tools (args.h). */
#include "args.h"

#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

int sp_arg_long(const char *prog, const char *opt, const char *v, long lo, long hi, long *out)
{
    char *end = NULL;
    errno = 0;
    long x = v ? strtol(v, &end, 10) : 0;
    if (!v || end == v || *end || errno || x < lo || x > hi) {
        fprintf(stderr, "%s: %s %s: expected a whole number from %ld to %ld\n", prog, opt,
                v ? v : "(none)", lo, hi);
        return -1;
    }
    *out = x;
    return 0;
}

int sp_arg_int(const char *prog, const char *opt, const char *v, int lo, int hi, int *out)
{
    long x;
    if (sp_arg_long(prog, opt, v, lo, hi, &x))
        return -1;
    *out = (int)x;
    return 0;
}

int sp_arg_u64(const char *prog, const char *opt, const char *v, uint64_t *out)
{
    char *end = NULL;
    errno = 0;
    /* strtoull takes "-1" as 2^64-1: a sign is refused before it sees one. */
    const char *p = v;
    while (p && isspace((unsigned char)*p))
        p++;
    unsigned long long x = p && *p != '-' && *p != '+' ? strtoull(p, &end, 10) : 0;
    if (!p || *p == '-' || *p == '+' || end == p || *end || errno) {
        fprintf(stderr, "%s: %s %s: expected a whole number from 0 to %llu\n", prog, opt,
                v ? v : "(none)", (unsigned long long)UINT64_MAX);
        return -1;
    }
    *out = (uint64_t)x;
    return 0;
}

int sp_arg_double(const char *prog, const char *opt, const char *v, double lo, double hi,
                  double *out)
{
    char *end = NULL;
    errno = 0;
    double x = v ? strtod(v, &end) : 0;
    if (!v || end == v || *end || errno || !isfinite(x) || x < lo || x > hi) {
        fprintf(stderr, "%s: %s %s: expected a number from %g to %g\n", prog, opt,
                v ? v : "(none)", lo, hi);
        return -1;
    }
    *out = x;
    return 0;
}

int sp_arg_float(const char *prog, const char *opt, const char *v, double lo, double hi,
                 float *out)
{
    double x;
    if (sp_arg_double(prog, opt, v, lo, hi, &x))
        return -1;
    *out = (float)x;
    return 0;
}
