/* pbrt-v4 scene files, for the subset public research scenes use:
 * Camera "perspective", Film "rgb", Integrator maxdepth, the transform
 * directives, AttributeBegin/End, named and anonymous materials (diffuse,
 * conductor, dielectric), Shape trianglemesh / plymesh / sphere,
 * AreaLightSource "diffuse" and LightSource "point".
 *
 * Anything outside the subset is an error naming the directive and its
 * line, or a warning where skipping it cannot change the image's
 * expectation (a sampler, a pixel filter). */
#ifndef MF_RENDER_SCENE_PBRT_H
#define MF_RENDER_SCENE_PBRT_H

#include <stddef.h>

#include "render/scene.h"

/* Loads and finalizes a scene. On failure *out is untouched and err holds
 * one line naming the file, the line and what was wrong. */
int mf_scene_pbrt_load(struct mf_scene **out, const char *path, char *err, size_t err_size);
/* The same, refusing any file the scene names (mesh, image) that does not
 * lie inside the folder root (see mf_path_resolve_inside). */
int mf_scene_pbrt_load_in(struct mf_scene **out, const char *path, const char *root, char *err,
                          size_t err_size);

/* The same from a string; name stands for the file, base_dir resolves
 * relative file names (NULL: the current directory). */
int mf_scene_pbrt_parse(struct mf_scene **out, const char *text, const char *name,
                        const char *base_dir, char *err, size_t err_size);

#endif
