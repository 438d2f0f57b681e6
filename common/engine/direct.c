#include "engine/direct.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/clock.h"
#include "base/error.h"
#include "base/rng.h"
#include "render/runner.h"

double mf_direct_luminance(const double *c)
{
    return 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
}

static void mark(const struct mf_camera *cam, double x, double y, double value, double *spread)
{
    if (!(x >= 0.0 && x < cam->width && y >= 0.0 && y < cam->height))
        return;
    size_t p = (size_t)y * (size_t)cam->width + (size_t)x;
    spread[p] = fmax(spread[p], value);
}

/* Marks the pixels an emitter's projected outline (n points x, y in
 * raster space, closed) passes through, at half-pixel steps; or, when its
 * bounding box covers at most 4 pixels, every pixel of the box. */
static void mark_outline(const struct mf_camera *cam, const double *x, const double *y, int n,
                         double value, double *spread)
{
    double x0 = x[0], x1 = x[0], y0 = y[0], y1 = y[0];
    for (int k = 1; k < n; k++) {
        x0 = fmin(x0, x[k]);
        x1 = fmax(x1, x[k]);
        y0 = fmin(y0, y[k]);
        y1 = fmax(y1, y[k]);
    }
    if (x1 < 0.0 || y1 < 0.0 || x0 >= cam->width || y0 >= cam->height)
        return;
    if ((x1 - x0) * (y1 - y0) <= 4.0) {
        /* Clipped to the frame: a sliver can be small in area and still
         * span far more than the image. */
        double ya = fmax(floor(y0), 0.0), yb = fmin(y1, cam->height - 1.0);
        double xa = fmax(floor(x0), 0.0), xb = fmin(x1, cam->width - 1.0);
        for (double yy = ya; yy <= yb; yy += 1.0)
            for (double xx = xa; xx <= xb; xx += 1.0)
                mark(cam, xx, yy, value, spread);
        return;
    }
    for (int k = 0; k < n; k++) {
        double ax = x[k], ay = y[k], bx = x[(k + 1) % n], by = y[(k + 1) % n];
        /* Steps of half a pixel, clipped to a frame's worth of steps. */
        double len = fmax(fabs(bx - ax), fabs(by - ay));
        double steps = fmin(ceil(2.0 * len), 4.0 * (cam->width + cam->height));
        for (double t = 0.0; t <= steps; t += 1.0) {
            double f = steps > 0.0 ? t / steps : 0.0;
            mark(cam, ax + f * (bx - ax), ay + f * (by - ay), value, spread);
        }
    }
}

enum { SPHERE_OUTLINE = 64 };

/* A sphere's silhouette from the camera, projected: the circle where the
 * rays from the pinhole touch it, as SPHERE_OUTLINE points (the chords
 * stay within a pixel of the curve up to a radius of about 800 pixels).
 * 0 when the pinhole is inside the sphere or the circle crosses the
 * pinhole's plane. */
static int sphere_outline(const struct mf_camera *cam, const struct mf_sphere *sp, double *x,
                          double *y)
{
    struct mf_v3 to_eye = mf_v3_sub(cam->position, sp->center);
    double d = (double)mf_v3_length(to_eye), r = (double)sp->radius;
    if (!(d > r) || !(r > 0.0))
        return 0;
    struct mf_frame f = mf_frame_from_normal(mf_v3_scale(to_eye, (float)(1.0 / d)));
    struct mf_v3 c = mf_v3_add(sp->center, mf_v3_scale(f.n, (float)(r * r / d)));
    double rho = r * sqrt(1.0 - (r / d) * (r / d));
    for (int k = 0; k < SPHERE_OUTLINE; k++) {
        double a = 2.0 * M_PI * k / SPHERE_OUTLINE;
        struct mf_v3 q = mf_v3_add(c, mf_v3_add(mf_v3_scale(f.s, (float)(rho * cos(a))),
                                                mf_v3_scale(f.t, (float)(rho * sin(a)))));
        if (!mf_camera_project(cam, q, &x[k], &y[k]))
            return 0;
    }
    return 1;
}

/* Where an emitter seen directly can only partly cover a pixel: along the
 * projected edges of emitting triangles and the silhouettes of emitting
 * spheres, and over the whole footprint of an emitter smaller than a few
 * pixels. Each such pixel gets a spread of half the emitter's luminance
 * (a pixel half covered). This finds lights far smaller than a pixel,
 * which a few pilot samples would miss: on ../shared/scenes/veach-mis at
 * 192x108 the smallest sphere light covers parts of four pixels, and
 * left to the pilot two of them were dark there, so roulette sampled them
 * in one batch of eight and they read 0 in most runs (the emitters' pixels
 * 4.6 % short of BDPT's). */
static void mark_emitter_edges(const struct mf_scene *scene, double *spread)
{
    const struct mf_camera *cam = &scene->camera;
    double x[SPHERE_OUTLINE], y[SPHERE_OUTLINE];
    for (size_t i = 0; i < scene->light_count; i++) {
        const struct mf_light *l = &scene->lights[i];
        double value = 0.5 * (double)mf_rgb_luminance(l->radiance);
        if (!(value > 0.0))
            continue;
        if (l->type == MF_LIGHT_TRIANGLE) {
            const uint32_t *tri = scene->indices + 3 * (size_t)l->prim;
            int ok = 1;
            for (int k = 0; k < 3 && ok; k++)
                ok = mf_camera_project(cam, scene->positions[tri[k]], &x[k], &y[k]);
            if (ok) /* else it crosses the pinhole's plane: left to the pilot */
                mark_outline(cam, x, y, 3, value, spread);
        } else if (l->type == MF_LIGHT_SPHERE && l->prim < scene->sphere_count) {
            if (sphere_outline(cam, &scene->spheres[l->prim], x, y))
                mark_outline(cam, x, y, SPHERE_OUTLINE, value, spread);
        }
    }
}

/* Where the pilot's black meets its light: every pixel in a 3 x 3 block
 * that holds both a pixel black in the pilot and one that was not gets a
 * spread of half the block's brightest pilot luminance, as an emitter's
 * edge does. This is the edge of what mark_emitter_edges cannot project:
 * an infinite light (the sky through a window) and any emitter the
 * pilot saw. A pixel black in the pilot beside a lit one may see the
 * light over a sliver of its area; left to roulette, it is sampled in a
 * share q of the batches, and its rare hit at weight 1 / q leaves a
 * variance that 8 batches cannot estimate (mostly 0, once large). Both
 * sides of the edge get extra samples (Neyman allocation); the dark side
 * is no longer dark, so it is sampled in every batch. Only for a scene
 * with an environment: triangle lights' edges are projected exactly, and
 * on the demo box marking their pilot edges too (a ring of pixels fully
 * lit or fully dark) spread the extra samples thinner and raised the
 * pass's variance from 0.012 to 0.020 (test_direct). */
static void mark_pilot_edges(int width, int height, const double *pilot, const unsigned char *dark,
                             double *spread)
{
    for (int y = 0; y < height; y++) {
        for (int x = 0; x < width; x++) {
            int n_dark = 0, n_lit = 0;
            double hi = 0.0;
            for (int yy = y > 0 ? y - 1 : 0; yy <= y + 1 && yy < height; yy++) {
                for (int xx = x > 0 ? x - 1 : 0; xx <= x + 1 && xx < width; xx++) {
                    size_t r = (size_t)yy * (size_t)width + (size_t)xx;
                    n_dark += dark[r];
                    n_lit += !dark[r];
                    hi = fmax(hi, pilot[r]);
                }
            }
            size_t p = (size_t)y * (size_t)width + (size_t)x;
            if (n_dark > 0 && n_lit > 0)
                spread[p] = fmax(spread[p], 0.5 * hi);
        }
    }
}

/* The emitters seen directly (and optionally direct light).
 *
 * A pilot of two independent 2-spp images measures each pixel's spread;
 * the pass proper then gives every pixel direct_spp / 8 samples per batch
 * plus, where the pilot saw a spread (an emitter's edge, a light smaller
 * than a pixel: see mark_emitter_edges), extra samples in proportion to
 * it (Neyman allocation),
 * stratified in the pixel, as many extra samples in all as the base. The
 * pass proper uses fresh samples, so choosing from the pilot biases
 * nothing; its 8 independent batches give the image mean a standard
 * error and each pixel a variance (mf_direct_batch_variance).
 *
 * A pixel that was black in every pilot sample and lies on no edge (an
 * emitter's, or where the pilot's black meets its light: mark_pilot_edges)
 * almost surely sees no emitter; it is still sampled, so that one
 * that does is not lost, but only in a share q of the batches (chosen by
 * a hash of the seed, the batch and the pixel) and weighted by 1 / q:
 * Russian roulette keeps its estimate unbiased at q of the cost. Without
 * it a megapixel frame spent seconds of an 8-s budget here (36 camera rays
 * per pixel). With a time budget, the pass proper is also held to about
 * DIRECT_SHARE of it at the pilot's speed, by lowering q, then the
 * samples per batch (never below one). */
enum { DIRECT_BATCHES = MF_DIRECT_BATCHES, DIRECT_PILOT_SPP = 2, DIRECT_MAX_PIXEL_SPP = 8192 };
#define DIRECT_SHARE 0.1
#define DIRECT_MIN_Q (1.0 / 64.0)

/* Whether a dark pixel takes part in batch b (probability q). */
static int dark_pixel_sampled(uint64_t seed, int b, size_t p, double q)
{
    return mf_rng_hash_unit(seed, 0xd3u + (uint64_t)b, p) < q;
}

/* Samples per batch (base), the dark pixels' share q, and the pixels'
 * spp for a batch in which every dark pixel is sampled. The extra samples
 * for spread pixels number base x pixels in all (the pilot's Neyman
 * allocation), fewer only when the time budget binds. */
static void direct_plan(const struct mf_engine_options *opt, const double *spread,
                        const unsigned char *dark, size_t pixels, double rate, uint32_t *spp,
                        uint32_t *base_out, double *q_out)
{
    uint32_t base =
        opt->direct_spp / DIRECT_BATCHES > 0 ? (uint32_t)(opt->direct_spp / DIRECT_BATCHES) : 1;
    size_t n_dark = 0;
    double total = 0.0;
    for (size_t p = 0; p < pixels; p++) {
        total += spread[p];
        n_dark += dark[p];
    }
    double q = 1.0 / DIRECT_BATCHES, lit = (double)(pixels - n_dark);
    double extra = (double)base * (double)pixels; /* extra camera rays per batch */
    if (opt->time_budget > 0.0 && rate > 0.0) {
        /* Camera rays per batch: base on the lit pixels, q base on the dark
         * ones, and the extra. */
        double allowed = DIRECT_SHARE * opt->time_budget * rate / DIRECT_BATCHES;
        double spent = base * (lit + q * (double)n_dark);
        while (q > DIRECT_MIN_Q && spent + extra > allowed) {
            q /= 2.0;
            spent = base * (lit + q * (double)n_dark);
        }
        while (spent + extra > allowed) {
            extra = fmin(fmax(allowed - spent, spent), (double)base * (double)pixels);
            if (spent + extra <= allowed || base == 1)
                break;
            base /= 2;
            spent = base * (lit + q * (double)n_dark);
        }
    }
    double per_spread = extra / (total > 0.0 ? total : 1.0);
    for (size_t p = 0; p < pixels; p++) {
        double e = floor(per_spread * spread[p] + 0.5);
        spp[p] = base + (uint32_t)fmin(e, (double)(DIRECT_MAX_PIXEL_SPP - base));
    }
    *base_out = base;
    *q_out = q;
}

/* A dark pixel left out of a batch counts as 0 there and 1 / q times its
 * value where sampled, so its batches stay independent, identically
 * distributed and unbiased, and the variance of their mean is still the
 * sample variance over 8. */

double mf_direct_mean_variance(double sum, double sum2)
{
    const double n = DIRECT_BATCHES, mean = sum / n;
    return fmax(sum2 - n * mean * mean, 0.0) / (n - 1.0) / n;
}

void mf_direct_batch_variance(const double *s1, const double *s2, size_t pixels, float *var)
{
    for (size_t p = 0; p < pixels; p++)
        var[p] = (float)mf_direct_mean_variance(s1[p], s2[p]);
}

int mf_direct_pass(const struct mf_scene *scene, const struct mf_bvh *bvh,
                   const struct mf_engine_options *opt, int threads, struct mf_engine_prep *prep)
{
    struct mf_film film;
    int rc = mf_film_init(&film, scene->camera.width, scene->camera.height);
    if (rc < 0)
        return rc;
    size_t pixels = (size_t)film.width * (size_t)film.height, n = pixels * 3;
    /* Per pixel: the pilot's spread, then the sum and the sum of squares of
     * the batches' luminances, then the pilot's mean luminance. */
    double *spread = calloc(4 * pixels, sizeof(double));
    uint32_t *spp = malloc(pixels * sizeof(uint32_t) * 2);
    unsigned char *dark = malloc(pixels);
    if (spread == NULL || spp == NULL || dark == NULL) {
        rc = MF_ENOMEM;
        goto done;
    }
    uint32_t *batch_spp = spp + pixels;
    double *lsum = spread + pixels, *lsum2 = lsum + pixels, *pilot = lsum2 + pixels;
    struct mf_runner_options ro;
    mf_runner_options_init(&ro);
    ro.algo = MF_ALGO_PT;
    ro.threads = threads;
    ro.max_depth = opt->separate_direct ? 1 : 0;
    ro.spp = DIRECT_PILOT_SPP;
    struct mf_runner_result res;
    double t0 = mf_clock_now();
    uint64_t pilot_samples = 0;
    for (int b = 0; b < 2 && rc == 0; b++) {
        memset(film.rgb, 0, n * sizeof(double));
        ro.seed = mf_rng_hash3(opt->seed, 0xd2u, (uint64_t)b);
        rc = mf_runner_render(scene, bvh, &ro, &film, &res);
        for (size_t p = 0; p < pixels && rc == 0; p++) {
            double l = mf_direct_luminance(film.rgb + 3 * p);
            if (b == 0) {
                spread[p] = l;
                dark[p] = !(l > 0.0);
            } else {
                pilot[p] = 0.5 * (l + spread[p]);
                spread[p] = fabs(l - spread[p]);
                dark[p] = dark[p] && !(l > 0.0);
            }
        }
        pilot_samples += res.samples;
    }
    if (rc < 0)
        goto done;
    prep->direct_samples += pilot_samples;
    double rate = (double)pilot_samples / fmax(mf_clock_now() - t0, 1e-6);
    mark_emitter_edges(scene, spread);
    if (scene->env_count > 0)
        mark_pilot_edges(film.width, film.height, pilot, dark, spread);
    for (size_t p = 0; p < pixels; p++)
        dark[p] = dark[p] && spread[p] == 0.0;
    uint32_t base;
    double q;
    direct_plan(opt, spread, dark, pixels, rate, spp, &base, &q);
    for (size_t p = 0; p < pixels; p++)
        prep->direct_refined += spp[p] > base;
    ro.pixel_spp = batch_spp;
    double sum = 0.0, sum2 = 0.0;
    for (int b = 0; b < DIRECT_BATCHES && rc == 0; b++) {
        for (size_t p = 0; p < pixels; p++)
            batch_spp[p] = !dark[p] || dark_pixel_sampled(opt->seed, b, p, q) ? spp[p] : 0;
        memset(film.rgb, 0, n * sizeof(double));
        ro.seed = mf_rng_hash3(opt->seed, 0xd1u, (uint64_t)b);
        rc = mf_runner_render(scene, bvh, &ro, &film, &res);
        prep->direct_samples += res.samples;
        double lum = 0.0;
        for (size_t p = 0; p < pixels; p++) {
            if (batch_spp[p] == 0)
                continue; /* a dark pixel left out of this batch: it adds 0 */
            double w = 1.0 / ((double)spp[p] * (dark[p] ? q : 1.0)), *c = film.rgb + 3 * p;
            double l = mf_direct_luminance(c) * w;
            lum += l;
            lsum[p] += l;
            lsum2[p] += l * l;
            for (int k = 0; k < 3; k++)
                prep->direct[3 * p + (size_t)k] += (float)(c[k] * w / DIRECT_BATCHES);
        }
        lum /= (double)pixels;
        sum += lum;
        sum2 += lum * lum;
    }
    prep->direct_mean_se = sqrt(mf_direct_mean_variance(sum, sum2));
    if (rc == 0 && prep->direct_var)
        mf_direct_batch_variance(lsum, lsum2, pixels, prep->direct_var);
done:
    free(spread);
    free(spp);
    free(dark);
    mf_film_close(&film);
    return rc;
}
