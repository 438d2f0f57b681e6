/* The pbrt-v4 parser on arbitrary text, through its from-memory entry.
 * Mesh files are stubbed (mesh_stub.c). */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "base/log.h"
#include "render/scene.h"
#include "render/scene_pbrt.h"

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    mf_log_set_level(MF_LOG_ERROR); /* skipped directives are warnings */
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
    if (mf_scene_pbrt_parse(&scene, text, "fuzz.pbrt", "/nonexistent", err, sizeof(err)) == 0)
        mf_scene_destroy(scene);
    free(text);
    return 0;
}
