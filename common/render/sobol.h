/* The first two dimensions of the Sobol sequence, Owen-scrambled: a
 * (0, 2)-sequence in base 2 (every 2^m consecutive aligned points put one
 * point in each elementary interval of area 2^-m), randomised so that
 * every scramble seed gives an unbiased, independent estimator.
 *
 * Sobol's first dimension is the van der Corput sequence and his second
 * uses the primitive polynomial x + 1 with m_1 = 1 (the first row of every
 * published table of direction numbers, Joe and Kuo's included), so no
 * table is needed. Samplers use these pairs for each two consecutive
 * dimensions of a path and decorrelate the pairs by scrambling each with
 * its own seed ("padding"): stratified in every pair, independent between
 * pairs. Pure functions. */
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

#endif
