/* Renders a whole image with PT or BDPT on a pool of threads: the
 * stratified reference estimators behind `metrofarm render --algo pt|bdpt`.
 *
 * Every sample is keyed by (seed, pixel, sample index), so an image does not
 * depend on which thread rendered which pixel (up to the order in which
 * thread films are summed). */
#ifndef MF_RENDER_RUNNER_H
#define MF_RENDER_RUNNER_H

#include <stdint.h>

#include "render/bdpt.h"

enum mf_algo { MF_ALGO_PT, MF_ALGO_BDPT };

/* Where a pixel's samples take their numbers from (render/sampler.h):
 * Owen-scrambled Sobol pairs, stratified over the pixel's samples, or
 * independent numbers (for tests that need independent samples). */
enum mf_sampler_kind { MF_SAMPLER_SOBOL, MF_SAMPLER_INDEPENDENT };

struct mf_runner_options {
    enum mf_algo algo;
    enum mf_sampler_kind sampler;
    int spp;
    int threads; /* 0: one per core */
    uint64_t seed;
    int max_depth; /* < 0: the scene's */
    int min_depth; /* leave out shorter paths */
    int rr_depth;  /* < 0: the scene's */
    enum mf_mis mis;
    int only_s, only_t; /* BDPT: a single strategy (both >= 0) */
    int profile;        /* time Embree calls */
    /* Optional: samples per pixel, row-major (0 leaves a pixel out); spp is
     * then ignored. With the independent sampler the first k*k samples of a
     * pixel (k = floor(sqrt(n))) are stratified on a k x k grid, the rest
     * uniform; the Sobol sampler stratifies all n. Either way every pixel's
     * sum / n stays an unbiased estimate of its mean. */
    const uint32_t *pixel_spp;
    /* Leave out the paths the caustic pass owns (render/caustic.h), for an
     * image that the pass's is added to. */
    int caustic_pass;
    int keep_all; /* evaluate BDPT strategies this scene zeroes (s = 0 without area lights) */
    /* Called from the calling thread about 10 times a second. May be NULL. */
    void (*progress)(void *user, double fraction);
    void *user;
};

struct mf_runner_result {
    double seconds;
    uint64_t samples;
    uint64_t rays;
    uint64_t nonfinite;
    uint64_t embree_ticks, thread_ticks; /* with profile */
};

/* The defaults: PT, the Sobol sampler, 16 spp, all cores, power heuristic,
 * scene depths. */
void mf_runner_options_init(struct mf_runner_options *opt);

/* Adds every sample's contribution to film (which must match the camera's
 * resolution); pixel values are film sums / spp. Returns 0 or a negative
 * code. */
int mf_runner_render(const struct mf_scene *scene, const struct mf_bvh *bvh,
                     const struct mf_runner_options *opt, struct mf_film *film,
                     struct mf_runner_result *result);

/* Number of online cores (at least 1). */
int mf_runner_cpu_count(void);

#endif
