/* net/local_film: a film left in memory is taken once, by its token, and
 * only a MAC under this process's key of the very challenge passes. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "net/local_film.h"

static float *film(size_t floats, float v)
{
    float *rgb = malloc(floats * sizeof(float));
    assert_non_null(rgb);
    for (size_t i = 0; i < floats; i++)
        rgb[i] = v;
    return rgb;
}

static void a_film_is_taken_once_by_its_token(void **state)
{
    (void)state;
    int a, b;
    float *fa = film(12, 1.0f), *fb = film(30, 2.0f);
    uint64_t ta = mf_local_film_put(&a, fa, 12), tb = mf_local_film_put(&b, fb, 30);
    assert_true(ta != 0 && tb != 0 && ta != tb);
    assert_int_equal(mf_local_film_bytes(&a), 12 * sizeof(float));
    assert_int_equal(mf_local_film_bytes(&b), 30 * sizeof(float));
    size_t floats = 0;
    float *got = mf_local_film_take(tb, &floats);
    assert_ptr_equal(got, fb);
    assert_int_equal(floats, 30);
    assert_true(got[29] == 2.0f);
    free(got);
    /* Taken: the token names nothing any more, nor does one never given. */
    assert_null(mf_local_film_take(tb, &floats));
    assert_null(mf_local_film_take(tb + ta + 1000, &floats));
    assert_int_equal(mf_local_film_bytes(&b), 0);
    /* What an owner left goes with it (no leak under the sanitizers). */
    mf_local_film_put(&a, film(6, 3.0f), 6);
    assert_int_equal(mf_local_film_bytes(&a), 18 * sizeof(float));
    mf_local_film_drop(&a);
    assert_int_equal(mf_local_film_bytes(&a), 0);
    assert_null(mf_local_film_take(ta, &floats));
}

static void only_the_mac_of_the_challenge_under_this_process_key_passes(void **state)
{
    (void)state;
    uint8_t nonce[MF_NONCE_BYTES], other[MF_NONCE_BYTES], mac[MF_MAC_BYTES], again[MF_MAC_BYTES];
    assert_int_equal(mf_auth_nonce(nonce), 0);
    memcpy(other, nonce, sizeof(other));
    other[0] ^= 1;
    assert_int_equal(mf_local_film_mac(nonce, mac), 0);
    assert_int_equal(mf_local_film_mac(nonce, again), 0);
    assert_memory_equal(mac, again, sizeof(mac));
    assert_true(mf_local_film_check(nonce, mac, sizeof(mac)));
    assert_false(mf_local_film_check(other, mac, sizeof(mac)));
    assert_false(mf_local_film_check(nonce, mac, sizeof(mac) - 1));
    assert_false(mf_local_film_check(nonce, NULL, 0));
    /* Not the token MAC of the handshake: the label keeps them apart. */
    uint8_t token_mac[MF_MAC_BYTES];
    mf_auth_mac("any token", nonce, MF_NONCE_BYTES, token_mac);
    assert_false(mf_local_film_check(nonce, token_mac, sizeof(token_mac)));
    mac[5] ^= 0x10;
    assert_false(mf_local_film_check(nonce, mac, sizeof(mac)));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(a_film_is_taken_once_by_its_token),
        cmocka_unit_test(only_the_mac_of_the_challenge_under_this_process_key_passes),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
