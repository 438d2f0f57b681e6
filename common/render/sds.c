#include "render/sds.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/rng.h"
#include "render/bsdf.h"
#include "render/light.h"
#include "render/ray.h"
#include "render/surface.h"

enum { GRID = 48, MAX_CHAIN = 8, LIGHT_PROBES = 16 };

struct probe_ctx {
    const struct mf_scene *scene;
    const struct mf_bvh *bvh;
    struct mf_trace_stats stats;
    struct mf_rng rng;
};

/* 1 when the shadow ray from hit towards p is blocked by a delta surface
 * first (light would arrive through it); 0 when blocked otherwise. */
static int blocked_by_delta(struct probe_ctx *c, const struct mf_hit *hit, struct mf_v3 p)
{
    struct mf_v3 d = mf_v3_sub(p, hit->p);
    struct mf_v3 o = mf_ray_offset(hit->p, hit->n, hit->err, d);
    struct mf_hit b;
    if (!mf_bvh_intersect(c->bvh, o, mf_v3_sub(p, o), 1.0f, &b, &c->stats))
        return 0;
    struct mf_material scratch;
    return mf_bsdf_is_delta(mf_surface_material(c->scene, &b, &scratch));
}

/* Whether non-delta surface `hit` is lit only through delta surfaces by
 * lights too small to hit: no light point is directly visible, some are
 * behind a delta surface, and every light seen so is small. */
static int lit_only_through_delta(struct probe_ctx *c, const struct mf_hit *hit)
{
    const struct mf_scene *s = c->scene;
    int through = 0;
    double largest = 0.0;
    for (int k = 0; k < LIGHT_PROBES; k++) {
        float pmf;
        int li = mf_light_choose(s, mf_rng_next_float(&c->rng), &pmf);
        if (li < 0)
            return 0;
        const struct mf_light *l = &s->lights[li];
        struct mf_light_point lp;
        mf_light_sample_point(s, l, mf_rng_next_float(&c->rng), mf_rng_next_float(&c->rng), &lp);
        struct mf_v3 d = mf_v3_sub(lp.p, hit->p);
        float dist2 = mf_v3_length_sq(d);
        if (!(dist2 > 0.0f))
            continue;
        struct mf_v3 o = mf_ray_offset(hit->p, hit->n, hit->err, d);
        struct mf_v3 t = mf_ray_offset(lp.p, lp.n, lp.err, mf_v3_sub(o, lp.p));
        if (!mf_bvh_occluded(c->bvh, o, mf_v3_sub(t, o), MF_RAY_SHADOW_END, &c->stats))
            return 0; /* a connection exists: BDPT can carry it */
        if (!blocked_by_delta(c, hit, lp.p))
            continue;
        through = 1;
        if (!mf_light_is_delta(l)) {
            float cos_l = fabsf(mf_v3_dot(lp.n, d)) / sqrtf(dist2);
            largest = fmax(largest, (double)(l->area * cos_l / dist2));
        }
    }
    return through && largest < MF_SDS_SMALL_SOLID_ANGLE;
}

/* Follows a camera ray through delta surfaces; returns 1 and the first
 * non-delta hit when at least one delta surface came before it. */
static int follow_chain(struct probe_ctx *c, float rx, float ry, struct mf_hit *out,
                        uint32_t *first_delta)
{
    const struct mf_scene *s = c->scene;
    struct mf_v3 o = s->camera.position, dir = mf_camera_direction(&s->camera, rx, ry);
    int deltas = 0;
    for (int depth = 0; depth < MAX_CHAIN; depth++) {
        struct mf_hit hit;
        if (!mf_bvh_intersect(c->bvh, o, dir, INFINITY, &hit, &c->stats))
            return 0;
        struct mf_material scratch;
        const struct mf_material *m = mf_surface_material(s, &hit, &scratch);
        if (!mf_bsdf_is_delta(m)) {
            *out = hit;
            return deltas > 0 && hit.light < 0;
        }
        if (deltas++ == 0)
            *first_delta = hit.material;
        struct mf_frame fr = mf_surface_frame(s, &hit);
        struct mf_bsdf_sample bs;
        /* uc near 1 takes a dielectric's refraction (reflection under total
         * internal reflection); a mirror reflects either way. */
        if (!mf_bsdf_sample(m, mf_frame_to_local(&fr, mf_v3_neg(dir)), 0.5f, 0.5f, 0.999f,
                            MF_TRANSPORT_RADIANCE, &bs))
            return 0;
        dir = mf_frame_to_world(&fr, bs.wi);
        o = mf_ray_offset(hit.p, hit.n, hit.err, dir);
    }
    return 0;
}

static int scene_has_delta(const struct mf_scene *s)
{
    for (size_t i = 0; i < s->material_count; i++)
        if (mf_bsdf_is_delta(&s->materials[i]))
            return 1;
    return 0;
}

/* The most frequent entry of a tally over materials. */
static uint32_t most_frequent(const unsigned *tally, size_t n)
{
    size_t best = 0;
    for (size_t i = 1; i < n; i++)
        if (tally[i] > tally[best])
            best = i;
    return (uint32_t)best;
}

void mf_sds_analyze(const struct mf_scene *s, const struct mf_bvh *bvh, struct mf_sds_report *r)
{
    memset(r, 0, sizeof(*r));
    if (s->light_count == 0 || !scene_has_delta(s))
        return;
    unsigned *seen = calloc(s->material_count, sizeof(unsigned));
    unsigned *via = calloc(s->material_count, sizeof(unsigned));
    if (seen == NULL || via == NULL) {
        free(seen);
        free(via);
        return;
    }
    struct probe_ctx c = {.scene = s, .bvh = bvh};
    mf_rng_seed(&c.rng, 0x5d5, 1);
    for (int y = 0; y < GRID; y++)
        for (int x = 0; x < GRID; x++) {
            float rx = ((float)x + mf_rng_next_float(&c.rng)) / GRID * (float)s->camera.width;
            float ry = ((float)y + mf_rng_next_float(&c.rng)) / GRID * (float)s->camera.height;
            struct mf_hit hit;
            uint32_t delta = 0;
            r->probes++;
            if (!follow_chain(&c, rx, ry, &hit, &delta) || !lit_only_through_delta(&c, &hit))
                continue;
            r->hits++;
            seen[hit.material]++;
            via[delta]++;
        }
    r->fraction = r->probes ? (double)r->hits / r->probes : 0.0;
    r->material = most_frequent(seen, s->material_count);
    r->through = most_frequent(via, s->material_count);
    free(seen);
    free(via);
}

static void material_label(const struct mf_scene *s, uint32_t m, char *out, size_t n)
{
    static const char *types[] = {"diffuse", "conductor", "dielectric", "coateddiffuse",
                                  "diffusetransmission"};
    const char *name = mf_scene_material_name(s, m);
    if (name != NULL)
        snprintf(out, n, "\"%s\"", name);
    else
        snprintf(out, n, "a %s material (#%u)", types[s->materials[m].type], m);
}

void mf_sds_describe(const struct mf_scene *s, const struct mf_sds_report *r, const char *algo,
                     char *out, size_t n)
{
    out[0] = '\0';
    /* One probe in a hundred: below that it is a few pixels of the frame. */
    if (r->hits == 0 || r->fraction < 0.01)
        return;
    char mat[160], via[160];
    material_label(s, r->material, mat, sizeof(mat));
    material_label(s, r->through, via, sizeof(via));
    snprintf(out, n,
             "%.0f %% of the image sees %s through %s, lit only through smooth surfaces by "
             "lights too small to hit: that specular-diffuse-specular light cannot be sampled by "
             "%s, so those regions render too dark however long the job runs",
             100.0 * r->fraction, mat, via, algo);
}
