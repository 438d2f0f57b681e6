#include "engine/stop.h"

#include <math.h>

#include "stats/convergence.h"

int mf_stop_check(const struct mf_engine_options *opt, const struct mf_stop_state *s,
                  enum mf_engine_stop *why)
{
    if (opt->mutations_per_pixel > 0 &&
        (double)s->mutations >= opt->mutations_per_pixel * (double)s->pixels)
        *why = MF_STOP_MUTATIONS;
    else if (opt->target_rel_error > 0 && s->estimate_valid &&
             s->rel_error <= opt->target_rel_error && s->max_rhat <= opt->rhat_max)
        *why = MF_STOP_CONVERGED;
    else if (opt->time_budget > 0 && s->seconds >= opt->time_budget)
        *why = MF_STOP_TIME;
    else
        return 0;
    return 1;
}

double mf_stop_stats_period(double stats_seconds, double floor_seconds)
{
    return fmax(floor_seconds, 30.0 * stats_seconds);
}

uint64_t mf_stop_segment_cap(const struct mf_engine_options *opt, size_t pixels, int chains)
{
    if (!(opt->mutations_per_pixel > 0))
        return 0;
    double budget = opt->mutations_per_pixel * (double)pixels;
    return (uint64_t)fmin(fmax(1.0, floor(budget / (16.0 * chains))), 1e18);
}

void mf_stop_measure(const double *const *films, const uint64_t *mutations, int groups,
                     const struct mf_engine_prep *prep, float *image, float *stderr_rgb,
                     int threads, struct mf_stop_error *out)
{
    const struct mf_pool *pool = &prep->pool;
    out->est_relmse_se = NAN;
    out->est_top_share = 0.0;
    out->b_rel_se = pool->b > 0.0 ? pool->se / pool->b : 0.0;
    out->pass_relmse = prep->caustic_on ? prep->caustic_relmse : 0.0;
    if (groups == 0) {
        out->est_relmse = pool->b > 0.0 ? -1.0
                                        : mf_conv_pass_error(prep->direct, prep->direct_var,
                                                             prep->width, prep->height);
        out->rel_error = pool->b > 0.0 ? -1.0 : sqrt(out->est_relmse + out->pass_relmse);
        return;
    }
    double scale = (double)prep->width * (double)prep->height * pool->b;
    struct mf_conv_look look = {.mean = prep->look_mean, .var = prep->look_var};
    out->est_relmse =
        mf_conv_error_threads(films, mutations, groups, prep->width, prep->height, scale,
                              prep->direct, prep->direct_var, prep->scale_rel2, image, stderr_rgb,
                              stderr_rgb ? &out->est_relmse_se : NULL, &look, threads);
    out->est_top_share = look.top_share;
    /* With per-pixel scale errors the estimate has them already. */
    double b2 = prep->scale_rel2 ? 0.0 : out->b_rel_se * out->b_rel_se;
    out->rel_error = sqrt(out->est_relmse + b2 + out->pass_relmse);
}

int mf_stop_window_pixels(const double *const *films, const uint64_t *mutations, int groups,
                          const struct mf_engine_prep *prep, int want, uint32_t *pixels,
                          double *est_relmse)
{
    *est_relmse = NAN;
    if (groups == 0 || !(prep->pool.b > 0.0) || want < 1)
        return 0;
    double scale = (double)prep->width * (double)prep->height * prep->pool.b;
    struct mf_conv_look look = {.mean = prep->look_mean, .var = prep->look_var, .want = want};
    *est_relmse =
        mf_conv_error(films, mutations, groups, prep->width, prep->height, scale, prep->direct,
                      prep->direct_var, prep->scale_rel2, NULL, NULL, NULL, &look);
    for (int i = 0; i < look.found; i++)
        pixels[i] = look.pixels[i];
    return look.found;
}
