#include "render/sds.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/rng.h"
#include "render/bsdf.h"
#include "render/light.h"
#include "render/ray.h"
#include "render/surface.h"
#include "render/warp.h"

enum { GRID = 48, MAX_CHAIN = 8, LIGHT_PROBES = 16, VIEW_PROBES = 16 };

struct probe_ctx {
    const struct mf_scene *scene;
    const struct mf_bvh *bvh;
    struct mf_trace_stats stats;
    struct mf_rng rng;
};

/* 1 when the shadow ray from hit towards p is blocked by a delta surface
 * first (light would arrive through it); 0 when blocked otherwise. */
static int blocked_by_delta(struct probe_ctx *c, const struct mf_hit *hit, struct mf_v3 p,
                            uint32_t *material)
{
    struct mf_v3 d = mf_v3_sub(p, hit->p);
    struct mf_v3 o = mf_ray_offset(hit->p, hit->n, hit->err, d);
    struct mf_hit b;
    if (!mf_bvh_intersect(c->bvh, o, mf_v3_sub(p, o), 1.0f, &b, &c->stats))
        return 0;
    struct mf_material scratch;
    *material = b.material;
    return mf_bsdf_is_delta(mf_surface_material(c->scene, &b, &scratch));
}

/* The solid angle of light l seen at light point lp, over a path of
 * length len whose last straight leg starts at `from`: the light's
 * cosine is the leg's, the distance the whole path's (what a flat mirror
 * or interface shows). 0 for delta lights. */
static double light_solid_angle(const struct mf_light *l, const struct mf_light_point *lp,
                                struct mf_v3 from, double len)
{
    if (mf_light_is_delta(l) || !(len > 0.0))
        return 0.0;
    struct mf_v3 d = mf_v3_sub(lp->p, from);
    float dist = sqrtf(mf_v3_length_sq(d));
    double cos_l = dist > 0.0f ? (double)(fabsf(mf_v3_dot(lp->n, d)) / dist) : 1.0;
    return (double)l->area * cos_l / (len * len);
}

/* What the probes from a non-delta surface found. LIGHT_PROBES shadow rays
 * to sampled light points: how many reach the light directly, how many
 * are blocked first by a delta surface (light would arrive through it),
 * and the largest solid angle of a light seen so. VIEW_PROBES directions
 * over its hemisphere: how many meet a delta surface first that a light
 * reaches (light arrives from it by reflection or refraction), and the
 * largest solid angle of such a light over the unfolded path. `via` is
 * the delta material of the most recent probe that met one. */
struct light_view {
    int visible, through, lit_delta;
    double largest, largest_view;
    uint32_t via;
};

/* A light point drawn as BDPT draws one (choice by the lights' pmf, then
 * a point), three numbers from the probe's stream; NULL without lights. */
static const struct mf_light *sample_light(struct probe_ctx *c, struct mf_light_point *lp)
{
    const struct mf_scene *s = c->scene;
    float pmf;
    int li = mf_light_choose(s, mf_rng_next_float(&c->rng), &pmf);
    if (li < 0)
        return NULL;
    const struct mf_light *l = &s->lights[li];
    mf_light_sample_point(s, l, mf_rng_next_float(&c->rng), mf_rng_next_float(&c->rng), lp);
    return l;
}

/* Whether the shadow ray from hit to light point lp (d = lp - hit) is
 * clear. */
static int reaches(struct probe_ctx *c, const struct mf_hit *hit, const struct mf_light_point *lp,
                   struct mf_v3 d)
{
    struct mf_v3 o = mf_ray_offset(hit->p, hit->n, hit->err, d);
    struct mf_v3 t = mf_ray_offset(lp->p, lp->n, lp->err, mf_v3_sub(o, lp->p));
    return !mf_bvh_occluded(c->bvh, o, mf_v3_sub(t, o), MF_RAY_SHADOW_END, &c->stats);
}

static void probe_lights(struct probe_ctx *c, const struct mf_hit *hit, struct light_view *v)
{
    memset(v, 0, sizeof(*v));
    for (int k = 0; k < LIGHT_PROBES; k++) {
        struct mf_light_point lp;
        const struct mf_light *l = sample_light(c, &lp);
        if (l == NULL)
            return;
        struct mf_v3 d = mf_v3_sub(lp.p, hit->p);
        float dist2 = mf_v3_length_sq(d);
        if (!(dist2 > 0.0f))
            continue;
        if (reaches(c, hit, &lp, d)) {
            v->visible++; /* a connection exists: BDPT can carry this part */
            continue;
        }
        uint32_t m;
        if (!blocked_by_delta(c, hit, lp.p, &m))
            continue;
        v->through++;
        v->via = m;
        v->largest = fmax(v->largest, light_solid_angle(l, &lp, hit->p, sqrt((double)dist2)));
    }
}

/* Whether a sampled light point is visible from delta hit q, or the
 * shadow ray to it is blocked first by a delta surface; *sa is then the
 * light's solid angle seen from x over the unfolded path x, q, light. */
static int delta_is_lit(struct probe_ctx *c, const struct mf_hit *q, struct mf_v3 x, double *sa)
{
    struct mf_light_point lp;
    const struct mf_light *l = sample_light(c, &lp);
    if (l == NULL)
        return 0;
    struct mf_v3 d = mf_v3_sub(lp.p, q->p);
    if (!(mf_v3_length_sq(d) > 0.0f))
        return 0;
    uint32_t m;
    if (!reaches(c, q, &lp, d) && !blocked_by_delta(c, q, lp.p, &m))
        return 0;
    double len =
        sqrt((double)mf_v3_length_sq(mf_v3_sub(q->p, x))) + sqrt((double)mf_v3_length_sq(d));
    *sa = light_solid_angle(l, &lp, q->p, len);
    return 1;
}

/* Cosine-weighted directions over the hemisphere of `hit` that wi (the
 * direction the camera ray arrived in) came from. */
static void probe_view(struct probe_ctx *c, const struct mf_hit *hit, struct mf_v3 wi,
                       struct light_view *v)
{
    struct mf_v3 n = mf_v3_dot(hit->n, wi) > 0.0f ? mf_v3_neg(hit->n) : hit->n;
    struct mf_frame fr = mf_frame_from_normal(n);
    for (int k = 0; k < VIEW_PROBES; k++) {
        float u1 = mf_rng_next_float(&c->rng), u2 = mf_rng_next_float(&c->rng);
        struct mf_v3 d = mf_frame_to_world(&fr, mf_warp_cosine_hemisphere(u1, u2));
        struct mf_v3 o = mf_ray_offset(hit->p, hit->n, hit->err, d);
        struct mf_hit q;
        struct mf_material scratch;
        if (!mf_bvh_intersect(c->bvh, o, d, INFINITY, &q, &c->stats) || q.light >= 0 ||
            !mf_bsdf_is_delta(mf_surface_material(c->scene, &q, &scratch)))
            continue;
        double sa = 0.0;
        if (!delta_is_lit(c, &q, hit->p, &sa))
            continue;
        v->lit_delta++;
        v->via = q.material;
        v->largest_view = fmax(v->largest_view, sa);
    }
}

/* Follows a camera ray through delta surfaces; returns 1 and the first
 * non-delta hit (and the direction the ray arrived in) when at least one
 * delta surface came before it. */
static int follow_chain(struct probe_ctx *c, float rx, float ry, struct mf_hit *out,
                        struct mf_v3 *wi, uint32_t *first_delta)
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
            *wi = dir;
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

/* Material tallies, one row per quantity named in the report. */
enum { T_SEEN, T_VIA, T_PSEEN, T_PVIA, T_PLIGHT, T_ROWS };

/* Classifies one camera probe that ended on `hit` (arriving in direction
 * wi) after delta surfaces (`delta`, the first of them): lit only through
 * delta surfaces, or directly and in part through them, both by small
 * lights alone. */
static void count_probe(struct probe_ctx *c, const struct mf_hit *hit, struct mf_v3 wi,
                        uint32_t delta, unsigned *tally, struct mf_sds_report *r)
{
    size_t n = c->scene->material_count;
    struct light_view v;
    probe_lights(c, hit, &v);
    if (v.visible == 0) {
        if (v.through == 0 || !(v.largest < MF_SDS_SMALL_SOLID_ANGLE))
            return;
        r->hits++;
        tally[T_SEEN * n + hit->material]++;
        tally[T_VIA * n + delta]++;
        return;
    }
    /* Lit directly: a shadow ray blocked by a delta surface finds caustic
     * light only where the light stands behind one. Light reflected off or
     * refracted through a curved one reaches surfaces from elsewhere (a
     * glass sphere lights its surroundings all round), so the hemisphere
     * is searched for delta surfaces that the light reaches. */
    probe_view(c, hit, wi, &v);
    if (v.through + v.lit_delta == 0 ||
        !(fmax(v.largest, v.largest_view) < MF_SDS_SMALL_SOLID_ANGLE))
        return;
    r->partial++;
    r->partial_blocked += (double)v.through / (double)(v.through + v.visible);
    r->partial_view += (double)v.lit_delta / VIEW_PROBES;
    tally[T_PSEEN * n + hit->material]++;
    tally[T_PVIA * n + delta]++;
    tally[T_PLIGHT * n + v.via]++;
}

void mf_sds_analyze(const struct mf_scene *s, const struct mf_bvh *bvh, struct mf_sds_report *r)
{
    memset(r, 0, sizeof(*r));
    if (s->light_count == 0 || !scene_has_delta(s))
        return;
    size_t n = s->material_count;
    unsigned *tally = calloc(T_ROWS * n, sizeof(unsigned));
    if (tally == NULL)
        return;
    struct probe_ctx c = {.scene = s, .bvh = bvh};
    struct mf_rng grid;
    mf_rng_seed(&grid, 0x5d5, 1);
    for (int y = 0; y < GRID; y++)
        for (int x = 0; x < GRID; x++) {
            float rx = ((float)x + mf_rng_next_float(&grid)) / GRID * (float)s->camera.width;
            float ry = ((float)y + mf_rng_next_float(&grid)) / GRID * (float)s->camera.height;
            /* Each probe's light points from a stream of its own: the
             * grid does not shift with what earlier probes found. */
            mf_rng_seed(&c.rng, 0x5d5, 2 + (uint64_t)(y * GRID + x));
            struct mf_hit hit;
            struct mf_v3 wi;
            uint32_t delta = 0;
            r->probes++;
            if (follow_chain(&c, rx, ry, &hit, &wi, &delta))
                count_probe(&c, &hit, wi, delta, tally, r);
        }
    r->fraction = (double)r->hits / r->probes;
    r->material = most_frequent(tally + T_SEEN * n, n);
    r->through = most_frequent(tally + T_VIA * n, n);
    r->partial_fraction = (double)r->partial / r->probes;
    if (r->partial > 0) {
        r->partial_blocked /= r->partial;
        r->partial_view /= r->partial;
    }
    r->partial_material = most_frequent(tally + T_PSEEN * n, n);
    r->partial_through = most_frequent(tally + T_PVIA * n, n);
    r->partial_light_through = most_frequent(tally + T_PLIGHT * n, n);
    free(tally);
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

enum mf_sds_finding mf_sds_finding(const struct mf_sds_report *r)
{
    if (r->hits > 0 && r->fraction >= MF_SDS_MIN_FRACTION)
        return MF_SDS_FOUND_ONLY;
    if (r->partial > 0 && r->partial_fraction >= MF_SDS_MIN_FRACTION)
        return MF_SDS_FOUND_PARTIAL;
    return MF_SDS_FOUND_NONE;
}

void mf_sds_describe(const struct mf_scene *s, const struct mf_sds_report *r, const char *algo,
                     char *out, size_t n)
{
    out[0] = '\0';
    char mat[160], via[160], light[160];
    enum mf_sds_finding found = mf_sds_finding(r);
    if (found == MF_SDS_FOUND_ONLY) {
        material_label(s, r->material, mat, sizeof(mat));
        material_label(s, r->through, via, sizeof(via));
        snprintf(out, n,
                 "%.0f %% of the image sees %s through %s, lit only through smooth surfaces by "
                 "lights too small to hit: that specular-diffuse-specular light cannot be sampled "
                 "by %s, so those regions render too dark however long the job runs",
                 100.0 * r->fraction, mat, via, algo);
        return;
    }
    if (found != MF_SDS_FOUND_PARTIAL)
        return;
    material_label(s, r->partial_material, mat, sizeof(mat));
    material_label(s, r->partial_through, via, sizeof(via));
    material_label(s, r->partial_light_through, light, sizeof(light));
    int refracts = s->materials[r->partial_light_through].type == MF_MATERIAL_DIELECTRIC;
    snprintf(out, n,
             "%.0f %% of the image sees %s through %s, lit directly and in part through smooth "
             "surfaces by lights too small to hit: that part of its light (caustic light %s %s "
             "onto %s) cannot be sampled by %s, so those regions render somewhat too dark; "
             "--caustics on carries it",
             100.0 * r->partial_fraction, mat, via, refracts ? "through or off" : "off", light, mat,
             algo);
}
