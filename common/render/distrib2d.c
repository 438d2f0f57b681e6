#include "render/distrib2d.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"

void mf_distrib2d_close(struct mf_distrib2d *d)
{
    free(d->cdf);
    free(d->marginal);
    free(d->density);
    memset(d, 0, sizeof(*d));
}

/* A CDF of n + 1 entries from n weights summing to total > 0. Summed in
 * double so that a large image's small pixels keep their share; the last
 * entry is exactly 1. */
static void build_cdf(const float *w, int n, double total, float *cdf)
{
    double sum = 0.0;
    cdf[0] = 0.0f;
    for (int i = 0; i < n; i++) {
        sum += (double)w[i];
        cdf[i + 1] = (float)(sum / total);
    }
    cdf[n] = 1.0f;
}

static double row_total(const float *w, int n)
{
    double sum = 0.0;
    for (int i = 0; i < n; i++)
        sum += (double)w[i];
    return sum;
}

int mf_distrib2d_init(struct mf_distrib2d *d, const float *weights, int width, int height)
{
    memset(d, 0, sizeof(*d));
    if (width < 1 || height < 1)
        return MF_EINVAL;
    size_t n = (size_t)width * (size_t)height;
    for (size_t i = 0; i < n; i++)
        if (!(weights[i] >= 0.0f) || !isfinite(weights[i]))
            return MF_EINVAL;
    float *rows = malloc((size_t)height * sizeof(float));
    d->cdf = malloc((size_t)height * (size_t)(width + 1) * sizeof(float));
    d->marginal = malloc((size_t)(height + 1) * sizeof(float));
    d->density = malloc(n * sizeof(float));
    if (rows == NULL || d->cdf == NULL || d->marginal == NULL || d->density == NULL) {
        free(rows);
        mf_distrib2d_close(d);
        return MF_ENOMEM;
    }
    d->width = width;
    d->height = height;
    double total = 0.0;
    for (int y = 0; y < height; y++) {
        double r = row_total(weights + (size_t)y * (size_t)width, width);
        rows[y] = (float)r;
        total += r;
    }
    if (!(total > 0.0)) {
        free(rows);
        mf_distrib2d_close(d);
        return MF_EINVAL;
    }
    /* A row of zeros is never chosen; give it a uniform CDF all the same. */
    for (int y = 0; y < height; y++) {
        const float *w = weights + (size_t)y * (size_t)width;
        float *cdf = d->cdf + (size_t)y * (size_t)(width + 1);
        if (rows[y] > 0.0f) {
            build_cdf(w, width, (double)rows[y], cdf);
        } else {
            for (int x = 0; x <= width; x++)
                cdf[x] = (float)x / (float)width;
        }
    }
    build_cdf(rows, height, total, d->marginal);
    double mean = total / (double)n;
    for (size_t i = 0; i < n; i++)
        d->density[i] = (float)((double)weights[i] / mean);
    free(rows);
    return 0;
}

/* The first i in [0, n) with cdf[i + 1] > u, and u's place within it. */
static int find(const float *cdf, int n, float u, float *frac)
{
    int lo = 0, hi = n - 1;
    while (lo < hi) {
        int mid = (lo + hi) / 2;
        if (cdf[mid + 1] <= u)
            lo = mid + 1;
        else
            hi = mid;
    }
    float w = cdf[lo + 1] - cdf[lo];
    float f = w > 0.0f ? (u - cdf[lo]) / w : 0.5f;
    *frac = fminf(fmaxf(f, 0.0f), 1.0f);
    return lo;
}

/* (i + f) / n, kept below 1. */
static float cell_point(int i, float f, int n)
{
    float x = ((float)i + f) / (float)n;
    return fminf(x, nextafterf(1.0f, 0.0f));
}

void mf_distrib2d_sample(const struct mf_distrib2d *d, float u1, float u2, float *x, float *y,
                         float *pdf)
{
    float fy, fx;
    int row = find(d->marginal, d->height, u2, &fy);
    int col = find(d->cdf + (size_t)row * (size_t)(d->width + 1), d->width, u1, &fx);
    *x = cell_point(col, fx, d->width);
    *y = cell_point(row, fy, d->height);
    *pdf = d->density[(size_t)row * (size_t)d->width + (size_t)col];
}

float mf_distrib2d_pdf(const struct mf_distrib2d *d, float x, float y)
{
    if (!(x >= 0.0f && x < 1.0f && y >= 0.0f && y < 1.0f))
        return 0.0f;
    int col = (int)(x * (float)d->width), row = (int)(y * (float)d->height);
    col = col < d->width ? col : d->width - 1;
    row = row < d->height ? row : d->height - 1;
    return d->density[(size_t)row * (size_t)d->width + (size_t)col];
}
