/* Bidirectional path tracing (Veach 1997; the structure follows pbrt's):
 * a camera subpath and a light subpath, connected by every strategy (s, t)
 * (s light vertices, t camera vertices), including s = 0 (the camera
 * subpath hits an emitter) and t = 1 (a light subpath vertex connects to
 * the pinhole and splats into whatever pixel it projects to).
 *
 * Multiple importance sampling weights are computed from ratios of
 * neighbouring strategies' densities (never from products of all a path's
 * densities), so long paths neither overflow nor underflow; vertices on
 * delta BSDFs and delta lights are handled as in Veach's thesis.
 *
 * Random numbers come from a mf_sampler: the camera subpath from
 * MF_STREAM_CAMERA, the light subpath from MF_STREAM_LIGHT, and the light
 * choices of s = 1 connections from MF_STREAM_CONNECT, each a fixed number
 * per vertex. */
#ifndef MF_RENDER_BDPT_H
#define MF_RENDER_BDPT_H

#include "render/film.h"
#include "render/pt.h"

enum mf_mis { MF_MIS_POWER, MF_MIS_BALANCE, MF_MIS_NONE };

struct mf_bdpt_options {
    int max_depth;
    int min_depth; /* strategies for shorter paths are left out (0: none) */
    int rr_depth;
    enum mf_mis mis; /* MF_MIS_NONE: every strategy gets weight 1 */
    /* When both are >= 0, only strategy (only_s, only_t) contributes. */
    int only_s, only_t;
    /* The scene has no area light: strategies with s = 0 (a camera path
     * ending on an emitter) are exactly zero and are not evaluated. */
    int skip_s0;
    /* The caustic pass (render/caustic.h) carries the paths it owns: every
     * strategy gives them zero. */
    int caustic_pass;
};

/* Per-thread scratch space for one options set. */
struct mf_bdpt;

int mf_bdpt_create(struct mf_bdpt **out, const struct mf_bdpt_options *opt);
void mf_bdpt_destroy(struct mf_bdpt *b);

/* Traces one bidirectional sample whose camera ray passes through raster
 * point (rx, ry). Clears out and appends the sample's splats: the camera
 * strategies' sum at (rx, ry) and each t = 1 connection where it lands.
 * Returns 0 or MF_ENOMEM. */
int mf_bdpt_sample(struct mf_bdpt *b, struct mf_path_ctx *ctx, struct mf_sampler *sampler, float rx,
                   float ry, struct mf_splats *out);

/* Traces only what strategy (ns, nt) needs (a camera subpath of nt
 * vertices, a light subpath of ns; neither for t = 1 or s = 1, whose
 * connection samples that end itself) and appends its MIS-weighted value, if
 * non-zero, as one splat. For multiplexed MLT. Returns 0, MF_EINVAL for a
 * strategy outside the options' depth, or MF_ENOMEM. */
int mf_bdpt_sample_strategy(struct mf_bdpt *b, struct mf_path_ctx *ctx, struct mf_sampler *sampler,
                            float rx, float ry, int ns, int nt, struct mf_splats *out);

/* For testing the MIS weights: traces a camera subpath through (rx, ry); if
 * it reaches an emitter (at a vertex other than the first), computes the MIS
 * weight of every strategy that could have produced that path, writes them
 * to weights[s] for s = 0 .. n-1 (0 for strategies that cannot) and
 * returns n. Returns 0 when the path hit no emitter. weights needs
 * max_depth + 2 entries. */
int mf_bdpt_path_mis_weights(struct mf_bdpt *b, struct mf_path_ctx *ctx, struct mf_sampler *sampler,
                             float rx, float ry, double *weights);

#endif
