#include "net/frame.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/error.h"

int mf_frame_pack(const mf_envelope_t *env, size_t limit, uint8_t **out, size_t *out_len)
{
    size_t n = metrofarm__v1__envelope__get_packed_size(env);
    if (n > limit || n > 0xffffffffu)
        return MF_ETOOBIG;
    uint8_t *buf = malloc(n + 4);
    if (buf == NULL)
        return MF_ENOMEM;
    buf[0] = (uint8_t)(n >> 24);
    buf[1] = (uint8_t)(n >> 16);
    buf[2] = (uint8_t)(n >> 8);
    buf[3] = (uint8_t)n;
    metrofarm__v1__envelope__pack(env, buf + 4);
    *out = buf;
    *out_len = n + 4;
    return 0;
}

/* The budget counts what unpacking allocates; frees do not give it back
 * (unpacking frees only on failure). */
struct budget {
    size_t left;
    int exhausted;
};

static void *budget_alloc(void *data, size_t size)
{
    struct budget *b = data;
    if (size > b->left) {
        b->exhausted = 1;
        return NULL;
    }
    b->left -= size;
    return malloc(size);
}

static void plain_free(void *data, void *p)
{
    (void)data;
    free(p);
}

static void *plain_alloc(void *data, size_t size)
{
    (void)data;
    return malloc(size);
}

static ProtobufCAllocator free_allocator = {plain_alloc, plain_free, NULL};

size_t mf_frame_budget(size_t len)
{
    return 64u * 1024u + 64u * len;
}

int mf_frame_unpack(const uint8_t *payload, size_t len, size_t budget, mf_envelope_t **out)
{
    struct budget b = {budget, 0};
    ProtobufCAllocator a = {budget_alloc, plain_free, &b};
    mf_envelope_t *env = metrofarm__v1__envelope__unpack(&a, len, payload);
    if (env == NULL)
        return b.exhausted ? MF_ETOOBIG : MF_EPROTO;
    if (env->body_case == METROFARM__V1__ENVELOPE__BODY__NOT_SET) {
        mf_frame_free(env);
        return MF_EPROTO;
    }
    *out = env;
    return 0;
}

void mf_frame_free(mf_envelope_t *env)
{
    if (env)
        metrofarm__v1__envelope__free_unpacked(env, &free_allocator);
}

void mf_frame_reader_init(struct mf_frame_reader *r, size_t limit)
{
    memset(r, 0, sizeof(*r));
    r->limit = limit ? limit : MF_FRAME_DEFAULT_LIMIT;
}

void mf_frame_reader_close(struct mf_frame_reader *r)
{
    free(r->buf);
    memset(r, 0, sizeof(*r));
}

static size_t frame_length(const uint8_t *p)
{
    return (size_t)p[0] << 24 | (size_t)p[1] << 16 | (size_t)p[2] << 8 | (size_t)p[3];
}

int mf_frame_reader_feed(struct mf_frame_reader *r, const uint8_t *data, size_t n,
                         int (*on_frame)(void *user, mf_envelope_t *env), void *user, char *why,
                         size_t why_len)
{
    size_t off = 0;
    while (off < n || r->len >= 4) {
        /* Check the length as soon as its four bytes are here. */
        if (r->len < 4) {
            if (mf_array_reserve((void **)&r->buf, &r->cap, 64, 1) < 0) {
                snprintf(why, why_len, "out of memory");
                return MF_ENOMEM;
            }
            while (r->len < 4 && off < n)
                r->buf[r->len++] = data[off++];
            if (r->len < 4)
                return 0;
        }
        size_t len = frame_length(r->buf);
        if (len > r->limit) {
            snprintf(why, why_len, "frame of %zu bytes is over the limit of %zu", len, r->limit);
            return MF_ETOOBIG;
        }
        size_t want = 4 + len, take = want - r->len;
        if (take > n - off)
            take = n - off;
        if (mf_array_reserve((void **)&r->buf, &r->cap, r->len + take, 1) < 0) {
            snprintf(why, why_len, "out of memory for a frame of %zu bytes", len);
            return MF_ENOMEM;
        }
        memcpy(r->buf + r->len, data + off, take);
        r->len += take;
        off += take;
        if (r->len < want)
            return 0;
        mf_envelope_t *env = NULL;
        size_t budget = mf_frame_budget(len);
        if (budget > 4 * r->limit + 65536u)
            budget = 4 * r->limit + 65536u;
        int rc = mf_frame_unpack(r->buf + 4, len, budget, &env);
        r->len = 0;
        if (rc < 0) {
            snprintf(why, why_len, "%s",
                     rc == MF_ETOOBIG ? "frame unpacks into more memory than its budget"
                                      : "frame is not a metrofarm.v1 Envelope of a known kind");
            return rc;
        }
        r->frames++;
        if ((rc = on_frame(user, env)) < 0) {
            snprintf(why, why_len, "frame handler failed: %s", mf_strerror(rc));
            return rc;
        }
        /* Keep the buffer for the next frame (deltas come every second),
         * unless it is larger than deltas of big films need. */
        if (r->cap > (16u << 20)) {
            free(r->buf);
            r->buf = NULL;
            r->cap = 0;
        }
    }
    return 0;
}

const char *mf_frame_kind(const mf_envelope_t *env)
{
    const ProtobufCFieldDescriptor *f = protobuf_c_message_descriptor_get_field(
        &metrofarm__v1__envelope__descriptor, (unsigned)env->body_case);
    return f ? f->name : "unset";
}
