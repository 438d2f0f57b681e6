/* One MCMC render job in one process: the direct pass for what the chains
 * should not carry, the seed pool and b*, stratified chain seeding, chain
 * groups run in rounds on a thread pool, convergence statistics after each
 * round, and the stop rule (design sections 1 and 2).
 *
 * The farm (coordinator and workers) distributes exactly these pieces. */
#ifndef MF_ENGINE_ENGINE_H
#define MF_ENGINE_ENGINE_H

#include <stddef.h>
#include <stdint.h>

#include "engine/plan.h"
#include "engine/pool.h"
#include "render/bvh.h"
#include "render/caustic.h"
#include "stats/convergence.h"

/* The caustic pass (render/caustic.h): AUTO runs it when the scene
 * analysis (render/sds.h) finds a surface seen and lit only through delta
 * surfaces. */
enum mf_caustics { MF_CAUSTICS_AUTO, MF_CAUSTICS_ON, MF_CAUSTICS_OFF };

struct mf_engine_options {
    enum mf_mlt_kind kind;
    int chains; /* M; 0: 16 per group */
    int groups; /* G >= 2 (default 16); chain k belongs to group k mod G */
    uint64_t seed;
    int threads;             /* 0: one per core */
    int max_depth, rr_depth; /* < 0: the scene's */
    enum mf_mis mis;
    struct mf_pss_options pss;
    struct mf_pool_options pool;
    /* What the chains leave out, rendered by a stratified path-traced pass:
     * emitters seen directly (default on) and, optionally, direct light. */
    int separate_emitters, separate_direct;
    int direct_spp;
    /* Stop rule: whichever comes first. At least one must be set. */
    double mutations_per_pixel;
    double time_budget;        /* seconds, the whole job */
    double target_rel_error;   /* sqrt(est. relMSE + (se(b*)/b*)^2) */
    double rhat_max;           /* with target_rel_error (default 1.01) */
    uint64_t segment;          /* mutations per chain per round; 0: about 1 s */
    int tile;                  /* convergence tile size (default 16) */
    const float *reference;    /* optional RGB reference for the trace */
    uint64_t inject_nonfinite; /* tests only: see struct mf_mlt_setup */
    int profile;               /* time the Embree calls of the chains */
    int keep_all;              /* leave nothing out (see engine/plan.h) */
    /* The caustic pass. mf_engine_setup() and mf_engine_prepare() read
     * only ON (a pass) or anything else (none): resolve AUTO first with
     * mf_engine_caustics_resolve(). */
    enum mf_caustics caustics;
    /* Set by mf_engine_caustics_resolve() with a time budget and the pass
     * on: a measured round of it (render/caustic.h), which
     * mf_engine_prepare() sizes the pass from (all zero: not measured,
     * prepare measures). caustic_left_out: AUTO left the pass out because
     * that round's camera side would take more than its share. */
    struct mf_caustic_cost caustic_cost;
    int caustic_left_out;
    void (*on_round)(void *user, const struct mf_engine_options *opt, double seconds,
                     uint64_t mutations, double rel_error, double max_rhat);
    void *user;
};

struct mf_engine_trace {
    double seconds;
    uint64_t mutations;
    double est_relmse, max_rhat, b_rel_se;
    double true_relmse, true_mse, true_smape; /* -1 without a reference */
};

enum mf_engine_stop {
    MF_STOP_MUTATIONS,
    MF_STOP_TIME,
    MF_STOP_CONVERGED,
    MF_STOP_NO_LIGHT, /* the pool found no light reaching the camera */
};

struct mf_engine_result {
    int width, height;
    float *image;      /* final RGB: chains + direct pass */
    float *stderr_rgb; /* per-pixel standard error between groups (chains part) */
    enum mf_engine_stop stop;
    struct mf_pool pool_stats; /* pool summary (weights freed) */
    int classes;               /* MMLT: one b* per depth */
    int *class_depth;
    double *class_b, *class_se, *class_ess;
    double pool_seconds, direct_seconds, chain_seconds, seconds;
    /* Of chain_seconds, the per-round statistics' (in one process the
     * render threads wait meanwhile; in a farm they run on the
     * coordinator's thread pool beside the loop). */
    double stats_seconds;
    /* The second look (engine/look.h): pixels looked at, how many of them
     * it knew well enough to give their denominators, and its seconds
     * (after chain_seconds; in a farm, on the coordinator's thread pool
     * after the last deltas; 0 for a job restored from its prep record,
     * whose coordinator holds no BVH). */
    int look_pixels, look_known;
    double look_seconds;
    /* est_relmse before the look changed any denominator (NAN when no
     * look was taken; the report writes it only when look_pixels > 0) */
    double est_relmse_unlooked;
    uint64_t direct_samples, direct_refined; /* see struct mf_engine_prep */
    /* 1 when the separate pass's per-pixel variance is not in the estimate
     * (a farm job restored from a prep record that predates it) */
    int direct_var_unknown;
    int caustic_on; /* see struct mf_engine_prep */
    struct mf_caustic_result caustic;
    struct mf_plan plan;
    uint64_t mutations;
    uint64_t small_proposed, small_accepted, large_proposed, large_accepted;
    uint64_t nonfinite;      /* chain proposals dropped */
    uint64_t film_nonfinite; /* splats dropped by the films */
    uint64_t replay_mismatches, reseeded_chains;
    uint64_t rays;                       /* traced by the chains */
    uint64_t embree_ticks, thread_ticks; /* with profile: chain threads' time */
    int chains, groups;
    /* Per group: RMS over tiles of the relative difference between the
     * group's image and the merged one; groups that agree give similar
     * values, a group stuck on a feature stands out. */
    double *group_rel_rms;
    struct mf_conv_summary conv;
    int conv_valid;
    double est_relmse, rel_error;
    double est_relmse_se; /* est_relmse's jackknife standard error over groups (final only) */
    double est_top_share; /* the largest single pixel's part of est_relmse (struct mf_stop_error) */
    double direct_share;  /* share of the image mean from the direct pass */
    /* The final image's mean luminance and its standard error: between
     * groups, with se(b*) and the separate pass's own (from its 8 batches)
     * in quadrature. */
    double image_mean, image_mean_se;
    struct mf_engine_trace *trace;
    size_t trace_count, trace_cap;
};

void mf_engine_options_init(struct mf_engine_options *opt);

/* The chains' setup the engine derives from its options and the scene. */
void mf_engine_setup(const struct mf_scene *scene, const struct mf_engine_options *opt,
                     struct mf_mlt_setup *setup);

/* Where chain k starts: a pool sample, replayable from (job seed, depth,
 * pool index) alone, and the weight that replay must reproduce. */
struct mf_engine_seed {
    uint64_t pool_index;
    int depth;
    float weight;
};

/* Everything before the chains run: the separate pass, the pool and b*,
 * and the chains' stratified starts (each checked by replay). This is what
 * the coordinator computes before it leases chains to workers. */
struct mf_engine_prep {
    int width, height, chains, groups;
    float *direct; /* the separate pass, RGB, already normalized */
    /* Per pixel, the variance of the separate pass's luminance (of the
     * mean of its 8 batches); joins the chains' in every error estimate
     * (mf_stop_measure). NULL when unknown (a checkpoint from before it
     * was kept), counted as 0. The caustic pass's noise is not in it: that
     * is caustic_relmse. */
    float *direct_var;
    struct mf_pool pool;
    /* Per pixel, the chains' relative variance from the pool's b* errors
     * (mf_pool_scale_rel2), or NULL (a record from before it was kept):
     * then se(b*) / b* joins the error as one global term. */
    float *scale_rel2;
    /* Per pixel, a second look's luminance and its variance, NAN where it
     * did not look (engine/look.h); NULL when no look was taken. */
    float *look_mean, *look_var;
    struct mf_engine_seed *seeds; /* chains entries; unset when pool.b == 0 */
    uint64_t replay_mismatches, reseeded_chains;
    double direct_seconds;
    double direct_mean_se;   /* standard error of the separate pass's mean luminance */
    uint64_t direct_samples; /* the separate pass's camera samples, pilot included */
    uint64_t direct_refined; /* pixels given extra samples where the pilot saw a spread */
    struct mf_plan plan;     /* what this scene needs, and what was left out */
    /* The caustic pass, when it ran: its image is in direct (and its
     * mean's SE in direct_mean_se); caustic_relmse (its noise plus the
     * square of its bias bound, relative to the image) joins the job's
     * error in mf_stop_measure. */
    int caustic_on;
    struct mf_caustic_result caustic;
    double caustic_relmse;
};

/* Resolves opt->caustics in place to MF_CAUSTICS_ON or _OFF for this
 * scene, and returns it: AUTO is ON when the scene analysis finds
 * specular-diffuse-specular light, unless with a time budget one round's
 * camera side (a measured round, render/caustic.h) would take more than
 * the pass's share of it (opt->caustic_left_out). With a time budget and
 * the pass on, the measurement is kept in opt->caustic_cost. */
enum mf_caustics mf_engine_caustics_resolve(const struct mf_scene *scene, const struct mf_bvh *bvh,
                                            struct mf_engine_options *opt);

/* workers[0..threads-1] are borrowed scratch spaces for setup's chains. */
int mf_engine_prepare(const struct mf_scene *scene, const struct mf_bvh *bvh,
                      const struct mf_engine_options *opt, struct mf_mlt_worker *const *workers,
                      int threads, struct mf_engine_prep *prep);
void mf_engine_prep_close(struct mf_engine_prep *prep);

/* Renders; on success the caller owns result (free with _close). */
int mf_engine_render(const struct mf_scene *scene, const struct mf_bvh *bvh,
                     const struct mf_engine_options *opt, struct mf_engine_result *result);
void mf_engine_result_close(struct mf_engine_result *result);

/* Fills res->image_mean and image_mean_se from the groups' films and the
 * separate pass's mean luminance. */
void mf_engine_image_mean(struct mf_engine_result *res, const double *const *films,
                          const uint64_t *mutations, int groups, double scale,
                          const struct mf_pool *pool, double direct_mean, double direct_mean_se);

/* The chains' part of the final image and its statistics, from the
 * groups' films (as mf_stop_measure takes them, with prep's pool and
 * separate pass): res->image and res->stderr_rgb (allocated by the caller
 * for res->width x height), est_relmse, rel_error (the job's, the caustic
 * pass's included), direct_share, image_mean and image_mean_se, and
 * group_rel_rms. prep->direct, the separate pass, is read and not added. */
void mf_engine_chain_image(struct mf_engine_result *res, const double *const *films,
                           const uint64_t *mutations, int groups, int tile,
                           const struct mf_engine_prep *prep);

/* Copies the pool's summary and per-depth b* into res. */
int mf_engine_result_set_pool(struct mf_engine_result *res, const struct mf_pool *pool);

#endif
