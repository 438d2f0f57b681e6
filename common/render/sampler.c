#include "render/sampler.h"

static float on_next_independent(struct mf_sampler *self, enum mf_stream stream)
{
    struct mf_independent_sampler *s = (struct mf_independent_sampler *)self;
    return mf_rng_next_float(&s->rng[stream]);
}

void mf_independent_sampler_init(struct mf_independent_sampler *s, uint64_t key)
{
    s->base.next = on_next_independent;
    for (int i = 0; i < MF_STREAM_COUNT; i++)
        mf_rng_seed(&s->rng[i], key, (uint64_t)i);
}
