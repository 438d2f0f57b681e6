/* Frames from a peer: the input is a byte stream fed to the frame reader
 * in pieces (their sizes taken from the input), and also one payload for
 * mf_frame_unpack. Every envelope that unpacks is named, packed again and
 * unpacked again, then freed. */
#include <stdint.h>
#include <stdlib.h>

#include "base/error.h"
#include "net/frame.h"

/* Small enough that a hostile length is refused, large enough for film
 * deltas of the seed corpus. */
#define FUZZ_FRAME_LIMIT (1u << 20)

static int on_frame(void *user, mf_envelope_t *env)
{
    (void)user;
    (void)mf_frame_kind(env);
    uint8_t *buf;
    size_t len;
    if (mf_frame_pack(env, FUZZ_FRAME_LIMIT, &buf, &len) == 0) {
        mf_envelope_t *again;
        if (mf_frame_unpack(buf + 4, len - 4, mf_frame_budget(len - 4), &again) == 0)
            mf_frame_free(again);
        free(buf);
    }
    mf_frame_free(env);
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    mf_envelope_t *env;
    if (mf_frame_unpack(data, size, mf_frame_budget(size), &env) == 0)
        on_frame(NULL, env);
    struct mf_frame_reader r;
    mf_frame_reader_init(&r, FUZZ_FRAME_LIMIT);
    size_t piece = size > 0 ? (size_t)data[0] % 97 + 1 : 1;
    char why[256];
    for (size_t off = 0; off < size; off += piece) {
        size_t n = size - off < piece ? size - off : piece;
        if (mf_frame_reader_feed(&r, data + off, n, on_frame, NULL, why, sizeof(why)) < 0)
            break;
    }
    mf_frame_reader_close(&r);
    return 0;
}
