#include "render/loader.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/error.h"

struct mf_loader_image {
    char *path;
    enum mf_teximage_encoding encoding;
    float gamma;
    int32_t image;
};

int mf_loader_encoding(const char *name, enum mf_teximage_encoding *enc, float *gamma)
{
    *gamma = 1.0f;
    if (strcmp(name, "sRGB") == 0) {
        *enc = MF_TEXIMAGE_SRGB;
        return 0;
    }
    if (strcmp(name, "linear") == 0) {
        *enc = MF_TEXIMAGE_LINEAR;
        return 0;
    }
    if (strncmp(name, "gamma ", 6) == 0) {
        *gamma = strtof(name + 6, NULL);
        if (*gamma > 0.0f && isfinite(*gamma)) {
            *enc = MF_TEXIMAGE_GAMMA;
            return 0;
        }
    }
    return MF_EINVAL;
}

int mf_loader_wrap(const char *name, enum mf_texture_wrap *out)
{
    static const char *const names[] = {"repeat", "clamp", "black"};
    static const enum mf_texture_wrap modes[] = {MF_WRAP_REPEAT, MF_WRAP_CLAMP, MF_WRAP_BLACK};
    for (int i = 0; i < 3; i++)
        if (strcmp(name, names[i]) == 0) {
            *out = modes[i];
            return 0;
        }
    return MF_EINVAL;
}

static int32_t find_image(const struct mf_loader_images *c, const char *path,
                          enum mf_teximage_encoding enc, float gamma)
{
    for (size_t i = 0; i < c->count; i++) {
        const struct mf_loader_image *e = &c->entries[i];
        if (e->encoding == enc && e->gamma == gamma && strcmp(e->path, path) == 0)
            return e->image;
    }
    return -1;
}

int mf_loader_image(struct mf_loader_images *images, struct mf_scene *scene, const char *path,
                    enum mf_teximage_encoding enc, float gamma, int32_t *out, char *why,
                    size_t why_size)
{
    if ((*out = find_image(images, path, enc, gamma)) >= 0)
        return 0;
    struct mf_teximage img;
    memset(&img, 0, sizeof(img));
    int rc = mf_teximage_read(path, enc, gamma, &img, why, why_size);
    if (rc < 0)
        return rc;
    struct mf_image im = {img.width, img.height, img.channels, img.pixels};
    int idx = mf_scene_add_image(scene, &im); /* owns the pixels from here, also on failure */
    if (idx < 0 || mf_scene_add_file(scene, path) < 0 ||
        mf_array_reserve((void **)&images->entries, &images->cap, images->count + 1,
                         sizeof(*images->entries)) < 0)
        goto fail_memory;
    struct mf_loader_image *e = &images->entries[images->count];
    if ((e->path = strdup(path)) == NULL)
        goto fail_memory;
    e->encoding = enc;
    e->gamma = gamma;
    e->image = idx;
    images->count++;
    *out = idx;
    return 0;
fail_memory:
    snprintf(why, why_size, "%s: out of memory", path);
    return MF_ENOMEM;
}

void mf_loader_images_close(struct mf_loader_images *images)
{
    for (size_t i = 0; i < images->count; i++)
        free(images->entries[i].path);
    free(images->entries);
    memset(images, 0, sizeof(*images));
}

int mf_loader_normals(const struct mf_transform *t, struct mf_v3 *n, size_t nv)
{
    struct mf_transform inv;
    if (!mf_transform_inverse(t, &inv))
        return MF_EINVAL;
    for (size_t i = 0; i < nv; i++) {
        double w[3];
        for (int c = 0; c < 3; c++)
            w[c] = inv.m[0][c] * (double)n[i].x + inv.m[1][c] * (double)n[i].y +
                   inv.m[2][c] * (double)n[i].z;
        struct mf_v3 v = mf_v3((float)w[0], (float)w[1], (float)w[2]);
        float len = mf_v3_length(v);
        n[i] = len > 0.0f && isfinite(len) ? mf_v3_scale(v, 1.0f / len) : mf_v3(0, 0, 0);
    }
    return 0;
}

void mf_loader_orient(const struct mf_v3 *pos, size_t nv, uint32_t *idx, size_t nt,
                      const struct mf_v3 *normals, int flip)
{
    for (size_t i = 0; i < nt; i++) {
        uint32_t *t = idx + 3 * i;
        if (t[0] >= nv || t[1] >= nv || t[2] >= nv)
            continue;
        int f = flip;
        if (normals) {
            struct mf_v3 ng =
                mf_v3_cross(mf_v3_sub(pos[t[1]], pos[t[0]]), mf_v3_sub(pos[t[2]], pos[t[0]]));
            struct mf_v3 n = mf_v3_add(mf_v3_add(normals[t[0]], normals[t[1]]), normals[t[2]]);
            f = mf_v3_dot(ng, n) < 0.0f;
        }
        if (f) {
            uint32_t tmp = t[1];
            t[1] = t[2];
            t[2] = tmp;
        }
    }
}
