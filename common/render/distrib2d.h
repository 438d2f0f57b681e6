/* A piecewise-constant density on the unit square: a grid of cells with
 * non-negative weights, sampled through the marginal distribution of rows
 * and each row's conditional distribution of columns. Pure; an initialized
 * distribution is read-only and may be shared by any number of threads.
 *
 * Cell (x, y) covers [x/width, (x+1)/width) x [y/height, (y+1)/height);
 * row 0 is y = 0 (an image's top row when the weights are its pixels). */
#ifndef MF_RENDER_DISTRIB2D_H
#define MF_RENDER_DISTRIB2D_H

struct mf_distrib2d {
    int width, height;
    float *cdf;      /* height rows of width + 1: each row's CDF over its columns */
    float *marginal; /* height + 1: the CDF over rows */
    float *density;  /* width * height: each cell's density on the unit square */
};

/* Copies what it needs from weights (width * height, row by row). Fails with
 * MF_EINVAL for a size below 1, a negative or non-finite weight, or weights
 * that are all zero; MF_ENOMEM. */
int mf_distrib2d_init(struct mf_distrib2d *d, const float *weights, int width, int height);
void mf_distrib2d_close(struct mf_distrib2d *d);

/* A point (x, y) in [0, 1)^2 with density *pdf. Continuous in (u1, u2)
 * within a cell: u2 picks the row, u1 the column, and each is stretched
 * over its cell, so a small change of a number moves the point a little. */
void mf_distrib2d_sample(const struct mf_distrib2d *d, float u1, float u2, float *x, float *y,
                         float *pdf);

/* The density at (x, y) (0 outside the unit square). */
float mf_distrib2d_pdf(const struct mf_distrib2d *d, float x, float y);

#endif
