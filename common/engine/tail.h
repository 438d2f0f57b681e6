/* The tail pass: MMLT's deepest depth classes, when the pool's pilot
 * finds them too thin for their b to be known (engine/pool.c, tail_from),
 * rendered by path tracing with a minimum depth instead of by chains, and
 * added to the separate pass's image and per-pixel variance. */
#ifndef MF_ENGINE_TAIL_H
#define MF_ENGINE_TAIL_H

#include "engine/direct.h"
#include "engine/engine.h"

/* Independent batches; the image is their mean and the per-pixel variance
 * their spread (mf_direct_batch_variance). */
#define MF_TAIL_BATCHES MF_DIRECT_BATCHES

/* The pass's share of a time budget from the tail's part of the light
 * (its pilot's mean luminance over that plus the pool's b*): ten times
 * that part, within [MF_TAIL_MIN_SHARE, MF_TAIL_MAX_SHARE]. Deep paths
 * are path tracing's noisiest, and the pass's variance joins every pixel
 * it reaches: on ../shared/scenes/coffee at 80x100 in 16 s, a pass of
 * 1.5-4 % of the budget for a tail of about 4.5 % of the light left MMLT
 * at a true relMSE of 0.013-0.027, one of 20 % at 0.0072-0.0074. */
#define MF_TAIL_MIN_SHARE 0.02
#define MF_TAIL_MAX_SHARE 0.25
double mf_tail_share(double light_share);

/* After the pool: renders depths prep->pool.tail_depth .. setup's
 * max_depth (leaving out the caustic pass's paths when setup has it),
 * adds the image to prep->direct, its variance to direct_var and its
 * mean's error to direct_mean_se, and notes the pass in the plan. With a
 * time budget it takes mf_tail_share of it, sized by a pilot of one
 * sample a pixel (not kept); without one, opt->direct_spp samples a
 * pixel. Returns 0 or a negative MF_E* code. */
int mf_tail_pass(const struct mf_scene *scene, const struct mf_bvh *bvh,
                 const struct mf_engine_options *opt, const struct mf_mlt_setup *setup, int threads,
                 struct mf_engine_prep *prep);

#endif
