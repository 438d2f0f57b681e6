/* The seed pool refuses a size whose weights do not fit in memory, before
 * it evaluates a single sample (issue 11, C2: n * sizeof(float) wrapped
 * and the fill wrote past a 4-byte allocation). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>
#include <math.h>
#include <stdlib.h>

#include "base/error.h"
#include "engine/pool.h"

static void test_pool_refuses_a_size_that_wraps(void **state)
{
    (void)state;
    struct mf_mlt_setup setup;
    memset(&setup, 0, sizeof(setup));
    setup.kind = MF_MLT_PSSMLT;
    struct mf_pool_options opt;
    mf_pool_options_init(&opt);
    /* Workers are never reached: the allocation is refused first. */
    opt.threads = 1;
    struct mf_pool pool;
    opt.size = SIZE_MAX / sizeof(float) + 2; /* times 4: wraps to 4 bytes */
    assert_int_equal(mf_pool_build(&pool, &setup, NULL, &opt), MF_ENOMEM);
    opt.size = SIZE_MAX;
    assert_int_equal(mf_pool_build(&pool, &setup, NULL, &opt), MF_ENOMEM);
}

/* One class: every pixel carries the whole b*'s relative variance. */
static void test_one_class_spreads_the_whole_error(void **state)
{
    (void)state;
    struct mf_pool_class c = {.count = 4, .b = 2.0, .se = 0.5};
    struct mf_pool p = {.classes = 1, .cls = &c, .b = 2.0, .se = 0.5, .total = 4};
    float rel2[6 * 5];
    mf_pool_scale_rel2(&p, 6, 5, rel2);
    for (int i = 0; i < 30; i++)
        assert_float_equal((double)rel2[i], 0.0625, 1e-7);
}

/* Two depth classes on a 32 x 16 image (two 16-pixel regions): class 0's
 * light is all on the left, class 1's split 1 : 3 between left and right.
 * Each region's relative variance is its classes' (se / b)^2 weighted by
 * the square of their share of the region's light. */
static void test_depth_classes_weigh_their_share_per_region(void **state)
{
    (void)state;
    enum { W = 32, H = 16 };
    float w0[2] = {1.0f, 3.0f}, w1[4] = {0.5f, 0.5f, 1.5f, 1.5f};
    uint32_t px0[2] = {0, 5 * W + 3};                         /* left */
    uint32_t px1[4] = {2 * W + 1, 7 * W + 20, 9 * W + 30, 0}; /* l, r, r, l */
    w1[3] = 0.0f; /* a zero weight's pixel does not count */
    px1[3] = UINT32_MAX;
    struct mf_pool_class c[2] = {
        {.depth = 1, .count = 2, .w = w0, .pixel = px0, .b = 2.0, .se = 0.2},
        {.depth = 2, .count = 4, .w = w1, .pixel = px1, .b = 0.625, .se = 0.5},
    };
    /* total sets the regions' size: 512 samples to 512 pixels gives the
     * smallest, 16 pixels. */
    struct mf_pool p = {.classes = 2, .cls = c, .b = 2.625, .se = sqrt(0.29), .total = 512};
    float *rel2 = malloc(W * H * sizeof(float));
    assert_non_null(rel2);
    mf_pool_scale_rel2(&p, W, H, rel2);
    /* Left: class 0 has 4 / 2 = 2, class 1 has 0.5 / 4; right: 2 / 4. */
    double l0 = 2.0, l1 = 0.125;
    double q0 = (0.2 / 2.0) * (0.2 / 2.0), q1 = (0.5 / 0.625) * (0.5 / 0.625);
    double left = (q0 * l0 * l0 + q1 * l1 * l1) / ((l0 + l1) * (l0 + l1));
    double right = q1; /* class 1 alone */
    for (int y = 0; y < H; y++)
        for (int x = 0; x < W; x++)
            assert_float_equal((double)rel2[y * W + x], x < 16 ? left : right, 1e-6);
    /* A region the pool never reached takes the whole b*'s. */
    px1[1] = px1[2] = 3 * W + 2;
    mf_pool_scale_rel2(&p, W, H, rel2);
    double whole = 0.29 / (2.625 * 2.625);
    assert_float_equal((double)rel2[W - 1], whole, 1e-6);
    free(rel2);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_pool_refuses_a_size_that_wraps),
        cmocka_unit_test(test_one_class_spreads_the_whole_error),
        cmocka_unit_test(test_depth_classes_weigh_their_share_per_region),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
