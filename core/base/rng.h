/* rng.h - a small seeded pseudo-random generator (xoshiro256**, seeded by splitmix64).
 *
 * Owns: nothing outside the sp_rng struct the caller provides; all state, including the
 * spare normal deviate of Box-Muller, lives in that struct. Promises: no global or static
 * state, no allocation, no I/O; one seed gives one stream, bit for bit, on every run and
 * thread count. A generator is not shared between threads: give each thread its own
 * (seeded, for example, from one master generator). Not for cryptography. */
#ifndef SP_RNG_H
#define SP_RNG_H

#include <stdint.h>

typedef struct {
    uint64_t s[4];      /* xoshiro256** state; never all zero after sp_rng_seed */
    double spare;       /* second Box-Muller deviate, valid when has_spare */
    int has_spare;
} sp_rng;

/* Seeds r from any 64-bit value (0 included): the four state words come from splitmix64
 * run from seed, which spreads even neighbouring seeds over unrelated streams. */
void sp_rng_seed(sp_rng *r, uint64_t seed);

/* The next 64 uniformly distributed bits. */
uint64_t sp_rng_next(sp_rng *r);

/* Uniform in [0, 1), with 53 random bits (a multiple of 2^-53). */
double sp_rng_uniform(sp_rng *r);

/* Uniform integer in [0, n), without modulo bias; returns 0 when n == 0. */
uint64_t sp_rng_below(sp_rng *r, uint64_t n);

/* Standard normal deviate (mean 0, variance 1), by Box-Muller: each pair of uniforms
 * gives two deviates, the second kept in r for the next call. */
double sp_rng_gauss(sp_rng *r);

#endif
