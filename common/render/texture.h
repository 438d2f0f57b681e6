/* Texture lookups: deterministic functions of a hit's (u, v), so that a
 * primary-sample vector still maps to one path contribution. Pure functions
 * over a finalized scene; thread-safe.
 *
 * Images are filtered bilinearly (no ray differentials); pbrt-v4's
 * convention flips t, so v = 1 is the image's top row. */
#ifndef MF_RENDER_TEXTURE_H
#define MF_RENDER_TEXTURE_H

#include "render/scene.h"

/* The texture's colour at (u, v). A single-channel image gives grey. */
struct mf_rgb mf_texture_rgb(const struct mf_scene *scene, int32_t texture, float u, float v);

/* The texture's scalar at (u, v): an RGB image gives its channel average,
 * as pbrt-v4's float image textures do. */
float mf_texture_float(const struct mf_scene *scene, int32_t texture, float u, float v);

/* 1 when the texture's value is the same everywhere (a constant, or built
 * only of constants); then *value holds it. */
int mf_texture_is_constant(const struct mf_scene *scene, int32_t texture, struct mf_rgb *value);

#endif
