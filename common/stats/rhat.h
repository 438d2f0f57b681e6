/* Convergence diagnostics for several chains of draws: rank-normalized
 * split-R-hat (bulk and tail) and bulk and tail effective sample size,
 * after Vehtari, Gelman, Simpson, Carpenter & Buerkner (2021). Pure. */
#ifndef MF_STATS_RHAT_H
#define MF_STATS_RHAT_H

struct mf_rhat {
    double rhat_bulk, rhat_tail, rhat; /* rhat = max(bulk, tail) */
    double ess_bulk, ess_tail;
};

/* draws holds m chains of n draws each, chain-major (draws[c * n + i]).
 * Needs m >= 1 and n >= 4. Chains are split in halves. Constant draws give
 * R-hat 1 and ESS m * n. Returns 0, or MF_EINVAL / MF_ENOMEM. */
int mf_rhat_compute(const double *draws, int m, int n, struct mf_rhat *out);

/* Scratch for many computations of one shape (m chains of n draws): the
 * normal scores of the ranks and the buffers, made once instead of every
 * call (a diagnosis computes one per tile). mf_rhat_compute_in gives
 * mf_rhat_compute's numbers, bit for bit. */
struct mf_rhat_work {
    int m, n;
    double *z, *scores;
    void *ranked;
};
int mf_rhat_work_init(struct mf_rhat_work *w, int m, int n);
void mf_rhat_work_close(struct mf_rhat_work *w);
int mf_rhat_compute_in(struct mf_rhat_work *w, const double *draws, struct mf_rhat *out);

/* The R-hat that mf_rhat_compute's bulk (or tail) R-hat of m chains of n
 * draws exceeds with probability p when all draws are independent and
 * identically distributed (chains that mix). Rank normalization makes the
 * statistic nearly distribution-free, and for normal scores split into
 * 2m chains of h = n / 2 draws, R-hat^2 = (h - 1) / h + F / h with
 * F ~ F(2m - 1, 2m (h - 1)): this returns that F quantile's R-hat.
 * bench/rhat_null checks it against simulation (docs/BENCHMARKS.md). */
double mf_rhat_null_bound(int m, int n, double p);

/* The classic split-R-hat of the raw draws (no rank normalization). */
double mf_rhat_split_raw(const double *draws, int m, int n);

#endif
