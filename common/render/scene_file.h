/* Loads a scene file by its format: pbrt-v4 for names ending in .pbrt,
 * otherwise the JSON format. */
#ifndef MF_RENDER_SCENE_FILE_H
#define MF_RENDER_SCENE_FILE_H

#include <stddef.h>

#include "render/scene.h"

int mf_scene_file_load(struct mf_scene **out, const char *path, char *err, size_t err_size);
/* The same, for a scene whose files are exactly those in the folder root
 * (a job's submitted files): any file it names outside root is refused,
 * with a message naming the file as the scene wrote it. */
int mf_scene_file_load_in(struct mf_scene **out, const char *path, const char *root, char *err,
                          size_t err_size);

#endif
