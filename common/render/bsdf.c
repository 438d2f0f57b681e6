#include "render/bsdf.h"

#include <complex.h>

#include "render/coated.h"
#include "render/ggx.h"
#include "render/warp.h"

static struct mf_ggx ggx_of(const struct mf_material *m)
{
    struct mf_ggx g = {m->alpha_u, m->alpha_v};
    return g;
}

static int is_smooth(const struct mf_material *m)
{
    return mf_maxf(m->alpha_u, m->alpha_v) < MF_MATERIAL_SMOOTH_ALPHA;
}

void mf_bsdf_prepare(struct mf_material *m)
{
    if (m->type == MF_MATERIAL_COATED_DIFFUSE)
        mf_coated_prepare(m);
}

/* Diffuse transmission picks reflection by its share of the larger channel. */
static float reflect_probability(const struct mf_material *m)
{
    float r = mf_rgb_max(m->albedo), t = mf_rgb_max(m->transmittance);
    return r + t > 0.0f ? r / (r + t) : 0.5f;
}

float mf_fresnel_dielectric(float cos_i, float eta)
{
    if (cos_i < 0.0f) {
        eta = 1.0f / eta;
        cos_i = -cos_i;
    }
    cos_i = fminf(cos_i, 1.0f);
    float sin2_t = (1.0f - cos_i * cos_i) / (eta * eta);
    if (sin2_t >= 1.0f)
        return 1.0f;
    float cos_t = sqrtf(1.0f - sin2_t);
    float r_parl = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    float r_perp = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    return 0.5f * (r_parl * r_parl + r_perp * r_perp);
}

float mf_fresnel_conductor(float cos_i, float eta, float k)
{
    cos_i = fminf(fmaxf(cos_i, 0.0f), 1.0f);
    float complex e = eta + k * I;
    float complex sin2_t = (1.0f - cos_i * cos_i) / (e * e);
    float complex cos_t = csqrtf(1.0f - sin2_t);
    float complex r_parl = (e * cos_i - cos_t) / (e * cos_i + cos_t);
    float complex r_perp = (cos_i - e * cos_t) / (cos_i + e * cos_t);
    float a = cabsf(r_parl), b = cabsf(r_perp);
    return 0.5f * (a * a + b * b);
}

/* Conductor Fresnel times the material's albedo (1 for a physical metal). */
static struct mf_rgb fresnel_conductor_rgb(const struct mf_material *m, float cos_i)
{
    return mf_rgb_mul(m->albedo, mf_rgb(mf_fresnel_conductor(cos_i, m->eta.r, m->k.r),
                                        mf_fresnel_conductor(cos_i, m->eta.g, m->k.g),
                                        mf_fresnel_conductor(cos_i, m->eta.b, m->k.b)));
}

static struct mf_v3 reflect(struct mf_v3 wo, struct mf_v3 n)
{
    return mf_v3_sub(mf_v3_scale(n, 2.0f * mf_v3_dot(wo, n)), wo);
}

/* Refracts wi about n (same side as wi or flipped); eta is inside/outside
 * relative to n. Returns 0 on total internal reflection. */
static int refract(struct mf_v3 wi, struct mf_v3 n, float eta, float *etap, struct mf_v3 *wt)
{
    float cos_i = mf_v3_dot(n, wi);
    if (cos_i < 0.0f) {
        eta = 1.0f / eta;
        cos_i = -cos_i;
        n = mf_v3_neg(n);
    }
    float sin2_t = fmaxf(0.0f, 1.0f - cos_i * cos_i) / (eta * eta);
    if (sin2_t >= 1.0f)
        return 0;
    float cos_t = sqrtf(1.0f - sin2_t);
    *wt = mf_v3_add(mf_v3_scale(mf_v3_neg(wi), 1.0f / eta), mf_v3_scale(n, cos_i / eta - cos_t));
    *etap = eta;
    return 1;
}

/* Reflection-only lobes are mirror-symmetric: evaluate in the upper half. */
static void to_upper(struct mf_v3 *wo, struct mf_v3 *wi)
{
    if (wo->z < 0.0f) {
        wo->z = -wo->z;
        wi->z = -wi->z;
    }
}

static struct mf_rgb conductor_eval(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi)
{
    to_upper(&wo, &wi);
    if (!(wi.z > 0.0f) || !(wo.z > 0.0f))
        return mf_rgb(0, 0, 0);
    struct mf_v3 wm = mf_v3_add(wo, wi);
    if (mf_v3_length_sq(wm) == 0.0f)
        return mf_rgb(0, 0, 0);
    wm = mf_v3_normalize(wm);
    struct mf_ggx g = ggx_of(m);
    float scale = mf_ggx_d(g, wm) * mf_ggx_g(g, wo, wi) / (4.0f * wo.z * wi.z);
    return mf_rgb_scale(fresnel_conductor_rgb(m, mf_v3_dot(wo, wm)), scale);
}

static float conductor_pdf(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi)
{
    to_upper(&wo, &wi);
    if (!(wi.z > 0.0f) || !(wo.z > 0.0f))
        return 0.0f;
    struct mf_v3 wm = mf_v3_add(wo, wi);
    if (mf_v3_length_sq(wm) == 0.0f)
        return 0.0f;
    wm = mf_v3_normalize(wm);
    float c = mf_v3_dot(wo, wm);
    return c > 0.0f ? mf_ggx_pdf_visible(ggx_of(m), wo, wm) / (4.0f * c) : 0.0f;
}

/* The half vector of a rough dielectric pair, in the upper hemisphere, with
 * the relative index etap of the side wi is on. Returns 0 for pairs no
 * microfacet can connect. */
static int dielectric_half(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi,
                           struct mf_v3 *wm, float *etap)
{
    int reflect_pair = wo.z * wi.z > 0.0f;
    *etap = reflect_pair ? 1.0f : (wo.z > 0.0f ? m->ior : 1.0f / m->ior);
    if (wo.z == 0.0f || wi.z == 0.0f)
        return 0;
    struct mf_v3 h = mf_v3_add(mf_v3_scale(wi, *etap), wo);
    if (mf_v3_length_sq(h) == 0.0f)
        return 0;
    h = mf_v3_normalize(h);
    if (h.z < 0.0f)
        h = mf_v3_neg(h);
    /* Both directions must see the microfacet from the side they are on. */
    if (mf_v3_dot(h, wi) * wi.z < 0.0f || mf_v3_dot(h, wo) * wo.z < 0.0f)
        return 0;
    *wm = h;
    return 1;
}

static struct mf_rgb dielectric_eval(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi,
                                     enum mf_transport mode)
{
    struct mf_v3 wm;
    float etap;
    if (!dielectric_half(m, wo, wi, &wm, &etap))
        return mf_rgb(0, 0, 0);
    struct mf_ggx g = ggx_of(m);
    float fr = mf_fresnel_dielectric(mf_v3_dot(wo, wm), m->ior);
    float dg = mf_ggx_d(g, wm) * mf_ggx_g(g, wo, wi);
    float v;
    if (etap == 1.0f) {
        v = dg * fr / fabsf(4.0f * wi.z * wo.z);
    } else {
        float a = mf_v3_dot(wi, wm) + mf_v3_dot(wo, wm) / etap;
        float denom = a * a * wi.z * wo.z;
        v = dg * (1.0f - fr) * fabsf(mf_v3_dot(wi, wm) * mf_v3_dot(wo, wm) / denom);
        /* Radiance is compressed into the denser medium (Veach 1997, 5.2). */
        if (mode == MF_TRANSPORT_RADIANCE)
            v /= etap * etap;
    }
    return mf_rgb(v, v, v);
}

static float dielectric_pdf(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi)
{
    struct mf_v3 wm;
    float etap;
    if (!dielectric_half(m, wo, wi, &wm, &etap))
        return 0.0f;
    float fr = mf_fresnel_dielectric(mf_v3_dot(wo, wm), m->ior);
    float pv = mf_ggx_pdf_visible(ggx_of(m), wo, wm);
    if (etap == 1.0f)
        return pv / (4.0f * fabsf(mf_v3_dot(wo, wm))) * fr;
    float a = mf_v3_dot(wi, wm) + mf_v3_dot(wo, wm) / etap;
    return pv * fabsf(mf_v3_dot(wi, wm)) / (a * a) * (1.0f - fr);
}

struct mf_rgb mf_bsdf_eval_any(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi,
                               enum mf_transport mode)
{
    switch (m->type) {
    case MF_MATERIAL_DIFFUSE:
        if (wo.z * wi.z > 0.0f)
            return mf_rgb_scale(m->albedo, MF_INV_PI);
        return mf_rgb(0, 0, 0);
    case MF_MATERIAL_CONDUCTOR:
        return is_smooth(m) ? mf_rgb(0, 0, 0) : conductor_eval(m, wo, wi);
    case MF_MATERIAL_DIELECTRIC:
        return is_smooth(m) ? mf_rgb(0, 0, 0) : dielectric_eval(m, wo, wi, mode);
    case MF_MATERIAL_COATED_DIFFUSE:
        return mf_coated_eval(m, wo, wi);
    case MF_MATERIAL_DIFFUSE_TRANSMISSION:
        if (wo.z == 0.0f || wi.z == 0.0f)
            return mf_rgb(0, 0, 0);
        return mf_rgb_scale(wo.z * wi.z > 0.0f ? m->albedo : m->transmittance, MF_INV_PI);
    }
    return mf_rgb(0, 0, 0);
}

float mf_bsdf_pdf_any(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi)
{
    switch (m->type) {
    case MF_MATERIAL_DIFFUSE:
        return wo.z * wi.z > 0.0f ? fabsf(wi.z) * MF_INV_PI : 0.0f;
    case MF_MATERIAL_CONDUCTOR:
        return is_smooth(m) ? 0.0f : conductor_pdf(m, wo, wi);
    case MF_MATERIAL_DIELECTRIC:
        return is_smooth(m) ? 0.0f : dielectric_pdf(m, wo, wi);
    case MF_MATERIAL_COATED_DIFFUSE:
        return mf_coated_pdf(m, wo, wi);
    case MF_MATERIAL_DIFFUSE_TRANSMISSION: {
        if (wo.z == 0.0f || wi.z == 0.0f)
            return 0.0f;
        float pr = reflect_probability(m);
        return (wo.z * wi.z > 0.0f ? pr : 1.0f - pr) * fabsf(wi.z) * MF_INV_PI;
    }
    }
    return 0.0f;
}

static int sample_diffuse(const struct mf_material *m, struct mf_v3 wo, float u1, float u2,
                          struct mf_bsdf_sample *out)
{
    struct mf_v3 wi = mf_warp_cosine_hemisphere(u1, u2);
    if (wo.z < 0.0f)
        wi.z = -wi.z;
    if (wi.z == 0.0f || wo.z == 0.0f)
        return 0;
    out->wi = wi;
    out->f = mf_rgb_scale(m->albedo, MF_INV_PI);
    out->pdf = fabsf(wi.z) * MF_INV_PI;
    out->delta = 0;
    return 1;
}

static int sample_diffuse_transmission(const struct mf_material *m, struct mf_v3 wo, float u1,
                                       float u2, float uc, struct mf_bsdf_sample *out)
{
    struct mf_v3 wi = mf_warp_cosine_hemisphere(u1, u2);
    float pr = reflect_probability(m);
    int reflected = uc < pr;
    if ((wo.z < 0.0f) == reflected)
        wi.z = -wi.z;
    if (wi.z == 0.0f || wo.z == 0.0f)
        return 0;
    out->wi = wi;
    out->f = mf_rgb_scale(reflected ? m->albedo : m->transmittance, MF_INV_PI);
    out->pdf = (reflected ? pr : 1.0f - pr) * fabsf(wi.z) * MF_INV_PI;
    out->delta = 0;
    return out->pdf > 0.0f && !mf_rgb_is_black(out->f);
}

static int sample_conductor(const struct mf_material *m, struct mf_v3 wo, float u1, float u2,
                            struct mf_bsdf_sample *out)
{
    if (wo.z == 0.0f)
        return 0;
    if (is_smooth(m)) {
        struct mf_v3 wi = mf_v3(-wo.x, -wo.y, wo.z);
        out->wi = wi;
        out->f = mf_rgb_scale(fresnel_conductor_rgb(m, fabsf(wi.z)), 1.0f / fabsf(wi.z));
        out->pdf = 1.0f;
        out->delta = 1;
        return 1;
    }
    struct mf_v3 wm = mf_ggx_sample_visible(ggx_of(m), wo, u1, u2);
    if (wo.z < 0.0f)
        wm = mf_v3_neg(wm);
    struct mf_v3 wi = reflect(wo, wm);
    if (!(wi.z * wo.z > 0.0f))
        return 0;
    out->wi = wi;
    out->f = conductor_eval(m, wo, wi);
    out->pdf = conductor_pdf(m, wo, wi);
    out->delta = 0;
    return out->pdf > 0.0f;
}

static int sample_smooth_dielectric(const struct mf_material *m, struct mf_v3 wo, float uc,
                                    enum mf_transport mode, struct mf_bsdf_sample *out)
{
    float fr = mf_fresnel_dielectric(wo.z, m->ior);
    out->delta = 1;
    if (uc < fr) {
        out->wi = mf_v3(-wo.x, -wo.y, wo.z);
        out->pdf = fr;
        out->f = mf_rgb(fr, fr, fr);
        out->f = mf_rgb_scale(out->f, 1.0f / fabsf(wo.z));
        return 1;
    }
    float etap;
    struct mf_v3 wi;
    if (!refract(wo, mf_v3(0, 0, 1), m->ior, &etap, &wi) || wi.z == 0.0f)
        return 0;
    float t = (1.0f - fr) / fabsf(wi.z);
    if (mode == MF_TRANSPORT_RADIANCE)
        t /= etap * etap;
    out->wi = wi;
    out->pdf = 1.0f - fr;
    out->f = mf_rgb(t, t, t);
    return 1;
}

static int sample_rough_dielectric(const struct mf_material *m, struct mf_v3 wo, float u1, float u2,
                                   float uc, enum mf_transport mode, struct mf_bsdf_sample *out)
{
    if (wo.z == 0.0f)
        return 0;
    struct mf_v3 wm = mf_ggx_sample_visible(ggx_of(m), wo, u1, u2);
    float fr = mf_fresnel_dielectric(mf_v3_dot(wo, wm), m->ior);
    struct mf_v3 wi;
    if (uc < fr) {
        wi = reflect(wo, wm);
        if (!(wi.z * wo.z > 0.0f))
            return 0;
    } else {
        float etap;
        if (!refract(wo, wm, m->ior, &etap, &wi) || !(wi.z * wo.z < 0.0f))
            return 0;
    }
    out->wi = wi;
    out->f = dielectric_eval(m, wo, wi, mode);
    out->pdf = dielectric_pdf(m, wo, wi);
    out->delta = 0;
    return out->pdf > 0.0f && !mf_rgb_is_black(out->f);
}

int mf_bsdf_sample(const struct mf_material *m, struct mf_v3 wo, float u1, float u2, float uc,
                   enum mf_transport mode, struct mf_bsdf_sample *out)
{
    switch (m->type) {
    case MF_MATERIAL_DIFFUSE:
        return sample_diffuse(m, wo, u1, u2, out);
    case MF_MATERIAL_CONDUCTOR:
        return sample_conductor(m, wo, u1, u2, out);
    case MF_MATERIAL_DIELECTRIC:
        if (is_smooth(m))
            return sample_smooth_dielectric(m, wo, uc, mode, out);
        return sample_rough_dielectric(m, wo, u1, u2, uc, mode, out);
    case MF_MATERIAL_COATED_DIFFUSE:
        return mf_coated_sample(m, wo, u1, u2, uc, out);
    case MF_MATERIAL_DIFFUSE_TRANSMISSION:
        return sample_diffuse_transmission(m, wo, u1, u2, uc, out);
    }
    return 0;
}

unsigned mf_bsdf_sample_used_any(const struct mf_material *m)
{
    switch (m->type) {
    case MF_MATERIAL_DIFFUSE:
        return 3u;
    case MF_MATERIAL_CONDUCTOR:
        return is_smooth(m) ? 0u : 3u; /* a mirror reflects without a number */
    case MF_MATERIAL_DIELECTRIC:
        return is_smooth(m) ? 4u : 7u;
    case MF_MATERIAL_COATED_DIFFUSE:
    case MF_MATERIAL_DIFFUSE_TRANSMISSION:
        break;
    }
    return 7u;
}
