#include "render/sobol.h"

uint32_t mf_sobol_u32(uint32_t i, int dim)
{
    return mf_sobol_reverse_bits(mf_sobol_reversed(i, dim));
}

uint32_t mf_sobol_owen(uint32_t x, uint32_t seed)
{
    return mf_sobol_owen_reversed(mf_sobol_reverse_bits(x), seed);
}

float mf_sobol_sample(uint32_t i, int dim, uint32_t seed)
{
    uint32_t v = mf_sobol_owen_reversed(mf_sobol_reversed(i, dim), seed);
    /* 24 bits: the largest float below 1 is 1 - 2^-24. */
    return (float)(v >> 8) * 0x1p-24f;
}
