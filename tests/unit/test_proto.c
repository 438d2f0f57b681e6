/* The wire format's defences: no message type can contain itself (the
 * unpacker has no recursion limit), frame lengths are checked before any
 * allocation, unpacking stays within its byte budget, and malformed bytes
 * are refused with a reason; plus the handshake's HMAC and token files. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmocka.h>

#include "base/error.h"
#include "net/auth.h"
#include "net/frame.h"

/* Depth-first walk; 1 when a message type reaches itself. */
static int has_cycle(const ProtobufCMessageDescriptor *d, const ProtobufCMessageDescriptor **stack,
                     int depth)
{
    for (int i = 0; i < depth; i++)
        if (stack[i] == d) {
            print_message("cycle through %s\n", d->name);
            return 1;
        }
    if (depth >= 64)
        return 1;
    stack[depth] = d;
    for (unsigned f = 0; f < d->n_fields; f++)
        if (d->fields[f].type == PROTOBUF_C_TYPE_MESSAGE &&
            has_cycle(d->fields[f].descriptor, stack, depth + 1))
            return 1;
    return 0;
}

static void no_message_contains_itself(void **state)
{
    (void)state;
    const ProtobufCMessageDescriptor *stack[64];
    assert_int_equal(has_cycle(&metrofarm__v1__envelope__descriptor, stack, 0), 0);
}

/* The walk above must be able to fail: a descriptor whose field is of its
 * own type. */
static ProtobufCMessageDescriptor self_desc;
static const ProtobufCFieldDescriptor self_field = {
    "child", 1,   PROTOBUF_C_LABEL_OPTIONAL, PROTOBUF_C_TYPE_MESSAGE, 0, 0, &self_desc, NULL, 0, 0,
    NULL,    NULL};

static void the_cycle_check_finds_a_cycle(void **state)
{
    (void)state;
    self_desc.name = "Self";
    self_desc.n_fields = 1;
    self_desc.fields = &self_field;
    const ProtobufCMessageDescriptor *stack[64];
    assert_int_equal(has_cycle(&self_desc, stack, 0), 1);
}

static int count_frame(void *user, mf_envelope_t *env)
{
    int *n = user;
    (*n)++;
    assert_int_equal(env->body_case, METROFARM__V1__ENVELOPE__BODY_HEARTBEAT);
    mf_frame_free(env);
    return 0;
}

static void pack_heartbeat(uint8_t **buf, size_t *len)
{
    uint64_t ids[3] = {1, 2, 3}, ep[3] = {4, 5, 6};
    Metrofarm__V1__Heartbeat h = METROFARM__V1__HEARTBEAT__INIT;
    h.n_leases = h.n_epochs = 3;
    h.leases = ids;
    h.epochs = ep;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = METROFARM__V1__ENVELOPE__BODY_HEARTBEAT;
    env.heartbeat = &h;
    assert_int_equal(mf_frame_pack(&env, 1 << 20, buf, len), 0);
}

static void frames_arrive_whole_in_any_split(void **state)
{
    (void)state;
    uint8_t *one;
    size_t len;
    pack_heartbeat(&one, &len);
    uint8_t *three = malloc(3 * len);
    for (int i = 0; i < 3; i++)
        memcpy(three + i * len, one, len);
    /* Fed one byte at a time, and all at once. */
    for (size_t step = 1; step <= 3 * len; step += 3 * len - 1) {
        struct mf_frame_reader r;
        mf_frame_reader_init(&r, 1 << 20);
        int n = 0;
        char why[160];
        for (size_t off = 0; off < 3 * len; off += step) {
            size_t k = off + step <= 3 * len ? step : 3 * len - off;
            assert_int_equal(mf_frame_reader_feed(&r, three + off, k, count_frame, &n, why, 160),
                             0);
        }
        assert_int_equal(n, 3);
        mf_frame_reader_close(&r);
    }
    free(one);
    free(three);
}

static int never(void *user, mf_envelope_t *env)
{
    (void)user;
    mf_frame_free(env);
    fail_msg("no frame should have been delivered");
    return 0;
}

static void a_length_over_the_limit_is_refused_before_allocating(void **state)
{
    (void)state;
    struct mf_frame_reader r;
    mf_frame_reader_init(&r, 1024);
    uint8_t hdr[4] = {0x7f, 0xff, 0xff, 0xff}; /* 2 GiB announced */
    char why[160] = "";
    assert_int_equal(mf_frame_reader_feed(&r, hdr, 4, never, NULL, why, sizeof(why)), MF_ETOOBIG);
    assert_non_null(strstr(why, "over the limit"));
    assert_true(r.cap <= 64); /* nothing sized by the announced length */
    mf_frame_reader_close(&r);
}

static void garbage_and_unknown_bodies_are_refused(void **state)
{
    (void)state;
    /* Garbage: an invalid wire type. */
    uint8_t garbage[] = {0, 0, 0, 6, 0xff, 0xff, 0xff, 0xff, 0xff, 0x07};
    struct mf_frame_reader r;
    mf_frame_reader_init(&r, 1024);
    char why[160] = "";
    assert_int_equal(mf_frame_reader_feed(&r, garbage, sizeof(garbage), never, NULL, why, 160),
                     MF_EPROTO);
    mf_frame_reader_close(&r);
    /* A body field this build does not know (field 99, empty): unpacks,
     * but its oneof is unset, which is refused. */
    uint8_t unknown[] = {0, 0, 0, 3, 0x9a, 0x06, 0x00}; /* tag 99, length 0 */
    mf_envelope_t *env = NULL;
    assert_int_equal(mf_frame_unpack(unknown + 4, 3, 1 << 16, &env), MF_EPROTO);
    assert_null(env);
    /* An empty payload has no body either. */
    assert_int_equal(mf_frame_unpack(unknown, 0, 1 << 16, &env), MF_EPROTO);
}

static void unpacking_stays_within_its_budget(void **state)
{
    (void)state;
    /* 20000 repeated empty FileRefs inside a Submit: 2 bytes each on the
     * wire, far more in memory. */
    size_t n = 20000;
    Metrofarm__V1__FileRef *refs = calloc(n, sizeof(*refs));
    Metrofarm__V1__FileRef **p = calloc(n, sizeof(*p));
    for (size_t i = 0; i < n; i++) {
        metrofarm__v1__file_ref__init(&refs[i]);
        p[i] = &refs[i];
    }
    Metrofarm__V1__Submit s = METROFARM__V1__SUBMIT__INIT;
    s.n_files = n;
    s.files = p;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = METROFARM__V1__ENVELOPE__BODY_SUBMIT;
    env.submit = &s;
    uint8_t *buf;
    size_t len;
    assert_int_equal(mf_frame_pack(&env, 1 << 24, &buf, &len), 0);
    mf_envelope_t *out = NULL;
    /* A budget of 4x the payload is not enough... */
    assert_int_equal(mf_frame_unpack(buf + 4, len - 4, 4 * (len - 4), &out), MF_ETOOBIG);
    /* ...the default budget is, and the content survives. */
    assert_int_equal(mf_frame_unpack(buf + 4, len - 4, mf_frame_budget(len - 4), &out), 0);
    assert_int_equal(out->submit->n_files, n);
    mf_frame_free(out);
    free(buf);
    free(refs);
    free(p);
}

static void a_frame_larger_than_the_limit_is_not_packed(void **state)
{
    (void)state;
    uint8_t *data = calloc(1, 4096);
    Metrofarm__V1__BlobChunk b = METROFARM__V1__BLOB_CHUNK__INIT;
    b.data.data = data;
    b.data.len = 4096;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = METROFARM__V1__ENVELOPE__BODY_BLOB;
    env.blob = &b;
    uint8_t *buf = NULL;
    size_t len;
    assert_int_equal(mf_frame_pack(&env, 1024, &buf, &len), MF_ETOOBIG);
    free(data);
}

static void hmac_accepts_the_token_and_nothing_else(void **state)
{
    (void)state;
    uint8_t nonce[MF_NONCE_BYTES], mac[MF_MAC_BYTES];
    assert_int_equal(mf_auth_nonce(nonce), 0);
    mf_auth_mac("s3cret", nonce, sizeof(nonce), mac);
    assert_true(mf_auth_check("s3cret", nonce, sizeof(nonce), mac, sizeof(mac)));
    assert_false(mf_auth_check("s3cres", nonce, sizeof(nonce), mac, sizeof(mac)));
    assert_false(mf_auth_check("s3cret", nonce, sizeof(nonce), mac, sizeof(mac) - 1));
    nonce[0] ^= 1;
    assert_false(mf_auth_check("s3cret", nonce, sizeof(nonce), mac, sizeof(mac)));
    /* RFC 4231 test case 2: HMAC-SHA256("Jefe", "what do ya want for nothing?"). */
    const char *msg = "what do ya want for nothing?";
    mf_auth_mac("Jefe", (const uint8_t *)msg, strlen(msg), mac);
    char hex[65];
    mf_sha256_hex(mac, hex);
    assert_string_equal(hex, "5bdcc146bf60754e6a042426089575c75a003f089d2739839dec58b964ec3843");
}

static void token_files_readable_by_others_are_refused(void **state)
{
    (void)state;
    char path[] = "/tmp/mf-token-XXXXXX";
    int fd = mkstemp(path);
    assert_true(fd >= 0);
    assert_int_equal(write(fd, "  tok3n \n", 9), 9);
    close(fd);
    char tok[MF_TOKEN_MAX], why[300];
    chmod(path, 0600);
    assert_int_equal(mf_auth_read_token(path, tok, why, sizeof(why)), 0);
    assert_string_equal(tok, "tok3n");
    chmod(path, 0644);
    assert_int_equal(mf_auth_read_token(path, tok, why, sizeof(why)), MF_EINVAL);
    assert_non_null(strstr(why, "chmod 600"));
    remove(path);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(no_message_contains_itself),
        cmocka_unit_test(the_cycle_check_finds_a_cycle),
        cmocka_unit_test(frames_arrive_whole_in_any_split),
        cmocka_unit_test(a_length_over_the_limit_is_refused_before_allocating),
        cmocka_unit_test(garbage_and_unknown_bodies_are_refused),
        cmocka_unit_test(unpacking_stays_within_its_budget),
        cmocka_unit_test(a_frame_larger_than_the_limit_is_not_packed),
        cmocka_unit_test(hmac_accepts_the_token_and_nothing_else),
        cmocka_unit_test(token_files_readable_by_others_are_refused),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
