#include "render/texture.h"

#include <math.h>

/* Texel (x, y) of an image under a wrap mode; black outside for BLACK. */
static struct mf_rgb texel(const struct mf_image *im, enum mf_texture_wrap wrap, int x, int y)
{
    if (wrap == MF_WRAP_REPEAT) {
        x %= im->width;
        y %= im->height;
        x += x < 0 ? im->width : 0;
        y += y < 0 ? im->height : 0;
    } else if (wrap == MF_WRAP_CLAMP) {
        x = x < 0 ? 0 : (x >= im->width ? im->width - 1 : x);
        y = y < 0 ? 0 : (y >= im->height ? im->height - 1 : y);
    } else if (x < 0 || y < 0 || x >= im->width || y >= im->height) {
        return mf_rgb(0, 0, 0);
    }
    const float *p =
        im->pixels + ((size_t)y * (size_t)im->width + (size_t)x) * (size_t)im->channels;
    if (im->channels < 3)
        return mf_rgb(p[0], p[0], p[0]);
    return mf_rgb(p[0], p[1], p[2]);
}

/* Bilinear lookup at continuous image coordinates (s, t) in [0, 1]^2 with
 * t = 0 at the top. Non-finite coordinates give black. */
static struct mf_rgb bilerp(const struct mf_image *im, enum mf_texture_wrap wrap, float s, float t)
{
    float x = s * (float)im->width - 0.5f, y = t * (float)im->height - 0.5f;
    if (!(fabsf(x) < 1e9f) || !(fabsf(y) < 1e9f))
        return mf_rgb(0, 0, 0);
    float fx = floorf(x), fy = floorf(y);
    int xi = (int)fx, yi = (int)fy;
    float dx = x - fx, dy = y - fy;
    struct mf_rgb a = texel(im, wrap, xi, yi), b = texel(im, wrap, xi + 1, yi);
    struct mf_rgb c = texel(im, wrap, xi, yi + 1), d = texel(im, wrap, xi + 1, yi + 1);
    struct mf_rgb top = mf_rgb_add(mf_rgb_scale(a, 1.0f - dx), mf_rgb_scale(b, dx));
    struct mf_rgb bottom = mf_rgb_add(mf_rgb_scale(c, 1.0f - dx), mf_rgb_scale(d, dx));
    return mf_rgb_add(mf_rgb_scale(top, 1.0f - dy), mf_rgb_scale(bottom, dy));
}

static struct mf_rgb clamp_zero(struct mf_rgb c)
{
    return mf_rgb(fmaxf(c.r, 0.0f), fmaxf(c.g, 0.0f), fmaxf(c.b, 0.0f));
}

static struct mf_rgb image_rgb(const struct mf_scene *sc, const struct mf_texture *t, float u,
                               float v)
{
    float s = t->su * u + t->du, tt = t->sv * v + t->dv;
    struct mf_rgb c = mf_rgb_scale(bilerp(&sc->images[t->image], t->wrap, s, 1.0f - tt), t->scale);
    if (t->invert)
        c = mf_rgb(1.0f - c.r, 1.0f - c.g, 1.0f - c.b);
    return clamp_zero(c);
}

struct mf_rgb mf_texture_rgb(const struct mf_scene *sc, int32_t texture, float u, float v)
{
    /* Composite textures nest, but a loader only refers to textures made
     * before, so indices strictly decrease and the recursion ends. */
    const struct mf_texture *t = &sc->textures[texture];
    switch (t->type) {
    case MF_TEXTURE_CONSTANT:
        return t->value;
    case MF_TEXTURE_IMAGE:
        return image_rgb(sc, t, u, v);
    case MF_TEXTURE_CHECKER: {
        float s = t->su * u + t->du, tt = t->sv * v + t->dv;
        double sum = floor((double)s) + floor((double)tt);
        int even = fmod(sum, 2.0) == 0.0;
        return mf_texture_rgb(sc, even ? t->a : t->b, u, v);
    }
    case MF_TEXTURE_SCALE:
        return mf_rgb_mul(mf_texture_rgb(sc, t->a, u, v), mf_texture_rgb(sc, t->b, u, v));
    case MF_TEXTURE_MIX: {
        float w = mf_texture_float(sc, t->c, u, v);
        return mf_rgb_add(mf_rgb_scale(mf_texture_rgb(sc, t->a, u, v), 1.0f - w),
                          mf_rgb_scale(mf_texture_rgb(sc, t->b, u, v), w));
    }
    }
    return mf_rgb(0, 0, 0);
}

float mf_texture_float(const struct mf_scene *sc, int32_t texture, float u, float v)
{
    struct mf_rgb c = mf_texture_rgb(sc, texture, u, v);
    return (c.r + c.g + c.b) * (1.0f / 3.0f);
}

int mf_texture_is_constant(const struct mf_scene *sc, int32_t texture, struct mf_rgb *value)
{
    const struct mf_texture *t = &sc->textures[texture];
    struct mf_rgb a, b;
    switch (t->type) {
    case MF_TEXTURE_CONSTANT:
        *value = t->value;
        return 1;
    case MF_TEXTURE_SCALE:
        if (!mf_texture_is_constant(sc, t->a, &a) || !mf_texture_is_constant(sc, t->b, &b))
            return 0;
        *value = mf_rgb_mul(a, b);
        return 1;
    default:
        return 0;
    }
}
