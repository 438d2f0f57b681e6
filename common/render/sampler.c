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

uint32_t mf_sampler_permute(uint32_t i, uint32_t n, uint32_t seed)
{
    if (n <= 1)
        return 0;
    uint32_t mask = n - 1;
    mask |= mask >> 1;
    mask |= mask >> 2;
    mask |= mask >> 4;
    mask |= mask >> 8;
    mask |= mask >> 16;
    int bits = 0;
    while ((mask >> bits) != 0)
        bits++;
    int shift = bits / 2 > 0 ? bits / 2 : 1;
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

static float on_next_sobol(struct mf_sampler *self, enum mf_stream stream)
{
    struct mf_sobol_sampler *s = (struct mf_sobol_sampler *)self;
    uint32_t d = s->dim[stream]++;
    uint64_t pair = mf_rng_hash3(s->key, (uint64_t)stream, d / 2);
    uint32_t index = mf_sampler_permute(s->index, s->count, (uint32_t)pair);
    uint32_t scramble = (uint32_t)mf_rng_hash3(s->key, (uint64_t)stream + 16, d);
    return mf_sobol_sample(index, (int)(d & 1u), scramble);
}

void mf_sobol_sampler_init(struct mf_sobol_sampler *s, uint64_t seed, uint64_t pixel,
                           uint32_t index, uint32_t count)
{
    s->base.next = on_next_sobol;
    s->base.next_n = NULL;
    s->base.next_used = NULL;
    s->key = mf_rng_hash3(seed, pixel, 0x50b01);
    s->index = index;
    s->count = count;
    for (int i = 0; i < MF_STREAM_COUNT; i++)
        s->dim[i] = 0;
}
