#include "stats/rhat.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"
#include "stats/dist.h"

struct ranked {
    double v;
    int i;
};

/* Sorts r[0..n-1] by v, stably, using tmp[0..n-1]: a bottom-up merge sort
 * with the comparison inline (through qsort's callback the sorts cost more
 * than the rest of a diagnosis). For finite values the sorted values are
 * those of any sort, and tied values share one averaged rank, so the ranks
 * are qsort's. */
static void sort_ranked(struct ranked *r, struct ranked *tmp, int n)
{
    struct ranked *src = r, *dst = tmp;
    for (int width = 1; width < n; width *= 2) {
        for (int lo = 0; lo < n; lo += 2 * width) {
            int mid = n - lo > width ? lo + width : n;
            int hi = n - mid > width ? mid + width : n;
            int i = lo, j = mid, k = lo;
            while (i < mid && j < hi)
                dst[k++] = src[j].v < src[i].v ? src[j++] : src[i++];
            while (i < mid)
                dst[k++] = src[i++];
            while (j < hi)
                dst[k++] = src[j++];
        }
        struct ranked *t = src;
        src = dst;
        dst = t;
    }
    if (src != r)
        memcpy(r, src, (size_t)n * sizeof(*r));
}

/* Inverse of the standard normal CDF: Acklam's rational approximation,
 * relative error below 1.2e-9 on (0, 1), far below what ranks resolve. */
static double normal_quantile(double p)
{
    static const double a[] = {-3.969683028665376e+01, 2.209460984245205e+02,
                               -2.759285104469687e+02, 1.383577518672690e+02,
                               -3.066479806614716e+01, 2.506628277459239e+00};
    static const double b[] = {-5.447609879822406e+01, 1.615858368580409e+02,
                               -1.556989798598866e+02, 6.680131188771972e+01,
                               -1.328068155288572e+01};
    static const double c[] = {-7.784894002430293e-03, -3.223964580411365e-01,
                               -2.400758277161838e+00, -2.549732539343734e+00,
                               4.374664141464968e+00,  2.938163982698783e+00};
    static const double d[] = {7.784695709041462e-03, 3.224671290700398e-01, 2.445134137142996e+00,
                               3.754408661907416e+00};
    double q, r;
    if (p < 0.02425) {
        q = sqrt(-2 * log(p));
        return (((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
               ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1);
    }
    if (p > 1 - 0.02425) {
        q = sqrt(-2 * log(1 - p));
        return -(((((c[0] * q + c[1]) * q + c[2]) * q + c[3]) * q + c[4]) * q + c[5]) /
               ((((d[0] * q + d[1]) * q + d[2]) * q + d[3]) * q + 1);
    }
    q = p - 0.5;
    r = q * q;
    return (((((a[0] * r + a[1]) * r + a[2]) * r + a[3]) * r + a[4]) * r + a[5]) * q /
           (((((b[0] * r + b[1]) * r + b[2]) * r + b[3]) * r + b[4]) * r + 1);
}

/* r[0..s-1] := x[0..s-1] with their indices, sorted by value (tmp: s
 * more entries of scratch). */
static void sort_with_indices(const double *x, int s, struct ranked *r, struct ranked *tmp)
{
    for (int i = 0; i < s; i++) {
        r[i].v = x[i];
        r[i].i = i;
    }
    sort_ranked(r, tmp, s);
}

/* The normal score of 1-based rank among s draws. */
static double normal_score(double rank, int s)
{
    return normal_quantile((rank - 0.375) / (s + 0.25));
}

/* Replaces x[0..s-1], sorted in r, by normal scores of their ranks, ties
 * averaged; scores[i] is rank i + 1's (an untied draw's). */
static void rank_normalize_sorted(double *x, const struct ranked *r, int s, const double *scores)
{
    for (int i = 0; i < s;) {
        int j = i;
        while (j + 1 < s && r[j + 1].v == r[i].v)
            j++;
        double z = j == i ? scores[i] : normal_score(0.5 * (i + j) + 1.0, s);
        for (int k = i; k <= j; k++)
            x[r[k].i] = z;
        i = j + 1;
    }
}

/* Split-R-hat of m chains of n draws (n >= 2). */
static double rhat_of(const double *x, int m, int n, double *w_out, double *var_out)
{
    double mean_all = 0.0, w = 0.0, b = 0.0;
    for (int c = 0; c < m; c++) {
        double mc = 0.0;
        for (int i = 0; i < n; i++)
            mc += x[c * n + i];
        mc /= n;
        double v = 0.0;
        for (int i = 0; i < n; i++)
            v += (x[c * n + i] - mc) * (x[c * n + i] - mc);
        w += v / (n - 1);
        mean_all += mc;
        b += mc * mc;
    }
    w /= m;
    mean_all /= m;
    /* B / n = variance of the chain means. */
    double b_over_n = m > 1 ? (b / m - mean_all * mean_all) * m / (m - 1) : 0.0;
    double var = (double)(n - 1) / n * w + b_over_n;
    if (w_out)
        *w_out = w;
    if (var_out)
        *var_out = var;
    if (w <= 0.0)
        return var <= 0.0 ? 1.0 : HUGE_VAL;
    return sqrt(var / w);
}

/* Mean over chains of the lag-t autocovariance (divided by n). */
static double acov_at(const double *x, const double *means, int m, int n, int t)
{
    double sum = 0.0;
    for (int c = 0; c < m; c++) {
        const double *xc = x + (size_t)c * n;
        double s = 0.0;
        for (int i = 0; i + t < n; i++)
            s += (xc[i] - means[c]) * (xc[i + t] - means[c]);
        sum += s / n;
    }
    return sum / m;
}

/* Effective sample size with Geyer's initial monotone sequence. Lags are
 * evaluated only as far as the sequence stays positive, which is a few for
 * well-mixed series. */
static double ess_of(const double *x, int m, int n)
{
    double w, var;
    rhat_of(x, m, n, &w, &var);
    if (var <= 0.0 || w <= 0.0)
        return (double)m * n;
    double *means = malloc((size_t)m * sizeof(double));
    if (means == NULL)
        return NAN;
    for (int c = 0; c < m; c++) {
        double mc = 0.0;
        for (int i = 0; i < n; i++)
            mc += x[(size_t)c * n + i];
        means[c] = mc / n;
    }
    /* rho_t = 1 - (W - mean acov_t) / var+, rho_0 = 1. */
    double sum = 0.0, prev_pair = HUGE_VAL;
    for (int t = 0; t + 1 < n; t += 2) {
        double r0 = t == 0 ? 1.0 : 1.0 - (w - acov_at(x, means, m, n, t)) / var;
        double r1 = 1.0 - (w - acov_at(x, means, m, n, t + 1)) / var;
        double pair = r0 + r1;
        if (pair < 0.0)
            break;
        if (pair > prev_pair)
            pair = prev_pair;
        prev_pair = pair;
        sum += pair;
    }
    free(means);
    double tau = -1.0 + 2.0 * sum;
    double mn = (double)m * n;
    if (tau < 1.0 / log10(mn))
        tau = 1.0 / log10(mn);
    return mn / tau;
}

/* Halves every chain: m chains of n become 2m of n / 2 (a middle draw of
 * an odd-length chain is dropped). */
static void split(const double *src, int m, int n, double *dst)
{
    int h = n / 2;
    for (int c = 0; c < m; c++) {
        memcpy(dst + (size_t)(2 * c) * h, src + (size_t)c * n, (size_t)h * sizeof(double));
        memcpy(dst + (size_t)(2 * c + 1) * h, src + (size_t)c * n + (n - h),
               (size_t)h * sizeof(double));
    }
}

/* Quantile q of already sorted values. */
static double quantile_sorted(const double *sorted, int s, double q)
{
    double pos = q * (s - 1);
    int i = (int)pos;
    double f = pos - i;
    return i + 1 < s ? sorted[i] * (1 - f) + sorted[i + 1] * f : sorted[s - 1];
}

int mf_rhat_work_init(struct mf_rhat_work *w, int m, int n)
{
    memset(w, 0, sizeof(*w));
    if (m < 1 || n < 4)
        return MF_EINVAL;
    int s = 2 * m * (n / 2);
    w->m = m;
    w->n = n;
    w->z = malloc((size_t)s * 4 * sizeof(double));
    w->ranked = malloc((size_t)s * 2 * sizeof(struct ranked));
    if (w->z == NULL || w->ranked == NULL) {
        mf_rhat_work_close(w);
        return MF_ENOMEM;
    }
    w->scores = w->z + 3 * (size_t)s;
    for (int i = 0; i < s; i++)
        w->scores[i] = normal_score(i + 1.0, s);
    return 0;
}

void mf_rhat_work_close(struct mf_rhat_work *w)
{
    free(w->z);
    free(w->ranked);
    memset(w, 0, sizeof(*w));
}

/* out[0..s-1] := the folded draws |z - med| with their indices, sorted,
 * from r, the draws sorted: below the median they run down from it, at
 * and above it up, so the sort is one merge of the two runs (rounding is
 * monotonic, so each run is in order), not a second sort. */
static void fold_sorted(const struct ranked *r, int s, double med, struct ranked *out)
{
    int k = 0;
    while (k < s && r[k].v < med)
        k++;
    int lo = k - 1, hi = k, o = 0;
    while (lo >= 0 || hi < s) {
        double a = lo >= 0 ? fabs(r[lo].v - med) : HUGE_VAL;
        double b = hi < s ? fabs(r[hi].v - med) : HUGE_VAL;
        if (hi >= s || (lo >= 0 && a < b)) {
            out[o++] = (struct ranked){a, r[lo--].i};
        } else {
            out[o++] = (struct ranked){b, r[hi++].i};
        }
    }
}

/* The split draws are sorted once: the sort gives the quantiles for the
 * folding and the tail indicators, the bulk ranks and the folded draws'
 * order. */
int mf_rhat_compute_in(struct mf_rhat_work *w, const double *draws, struct mf_rhat *out)
{
    int m = w->m, n = w->n, h = n / 2, m2 = 2 * m, s = m2 * h;
    double *z = w->z, *fold = z + s, *tmp = z + 2 * s;
    struct ranked *r = w->ranked, *rtmp = r + s;
    split(draws, m, n, z);
    sort_with_indices(z, s, r, rtmp);
    for (int i = 0; i < s; i++)
        tmp[i] = r[i].v;
    double med = quantile_sorted(tmp, s, 0.5);
    double q05 = quantile_sorted(tmp, s, 0.05), q95 = quantile_sorted(tmp, s, 0.95);
    for (int i = 0; i < s; i++)
        fold[i] = fabs(z[i] - med);
    /* Tail ESS from the 5 % and 95 % indicator draws. */
    for (int i = 0; i < s; i++)
        tmp[i] = z[i] <= q05 ? 1.0 : 0.0;
    double ess_lo = ess_of(tmp, m2, h);
    for (int i = 0; i < s; i++)
        tmp[i] = z[i] >= q95 ? 1.0 : 0.0;
    double ess_hi = ess_of(tmp, m2, h);
    fold_sorted(r, s, med, rtmp);
    rank_normalize_sorted(z, r, s, w->scores);
    rank_normalize_sorted(fold, rtmp, s, w->scores);
    out->rhat_bulk = rhat_of(z, m2, h, NULL, NULL);
    out->rhat_tail = rhat_of(fold, m2, h, NULL, NULL);
    out->rhat = fmax(out->rhat_bulk, out->rhat_tail);
    out->ess_bulk = ess_of(z, m2, h);
    out->ess_tail = fmin(ess_lo, ess_hi);
    return 0;
}

int mf_rhat_compute(const double *draws, int m, int n, struct mf_rhat *out)
{
    struct mf_rhat_work w;
    int rc = mf_rhat_work_init(&w, m, n);
    if (rc == 0)
        rc = mf_rhat_compute_in(&w, draws, out);
    mf_rhat_work_close(&w);
    return rc;
}

double mf_rhat_split_raw(const double *draws, int m, int n)
{
    int h = n / 2;
    double *z = malloc((size_t)(2 * m * h) * sizeof(double));
    if (z == NULL)
        return NAN;
    split(draws, m, n, z);
    double r = rhat_of(z, 2 * m, h, NULL, NULL);
    free(z);
    return r;
}

double mf_rhat_null_bound(int m, int n, double p)
{
    int h = n / 2, m2 = 2 * m;
    if (m < 1 || h < 2)
        return NAN;
    double f = mf_dist_f_upper_quantile(p, m2 - 1.0, (double)m2 * (h - 1.0));
    return sqrt((h - 1.0) / h + f / h);
}
