/* Statistics helpers for render tests: repeated independent renders, tile
 * means with batch standard errors, and the critical values that keep a
 * test over many tiles from raising false alarms. The statistics are
 * common/stats/tiles.h's, which the scene benchmark shares. */
#ifndef MF_TESTS_TSTAT_H
#define MF_TESTS_TSTAT_H

#include "engine/engine.h"
#include "render/bvh.h"
#include "render/runner.h"
#include "render/scene.h"

struct tstat_tiles {
    int tiles_x, tiles_y, count;
    int batches;
    double *mean; /* per tile: mean luminance over batches */
    double *se;   /* per tile: standard error of that mean */
    double image_mean, image_se;
};

/* Renders `batches` independent images (seeds opt->seed + 1000 b) and
 * summarizes luminance per tile of tile x tile pixels. */
int tstat_render(const struct mf_scene *scene, const struct mf_bvh *bvh,
                 const struct mf_runner_options *opt, int batches, int tile,
                 struct tstat_tiles *out);
void tstat_tiles_close(struct tstat_tiles *t);

/* The same over independent MCMC jobs (seeds base->seed + r), failing the
 * test on any non-finite pixel or replay mismatch; also the mean of b*
 * over the runs and its standard error. */
void tstat_mlt(const struct mf_scene *scene, const struct mf_bvh *bvh,
               const struct mf_engine_options *base, int runs, int tile, struct tstat_tiles *out,
               double *b_mean, double *b_se);

/* Upper alpha quantile of the standard normal (alpha in (0, 0.5)). */
double tstat_normal_quantile(double alpha);
/* Two-sided Bonferroni critical value for `tests` tests at family-wise
 * false-alarm rate alpha, for z statistics whose standard errors were
 * estimated with dof degrees of freedom (a Student-t correction). */
double tstat_bonferroni(double alpha, int tests, double dof);
/* Upper alpha quantile of chi-square with k degrees of freedom
 * (Wilson-Hilferty). */
double tstat_chi2_quantile(double alpha, double k);

/* Compares two tile sets. Prints the worst tile and returns 1 when every
 * tile's |z| is below the Bonferroni bound and the chi-square sum of z^2 is
 * below its bound, both at family-wise rate alpha. */
int tstat_tiles_agree(const char *what, const struct tstat_tiles *a, const struct tstat_tiles *b,
                      double alpha);

/* Loads a scene from text and builds its BVH; fails the test on error. */
void tstat_load(const char *json, struct mf_scene **scene, struct mf_bvh **bvh);

/* Loads the demo Cornell box at res x res pixels and builds its BVH. */
void tstat_load_demo(struct mf_scene **scene, struct mf_bvh **bvh, int res);

#endif
