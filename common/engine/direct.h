/* The separate pass: emitters seen directly (and, with separate_direct,
 * direct light), rendered by stratified path tracing before the chains
 * start and added to their image (design section 2). How it spends its
 * samples (a pilot, Neyman allocation, Russian roulette for dark pixels,
 * a share of the time budget) is written above DIRECT_BATCHES in
 * direct.c. */
#ifndef MF_ENGINE_DIRECT_H
#define MF_ENGINE_DIRECT_H

#include "engine/engine.h"

/* Fills prep->direct (RGB, normalized), direct_var (per pixel, the
 * variance of the pass's luminance, when prep has it), direct_mean_se,
 * direct_samples and direct_refined. Returns 0 or a negative MF_E* code. */
int mf_direct_pass(const struct mf_scene *scene, const struct mf_bvh *bvh,
                   const struct mf_engine_options *opt, int threads, struct mf_engine_prep *prep);

/* The luminance of a film's RGB (Rec. 709 weights), in double. */
double mf_direct_luminance(const double *rgb);

/* Independent batches of the pass proper; the image is their mean. */
#define MF_DIRECT_BATCHES 8

/* Per pixel, the variance of the mean of MF_DIRECT_BATCHES independent
 * batch values from their sums s1 and sums of squares s2: the sample
 * variance over the batches divided by their number (0 for a negative
 * difference that rounding left). var gets pixels floats. */
void mf_direct_batch_variance(const double *s1, const double *s2, size_t pixels, float *var);

/* The variance of the mean of MF_DIRECT_BATCHES batch values from their
 * sum and sum of squares (0 where rounding leaves a negative difference);
 * mf_direct_batch_variance applies it to every pixel. */
double mf_direct_mean_variance(double sum, double sum2);

#endif
