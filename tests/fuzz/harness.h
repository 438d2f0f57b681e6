/* What the two daemon harnesses (fuzz_coord_dispatch, fuzz_worker_frames)
 * share: a scratch folder of the process's own (in /dev/shm when it
 * exists), removed at exit, and the split of an input into frames. The
 * input after its first byte is a sequence of frames as on the wire (a
 * 4-byte big-endian length, then that many bytes of packed Envelope); a
 * length past the end takes what is left, so the last frame may be cut
 * short, as a peer that hangs up mid-frame would leave it. */
#ifndef MF_FUZZ_HARNESS_H
#define MF_FUZZ_HARNESS_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "base/log.h"
#include "base/path.h"

/* Frames one input may feed at most: enough for every seed, few enough
 * that one input stays fast. */
#define FUZZ_MAX_FRAMES 64

/* The fixture job's scene (fuzz_coord_dispatch) and the seeds' (seeds.c):
 * 4 x 4 pixels, a floor under a point light. */
#define FUZZ_SCENE_JSON                                                                            \
    "{\"camera\": {\"position\": [0, 1, -4], \"look_at\": [0, 0, 0], \"up\": [0, 1, 0], "          \
    "\"fov\": 40, \"resolution\": [4, 4]},\n"                                                      \
    " \"materials\": {\"white\": {\"type\": \"diffuse\", \"albedo\": [0.7, 0.7, 0.7]}},\n"         \
    " \"shapes\": [{\"type\": \"quad\", \"material\": \"white\", "                                 \
    "\"vertices\": [[-1, 0, -1], [1, 0, -1], [1, 0, 1], [-1, 0, 1]]}],\n"                          \
    " \"lights\": [{\"type\": \"point\", \"position\": [0, 3, 0], \"intensity\": [5, 5, 5]}]}\n"

static char fuzz_root[256];

static inline void fuzz_remove_root(void)
{
    if (fuzz_root[0])
        mf_path_remove_tree(fuzz_root);
}

/* The process's scratch folder, made once; each input works in a fresh
 * folder below it (fuzz_fresh_dir). Logging is kept to errors unless
 * MF_FUZZ_LOG is set. */
static inline const char *fuzz_scratch(const char *target)
{
    if (fuzz_root[0] == '\0') {
        const char *base = access("/dev/shm", W_OK) == 0 ? "/dev/shm" : "/tmp";
        snprintf(fuzz_root, sizeof(fuzz_root), "%s/%s-XXXXXX", base, target);
        if (mkdtemp(fuzz_root) == NULL) {
            perror(fuzz_root);
            abort();
        }
        atexit(fuzz_remove_root);
        if (getenv("MF_FUZZ_LOG") == NULL)
            mf_log_set_level(MF_LOG_ERROR);
    }
    return fuzz_root;
}

/* A folder below the scratch folder that does not exist yet. */
static inline void fuzz_fresh_dir(const char *target, char *out, size_t n)
{
    static unsigned long serial;
    snprintf(out, n, "%s/%lu", fuzz_scratch(target), serial++);
}

/* The length of the next frame at data[off] (header included). */
static inline size_t fuzz_next_frame(const uint8_t *data, size_t size, size_t off)
{
    size_t left = size - off;
    if (left < 4)
        return left;
    uint64_t len = (uint64_t)data[off] << 24 | (uint64_t)data[off + 1] << 16 |
                   (uint64_t)data[off + 2] << 8 | data[off + 3];
    return len + 4 <= left ? (size_t)len + 4 : left;
}

#endif
