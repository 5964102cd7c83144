/* numbers.h - the command-line tools' comma lists of numbers ("0,0.4,0,0.5,0.8,0.5,0" for
 * --pose-box, 16 for --pose-matrix, 3 for --sensor-origin), read the same way by the client
 * (client/main.c) and scanparse-local, so both refuse the same values.
 *
 * Owns nothing. Promises: pure functions. */
#ifndef SP_CLIENT_NUMBERS_H
#define SP_CLIENT_NUMBERS_H

/* Exactly n finite numbers separated by single commas, nothing before, between or after:
 * 0 with out[0..n) set, or -1 (out partly written). */
int sp_numbers_parse(const char *s, double *out, int n);

/* The same into floats, n <= 16: -1 also when a value does not fit a float. */
int sp_numbers_parse_float(const char *s, float *out, int n);

#endif
