/* args.h - the offline tools' numeric option values, checked: a value that is not a whole
 * number (or not a finite number), has anything after it, or lies outside its range is
 * refused with a message naming the program, the option and what was expected, where
 * atoi would have made "abc" a 0.
 *
 * Owns nothing. Prints to stderr only (the tools' layer; core/ never prints). Each returns
 * 0 with *out set, or -1 with *out unchanged after the message. */
#ifndef SP_TOOLS_ARGS_H
#define SP_TOOLS_ARGS_H

#include <stdint.h>

int sp_arg_long(const char *prog, const char *opt, const char *v, long lo, long hi, long *out);
int sp_arg_int(const char *prog, const char *opt, const char *v, int lo, int hi, int *out);
int sp_arg_u64(const char *prog, const char *opt, const char *v, uint64_t *out);
int sp_arg_float(const char *prog, const char *opt, const char *v, double lo, double hi,
                 float *out);
int sp_arg_double(const char *prog, const char *opt, const char *v, double lo, double hi,
                  double *out);

#endif
