/* The stop rule and the chains' error estimate, one of each for a render
 * in one process (engine.c) and for the farm (the coordinator's
 * finish.c), so that a job stops for the same reason at the same point
 * wherever it runs. Pure: no clock, no I/O; the caller says how long the
 * job has run. */
#ifndef MF_ENGINE_STOP_H
#define MF_ENGINE_STOP_H

#include <stddef.h>
#include <stdint.h>

#include "engine/engine.h"

/* Where a job stands at one check. */
struct mf_stop_state {
    double seconds;     /* since the job started (the pool included) */
    uint64_t mutations; /* all chains together */
    size_t pixels;
    /* rel_error and max_rhat are from a convergence diagnosis; 0 when the
     * check has none (budgets only). */
    int estimate_valid;
    double rel_error, max_rhat;
};

/* Returns 1 and sets *why when the job stops, 0 when it goes on. The
 * first that holds decides: the mutation budget (mutations_per_pixel per
 * pixel), the target error (rel_error <= target_rel_error with max_rhat
 * <= rhat_max), the time budget. An unset budget (0) never holds. */
int mf_stop_check(const struct mf_engine_options *opt, const struct mf_stop_state *s,
                  enum mf_engine_stop *why);

/* How long to render between two statistics updates that took
 * stats_seconds: 30 times that (so they take about 3 % of the time), and
 * at least floor_seconds. The in-process engine sets its rounds by it
 * (engine.c), the coordinator its statistics' cadence (finish.c). */
double mf_stop_stats_period(double stats_seconds, double floor_seconds);

/* Mutations per chain per segment that a mutation budget allows, so that
 * each chain reports at least 16 batches (R-hat needs them); 0 without a
 * mutation budget. Clamped to 1..10^18 before the conversion, which is
 * undefined past 2^64. */
uint64_t mf_stop_segment_cap(const struct mf_engine_options *opt, size_t pixels, int chains);

/* The job's error: the chains', b*'s and the separate pass's. */
struct mf_stop_error {
    /* of the final image: the spread between groups, the separate pass's
     * per-pixel variance (prep->direct_var) and, per pixel, the pool's b*
     * errors (prep->scale_rel2) that every group shares */
    double est_relmse;
    /* est_relmse's own standard error (jackknife over groups); only from
     * the final measure (stderr_rgb given), NAN otherwise */
    double est_relmse_se;
    /* the largest single pixel's part of est_relmse (struct
     * mf_conv_look's top_share); 0 without chains */
    double est_top_share;
    double b_rel_se;    /* se(b*) / b*; 0 when b* is 0 */
    double pass_relmse; /* the caustic pass's noise plus its bias bound squared; 0 without it */
    /* sqrt(est_relmse + pass_relmse), and b_rel_se^2 inside the root
     * when prep has no scale_rel2 */
    double rel_error;
};

/* The one place where a job's error is put together, for every stop
 * check and every report, in one process and on the farm, so that no
 * caller can leave a part out. films[g] holds group g's film sums over
 * mutations[g] mutations, scaled by width * height * b* (prep's). The
 * merged image (the chains' part) is written to image and its per-pixel
 * standard error to stderr_rgb unless that is NULL; both are 3 * width *
 * height floats. The error is relative to the final image, chains plus
 * prep->direct (the separate pass, the caustic pass's image included),
 * and the caustic pass's relative MSE joins it in quadrature, so that the
 * stop rule waits for both.
 *
 * groups == 0 (films, mutations and image unused): no chain ran. With
 * b* = 0 the chains have nothing to carry: est_relmse is the separate
 * pass's alone (from its per-pixel variance; 0 when that is unknown) and
 * rel_error adds the caustic pass's; with b* > 0 the image lacks their
 * light and est_relmse and rel_error are -1 (not measured). The pass over
 * the group films runs on threads threads (mf_conv_error_threads). */
void mf_stop_measure(const double *const *films, const uint64_t *mutations, int groups,
                     const struct mf_engine_prep *prep, float *image, float *stderr_rgb,
                     int threads, struct mf_stop_error *out);

/* The pixels (at most want, up to MF_CONV_LOOK_MAX, largest first) whose
 * terms in mf_stop_measure's estimate are the largest among those whose
 * denominator came from a window of neighbours (struct mf_conv_look):
 * where a second look at the pixel would do most. Returns how many were
 * written to pixels (row-major indices); 0 without chains.
 * *est_relmse receives the estimate as it stands (prep's look, if any,
 * used), NAN without chains. */
int mf_stop_window_pixels(const double *const *films, const uint64_t *mutations, int groups,
                          const struct mf_engine_prep *prep, int want, uint32_t *pixels,
                          double *est_relmse);

#endif
