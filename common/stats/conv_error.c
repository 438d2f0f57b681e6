/* The reference-free error estimate (convergence.h, mf_conv_error and
 * mf_conv_pass_error): per pixel the variance of the merged image from
 * the groups' spread, over a denominator from a window of neighbours. */
#include <math.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>

#include "base/fanout.h"
#include "stats/convergence.h"

static double lum(const double *d)
{
    return mf_conv_luminance(d);
}

/* Summed-area table of v (width x height) into t ((width + 1) x
 * (height + 1), a zero first row and column). */
static void integrate(const double *v, int width, int height, double *t)
{
    size_t w1 = (size_t)width + 1;
    memset(t, 0, w1 * sizeof(double));
    for (int y = 0; y < height; y++) {
        double row = 0.0;
        double *out = t + (size_t)(y + 1) * w1, *above = t + (size_t)y * w1;
        out[0] = 0.0;
        for (int x = 0; x < width; x++) {
            row += v[(size_t)y * width + (size_t)x];
            out[x + 1] = above[x + 1] + row;
        }
    }
}

static double window_sum(const double *t, int width, int x0, int y0, int x1, int y1)
{
    size_t w1 = (size_t)width + 1;
    return t[(size_t)y1 * w1 + (size_t)x1] - t[(size_t)y0 * w1 + (size_t)x1] -
           t[(size_t)y1 * w1 + (size_t)x0] + t[(size_t)y0 * w1 + (size_t)x0];
}

/* The largest single term's part of a sum of terms: 0 for an empty or
 * zero sum, 1 when the largest is infinite (it holds all of it). */
static double share_of(double top, double sum)
{
    if (isinf(top))
        return 1.0;
    return sum > 0.0 && isfinite(sum) ? top / sum : 0.0;
}

/* D for pixel (x, y) whose own value is not known well enough: the mean
 * of the smallest square window around it that is (tl and tv are the
 * summed-area tables of l and var). */
static double window_mean(const double *tl, const double *tv, int width, int height, int x, int y)
{
    const double tau2 = MF_CONV_DENOM_REL_SE * MF_CONV_DENOM_REL_SE;
    double d = 0.0;
    for (int r = 1; r <= 16; r *= 2) {
        int x0 = x - r < 0 ? 0 : x - r, y0 = y - r < 0 ? 0 : y - r;
        int x1 = x + r + 1 > width ? width : x + r + 1;
        int y1 = y + r + 1 > height ? height : y + r + 1;
        double n = (double)(x1 - x0) * (double)(y1 - y0);
        d = window_sum(tl, width, x0, y0, x1, y1) / n;
        /* The window mean's variance: its pixels' errors are independent
         * (each splat lands in one pixel). */
        double v = window_sum(tv, width, x0, y0, x1, y1) / (n * n);
        if (v <= tau2 * d * d)
            break;
    }
    return d;
}

/* D^2 from the look at pixel p where it knows the pixel to
 * MF_CONV_LOOK_REL_SE (its mean squared less its variance), else -1. */
static double look_d2(const struct mf_conv_look *look, size_t p)
{
    if (look == NULL || look->mean == NULL || look->var == NULL)
        return -1.0;
    if (!mf_conv_look_knows(look->mean[p], look->var[p]))
        return -1.0;
    double m = (double)look->mean[p], v = (double)look->var[p];
    return m * m - v;
}

int mf_conv_look_knows(float mean, float var)
{
    double m = (double)mean, v = (double)var;
    return m > 0.0 && v <= MF_CONV_LOOK_REL_SE * MF_CONV_LOOK_REL_SE * m * m;
}

/* The final pixel's squared error as the look sees it, where look_d2
 * knows the pixel: (L - m)^2 - var(m), L the image's luminance and m the
 * look's independent mean, unbiased for E[(L - I)^2] whatever the groups'
 * spread says (groups that do not mix, or fireflies none of them holds,
 * leave that spread short). */
static double look_error2(const struct mf_conv_look *look, size_t p, double lum)
{
    double dm = lum - (double)look->mean[p];
    return dm * dm - (double)look->var[p];
}

/* Keeps look->pixels the look->want largest terms seen (terms alongside),
 * largest first. */
static void keep_largest(struct mf_conv_look *look, double *terms, double term, size_t p)
{
    int n = look->found;
    if (n == look->want && !(term > terms[n - 1]))
        return;
    int i = n < look->want ? n++ : n - 1;
    for (; i > 0 && terms[i - 1] < term; i--) {
        terms[i] = terms[i - 1];
        look->pixels[i] = look->pixels[i - 1];
    }
    terms[i] = term;
    look->pixels[i] = (uint32_t)p;
    look->found = n;
}

/* The mean over pixels of var[p] / (D^2 + 0.01), D as mf_conv_error says
 * (the pixel's own value throughout when the tables cannot be allocated);
 * look (may be NULL) gives its pixels' D where the own value is too
 * noisy, and with collect receives the largest pixel's part of the
 * estimate and the pixels whose D still came from a window. */
static double relmse_with_windows(const double *l, const double *var, int width, int height,
                                  struct mf_conv_look *look, int collect)
{
    size_t pixels = (size_t)width * (size_t)height, cells = ((size_t)width + 1) * (height + 1);
    double *tl = malloc(cells * sizeof(double)), *tv = malloc(cells * sizeof(double));
    int windows = tl != NULL && tv != NULL;
    if (windows) {
        integrate(l, width, height, tl);
        integrate(var, width, height, tv);
    }
    const double tau2 = MF_CONV_DENOM_REL_SE * MF_CONV_DENOM_REL_SE;
    double rel = 0.0, most = 0.0, terms[MF_CONV_LOOK_MAX];
    int name = collect && look && look->want > 0;
    if (name) {
        look->want = look->want < MF_CONV_LOOK_MAX ? look->want : MF_CONV_LOOK_MAX;
        look->found = 0;
    }
    for (int y = 0; y < height; y++)
        for (int x = 0; x < width; x++) {
            size_t p = (size_t)y * width + (size_t)x;
            double d2 = l[p] * l[p], num = var[p];
            int from_window = 0;
            if (windows && var[p] > tau2 * d2) {
                d2 = look_d2(look, p);
                if (d2 >= 0.0) {
                    num = fmax(num, look_error2(look, p, l[p]));
                } else {
                    double d = window_mean(tl, tv, width, height, x, y);
                    d2 = d * d;
                    from_window = 1;
                }
            }
            double term = num / (d2 + 0.01);
            rel += term;
            most = fmax(most, term);
            if (name && from_window)
                keep_largest(look, terms, term, p);
        }
    free(tl);
    free(tv);
    if (collect && look)
        look->top_share = share_of(most, rel);
    return rel / (double)pixels;
}

/* The separate pass's variance of pixel p's luminance; 0 where unknown. */
static double pass_var(const float *direct_var, size_t p)
{
    return direct_var ? (double)direct_var[p] : 0.0;
}

/* A pixel's whole standard error per channel, as the EXR's stderr layer
 * holds it: the groups' spread (sev), the shared scale's error (rel2 times
 * the chains' value squared, img) and the separate pass's variance.
 * The pass's variance is known in luminance only (v); each channel takes
 * it in proportion to the square of its share of the pass's colour
 * (d_k / lum(d)), exact where the pass's noise is a multiple of one
 * colour (an emitter, direct light on one surface), and v itself where
 * the pass is black. */
static void pixel_se(const double *sev, const double *img, double rel2, const float *direct,
                     double v, float *out)
{
    double d[3] = {0, 0, 0};
    if (direct)
        for (int k = 0; k < 3; k++)
            d[k] = (double)direct[k];
    double ld = lum(d);
    for (int k = 0; k < 3; k++) {
        double share = ld > 0.0 ? d[k] / ld : 1.0;
        double var = sev[k] * sev[k] + rel2 * img[k] * img[k] + v * share * share;
        out[k] = (float)sqrt(var);
    }
}

/* The jackknife standard error over groups of the relMSE estimate: the
 * whole estimate (denominators included: their noise is part of the
 * estimate's) without group g, for every g. film, factor and mutations are
 * the used groups'; direct and direct_var may be NULL. The pass's variance
 * is the same in every replicate: its own noise (from 8 batches) is not in
 * this standard error, nor is the look's (look may be NULL: its means
 * and variances only are read). NAN without memory. */
static double jackknife_se(const double *const *film, const double *factor, const uint64_t *n,
                           int used, int width, int height, double scale, const float *direct,
                           const float *direct_var, const float *scale_rel2,
                           struct mf_conv_look *look)
{
    size_t pixels = (size_t)width * (size_t)height;
    double *s1 = malloc(5 * pixels * sizeof(double)), *est = malloc((size_t)used * sizeof(double));
    if (s1 == NULL || est == NULL) {
        free(s1);
        free(est);
        return NAN;
    }
    /* Per pixel: the sum and the sum of squares of the groups' luminances,
     * the raw merged luminance sum, and the separate pass's luminance. */
    double *s2 = s1 + pixels, *raw = s2 + pixels, *l = raw + pixels, *var = l + pixels;
    uint64_t total = 0;
    for (int g = 0; g < used; g++)
        total += n[g];
    for (size_t p = 0; p < pixels; p++) {
        s1[p] = s2[p] = raw[p] = 0.0;
        for (int g = 0; g < used; g++) {
            double r = lum(film[g] + 3 * p), v = factor[g] * r;
            s1[p] += v;
            s2[p] += v * v;
            raw[p] += r;
        }
    }
    double m = used - 1.0;
    for (int g = 0; g < used; g++) {
        double merged_factor = scale / (double)(total - n[g]);
        for (size_t p = 0; p < pixels; p++) {
            double r = lum(film[g] + 3 * p), v = factor[g] * r;
            double a = s1[p] - v, b = s2[p] - v * v;
            var[p] = fmax(b - a * a / m, 0.0) / (m - 1.0) / m + pass_var(direct_var, p);
            l[p] = merged_factor * (raw[p] - r);
            if (scale_rel2)
                var[p] += (double)scale_rel2[p] * l[p] * l[p];
            if (direct) {
                double d[3] = {direct[3 * p], direct[3 * p + 1], direct[3 * p + 2]};
                l[p] += lum(d);
            }
        }
        est[g] = relmse_with_windows(l, var, width, height, look, 0);
    }
    double mean = 0.0, ss = 0.0;
    for (int g = 0; g < used; g++)
        mean += est[g] / used;
    for (int g = 0; g < used; g++)
        ss += (est[g] - mean) * (est[g] - mean);
    free(s1);
    free(est);
    return sqrt(ss * m / used);
}

/* One pass over the pixels' groups: what every pixel's term needs. */
struct pixel_pass {
    const double *const *film;
    const double *factor;
    int used;
    double merged_factor;
    const float *direct, *direct_var, *scale_rel2;
    float *image, *se;
    double *l, *var; /* out: the final image's luminance and its variance */
    size_t pixels;
    atomic_size_t next;
};

/* Pixel p's luminance (of the final image) into *lum_out and its
 * variance into *var_out; its image and standard error when asked.
 * Inlined into both loops: as a call per pixel the pass took 1.17 times
 * as long (bench_stats, 1024x1024). */
static inline __attribute__((always_inline)) void pixel_term(const struct pixel_pass *pp, size_t p,
                                                             double *lum_out, double *var_out)
{
    const double *const *film = pp->film;
    const double *factor = pp->factor;
    const float *direct = pp->direct, *direct_var = pp->direct_var, *scale_rel2 = pp->scale_rel2;
    float *image = pp->image, *se = pp->se;
    int used = pp->used;
    double merged_factor = pp->merged_factor;
    /* Groups without mutations add nothing to the merged sums. The
     * sums are named scalars, not arrays indexed by channel: as arrays
     * the compiler kept them in memory, a store and a load per group
     * and channel (the loop took 2.4 times as long). The arithmetic
     * and its order are the same. */
    double s0 = 0, s1 = 0, s2 = 0, q0 = 0, q1 = 0, q2 = 0, m0 = 0, m1 = 0, m2 = 0;
    double lsum = 0.0, lsum2 = 0.0;
    for (int g = 0; g < used; g++) {
        const double *d = film[g] + 3 * p;
        double f = factor[g], v[3] = {f * d[0], f * d[1], f * d[2]};
        m0 += d[0];
        m1 += d[1];
        m2 += d[2];
        s0 += v[0];
        s1 += v[1];
        s2 += v[2];
        q0 += v[0] * v[0];
        q1 += v[1] * v[1];
        q2 += v[2] * v[2];
        double lv = lum(v);
        lsum += lv;
        lsum2 += lv * lv;
    }
    double sum[3] = {s0, s1, s2}, sum2[3] = {q0, q1, q2}, merged[3] = {m0, m1, m2};
    double sev[3], img[3];
    for (int k = 0; k < 3; k++) {
        img[k] = merged_factor * merged[k];
        if (used > 1) {
            double mean = sum[k] / used;
            double var_k = fmax(sum2[k] - used * mean * mean, 0.0) / (used - 1);
            sev[k] = sqrt(var_k / used);
        } else {
            sev[k] = HUGE_VAL;
        }
        if (image)
            image[3 * p + k] = (float)img[k];
    }
    if (se)
        pixel_se(sev, img, scale_rel2 ? (double)scale_rel2[p] : 0.0, direct ? direct + 3 * p : NULL,
                 pass_var(direct_var, p), se + 3 * p);
    /* The variance of the luminance's mean over groups (not the
     * luminance of the channels' standard errors, which adds them as if
     * the channels' errors were one). */
    double lmean = lsum / (used > 0 ? used : 1);
    double lvar = used > 1 ? fmax(lsum2 - used * lmean * lmean, 0.0) / (used - 1) / used : HUGE_VAL;
    if (scale_rel2)
        lvar += (double)scale_rel2[p] * lum(img) * lum(img);
    /* The relative error is of the final image: the separate pass's
     * part is in the denominator, and its own variance (independent of
     * the chains') in the numerator. Where the pass carries most of a
     * pixel (a sky seen through a window) its error is most of the
     * pixel's. */
    if (direct)
        for (int k = 0; k < 3; k++)
            img[k] += (double)direct[3 * p + k];
    lvar += pass_var(direct_var, p);
    *lum_out = lum(img);
    *var_out = lvar;
}

/* Pixels in blocks drawn from a shared counter: a film of megapixels over
 * the threads that would otherwise wait for the statistics. */
#define PIXEL_BLOCK 16384

static void *on_pixel_blocks(void *arg)
{
    struct pixel_pass *pp = *(struct pixel_pass **)arg;
    for (;;) {
        size_t b = atomic_fetch_add(&pp->next, PIXEL_BLOCK);
        if (b >= pp->pixels)
            break;
        size_t e = b + PIXEL_BLOCK < pp->pixels ? b + PIXEL_BLOCK : pp->pixels;
        for (size_t p = b; p < e; p++)
            pixel_term(pp, p, &pp->l[p], &pp->var[p]);
    }
    return NULL;
}

double mf_conv_error(const double *const *films, const uint64_t *mutations, int groups, int width,
                     int height, double scale, const float *direct, const float *direct_var,
                     const float *scale_rel2, float *image, float *se, double *jack_se,
                     struct mf_conv_look *look)
{
    return mf_conv_error_threads(films, mutations, groups, width, height, scale, direct, direct_var,
                                 scale_rel2, image, se, jack_se, look, 1);
}

double mf_conv_error_threads(const double *const *films, const uint64_t *mutations, int groups,
                             int width, int height, double scale, const float *direct,
                             const float *direct_var, const float *scale_rel2, float *image,
                             float *se, double *jack_se, struct mf_conv_look *look, int threads)
{
    size_t pixels = (size_t)width * (size_t)height;
    uint64_t total = 0;
    int used = 0;
    double factor[256]; /* scale / n_g: no division per pixel */
    const double *film[256];
    for (int g = 0; g < groups && g < 256; g++) {
        total += mutations[g];
        if (mutations[g] > 0) {
            factor[used] = scale / (double)mutations[g];
            film[used++] = films[g];
        }
    }
    if (look) {
        look->top_share = 0.0;
        look->found = 0;
    }
    if (total == 0)
        return HUGE_VAL;
    double *l = malloc(2 * pixels * sizeof(double)), *var = l ? l + pixels : NULL;
    struct pixel_pass pp = {.film = film,
                            .factor = factor,
                            .used = used,
                            .merged_factor = scale / (double)total,
                            .direct = direct,
                            .direct_var = direct_var,
                            .scale_rel2 = scale_rel2,
                            .image = image,
                            .se = se,
                            .l = l,
                            .var = var,
                            .pixels = pixels};
    atomic_init(&pp.next, 0);
    double rel = 0.0, most = 0.0;
    if (l) {
        struct pixel_pass *arg[MF_FANOUT_MAX];
        int n = threads < 1 ? 1 : threads > MF_FANOUT_MAX ? MF_FANOUT_MAX : threads;
        if ((size_t)n * PIXEL_BLOCK > pixels)
            n = (int)((pixels + PIXEL_BLOCK - 1) / PIXEL_BLOCK);
        for (int t = 0; t < n; t++)
            arg[t] = &pp;
        mf_fan_out(n, on_pixel_blocks, arg, sizeof(arg[0]));
    } else {
        /* Without memory for the windows: every denominator the pixel's own. */
        for (size_t p = 0; p < pixels; p++) {
            double lp, vp;
            pixel_term(&pp, p, &lp, &vp);
            double term = vp / (lp * lp + 0.01);
            rel += term;
            most = fmax(most, term);
        }
    }
    if (jack_se)
        *jack_se = NAN;
    if (l == NULL) {
        if (look)
            look->top_share = share_of(most, rel);
        return rel / (double)pixels;
    }
    rel = relmse_with_windows(l, var, width, height, look, 1);
    free(l);
    if (jack_se && used >= 3) {
        uint64_t n[256];
        for (int g = 0, u = 0; g < groups && g < 256; g++)
            if (mutations[g] > 0)
                n[u++] = mutations[g];
        *jack_se = jackknife_se(film, factor, n, used, width, height, scale, direct, direct_var,
                                scale_rel2, look);
    }
    return rel;
}

double mf_conv_pass_error(const float *direct, const float *direct_var, int width, int height)
{
    size_t pixels = (size_t)width * (size_t)height;
    if (direct == NULL || direct_var == NULL)
        return 0.0;
    double *l = malloc(2 * pixels * sizeof(double)), *var = l ? l + pixels : NULL, rel = 0.0;
    for (size_t p = 0; p < pixels; p++) {
        double d[3] = {direct[3 * p], direct[3 * p + 1], direct[3 * p + 2]};
        if (l) {
            l[p] = lum(d);
            var[p] = direct_var[p];
        } else {
            rel += (double)direct_var[p] / (lum(d) * lum(d) + 0.01);
        }
    }
    if (l == NULL)
        return rel / (double)pixels;
    rel = relmse_with_windows(l, var, width, height, NULL, 0);
    free(l);
    return rel;
}
