/* Unidirectional path tracing with next-event estimation, combined with
 * BSDF sampling by the power heuristic. The reference estimator. */
#ifndef MF_RENDER_PT_H
#define MF_RENDER_PT_H

#include "render/bvh.h"
#include "render/sampler.h"

/* What a path sampler needs: the scene, its BVH and this thread's counters. */
struct mf_path_ctx {
    const struct mf_scene *scene;
    const struct mf_bvh *bvh;
    struct mf_trace_stats stats;
};

struct mf_pt_options {
    int max_depth; /* paths with more scattering vertices are not counted */
    int min_depth; /* paths with fewer are not counted (0: all) */
    int rr_depth;  /* Russian roulette after this many vertices */
    /* The caustic pass (render/caustic.h) carries the paths it owns: they
     * are left out here. */
    int caustic_pass;
};

/* Radiance arriving through raster point (rx, ry). Takes its numbers from
 * the camera stream only. */
struct mf_rgb mf_pt_radiance(struct mf_path_ctx *ctx, struct mf_sampler *sampler, float rx,
                             float ry, const struct mf_pt_options *opt);

#endif
