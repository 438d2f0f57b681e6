/* The second look (struct mf_conv_look in stats/convergence.h): after the
 * chains, path-traced batches aimed at the pixels whose term in the error
 * estimate is largest among those whose denominator a window of
 * neighbours had to give. Their mean and variance become those pixels'
 * denominators in the final estimate; the image is not touched. */
#ifndef MF_ENGINE_LOOK_H
#define MF_ENGINE_LOOK_H

#include "engine/direct.h"
#include "engine/engine.h"

/* Independent batches; a pixel's look is their mean and its variance
 * their spread (mf_direct_mean_variance). */
#define MF_LOOK_BATCHES MF_DIRECT_BATCHES
/* Camera samples a looked-at pixel gets in each batch: 2048 in all, 131 k
 * paths for a look at MF_CONV_LOOK_MAX pixels. */
#define MF_LOOK_SPP 256
/* The look's share of the chains' wall time: when its first batch shows
 * the whole would take longer, it keeps fewer pixels (the largest terms
 * first). */
#define MF_LOOK_SHARE 0.05

struct mf_look_result {
    int pixels;     /* looked at */
    int known;      /* of them, known to MF_CONV_LOOK_REL_SE */
    double seconds; /* the look's wall time */
    uint64_t samples;
    double est_relmse_before; /* mf_look_take: the estimate the look started from */
};

/* Looks at pixels[0..count-1] (row-major indices, largest term first;
 * as many as fit in budget seconds, at least one) with full path tracing
 * (every depth up to setup's max_depth, the separate and caustic passes'
 * paths included: the look aims at the final pixel, less the light path
 * tracing cannot reach, such as a point light's caustic) and stores the
 * results in prep->look_mean and look_var (allocated here, NAN elsewhere).
 * Returns 0 or a negative MF_E* code. */
int mf_look_render(const struct mf_scene *scene, const struct mf_bvh *bvh,
                   const struct mf_engine_options *opt, const struct mf_mlt_setup *setup,
                   int threads, const uint32_t *pixels, int count, double budget,
                   struct mf_engine_prep *prep, struct mf_look_result *out);

/* The whole second look after the chains (films, mutations, groups as
 * mf_stop_measure takes them): picks the pixels (mf_stop_window_pixels)
 * and looks at them within budget seconds. 0 with out->pixels 0 when no
 * pixel's denominator came from a window. On failure (a negative MF_E*
 * code) prep keeps no look, so the final estimate is the one before it. */
int mf_look_take(const double *const *films, const uint64_t *mutations, int groups,
                 const struct mf_scene *scene, const struct mf_bvh *bvh,
                 const struct mf_engine_options *opt, const struct mf_mlt_setup *setup, int threads,
                 double budget, struct mf_engine_prep *prep, struct mf_look_result *out);

/* The report's figures of a look taken (nothing when it looked at none). */
void mf_look_report(const struct mf_look_result *look, struct mf_engine_result *res);

#endif
