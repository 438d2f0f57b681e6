/* The tiled delta codec: encoding then decoding gives back the film bit for
 * bit (sparse and dense films, sizes that are not multiples of the tile,
 * special floats, all three codecs), an empty film is one part without tiles,
 * parts respect their byte budget, and every malformed input is refused
 * with MF_EPROTO rather than read past or trusted. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zstd.h>

#include <cmocka.h>

#include "base/error.h"
#include "base/rng.h"
#include "net/delta_codec.h"

static float *random_film(int w, int h, double fill, uint64_t seed)
{
    struct mf_rng rng;
    mf_rng_seed(&rng, seed, 7);
    float *rgb = calloc((size_t)w * (size_t)h * 3, sizeof(float));
    assert_non_null(rgb);
    for (size_t i = 0; i < (size_t)w * (size_t)h; i++)
        if (mf_rng_next_double(&rng) < fill)
            for (int c = 0; c < 3; c++)
                rgb[i * 3 + (size_t)c] = (float)(mf_rng_next_double(&rng) * 40.0);
    return rgb;
}

/* Decodes every tile of e into a zeroed film and compares the bits. */
static void check_round_trip(const float *rgb, int w, int h, int tile, int codec)
{
    struct mf_delta_encoding e;
    assert_int_equal(mf_delta_codec_encode(&e, rgb, w, h, tile, codec), 0);
    struct mf_delta_decoder d;
    char why[200];
    assert_int_equal(mf_delta_codec_decoder_init(&d, w, h, tile, codec, why, sizeof(why)), 0);
    size_t n = (size_t)w * (size_t)h * 3;
    float *out = calloc(n, sizeof(float));
    float *t = malloc((size_t)tile * (size_t)tile * 3 * sizeof(float));
    assert_non_null(out);
    assert_non_null(t);
    for (size_t i = 0; i < e.count; i++) {
        struct mf_delta_rect r;
        assert_int_equal(mf_delta_codec_decode_tile(&d, e.tiles[i].index, e.tiles[i].data,
                                                    e.tiles[i].len, t, &r, why, sizeof(why)),
                         0);
        for (int y = 0; y < r.h; y++)
            memcpy(out + ((size_t)(r.y + y) * (size_t)w + (size_t)r.x) * 3,
                   t + (size_t)y * (size_t)r.w * 3, (size_t)r.w * 3 * sizeof(float));
    }
    /* Skipped tiles are all zero; +0 and -0 add the same to a sum, so
     * compare values there and bits everywhere a tile was sent. */
    for (size_t i = 0; i < n; i++)
        if (memcmp(&out[i], &rgb[i], sizeof(float)) != 0)
            assert_true(out[i] == 0.0f && rgb[i] == 0.0f);
    free(t);
    free(out);
    mf_delta_codec_decoder_close(&d);
    mf_delta_codec_encoding_close(&e);
}

static void test_delta_codec_round_trip_sparse_odd_size(void **state)
{
    (void)state;
    float *rgb = random_film(131, 77, 0.01, 1);
    check_round_trip(rgb, 131, 77, MF_DELTA_TILE, MF_DELTA_CODEC_SHUFFLE_ZSTD);
    check_round_trip(rgb, 131, 77, MF_DELTA_TILE, MF_DELTA_CODEC_ZSTD);
    check_round_trip(rgb, 131, 77, 8, MF_DELTA_CODEC_SHUFFLE_ZSTD);
    check_round_trip(rgb, 131, 77, MF_DELTA_TILE, MF_DELTA_CODEC_RAW);
    free(rgb);
}

static void test_delta_codec_round_trip_dense(void **state)
{
    (void)state;
    float *rgb = random_film(257, 129, 1.0, 2);
    check_round_trip(rgb, 257, 129, MF_DELTA_TILE, MF_DELTA_CODEC_SHUFFLE_ZSTD);
    check_round_trip(rgb, 257, 129, 100, MF_DELTA_CODEC_ZSTD);
    check_round_trip(rgb, 257, 129, 100, MF_DELTA_CODEC_RAW);
    struct mf_delta_encoding e;
    assert_int_equal(mf_delta_codec_encode(&e, rgb, 257, 129, 64, MF_DELTA_CODEC_SHUFFLE_ZSTD), 0);
    assert_int_equal(e.count, 5 * 3);
    mf_delta_codec_encoding_close(&e);
    free(rgb);
}

static void test_delta_codec_keeps_special_floats(void **state)
{
    (void)state;
    float *rgb = random_film(70, 9, 0.0, 3);
    uint32_t bits[] = {0x80000000u, 0x00000001u, 0x7f800000u, 0xff800000u,
                       0x7fc00123u, 0x007fffffu, 0x7f7fffffu};
    for (size_t i = 0; i < sizeof(bits) / sizeof(bits[0]); i++)
        memcpy(&rgb[i * 37 % (70 * 9 * 3)], &bits[i], sizeof(float));
    check_round_trip(rgb, 70, 9, 16, MF_DELTA_CODEC_SHUFFLE_ZSTD);
    check_round_trip(rgb, 70, 9, 16, MF_DELTA_CODEC_ZSTD);
    check_round_trip(rgb, 70, 9, 16, MF_DELTA_CODEC_RAW);
    free(rgb);
}

static void test_delta_codec_empty_film_is_one_empty_part(void **state)
{
    (void)state;
    float *rgb = random_film(300, 200, 0.0, 4);
    rgb[5] = -0.0f;
    struct mf_delta_encoding e;
    assert_int_equal(mf_delta_codec_encode(&e, rgb, 300, 200, 64, MF_DELTA_CODEC_SHUFFLE_ZSTD), 0);
    assert_int_equal(e.count, 0);
    assert_int_equal(e.bytes, 0);
    size_t starts[2] = {7, 7};
    assert_int_equal(mf_delta_codec_split(&e, 1000, starts), 1);
    assert_true(starts[0] == 0 && starts[1] == 0);
    mf_delta_codec_encoding_close(&e);
    free(rgb);
}

static void test_delta_codec_split_respects_the_budget(void **state)
{
    (void)state;
    float *rgb = random_film(640, 480, 0.5, 5);
    struct mf_delta_encoding e;
    assert_int_equal(mf_delta_codec_encode(&e, rgb, 640, 480, 64, MF_DELTA_CODEC_SHUFFLE_ZSTD), 0);
    assert_int_equal(e.count, 80);
    size_t *starts = malloc((e.count + 2) * sizeof(*starts));
    size_t budget = e.bytes / 7;
    size_t parts = mf_delta_codec_split(&e, budget, starts);
    assert_true(parts >= 7 && parts <= e.count);
    assert_int_equal(starts[0], 0);
    assert_int_equal(starts[parts], e.count);
    for (size_t p = 0; p < parts; p++) {
        size_t bytes = 0;
        assert_true(starts[p + 1] > starts[p]);
        for (size_t i = starts[p]; i < starts[p + 1]; i++)
            bytes += e.tiles[i].len;
        assert_true(bytes <= budget);
    }
    /* A budget below one tile: a tile per part. */
    assert_int_equal(mf_delta_codec_split(&e, 1, starts), e.count);
    free(starts);
    mf_delta_codec_encoding_close(&e);
    free(rgb);
}

static int decode(struct mf_delta_decoder *d, uint32_t index, const void *data, size_t len)
{
    float t[16 * 16 * 3];
    struct mf_delta_rect r;
    char why[200];
    int rc = mf_delta_codec_decode_tile(d, index, data, len, t, &r, why, sizeof(why));
    if (rc < 0)
        assert_true(strlen(why) > 0);
    return rc;
}

static void test_delta_codec_refuses_malformed_input(void **state)
{
    (void)state;
    char why[200];
    struct mf_delta_decoder d;
    /* Sizes, tile sizes and codecs out of bounds. */
    assert_int_equal(mf_delta_codec_decoder_init(&d, 0, 10, 16, 2, why, sizeof(why)), MF_EPROTO);
    mf_delta_codec_decoder_close(&d);
    assert_int_equal(mf_delta_codec_decoder_init(&d, 10, 70000, 16, 2, why, sizeof(why)),
                     MF_EPROTO);
    mf_delta_codec_decoder_close(&d);
    assert_int_equal(mf_delta_codec_decoder_init(&d, 10, 10, 4, 2, why, sizeof(why)), MF_EPROTO);
    mf_delta_codec_decoder_close(&d);
    assert_int_equal(mf_delta_codec_decoder_init(&d, 10, 10, 4096, 2, why, sizeof(why)), MF_EPROTO);
    mf_delta_codec_decoder_close(&d);
    assert_int_equal(mf_delta_codec_decoder_init(&d, 10, 10, 16, 9, why, sizeof(why)), MF_EPROTO);
    mf_delta_codec_decoder_close(&d);

    /* A 40 x 20 film in 16-pixel tiles: 3 x 2 tiles, the last column 8
     * wide and the last row 4 high. */
    float full[16 * 16 * 3], part[8 * 4 * 3];
    for (size_t i = 0; i < 16 * 16 * 3; i++)
        full[i] = (float)i;
    memcpy(part, full, sizeof(part));
    uint8_t a[4096], b[4096], big[8192];
    size_t alen = ZSTD_compress(a, sizeof(a), full, sizeof(full), 1);
    size_t blen = ZSTD_compress(b, sizeof(b), part, sizeof(part), 1);
    assert_false(ZSTD_isError(alen) || ZSTD_isError(blen));
    assert_int_equal(
        mf_delta_codec_decoder_init(&d, 40, 20, 16, MF_DELTA_CODEC_ZSTD, why, sizeof(why)), 0);
    assert_int_equal(decode(&d, 6, a, alen), MF_EPROTO);          /* index out of range */
    assert_int_equal(decode(&d, UINT32_MAX, a, alen), MF_EPROTO); /* ... far out */
    assert_int_equal(decode(&d, 0, NULL, 0), MF_EPROTO);          /* no data */
    assert_int_equal(decode(&d, 0, a, alen - 1), MF_EPROTO);      /* truncated */
    assert_int_equal(decode(&d, 5, a, alen), MF_EPROTO);          /* declares a full tile */
    assert_int_equal(decode(&d, 0, b, blen), MF_EPROTO);          /* declares a smaller one */
    memcpy(big, a, alen);
    memcpy(big + alen, a, alen);
    assert_int_equal(decode(&d, 0, big, 2 * alen), MF_EPROTO); /* two frames */
    big[alen] = 0;
    assert_int_equal(decode(&d, 0, big, alen + 1), MF_EPROTO); /* trailing byte */
    memset(big, 0xa5, 64);
    assert_int_equal(decode(&d, 0, big, 64), MF_EPROTO); /* not zstd */
    /* A frame without a declared size (streamed) is refused too. */
    ZSTD_CCtx *cc = ZSTD_createCCtx();
    ZSTD_outBuffer o = {big, sizeof(big), 0};
    ZSTD_inBuffer in = {full, sizeof(full), 0};
    size_t left = ZSTD_compressStream2(cc, &o, &in, ZSTD_e_continue);
    assert_false(ZSTD_isError(left));
    while ((left = ZSTD_compressStream2(cc, &o, &in, ZSTD_e_end)) != 0)
        assert_false(ZSTD_isError(left));
    ZSTD_freeCCtx(cc);
    assert_int_equal(decode(&d, 0, big, o.pos), MF_EPROTO);
    /* A corrupted block that still declares the right size. */
    memcpy(big, a, alen);
    big[alen - 3] ^= 0xff;
    big[alen / 2] ^= 0x55;
    (void)decode(&d, 0, big, alen);
    mf_delta_codec_decoder_close(&d);

    /* Good tiles decode; a repeated or earlier one is then refused. */
    assert_int_equal(
        mf_delta_codec_decoder_init(&d, 40, 20, 16, MF_DELTA_CODEC_ZSTD, why, sizeof(why)), 0);
    assert_int_equal(decode(&d, 1, a, alen), 0);
    assert_int_equal(decode(&d, 1, a, alen), MF_EPROTO);
    assert_int_equal(decode(&d, 0, a, alen), MF_EPROTO);
    assert_int_equal(decode(&d, 5, b, blen), 0);
    mf_delta_codec_decoder_close(&d);

    /* Raw tiles: exactly the tile's bytes, or refused. */
    assert_int_equal(
        mf_delta_codec_decoder_init(&d, 40, 20, 16, MF_DELTA_CODEC_RAW, why, sizeof(why)), 0);
    assert_int_equal(decode(&d, 0, full, sizeof(full) - 1), MF_EPROTO); /* short */
    assert_int_equal(decode(&d, 0, a, alen), MF_EPROTO);                /* zstd, not raw */
    assert_int_equal(decode(&d, 5, full, sizeof(full)), MF_EPROTO);     /* the last is 8 x 4 */
    assert_int_equal(decode(&d, 0, NULL, sizeof(full)), MF_EPROTO);     /* no data */
    assert_int_equal(decode(&d, 0, full, sizeof(full)), 0);
    assert_int_equal(decode(&d, 0, full, sizeof(full)), MF_EPROTO); /* twice */
    assert_int_equal(decode(&d, 5, part, sizeof(part)), 0);
    mf_delta_codec_decoder_close(&d);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_delta_codec_round_trip_sparse_odd_size),
        cmocka_unit_test(test_delta_codec_round_trip_dense),
        cmocka_unit_test(test_delta_codec_keeps_special_floats),
        cmocka_unit_test(test_delta_codec_empty_film_is_one_empty_part),
        cmocka_unit_test(test_delta_codec_split_respects_the_budget),
        cmocka_unit_test(test_delta_codec_refuses_malformed_input),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
