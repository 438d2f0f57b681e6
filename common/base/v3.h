/* Small 3-vector and RGB arithmetic, header-only. Geometry is float (what
 * Embree traces); sums over many terms live in double elsewhere. */
#ifndef MF_BASE_V3_H
#define MF_BASE_V3_H

#include <math.h>

#define MF_PI 3.14159265358979323846f
#define MF_INV_PI 0.31830988618379067154f

/* fmaxf and fminf exactly as glibc's (a NaN loses to a number; of two
 * equal numbers, b), inline: without leave to ignore NaNs the compiler
 * calls the library for them, and a call spills every live float. */
static inline float mf_maxf(float a, float b)
{
    return a > b || b != b ? a : b;
}
static inline float mf_minf(float a, float b)
{
    return a < b || b != b ? a : b;
}

struct mf_v3 {
    float x, y, z;
};

static inline struct mf_v3 mf_v3(float x, float y, float z)
{
    struct mf_v3 v = {x, y, z};
    return v;
}
static inline struct mf_v3 mf_v3_add(struct mf_v3 a, struct mf_v3 b)
{
    return mf_v3(a.x + b.x, a.y + b.y, a.z + b.z);
}
static inline struct mf_v3 mf_v3_sub(struct mf_v3 a, struct mf_v3 b)
{
    return mf_v3(a.x - b.x, a.y - b.y, a.z - b.z);
}
static inline struct mf_v3 mf_v3_mul(struct mf_v3 a, struct mf_v3 b)
{
    return mf_v3(a.x * b.x, a.y * b.y, a.z * b.z);
}
static inline struct mf_v3 mf_v3_scale(struct mf_v3 a, float s)
{
    return mf_v3(a.x * s, a.y * s, a.z * s);
}
static inline struct mf_v3 mf_v3_neg(struct mf_v3 a)
{
    return mf_v3(-a.x, -a.y, -a.z);
}
static inline float mf_v3_dot(struct mf_v3 a, struct mf_v3 b)
{
    return a.x * b.x + a.y * b.y + a.z * b.z;
}
static inline struct mf_v3 mf_v3_cross(struct mf_v3 a, struct mf_v3 b)
{
    return mf_v3(a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x);
}
static inline float mf_v3_length_sq(struct mf_v3 a)
{
    return mf_v3_dot(a, a);
}
static inline float mf_v3_length(struct mf_v3 a)
{
    return sqrtf(mf_v3_dot(a, a));
}
/* A zero vector stays zero rather than becoming NaN. */
static inline struct mf_v3 mf_v3_normalize(struct mf_v3 a)
{
    float l = mf_v3_length(a);
    return l > 0.0f ? mf_v3_scale(a, 1.0f / l) : a;
}
static inline struct mf_v3 mf_v3_abs(struct mf_v3 a)
{
    return mf_v3(fabsf(a.x), fabsf(a.y), fabsf(a.z));
}
static inline float mf_v3_max_component(struct mf_v3 a)
{
    return mf_maxf(a.x, mf_maxf(a.y, a.z));
}
static inline float mf_v3_get(struct mf_v3 a, int i)
{
    return i == 0 ? a.x : (i == 1 ? a.y : a.z);
}
static inline int mf_v3_is_finite(struct mf_v3 a)
{
    return isfinite(a.x) && isfinite(a.y) && isfinite(a.z);
}

/* Orthonormal basis around unit n (Duff et al. 2017, branchless). */
static inline void mf_v3_basis(struct mf_v3 n, struct mf_v3 *s, struct mf_v3 *t)
{
    float sign = copysignf(1.0f, n.z);
    float a = -1.0f / (sign + n.z);
    float b = n.x * n.y * a;
    *s = mf_v3(1.0f + sign * n.x * n.x * a, sign * b, -sign * n.x);
    *t = mf_v3(b, sign + n.y * n.y * a, -n.y);
}

/* A shading frame: world = x*s + y*t + z*n. */
struct mf_frame {
    struct mf_v3 s, t, n;
};

static inline struct mf_frame mf_frame_from_normal(struct mf_v3 n)
{
    struct mf_frame f;
    f.n = n;
    mf_v3_basis(n, &f.s, &f.t);
    return f;
}
static inline struct mf_v3 mf_frame_to_local(const struct mf_frame *f, struct mf_v3 v)
{
    return mf_v3(mf_v3_dot(v, f->s), mf_v3_dot(v, f->t), mf_v3_dot(v, f->n));
}
static inline struct mf_v3 mf_frame_to_world(const struct mf_frame *f, struct mf_v3 v)
{
    return mf_v3_add(mf_v3_add(mf_v3_scale(f->s, v.x), mf_v3_scale(f->t, v.y)),
                     mf_v3_scale(f->n, v.z));
}

struct mf_rgb {
    float r, g, b;
};

static inline struct mf_rgb mf_rgb(float r, float g, float b)
{
    struct mf_rgb c = {r, g, b};
    return c;
}
static inline struct mf_rgb mf_rgb_add(struct mf_rgb a, struct mf_rgb b)
{
    return mf_rgb(a.r + b.r, a.g + b.g, a.b + b.b);
}
static inline struct mf_rgb mf_rgb_mul(struct mf_rgb a, struct mf_rgb b)
{
    return mf_rgb(a.r * b.r, a.g * b.g, a.b * b.b);
}
static inline struct mf_rgb mf_rgb_scale(struct mf_rgb a, float s)
{
    return mf_rgb(a.r * s, a.g * s, a.b * s);
}
static inline int mf_rgb_is_black(struct mf_rgb a)
{
    return a.r == 0.0f && a.g == 0.0f && a.b == 0.0f;
}
static inline float mf_rgb_max(struct mf_rgb a)
{
    return mf_maxf(a.r, mf_maxf(a.g, a.b));
}
/* Rec. 709 luminance. */
static inline float mf_rgb_luminance(struct mf_rgb a)
{
    return 0.2126f * a.r + 0.7152f * a.g + 0.0722f * a.b;
}
static inline int mf_rgb_is_finite(struct mf_rgb a)
{
    return isfinite(a.r) && isfinite(a.g) && isfinite(a.b);
}

#endif
