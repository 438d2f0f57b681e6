/* The vector header's scalar helpers: mf_maxf and mf_minf give the C
 * library's fmaxf and fminf bit for bit, NaNs and signed zeros included
 * (renders rely on it to stay the same with the library calls gone). */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "base/rng.h"
#include "base/v3.h"

static uint32_t bits_of(float v)
{
    uint32_t b;
    memcpy(&b, &v, sizeof(b));
    return b;
}

/* The library's own functions, through pointers: the compiler's inline
 * expansion of fmaxf may return either of two equal zeros, the library
 * (which the renderer called) returns b. */
static float (*volatile lib_fmaxf)(float, float) = fmaxf;
static float (*volatile lib_fminf)(float, float) = fminf;

static void check_pair(float a, float b)
{
    assert_int_equal(bits_of(mf_maxf(a, b)), bits_of(lib_fmaxf(a, b)));
    assert_int_equal(bits_of(mf_minf(a, b)), bits_of(lib_fminf(a, b)));
}

static void test_v3_maxf_minf_match_the_library(void **state)
{
    (void)state;
    const float special[] = {0.0f, -0.0f, 1.0f, -1.0f, INFINITY,  -INFINITY,
                             NAN,  -NAN,  3.5f, 1e38f, 0x1p-149f, -0x1p-149f};
    size_t n = sizeof(special) / sizeof(special[0]);
    for (size_t i = 0; i < n; i++)
        for (size_t j = 0; j < n; j++)
            check_pair(special[i], special[j]);
    struct mf_rng r;
    mf_rng_seed(&r, 7, 7);
    for (int i = 0; i < 100000; i++) {
        float a = mf_rng_next_float(&r) - 0.5f, b = mf_rng_next_float(&r) - 0.5f;
        check_pair(a, b);
        check_pair(a, a);
    }
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_v3_maxf_minf_match_the_library),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
