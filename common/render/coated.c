#include "render/coated.h"

#include "render/ggx.h"
#include "render/warp.h"

static struct mf_ggx coat_ggx(const struct mf_material *m)
{
    struct mf_ggx g = {fmaxf(m->alpha_u, MF_COATED_MIN_ALPHA),
                       fmaxf(m->alpha_v, MF_COATED_MIN_ALPHA)};
    return g;
}

/* Cosine of w (given by its cosine to the normal, outside) refracted into
 * the coat of index eta. */
static float cos_inside(float cos_o, float eta)
{
    float sin2 = fmaxf(0.0f, 1.0f - cos_o * cos_o) / (eta * eta);
    return sqrtf(fmaxf(0.0f, 1.0f - sin2));
}

static float layer_t(const struct mf_material *m, float cos_o)
{
    if (m->thickness <= 0.0f)
        return 1.0f;
    float c = cos_inside(cos_o, m->ior);
    return c > 0.0f ? expf(-m->thickness / c) : 0.0f;
}

void mf_coated_prepare(struct mf_material *m)
{
    /* Cosine-weighted hemispherical averages by the midpoint rule in
     * mu = cos(theta): 2 mu dmu is the cosine-weighted measure. Fresnel
     * from inside includes total internal reflection. */
    const int n = 512;
    double fdr = 0.0, td = 0.0;
    for (int i = 0; i < n; i++) {
        double mu = (i + 0.5) / n;
        fdr += 2.0 * mu * (double)mf_fresnel_dielectric(-(float)mu, m->ior) / n;
        td += 2.0 * mu * (m->thickness > 0.0f ? exp(-(double)m->thickness / mu) : 1.0) / n;
    }
    m->coat_fdr_int = (float)fdr;
    m->coat_t_diffuse = (float)td;
}

/* Probability of sampling the coat's lobe from wo (upper hemisphere). */
static float coat_probability(const struct mf_material *m, float cos_o)
{
    float fr = mf_fresnel_dielectric(cos_o, m->ior);
    float base = (1.0f - fr) * fmaxf(mf_rgb_max(m->albedo), 0.05f);
    return fminf(fmaxf(fr / (fr + base), 0.1f), 0.9f);
}

static void to_upper(struct mf_v3 *wo, struct mf_v3 *wi)
{
    if (wo->z < 0.0f) {
        wo->z = -wo->z;
        wi->z = -wi->z;
    }
}

static float coat_f(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi)
{
    struct mf_v3 wm = mf_v3_add(wo, wi);
    if (mf_v3_length_sq(wm) == 0.0f)
        return 0.0f;
    wm = mf_v3_normalize(wm);
    struct mf_ggx g = coat_ggx(m);
    float fr = mf_fresnel_dielectric(mf_v3_dot(wo, wm), m->ior);
    return mf_ggx_d(g, wm) * mf_ggx_g(g, wo, wi) * fr / (4.0f * wo.z * wi.z);
}

static float coat_pdf(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi)
{
    struct mf_v3 wm = mf_v3_add(wo, wi);
    if (mf_v3_length_sq(wm) == 0.0f)
        return 0.0f;
    wm = mf_v3_normalize(wm);
    float c = mf_v3_dot(wo, wm);
    return c > 0.0f ? mf_ggx_pdf_visible(coat_ggx(m), wo, wm) / (4.0f * c) : 0.0f;
}

static struct mf_rgb base_f(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi)
{
    float t = (1.0f - mf_fresnel_dielectric(wi.z, m->ior)) *
              (1.0f - mf_fresnel_dielectric(wo.z, m->ior)) * layer_t(m, wi.z) * layer_t(m, wo.z) /
              (MF_PI * m->ior * m->ior);
    float loop = m->coat_fdr_int * m->coat_t_diffuse * m->coat_t_diffuse;
    struct mf_rgb a = m->albedo;
    return mf_rgb(t * a.r / (1.0f - a.r * loop), t * a.g / (1.0f - a.g * loop),
                  t * a.b / (1.0f - a.b * loop));
}

struct mf_rgb mf_coated_eval(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi)
{
    to_upper(&wo, &wi);
    if (!(wo.z > 0.0f) || !(wi.z > 0.0f))
        return mf_rgb(0, 0, 0);
    float spec = coat_f(m, wo, wi);
    struct mf_rgb f = base_f(m, wo, wi);
    return mf_rgb(f.r + spec, f.g + spec, f.b + spec);
}

float mf_coated_pdf(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi)
{
    to_upper(&wo, &wi);
    if (!(wo.z > 0.0f) || !(wi.z > 0.0f))
        return 0.0f;
    float pc = coat_probability(m, wo.z);
    return pc * coat_pdf(m, wo, wi) + (1.0f - pc) * wi.z * MF_INV_PI;
}

int mf_coated_sample(const struct mf_material *m, struct mf_v3 wo, float u1, float u2, float uc,
                     struct mf_bsdf_sample *out)
{
    float sign = wo.z < 0.0f ? -1.0f : 1.0f;
    struct mf_v3 up = mf_v3(wo.x, wo.y, fabsf(wo.z));
    if (up.z == 0.0f)
        return 0;
    struct mf_v3 wi;
    if (uc < coat_probability(m, up.z)) {
        struct mf_v3 wm = mf_ggx_sample_visible(coat_ggx(m), up, u1, u2);
        wi = mf_v3_sub(mf_v3_scale(wm, 2.0f * mf_v3_dot(up, wm)), up);
    } else {
        wi = mf_warp_cosine_hemisphere(u1, u2);
    }
    if (!(wi.z > 0.0f))
        return 0;
    out->wi = mf_v3(wi.x, wi.y, sign * wi.z);
    out->f = mf_coated_eval(m, wo, out->wi);
    out->pdf = mf_coated_pdf(m, wo, out->wi);
    out->delta = 0;
    return out->pdf > 0.0f && !mf_rgb_is_black(out->f);
}
