/* The anisotropic GGX (Trowbridge-Reitz) microfacet distribution with the
 * height-correlated Smith masking term, and Heitz's (2018) sampling of the
 * visible normals. Directions are in the local frame (normal = +z). */
#ifndef MF_RENDER_GGX_H
#define MF_RENDER_GGX_H

#include "base/v3.h"

struct mf_ggx {
    float ax, ay;
};

/* D(m) for a normal m with m.z > 0; 0 otherwise. */
float mf_ggx_d(struct mf_ggx g, struct mf_v3 m);
/* Smith's Lambda(w); symmetric in the sign of w.z. */
float mf_ggx_lambda(struct mf_ggx g, struct mf_v3 w);
float mf_ggx_g1(struct mf_ggx g, struct mf_v3 w);
float mf_ggx_g(struct mf_ggx g, struct mf_v3 wo, struct mf_v3 wi);
/* Density of visible normals seen from w: G1(w) max(0, w.m) D(m) / |w.z|,
 * where w is first flipped into the upper hemisphere. */
float mf_ggx_pdf_visible(struct mf_ggx g, struct mf_v3 w, struct mf_v3 m);
/* A visible normal (m.z >= 0) seen from w (either hemisphere). */
struct mf_v3 mf_ggx_sample_visible(struct mf_ggx g, struct mf_v3 w, float u1, float u2);

#endif
