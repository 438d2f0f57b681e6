/* Reference-free error and convergence measures for an image rendered by G
 * independent chain groups (design section 2). Pure: no I/O, no threads.
 *
 * Every group g has its own accumulated film S_g (double RGB per pixel)
 * and mutation count n_g; its image is scale * S_g / n_g, and the merged
 * image is scale * sum S_g / sum n_g. */
#ifndef MF_STATS_CONVERGENCE_H
#define MF_STATS_CONVERGENCE_H

#include <stddef.h>
#include <stdint.h>

#include "stats/rhat.h"

/* Per-tile batch-mean time series of every group, for R-hat and ESS.
 * Batches are merged pairwise when max_batches is reached, so the cost of
 * a diagnosis stays bounded however long a job runs. */
struct mf_conv {
    int groups, width, height, tile, tiles_x, tiles_y, tiles;
    int batches, max_batches;
    double *series;     /* [tile][group][batch]: tile luminance per mutation */
    uint64_t *lengths;  /* [group][batch]: mutations in the batch */
    double *prev_sum;   /* [group][tile]: tile sums at the last batch */
    uint64_t *prev_mut; /* [group] */
};

/* Rec. 709 luminance of linear RGB. */
static inline double mf_conv_luminance(const double *rgb)
{
    return 0.2126 * rgb[0] + 0.7152 * rgb[1] + 0.0722 * rgb[2];
}

/* A tile whose groups do not mix: bulk or tail R-hat above what chains
 * that do mix reach with probability MF_CONV_FLAG_ALPHA over the whole
 * image (Bonferroni over the tiles and the two R-hats, each bound from
 * mf_rhat_null_bound for the job's groups and batches), or bulk or tail
 * ESS below MF_CONV_FLAG_ESS of the draws (groups x batches; bench/rhat_null
 * measures how rarely mixing chains fall there). The stop rule's R-hat
 * target (1.01) says when an image is done; a flag says a tile's error bar
 * cannot be trusted yet, typically a small bright feature (a light seen
 * through a rare path, a caustic) that some groups have found and others
 * not. */
#define MF_CONV_FLAG_ALPHA 1e-3
#define MF_CONV_FLAG_ESS 0.1
#define MF_CONV_FLAGS_KEPT 8

struct mf_conv_flag {
    int tile, x, y, width, height; /* the tile and its pixels */
    double rhat, ess_bulk, ess_tail;
    int by_rhat, by_ess; /* which test flagged it: R-hat above the bound, ESS below its share */
};

struct mf_conv_summary {
    double max_rhat_bulk, max_rhat_tail, max_rhat;
    double min_ess_bulk, min_ess_tail;
    double median_ess_bulk;
    int worst_tile;     /* the tile with the largest R-hat */
    int worst_ess_tile; /* the tile with the smallest bulk or tail ESS */
    int batches;
    double rhat_bound; /* the flag's R-hat bound for these groups, batches and tiles */
    int flagged;       /* tiles flagged; the worst (by R-hat) kept in flags[] */
    int flags_kept;
    struct mf_conv_flag flags[MF_CONV_FLAGS_KEPT];
};

int mf_conv_init(struct mf_conv *c, int groups, int width, int height, int tile, int max_batches);
void mf_conv_close(struct mf_conv *c);

/* Closes a batch: films[g] are the groups' cumulative films (3 doubles per
 * pixel) and mutations[g] their cumulative mutation counts. A batch in
 * which some group made no mutation is skipped. */
void mf_conv_add_batch(struct mf_conv *c, const double *const *films, const uint64_t *mutations);

/* The pixel rectangle of a tile. */
void mf_conv_tile_rect(const struct mf_conv *c, int tile, int *x, int *y, int *w, int *h);

/* R-hat and ESS over all tiles, and the flagged tiles; needs at least 4 batches (returns
 * MF_EINVAL before that, leaving out untouched). */
int mf_conv_diagnose(const struct mf_conv *c, struct mf_conv_summary *out);
/* The same, and per tile: per_tile and flagged hold c->tiles entries
 * each (flagged[t] is 1 where the flag's rule fires); out, per_tile and
 * flagged may each be NULL. These
 * only read c: diagnoses of one mf_conv may run on several threads while
 * no batch is added. */
int mf_conv_diagnose_all(const struct mf_conv *c, struct mf_conv_summary *out,
                         struct mf_rhat *per_tile, unsigned char *flagged);

/* A second look at the pixels whose own value is too noisy to be the
 * error estimate's denominator, and the estimate's largest terms.
 *
 * A window of neighbours (mf_conv_error) cannot know a one-pixel feature:
 * a highlight one group's splat found reads a ninth of its true value in
 * the dark window around it, and its term eleven times the true one
 * (docs/BENCHMARKS.md, "The denominators, per pixel"). An estimate of the
 * pixel independent of the chains (engine/look.h: path-traced batches
 * aimed at those pixels) bounds it where the neighbours cannot. */
struct mf_conv_look {
    /* In, both may be NULL: per pixel, an independent estimate of the
     * final image's luminance and that estimate's variance; NAN where the
     * pixel was not looked at. Where the pixel's own value is not known
     * to MF_CONV_DENOM_REL_SE and the look's is known to
     * MF_CONV_LOOK_REL_SE, D^2 is the look's mean squared less its
     * variance (unbiased for the true square) instead of a window's,
     * and the pixel's numerator is the larger of SE^2 + V and the look's
     * own view of the squared error, (L - mean)^2 - var, L the image's
     * luminance: where the groups' spread falls short of the error (they
     * do not mix, or a firefly none of them holds), the look sees it. */
    const float *mean, *var;
    /* Out: the largest single pixel's part of the estimate (0 to 1; near
     * 1, the estimate is that pixel's term). */
    double top_share;
    /* In: how many pixels to name (at most MF_CONV_LOOK_MAX); out: the
     * pixels, largest term first, whose D came from a window and which
     * the look has not measured, found of them. */
    int want, found;
    uint32_t pixels[64];
};
#define MF_CONV_LOOK_MAX 64
#define MF_CONV_LOOK_REL_SE 0.5
/* 1 when a look's mean and variance know the pixel to MF_CONV_LOOK_REL_SE
 * (a positive mean; NAN is not known). */
int mf_conv_look_knows(float mean, float var);

/* Per-pixel standard error, written as RGB into se (may be NULL): between
 * groups, with the shared scale's error (scale_rel2) and the separate
 * pass's variance (direct_var, spread over the channels by the pass's
 * colour) added, so that it is the error of the final pixel; merged into
 * image (may be NULL); both width x height. Returns the
 * estimated relMSE of the final image (the merged chains plus direct, the
 * separate pass's RGB image, which may be NULL) in luminance: the mean over
 * pixels of (SE^2 + V) / (D^2 + 0.01), SE the standard error of the
 * pixel's luminance between groups, V the variance of the separate pass's
 * luminance there (direct_var, one float per pixel; NULL is V = 0, as for
 * a pass whose variance is unknown), and D an estimate of the final
 * image's true luminance: the pixel's own where that is known to
 * MF_CONV_DENOM_REL_SE (SE^2 + V against D^2), else the look's (struct
 * mf_conv_look) where it has one, else the mean of the smallest square
 * window around it (radius 1, 2, 4, ... 16) that is known so. The
 * pixel's own noisy value in D would bias the estimate low when few
 * mutations have landed: a pixel that one group's splat made bright has a
 * large SE and a large I^2 together (measured on the Cornell box at
 * 1024^2 with 0.07 mutations per pixel: estimate 0.034 of the true error
 * with D = I, 0.97 with the window). Returns HUGE_VAL before any mutation;
 * MF_ENOMEM is not reported: without scratch memory D = I. jack_se (may
 * be NULL) receives the estimate's own standard error, by the jackknife
 * over groups (NAN with fewer than 3 groups), the whole estimate redone
 * without each group in turn, denominators included: about as costly as
 * the estimate itself times the number of groups, so only a job's final
 * measure asks for it. scale_rel2 (may be NULL) is each pixel's relative
 * variance of the chains' part from an error of scale that every group
 * shares (the pool's b*, mf_pool_scale_rel2): the spread cannot see it, so
 * scale_rel2[p] times the chains' luminance squared joins the pixel's
 * variance. look (may be NULL) carries a second look at some pixels in
 * and the largest terms out (struct mf_conv_look). */
#define MF_CONV_DENOM_REL_SE 0.1
double mf_conv_error(const double *const *films, const uint64_t *mutations, int groups, int width,
                     int height, double scale, const float *direct, const float *direct_var,
                     const float *scale_rel2, float *image, float *se, double *jack_se,
                     struct mf_conv_look *look);
/* The same, its pass over the pixels' groups (the costly part: every
 * group film read once) spread over threads (1: the caller's alone); the
 * numbers are the same whatever threads is. */
double mf_conv_error_threads(const double *const *films, const uint64_t *mutations, int groups,
                             int width, int height, double scale, const float *direct,
                             const float *direct_var, const float *scale_rel2, float *image,
                             float *se, double *jack_se, struct mf_conv_look *look, int threads);

/* The same estimate for an image that is the separate pass alone (no
 * chain ran): the mean over pixels of V / (D^2 + 0.01), with the same
 * rule for D. 0 when direct or direct_var is NULL. */
double mf_conv_pass_error(const float *direct, const float *direct_var, int width, int height);

/* Each group's own image mean luminance (scale S_g / n_g averaged over
 * pixels) into means, and its raw luminance sum into sums (may be NULL). */
void mf_conv_group_means(const double *const *films, const uint64_t *mutations, int groups,
                         size_t pixels, double scale, double *means, double *sums);

/* Region estimates that can disagree (a whole image's mean is b* in every
 * group by construction): over an nx x ny grid of regions, each group's
 * mean luminance per region (scale S_g / n_g, as mf_conv_group_means)
 * into group_means[g * nx * ny + r], the merge's (all groups' sums over
 * all mutations) into merged[r], and the spread (sd) of the groups' means
 * into sd[r]; NaN where a region or group has nothing yet. Returns 0, or
 * MF_ENOMEM. */
int mf_conv_region_means(const double *const *films, const uint64_t *mutations, int groups,
                         int width, int height, double scale, int nx, int ny, double *group_means,
                         double *merged, double *sd);

/* The merged image's mean luminance, and in *se its standard error from
 * the spread of the groups' own means (the chains' part only: se(b*) is
 * a separate, global factor). */
double mf_conv_mean(const double *const *films, const uint64_t *mutations, int groups,
                    size_t pixels, double scale, double *se);

/* Per group, the RMS over tiles of (group image - merged image) / (|merged|
 * + 1e-3), with images scale * S / n as in mf_conv_error. Groups that agree
 * give similar values; a group stuck on a feature stands out. rms needs
 * groups entries. Returns 0 or MF_ENOMEM. */
int mf_conv_group_agreement(const double *const *films, const uint64_t *mutations, int groups,
                            int width, int height, int tile, double scale, double *rms);

/* The per-group figures above from one pass over the films: each group's
 * luminance summed per tile (tile x tile pixels, as struct mf_conv's) and
 * per region (an nx x ny grid, as mf_conv_region_means). The statistics
 * of a round read each film once for these (mf_conv_sums_update), then
 * mf_conv_add_batch_sums, mf_conv_group_agreement_sums,
 * mf_conv_group_means_sums and mf_conv_region_means_sums give what their
 * film-reading counterparts give, up to the order of the sums. */
struct mf_conv_sums {
    int groups, width, height, tile, tiles_x, tiles, nx, ny;
    double *tile_sum;     /* groups x tiles */
    double *region_sum;   /* groups x nx * ny */
    size_t *region_count; /* pixels per region */
};
int mf_conv_sums_init(struct mf_conv_sums *s, int groups, int width, int height, int tile, int nx,
                      int ny);
void mf_conv_sums_close(struct mf_conv_sums *s);
void mf_conv_sums_update(struct mf_conv_sums *s, const double *const *films);
/* s's tile size must be c's. */
void mf_conv_add_batch_sums(struct mf_conv *c, const struct mf_conv_sums *s,
                            const uint64_t *mutations);
int mf_conv_group_agreement_sums(const struct mf_conv_sums *s, const uint64_t *mutations,
                                 double scale, double *rms);
void mf_conv_group_means_sums(const struct mf_conv_sums *s, const uint64_t *mutations, double scale,
                              double *means);
void mf_conv_region_means_sums(const struct mf_conv_sums *s, const uint64_t *mutations,
                               double scale, double *group_means, double *merged, double *sd);

/* relMSE, MSE and SMAPE of an image against a reference (luminance), and
 * relMSE per colour channel (the mean over pixels and channels of
 * d^2 / (ref^2 + 0.01), as renderer comparisons often quote it). */
struct mf_conv_metrics {
    double relmse, mse, smape, relmse_rgb;
};
void mf_conv_compare(const float *image, const float *reference, size_t pixels,
                     struct mf_conv_metrics *out);

/* Which pixels a comparison against a reference keeps (keep[p] = 1): not
 * those where the reference's or the image's luminance is not finite
 * (image may be NULL), and, with above > 0, none within ring pixels (a
 * square) of a reference pixel brighter than above: directly seen
 * emitters, whose filtered edges differ between renderers. Returns the
 * number of reference pixels brighter than above. */
size_t mf_conv_mask_bright(const float *reference, const float *image, int width, int height,
                           double above, int ring, unsigned char *keep);

#endif
