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
    return mf_v3(x, y, sqrtf(mf_maxf(0.0f, 1.0f - x * x - y * y)));
}

/* Uniform direction on the unit sphere; density 1 / (4 pi). */
static inline struct mf_v3 mf_warp_uniform_sphere(float u1, float u2)
{
    float z = 1.0f - 2.0f * u1;
    float r = sqrtf(mf_maxf(0.0f, 1.0f - z * z));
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

/* Clarberg's equal-area map ("Fast Equal-Area Mapping of the (Hemi)Sphere
 * using SIMD", 2008) from [0,1)^2 to the unit sphere, in pbrt-v4's
 * orientation: the inner diamond |2u-1| + |2v-1| < 1 is the +z hemisphere,
 * the four corners the -z one, and the signs of 2u-1 and 2v-1 are those of x
 * and y. Equal area means a constant Jacobian: a density p on the square is
 * p / (4 pi) per steradian. */
static inline struct mf_v3 mf_warp_equal_area_sphere(float u, float v)
{
    float a = 2.0f * u - 1.0f, b = 2.0f * v - 1.0f;
    float au = fabsf(a), av = fabsf(b);
    /* Signed distance from the diamond's edge: positive inside (z > 0). */
    float sd = 1.0f - (au + av);
    float r = 1.0f - fabsf(sd);
    /* Within a quadrant phi runs from the x axis (av = 0) to the y axis. */
    float phi = (r == 0.0f ? 1.0f : (av - au) / r + 1.0f) * (MF_PI / 4.0f);
    float z = copysignf(1.0f - r * r, sd);
    float s = r * sqrtf(mf_maxf(0.0f, 2.0f - r * r));
    return mf_v3(copysignf(cosf(phi), a) * s, copysignf(sinf(phi), b) * s, z);
}

/* The inverse of mf_warp_equal_area_sphere for a unit direction. */
static inline void mf_warp_equal_area_square(struct mf_v3 w, float *u, float *v)
{
    float ax = fabsf(w.x), ay = fabsf(w.y);
    float r = sqrtf(mf_maxf(0.0f, 1.0f - fabsf(w.z)));
    /* The angle in the quadrant as a fraction of a right angle. */
    float phi = (ax == 0.0f && ay == 0.0f) ? 0.0f : atan2f(ay, ax) * (2.0f / MF_PI);
    float b = phi * r, a = r - b;
    if (w.z < 0.0f) {
        /* Fold the -z hemisphere out into the corners. */
        float t = a;
        a = 1.0f - b;
        b = 1.0f - t;
    }
    *u = 0.5f * (copysignf(a, w.x) + 1.0f);
    *v = 0.5f * (copysignf(b, w.y) + 1.0f);
}

#endif
