/* mf_exr_read (the renderer's and the CLI's EXR reader, which reads from a
 * path) on arbitrary bytes written to a file of this process's own, both
 * for the default layer and for "stderr". */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <unistd.h>

#include "image/exr.h"

static char path[256];

static void remove_file(void)
{
    remove(path);
}

int LLVMFuzzerInitialize(int *argc, char ***argv);
int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    (void)argc;
    (void)argv;
    /* Memory-backed when there is /dev/shm: one file write per input. */
    const char *dir = access("/dev/shm", W_OK) == 0 ? "/dev/shm" : P_tmpdir;
    snprintf(path, sizeof(path), "%s/mf-fuzz-exr-%d.exr", dir, (int)getpid());
    atexit(remove_file);
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    FILE *f = fopen(path, "wb");
    if (f == NULL)
        abort();
    if (fwrite(data, 1, size, f) != size || fclose(f) != 0)
        abort();
    static const char *const layers[2] = {"", "stderr"};
    for (int i = 0; i < 2; i++) {
        int w, h;
        float *rgb;
        char err[512];
        if (mf_exr_read(path, layers[i], &w, &h, &rgb, err, sizeof(err)) == 0)
            free(rgb);
    }
    return 0;
}
