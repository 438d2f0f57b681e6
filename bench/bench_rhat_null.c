/* The flag thresholds against simulation of their null distribution:
 * groups that mix, i.e. independent normal batch means (rank normalization
 * makes R-hat and ESS nearly distribution-free, so normal draws stand for
 * any continuous ones). For every groups x batches shape it prints, as a
 * Markdown table, mf_rhat_null_bound at three tail probabilities and the
 * share of simulated bulk and tail R-hats above each (observed / nominal),
 * and how often ESS falls below MF_CONV_FLAG_ESS of the draws.
 *   bench_rhat_null [REPS per shape, default 100000] */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "base/rng.h"
#include "stats/convergence.h"
#include "stats/rhat.h"

static double gauss(struct mf_rng *r)
{
    double u1 = 1.0 - mf_rng_next_double(r), u2 = mf_rng_next_double(r);
    return sqrt(-2.0 * log(u1)) * cos(2.0 * M_PI * u2);
}

static void shape(int m, int n, long reps, struct mf_rng *rng)
{
    enum { P = 3 };
    const double p[P] = {1e-2, 1e-3, 1e-4};
    double bound[P];
    long bulk[P] = {0}, tail[P] = {0}, ess_low = 0;
    for (int k = 0; k < P; k++)
        bound[k] = mf_rhat_null_bound(m, n, p[k]);
    double *d = malloc(sizeof(double) * (size_t)m * (size_t)n);
    if (d == NULL)
        exit(1);
    for (long r = 0; r < reps; r++) {
        for (int i = 0; i < m * n; i++)
            d[i] = gauss(rng);
        struct mf_rhat h;
        if (mf_rhat_compute(d, m, n, &h) < 0)
            exit(1);
        for (int k = 0; k < P; k++) {
            bulk[k] += h.rhat_bulk > bound[k];
            tail[k] += h.rhat_tail > bound[k];
        }
        ess_low += fmin(h.ess_bulk, h.ess_tail) < MF_CONV_FLAG_ESS * m * n;
    }
    free(d);
    printf("| %d | %d |", m, n);
    for (int k = 0; k < P; k++)
        printf(" %.4f | %.2f / %.2f |", bound[k], (double)bulk[k] / (p[k] * (double)reps),
               (double)tail[k] / (p[k] * (double)reps));
    printf(" %ld |\n", ess_low);
    fflush(stdout);
}

int main(int argc, char **argv)
{
    long reps = argc > 1 ? atol(argv[1]) : 100000;
    if (reps < 1000) {
        fprintf(stderr, "bench_rhat_null: REPS must be at least 1000\n");
        return 2;
    }
    struct mf_rng rng;
    mf_rng_seed(&rng, 2026, 12);
    printf("%ld simulated tiles per shape; observed / nominal exceedance of the bound (bulk / "
           "tail)\n\n",
           reps);
    printf("| groups | batches | bound p=1e-2 | obs/nom | bound p=1e-3 | obs/nom | bound p=1e-4 | "
           "obs/nom | ESS below %.0f %% |\n",
           100.0 * MF_CONV_FLAG_ESS);
    printf("|---|---|---|---|---|---|---|---|---|\n");
    const int groups[] = {4, 8, 16, 32, 64};
    const int batches[] = {4, 6, 8, 16, 32, 64};
    for (size_t i = 0; i < sizeof(groups) / sizeof(groups[0]); i++)
        for (size_t j = 0; j < sizeof(batches) / sizeof(batches[0]); j++)
            shape(groups[i], batches[j], reps, &rng);
    return 0;
}
