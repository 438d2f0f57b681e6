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

int mf_png_write_preview(const char *path, int width, int height, const float *rgb, float exposure)
{
    if (width <= 0 || height <= 0)
        return MF_EINVAL;
    size_t n = (size_t)width * (size_t)height * 3;
    unsigned char *px = malloc(n);
    if (px == NULL)
        return MF_ENOMEM;
    float scale = exp2f(exposure);
    for (size_t i = 0; i < n; i++)
        px[i] = mf_png_tonemap(rgb[i] * scale);
    png_image img;
    memset(&img, 0, sizeof(img));
    img.version = PNG_IMAGE_VERSION;
    img.width = (png_uint_32)width;
    img.height = (png_uint_32)height;
    img.format = PNG_FORMAT_RGB;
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
