#include "engine/tail.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/clock.h"
#include "base/error.h"
#include "base/rng.h"
#include "render/runner.h"

enum { TAIL_MAX_SPP = 1 << 16 }; /* per batch */

double mf_tail_share(double light_share)
{
    return fmin(fmax(10.0 * light_share, MF_TAIL_MIN_SHARE), MF_TAIL_MAX_SHARE);
}

/* Samples a pixel per batch: what the share of the budget allows at the
 * pilot's speed (seconds for one sample a pixel), or direct_spp over the
 * batches without a budget; at least one. */
static int batch_spp(const struct mf_engine_options *opt, double share, double pilot_seconds)
{
    double n = opt->direct_spp / (double)MF_TAIL_BATCHES;
    if (opt->time_budget > 0.0 && pilot_seconds > 0.0)
        n = share * opt->time_budget / MF_TAIL_BATCHES / pilot_seconds;
    return (int)fmin(fmax(floor(n), 1.0), TAIL_MAX_SPP);
}

/* Adds a batch's film of spp samples a pixel to the pass's image (1 /
 * MF_TAIL_BATCHES of it) and each pixel's luminance to sums and sums2;
 * returns the batch's mean luminance. */
static double add_batch(const struct mf_film *film, int spp, double *sums, double *sums2,
                        float *image)
{
    size_t pixels = (size_t)film->width * (size_t)film->height;
    double lum = 0.0, w = 1.0 / spp;
    for (size_t p = 0; p < pixels; p++) {
        const double *c = film->rgb + 3 * p;
        double l = mf_direct_luminance(c) * w;
        lum += l;
        sums[p] += l;
        sums2[p] += l * l;
        for (int k = 0; k < 3; k++)
            image[3 * p + (size_t)k] += (float)(c[k] * w / MF_TAIL_BATCHES);
    }
    return lum / (double)pixels;
}

/* A pilot of one sample a pixel (its own numbers, not kept: its light
 * sets the pass's share, so keeping it would tie a batch's value to the
 * pass's size): its seconds, the pass's share of the budget from the
 * tail's part of the light, and its camera samples. film is left dirty. */
static int pilot_share(const struct mf_scene *scene, const struct mf_bvh *bvh,
                       const struct mf_engine_options *opt, const struct mf_engine_prep *prep,
                       struct mf_runner_options *ro, struct mf_film *film, double *seconds,
                       double *share, uint64_t *samples)
{
    size_t pixels = (size_t)film->width * (size_t)film->height;
    struct mf_runner_result res;
    double t0 = mf_clock_now(), tail = 0.0;
    ro->spp = 1;
    ro->seed = mf_rng_hash3(opt->seed, 0x7a0u, 0);
    int rc = mf_runner_render(scene, bvh, ro, film, &res);
    *seconds = mf_clock_now() - t0;
    *samples += res.samples;
    for (size_t p = 0; p < pixels && rc == 0; p++)
        tail += mf_direct_luminance(film->rgb + 3 * p) / (double)pixels;
    *share = mf_tail_share(tail + prep->pool.b > 0.0 ? tail / (tail + prep->pool.b) : 0.0);
    return rc;
}

int mf_tail_pass(const struct mf_scene *scene, const struct mf_bvh *bvh,
                 const struct mf_engine_options *opt, const struct mf_mlt_setup *setup, int threads,
                 struct mf_engine_prep *prep)
{
    struct mf_film film;
    int rc = mf_film_init(&film, prep->width, prep->height);
    if (rc < 0)
        return rc;
    size_t pixels = (size_t)film.width * (size_t)film.height, n = pixels * 3;
    double *sums = calloc(2 * pixels, sizeof(double)), *sums2 = sums ? sums + pixels : NULL;
    float *var = malloc(pixels * sizeof(float));
    if (sums == NULL || var == NULL) {
        rc = MF_ENOMEM;
        goto done;
    }
    struct mf_runner_options ro;
    mf_runner_options_init(&ro);
    ro.algo = MF_ALGO_PT;
    ro.threads = threads;
    ro.min_depth = prep->pool.tail_depth;
    ro.max_depth = setup->max_depth;
    ro.rr_depth = setup->rr_depth;
    ro.caustic_pass = setup->caustic_pass;
    ro.keep_all = opt->keep_all;
    struct mf_runner_result res;
    double t0 = mf_clock_now(), pilot = 0.0, share = 0.0;
    uint64_t samples = 0;
    if (opt->time_budget > 0.0)
        rc = pilot_share(scene, bvh, opt, prep, &ro, &film, &pilot, &share, &samples);
    ro.spp = batch_spp(opt, share, pilot);
    double sum = 0.0, sum2 = 0.0;
    for (int b = 0; b < MF_TAIL_BATCHES && rc == 0; b++) {
        memset(film.rgb, 0, n * sizeof(double));
        ro.seed = mf_rng_hash3(opt->seed, 0x7a1u, (uint64_t)b);
        rc = mf_runner_render(scene, bvh, &ro, &film, &res);
        samples += res.samples;
        double lum = rc == 0 ? add_batch(&film, ro.spp, sums, sums2, prep->direct) : 0.0;
        sum += lum;
        sum2 += lum * lum;
    }
    if (rc < 0)
        goto done;
    double m = sum / MF_TAIL_BATCHES, se2 = mf_direct_mean_variance(sum, sum2);
    prep->direct_mean_se = sqrt(prep->direct_mean_se * prep->direct_mean_se + se2);
    mf_direct_batch_variance(sums, sums2, pixels, var);
    for (size_t p = 0; prep->direct_var && p < pixels; p++)
        prep->direct_var[p] += var[p];
    mf_plan_note_tail(&prep->plan, prep->pool.tail_depth, setup->max_depth, prep->pool.tail_share,
                      share, MF_TAIL_BATCHES * ro.spp, m, sqrt(se2), mf_clock_now() - t0, samples);
done:
    free(sums);
    free(var);
    mf_film_close(&film);
    return rc;
}
