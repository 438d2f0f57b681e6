/* Scattering at a surface, in the local shading frame (normal = +z; wo and
 * wi both point away from the surface). Pure functions of the material.
 *
 * Diffuse and conductor surfaces reflect on both sides. A dielectric's
 * normal points outwards: wo.z > 0 is outside, and ior is inside / outside.
 *
 * f excludes the cosine. For delta (perfectly smooth) lobes eval and pdf
 * return 0, and sample returns f and pdf as the coefficients of the Dirac
 * delta, so f * |cos| / pdf is the sample's weight as usual. */
#ifndef MF_RENDER_BSDF_H
#define MF_RENDER_BSDF_H

#include <math.h>

#include "render/scene.h"

enum mf_transport { MF_TRANSPORT_RADIANCE, MF_TRANSPORT_IMPORTANCE };

struct mf_bsdf_sample {
    struct mf_v3 wi;
    struct mf_rgb f;
    float pdf; /* solid angle */
    int delta;
};

/* Whether the material scatters only in delta directions (smooth
 * conductors and dielectrics). Inline: every vertex asks. */
static inline int mf_bsdf_is_delta(const struct mf_material *m)
{
    return (m->type == MF_MATERIAL_CONDUCTOR || m->type == MF_MATERIAL_DIELECTRIC) &&
           mf_maxf(m->alpha_u, m->alpha_v) < MF_MATERIAL_SMOOTH_ALPHA;
}

/* Derives a material's constants (the coat's averages) from its
 * parameters; mf_scene_add_material() calls it. Call it again after
 * changing a material's parameters by hand. */
void mf_bsdf_prepare(struct mf_material *m);

/* Any material; mf_bsdf_eval and mf_bsdf_pdf below are the same
 * functions with the diffuse case inline, since BDPT's densities and
 * connections call them for every vertex and diffuse is the common case
 * (the same expressions, so the same bits). */
struct mf_rgb mf_bsdf_eval_any(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi,
                               enum mf_transport mode);
float mf_bsdf_pdf_any(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi);

static inline struct mf_rgb mf_bsdf_eval(const struct mf_material *m, struct mf_v3 wo,
                                         struct mf_v3 wi, enum mf_transport mode)
{
    if (m->type != MF_MATERIAL_DIFFUSE)
        return mf_bsdf_eval_any(m, wo, wi, mode);
    return wo.z * wi.z > 0.0f ? mf_rgb_scale(m->albedo, MF_INV_PI) : mf_rgb(0, 0, 0);
}

static inline float mf_bsdf_pdf(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi)
{
    if (m->type != MF_MATERIAL_DIFFUSE)
        return mf_bsdf_pdf_any(m, wo, wi);
    return wo.z * wi.z > 0.0f ? fabsf(wi.z) * MF_INV_PI : 0.0f;
}

/* Consumes exactly three numbers (u1, u2 for the direction, uc for the lobe)
 * whatever the material, so a path's sample layout does not depend on what
 * it hits. Returns 0 when no direction is produced (out untouched). */
int mf_bsdf_sample(const struct mf_material *m, struct mf_v3 wo, float u1, float u2, float uc,
                   enum mf_transport mode, struct mf_bsdf_sample *out);

/* Which of those three numbers mf_bsdf_sample reads for this material: bit
 * 0 for u1, 1 for u2, 2 for uc (a sampler may pass over the others, see
 * mf_sampler_next_used). */
unsigned mf_bsdf_sample_used_any(const struct mf_material *m);

/* Inline for diffuse, which reads u1 and u2 only. */
static inline unsigned mf_bsdf_sample_used(const struct mf_material *m)
{
    return m->type == MF_MATERIAL_DIFFUSE ? 3u : mf_bsdf_sample_used_any(m);
}

/* Unpolarized Fresnel reflectance of a dielectric; cos_i may be negative
 * (inside), eta is inside / outside. */
float mf_fresnel_dielectric(float cos_i, float eta);
/* Conductor Fresnel for one channel with complex index eta + i k. */
float mf_fresnel_conductor(float cos_i, float eta, float k);

#endif
