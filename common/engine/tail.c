#include "engine/tail.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/clock.h"
#include "base/error.h"
#include "base/rng.h"
#include "render/runner.h"

enum { TAIL_MAX_SPP = 1 << 16 }; /* per batch */

/* The pilot's pixels at most: on a larger film it samples a share of
 * them, each with weight 1 / q, so that its cost does not grow with the
 * film past this. */
#define TAIL_PILOT_PIXELS 65536.0
/* The smallest share of the pixels a batch samples. */
#define TAIL_MIN_Q (1.0 / 4096.0)

double mf_tail_share(double light_share)
{
    return fmin(fmax(10.0 * light_share, MF_TAIL_MIN_SHARE), MF_TAIL_MAX_SHARE);
}

/* Samples a pixel per batch: what the share of the budget allows at the
 * pilot's speed (seconds for one sample of every pixel), or direct_spp
 * over the batches without a budget. Below one, the share q of the pixels
 * a batch samples once each (*q = 1 otherwise): on a large film one
 * sample of every pixel in every batch could take most of the budget for
 * a sliver of the light. */
static int batch_spp(const struct mf_engine_options *opt, double share, double pilot_seconds,
                     double *q)
{
    double n = opt->direct_spp / (double)MF_TAIL_BATCHES;
    if (opt->time_budget > 0.0 && pilot_seconds > 0.0)
        n = share * opt->time_budget / MF_TAIL_BATCHES / pilot_seconds;
    *q = n < 1.0 ? fmax(n, TAIL_MIN_Q) : 1.0;
    return (int)fmin(fmax(floor(n), 1.0), TAIL_MAX_SPP);
}

/* Pixel roulette: each pixel takes part with probability q (one sample),
 * the same draw for a pixel, key and batch in every run. */
static void roulette(uint32_t *pixel_spp, size_t pixels, uint64_t seed, uint64_t key, double q)
{
    for (size_t p = 0; p < pixels; p++)
        pixel_spp[p] = mf_rng_hash_unit(seed, key, p) < q;
}

/* Adds a batch's film of spp samples a pixel (with roulette, pixel_spp
 * says which pixels took one, each weighing 1 / q) to the pass's image
 * (1 / MF_TAIL_BATCHES of it) and each pixel's luminance to sums and
 * sums2; returns the batch's mean luminance. */
static double add_batch(const struct mf_film *film, int spp, const uint32_t *pixel_spp, double q,
                        double *sums, double *sums2, float *image)
{
    size_t pixels = (size_t)film->width * (size_t)film->height;
    double lum = 0.0, w = pixel_spp ? 1.0 / q : 1.0 / spp;
    for (size_t p = 0; p < pixels; p++) {
        if (pixel_spp && pixel_spp[p] == 0)
            continue; /* left out of this batch: it adds 0 */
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
 * pass's size), of at most TAIL_PILOT_PIXELS pixels drawn by roulette
 * (pixel_spp): what one sample of every pixel would take, the pass's share
 * of the budget from the tail's part of the light, and its camera
 * samples. film is left dirty. */
static int pilot_share(const struct mf_scene *scene, const struct mf_bvh *bvh,
                       const struct mf_engine_options *opt, const struct mf_engine_prep *prep,
                       struct mf_runner_options *ro, struct mf_film *film, uint32_t *pixel_spp,
                       double *seconds, double *share, uint64_t *samples)
{
    size_t pixels = (size_t)film->width * (size_t)film->height;
    double q = fmin(1.0, TAIL_PILOT_PIXELS / (double)pixels);
    struct mf_runner_result res;
    double t0 = mf_clock_now(), tail = 0.0;
    roulette(pixel_spp, pixels, opt->seed, 0x7a2u, q);
    ro->spp = 1;
    ro->pixel_spp = pixel_spp;
    ro->seed = mf_rng_hash3(opt->seed, 0x7a0u, 0);
    int rc = mf_runner_render(scene, bvh, ro, film, &res);
    ro->pixel_spp = NULL;
    *seconds = (mf_clock_now() - t0) / q;
    *samples += res.samples;
    for (size_t p = 0; p < pixels && rc == 0; p++)
        if (pixel_spp[p])
            tail += mf_direct_luminance(film->rgb + 3 * p) / (q * (double)pixels);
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
    uint32_t *pixel_spp = malloc(pixels * sizeof(*pixel_spp));
    if (sums == NULL || var == NULL || pixel_spp == NULL) {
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
    double t0 = mf_clock_now(), pilot = 0.0, share = 0.0, q = 1.0;
    uint64_t samples = 0;
    if (opt->time_budget > 0.0)
        rc = pilot_share(scene, bvh, opt, prep, &ro, &film, pixel_spp, &pilot, &share, &samples);
    ro.spp = batch_spp(opt, share, pilot, &q);
    ro.pixel_spp = q < 1.0 ? pixel_spp : NULL;
    double sum = 0.0, sum2 = 0.0;
    for (int b = 0; b < MF_TAIL_BATCHES && rc == 0; b++) {
        if (ro.pixel_spp)
            roulette(pixel_spp, pixels, opt->seed, 0x7a3u + (uint64_t)b, q);
        memset(film.rgb, 0, n * sizeof(double));
        ro.seed = mf_rng_hash3(opt->seed, 0x7a1u, (uint64_t)b);
        rc = mf_runner_render(scene, bvh, &ro, &film, &res);
        samples += res.samples;
        double lum =
            rc == 0 ? add_batch(&film, ro.spp, ro.pixel_spp, q, sums, sums2, prep->direct) : 0.0;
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
                      share, MF_TAIL_BATCHES * ro.spp * q, m, sqrt(se2), mf_clock_now() - t0,
                      samples);
done:
    free(sums);
    free(var);
    free(pixel_spp);
    mf_film_close(&film);
    return rc;
}
