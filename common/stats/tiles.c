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

/* The continued fraction of the regularized incomplete beta function
 * I_x(a, b) (modified Lentz), which converges quickly for
 * x < (a + 1) / (a + b + 2). */
static double beta_fraction(double a, double b, double x)
{
    const double tiny = 1e-300;
    double c = 1.0, d = 1.0 - (a + b) * x / (a + 1.0);
    d = 1.0 / (fabs(d) < tiny ? tiny : d);
    double f = d;
    for (int m = 1; m <= 500; m++) {
        for (int odd = 0; odd < 2; odd++) {
            double num = odd ? -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))
                             : m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m));
            d = 1.0 + num * d;
            c = 1.0 + num / c;
            d = 1.0 / (fabs(d) < tiny ? tiny : d);
            c = fabs(c) < tiny ? tiny : c;
            f *= c * d;
        }
        if (fabs(c * d - 1.0) < 1e-15)
            break;
    }
    return f;
}

static double incomplete_beta(double a, double b, double x)
{
    if (x <= 0.0)
        return 0.0;
    if (x >= 1.0)
        return 1.0;
    double front = exp(a * log(x) + b * log1p(-x) + lgamma(a + b) - lgamma(a) - lgamma(b));
    if (x < (a + 1.0) / (a + b + 2.0))
        return front * beta_fraction(a, b, x) / a;
    return 1.0 - front * beta_fraction(b, a, 1.0 - x) / b;
}

double mf_tiles_t_tail(double t, double dof)
{
    if (!(dof > 0.0) || isinf(dof))
        return erfc(fabs(t) / sqrt(2.0));
    return incomplete_beta(0.5 * dof, 0.5, dof / (dof + t * t));
}

static int compare_doubles(const void *x, const void *y)
{
    double a = *(const double *)x, b = *(const double *)y;
    return (a > b) - (a < b);
}

/* The degrees of freedom of each tile's t: Welch-Satterthwaite's
 * 1 / (f^2 / (na - 1) + (1 - f)^2 / (nb - 1)) with f = va / (va + vb), the
 * share of a's variance, taken as its median over the tiles. Welch's own
 * per-tile f comes from the same variances that make that tile's t large,
 * and far out in the tail, where a family-wise test looks, it overstates
 * the degrees of freedom whenever the dominant side's variance came out
 * small by chance (simulated, 8 batches against 5 with ten times the
 * spread: twice the nominal false-alarm rate); the median over many tiles
 * is all but fixed. Without memory for the median, the smaller side's
 * degrees of freedom (conservative). A side with one batch has no
 * variance estimate, so its share is 0. */
static double tiles_dof(const struct mf_tiles *a, const struct mf_tiles *b)
{
    double da = a->batches > 1 ? a->batches - 1.0 : 0.0,
           db = b->batches > 1 ? b->batches - 1.0 : 0.0;
    if (da == 0.0 || db == 0.0)
        return da + db > 0.0 ? da + db : HUGE_VAL;
    double *share = malloc((size_t)a->count * sizeof(double));
    if (share == NULL)
        return fmin(da, db);
    int n = 0;
    for (int i = 0; i < a->count; i++) {
        double va = a->se[i] * a->se[i], vb = b->se[i] * b->se[i];
        if (va + vb > 0.0)
            share[n++] = va / (va + vb);
    }
    double f = 0.5;
    if (n > 0) {
        qsort(share, (size_t)n, sizeof(double), compare_doubles);
        f = n % 2 ? share[n / 2] : 0.5 * (share[n / 2 - 1] + share[n / 2]);
    }
    free(share);
    return 1.0 / (f * f / da + (1.0 - f) * (1.0 - f) / db);
}

/* The standard normal z with the same two-sided tail as t with dof
 * degrees of freedom, and t's sign. */
static double normal_equivalent(double t, double dof)
{
    double p = mf_tiles_t_tail(t, dof);
    double z = p > 0.0 ? mf_tiles_normal_quantile(fmin(0.5 * p, 0.5 - 1e-16)) : 40.0;
    return t < 0.0 ? -z : z;
}

void mf_tiles_compare(const struct mf_tiles *a, const struct mf_tiles *b, double alpha,
                      struct mf_tiles_verdict *out)
{
    memset(out, 0, sizeof(*out));
    out->bound = mf_tiles_normal_quantile(alpha / (2.0 * a->count));
    double dof = tiles_dof(a, b);
    for (int i = 0; i < a->count; i++) {
        double va = a->se[i] * a->se[i], vb = b->se[i] * b->se[i];
        if (va + vb == 0.0) {
            /* Noise-free on both sides (say, a constant environment seen
             * directly): equal up to the rounding of float images. */
            if (fabs(a->mean[i] - b->mean[i]) > 1e-5 * fmax(fabs(a->mean[i]), fabs(b->mean[i]))) {
                out->worst_tile = i;
                out->worst_z = a->mean[i] > b->mean[i] ? INFINITY : -INFINITY;
                return;
            }
            continue;
        }
        /* Each tile's t as the normal z of the same tail probability: a
         * standard error from few batches then weighs as the heavy-tailed
         * estimate it is, and the z^2 sum stays chi-square (a t's square
         * has infinite variance at 4 degrees of freedom or fewer, so no
         * rescaled chi-square bound on the sum of t^2 holds). */
        double t = (a->mean[i] - b->mean[i]) / sqrt(va + vb);
        double z = normal_equivalent(t, dof);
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
    out->chi2_bound = mf_tiles_chi2_quantile(alpha, out->used);
    out->agree = fabs(out->worst_z) < out->bound && out->chi2 < out->chi2_bound;
}
