#include "token.h"

#include <limits.h>
#include <stdlib.h>
#include <string.h>

int sp_tok_is(const char *ts, const char *te, const char *word)
{
    size_t n = strlen(word);
    return (size_t)(te - ts) == n && memcmp(ts, word, n) == 0;
}

int sp_tok_double(const char *ts, const char *te, double *v)
{
    char tmp[64];
    size_t n = (size_t)(te - ts);
    if (n == 0 || n >= sizeof tmp)
        return -1;
    memcpy(tmp, ts, n);
    tmp[n] = '\0';
    char *end;
    *v = strtod(tmp, &end);
    return end == tmp + n ? 0 : -1;
}

int sp_tok_int(const char *ts, const char *te, long long *v)
{
    const char *p = ts;
    int neg = 0;
    if (p < te && (*p == '-' || *p == '+'))
        neg = *p++ == '-';
    if (p == te)
        return -1;
    long long x = 0;
    for (; p < te; p++) {
        if (*p < '0' || *p > '9' || x > (LLONG_MAX - 9) / 10)
            return -1;
        x = 10 * x + (*p - '0');
    }
    *v = neg ? -x : x;
    return 0;
}
