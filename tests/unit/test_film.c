/* The film: double accumulation, non-finite splats counted and dropped,
 * splats outside the image ignored, merging, and the splat queue adding
 * the same sums. */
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

/* The queue adds what mf_film_splat_all adds, bit for bit, in runs
 * shorter and longer than the queue, with repeated pixels (whose adds must
 * keep their order), points outside the film and non-finite values; until
 * the flush the oldest splats are already in the film. */
static void test_film_splat_queue_matches_direct_splats(void **state)
{
    (void)state;
    struct mf_film a, b;
    assert_int_equal(mf_film_init(&a, 7, 5), 0);
    assert_int_equal(mf_film_init(&b, 7, 5), 0);
    struct mf_splats s = {0};
    struct mf_splat_queue q;
    mf_splat_queue_init(&q, &b);
    unsigned x = 12345u;
    for (int run = 0; run < 40; run++) {
        s.count = 0;
        int n = (run * 7) % 37;
        for (int i = 0; i < n; i++) {
            x = x * 1664525u + 1013904223u;
            float px = (float)(x >> 8 & 7u) - 0.5f, py = (float)(x >> 12 & 7u) * 0.75f;
            float v = (float)(x >> 16 & 1023u) * 1e-3f + 1e-7f;
            if ((x >> 26) == 0)
                v = INFINITY;
            assert_int_equal(mf_splats_push(&s, px, py, mf_rgb(v, 3.0f * v, v / 7.0f)), 0);
        }
        mf_film_splat_all(&a, &s, 0.37f);
        mf_splat_queue_all(&q, &s, 0.37f);
    }
    assert_true(q.count == MF_SPLAT_QUEUE);
    double queued = 0.0, film_a = 0.0, film_b = 0.0;
    for (int i = 0; i < 3 * 7 * 5; i++) {
        film_a += a.rgb[i];
        film_b += b.rgb[i];
    }
    for (unsigned i = 0; i < q.count; i++)
        queued += (double)q.value[i][0] + (double)q.value[i][1] + (double)q.value[i][2];
    assert_true(fabs(film_a - (film_b + queued)) < 1e-9 * film_a);
    mf_splat_queue_flush(&q);
    assert_int_equal(q.count, 0);
    for (int i = 0; i < 3 * 7 * 5; i++)
        assert_true(a.rgb[i] == b.rgb[i]);
    assert_true(a.nonfinite > 0);
    assert_true(a.nonfinite == b.nonfinite);
    mf_splats_close(&s);
    mf_film_close(&a);
    mf_film_close(&b);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_film_accumulates_in_double),
        cmocka_unit_test(test_film_drops_nonfinite),
        cmocka_unit_test(test_film_merge_and_convert),
        cmocka_unit_test(test_film_splat_queue_matches_direct_splats),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
