/* Frames on the wire: a 4-byte big-endian length, then one packed
 * metrofarm.v1.Envelope (design section 4, docs/protocol.md).
 *
 * The length is checked against a limit before anything is allocated, and
 * unpacking goes through an allocator with a byte budget, so a peer cannot
 * make this process allocate much more than the frames it actually sent. */
#ifndef MF_NET_FRAME_H
#define MF_NET_FRAME_H

#include <stddef.h>
#include <stdint.h>

#include "metrofarm.pb-c.h"

typedef Metrofarm__V1__Envelope mf_envelope_t;

#define MF_PROTO_MAJOR 1u
#define MF_PROTO_MINOR 6u
#define MF_FRAME_DEFAULT_LIMIT (64u << 20)
#define MF_CHUNK_BYTES (1u << 20)

/* Packs env into a new buffer holding the length prefix and the payload.
 * Returns 0, MF_ENOMEM, or MF_ETOOBIG when the payload exceeds limit. */
int mf_frame_pack(const mf_envelope_t *env, size_t limit, uint8_t **out, size_t *out_len);

/* Unpacks one payload (without its prefix) through an allocator allowed
 * budget bytes in total. Returns 0, MF_ETOOBIG when the budget ran out, or
 * MF_EPROTO when the bytes are not an Envelope or its body is unset or of
 * a kind this build does not know. Free with mf_frame_free. */
int mf_frame_unpack(const uint8_t *payload, size_t len, size_t budget, mf_envelope_t **out);
void mf_frame_free(mf_envelope_t *env);

/* The allocation budget for a payload of len bytes: 64 KiB + 64 len. An
 * empty repeated sub-message costs 2 bytes on the wire and a struct in
 * memory (up to ~32x for this protocol's small messages); the reader also
 * caps the budget at 4x its frame limit. */
size_t mf_frame_budget(size_t len);

/* Incremental reader: bytes in, whole frames out. */
struct mf_frame_reader {
    uint8_t *buf;
    size_t len, cap;
    size_t limit;
    uint64_t frames;
};

void mf_frame_reader_init(struct mf_frame_reader *r, size_t limit);
void mf_frame_reader_close(struct mf_frame_reader *r);

/* Appends n bytes and calls on_frame for every whole frame, which takes
 * ownership of env. Stops at the first error: returns 0, or the negative
 * code with a one-line reason in why (MF_ETOOBIG for a length over the
 * limit, MF_EPROTO for bytes that do not unpack, or on_frame's code). */
int mf_frame_reader_feed(struct mf_frame_reader *r, const uint8_t *data, size_t n,
                         int (*on_frame)(void *user, mf_envelope_t *env), void *user, char *why,
                         size_t why_len);

/* The name of an envelope's body kind ("hello", "film_delta", ...). */
const char *mf_frame_kind(const mf_envelope_t *env);

#endif
