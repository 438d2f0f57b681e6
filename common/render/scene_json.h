/* The JSON scene format (docs/scene-format.md). Uses jansson.
 *
 * Errors name the file, then the line and column (syntax) or the key path
 * such as shapes[2].material (meaning), then what was expected. Unknown
 * keys are logged as warnings. Relative mesh paths resolve against the
 * scene file's folder. */
#ifndef MF_RENDER_SCENE_JSON_H
#define MF_RENDER_SCENE_JSON_H

#include <stddef.h>

#include "render/scene.h"

/* Loads and finalizes a scene. On failure *out is untouched and err holds
 * one line naming what was wrong. */
int mf_scene_json_load(struct mf_scene **out, const char *path, char *err, size_t err_size);
/* The same, refusing any mesh file that does not lie inside the folder
 * root (see mf_path_resolve_inside). */
int mf_scene_json_load_in(struct mf_scene **out, const char *path, const char *root, char *err,
                          size_t err_size);

/* The same from a string; name stands for the file in messages and base_dir
 * resolves relative mesh paths (NULL: the current directory). */
int mf_scene_json_parse(struct mf_scene **out, const char *text, const char *name,
                        const char *base_dir, char *err, size_t err_size);

#endif
