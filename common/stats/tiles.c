#include "stats/tiles.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"

int mf_tiles_init(struct mf_tiles *t, int width, int height, int tile)
{
    memset(t, 0, sizeof(*t));
    if (width <= 0 || height <= 0 || tile <= 0)
        return MF_EINVAL;
    t->width = width;
    t->height = height;
    t->tile = tile;
    t->tiles_x = (width + tile - 1) / tile;
    t->tiles_y = (height + tile - 1) / tile;
    t->count = t->tiles_x * t->tiles_y;
    size_t n = (size_t)t->count;
    t->mean = calloc(n, sizeof(double));
    t->se = calloc(n, sizeof(double));
    t->sum2 = calloc(n, sizeof(double));
    t->cur = calloc(n, sizeof(double));
    if (!t->mean || !t->se || !t->sum2 || !t->cur) {
        mf_tiles_close(t);
        return MF_ENOMEM;
    }
    return 0;
}

void mf_tiles_add(struct mf_tiles *t, const double *lum)
{
    for (int i = 0; i < t->count; i++)
        t->cur[i] = 0.0;
    double img = 0.0;
    for (int y = 0; y < t->height; y++)
        for (int x = 0; x < t->width; x++) {
            double l = lum[(size_t)y * t->width + x];
            t->cur[(y / t->tile) * t->tiles_x + x / t->tile] += l;
            img += l;
        }
    img /= (double)t->width * t->height;
    t->img += img;
    t->img2 += img * img;
    for (int i = 0; i < t->count; i++) {
        double v = t->cur[i] / ((double)t->tile * t->tile);
        t->mean[i] += v;
        t->sum2[i] += v * v;
    }
    t->batches++;
}

/* The unbiased variance of the mean from a sum and a sum of squares. */
static double se_of_mean(double sum, double sum2, int n, double *mean)
{
    *mean = sum / n;
    if (n < 2)
        return 0.0;
    double var = (sum2 / n - *mean * *mean) * n / (n - 1);
    return sqrt(fmax(var, 0.0) / n);
}

void mf_tiles_finish(struct mf_tiles *t)
{
    int n = t->batches > 0 ? t->batches : 1;
    for (int i = 0; i < t->count; i++)
        t->se[i] = se_of_mean(t->mean[i], t->sum2[i], n, &t->mean[i]);
    t->image_se = se_of_mean(t->img, t->img2, n, &t->image_mean);
    free(t->sum2);
    free(t->cur);
    t->sum2 = t->cur = NULL;
}

void mf_tiles_close(struct mf_tiles *t)
{
    free(t->mean);
    free(t->se);
    free(t->sum2);
    free(t->cur);
    memset(t, 0, sizeof(*t));
}

double mf_tiles_normal_quantile(double alpha)
{
    /* Bisection on the complementary error function: exact enough for
     * critical values, and with no table to get wrong. */
    double lo = 0.0, hi = 40.0;
    for (int i = 0; i < 200; i++) {
        double mid = 0.5 * (lo + hi);
        if (0.5 * erfc(mid / sqrt(2.0)) > alpha)
            lo = mid;
        else
            hi = mid;
    }
    return 0.5 * (lo + hi);
}

double mf_tiles_bonferroni(double alpha, int tests, double dof)
{
    double z = mf_tiles_normal_quantile(alpha / (2.0 * tests));
    /* Cornish-Fisher expansion of the Student-t quantile. */
    double z3 = z * z * z, z5 = z3 * z * z;
    return z + (z3 + z) / (4.0 * dof) + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * dof * dof);
}

double mf_tiles_chi2_quantile(double alpha, double k)
{
    double z = mf_tiles_normal_quantile(alpha);
    double a = 2.0 / (9.0 * k);
    double c = 1.0 - a + z * sqrt(a);
    return k * c * c * c;
}

void mf_tiles_compare(const struct mf_tiles *a, const struct mf_tiles *b, double alpha,
                      struct mf_tiles_verdict *out)
{
    double dof = (double)(a->batches - 1) + (double)(b->batches - 1);
    memset(out, 0, sizeof(*out));
    out->bound = mf_tiles_bonferroni(alpha, a->count, dof);
    for (int i = 0; i < a->count; i++) {
        double s = sqrt(a->se[i] * a->se[i] + b->se[i] * b->se[i]);
        if (s == 0.0) {
            /* Noise-free on both sides (say, a constant environment seen
             * directly): equal up to the rounding of float images. */
            if (fabs(a->mean[i] - b->mean[i]) > 1e-5 * fmax(fabs(a->mean[i]), fabs(b->mean[i]))) {
                out->worst_tile = i;
                out->worst_z = a->mean[i] > b->mean[i] ? INFINITY : -INFINITY;
                return;
            }
            continue;
        }
        double z = (a->mean[i] - b->mean[i]) / s;
        out->chi2 += z * z;
        out->used++;
        if (fabs(z) > fabs(out->worst_z)) {
            out->worst_z = z;
            out->worst_tile = i;
        }
    }
    if (out->used == 0) {
        out->agree = 1; /* every tile matched exactly */
        return;
    }
    /* z^2 of a t statistic has mean dof / (dof - 2). */
    out->chi2_bound = mf_tiles_chi2_quantile(alpha, out->used) * dof / (dof - 2.0);
    out->agree = fabs(out->worst_z) < out->bound && out->chi2 < out->chi2_bound;
}
