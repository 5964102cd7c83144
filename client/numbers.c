#include "numbers.h"

#include <errno.h>
#include <float.h>
#include <math.h>
#include <stdlib.h>

int sp_numbers_parse(const char *s, double *out, int n)
{
    for (int i = 0; i < n; i++) {
        char *end;
        errno = 0;
        out[i] = strtod(s, &end);
        if (errno || end == s || !isfinite(out[i]))
            return -1;
        s = end;
        if (i + 1 < n) {
            if (*s != ',')
                return -1;
            s++;
        }
    }
    return *s ? -1 : 0;
}

int sp_numbers_parse_float(const char *s, float *out, int n)
{
    double d[16];
    if (n > 16 || sp_numbers_parse(s, d, n))
        return -1;
    for (int i = 0; i < n; i++) {
        if (fabs(d[i]) > FLT_MAX)
            return -1; /* would be an infinity as a float */
        out[i] = (float)d[i];
    }
    return 0;
}
