#include "render/envmap.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"
#include "base/log.h"
#include "image/teximage.h"
#include "render/scene.h"
#include "render/warp.h"

/* The equal-area map's Jacobian: the unit square has area 1, the sphere 4 pi. */
#define INV_4PI (0.25f * MF_INV_PI)

void mf_envmap_close(struct mf_envmap *m)
{
    free(m->pixels);
    mf_distrib2d_close(&m->dist);
    memset(m, 0, sizeof(*m));
}

/* The sampling weight of a pixel: its luminance, kept positive wherever a
 * component is (so that no direction with radiance has zero density). */
static float weight(struct mf_rgb c)
{
    return fmaxf(mf_rgb_luminance(c), 1e-3f * mf_rgb_max(c));
}

int mf_envmap_init(struct mf_envmap *m, const float *rgb, int size)
{
    memset(m, 0, sizeof(*m));
    if (size < 1)
        return MF_EINVAL;
    size_t n = (size_t)size * (size_t)size;
    m->pixels = malloc(n * sizeof(*m->pixels));
    float *w = malloc(n * sizeof(float));
    int rc = (m->pixels && w) ? 0 : MF_ENOMEM;
    double sum[3] = {0, 0, 0};
    for (size_t i = 0; i < n && rc == 0; i++) {
        const float *p = rgb + 3 * i;
        if (!isfinite(p[0]) || !isfinite(p[1]) || !isfinite(p[2]))
            rc = MF_EINVAL;
        struct mf_rgb c = mf_rgb(fmaxf(p[0], 0.0f), fmaxf(p[1], 0.0f), fmaxf(p[2], 0.0f));
        m->pixels[i] = c;
        w[i] = weight(c);
        sum[0] += (double)c.r;
        sum[1] += (double)c.g;
        sum[2] += (double)c.b;
    }
    if (rc == 0)
        rc = mf_distrib2d_init(&m->dist, w, size, size);
    free(w);
    if (rc < 0) {
        mf_envmap_close(m);
        return rc;
    }
    m->size = size;
    m->average = mf_rgb((float)(sum[0] / (double)n), (float)(sum[1] / (double)n),
                        (float)(sum[2] / (double)n));
    return 0;
}

static size_t pixel_index(const struct mf_envmap *m, float u, float v)
{
    int x = (int)(u * (float)m->size), y = (int)(v * (float)m->size);
    x = x < 0 ? 0 : (x >= m->size ? m->size - 1 : x);
    y = y < 0 ? 0 : (y >= m->size ? m->size - 1 : y);
    return (size_t)y * (size_t)m->size + (size_t)x;
}

struct mf_rgb mf_envmap_eval(const struct mf_envmap *m, struct mf_v3 w)
{
    float u, v;
    mf_warp_equal_area_square(w, &u, &v);
    return m->pixels[pixel_index(m, u, v)];
}

struct mf_v3 mf_envmap_sample(const struct mf_envmap *m, float u1, float u2, float *pdf)
{
    float u, v, p;
    mf_distrib2d_sample(&m->dist, u1, u2, &u, &v, &p);
    *pdf = p * INV_4PI;
    return mf_warp_equal_area_sphere(u, v);
}

float mf_envmap_pdf(const struct mf_envmap *m, struct mf_v3 w)
{
    float u, v;
    mf_warp_equal_area_square(w, &u, &v);
    /* The direction's own pixel, as eval() finds it (u, v may round to 1). */
    return m->dist.density[pixel_index(m, u, v)] * INV_4PI;
}

double mf_envmap_upper_irradiance(const struct mf_envmap *m)
{
    /* Every pixel covers 4 pi / n steradians; its centre stands for it. */
    double sum = 0.0;
    for (int y = 0; y < m->size; y++)
        for (int x = 0; x < m->size; x++) {
            struct mf_v3 w = mf_warp_equal_area_sphere(((float)x + 0.5f) / (float)m->size,
                                                       ((float)y + 0.5f) / (float)m->size);
            if (w.z > 0.0f)
                sum +=
                    (double)mf_rgb_luminance(m->pixels[(size_t)y * (size_t)m->size + (size_t)x]) *
                    (double)w.z;
        }
    return sum * 4.0 * M_PI / ((double)m->size * (double)m->size);
}

/* RGB of pixel i of img, whatever its channels. */
static void pixel_rgb(const struct mf_teximage *img, size_t i, float *out)
{
    const float *p = img->pixels + i * (size_t)img->channels;
    for (int c = 0; c < 3; c++)
        out[c] = img->channels >= 3 ? p[c] : p[0];
}

/* Copies img to packed RGB; checks every value and whether all are one. */
static int to_rgb(const struct mf_teximage *img, float *rgb, int *uniform, const char *path,
                  char *err, size_t err_size)
{
    size_t n = (size_t)img->width * (size_t)img->height;
    *uniform = 1;
    for (size_t i = 0; i < n; i++) {
        float *c = rgb + 3 * i;
        pixel_rgb(img, i, c);
        for (int k = 0; k < 3; k++) {
            if (!(c[k] >= 0.0f) || !isfinite(c[k])) {
                snprintf(err, err_size,
                         "%s: pixel %zu has a negative or non-finite value; not usable as "
                         "a light",
                         path, i);
                return MF_EINVAL;
            }
            if (c[k] != rgb[k])
                *uniform = 0;
        }
    }
    return 0;
}

int mf_envmap_read(const char *path, struct mf_envmap **map, struct mf_rgb *constant, int *width,
                   int *height, char *err, size_t err_size)
{
    struct mf_teximage img;
    *map = NULL;
    int rc = mf_teximage_read(path, MF_TEXIMAGE_SRGB, 1.0f, &img, err, err_size);
    if (rc < 0)
        return rc;
    *width = img.width;
    *height = img.height;
    size_t n = (size_t)img.width * (size_t)img.height;
    float *rgb = malloc(3 * n * sizeof(float));
    int uniform = 0;
    rc = rgb ? to_rgb(&img, rgb, &uniform, path, err, err_size) : MF_ENOMEM;
    mf_teximage_close(&img);
    if (rc == 0 && uniform) {
        *constant = mf_rgb(rgb[0], rgb[1], rgb[2]);
        rc = 1;
    } else if (rc == 0 && *width != *height) {
        snprintf(err, err_size,
                 "%s: the environment image is %d x %d; pbrt-v4's equal-area square "
                 "parameterisation needs a square image (convert a lat-long map, e.g. with "
                 "pbrt-v4's imgtool makeequiarea)",
                 path, *width, *height);
        rc = MF_EINVAL;
    } else if (rc == 0) {
        struct mf_envmap *m = malloc(sizeof(*m));
        rc = m ? mf_envmap_init(m, rgb, *width) : MF_ENOMEM;
        if (rc == MF_EINVAL)
            snprintf(err, err_size, "%s: the environment image is black everywhere", path);
        if (rc == 0)
            *map = m;
        else
            free(m);
    }
    if (rc == MF_ENOMEM)
        snprintf(err, err_size, "%s: out of memory", path);
    free(rgb);
    return rc;
}

int mf_envmap_read_for_scene(struct mf_scene *scene, const char *full, const char *where,
                             struct mf_envmap **map, struct mf_rgb *constant, char *err,
                             size_t err_size)
{
    int w, h, rc = mf_envmap_read(full, map, constant, &w, &h, err, err_size);
    if (rc < 0)
        return rc;
    if (rc == 1 && w != h)
        mf_log_warn("%s: %s is %d x %d, not square, but every pixel is the same: taken as a "
                    "constant radiance",
                    where, full, w, h);
    if (mf_scene_add_file(scene, full) < 0) {
        if (*map)
            mf_envmap_close(*map);
        free(*map);
        *map = NULL;
        return MF_ENOMEM;
    }
    return rc;
}
