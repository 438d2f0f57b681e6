/* An environment image in pbrt-v4's equal-area square parameterisation
 * (render/warp.h): radiance by direction in the light's own space (+z up),
 * nearest-pixel lookup, and importance sampling by a piecewise-constant
 * distribution over the pixels weighted by luminance. Pure; an initialized
 * map is read-only and may be shared by any number of threads. */
#ifndef MF_RENDER_ENVMAP_H
#define MF_RENDER_ENVMAP_H

#include <stddef.h>

#include "base/v3.h"
#include "render/distrib2d.h"

struct mf_envmap {
    int size;              /* size x size pixels */
    struct mf_rgb *pixels; /* row 0 at the top (v = 0) */
    struct mf_distrib2d dist;
    struct mf_rgb average; /* over the pixels: over the sphere, since they have equal areas */
};

/* Copies rgb (size * size * 3 floats, row 0 at the top). Negative values
 * are clamped to zero. Fails with MF_EINVAL for size < 1, a non-finite
 * value or an image that is black everywhere; MF_ENOMEM. */
int mf_envmap_init(struct mf_envmap *m, const float *rgb, int size);
void mf_envmap_close(struct mf_envmap *m);

/* Radiance arriving from unit direction w (light space). */
struct mf_rgb mf_envmap_eval(const struct mf_envmap *m, struct mf_v3 w);

/* A unit direction (light space) with density *pdf per steradian. */
struct mf_v3 mf_envmap_sample(const struct mf_envmap *m, float u1, float u2, float *pdf);

/* The density per steradian of mf_envmap_sample() at unit direction w. */
float mf_envmap_pdf(const struct mf_envmap *m, struct mf_v3 w);

/* Reads an environment image file (any format of image/teximage.h; 8-bit
 * files are taken as sRGB-encoded, as pbrt-v4 does; alpha is dropped, grey
 * is grey). Returns 0 with *map set (from malloc, for the caller to close
 * and free) for a square image; 1 with *map NULL and *constant set when
 * every pixel is the same, whatever the shape, since the mapping does not
 * matter then; or a negative code with a reason in err naming the file: an
 * image that is not square (the equal-area square is square; a lat-long map
 * must be converted), one with a negative or non-finite pixel, or one that
 * is black everywhere. *width, *height: the image's size. */
int mf_envmap_read(const char *path, struct mf_envmap **map, struct mf_rgb *constant, int *width,
                   int *height, char *err, size_t err_size);

struct mf_scene;

/* mf_envmap_read for an image a scene file names (full: its resolved
 * path), with what both scene formats do around it: a non-square image
 * taken as a constant is warned about (where: the scene file and line or
 * key, for the message), and the file is added to the scene's files.
 * Returns as mf_envmap_read; on MF_ENOMEM nothing is kept. */
int mf_envmap_read_for_scene(struct mf_scene *scene, const char *full, const char *where,
                             struct mf_envmap **map, struct mf_rgb *constant, char *err,
                             size_t err_size);

/* Illuminance-like integral of the map's luminance times max(0, cos) to +z,
 * over the sphere: what an upward-facing patch receives. */
double mf_envmap_upper_irradiance(const struct mf_envmap *m);

#endif
