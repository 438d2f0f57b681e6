/* The scene loaders on arbitrary text, through their from-memory entries:
 * built twice, as fuzz_scene_pbrt (the pbrt-v4 parser) and, with
 * MF_FUZZ_JSON, as fuzz_scene_json (the JSON loader).
 * Mesh files are stubbed (mesh_stub.c). */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "base/log.h"
#include "render/scene.h"
#include "render/scene_json.h"
#include "render/scene_pbrt.h"

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    mf_log_set_level(MF_LOG_ERROR); /* unknown keys, skipped directives: warnings */
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    char *text = malloc(size + 1);
    if (text == NULL)
        return 0;
    memcpy(text, data, size);
    text[size] = '\0';
    struct mf_scene *scene = NULL;
    char err[1024];
#ifdef MF_FUZZ_JSON
    int rc = mf_scene_json_parse(&scene, text, "fuzz.json", "/nonexistent", err, sizeof(err));
#else
    int rc = mf_scene_pbrt_parse(&scene, text, "fuzz.pbrt", "/nonexistent", err, sizeof(err));
#endif
    if (rc == 0)
        mf_scene_destroy(scene);
    free(text);
    return 0;
}
