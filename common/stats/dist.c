#include "stats/dist.h"

#include <math.h>

double mf_dist_log_gamma(double x)
{
    /* Shift to x >= 16 by Gamma(x + 1) = x Gamma(x), then Stirling's
     * series, whose next term is below 1e-17 there. */
    double shift = 0.0;
    while (x < 16.0) {
        shift -= log(x);
        x += 1.0;
    }
    double r = 1.0 / x, r2 = r * r;
    double series =
        r * (1.0 / 12 - r2 * (1.0 / 360 - r2 * (1.0 / 1260 - r2 * (1.0 / 1680 - r2 / 1188))));
    return shift + (x - 0.5) * log(x) - x + 0.5 * log(2.0 * M_PI) + series;
}

/* The continued fraction of I_x(a, b) (converges fast for x below
 * (a + 1) / (a + b + 2)), evaluated by the modified Lentz method. */
static double beta_fraction(double a, double b, double x)
{
    const double tiny = 1e-300, eps = 1e-15;
    double c = 1.0, d = 1.0 - (a + b) * x / (a + 1.0);
    d = fabs(d) < tiny ? 1.0 / tiny : 1.0 / d;
    double h = d;
    for (int m = 1; m <= 1000; m++) {
        double m2 = 2.0 * m;
        /* The even step, then the odd one. */
        double num = m * (b - m) * x / ((a + m2 - 1.0) * (a + m2));
        d = 1.0 + num * d;
        c = 1.0 + num / c;
        d = fabs(d) < tiny ? 1.0 / tiny : 1.0 / d;
        c = fabs(c) < tiny ? tiny : c;
        h *= d * c;
        num = -(a + m) * (a + b + m) * x / ((a + m2) * (a + m2 + 1.0));
        d = 1.0 + num * d;
        c = 1.0 + num / c;
        d = fabs(d) < tiny ? 1.0 / tiny : 1.0 / d;
        c = fabs(c) < tiny ? tiny : c;
        double step = d * c;
        h *= step;
        if (fabs(step - 1.0) < eps)
            break;
    }
    return h;
}

double mf_dist_beta_inc(double a, double b, double x)
{
    if (!(a > 0.0 && b > 0.0 && x >= 0.0 && x <= 1.0))
        return NAN;
    if (x == 0.0 || x == 1.0)
        return x;
    double log_front = mf_dist_log_gamma(a + b) - mf_dist_log_gamma(a) - mf_dist_log_gamma(b) +
                       a * log(x) + b * log1p(-x);
    /* Use the fraction on the side where it converges; the other side
     * follows from I_x(a, b) = 1 - I_{1-x}(b, a). */
    if (x < (a + 1.0) / (a + b + 2.0))
        return exp(log_front) * beta_fraction(a, b, x) / a;
    return 1.0 - exp(log_front) * beta_fraction(b, a, 1.0 - x) / b;
}

/* P(F > f) = I_y(d2 / 2, d1 / 2) with y = d2 / (d2 + d1 f). */
double mf_dist_f_upper(double f, double d1, double d2)
{
    if (!(f >= 0.0))
        return NAN;
    return mf_dist_beta_inc(0.5 * d2, 0.5 * d1, d2 / (d2 + d1 * f));
}

double mf_dist_f_upper_quantile(double p, double d1, double d2)
{
    if (!(p > 0.0 && p < 1.0 && d1 > 0.0 && d2 > 0.0))
        return NAN;
    /* P(F > f) rises with y, so bisect log y over (log 1e-300, 0): the
     * smallest tail probabilities stay resolved. */
    double lo = log(1e-300), hi = 0.0;
    for (int i = 0; i < 200; i++) {
        double mid = 0.5 * (lo + hi);
        if (mf_dist_beta_inc(0.5 * d2, 0.5 * d1, exp(mid)) < p)
            lo = mid;
        else
            hi = mid;
    }
    double y = exp(0.5 * (lo + hi));
    return d2 * (1.0 - y) / (d1 * y);
}
