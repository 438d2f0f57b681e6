#include "engine/look.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/clock.h"
#include "base/error.h"
#include "base/rng.h"
#include "engine/stop.h"
#include "render/runner.h"
#include "stats/convergence.h"

/* Adds each looked-at pixel's luminance in a batch of MF_LOOK_SPP samples
 * to its sum and sum of squares, and clears the pixel for the next batch:
 * only these pixels get samples, so the film need not be cleared whole
 * (a 4K film is 200 MB a batch). */
static void take_batch(struct mf_film *film, const uint32_t *pixels, int count, double *sums,
                       double *sums2)
{
    for (int i = 0; i < count; i++) {
        double *c = film->rgb + 3 * (size_t)pixels[i];
        double l = mf_direct_luminance(c) / MF_LOOK_SPP;
        sums[i] += l;
        sums2[i] += l * l;
        c[0] = c[1] = c[2] = 0.0;
    }
}

/* How many of pixels (largest term first) the look can keep when its
 * first batch took first seconds of budget; the dropped ones get no
 * more samples. */
static int within_budget(const uint32_t *pixels, int count, double first, double budget,
                         uint32_t *spp)
{
    double whole = first * MF_LOOK_BATCHES;
    if (!(whole > budget))
        return count;
    int keep = (int)((double)count * budget / whole);
    keep = keep < 1 ? 1 : keep;
    for (int i = keep; i < count; i++)
        spp[pixels[i]] = 0;
    return keep;
}

/* The look's per-pixel arrays, NAN where it does not look. */
static int alloc_look(struct mf_engine_prep *prep, size_t n)
{
    free(prep->look_mean);
    free(prep->look_var);
    prep->look_mean = malloc(n * sizeof(float));
    prep->look_var = malloc(n * sizeof(float));
    if (prep->look_mean == NULL || prep->look_var == NULL)
        return MF_ENOMEM;
    for (size_t p = 0; p < n; p++)
        prep->look_mean[p] = prep->look_var[p] = NAN;
    return 0;
}

int mf_look_render(const struct mf_scene *scene, const struct mf_bvh *bvh,
                   const struct mf_engine_options *opt, const struct mf_mlt_setup *setup,
                   int threads, const uint32_t *pixels, int count, double budget,
                   struct mf_engine_prep *prep, struct mf_look_result *out)
{
    double t0 = mf_clock_now();
    memset(out, 0, sizeof(*out));
    size_t n = (size_t)prep->width * (size_t)prep->height;
    struct mf_film film;
    int rc = mf_film_init(&film, prep->width, prep->height);
    if (rc < 0)
        return rc;
    const int full = count; /* the sums' layout */
    uint32_t *spp = calloc(n, sizeof(uint32_t));
    double *sums = calloc(2 * (size_t)count, sizeof(double));
    rc = spp && sums ? alloc_look(prep, n) : MF_ENOMEM;
    struct mf_runner_options ro;
    mf_runner_options_init(&ro);
    ro.algo = MF_ALGO_PT;
    ro.threads = threads;
    ro.max_depth = setup->max_depth;
    ro.rr_depth = setup->rr_depth;
    ro.keep_all = opt->keep_all;
    ro.pixel_spp = spp;
    for (int i = 0; i < count && rc == 0; i++)
        spp[pixels[i]] = MF_LOOK_SPP;
    for (int b = 0; b < MF_LOOK_BATCHES && rc == 0; b++) {
        struct mf_runner_result res;
        ro.seed = mf_rng_hash3(opt->seed, 0x10cu, (uint64_t)b);
        rc = mf_runner_render(scene, bvh, &ro, &film, &res);
        out->samples += res.samples;
        if (rc == 0)
            take_batch(&film, pixels, count, sums, sums + full);
        if (b == 0 && rc == 0)
            count = within_budget(pixels, count, mf_clock_now() - t0, budget, spp);
    }
    for (int i = 0; i < count && rc == 0; i++) {
        double m = sums[i] / MF_LOOK_BATCHES, v = mf_direct_mean_variance(sums[i], sums[full + i]);
        float fm = (float)m, fv = (float)v;
        prep->look_mean[pixels[i]] = fm;
        prep->look_var[pixels[i]] = fv;
        /* from the stored floats, as mf_conv_error reads them */
        out->known += mf_conv_look_knows(fm, fv);
    }
    out->pixels = rc == 0 ? count : 0;
    out->seconds = mf_clock_now() - t0;
    free(spp);
    free(sums);
    mf_film_close(&film);
    return rc;
}

int mf_look_take(const double *const *films, const uint64_t *mutations, int groups,
                 const struct mf_scene *scene, const struct mf_bvh *bvh,
                 const struct mf_engine_options *opt, const struct mf_mlt_setup *setup, int threads,
                 double budget, struct mf_engine_prep *prep, struct mf_look_result *out)
{
    memset(out, 0, sizeof(*out));
    uint32_t pixels[MF_CONV_LOOK_MAX];
    double before;
    int count =
        mf_stop_window_pixels(films, mutations, groups, prep, MF_CONV_LOOK_MAX, pixels, &before);
    if (count == 0)
        return 0;
    int rc = mf_look_render(scene, bvh, opt, setup, threads, pixels, count, budget, prep, out);
    out->est_relmse_before = before;
    if (rc < 0) {
        free(prep->look_mean);
        free(prep->look_var);
        prep->look_mean = prep->look_var = NULL;
        out->pixels = 0;
    }
    return rc;
}

void mf_look_report(const struct mf_look_result *look, struct mf_engine_result *res)
{
    if (look->pixels == 0)
        return;
    res->look_pixels = look->pixels;
    res->look_known = look->known;
    res->look_seconds = look->seconds;
    res->est_relmse_unlooked = look->est_relmse_before;
}
