#include "render/sampler.h"

#include "render/sobol.h"

static float on_next_independent(struct mf_sampler *self, enum mf_stream stream)
{
    struct mf_independent_sampler *s = (struct mf_independent_sampler *)self;
    return mf_rng_next_float(&s->rng[stream]);
}

void mf_independent_sampler_init(struct mf_independent_sampler *s, uint64_t key)
{
    s->base.next = on_next_independent;
    s->base.next_n = NULL;
    s->base.next_used = NULL;
    for (int i = 0; i < MF_STREAM_COUNT; i++)
        mf_rng_seed(&s->rng[i], key, (uint64_t)i);
}

/* The smallest all-ones mask covering [0, n) and the permutation's shift,
 * for n >= 2. */
static void permute_shape(uint32_t n, uint32_t *mask, uint32_t *shift)
{
    int bits = 32 - __builtin_clz(n - 1u);
    *mask = bits == 32 ? 0xffffffffu : (1u << bits) - 1u;
    *shift = bits / 2 > 0 ? (uint32_t)(bits / 2) : 1u;
}

static uint32_t permute_masked(uint32_t i, uint32_t n, uint32_t mask, uint32_t shift, uint32_t seed)
{
    /* Each step is a bijection of the k-bit integers (xor with a constant,
     * multiplication by an odd number, xor with a right shift), so their
     * composition is one; values >= n walk on until they land below n. */
    do {
        i ^= seed & mask;
        i = (i * 0x9e3779b1u) & mask;
        i ^= (i >> shift) & mask;
        i = (i * (seed | 1u)) & mask;
        i ^= (i >> shift) & mask;
        i = (i + (seed >> 16)) & mask;
    } while (i >= n);
    return i;
}

uint32_t mf_sampler_permute(uint32_t i, uint32_t n, uint32_t seed)
{
    if (n <= 1)
        return 0;
    uint32_t mask, shift;
    permute_shape(n, &mask, &shift);
    return permute_masked(i, n, mask, shift, seed);
}

static float unit_float(uint32_t v)
{
    /* 24 bits: the largest float below 1 is 1 - 2^-24. */
    return (float)(v >> 8) * 0x1p-24f;
}

/* Both numbers of a stream's pair k: one hash of (pixel, stream, k) gives
 * the pair's permutation of the pixel's sample indices and its two
 * scrambles, the same for every sample of the pixel. */
static void sobol_pair(const struct mf_sobol_sampler *s, enum mf_stream stream, uint32_t k,
                       float *u)
{
    uint64_t h = mf_rng_mix64(s->key ^ ((uint64_t)stream << 32 | k)), g = mf_rng_mix64(h);
    uint32_t i =
        s->count > 1 ? permute_masked(s->index, s->count, s->mask, s->shift, (uint32_t)h) : 0u;
    u[0] = unit_float(mf_sobol_owen_reversed(mf_sobol_reversed(i, 0), (uint32_t)(h >> 32)));
    u[1] = unit_float(mf_sobol_owen_reversed(mf_sobol_reversed(i, 1), (uint32_t)g));
}

/* A pair is made whole at its first number; the second waits in spare. */
static float on_next_sobol(struct mf_sampler *self, enum mf_stream stream)
{
    struct mf_sobol_sampler *s = (struct mf_sobol_sampler *)self;
    uint32_t d = s->dim[stream]++;
    if (d & 1u)
        return s->spare[stream];
    float u[2];
    sobol_pair(s, stream, d / 2, u);
    s->spare[stream] = u[1];
    return u[0];
}

/* A pair of which no number is used (bit i of used for u[i]) is not made;
 * its numbers are then 0.5, as next_used allows. */
static void on_next_used_sobol(struct mf_sampler *self, enum mf_stream stream, float *u, int n,
                               unsigned used)
{
    struct mf_sobol_sampler *s = (struct mf_sobol_sampler *)self;
    int i = 0;
    if (n > 0 && (s->dim[stream] & 1u)) {
        u[i++] = s->spare[stream];
        s->dim[stream]++;
    }
    for (; i + 1 < n; i += 2) {
        if (i < 31 && ((used >> i) & 3u) == 0)
            u[i] = u[i + 1] = 0.5f;
        else
            sobol_pair(s, stream, s->dim[stream] / 2, u + i);
        s->dim[stream] += 2;
    }
    if (i < n)
        u[i] = on_next_sobol(self, stream);
}

static void on_next_n_sobol(struct mf_sampler *self, enum mf_stream stream, float *u, int n)
{
    on_next_used_sobol(self, stream, u, n, ~0u);
}

void mf_sobol_sampler_init(struct mf_sobol_sampler *s, uint64_t seed, uint64_t pixel,
                           uint32_t index, uint32_t count)
{
    s->base.next = on_next_sobol;
    s->base.next_n = on_next_n_sobol;
    s->base.next_used = on_next_used_sobol;
    s->key = mf_rng_hash3(seed, pixel, 0x50b01);
    s->index = index;
    s->count = count;
    s->mask = 0;
    s->shift = 1;
    if (count > 1)
        permute_shape(count, &s->mask, &s->shift);
    for (int i = 0; i < MF_STREAM_COUNT; i++) {
        s->dim[i] = 0;
        s->spare[i] = 0.5f;
    }
}
