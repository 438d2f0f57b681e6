#include "render/scene_file.h"

#include <string.h>

#include "render/scene_json.h"
#include "render/scene_pbrt.h"

int mf_scene_file_load(struct mf_scene **out, const char *path, char *err, size_t err_size)
{
    return mf_scene_file_load_in(out, path, NULL, err, err_size);
}

int mf_scene_file_load_in(struct mf_scene **out, const char *path, const char *root, char *err,
                          size_t err_size)
{
    size_t n = strlen(path);
    if (n >= 5 && strcmp(path + n - 5, ".pbrt") == 0)
        return mf_scene_pbrt_load_in(out, path, root, err, err_size);
    return mf_scene_json_load_in(out, path, root, err, err_size);
}
