#include "render/surface.h"

#include <math.h>

#include "render/texture.h"

/* The step in (u, v) for bump mapping's finite differences: pbrt-v4's
 * value when a hit has no ray differentials. */
#define BUMP_DELTA 0.0005f

static float roughness_to_alpha(float r, int remap)
{
    float a = remap ? sqrtf(fmaxf(r, 0.0f)) : r;
    return fminf(fmaxf(a, 0.0f), 1.0f);
}

static struct mf_rgb clamp01(struct mf_rgb c)
{
    return mf_rgb(fminf(fmaxf(c.r, 0.0f), 1.0f), fminf(fmaxf(c.g, 0.0f), 1.0f),
                  fminf(fmaxf(c.b, 0.0f), 1.0f));
}

const struct mf_material *mf_surface_material_textured(const struct mf_scene *s,
                                                       const struct mf_hit *hit,
                                                       struct mf_material *m)
{
    const struct mf_material *src = &s->materials[hit->material];
    *m = *src;
    const int32_t *tex = src->tex;
    if (tex[MF_SLOT_ALBEDO] >= 0)
        m->albedo = clamp01(mf_texture_rgb(s, tex[MF_SLOT_ALBEDO], hit->u, hit->v));
    if (tex[MF_SLOT_TRANSMITTANCE] >= 0)
        m->transmittance = clamp01(mf_texture_rgb(s, tex[MF_SLOT_TRANSMITTANCE], hit->u, hit->v));
    if (tex[MF_SLOT_ALPHA_U] >= 0)
        m->alpha_u = roughness_to_alpha(mf_texture_float(s, tex[MF_SLOT_ALPHA_U], hit->u, hit->v),
                                        src->remap_roughness);
    if (tex[MF_SLOT_ALPHA_V] >= 0)
        m->alpha_v = roughness_to_alpha(mf_texture_float(s, tex[MF_SLOT_ALPHA_V], hit->u, hit->v),
                                        src->remap_roughness);
    return m;
}

/* dp/du and dp/dv of the hit's primitive. Returns 0 where the UVs are
 * degenerate (no parameterisation to bump along). */
static int surface_derivatives(const struct mf_scene *s, const struct mf_hit *hit,
                               struct mf_v3 *dpdu, struct mf_v3 *dpdv)
{
    if (hit->sphere) {
        const struct mf_sphere *sp = &s->spheres[hit->prim];
        struct mf_v3 d = mf_v3_sub(hit->p, sp->center);
        float rxy = sqrtf(d.x * d.x + d.y * d.y);
        if (!(rxy > 0.0f))
            return 0;
        float cphi = d.x / rxy, sphi = d.y / rxy;
        *dpdu = mf_v3(-2.0f * MF_PI * d.y, 2.0f * MF_PI * d.x, 0.0f);
        *dpdv = mf_v3_scale(mf_v3(d.z * cphi, d.z * sphi, -rxy), -MF_PI);
        return 1;
    }
    const uint32_t *t = s->indices + 3 * hit->prim;
    float uv[3][2] = {{0, 0}, {1, 0}, {1, 1}};
    if (s->tri_flags && (s->tri_flags[hit->prim] & MF_TRI_UV))
        for (int k = 0; k < 3; k++) {
            uv[k][0] = s->uvs[2 * t[k]];
            uv[k][1] = s->uvs[2 * t[k] + 1];
        }
    float du02 = uv[0][0] - uv[2][0], dv02 = uv[0][1] - uv[2][1];
    float du12 = uv[1][0] - uv[2][0], dv12 = uv[1][1] - uv[2][1];
    float det = du02 * dv12 - dv02 * du12;
    if (!(fabsf(det) > 1e-12f))
        return 0;
    struct mf_v3 dp02 = mf_v3_sub(s->positions[t[0]], s->positions[t[2]]);
    struct mf_v3 dp12 = mf_v3_sub(s->positions[t[1]], s->positions[t[2]]);
    float inv = 1.0f / det;
    *dpdu = mf_v3_scale(mf_v3_sub(mf_v3_scale(dp02, dv12), mf_v3_scale(dp12, dv02)), inv);
    *dpdv = mf_v3_scale(mf_v3_sub(mf_v3_scale(dp12, du02), mf_v3_scale(dp02, du12)), inv);
    return mf_v3_is_finite(*dpdu) && mf_v3_is_finite(*dpdv);
}

/* pbrt-v4's bump mapping by finite differences of the displacement along
 * u and v, over the shading normal (the dn/du terms are left out: the
 * loaders' meshes have no curvature data). */
static struct mf_v3 bumped_normal(const struct mf_scene *s, const struct mf_hit *hit, int32_t tex)
{
    struct mf_v3 dpdu, dpdv, ns = hit->ns;
    if (!surface_derivatives(s, hit, &dpdu, &dpdv))
        return ns;
    /* The shading tangents: the surface's, made perpendicular to ns. */
    dpdu = mf_v3_sub(dpdu, mf_v3_scale(ns, mf_v3_dot(dpdu, ns)));
    dpdv = mf_v3_sub(dpdv, mf_v3_scale(ns, mf_v3_dot(dpdv, ns)));
    float d = mf_texture_float(s, tex, hit->u, hit->v);
    float du = mf_texture_float(s, tex, hit->u + BUMP_DELTA, hit->v);
    float dv = mf_texture_float(s, tex, hit->u, hit->v + BUMP_DELTA);
    struct mf_v3 bu = mf_v3_add(dpdu, mf_v3_scale(ns, (du - d) / BUMP_DELTA));
    struct mf_v3 bv = mf_v3_add(dpdv, mf_v3_scale(ns, (dv - d) / BUMP_DELTA));
    struct mf_v3 n = mf_v3_cross(bu, bv);
    float len = mf_v3_length(n);
    if (!(len > 0.0f) || !isfinite(len))
        return ns;
    n = mf_v3_scale(n, 1.0f / len);
    return mf_v3_dot(n, ns) < 0.0f ? mf_v3_neg(n) : n;
}

struct mf_frame mf_surface_frame_bumped(const struct mf_scene *s, const struct mf_hit *hit)
{
    const struct mf_material *m = &s->materials[hit->material];
    return mf_frame_from_normal(bumped_normal(s, hit, m->tex[MF_SLOT_BUMP]));
}

float mf_surface_adjoint(struct mf_v3 wo, struct mf_v3 wi, struct mf_v3 ns, struct mf_v3 ng)
{
    float den = fabsf(mf_v3_dot(wo, ng)) * fabsf(mf_v3_dot(wi, ns));
    if (!(den > 0.0f))
        return 0.0f;
    return fabsf(mf_v3_dot(wo, ns)) * fabsf(mf_v3_dot(wi, ng)) / den;
}
