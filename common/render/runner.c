#include "render/runner.h"

#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "base/clock.h"
#include "base/error.h"

struct shared {
    const struct mf_scene *scene;
    const struct mf_bvh *bvh;
    const struct mf_runner_options *opt;
    struct mf_pt_options pt;
    struct mf_bdpt_options bdpt;
    atomic_int next_row;
    atomic_int rows_done;
    atomic_int error;
};

/* Cache-line aligned: the counters each thread bumps on every ray must not
 * share a line with a neighbour's. */
struct worker {
    _Alignas(64) pthread_t thread;
    struct shared *sh;
    struct mf_film film;
    struct mf_path_ctx ctx;
    uint64_t samples, ticks;
};

void mf_runner_options_init(struct mf_runner_options *opt)
{
    memset(opt, 0, sizeof(*opt));
    opt->algo = MF_ALGO_PT;
    opt->spp = 16;
    opt->max_depth = -1;
    opt->rr_depth = -1;
    opt->mis = MF_MIS_POWER;
    opt->only_s = opt->only_t = -1;
}

int mf_runner_cpu_count(void)
{
    long n = sysconf(_SC_NPROCESSORS_ONLN);
    return n > 0 ? (int)n : 1;
}

static int isqrt(int n)
{
    int k = (int)sqrt((double)n);
    while (k * k > n)
        k--;
    while ((k + 1) * (k + 1) <= n)
        k++;
    return k;
}

static int render_row(struct worker *w, struct mf_bdpt *bdpt, struct mf_splats *splats, int y)
{
    const struct shared *sh = w->sh;
    const struct mf_camera *cam = &sh->scene->camera;
    for (int x = 0; x < cam->width; x++) {
        uint64_t pixel = (uint64_t)y * (uint64_t)cam->width + (uint64_t)x;
        int n = sh->opt->pixel_spp ? (int)sh->opt->pixel_spp[pixel] : sh->opt->spp;
        int k = sh->opt->pixel_spp ? isqrt(n) : 0;
        for (int i = 0; i < n; i++) {
            union {
                struct mf_sampler base;
                struct mf_independent_sampler is;
                struct mf_sobol_sampler ss;
            } smp;
            float rx, ry;
            if (sh->opt->sampler == MF_SAMPLER_SOBOL) {
                mf_sobol_sampler_init(&smp.ss, sh->opt->seed, pixel, (uint32_t)i, (uint32_t)n);
                rx = mf_sampler_next(&smp.base, MF_STREAM_CAMERA);
                ry = mf_sampler_next(&smp.base, MF_STREAM_CAMERA);
            } else {
                mf_independent_sampler_init(&smp.is,
                                            mf_rng_hash3(sh->opt->seed, pixel, (uint64_t)i));
                rx = mf_sampler_next(&smp.base, MF_STREAM_CAMERA);
                ry = mf_sampler_next(&smp.base, MF_STREAM_CAMERA);
                if (i < k * k) {
                    rx = ((float)(i % k) + rx) / (float)k;
                    ry = ((float)(i / k) + ry) / (float)k;
                }
            }
            rx += (float)x;
            ry += (float)y;
            if (bdpt == NULL) {
                /* Into the pixel itself (rx may round up to x + 1): the
                 * row is this thread's alone. */
                struct mf_rgb l = mf_pt_radiance(&w->ctx, &smp.base, rx, ry, &sh->pt);
                mf_film_splat_pixel(&w->film, x, y, l);
            } else {
                int rc = mf_bdpt_sample(bdpt, &w->ctx, &smp.base, rx, ry, splats);
                if (rc < 0)
                    return rc;
                mf_film_splat_all(&w->film, splats, 1.0f);
            }
            w->samples++;
        }
    }
    return 0;
}

static void *on_worker_start(void *arg)
{
    struct worker *w = arg;
    struct shared *sh = w->sh;
    uint64_t t0 = mf_bvh_ticks();
    struct mf_bdpt *bdpt = NULL;
    struct mf_splats splats = {0};
    int rc = 0;
    if (sh->opt->algo == MF_ALGO_BDPT)
        rc = mf_bdpt_create(&bdpt, &sh->bdpt);
    int height = sh->scene->camera.height;
    while (rc == 0) {
        int y = atomic_fetch_add(&sh->next_row, 1);
        if (y >= height)
            break;
        rc = render_row(w, bdpt, &splats, y);
        atomic_fetch_add(&sh->rows_done, 1);
    }
    if (rc < 0) {
        atomic_store(&sh->error, rc);
        atomic_store(&sh->next_row, height);
    }
    mf_splats_close(&splats);
    mf_bdpt_destroy(bdpt);
    w->ticks = mf_bvh_ticks() - t0;
    return NULL;
}

static void setup(struct shared *sh, const struct mf_scene *scene, const struct mf_bvh *bvh,
                  const struct mf_runner_options *opt)
{
    memset(sh, 0, sizeof(*sh));
    sh->scene = scene;
    sh->bvh = bvh;
    sh->opt = opt;
    int max_depth = opt->max_depth >= 0 ? opt->max_depth : scene->integrator.max_depth;
    int rr_depth = opt->rr_depth >= 0 ? opt->rr_depth : scene->integrator.rr_depth;
    sh->pt.max_depth = max_depth;
    sh->pt.min_depth = opt->min_depth;
    sh->pt.rr_depth = rr_depth;
    sh->bdpt.max_depth = max_depth;
    sh->bdpt.min_depth = opt->min_depth;
    sh->bdpt.rr_depth = rr_depth;
    sh->bdpt.mis = opt->mis;
    sh->bdpt.only_s = opt->only_s;
    sh->bdpt.only_t = opt->only_t;
    sh->bdpt.skip_s0 = !opt->keep_all && !mf_scene_has_hittable_light(scene);
    sh->pt.caustic_pass = sh->bdpt.caustic_pass = opt->caustic_pass;
}

static void wait_for_rows(struct shared *sh, const struct mf_runner_options *opt, int height)
{
    while (atomic_load(&sh->rows_done) < height && atomic_load(&sh->error) == 0) {
        if (opt->progress)
            opt->progress(opt->user, (double)atomic_load(&sh->rows_done) / height);
        struct timespec ts = {0, 100 * 1000 * 1000};
        nanosleep(&ts, NULL);
    }
    if (opt->progress && atomic_load(&sh->error) == 0)
        opt->progress(opt->user, 1.0);
}

int mf_runner_render(const struct mf_scene *scene, const struct mf_bvh *bvh,
                     const struct mf_runner_options *opt, struct mf_film *film,
                     struct mf_runner_result *res)
{
    if ((opt->spp <= 0 && opt->pixel_spp == NULL) || film->width != scene->camera.width ||
        film->height != scene->camera.height)
        return MF_EINVAL;
    struct shared sh;
    setup(&sh, scene, bvh, opt);
    int n = opt->threads > 0 ? opt->threads : mf_runner_cpu_count();
    struct worker *ws = aligned_alloc(64, (size_t)n * sizeof(*ws));
    if (ws == NULL)
        return MF_ENOMEM;
    memset(ws, 0, (size_t)n * sizeof(*ws));
    double t0 = mf_clock_now();
    int started = 0, rc = 0, in_place = opt->algo == MF_ALGO_PT;
    for (; started < n; started++) {
        struct worker *w = &ws[started];
        w->sh = &sh;
        w->ctx.scene = scene;
        w->ctx.bvh = bvh;
        w->ctx.stats.profile = opt->profile;
        /* A path-traced sample adds to its own pixel only, and each row is
         * one thread's, so PT threads share the film (a view with a
         * nonfinite count of its own): no film of the whole image per
         * thread to clear and add, which cost more than a sparse pass's
         * samples on a large film. BDPT's light paths splat anywhere. */
        if (in_place)
            w->film = (struct mf_film){film->width, film->height, film->rgb, 0};
        else if ((rc = mf_film_init(&w->film, film->width, film->height)) < 0)
            break;
        if (pthread_create(&w->thread, NULL, on_worker_start, w) != 0) {
            if (!in_place)
                mf_film_close(&w->film);
            rc = MF_ENOMEM;
            break;
        }
    }
    if (rc < 0)
        atomic_store(&sh.error, rc);
    else if (opt->progress)
        wait_for_rows(&sh, opt, scene->camera.height);
    memset(res, 0, sizeof(*res));
    for (int i = 0; i < started; i++) {
        pthread_join(ws[i].thread, NULL);
        if (in_place) {
            film->nonfinite += ws[i].film.nonfinite;
        } else {
            mf_film_add(film, &ws[i].film);
            mf_film_close(&ws[i].film);
        }
        res->samples += ws[i].samples;
        res->rays += ws[i].ctx.stats.rays;
        res->embree_ticks += ws[i].ctx.stats.embree_ticks;
        res->thread_ticks += ws[i].ticks;
    }
    res->seconds = mf_clock_now() - t0;
    res->nonfinite = film->nonfinite;
    free(ws);
    return rc < 0 ? rc : atomic_load(&sh.error);
}
