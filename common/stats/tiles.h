/* Per-tile luminance means of an image rendered in independent batches,
 * with standard errors from the spread between batches, and the test that
 * two such summaries agree: every tile's z below a Bonferroni bound and
 * the sum of z^2 below a chi-square bound, both at one family-wise
 * false-alarm rate. Pure: no I/O, no threads.
 *
 * Used by the render tests (tests/support/tstat.c) and by the scene
 * benchmark, so that both judge agreement the same way. */
#ifndef MF_STATS_TILES_H
#define MF_STATS_TILES_H

struct mf_tiles {
    int width, height, tile, tiles_x, tiles_y, count;
    int batches;
    double *mean; /* per tile: mean luminance over batches (after _finish) */
    double *se;   /* per tile: standard error of that mean (after _finish) */
    double image_mean, image_se;
    double *sum2, *cur; /* accumulation; freed by _finish */
    double img, img2;
};

/* Tiles of tile x tile pixels (the last row and column may be partial:
 * their means still divide by tile^2, as every batch does the same).
 * Returns 0, MF_EINVAL or MF_ENOMEM (and then nothing is left to close). */
int mf_tiles_init(struct mf_tiles *t, int width, int height, int tile);

/* One batch: lum holds every pixel's luminance, row-major. */
void mf_tiles_add(struct mf_tiles *t, const double *lum);

/* Turns the sums into means and standard errors; needs 2 batches or more
 * (with fewer, every standard error is 0). */
void mf_tiles_finish(struct mf_tiles *t);
void mf_tiles_close(struct mf_tiles *t);

/* Upper alpha quantile of the standard normal (alpha in (0, 0.5)). */
double mf_tiles_normal_quantile(double alpha);
/* Two-sided Bonferroni critical value for `tests` tests at family-wise
 * false-alarm rate alpha, for z statistics whose standard errors were
 * estimated with dof degrees of freedom (a Student-t correction). */
double mf_tiles_bonferroni(double alpha, int tests, double dof);
/* Two-sided tail P(|T| > |t|) of Student's t with dof degrees of freedom
 * (the normal's for an infinite or non-positive dof). */
double mf_tiles_t_tail(double t, double dof);
/* Upper alpha quantile of chi-square with k degrees of freedom
 * (Wilson-Hilferty). */
double mf_tiles_chi2_quantile(double alpha, double k);

struct mf_tiles_verdict {
    int agree;
    int used;       /* tiles with a non-zero combined standard error */
    int worst_tile; /* largest |z| (or the first tile that differs exactly) */
    double worst_z; /* signed, a minus b; infinite for an exact difference */
    double bound;   /* Bonferroni bound on |z| */
    double chi2, chi2_bound;
};

/* Compares two summaries of the same tiling (mean, se, count and batches
 * are read; both finished). Each tile's difference over its combined
 * standard error is a Student t. Its degrees of freedom, one value for
 * all tiles, are Welch-Satterthwaite's from the batch counts and the median
 * over the tiles of a's share of the variance (the smaller side's when
 * out of memory); z is the standard normal
 * value of the same tail probability, so that every |z| is held to the
 * normal Bonferroni bound and the z^2 sum to chi-square with `used`
 * degrees of freedom. Tiles are taken as independent. A tile whose
 * standard errors are both 0 must match to a relative 1e-5 (the rounding
 * of float images). */
void mf_tiles_compare(const struct mf_tiles *a, const struct mf_tiles *b, double alpha,
                      struct mf_tiles_verdict *out);

#endif
