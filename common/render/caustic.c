#include "render/caustic.h"

#include <math.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>

#include "base/clock.h"
#include "base/error.h"
#include "base/fanout.h"
#include "base/rng.h"
#include "render/bsdf.h"
#include "render/caustic_map.h"
#include "render/light.h"
#include "render/pt.h"
#include "render/ray.h"
#include "render/surface.h"

enum { TILE = 16 };

/* The bias model behind the bound: the kernel's bias grows as r^p with
 * p >= 1 (p = 2 where the irradiance is smooth, p = 1 at an edge), so the
 * bias at r is at most the difference between r and r / sqrt(2) divided by
 * 1 - 2^(-1/2), the p = 1 case. */
#define BIAS_FACTOR (1.0 / (1.0 - 0.70710678118654752))

/* One thread's scratch for one iteration. */
struct scratch {
    struct caustic_map map;
    struct caustic_visible *vis;
    size_t vis_count;
    struct mf_path_ctx ctx;
};

struct group {
    double *film; /* pixels x RGB: sum over iterations at radius r */
    double *diff; /* tiles: luminance sum of (at r) - (at r / sqrt(2)) */
    uint64_t stored, visible, nonfinite;
    int iterations;
};

struct pass {
    const struct mf_scene *scene;
    const struct mf_caustic_options *opt;
    int width, height, tiles_x, tiles_y;
    struct group *groups;
    double radius; /* this round's */
    int iteration;
    atomic_int next, error;
    double cpu; /* CPU seconds of the rounds so far, all threads */
    struct scratch *scratch;
};

void mf_caustic_options_init(struct mf_caustic_options *opt)
{
    memset(opt, 0, sizeof(*opt));
    opt->max_depth = 64;
    opt->rr_depth = 5;
    opt->groups = 8;
    opt->iterations = 64;
    opt->photons = 100000;
    opt->alpha = MF_CAUSTIC_ALPHA;
    opt->threads = 1;
}

uint64_t mf_caustic_photons_for(uint64_t pixels)
{
    return pixels < 10000 ? 10000 : pixels > 100000 ? 100000 : pixels;
}

/* Follows a camera ray through delta vertices; fills *v and returns 1 at
 * the first non-delta hit behind at least one of them. */
static int trace_camera(const struct mf_scene *s, const struct mf_bvh *bvh, int max_depth, float rx,
                        float ry, struct mf_rng *rng, struct mf_trace_stats *stats,
                        struct caustic_visible *v)
{
    struct mf_v3 o = s->camera.position, dir = mf_camera_direction(&s->camera, rx, ry);
    struct mf_rgb beta = mf_rgb(1, 1, 1);
    float dist = 0.0f;
    for (int k = 1; k <= max_depth; k++) {
        struct mf_hit hit;
        if (!mf_bvh_intersect(bvh, o, dir, INFINITY, &hit, stats))
            return 0;
        dist += hit.t * mf_v3_length(dir);
        struct mf_material scratch;
        const struct mf_material *mat = mf_surface_material(s, &hit, &scratch);
        struct mf_frame fr = mf_surface_frame(s, &hit);
        struct mf_v3 wo = mf_frame_to_local(&fr, mf_v3_neg(dir));
        if (!mf_bsdf_is_delta(mat)) {
            if (k < 2)
                return 0;
            *v = (struct caustic_visible){.p = hit.p,
                                          .n = hit.n,
                                          .frame = fr,
                                          .wo_local = wo,
                                          .beta = beta,
                                          .mat = *mat,
                                          .depth = k,
                                          .dist = dist};
            return 1;
        }
        struct mf_bsdf_sample bs;
        float u1 = mf_rng_next_float(rng), u2 = mf_rng_next_float(rng);
        float uc = mf_rng_next_float(rng);
        if (!mf_bsdf_sample(mat, wo, u1, u2, uc, MF_TRANSPORT_RADIANCE, &bs) || !(bs.pdf > 0.0f))
            return 0;
        beta = mf_rgb_mul(beta, mf_rgb_scale(bs.f, fabsf(bs.wi.z) / bs.pdf));
        if (mf_rgb_is_black(beta))
            return 0;
        dir = mf_frame_to_world(&fr, bs.wi);
        o = mf_ray_offset(hit.p, hit.n, hit.err, dir);
    }
    return 0;
}

static double luminance(struct mf_rgb c)
{
    return 0.2126 * (double)c.r + 0.7152 * (double)c.g + 0.0722 * (double)c.b;
}

/* Camera rays through rows row0, row0 + step, ... (every row in a pass;
 * a subset of them when a round is measured), one jittered ray per pixel;
 * fills sc->vis with those that reach a surface to gather on. */
static void camera_rays(const struct pass *ps, struct scratch *sc, struct mf_rng *rng, int row0,
                        int step)
{
    const struct mf_scene *s = ps->scene;
    sc->vis_count = 0;
    for (int y = row0; y < ps->height; y += step)
        for (int x = 0; x < ps->width; x++) {
            struct caustic_visible *v = &sc->vis[sc->vis_count];
            float rx = (float)x + mf_rng_next_float(rng), ry = (float)y + mf_rng_next_float(rng);
            if (trace_camera(s, sc->ctx.bvh, ps->opt->max_depth, rx, ry, rng, &sc->ctx.stats, v)) {
                v->pixel = (uint32_t)(y * ps->width + x);
                sc->vis_count++;
            }
        }
}

static int trace_photons(const struct pass *ps, struct scratch *sc, struct mf_rng *rng)
{
    sc->map.count = 0;
    for (uint64_t i = 0; i < ps->opt->photons; i++) {
        int rc = caustic_map_trace(&sc->map, ps->scene, sc->ctx.bvh, ps->opt, rng, &sc->ctx.stats);
        if (rc < 0)
            return rc;
    }
    return 0;
}

/* The gather at every visible point, into gr's film and tile differences
 * (the photons' grid built for ps->radius). */
static void gather_all(const struct pass *ps, const struct scratch *sc, struct group *gr)
{
    double r = ps->radius, norm = 1.0 / (M_PI * r * r * (double)ps->opt->photons);
    double norm_in = 2.0 * norm; /* the kernel at r / sqrt(2) */
    for (size_t i = 0; i < sc->vis_count; i++) {
        const struct caustic_visible *v = &sc->vis[i];
        struct mf_rgb in,
            c = caustic_map_gather(&sc->map, v, r, r * 0.70710678118654752, ps->opt, &in);
        c = mf_rgb_mul(c, v->beta);
        in = mf_rgb_mul(in, v->beta);
        if (!mf_rgb_is_finite(c) || !mf_rgb_is_finite(in)) {
            gr->nonfinite++;
            continue;
        }
        double *px = gr->film + 3 * (size_t)v->pixel;
        px[0] += (double)c.r * norm;
        px[1] += (double)c.g * norm;
        px[2] += (double)c.b * norm;
        int tx = (int)(v->pixel % (uint32_t)ps->width) / TILE;
        int ty = (int)(v->pixel / (uint32_t)ps->width) / TILE;
        gr->diff[ty * ps->tiles_x + tx] += luminance(c) * norm - luminance(in) * norm_in;
    }
}

/* One iteration of group g: camera rays (one per pixel, jittered), the
 * photons, and the gather into the group's film and tile differences. */
static int run_iteration(struct pass *ps, struct scratch *sc, int g)
{
    struct group *gr = &ps->groups[g];
    struct mf_rng rng;
    mf_rng_seed(&rng, mf_rng_hash3(ps->opt->seed, 0xca5u, (uint64_t)g), (uint64_t)ps->iteration);
    camera_rays(ps, sc, &rng, 0, 1);
    sc->map.count = 0;
    if (sc->vis_count == 0)
        return 0;
    int rc = trace_photons(ps, sc, &rng);
    if (rc == 0)
        rc = caustic_map_build(&sc->map, ps->radius);
    if (rc < 0)
        return rc;
    gather_all(ps, sc, gr);
    gr->stored += sc->map.count;
    gr->visible += sc->vis_count;
    gr->iterations++;
    return 0;
}

struct worker_arg {
    struct pass *pass;
    struct scratch *sc;
    double cpu; /* seconds this thread ran in the round */
};

static void *on_round_start(void *arg)
{
    struct worker_arg *wa = arg;
    struct pass *ps = wa->pass;
    double t0 = mf_clock_thread_cpu();
    for (;;) {
        int g = atomic_fetch_add(&ps->next, 1);
        if (g >= ps->opt->groups || atomic_load(&ps->error) != 0)
            break;
        int rc = run_iteration(ps, wa->sc, g);
        if (rc < 0)
            atomic_store(&ps->error, rc);
    }
    wa->cpu = mf_clock_thread_cpu() - t0;
    return NULL;
}

/* One iteration of every group, the groups spread over the threads. */
static int run_round(struct pass *ps, int threads)
{
    atomic_store(&ps->next, 0);
    struct worker_arg args[MF_FANOUT_MAX];
    int n = threads < MF_FANOUT_MAX ? threads : MF_FANOUT_MAX;
    for (int t = 0; t < n; t++)
        args[t] = (struct worker_arg){ps, &ps->scratch[t], 0.0};
    int ran = mf_fan_out(n, on_round_start, args, sizeof(args[0]));
    for (int t = 0; t < ran; t++)
        ps->cpu += args[t].cpu;
    return atomic_load(&ps->error);
}

/* Two pixel footprints at the mean distance of the surfaces the pass
 * gathers on, from camera rays through the centres of a grid of at most
 * 64 x 64 pixels; 0 when no ray reaches such a surface. */
static double auto_radius(const struct mf_scene *s, const struct mf_bvh *bvh, int max_depth,
                          struct mf_trace_stats *stats, int *hits)
{
    const struct mf_camera *cam = &s->camera;
    int nx = cam->width < 64 ? cam->width : 64, ny = cam->height < 64 ? cam->height : 64;
    struct mf_rng rng;
    mf_rng_seed(&rng, 0xca5ull, 1);
    double sum = 0.0;
    int n = 0;
    for (int y = 0; y < ny; y++)
        for (int x = 0; x < nx; x++) {
            struct caustic_visible v;
            float rx = ((float)x + 0.5f) * (float)cam->width / (float)nx;
            float ry = ((float)y + 0.5f) * (float)cam->height / (float)ny;
            if (trace_camera(s, bvh, max_depth, rx, ry, &rng, stats, &v)) {
                sum += (double)v.dist;
                n++;
            }
        }
    *hits = n;
    if (n == 0)
        return 0.0;
    double footprint = 2.0 * (double)cam->tan_half_y / (double)cam->height;
    return 2.0 * footprint * sum / n;
}

int mf_caustic_has_target(const struct mf_scene *scene, const struct mf_bvh *bvh, int max_depth)
{
    struct mf_trace_stats stats = {0};
    int hits;
    auto_radius(scene, bvh, max_depth, &stats, &hits);
    return hits > 0;
}

static double lum3(const double *c)
{
    return 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
}

/* The image from the groups' films, its errors, and (optionally) each
 * group's image and the bias bound per pixel. */
static void summarize(const struct pass *ps, const float *base, float *image, float *group_images,
                      float *bias, struct mf_caustic_result *res)
{
    int G = ps->opt->groups, iters = ps->groups[0].iterations;
    size_t pixels = (size_t)ps->width * (size_t)ps->height;
    double inv = iters > 0 ? 1.0 / iters : 0.0, gm[256] = {0};
    double noise = 0.0, biasm = 0.0;
    for (size_t p = 0; p < pixels; p++) {
        double m[3] = {0, 0, 0}, lg[256], lm = 0.0, var = 0.0;
        for (int g = 0; g < G; g++) {
            const double *c = ps->groups[g].film + 3 * p;
            for (int k = 0; k < 3; k++) {
                m[k] += c[k] * inv / G;
                if (group_images)
                    group_images[((size_t)g * pixels + p) * 3 + (size_t)k] = (float)(c[k] * inv);
            }
            lg[g] = lum3(c) * inv;
            gm[g] += lg[g] / (double)pixels;
            lm += lg[g] / G;
        }
        for (int g = 0; g < G; g++)
            var += (lg[g] - lm) * (lg[g] - lm);
        for (int k = 0; k < 3; k++)
            image[3 * p + (size_t)k] = (float)m[k];
        double i_full = lm;
        if (base)
            i_full += 0.2126 * (double)base[3 * p] + 0.7152 * (double)base[3 * p + 1] +
                      0.0722 * (double)base[3 * p + 2];
        double denom = i_full * i_full + 0.01;
        noise += var / (G * (G - 1.0)) / denom;
        int tx = (int)(p % (size_t)ps->width) / TILE, ty = (int)(p / (size_t)ps->width) / TILE;
        int t = ty * ps->tiles_x + tx;
        int tw = ps->width - tx * TILE < TILE ? ps->width - tx * TILE : TILE;
        int th = ps->height - ty * TILE < TILE ? ps->height - ty * TILE : TILE;
        double dm = 0.0, dv = 0.0, d[256];
        for (int g = 0; g < G; g++) {
            d[g] = ps->groups[g].diff[t] * inv / (double)(tw * th);
            dm += d[g] / G;
        }
        for (int g = 0; g < G; g++)
            dv += (d[g] - dm) * (d[g] - dm);
        double bound = BIAS_FACTOR * (fabs(dm) + 2.0 * sqrt(dv / (G * (G - 1.0))));
        if (bias)
            bias[p] = (float)bound;
        biasm += bound * bound / denom;
    }
    double mean = 0.0, v = 0.0;
    for (int g = 0; g < G; g++)
        mean += gm[g] / G;
    for (int g = 0; g < G; g++)
        v += (gm[g] - mean) * (gm[g] - mean);
    res->mean = mean;
    res->mean_se = sqrt(v / (G * (G - 1.0)));
    res->noise_relmse = noise / (double)pixels;
    res->bias_relmse = biasm / (double)pixels;
    res->iterations = iters;
    res->stored = res->visible = res->nonfinite = 0;
    for (int g = 0; g < G; g++) {
        res->stored += ps->groups[g].stored;
        res->visible += ps->groups[g].visible;
        res->nonfinite += ps->groups[g].nonfinite;
    }
    res->photons = (uint64_t)iters * (uint64_t)G * ps->opt->photons;
}

static void pass_close(struct pass *ps, int threads)
{
    if (ps->groups)
        for (int g = 0; g < ps->opt->groups; g++) {
            free(ps->groups[g].film);
            free(ps->groups[g].diff);
        }
    if (ps->scratch)
        for (int t = 0; t < threads; t++) {
            caustic_map_close(&ps->scratch[t].map);
            free(ps->scratch[t].vis);
        }
    free(ps->groups);
    free(ps->scratch);
}

static int pass_init(struct pass *ps, const struct mf_scene *scene, const struct mf_bvh *bvh,
                     const struct mf_caustic_options *opt, int threads)
{
    memset(ps, 0, sizeof(*ps));
    ps->scene = scene;
    ps->opt = opt;
    ps->width = scene->camera.width;
    ps->height = scene->camera.height;
    ps->tiles_x = (ps->width + TILE - 1) / TILE;
    ps->tiles_y = (ps->height + TILE - 1) / TILE;
    size_t pixels = (size_t)ps->width * (size_t)ps->height;
    size_t tiles = (size_t)ps->tiles_x * (size_t)ps->tiles_y;
    ps->groups = calloc((size_t)opt->groups, sizeof(*ps->groups));
    ps->scratch = calloc((size_t)threads, sizeof(*ps->scratch));
    if (ps->groups == NULL || ps->scratch == NULL)
        return MF_ENOMEM;
    for (int g = 0; g < opt->groups; g++) {
        ps->groups[g].film = calloc(pixels * 3, sizeof(double));
        ps->groups[g].diff = calloc(tiles, sizeof(double));
        if (ps->groups[g].film == NULL || ps->groups[g].diff == NULL)
            return MF_ENOMEM;
    }
    for (int t = 0; t < threads; t++) {
        ps->scratch[t].vis = malloc(pixels * sizeof(struct caustic_visible));
        ps->scratch[t].ctx = (struct mf_path_ctx){.scene = scene, .bvh = bvh};
        if (ps->scratch[t].vis == NULL)
            return MF_ENOMEM;
    }
    return 0;
}

/* The measured round (mf_caustic_measure): every thread runs sub-rounds
 * of a group of its own, the camera rays on every step-th row and all the
 * photons, and times each part on its own CPU clock, so that the machine's
 * load moves only the share of a core, measured once over the whole
 * window, and not the split between the parts. Each thread first touches
 * the memory its sub-rounds use: a fresh page costs microseconds the
 * first time (the first round pays it for the whole frame), which would
 * otherwise be counted as the camera rays'. */
enum { MEASURE_RAYS = 65536, MEASURE_REPS = 16 };
#define MEASURE_CPU 0.05 /* seconds per thread, unless MEASURE_REPS come first */

struct measure_arg {
    struct pass *pass;
    struct scratch *sc;
    int group, step;
    /* CPU seconds, summed over the sub-rounds: camera rays, photons,
     * their grid, the gather with all of them and with a quarter. */
    double camera, photons, grid, gather, gather_quarter, cpu, wall;
    uint64_t rays, traced;
    double touch, touched; /* the first touch: CPU seconds, bytes */
    int rc;
};

static int measure_rep(struct measure_arg *m, int rep)
{
    const struct pass *ps = m->pass;
    struct scratch *sc = m->sc;
    struct group *gr = &ps->groups[m->group];
    struct mf_rng rng;
    mf_rng_seed(&rng, mf_rng_hash3(ps->opt->seed, 0xc057u, (uint64_t)m->group), (uint64_t)rep);
    int row0 = rep % m->step;
    double t0 = mf_clock_thread_cpu();
    camera_rays(ps, sc, &rng, row0, m->step);
    double t1 = mf_clock_thread_cpu();
    int rc = trace_photons(ps, sc, &rng);
    double t1b = mf_clock_thread_cpu();
    /* The first quarter of the stored photons is a quarter of the density:
     * the gather's cost at two densities splits it into a part per visible
     * point and a part per photon. The quarter goes first, so that the
     * film's first touch is not counted as the photons'. */
    size_t stored = sc->map.count;
    sc->map.count = stored / 4;
    if (rc == 0)
        rc = caustic_map_build(&sc->map, ps->radius);
    if (rc < 0)
        return rc;
    double t2 = mf_clock_thread_cpu();
    gather_all(ps, sc, gr);
    double t3 = mf_clock_thread_cpu();
    sc->map.count = stored;
    if ((rc = caustic_map_build(&sc->map, ps->radius)) < 0)
        return rc;
    double t4 = mf_clock_thread_cpu();
    gather_all(ps, sc, gr);
    double t5 = mf_clock_thread_cpu();
    m->camera += t1 - t0;
    m->photons += t1b - t1;
    m->gather_quarter += t3 - t2;
    m->grid += t4 - t3;
    m->gather += t5 - t4;
    m->rays += (uint64_t)ps->width * (uint64_t)((ps->height - row0 + m->step - 1) / m->step);
    m->traced += ps->opt->photons;
    return 0;
}

static void touch_memory(struct measure_arg *m)
{
    const struct pass *ps = m->pass;
    size_t rows = (size_t)((ps->height + m->step - 1) / m->step);
    size_t vis = rows * (size_t)ps->width * sizeof(struct caustic_visible);
    size_t film = (size_t)ps->width * (size_t)ps->height * 3 * sizeof(double);
    double t0 = mf_clock_thread_cpu();
    memset(m->sc->vis, 0, vis);
    memset(ps->groups[m->group].film, 0, film);
    m->touch = mf_clock_thread_cpu() - t0;
    m->touched = (double)(vis + film);
}

static void *on_measure_start(void *arg)
{
    struct measure_arg *m = arg;
    touch_memory(m);
    double t0 = mf_clock_thread_cpu(), w0 = mf_clock_now();
    for (int rep = 0; rep < MEASURE_REPS && m->rc == 0; rep++) {
        m->rc = measure_rep(m, rep);
        if (mf_clock_thread_cpu() - t0 >= MEASURE_CPU)
            break;
    }
    m->cpu = mf_clock_thread_cpu() - t0;
    m->wall = mf_clock_now() - w0;
    return NULL;
}

/* From the threads' sub-rounds to a whole round of opt->groups groups
 * on `threads` threads, at the share of a core they had; and the first
 * touch of the pass's films and visible points. */
static void measure_scale(const struct measure_arg *a, int ran, const struct pass *ps, int groups,
                          int threads, struct mf_caustic_cost *c)
{
    double pixels = (double)ps->width * (double)ps->height, n = (double)ps->opt->photons;
    double camera = 0.0, photon = 0.0, wall = 0.0, touch = 0.0, touched = 0.0;
    for (int t = 0; t < ran; t++) {
        const struct measure_arg *m = &a[t];
        double frame = pixels / (double)m->rays; /* sub-frames per frame */
        /* gather = fixed + per photon x photons: 4/3 of the difference
         * between the densities is the photons' part at the full one. */
        double by_photons = fmin(fmax(m->gather - m->gather_quarter, 0.0) / 0.75, m->gather);
        camera += (m->camera + m->gather - by_photons) * frame;
        photon += (m->photons + m->grid) / (double)m->traced + by_photons * frame / n;
        c->cpu += m->cpu;
        c->rays += m->rays;
        c->photons += m->traced;
        wall += m->wall;
        touch += m->touch;
        touched += m->touched;
    }
    c->share = wall > 0.0 ? fmin(fmax(c->cpu / wall, 1e-3), 1.0) : 1.0;
    c->threads = threads;
    c->groups = groups;
    double waves = (double)((groups + threads - 1) / threads);
    c->camera = waves * camera / ran / c->share;
    c->photon = waves * photon / ran / c->share;
    c->cpu_camera = groups * camera / ran;
    c->cpu_photon = groups * photon / ran;
    double bytes =
        pixels * (3.0 * sizeof(double) * groups + sizeof(struct caustic_visible) * threads);
    c->setup = touched > 0.0 ? bytes * touch / touched / (threads * c->share) : 0.0;
}

int mf_caustic_measure(const struct mf_scene *scene, const struct mf_bvh *bvh,
                       const struct mf_caustic_options *opt, struct mf_caustic_cost *cost)
{
    memset(cost, 0, sizeof(*cost));
    if (opt->groups < 2 || opt->groups > 256 || opt->photons == 0)
        return MF_EINVAL;
    int threads = opt->threads > 0 ? (opt->threads < 64 ? opt->threads : 64) : 1;
    if (threads > opt->groups)
        threads = opt->groups;
    struct mf_caustic_options mo = *opt;
    mo.groups = threads; /* one group of its own per thread */
    struct pass ps;
    int rc = pass_init(&ps, scene, bvh, &mo, threads), hits = 0;
    if (rc == 0)
        ps.radius = opt->radius > 0.0
                        ? opt->radius
                        : auto_radius(scene, bvh, opt->max_depth, &ps.scratch[0].ctx.stats, &hits);
    if (rc == 0 && ps.radius > 0.0) {
        int rows = (MEASURE_RAYS + ps.width - 1) / ps.width;
        int step = ps.height / rows > 1 ? ps.height / rows : 1;
        struct measure_arg args[MF_FANOUT_MAX];
        for (int t = 0; t < threads; t++)
            args[t] =
                (struct measure_arg){.pass = &ps, .sc = &ps.scratch[t], .group = t, .step = step};
        int ran = mf_fan_out(threads, on_measure_start, args, sizeof(args[0]));
        for (int t = 0; t < ran && rc == 0; t++)
            rc = args[t].rc;
        if (rc == 0)
            measure_scale(args, ran, &ps, opt->groups, threads, cost);
    }
    pass_close(&ps, threads);
    return rc;
}

int mf_caustic_render(const struct mf_scene *scene, const struct mf_bvh *bvh,
                      const struct mf_caustic_options *opt, const float *base, float *image,
                      float *group_images, float *bias, struct mf_caustic_result *res)
{
    double t0 = mf_clock_now();
    memset(res, 0, sizeof(*res));
    if (opt->groups < 2 || opt->groups > 256 || opt->iterations < 1 || opt->photons == 0 ||
        !(opt->alpha > 0.0 && opt->alpha < 1.0))
        return MF_EINVAL;
    int threads = opt->threads > 0 ? (opt->threads < 64 ? opt->threads : 64) : 1;
    if (threads > opt->groups)
        threads = opt->groups;
    struct pass ps;
    int rc = pass_init(&ps, scene, bvh, opt, threads);
    int hits = 0;
    double r = opt->radius, rounds = 0.0;
    if (rc == 0 && !(r > 0.0))
        r = auto_radius(scene, bvh, opt->max_depth, &ps.scratch[0].ctx.stats, &hits);
    res->radius0 = r;
    for (int i = 1; rc == 0 && r > 0.0 && i <= opt->iterations; i++) {
        ps.radius = r;
        ps.iteration = i;
        double t_round = mf_clock_now();
        rc = run_round(&ps, threads);
        rounds += mf_clock_now() - t_round;
        if (i == 1)
            res->first_round_seconds = rounds;
        res->radius_last = r;
        r *= sqrt((i + opt->alpha) / (i + 1.0));
        if (opt->seconds > 0.0 && mf_clock_now() - t0 >= opt->seconds)
            break;
        if (rc == 0 && opt->target_rel > 0.0) {
            summarize(&ps, base, image, NULL, NULL, res);
            double t2 = opt->target_rel * opt->target_rel;
            if (res->noise_relmse <= t2 && res->bias_relmse <= t2)
                break;
        }
    }
    if (rc == 0)
        summarize(&ps, base, image, group_images, bias, res);
    pass_close(&ps, threads);
    res->radius0 = res->radius0 > 0.0 ? res->radius0 : 0.0;
    res->seconds = mf_clock_now() - t0;
    res->round_seconds = res->iterations > 0 ? rounds / res->iterations : 0.0;
    res->round_cpu_seconds = res->iterations > 0 ? ps.cpu / res->iterations : 0.0;
    return rc;
}
