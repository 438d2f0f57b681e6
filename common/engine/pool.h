/* The seed pool: N independent BDPT samples in primary sample space, their
 * weights C*, the shared start-up weight b* with its standard error, and
 * systematic resampling of the pool into chains (design section 1).
 *
 * For MMLT the pool has one class per path depth, each with its own b*;
 * the total b* is their sum. */
#ifndef MF_ENGINE_POOL_H
#define MF_ENGINE_POOL_H

#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

#include "render/mlt.h"

struct mf_pool_class {
    int depth; /* MMLT: the path depth; PSSMLT: 0 */
    size_t count;
    uint64_t first; /* the sample key of w[0] (after the pilot) */
    float *w;
    /* MMLT (more than one class): the pixel each sample splats into (y *
     * width + x; UINT32_MAX for none), for mf_pool_scale_rel2. */
    uint32_t *pixel;
    double b, se; /* mean weight and its standard error */
    /* Its weights' effective sample size, (sum w)^2 / sum w^2: how many
     * samples b really rests on (0 when all are zero). */
    double ess;
};

struct mf_pool {
    int classes;
    struct mf_pool_class *cls;
    double b, se;         /* total b* and se(b*) */
    double cov;           /* coefficient of variation of all weights */
    double ess;           /* (sum w)^2 / sum w^2 */
    double max_share;     /* the largest single weight's share of the sum */
    double zero_fraction; /* weights that are exactly zero */
    size_t total;         /* samples over all classes */
    size_t pilot_total;   /* pilot samples drawn to size the pool (not in b*) */
    double seconds;
    /* With opt->tail: the first depth whose class the pilot left to the
     * tail pass (engine/tail.h); that class and every deeper one hold no
     * samples and b = 0. 0: none. tail_share: those classes' part of
     * the pilot's light (a guide for the pass's time, not an estimate). */
    int tail_depth;
    double tail_share;
};

struct mf_pool_options {
    size_t size;      /* samples per class; 0: sized from a pilot */
    double rel_error; /* target se(b*) / b* for the sizing (default 0.01) */
    size_t min, max;  /* clamp of the sized total (default 4096, 4 M) */
    size_t pilot;     /* pilot samples per class (default 1024) */
    double seconds;   /* > 0: keep doubling the pool while it fits in this time */
    /* > 0: pilot and pool proper are cut to fit in about this many seconds
     * (a share of a time budget): the pilot grows from 64 per class to
     * `pilot` only while it fits in a third of it, and the planned sizes
     * are scaled down to what the rest allows, never below 16 per class. */
    double budget;
    /* MMLT: deep classes whose pool the pilot expects to rest on a few
     * effective samples may be left to a path-traced tail pass (pool.c,
     * tail_from; the caller renders it). */
    int tail;
    int threads;
    /* Optional (borrowed): once another thread sets it, the build stops
     * within about 1024 samples per thread and returns MF_ECANCELLED. */
    const atomic_int *cancel;
};

void mf_pool_options_init(struct mf_pool_options *opt);

/* workers[0..threads-1] are the threads' scratch spaces (borrowed). */
int mf_pool_build(struct mf_pool *pool, const struct mf_mlt_setup *setup,
                  struct mf_mlt_worker *const *workers, const struct mf_pool_options *opt);
void mf_pool_close(struct mf_pool *pool);

/* Each pixel's relative variance of the chains' image from the classes'
 * b* errors, which every group shares, so the spread between groups cannot
 * see it. A depth class's light is b_d times a shape the chains measure,
 * so an error d_b in b_d moves that light by d_b / b_d in every pixel it
 * reaches: rel2[p] = sum over classes of (se_d / b_d)^2 share_d(p)^2,
 * share_d the class's part of the pixel's chain light. With one class
 * (PSSMLT) that is (se / b*)^2 everywhere; with depth classes the shares
 * come from the pool's own samples, counted per square region of the
 * image big enough to hold about 256 of them on average (16 pixels at the
 * least), and a region the pool never reached takes the whole image's
 * (se(b*) / b*)^2. rel2 holds width * height entries. */
void mf_pool_scale_rel2(const struct mf_pool *pool, int width, int height, float *rel2);

/* Systematic resampling: with one uniform xi in [0, 1), slot k takes the
 * first index whose cumulative normalized weight exceeds (k + xi) / m, so
 * an index of weight w gets floor or ceil of m w / sum w slots and zero
 * weights get none. Writes m indices in increasing order; returns 0, or
 * MF_EINVAL when the weights sum to zero. */
int mf_pool_resample(const double *w, size_t n, size_t m, double xi, uint64_t *out);

#endif
