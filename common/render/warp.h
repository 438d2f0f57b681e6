/* Warps from the unit square to common domains, with their densities.
 * Pure and header-only; each warp is a bijection so that primary-sample
 * mutations move the result continuously. */
#ifndef MF_RENDER_WARP_H
#define MF_RENDER_WARP_H

#include "base/v3.h"

/* Shirley-Chiu concentric map from [0,1)^2 to the unit disk. */
static inline void mf_warp_disk(float u1, float u2, float *x, float *y)
{
    float a = 2.0f * u1 - 1.0f, b = 2.0f * u2 - 1.0f;
    if (a == 0.0f && b == 0.0f) {
        *x = *y = 0.0f;
        return;
    }
    float r, phi;
    if (fabsf(a) > fabsf(b)) {
        r = a;
        phi = (MF_PI / 4.0f) * (b / a);
    } else {
        r = b;
        phi = (MF_PI / 2.0f) - (MF_PI / 4.0f) * (a / b);
    }
    *x = r * cosf(phi);
    *y = r * sinf(phi);
}

/* Cosine-weighted direction about +z; density cos(theta) / pi. */
static inline struct mf_v3 mf_warp_cosine_hemisphere(float u1, float u2)
{
    float x, y;
    mf_warp_disk(u1, u2, &x, &y);
    return mf_v3(x, y, sqrtf(fmaxf(0.0f, 1.0f - x * x - y * y)));
}

/* Uniform direction on the unit sphere; density 1 / (4 pi). */
static inline struct mf_v3 mf_warp_uniform_sphere(float u1, float u2)
{
    float z = 1.0f - 2.0f * u1;
    float r = sqrtf(fmaxf(0.0f, 1.0f - z * z));
    float phi = 2.0f * MF_PI * u2;
    return mf_v3(r * cosf(phi), r * sinf(phi), z);
}

/* Uniform barycentrics (b1, b2) on a triangle; b0 = 1 - b1 - b2. */
static inline void mf_warp_triangle(float u1, float u2, float *b1, float *b2)
{
    float su = sqrtf(u1);
    *b1 = 1.0f - su;
    *b2 = u2 * su;
}

#endif
