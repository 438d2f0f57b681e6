#include "render/sobol.h"

static uint32_t reverse_bits(uint32_t x)
{
    x = (x << 16) | (x >> 16);
    x = ((x & 0x00ff00ffu) << 8) | ((x & 0xff00ff00u) >> 8);
    x = ((x & 0x0f0f0f0fu) << 4) | ((x & 0xf0f0f0f0u) >> 4);
    x = ((x & 0x33333333u) << 2) | ((x & 0xccccccccu) >> 2);
    x = ((x & 0x55555555u) << 1) | ((x & 0xaaaaaaaau) >> 1);
    return x;
}

/* The second dimension's generator matrix, column k being v_(k+1) as a
 * 32-bit fraction: for x + 1 with m_1 = 1, m_k = 2 m_(k-1) xor m_(k-1)
 * and v_k = m_k / 2^k (test_sobol rebuilds it from that recurrence). */
static const uint32_t direction2[32] = {
    0x80000000u, 0xc0000000u, 0xa0000000u, 0xf0000000u, 0x88000000u, 0xcc000000u, 0xaa000000u,
    0xff000000u, 0x80800000u, 0xc0c00000u, 0xa0a00000u, 0xf0f00000u, 0x88880000u, 0xcccc0000u,
    0xaaaa0000u, 0xffff0000u, 0x80008000u, 0xc000c000u, 0xa000a000u, 0xf000f000u, 0x88008800u,
    0xcc00cc00u, 0xaa00aa00u, 0xff00ff00u, 0x80808080u, 0xc0c0c0c0u, 0xa0a0a0a0u, 0xf0f0f0f0u,
    0x88888888u, 0xccccccccu, 0xaaaaaaaau, 0xffffffffu,
};

uint32_t mf_sobol_u32(uint32_t i, int dim)
{
    if (dim == 0)
        return reverse_bits(i);
    uint32_t x = 0;
    for (int k = 0; i != 0; i >>= 1, k++)
        if (i & 1u)
            x ^= direction2[k];
    return x;
}

uint32_t mf_sobol_owen(uint32_t x, uint32_t seed)
{
    /* In bit-reversed order a multiply or an add carries only towards
     * higher bits, i.e. from the fraction's leading bits to its trailing
     * ones: a change of one input bit can flip only the bits below it. */
    x = reverse_bits(x);
    x += seed;
    x ^= x * 0x6c50b47cu;
    x ^= x * 0xb82f1e52u;
    x ^= x * 0xc7afe638u;
    x ^= x * 0x8d22f6e6u;
    return reverse_bits(x);
}

float mf_sobol_sample(uint32_t i, int dim, uint32_t seed)
{
    uint32_t v = mf_sobol_owen(mf_sobol_u32(i, dim), seed);
    /* 24 bits: the largest float below 1 is 1 - 2^-24. */
    return (float)(v >> 8) * 0x1p-24f;
}
