/* What both scene loaders (pbrt-v4 and JSON) need to build textured
 * scenes: image textures read once per (file, encoding) and registered as
 * the scene's files (so that the farm ships them with the job), the names
 * of encodings and wrap modes, and the shading normals of a mesh moved to
 * world space with its triangles wound to face them. Single-threaded, for
 * the loader that owns the scene. */
#ifndef MF_RENDER_LOADER_H
#define MF_RENDER_LOADER_H

#include <stddef.h>
#include <stdint.h>

#include "image/teximage.h"
#include "render/scene.h"
#include "render/transform.h"

/* The images one load has read; zero it before the first use. */
struct mf_loader_images {
    struct mf_loader_image *entries;
    size_t count, cap;
};

/* pbrt-v4's encoding names: "sRGB", "linear" or "gamma G" (G > 0).
 * Returns 0, or MF_EINVAL for another name. */
int mf_loader_encoding(const char *name, enum mf_teximage_encoding *enc, float *gamma);

/* "repeat", "clamp" or "black". Returns 0, or MF_EINVAL for another name. */
int mf_loader_wrap(const char *name, enum mf_texture_wrap *out);

/* The scene's image for the file at path (already resolved and confined by
 * the loader) decoded with enc: read and added to the scene, with path as
 * one of its files, the first time; the same index after. Returns 0 and
 * sets *out, or a negative code with a reason naming the file in why. */
int mf_loader_image(struct mf_loader_images *images, struct mf_scene *scene, const char *path,
                    enum mf_teximage_encoding enc, float gamma, int32_t *out, char *why,
                    size_t why_size);

void mf_loader_images_close(struct mf_loader_images *images);

/* Object-space normals to world space by the inverse transpose of t, unit
 * length; a zero or non-finite normal stays zero (no shading normal there).
 * Returns 0, or MF_EINVAL when t is singular. */
int mf_loader_normals(const struct mf_transform *t, struct mf_v3 *n, size_t nv);

/* pbrt-v4's orientation rule: with shading normals, each triangle is wound
 * so that its geometric normal lies on its normals' side; without them
 * (normals NULL), every triangle is turned when flip is set. A triangle
 * with an index of nv or more is left alone (mf_scene_add_mesh refuses it). */
void mf_loader_orient(const struct mf_v3 *pos, size_t nv, uint32_t *idx, size_t nt,
                      const struct mf_v3 *normals, int flip);

#endif
