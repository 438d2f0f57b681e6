/* pbrt-v4's "coateddiffuse" as a closed form: a rough dielectric coat
 * (GGX, index ior) over a Lambertian base (albedo), separated by a clear
 * layer of optical depth `thickness`.
 *
 * pbrt-v4 estimates this layered BSDF by a random walk between the two
 * interfaces. Here it is the sum of two deterministic lobes, so that f,
 * pdf and sampling are functions of their arguments alone and an MCMC
 * target stays one number per path:
 *   - the coat's single-scattering GGX reflection, D G F(wo.m) / (4 |wo.z| |wi.z|);
 *   - light refracted in at wi, attenuated through the layer, reflected by
 *     the base, bounced between base and coat (the geometric series with
 *     the coat's diffuse internal reflectance), and refracted out at wo:
 *       (1 - F(wi.z)) (1 - F(wo.z)) T(wi) T(wo) albedo
 *         / (pi ior^2 (1 - albedo F_int T_d^2)),
 *     with Fresnel at the macro-surface (as rough-plastic models do) and
 *     T(w) = exp(-thickness / cos of w refracted into the layer).
 * What the closed form leaves out is the coat's multiple scattering among
 * microfacets and the angular blur a rough coat gives the transmitted
 * light; both are second order at the roughness of published scenes.
 *
 * The lobe is chosen by uc with a probability that depends only on wo, so
 * pdf(wo, wi) is the exact mixture density of sample(). The material is
 * two-sided (as pbrt-v4's is): from below, both directions are mirrored. */
#ifndef MF_RENDER_COATED_H
#define MF_RENDER_COATED_H

#include "render/bsdf.h"

/* A smooth coat is given this GGX roughness: a lobe a fraction of a
 * degree wide instead of a Dirac delta, so the material stays one
 * connectible, non-delta surface for BDPT. */
#define MF_COATED_MIN_ALPHA 0.005f

void mf_coated_prepare(struct mf_material *m);
struct mf_rgb mf_coated_eval(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi);
float mf_coated_pdf(const struct mf_material *m, struct mf_v3 wo, struct mf_v3 wi);
int mf_coated_sample(const struct mf_material *m, struct mf_v3 wo, float u1, float u2, float uc,
                     struct mf_bsdf_sample *out);

#endif
