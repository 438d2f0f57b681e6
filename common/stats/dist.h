/* Tail probabilities and quantiles of the distributions the diagnostics'
 * null models need: the regularized incomplete beta function and Fisher's
 * F distribution. Pure, thread-safe (no lgamma: glibc's writes a global). */
#ifndef MF_STATS_DIST_H
#define MF_STATS_DIST_H

/* Natural log of Gamma(x) for x > 0. */
double mf_dist_log_gamma(double x);

/* The regularized incomplete beta function I_x(a, b), a, b > 0, x in
 * [0, 1]; NaN outside. */
double mf_dist_beta_inc(double a, double b, double x);

/* P(F > f) for F ~ F(d1, d2), f >= 0. */
double mf_dist_f_upper(double f, double d1, double d2);

/* The f with P(F > f) = p, for p in (0, 1); accurate to a relative 1e-12
 * in f down to p = 1e-300. NaN for p outside (0, 1) or d1, d2 <= 0. */
double mf_dist_f_upper_quantile(double p, double d1, double d2);

#endif
