#include "render/pt.h"

#include "render/bsdf.h"
#include "render/light.h"
#include "render/ray.h"
#include "render/surface.h"

static float power_heuristic(float a, float b)
{
    float a2 = a * a, b2 = b * b;
    /* Both zero cannot happen for a sampled direction; keep 0 finite. */
    return a2 + b2 > 0.0f ? a2 / (a2 + b2) : 0.0f;
}

/* Direct light from a light at infinity: a direction towards it, and a
 * shadow ray that must leave the scene. An environment's MIS weight uses
 * the density of all environments together, as escaped() does. */
static struct mf_rgb next_event_infinite(struct mf_path_ctx *ctx, const struct mf_hit *hit,
                                         const struct mf_frame *fr, struct mf_v3 wo,
                                         const struct mf_material *mat, int li, float pmf,
                                         const float u[2])
{
    const struct mf_scene *s = ctx->scene;
    const struct mf_light *l = &s->lights[li];
    float pdf_dir;
    struct mf_v3 w = mf_light_sample_infinite(l, u[0], u[1], &pdf_dir);
    if (!(pdf_dir > 0.0f))
        return mf_rgb(0, 0, 0);
    struct mf_v3 wi = mf_frame_to_local(fr, w);
    struct mf_rgb le = mf_light_infinite_radiance(l, w);
    struct mf_rgb f = mf_bsdf_eval(mat, wo, wi, MF_TRANSPORT_RADIANCE);
    if (mf_rgb_is_black(le) || mf_rgb_is_black(f))
        return mf_rgb(0, 0, 0);
    float weight = 1.0f;
    if (!mf_light_is_delta(l))
        weight = power_heuristic(mf_light_pdf_escaped(s, w), mf_bsdf_pdf(mat, wo, wi));
    struct mf_v3 o = mf_ray_offset(hit->p, hit->n, hit->err, w);
    if (mf_bvh_occluded(ctx->bvh, o, w, INFINITY, &ctx->stats))
        return mf_rgb(0, 0, 0);
    return mf_rgb_scale(mf_rgb_mul(f, le), fabsf(wi.z) * weight / (pmf * pdf_dir));
}

/* Direct light at a non-delta vertex by sampling a light. */
static struct mf_rgb next_event(struct mf_path_ctx *ctx, const struct mf_hit *hit,
                                const struct mf_frame *fr, struct mf_v3 wo,
                                const struct mf_material *mat, const float u[3])
{
    const struct mf_scene *s = ctx->scene;
    float pmf;
    int li = mf_light_choose(s, u[0], &pmf);
    if (li < 0 || pmf == 0.0f)
        return mf_rgb(0, 0, 0);
    const struct mf_light *l = &s->lights[li];
    if (mf_light_at_infinity(l))
        return next_event_infinite(ctx, hit, fr, wo, mat, li, pmf, u + 1);
    struct mf_light_point lp;
    mf_light_sample_point(s, l, u[1], u[2], &lp);
    struct mf_v3 d = mf_v3_sub(lp.p, hit->p);
    float dist2 = mf_v3_length_sq(d);
    if (!(dist2 > 0.0f))
        return mf_rgb(0, 0, 0);
    struct mf_v3 w = mf_v3_scale(d, 1.0f / sqrtf(dist2));
    struct mf_rgb le = mf_light_emitted(l, lp.n, mf_v3_neg(w));
    struct mf_v3 wi = mf_frame_to_local(fr, w);
    struct mf_rgb f = mf_bsdf_eval(mat, wo, wi, MF_TRANSPORT_RADIANCE);
    if (mf_rgb_is_black(le) || mf_rgb_is_black(f))
        return mf_rgb(0, 0, 0);
    /* Solid-angle density of the light sample; a point light has none. */
    float pdf_light, weight = 1.0f;
    if (mf_light_is_delta(l)) {
        pdf_light = pmf * dist2;
    } else {
        float cos_l = fabsf(mf_v3_dot(lp.n, w));
        if (cos_l == 0.0f)
            return mf_rgb(0, 0, 0);
        pdf_light = pmf * lp.pdf_area * dist2 / cos_l;
        weight = power_heuristic(pdf_light, mf_bsdf_pdf(mat, wo, wi));
    }
    struct mf_v3 o = mf_ray_offset(hit->p, hit->n, hit->err, w);
    struct mf_v3 t = mf_ray_offset(lp.p, lp.n, lp.err, mf_v3_sub(o, lp.p));
    if (mf_bvh_occluded(ctx->bvh, o, mf_v3_sub(t, o), MF_RAY_SHADOW_END, &ctx->stats))
        return mf_rgb(0, 0, 0);
    return mf_rgb_scale(mf_rgb_mul(f, le), fabsf(wi.z) * weight / pdf_light);
}

/* Emission found by BSDF sampling, weighted against light sampling. */
static struct mf_rgb emitted_hit(const struct mf_scene *s, const struct mf_hit *hit,
                                 struct mf_v3 dir, int weighted, float bsdf_pdf)
{
    const struct mf_light *l = &s->lights[hit->light];
    struct mf_rgb le = mf_light_emitted(l, hit->n, mf_v3_neg(dir));
    if (!weighted || mf_rgb_is_black(le))
        return le;
    float cos_l = fabsf(mf_v3_dot(hit->n, dir));
    if (cos_l == 0.0f)
        return mf_rgb(0, 0, 0);
    float pdf_light = mf_light_pmf(s, hit->light) * mf_light_pdf_point(l) * hit->t * hit->t / cos_l;
    return mf_rgb_scale(le, power_heuristic(bsdf_pdf, pdf_light));
}

/* The environments seen along an escaping ray, weighted against sampling
 * them (with the density of all of them, as next_event_infinite does). */
static struct mf_rgb escaped(const struct mf_scene *s, struct mf_v3 dir, int weighted,
                             float bsdf_pdf)
{
    struct mf_rgb le = mf_light_escaped(s, dir);
    if (!weighted || mf_rgb_is_black(le))
        return le;
    return mf_rgb_scale(le, power_heuristic(bsdf_pdf, mf_light_pdf_escaped(s, dir)));
}

/* A fixed count of numbers per vertex (eight) keeps the sample layout
 * stable, and it is drawn so that the 2D choices are the sampler's pairs:
 * the light point (u[1], u[2]) and the BSDF direction (u[3], u[4]) each
 * take one stratified pair, then the light choice, the lobe and roulette. */
static void vertex_numbers(struct mf_sampler *sampler, float u[7])
{
    float r[8];
    mf_sampler_next_n(sampler, MF_STREAM_CAMERA, r, 8);
    u[1] = r[0];
    u[2] = r[1];
    u[3] = r[2];
    u[4] = r[3];
    u[0] = r[4];
    u[5] = r[5];
    u[6] = r[6];
}

struct mf_rgb mf_pt_radiance(struct mf_path_ctx *ctx, struct mf_sampler *sampler, float rx,
                             float ry, const struct mf_pt_options *opt)
{
    const struct mf_scene *s = ctx->scene;
    struct mf_rgb sum = mf_rgb(0, 0, 0), beta = mf_rgb(1, 1, 1);
    struct mf_v3 o = s->camera.position, dir = mf_camera_direction(&s->camera, rx, ry);
    float prev_pdf = 0.0f;
    int prev_delta = 1;
    int first_diffuse = 0; /* index of the first non-delta vertex (x_1 is 1), 0: none yet */
    for (int depth = 0;; depth++) {
        struct mf_hit hit;
        if (!mf_bvh_intersect(ctx->bvh, o, dir, INFINITY, &hit, &ctx->stats)) {
            if (s->env_count > 0 && depth >= opt->min_depth)
                sum = mf_rgb_add(sum, mf_rgb_mul(beta, escaped(s, dir, !prev_delta, prev_pdf)));
            break;
        }
        if (hit.light >= 0 && depth >= opt->min_depth) {
            struct mf_rgb le = emitted_hit(s, &hit, dir, !prev_delta, prev_pdf);
            sum = mf_rgb_add(sum, mf_rgb_mul(beta, le));
        }
        if (depth >= opt->max_depth)
            break;
        struct mf_material scratch;
        const struct mf_material *mat = mf_surface_material(s, &hit, &scratch);
        struct mf_frame fr = mf_surface_frame(s, &hit);
        struct mf_v3 wo = mf_frame_to_local(&fr, mf_v3_neg(dir));
        int delta = mf_bsdf_is_delta(mat);
        if (first_diffuse == 0 && !delta)
            first_diffuse = depth + 1;
        else if (opt->caustic_pass && first_diffuse >= 2 && depth == first_diffuse && delta)
            break; /* every longer path is the caustic pass's (render/caustic.h) */
        float u[7];
        vertex_numbers(sampler, u);
        if (!mf_bsdf_is_delta(mat) && depth + 1 >= opt->min_depth) {
            struct mf_rgb ld = next_event(ctx, &hit, &fr, wo, mat, u);
            sum = mf_rgb_add(sum, mf_rgb_mul(beta, ld));
        }
        struct mf_bsdf_sample bs;
        if (!mf_bsdf_sample(mat, wo, u[3], u[4], u[5], MF_TRANSPORT_RADIANCE, &bs))
            break;
        struct mf_rgb w = mf_rgb_scale(bs.f, fabsf(bs.wi.z) / bs.pdf);
        beta = mf_rgb_mul(beta, w);
        if (mf_rgb_is_black(beta))
            break;
        if (depth + 1 >= opt->rr_depth) {
            float q = fminf(1.0f, mf_rgb_max(w));
            if (!(u[6] < q))
                break;
            beta = mf_rgb_scale(beta, 1.0f / q);
        }
        prev_pdf = bs.pdf;
        prev_delta = bs.delta;
        struct mf_v3 wi = mf_frame_to_world(&fr, bs.wi);
        o = mf_ray_offset(hit.p, hit.n, hit.err, wi);
        dir = wi;
    }
    return sum;
}
