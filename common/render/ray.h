/* Spawning rays from surfaces without self-intersection.
 *
 * A hit point carries err, a bound on the absolute rounding error of its
 * coordinates (derived from the magnitudes that produced it, so it scales
 * with the scene). A new ray starts at the point pushed by that bound along
 * the geometric normal, onto the side the ray leaves towards. No fixed
 * epsilon appears anywhere: scaling or translating a scene scales the
 * offsets with it. */
#ifndef MF_RENDER_RAY_H
#define MF_RENDER_RAY_H

#include <stdint.h>
#include <string.h>

#include "base/v3.h"

/* The fraction of a shadow segment left unchecked at its far end. Relative to
 * the segment, so scale-free. */
#define MF_RAY_SHADOW_END (1.0f - 1e-4f)

/* nextafterf(v, copysign(INFINITY, dir)), or v when dir is 0 or NaN, by
 * stepping v's bit pattern (the same results, without the library call):
 * away from zero the magnitude's bits grow by one (infinity stays), towards
 * zero they shrink by one, and a zero steps to the smallest denormal. */
static inline float next_float_away(float v, float dir)
{
    if (!(dir > 0.0f || dir < 0.0f) || v != v)
        return v;
    uint32_t b;
    memcpy(&b, &v, sizeof(b));
    uint32_t up = dir > 0.0f;
    if ((b & 0x7fffffffu) == 0)
        b = up ? 1u : 0x80000001u;
    else if ((b >> 31) != up)
        b += (b & 0x7fffffffu) != 0x7f800000u;
    else
        b--;
    memcpy(&v, &b, sizeof(v));
    return v;
}

/* p offset along n (unit) by err onto the side of w. Always inlined: the
 * compiler left it a call, and the call spilled the caller's floats. */
__attribute__((always_inline)) static inline struct mf_v3
mf_ray_offset(struct mf_v3 p, struct mf_v3 n, float err, struct mf_v3 w)
{
    if (err == 0.0f)
        return p;
    float d = (fabsf(n.x) + fabsf(n.y) + fabsf(n.z)) * err;
    if (mf_v3_dot(w, n) < 0.0f)
        d = -d;
    struct mf_v3 off = mf_v3_scale(n, d);
    struct mf_v3 o = mf_v3_add(p, off);
    return mf_v3(next_float_away(o.x, off.x), next_float_away(o.y, off.y),
                 next_float_away(o.z, off.z));
}

#endif
