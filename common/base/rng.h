/* Counter-friendly random numbers: PCG32 (O'Neill 2014) seeded through a
 * 64-bit mixing hash, so that a stream is fully determined by a small key
 * such as (job seed, pixel, sample). Pure and header-only. */
#ifndef MF_BASE_RNG_H
#define MF_BASE_RNG_H

#include <stdint.h>

struct mf_rng {
    uint64_t state;
    uint64_t inc;
};

/* SplitMix64 finalizer: a bijective avalanche on 64 bits. */
static inline uint64_t mf_rng_mix64(uint64_t x)
{
    x += 0x9e3779b97f4a7c15ull;
    x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ull;
    x = (x ^ (x >> 27)) * 0x94d049bb133111ebull;
    return x ^ (x >> 31);
}

static inline uint64_t mf_rng_hash3(uint64_t a, uint64_t b, uint64_t c)
{
    return mf_rng_mix64(mf_rng_mix64(mf_rng_mix64(a) ^ b) ^ c);
}

/* A uniform double in [0, 1) with 53 bits of mf_rng_hash3(a, b, c): the
 * same draw for the same keys in every run (per-pixel roulettes). */
static inline double mf_rng_hash_unit(uint64_t a, uint64_t b, uint64_t c)
{
    return (double)(mf_rng_hash3(a, b, c) >> 11) * 0x1.0p-53;
}

static inline uint32_t mf_rng_next_u32(struct mf_rng *r)
{
    uint64_t old = r->state;
    r->state = old * 6364136223846793005ull + r->inc;
    uint32_t xorshifted = (uint32_t)(((old >> 18u) ^ old) >> 27u);
    uint32_t rot = (uint32_t)(old >> 59u);
    return (xorshifted >> rot) | (xorshifted << ((32u - rot) & 31u));
}

static inline void mf_rng_seed(struct mf_rng *r, uint64_t key, uint64_t stream)
{
    r->state = 0;
    r->inc = (mf_rng_mix64(stream) << 1u) | 1u;
    mf_rng_next_u32(r);
    r->state += mf_rng_mix64(key);
    mf_rng_next_u32(r);
}

/* Uniform float in [0, 1): 24 random mantissa bits, never 1.0f. */
static inline float mf_rng_next_float(struct mf_rng *r)
{
    return (float)(mf_rng_next_u32(r) >> 8) * 0x1p-24f;
}

/* Uniform double in [0, 1) with 53 random bits. */
static inline double mf_rng_next_double(struct mf_rng *r)
{
    uint64_t hi = mf_rng_next_u32(r), lo = mf_rng_next_u32(r);
    return (double)(((hi << 32) | lo) >> 11) * 0x1p-53;
}

#endif
