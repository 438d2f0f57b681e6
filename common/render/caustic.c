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

struct photon {
    struct mf_v3 p;
    struct mf_v3 wi; /* unit, towards the vertex the photon came from */
    struct mf_rgb beta;
    int depth; /* scattering vertices from the light up to and including this one */
};

/* A camera ray's first non-delta hit behind at least one delta vertex. */
struct visible {
    struct mf_v3 p, n;
    struct mf_frame frame;
    struct mf_v3 wo_local;
    struct mf_rgb beta;
    struct mf_material mat;
    int depth;  /* k: its index on the path (the camera is 0) */
    float dist; /* the camera path's length up to here */
    uint32_t pixel;
};

/* One thread's scratch for one iteration. */
struct scratch {
    struct photon *photons, *sorted;
    size_t count, cap;
    uint32_t *start; /* hash table: bucket b holds sorted[start[b] .. start[b + 1]) */
    size_t buckets;
    struct visible *vis;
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

static int push_photon(struct scratch *s, const struct photon *ph)
{
    if (s->count == s->cap) {
        size_t cap = s->cap ? 2 * s->cap : 4096;
        struct photon *p = realloc(s->photons, cap * sizeof(*p));
        if (p == NULL)
            return MF_ENOMEM;
        s->photons = p;
        s->cap = cap;
    }
    s->photons[s->count++] = *ph;
    return 0;
}

/* The photon's start: a light point (or a point on the disk that covers
 * the scene, for lights at infinity), a direction and the weight Le cos /
 * (pmf pdf_pos pdf_dir). Returns 0 when the light gives nothing. */
static int emit(const struct mf_scene *s, struct mf_rng *rng, struct mf_v3 *o, struct mf_v3 *dir,
                struct mf_rgb *beta)
{
    float u[5];
    for (int i = 0; i < 5; i++)
        u[i] = mf_rng_next_float(rng);
    float pmf, pdf_dir;
    int li = mf_light_choose(s, u[0], &pmf);
    if (li < 0 || !(pmf > 0.0f))
        return 0;
    const struct mf_light *l = &s->lights[li];
    if (mf_light_at_infinity(l)) {
        struct mf_v3 w = mf_light_sample_infinite(l, u[1], u[2], &pdf_dir);
        if (!(pdf_dir > 0.0f))
            return 0;
        *o = mf_light_disk_point(s, w, u[3], u[4]);
        *dir = mf_v3_neg(w);
        *beta = mf_rgb_scale(mf_light_infinite_radiance(l, w),
                             1.0f / (pmf * mf_light_pdf_disk(s) * pdf_dir));
        return 1;
    }
    struct mf_light_point lp;
    mf_light_sample_point(s, l, u[1], u[2], &lp);
    *dir = mf_light_sample_dir(l, lp.n, u[3], u[4], &pdf_dir);
    if (!(pdf_dir > 0.0f) || !(lp.pdf_area > 0.0f))
        return 0;
    float cos_l = mf_v3_length_sq(lp.n) > 0.0f ? fabsf(mf_v3_dot(lp.n, *dir)) : 1.0f;
    *beta = mf_rgb_scale(mf_light_emitted(l, lp.n, *dir), cos_l / (pmf * lp.pdf_area * pdf_dir));
    *o = mf_ray_offset(lp.p, lp.n, lp.err, *dir);
    return 1;
}

/* One photon path, carried in importance transport; stores the photon
 * at every non-delta hit right after a delta surface. Deeper than
 * max_depth - 1 no stored photon could make a path the job counts (the
 * camera side adds at least two vertices). */
static int trace_photon(struct scratch *sc, const struct mf_scene *s, const struct mf_bvh *bvh,
                        const struct mf_caustic_options *opt, struct mf_rng *rng)
{
    struct mf_v3 o, dir;
    struct mf_rgb beta;
    if (!emit(s, rng, &o, &dir, &beta) || mf_rgb_is_black(beta))
        return 0;
    int prev_delta = 0;
    for (int j = 1; j < opt->max_depth; j++) {
        struct mf_hit hit;
        if (!mf_bvh_intersect(bvh, o, dir, INFINITY, &hit, &sc->ctx.stats))
            return 0;
        struct mf_material scratch;
        const struct mf_material *mat = mf_surface_material(s, &hit, &scratch);
        int delta = mf_bsdf_is_delta(mat);
        struct mf_v3 wo = mf_v3_neg(dir);
        if (!delta && prev_delta) {
            struct photon ph = {hit.p, wo, beta, j};
            if (push_photon(sc, &ph) < 0)
                return MF_ENOMEM;
        }
        struct mf_frame fr = mf_surface_frame(s, &hit);
        struct mf_bsdf_sample bs;
        float u1 = mf_rng_next_float(rng), u2 = mf_rng_next_float(rng);
        float uc = mf_rng_next_float(rng), ur = mf_rng_next_float(rng);
        if (!mf_bsdf_sample(mat, mf_frame_to_local(&fr, wo), u1, u2, uc, MF_TRANSPORT_IMPORTANCE,
                            &bs) ||
            !(bs.pdf > 0.0f))
            return 0;
        dir = mf_frame_to_world(&fr, bs.wi);
        struct mf_rgb w =
            mf_rgb_scale(bs.f, fabsf(bs.wi.z) / bs.pdf * mf_surface_adjoint(wo, dir, fr.n, hit.n));
        beta = mf_rgb_mul(beta, w);
        if (mf_rgb_is_black(beta))
            return 0;
        if (j >= opt->rr_depth) {
            float q = fminf(1.0f, mf_rgb_max(w));
            if (!(ur < q))
                return 0;
            beta = mf_rgb_scale(beta, 1.0f / q);
        }
        prev_delta = delta;
        o = mf_ray_offset(hit.p, hit.n, hit.err, dir);
    }
    return 0;
}

/* Follows a camera ray through delta vertices; fills *v and returns 1 at
 * the first non-delta hit behind at least one of them. */
static int trace_camera(const struct mf_scene *s, const struct mf_bvh *bvh, int max_depth, float rx,
                        float ry, struct mf_rng *rng, struct mf_trace_stats *stats,
                        struct visible *v)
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
            *v = (struct visible){.p = hit.p,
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

static int cell_of(float x, double cell)
{
    return (int)floor((double)x / cell);
}

static size_t bucket_of(int x, int y, int z, size_t buckets)
{
    uint64_t h = mf_rng_hash3((uint64_t)(uint32_t)x, (uint64_t)(uint32_t)y, (uint64_t)(uint32_t)z);
    return (size_t)(h & (buckets - 1));
}

/* Sorts the stored photons into hash buckets of cells 2r wide, so that a
 * gather ball of radius r touches at most 2 x 2 x 2 cells. */
static int build_grid(struct scratch *sc, double radius)
{
    size_t buckets = 1024;
    while (buckets < sc->count)
        buckets *= 2;
    if (buckets != sc->buckets) {
        uint32_t *st = realloc(sc->start, (buckets + 1) * sizeof(uint32_t));
        if (st == NULL)
            return MF_ENOMEM;
        sc->start = st;
        sc->buckets = buckets;
    }
    struct photon *sorted = realloc(sc->sorted, (sc->count ? sc->count : 1) * sizeof(*sorted));
    if (sorted == NULL)
        return MF_ENOMEM;
    sc->sorted = sorted;
    memset(sc->start, 0, (buckets + 1) * sizeof(uint32_t));
    double cell = 2.0 * radius;
    size_t *bucket = malloc((sc->count ? sc->count : 1) * sizeof(size_t));
    if (bucket == NULL)
        return MF_ENOMEM;
    for (size_t i = 0; i < sc->count; i++) {
        struct mf_v3 p = sc->photons[i].p;
        bucket[i] = bucket_of(cell_of(p.x, cell), cell_of(p.y, cell), cell_of(p.z, cell), buckets);
        sc->start[bucket[i] + 1]++;
    }
    for (size_t b = 0; b < buckets; b++)
        sc->start[b + 1] += sc->start[b];
    for (size_t i = 0; i < sc->count; i++)
        sc->sorted[sc->start[bucket[i]]++] = sc->photons[i];
    /* start[b] now holds the end of bucket b: shift back by one bucket. */
    memmove(sc->start + 1, sc->start, buckets * sizeof(uint32_t));
    sc->start[0] = 0;
    free(bucket);
    return 0;
}

static double luminance(struct mf_rgb c)
{
    return 0.2126 * (double)c.r + 0.7152 * (double)c.g + 0.0722 * (double)c.b;
}

/* The photons within r of v, with v's BSDF (radiance transport, with the
 * shading-normal factor |wi.ns| / |wi.ng| that BDPT's camera side
 * carries), unnormalized; inner gets the sum over those within r_inner. */
static struct mf_rgb gather(const struct scratch *sc, const struct visible *v, double r,
                            double r_inner, const struct mf_caustic_options *opt,
                            struct mf_rgb *inner)
{
    struct mf_rgb sum = mf_rgb(0, 0, 0), in = mf_rgb(0, 0, 0);
    double cell = 2.0 * r, r2 = r * r, ri2 = r_inner * r_inner;
    int x0 = cell_of(v->p.x - (float)r, cell), x1 = cell_of(v->p.x + (float)r, cell);
    int y0 = cell_of(v->p.y - (float)r, cell), y1 = cell_of(v->p.y + (float)r, cell);
    int z0 = cell_of(v->p.z - (float)r, cell), z1 = cell_of(v->p.z + (float)r, cell);
    size_t seen[27];
    int nseen = 0;
    for (int z = z0; z <= z1; z++)
        for (int y = y0; y <= y1; y++)
            for (int x = x0; x <= x1; x++) {
                size_t b = bucket_of(x, y, z, sc->buckets);
                int dup = 0;
                for (int i = 0; i < nseen; i++)
                    dup |= seen[i] == b;
                if (dup)
                    continue; /* two cells in one bucket: visit it once */
                seen[nseen++] = b;
                for (uint32_t i = sc->start[b]; i < sc->start[b + 1]; i++) {
                    const struct photon *ph = &sc->sorted[i];
                    double d2 = (double)mf_v3_length_sq(mf_v3_sub(ph->p, v->p));
                    int depth = v->depth + ph->depth - 1;
                    if (d2 > r2 || depth > opt->max_depth || depth < opt->min_depth)
                        continue;
                    struct mf_v3 wl = mf_frame_to_local(&v->frame, ph->wi);
                    float cos_g = fabsf(mf_v3_dot(ph->wi, v->n));
                    if (!(cos_g > 0.0f))
                        continue;
                    struct mf_rgb f = mf_bsdf_eval(&v->mat, v->wo_local, wl, MF_TRANSPORT_RADIANCE);
                    struct mf_rgb c = mf_rgb_mul(f, mf_rgb_scale(ph->beta, fabsf(wl.z) / cos_g));
                    sum = mf_rgb_add(sum, c);
                    if (d2 <= ri2)
                        in = mf_rgb_add(in, c);
                }
            }
    *inner = in;
    return sum;
}

/* One iteration of group g: camera rays (one per pixel, jittered), the
 * photons, and the gather into the group's film and tile differences. */
static int run_iteration(struct pass *ps, struct scratch *sc, int g)
{
    const struct mf_scene *s = ps->scene;
    const struct mf_caustic_options *opt = ps->opt;
    struct group *gr = &ps->groups[g];
    struct mf_rng rng;
    mf_rng_seed(&rng, mf_rng_hash3(opt->seed, 0xca5u, (uint64_t)g), (uint64_t)ps->iteration);
    sc->vis_count = 0;
    for (int y = 0; y < ps->height; y++)
        for (int x = 0; x < ps->width; x++) {
            struct visible *v = &sc->vis[sc->vis_count];
            float rx = (float)x + mf_rng_next_float(&rng), ry = (float)y + mf_rng_next_float(&rng);
            if (trace_camera(s, sc->ctx.bvh, opt->max_depth, rx, ry, &rng, &sc->ctx.stats, v)) {
                v->pixel = (uint32_t)(y * ps->width + x);
                sc->vis_count++;
            }
        }
    sc->count = 0;
    if (sc->vis_count == 0)
        return 0;
    for (uint64_t i = 0; i < opt->photons; i++) {
        int rc = trace_photon(sc, s, sc->ctx.bvh, opt, &rng);
        if (rc < 0)
            return rc;
    }
    int rc = build_grid(sc, ps->radius);
    if (rc < 0)
        return rc;
    double r = ps->radius, norm = 1.0 / (M_PI * r * r * (double)opt->photons);
    double norm_in = 2.0 * norm; /* the kernel at r / sqrt(2) */
    for (size_t i = 0; i < sc->vis_count; i++) {
        const struct visible *v = &sc->vis[i];
        struct mf_rgb in, c = gather(sc, v, r, r * 0.70710678118654752, opt, &in);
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
    gr->stored += sc->count;
    gr->visible += sc->vis_count;
    gr->iterations++;
    return 0;
}

struct worker_arg {
    struct pass *pass;
    struct scratch *sc;
};

static void *on_round_start(void *arg)
{
    struct worker_arg *wa = arg;
    struct pass *ps = wa->pass;
    for (;;) {
        int g = atomic_fetch_add(&ps->next, 1);
        if (g >= ps->opt->groups || atomic_load(&ps->error) != 0)
            break;
        int rc = run_iteration(ps, wa->sc, g);
        if (rc < 0)
            atomic_store(&ps->error, rc);
    }
    return NULL;
}

/* One iteration of every group, the groups spread over the threads. */
static int run_round(struct pass *ps, int threads)
{
    atomic_store(&ps->next, 0);
    struct worker_arg args[MF_FANOUT_MAX];
    int n = threads < MF_FANOUT_MAX ? threads : MF_FANOUT_MAX;
    for (int t = 0; t < n; t++)
        args[t] = (struct worker_arg){ps, &ps->scratch[t]};
    mf_fan_out(n, on_round_start, args, sizeof(args[0]));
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
            struct visible v;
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

void mf_caustic_round_seconds(const struct mf_scene *scene, const struct mf_bvh *bvh,
                              const struct mf_caustic_options *opt, double *camera, double *photons)
{
    struct scratch sc;
    memset(&sc, 0, sizeof(sc));
    sc.ctx = (struct mf_path_ctx){.scene = scene, .bvh = bvh};
    int hits, nx = scene->camera.width < 64 ? scene->camera.width : 64;
    int ny = scene->camera.height < 64 ? scene->camera.height : 64;
    double t0 = mf_clock_now();
    auto_radius(scene, bvh, opt->max_depth, &sc.ctx.stats, &hits);
    double t1 = mf_clock_now();
    struct mf_rng rng;
    mf_rng_seed(&rng, opt->seed, 0xc0u);
    for (int i = 0; i < 1024; i++)
        if (trace_photon(&sc, scene, bvh, opt, &rng) < 0)
            break;
    double t2 = mf_clock_now();
    free(sc.photons);
    int threads = opt->threads > 0 ? opt->threads : 1;
    double per_thread = (double)opt->groups / (threads < opt->groups ? threads : opt->groups);
    double pixels = (double)scene->camera.width * (double)scene->camera.height;
    *camera = per_thread * pixels * (t1 - t0) / (double)(nx * ny);
    *photons = per_thread * (double)opt->photons * (t2 - t1) / 1024.0;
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
            free(ps->scratch[t].photons);
            free(ps->scratch[t].sorted);
            free(ps->scratch[t].start);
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
        ps->scratch[t].vis = malloc(pixels * sizeof(struct visible));
        ps->scratch[t].ctx = (struct mf_path_ctx){.scene = scene, .bvh = bvh};
        if (ps->scratch[t].vis == NULL)
            return MF_ENOMEM;
    }
    return 0;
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
    double r = opt->radius;
    if (rc == 0 && !(r > 0.0))
        r = auto_radius(scene, bvh, opt->max_depth, &ps.scratch[0].ctx.stats, &hits);
    res->radius0 = r;
    for (int i = 1; rc == 0 && r > 0.0 && i <= opt->iterations; i++) {
        ps.radius = r;
        ps.iteration = i;
        rc = run_round(&ps, threads);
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
    return rc;
}
