/* net/local_film: a film left in memory is taken once, by its token and
 * its session only, and only a MAC under this process's key of the very
 * nonce, by the side it claims, passes. */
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

static void a_film_is_taken_once_by_its_token_and_session(void **state)
{
    (void)state;
    int a, b;
    float *fa = film(12, 1.0f), *fb = film(30, 2.0f);
    uint64_t ta = mf_local_film_put(&a, 7, fa, 12), tb = mf_local_film_put(&b, 8, fb, 30);
    assert_true(ta != 0 && tb != 0 && ta != tb);
    assert_int_equal(mf_local_film_bytes(&a), 12 * sizeof(float));
    assert_int_equal(mf_local_film_bytes(&b), 30 * sizeof(float));
    /* Another session's peer cannot take it, and it stays. */
    size_t floats = 0;
    assert_null(mf_local_film_take(tb, 7, &floats));
    assert_int_equal(mf_local_film_bytes(&b), 30 * sizeof(float));
    float *got = mf_local_film_take(tb, 8, &floats);
    assert_ptr_equal(got, fb);
    assert_int_equal(floats, 30);
    assert_true(got[29] == 2.0f);
    free(got);
    /* Taken: the token names nothing any more, nor does one never given. */
    assert_null(mf_local_film_take(tb, 8, &floats));
    assert_null(mf_local_film_take(tb + ta + 1000, 8, &floats));
    assert_int_equal(mf_local_film_bytes(&b), 0);
    /* What an owner left goes with it, and only that (no leak under the
     * sanitizers): b's new film survives a's drop. */
    assert_true(mf_local_film_put(&a, 7, film(6, 3.0f), 6) != 0);
    float *fb2 = film(3, 4.0f);
    uint64_t tb2 = mf_local_film_put(&b, 8, fb2, 3);
    assert_true(tb2 != 0);
    assert_int_equal(mf_local_film_bytes(&a), 18 * sizeof(float));
    mf_local_film_drop(&a);
    assert_int_equal(mf_local_film_bytes(&a), 0);
    assert_null(mf_local_film_take(ta, 7, &floats));
    assert_int_equal(mf_local_film_bytes(&b), 3 * sizeof(float));
    got = mf_local_film_take(tb2, 8, &floats);
    assert_ptr_equal(got, fb2);
    assert_true(got[2] == 4.0f);
    free(got);
}

static void only_the_mac_of_the_nonce_by_its_side_under_this_process_key_passes(void **state)
{
    (void)state;
    uint8_t nonce[MF_NONCE_BYTES], other[MF_NONCE_BYTES], mac[MF_MAC_BYTES], again[MF_MAC_BYTES],
        coord[MF_MAC_BYTES];
    assert_int_equal(mf_auth_nonce(nonce), 0);
    memcpy(other, nonce, sizeof(other));
    other[0] ^= 1;
    assert_int_equal(mf_local_film_prove(MF_LOCAL_WORKER, nonce, mac), 0);
    assert_int_equal(mf_local_film_prove(MF_LOCAL_WORKER, nonce, again), 0);
    assert_memory_equal(mac, again, sizeof(mac));
    assert_true(mf_local_film_check(MF_LOCAL_WORKER, nonce, mac, sizeof(mac)));
    assert_false(mf_local_film_check(MF_LOCAL_WORKER, other, mac, sizeof(mac)));
    assert_false(mf_local_film_check(MF_LOCAL_WORKER, nonce, mac, sizeof(mac) - 1));
    assert_false(mf_local_film_check(MF_LOCAL_WORKER, nonce, NULL, 0));
    /* The sides' labels differ: a worker's MAC is not the coordinator's
     * answer, nor the other way round. */
    assert_int_equal(mf_local_film_prove(MF_LOCAL_COORDINATOR, nonce, coord), 0);
    assert_memory_not_equal(mac, coord, sizeof(mac));
    assert_false(mf_local_film_check(MF_LOCAL_COORDINATOR, nonce, mac, sizeof(mac)));
    assert_false(mf_local_film_check(MF_LOCAL_WORKER, nonce, coord, sizeof(coord)));
    assert_true(mf_local_film_check(MF_LOCAL_COORDINATOR, nonce, coord, sizeof(coord)));
    /* Nor is the handshake's token MAC of the same nonce. */
    uint8_t token_mac[MF_MAC_BYTES];
    mf_auth_mac("any token", nonce, MF_NONCE_BYTES, token_mac);
    assert_false(mf_local_film_check(MF_LOCAL_WORKER, nonce, token_mac, sizeof(token_mac)));
    mac[5] ^= 0x10;
    assert_false(mf_local_film_check(MF_LOCAL_WORKER, nonce, mac, sizeof(mac)));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(a_film_is_taken_once_by_its_token_and_session),
        cmocka_unit_test(only_the_mac_of_the_nonce_by_its_side_under_this_process_key_passes),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
