/* rng.c - xoshiro256** (Blackman & Vigna) with splitmix64 seeding, and the uniform,
 * bounded-integer and Box-Muller normal deviates built on it. */
#include "rng.h"

#include <math.h>

/* splitmix64: a 64-bit counter passed through a bijective mixer. Used only to turn one
 * seed word into the four state words, as the xoshiro authors recommend, so that the
 * state is never all zero and similar seeds give unrelated states. */
static uint64_t splitmix64(uint64_t *x)
{
    uint64_t z = (*x += UINT64_C(0x9e3779b97f4a7c15));
    z = (z ^ (z >> 30)) * UINT64_C(0xbf58476d1ce4e5b9);
    z = (z ^ (z >> 27)) * UINT64_C(0x94d049bb133111eb);
    return z ^ (z >> 31);
}

static uint64_t rotl(uint64_t x, int k)
{
    return (x << k) | (x >> (64 - k));
}

void sp_rng_seed(sp_rng *r, uint64_t seed)
{
    uint64_t x = seed;
    for (int i = 0; i < 4; i++)
        r->s[i] = splitmix64(&x);
    r->spare = 0.0;
    r->has_spare = 0;
}

uint64_t sp_rng_next(sp_rng *r)
{
    uint64_t *s = r->s;
    uint64_t out = rotl(s[1] * 5, 7) * 9;
    uint64_t t = s[1] << 17;
    s[2] ^= s[0];
    s[3] ^= s[1];
    s[1] ^= s[2];
    s[0] ^= s[3];
    s[2] ^= t;
    s[3] = rotl(s[3], 45);
    return out;
}

double sp_rng_uniform(sp_rng *r)
{
    /* The top 53 bits are the best ones of xoshiro256** and fill a double's mantissa. */
    return (double)(sp_rng_next(r) >> 11) * 0x1.0p-53;
}

uint64_t sp_rng_below(sp_rng *r, uint64_t n)
{
    if (n == 0)
        return 0;
    /* Reject the lowest (2^64 mod n) values so that every residue is equally likely. */
    uint64_t threshold = (0 - n) % n;
    for (;;) {
        uint64_t x = sp_rng_next(r);
        if (x >= threshold)
            return x % n;
    }
}

double sp_rng_gauss(sp_rng *r)
{
    if (r->has_spare) {
        r->has_spare = 0;
        return r->spare;
    }
    /* 1 - u lies in (0, 1], so the logarithm is finite. */
    double u1 = 1.0 - sp_rng_uniform(r);
    double u2 = sp_rng_uniform(r);
    double radius = sqrt(-2.0 * log(u1));
    double angle = 6.283185307179586476925286766559 * u2;
    r->spare = radius * sin(angle);
    r->has_spare = 1;
    return radius * cos(angle);
}
