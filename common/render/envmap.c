#include "render/envmap.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"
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
