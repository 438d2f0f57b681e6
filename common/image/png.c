#include "image/png.h"

#include <math.h>
#include <png.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"

unsigned char mf_png_tonemap(float v)
{
    if (!(v > 0.0f))
        return 0;
    if (v >= 1.0f)
        return 255;
    float s = v <= 0.0031308f ? 12.92f * v : 1.055f * powf(v, 1.0f / 2.4f) - 0.055f;
    return (unsigned char)lrintf(s * 255.0f);
}

/* The tone-mapped 8-bit pixels, or NULL. */
static unsigned char *tonemap_all(int width, int height, const float *rgb, float exposure,
                                  png_image *img)
{
    size_t n = (size_t)width * (size_t)height * 3;
    unsigned char *px = malloc(n);
    if (px == NULL)
        return NULL;
    float scale = exp2f(exposure);
    for (size_t i = 0; i < n; i++)
        px[i] = mf_png_tonemap(rgb[i] * scale);
    memset(img, 0, sizeof(*img));
    img->version = PNG_IMAGE_VERSION;
    img->width = (png_uint_32)width;
    img->height = (png_uint_32)height;
    img->format = PNG_FORMAT_RGB;
    return px;
}

int mf_png_encode_preview(int width, int height, const float *rgb, float exposure, void **out,
                          size_t *len)
{
    if (width <= 0 || height <= 0)
        return MF_EINVAL;
    png_image img;
    unsigned char *px = tonemap_all(width, height, rgb, exposure, &img);
    if (px == NULL)
        return MF_ENOMEM;
    /* libpng sizes the file first, then writes it into our buffer. */
    png_alloc_size_t size = 0;
    int rc = MF_EPNG;
    void *buf = NULL;
    if (png_image_write_to_memory(&img, NULL, &size, 0, px, 0, NULL) && size > 0) {
        buf = malloc(size);
        rc = buf == NULL ? MF_ENOMEM : 0;
    }
    if (rc == 0 && !png_image_write_to_memory(&img, buf, &size, 0, px, 0, NULL))
        rc = MF_EPNG;
    free(px);
    if (rc < 0) {
        free(buf);
        return rc;
    }
    *out = buf;
    *len = (size_t)size;
    return 0;
}

int mf_png_write_preview(const char *path, int width, int height, const float *rgb, float exposure)
{
    if (width <= 0 || height <= 0)
        return MF_EINVAL;
    png_image img;
    unsigned char *px = tonemap_all(width, height, rgb, exposure, &img);
    if (px == NULL)
        return MF_ENOMEM;
    char tmp[4096];
    int rc = 0;
    if (snprintf(tmp, sizeof(tmp), "%s.tmp", path) >= (int)sizeof(tmp))
        rc = MF_EINVAL;
    else if (!png_image_write_to_file(&img, tmp, 0, px, 0, NULL))
        rc = MF_EPNG;
    else if (rename(tmp, path) != 0)
        rc = MF_EIO;
    if (rc < 0)
        remove(tmp);
    free(px);
    return rc;
}
