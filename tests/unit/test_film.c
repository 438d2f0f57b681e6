/* The film: double accumulation, non-finite splats counted and dropped,
 * splats outside the image ignored, merging. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>

#include <cmocka.h>

#include "render/film.h"

static void test_film_accumulates_in_double(void **state)
{
    (void)state;
    struct mf_film f;
    assert_int_equal(mf_film_init(&f, 2, 1), 0);
    /* 1e7 splats of 0.1 into one pixel: float sums would drift by ~1 %. */
    for (int i = 0; i < 10000000; i++)
        mf_film_splat(&f, 0.5f, 0.5f, mf_rgb(0.1f, 0.1f, 0.1f));
    double expect = 1e7 * (double)0.1f;
    assert_true(fabs(f.rgb[0] - expect) < 1e-6 * expect);
    mf_film_close(&f);
}

static void test_film_drops_nonfinite(void **state)
{
    (void)state;
    struct mf_film f;
    assert_int_equal(mf_film_init(&f, 4, 4), 0);
    assert_int_equal(mf_film_splat(&f, 1.5f, 1.5f, mf_rgb(NAN, 0, 0)), 1);
    assert_int_equal(mf_film_splat(&f, 1.5f, 1.5f, mf_rgb(0, INFINITY, 0)), 1);
    assert_int_equal(mf_film_splat(&f, 1.5f, 1.5f, mf_rgb(0, 0, -INFINITY)), 1);
    assert_int_equal(mf_film_splat(&f, 1.5f, 1.5f, mf_rgb(1, 2, 3)), 0);
    assert_int_equal(f.nonfinite, 3);
    const double *px = f.rgb + 3 * (1 * 4 + 1);
    assert_true(px[0] == 1.0 && px[1] == 2.0 && px[2] == 3.0);
    /* Outside the image: ignored, not counted, no write out of bounds. */
    assert_int_equal(mf_film_splat(&f, -0.5f, 1.0f, mf_rgb(1, 1, 1)), 0);
    assert_int_equal(mf_film_splat(&f, 4.0f, 1.0f, mf_rgb(1, 1, 1)), 0);
    assert_int_equal(mf_film_splat(&f, NAN, 1.0f, mf_rgb(1, 1, 1)), 0);
    double sum = 0.0;
    for (int i = 0; i < 48; i++)
        sum += f.rgb[i];
    assert_true(sum == 6.0);
    mf_film_close(&f);
}

static void test_film_merge_and_convert(void **state)
{
    (void)state;
    struct mf_film a, b;
    assert_int_equal(mf_film_init(&a, 2, 2), 0);
    assert_int_equal(mf_film_init(&b, 2, 2), 0);
    mf_film_splat(&a, 0.0f, 0.0f, mf_rgb(1, 1, 1));
    mf_film_splat(&b, 0.0f, 0.0f, mf_rgb(2, 2, 2));
    mf_film_splat(&b, 1.0f, 1.0f, mf_rgb(NAN, 2, 2));
    mf_film_add(&a, &b);
    assert_true(a.rgb[0] == 3.0);
    assert_int_equal(a.nonfinite, 1);
    float out[12];
    mf_film_to_float(&a, 0.5, out);
    assert_true(out[0] == 1.5f && out[3] == 0.0f);
    assert_true(fabs(mf_film_mean_luminance(&a, 1.0) - 0.75) < 1e-9);
    mf_film_close(&a);
    mf_film_close(&b);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_film_accumulates_in_double),
        cmocka_unit_test(test_film_drops_nonfinite),
        cmocka_unit_test(test_film_merge_and_convert),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
