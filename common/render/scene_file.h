/* Loads a scene file by its format: pbrt-v4 for names ending in .pbrt,
 * otherwise the JSON format. */
#ifndef MF_RENDER_SCENE_FILE_H
#define MF_RENDER_SCENE_FILE_H

#include <stddef.h>

#include "render/scene.h"

int mf_scene_file_load(struct mf_scene **out, const char *path, char *err, size_t err_size);

#endif
