#include "render/caustic_map.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"
#include "base/rng.h"
#include "render/bsdf.h"
#include "render/light.h"
#include "render/ray.h"
#include "render/surface.h"

static int push_photon(struct caustic_map *s, const struct caustic_photon *ph)
{
    if (s->count == s->cap) {
        size_t cap = s->cap ? 2 * s->cap : 4096;
        struct caustic_photon *p = realloc(s->photons, cap * sizeof(*p));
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
int caustic_map_trace(struct caustic_map *map, const struct mf_scene *s, const struct mf_bvh *bvh,
                      const struct mf_caustic_options *opt, struct mf_rng *rng,
                      struct mf_trace_stats *stats)
{
    struct mf_v3 o, dir;
    struct mf_rgb beta;
    if (!emit(s, rng, &o, &dir, &beta) || mf_rgb_is_black(beta))
        return 0;
    int prev_delta = 0;
    for (int j = 1; j < opt->max_depth; j++) {
        struct mf_hit hit;
        if (!mf_bvh_intersect(bvh, o, dir, INFINITY, &hit, stats))
            return 0;
        struct mf_material scratch;
        const struct mf_material *mat = mf_surface_material(s, &hit, &scratch);
        int delta = mf_bsdf_is_delta(mat);
        struct mf_v3 wo = mf_v3_neg(dir);
        if (!delta && prev_delta) {
            struct caustic_photon ph = {hit.p, wo, beta, j};
            if (push_photon(map, &ph) < 0)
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
int caustic_map_build(struct caustic_map *sc, double radius)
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
    struct caustic_photon *sorted =
        realloc(sc->sorted, (sc->count ? sc->count : 1) * sizeof(*sorted));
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

/* The photons within r of v, with v's BSDF (radiance transport, with the
 * shading-normal factor |wi.ns| / |wi.ng| that BDPT's camera side
 * carries), unnormalized; inner gets the sum over those within r_inner. */
struct mf_rgb caustic_map_gather(const struct caustic_map *sc, const struct caustic_visible *v,
                                 double r, double r_inner, const struct mf_caustic_options *opt,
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
                    const struct caustic_photon *ph = &sc->sorted[i];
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

void caustic_map_close(struct caustic_map *m)
{
    free(m->photons);
    free(m->sorted);
    free(m->start);
}
