#include "render/ggx.h"

float mf_ggx_d(struct mf_ggx g, struct mf_v3 m)
{
    if (!(m.z > 0.0f))
        return 0.0f;
    float x = m.x / g.ax, y = m.y / g.ay;
    float e = x * x + y * y + m.z * m.z;
    return 1.0f / (MF_PI * g.ax * g.ay * e * e);
}

float mf_ggx_lambda(struct mf_ggx g, struct mf_v3 w)
{
    float z2 = w.z * w.z;
    if (z2 == 0.0f)
        return INFINITY;
    float t2 = (g.ax * g.ax * w.x * w.x + g.ay * g.ay * w.y * w.y) / z2;
    return 0.5f * (sqrtf(1.0f + t2) - 1.0f);
}

float mf_ggx_g1(struct mf_ggx g, struct mf_v3 w)
{
    return 1.0f / (1.0f + mf_ggx_lambda(g, w));
}

float mf_ggx_g(struct mf_ggx g, struct mf_v3 wo, struct mf_v3 wi)
{
    return 1.0f / (1.0f + mf_ggx_lambda(g, wo) + mf_ggx_lambda(g, wi));
}

float mf_ggx_pdf_visible(struct mf_ggx g, struct mf_v3 w, struct mf_v3 m)
{
    if (w.z < 0.0f)
        w = mf_v3_neg(w);
    if (w.z == 0.0f)
        return 0.0f;
    return mf_ggx_g1(g, w) * fmaxf(0.0f, mf_v3_dot(w, m)) * mf_ggx_d(g, m) / w.z;
}

struct mf_v3 mf_ggx_sample_visible(struct mf_ggx g, struct mf_v3 w, float u1, float u2)
{
    if (w.z < 0.0f)
        w = mf_v3_neg(w);
    /* Stretch to the hemisphere configuration (alpha = 1). */
    struct mf_v3 vh = mf_v3_normalize(mf_v3(g.ax * w.x, g.ay * w.y, w.z));
    float len2 = vh.x * vh.x + vh.y * vh.y;
    struct mf_v3 t1 = len2 > 0.0f ? mf_v3_scale(mf_v3(-vh.y, vh.x, 0.0f), 1.0f / sqrtf(len2))
                                  : mf_v3(1.0f, 0.0f, 0.0f);
    struct mf_v3 t2 = mf_v3_cross(vh, t1);
    /* Uniform disk point, squashed onto the visible half of the disk. */
    float r = sqrtf(u1), phi = 2.0f * MF_PI * u2;
    float p1 = r * cosf(phi), p2 = r * sinf(phi);
    float s = 0.5f * (1.0f + vh.z);
    p2 = (1.0f - s) * sqrtf(fmaxf(0.0f, 1.0f - p1 * p1)) + s * p2;
    float pz = sqrtf(fmaxf(0.0f, 1.0f - p1 * p1 - p2 * p2));
    struct mf_v3 nh =
        mf_v3_add(mf_v3_add(mf_v3_scale(t1, p1), mf_v3_scale(t2, p2)), mf_v3_scale(vh, pz));
    /* Unstretch. */
    return mf_v3_normalize(mf_v3(g.ax * nh.x, g.ay * nh.y, fmaxf(1e-7f, nh.z)));
}
