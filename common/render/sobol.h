/* The first two dimensions of the Sobol sequence, Owen-scrambled: a
 * (0, 2)-sequence in base 2 (every 2^m consecutive aligned points put one
 * point in each elementary interval of area 2^-m), randomised so that
 * every scramble seed gives an unbiased, independent estimator.
 *
 * Sobol's first dimension is the van der Corput sequence and his second
 * uses the primitive polynomial x + 1 with m_1 = 1 (the first row of every
 * published table of direction numbers, Joe and Kuo's included), whose
 * matrix has a closed form, so no table is needed. Samplers use these
 * pairs for each two consecutive dimensions of a path and decorrelate the
 * pairs by scrambling each with its own seed ("padding"): stratified in
 * every pair, independent between pairs. Pure functions. */
#ifndef MF_RENDER_SOBOL_H
#define MF_RENDER_SOBOL_H

#include <stdint.h>

/* Dimension 0 or 1 of point i, unscrambled, as a 32-bit fraction. */
uint32_t mf_sobol_u32(uint32_t i, int dim);

/* A nested uniform (Owen) scramble of a 32-bit fraction by the hash-based
 * permutation of Burley (2020), "Practical Hash-based Owen Scrambling":
 * each output bit depends on the seed and on the input bits above it only,
 * which is what makes it an Owen scramble. */
uint32_t mf_sobol_owen(uint32_t x, uint32_t seed);

/* The scrambled value in [0, 1). */
float mf_sobol_sample(uint32_t i, int dim, uint32_t seed);

/* Inline, for the samplers' inner loop. */

static inline uint32_t mf_sobol_reverse_bits(uint32_t x)
{
    x = (x << 16) | (x >> 16);
    x = ((x & 0x00ff00ffu) << 8) | ((x & 0xff00ff00u) >> 8);
    x = ((x & 0x0f0f0f0fu) << 4) | ((x & 0xf0f0f0f0u) >> 4);
    x = ((x & 0x33333333u) << 2) | ((x & 0xccccccccu) >> 2);
    x = ((x & 0x55555555u) << 1) | ((x & 0xaaaaaaaau) >> 1);
    return x;
}

/* mf_sobol_u32 with its bits reversed (the index itself for dimension
 * 0), the order the scramble works in. */
static inline uint32_t mf_sobol_reversed(uint32_t i, int dim)
{
    if (dim == 0)
        return i;
    /* For x + 1 with m_1 = 1, m_k = 2 m_(k-1) xor m_(k-1): read with its
     * bits reversed, the generator matrix is Pascal's triangle mod 2 (bit j
     * of column k is set iff j's bits are a subset of k's, by Lucas's
     * theorem). So bit j of the point is the parity of the index's bits at
     * the supersets of j: five steps of a superset-sum transform
     * (test_sobol checks the result against the recurrence). */
    i ^= (i >> 1) & 0x55555555u;
    i ^= (i >> 2) & 0x33333333u;
    i ^= (i >> 4) & 0x0f0f0f0fu;
    i ^= (i >> 8) & 0x00ff00ffu;
    i ^= (i >> 16) & 0x0000ffffu;
    return i;
}

/* mf_sobol_owen of the fraction whose reversed bits are r: saves the
 * reversal a point made in reversed order would otherwise be given. */
static inline uint32_t mf_sobol_owen_reversed(uint32_t r, uint32_t seed)
{
    /* In bit-reversed order a multiply or an add carries only towards
     * higher bits, i.e. from the fraction's leading bits to its trailing
     * ones: a change of one input bit can flip only the bits below it. */
    r += seed;
    r ^= r * 0x6c50b47cu;
    r ^= r * 0xb82f1e52u;
    r ^= r * 0xc7afe638u;
    r ^= r * 0x8d22f6e6u;
    return mf_sobol_reverse_bits(r);
}

#endif
