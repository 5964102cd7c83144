/* orderstats.h - order statistics of plain arrays of numbers (sorting, the median), the one
 * place core/ sorts numbers, so that every module breaks ties and treats NaN the same way.
 *
 * Owns: nothing (no types, no allocation). Promises: the functions change only the array
 * they are given, and only where a comment says so (in place). NaN sorts as equal to
 * everything, so arrays that hold one come back in an unspecified order: callers filter
 * them out first. */
#ifndef SP_ORDERSTATS_H
#define SP_ORDERSTATS_H

#include <stddef.h>

/* x[0..n) in ascending order, in place. */
void sp_sort_doubles(double *x, size_t n);
void sp_sort_floats(float *x, size_t n);

/* The median of x[0..n): the middle value, or the mean of the two middle ones when n is
 * even. Sorts x in place. NAN when n is 0. */
double sp_median_in_place(double *x, size_t n);

#endif
