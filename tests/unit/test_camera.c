/* The pinhole camera: raster and directions are inverse maps, and the
 * importance is normalized so a constant radiance gives that value. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>

#include <cmocka.h>

#include "base/error.h"
#include "base/rng.h"
#include "render/camera.h"

static void test_camera_raster_round_trip(void **state)
{
    (void)state;
    struct mf_camera c;
    assert_int_equal(
        mf_camera_init(&c, mf_v3(1, 2, 3), mf_v3(4, 1, 7), mf_v3(0, 1, 0), 35.0f, 320, 200), 0);
    struct mf_rng r;
    mf_rng_seed(&r, 4, 4);
    for (int i = 0; i < 10000; i++) {
        float x = 320.0f * mf_rng_next_float(&r), y = 200.0f * mf_rng_next_float(&r);
        struct mf_v3 d = mf_camera_direction(&c, x, y);
        float bx, by;
        assert_true(mf_camera_raster(&c, d, &bx, &by));
        assert_true(fabsf(bx - x) < 2e-3f && fabsf(by - y) < 2e-3f);
        /* A point along the ray projects to the same place, also off the
         * frame (unclipped) when the ray is pushed sideways. */
        double px, py;
        struct mf_v3 p = mf_v3_add(c.position, mf_v3_scale(d, 5.0f));
        assert_true(mf_camera_project(&c, p, &px, &py));
        assert_true(fabs(px - (double)x) < 2e-3 && fabs(py - (double)y) < 2e-3);
        assert_true(mf_camera_project(&c, mf_v3_add(p, mf_v3_scale(c.frame.s, 50.0f)), &px, &py));
        assert_true(px > 320.0);
    }
    double qx, qy;
    assert_false(mf_camera_project(&c, mf_v3_sub(c.position, c.frame.n), &qx, &qy));
    /* Image up is world up; image right is to the right of the view. */
    struct mf_v3 top = mf_camera_direction(&c, 160, 0), bottom = mf_camera_direction(&c, 160, 200);
    assert_true(top.y > bottom.y);
    float bx, by;
    assert_false(mf_camera_raster(&c, mf_v3_neg(c.frame.n), &bx, &by));
}

/* Integral of We cos over the frame is 1, by importance sampling the
 * frame uniformly: E[We cos / pdf] = 1 exactly. */
static void test_camera_importance_normalized(void **state)
{
    (void)state;
    struct mf_camera c;
    assert_int_equal(
        mf_camera_init(&c, mf_v3(0, 0, 0), mf_v3(0, 0, 1), mf_v3(0, 1, 0), 60.0f, 64, 32), 0);
    /* And by brute force over directions on the sphere. */
    struct mf_rng r;
    mf_rng_seed(&r, 8, 8);
    double sum = 0.0;
    const int n = 2000000;
    for (int i = 0; i < n; i++) {
        float z = 1.0f - 2.0f * mf_rng_next_float(&r), phi = 6.2831853f * mf_rng_next_float(&r);
        float s = sqrtf(fmaxf(0.0f, 1.0f - z * z));
        struct mf_v3 w = mf_v3(s * cosf(phi), s * sinf(phi), z);
        float we = mf_camera_importance(&c, w);
        if (we > 0.0f) {
            sum += (double)(we * z) * 4.0 * M_PI;
            float pdf = mf_camera_pdf_dir(&c, w);
            assert_true(fabsf(pdf - we * z) < 1e-4f * pdf);
            /* BDPT's t = 1 connections take both from one call: the
             * same bits. */
            float we2, pdf2;
            mf_camera_on_image(&c, w, &we2, &pdf2);
            assert_true(we2 == we && pdf2 == pdf);
        }
    }
    double est = sum / n;
    printf("integral of We cos over the frame: %.4f\n", est);
    assert_true(fabs(est - 1.0) < 0.02);
}

static void test_camera_rejects_degenerate(void **state)
{
    (void)state;
    struct mf_camera c;
    assert_int_equal(mf_camera_init(&c, mf_v3(0, 0, 0), mf_v3(0, 0, 0), mf_v3(0, 1, 0), 40, 8, 8),
                     MF_EINVAL);
    assert_int_equal(mf_camera_init(&c, mf_v3(0, 0, 0), mf_v3(0, 1, 0), mf_v3(0, 1, 0), 40, 8, 8),
                     MF_EINVAL);
    assert_int_equal(mf_camera_init(&c, mf_v3(0, 0, 0), mf_v3(0, 0, 1), mf_v3(0, 1, 0), 180, 8, 8),
                     MF_EINVAL);
    assert_int_equal(mf_camera_init(&c, mf_v3(0, 0, 0), mf_v3(0, 0, 1), mf_v3(0, 1, 0), 40, 0, 8),
                     MF_EINVAL);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_camera_raster_round_trip),
        cmocka_unit_test(test_camera_importance_normalized),
        cmocka_unit_test(test_camera_rejects_degenerate),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
