/* The caustic pass: light that reaches a non-delta surface through a
 * chain of perfectly smooth (delta) surfaces and is seen through one,
 * estimated by progressive photon mapping (Hachisuka et al. 2008; the
 * probabilistic form of Knaus and Zwicker 2011: every iteration is an
 * independent photon-mapping image with its own radius, and the result is
 * their average).
 *
 * The pass owns exactly one class of paths, class C: the first non-delta
 * vertex x_k seen from the camera is reached through at least one delta
 * vertex (k >= 2), and the vertex after it towards the light, x_{k+1}, is
 * a delta scattering vertex (not the light itself). Every other estimator
 * gives those paths zero when the pass is on (mf_caustic_path_is_owned),
 * so nothing is counted twice and nothing is left out.
 *
 * Photons are traced from the lights; a photon is stored at a non-delta
 * hit whose previous vertex was a delta surface. A camera ray follows
 * delta vertices only; at its first non-delta hit (after at least one
 * delta) it gathers the photons within radius r with that hit's BSDF and
 * a constant kernel 1 / (pi r^2).
 *
 * Error: G independent groups give a between-group standard error; the
 * radius's bias is bounded per tile from the difference between the
 * estimates at r and at r / sqrt(2) made from the same photons (see
 * docs/mcmc.md). Reads a finalized scene and its BVH; runs its groups on
 * `threads` threads; the result does not depend on the thread count. */
#ifndef MF_RENDER_CAUSTIC_H
#define MF_RENDER_CAUSTIC_H

#include <stdint.h>

#include "render/bvh.h"

#define MF_CAUSTIC_ALPHA 0.7

struct mf_caustic_options {
    int max_depth, min_depth, rr_depth; /* the path depths the job counts */
    uint64_t seed;
    int groups;        /* G >= 2 independent estimates (default 8) */
    int iterations;    /* per group, at most (default 64) */
    uint64_t photons;  /* traced per iteration per group (default 100000) */
    double radius;     /* the first iteration's radius; <= 0: 2 pixel footprints */
    double alpha;      /* r_{i+1}^2 = r_i^2 (i + alpha) / (i + 1) */
    double seconds;    /* > 0: no new round (one iteration per group) after this */
    double target_rel; /* > 0: stop once noise and bias bound are both below it */
    int threads;       /* 0: one */
};

void mf_caustic_options_init(struct mf_caustic_options *opt);

/* Photons per iteration for an image of `pixels`: one per pixel, within
 * [10 000, 100 000] (many cheap iterations shrink the radius, and so the
 * bias, faster than few large ones). */
uint64_t mf_caustic_photons_for(uint64_t pixels);

struct mf_caustic_result {
    int iterations;     /* done by every group */
    uint64_t photons;   /* traced, all groups */
    uint64_t stored;    /* photons stored, all groups */
    uint64_t visible;   /* camera rays that gathered (all groups and iterations) */
    uint64_t nonfinite; /* contributions dropped */
    double radius0, radius_last;
    double seconds;       /* the whole pass: its set-up, rounds and summary */
    double mean, mean_se; /* the image's mean luminance and its between-group SE */
    /* Against the image (base + this pass): mean over pixels of SE^2 /
     * (I^2 + 0.01) from the groups, and the same of the bias bound. */
    double noise_relmse, bias_relmse;
    /* From here on, the pass's timing and the plan's: for the report of
     * the run that made them (the coordinator's prep record keeps the
     * fields above only). */
    double round_seconds;       /* a round's, the mean over the pass's rounds */
    double first_round_seconds; /* the first round's (it also touches the films first) */
    double round_cpu_seconds;   /* CPU seconds of a round, all threads, the mean */
    /* What the plan expected (engine/plan.h), set by the caller that sized
     * the pass with a time budget; 0 otherwise. */
    double planned_seconds, planned_round_seconds, planned_round_cpu_seconds, planned_setup_seconds;
    int planned_iterations;
};

/* Renders the pass into image (RGB, camera resolution, normalized: add it
 * to the other estimators' images). base, optional, is the rest of the
 * image (the relative errors are taken against base + this pass).
 * group_images, optional, receives each group's own image (G x pixels x
 * RGB) and bias, optional, each pixel's bias bound (luminance, its tile's).
 * Returns 0 or a negative code. */
int mf_caustic_render(const struct mf_scene *scene, const struct mf_bvh *bvh,
                      const struct mf_caustic_options *opt, const float *base, float *image,
                      float *group_images, float *bias, struct mf_caustic_result *res);

/* What one round of the pass (an iteration of every group) costs with
 * these options, in wall seconds on opt->threads threads at the share of
 * a core they had while it was measured: round(N) = camera + photon * N
 * for N photons per group. */
struct mf_caustic_cost {
    /* The part that does not depend on the photons: the camera rays, the
     * gather's fixed cost per visible point, the films. */
    double camera;
    /* Per photon of a group's iteration: tracing it, the grid, and the
     * gather's cost that grows with the photons' density. */
    double photon;
    /* The same in CPU seconds, all threads: what the round's work is,
     * whatever the machine's load. */
    double cpu_camera, cpu_photon;
    /* The pass's first touch of its films and visible points (paid in
     * its first round), wall seconds. */
    double setup;
    double share;           /* of a core each thread had (CPU over wall seconds), in (0, 1] */
    double cpu;             /* CPU seconds the measurement took, all threads */
    uint64_t rays, photons; /* camera rays and photons it traced, all threads */
    int threads, groups;    /* the round's (opt->threads, at most opt->groups; opt->groups) */
};

/* Measures a real, small round: each of opt->threads threads runs whole
 * iterations (camera rays, photons, grid, gather) of a group of its own
 * on a subset of the rows (about 65 536 camera rays) with all
 * opt->photons photons, and repeats them until it has used 50 ms of CPU
 * (at most 16 times); the parts are timed on the threads' CPU clocks and
 * scaled to the frame. Zero costs when the camera sees nothing to gather
 * on. Returns 0 or a negative code. */
int mf_caustic_measure(const struct mf_scene *scene, const struct mf_bvh *bvh,
                       const struct mf_caustic_options *opt, struct mf_caustic_cost *cost);

/* Whether the camera sees some non-delta surface through a delta one at
 * all (a cheap deterministic probe on a grid of camera rays): without
 * such a surface the pass has nothing to gather. */
int mf_caustic_has_target(const struct mf_scene *scene, const struct mf_bvh *bvh, int max_depth);

#endif
