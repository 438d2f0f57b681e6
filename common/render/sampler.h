/* Where path samplers take their random numbers from.
 *
 * Three streams keep the parts of a bidirectional path apart, so that a
 * primary-sample-space mutation of one subpath does not reshuffle the
 * others: the camera subpath, the light subpath, and the connection
 * choices (which light to connect to). Within a stream numbers are consumed
 * in a fixed order for a given path, so a sampler that replays a stream
 * replays the path. */
#ifndef MF_RENDER_SAMPLER_H
#define MF_RENDER_SAMPLER_H

#include <stddef.h>
#include <stdint.h>

#include "base/rng.h"

enum mf_stream { MF_STREAM_CAMERA, MF_STREAM_LIGHT, MF_STREAM_CONNECT, MF_STREAM_COUNT };

struct mf_sampler {
    /* Returns the next number in [0, 1) of the stream. */
    float (*next)(struct mf_sampler *self, enum mf_stream stream);
    /* Optional (NULL: n calls of next): writes the stream's next n numbers
     * to u, the same numbers as n calls of next, in one call. */
    void (*next_n)(struct mf_sampler *self, enum mf_stream stream, float *u, int n);
    /* Optional (NULL: n calls of next, all kept): the stream's next n
     * numbers, of which the caller uses only those whose bit is set in
     * used (bit i for u[i]). A sampler may pass over the others without
     * making them (they are then 0.5); the stream still moves on by n. */
    void (*next_used)(struct mf_sampler *self, enum mf_stream stream, float *u, int n,
                      unsigned used);
};

static inline float mf_sampler_next(struct mf_sampler *s, enum mf_stream stream)
{
    return s->next(s, stream);
}

static inline void mf_sampler_next_n(struct mf_sampler *s, enum mf_stream stream, float *u, int n)
{
    if (s->next_n != NULL) {
        s->next_n(s, stream, u, n);
        return;
    }
    for (int i = 0; i < n; i++)
        u[i] = s->next(s, stream);
}

/* The next n numbers, of which only those flagged in used matter (see
 * next_used); samplers without next_used make them all, so their streams
 * do not depend on what the caller uses. */
static inline void mf_sampler_next_used(struct mf_sampler *s, enum mf_stream stream, float *u,
                                        int n, unsigned used)
{
    if (s->next_used != NULL) {
        s->next_used(s, stream, u, n, used);
        return;
    }
    mf_sampler_next_n(s, stream, u, n);
}

/* Independent uniform numbers, one PCG32 sequence per stream. */
struct mf_independent_sampler {
    struct mf_sampler base;
    struct mf_rng rng[MF_STREAM_COUNT];
};

/* Seeds all streams from one key, e.g. a hash of (job seed, pixel, sample). */
void mf_independent_sampler_init(struct mf_independent_sampler *s, uint64_t key);

/* Stratified numbers for the n samples of one pixel: each two consecutive
 * numbers of a stream are a point of an Owen-scrambled Sobol (0, 2)-
 * sequence over the pixel's samples (render/sobol.h), each pair with its
 * own scramble and its own random permutation of the sample index, so that
 * pairs are independent of one another and every sample is uniformly
 * distributed: sums over the pixel's samples stay unbiased, and their
 * variance falls faster than 1/n where the integrand is smooth in a pair.
 * Deterministic in (seed, pixel, index, n). */
struct mf_sobol_sampler {
    struct mf_sampler base;
    uint64_t key; /* (seed, pixel) */
    uint32_t index, count;
    uint32_t mask, shift; /* the index permutation's shape, from count */
    uint32_t dim[MF_STREAM_COUNT];
    float spare[MF_STREAM_COUNT]; /* a pair's second number, while dim is odd */
};

void mf_sobol_sampler_init(struct mf_sobol_sampler *s, uint64_t seed, uint64_t pixel,
                           uint32_t index, uint32_t count);

/* A bijection of [0, n) chosen by seed (cycle-walking an invertible hash
 * of the next power of two's bits); exposed for its test. */
uint32_t mf_sampler_permute(uint32_t i, uint32_t n, uint32_t seed);

#endif
