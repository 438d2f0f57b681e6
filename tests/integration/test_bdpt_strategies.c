/* Each BDPT strategy (s, t) on its own, unweighted, is an unbiased
 * estimator of the paths of depth s + t - 2: compared with PT restricted to
 * exactly that depth. And the MIS weights of all strategies that could
 * produce a path sum to one. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>

#include <cmocka.h>

#include "render/scene_json.h"
#include "tstat.h"

static void check_depth(const struct mf_scene *scene, const struct mf_bvh *bvh, int depth,
                        int *failures)
{
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.max_depth = depth;
    opt.min_depth = depth;
    opt.rr_depth = 1000;
    opt.spp = 16;
    opt.seed = 100 + (uint64_t)depth;
    struct tstat_tiles pt;
    assert_int_equal(tstat_render(scene, bvh, &opt, 16, 8, &pt), 0);
    for (int s = 0; s <= depth + 1; s++) {
        int t = depth + 2 - s;
        if (t < 1 || (s == 1 && t == 1))
            continue;
        struct mf_runner_options b = opt;
        b.algo = MF_ALGO_BDPT;
        b.mis = MF_MIS_NONE;
        b.only_s = s;
        b.only_t = t;
        b.min_depth = 0;
        /* Light hits by chance (s = 0) are rare: give them more samples. */
        b.spp = s == 0 ? 64 : 16;
        b.seed = 7 + 31 * (uint64_t)s;
        struct tstat_tiles st;
        assert_int_equal(tstat_render(scene, bvh, &b, 16, 8, &st), 0);
        char what[64];
        snprintf(what, sizeof(what), "depth %d strategy s=%d t=%d", depth, s, t);
        /* Six comparisons per depth, three depths: alpha 1e-3 each. */
        if (!tstat_tiles_agree(what, &pt, &st, 1e-3))
            (*failures)++;
        tstat_tiles_close(&st);
    }
    tstat_tiles_close(&pt);
}

static void test_bdpt_strategies_each_unbiased(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    tstat_load_demo(&scene, &bvh, 32);
    int failures = 0;
    for (int d = 1; d <= 3; d++)
        check_depth(scene, bvh, d, &failures);
    assert_int_equal(failures, 0);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

/* Diffuse walls, a rough conductor, a rough and a smooth dielectric (delta
 * vertices) and two area lights. */
static const char *const glossy_scene =
    "{\"camera\": {\"position\": [0, 0, -4], \"look_at\": [0, 0, 0], \"fov\": 50,"
    " \"resolution\": [32, 32]},"
    " \"integrator\": {\"max_depth\": 8},"
    " \"materials\": {"
    "  \"wall\": {\"type\": \"diffuse\", \"albedo\": [0.7, 0.6, 0.5]},"
    "  \"metal\": {\"type\": \"conductor\", \"roughness\": [0.2, 0.4]},"
    "  \"frosted\": {\"type\": \"dielectric\", \"ior\": 1.5, \"roughness\": 0.3},"
    "  \"glass\": {\"type\": \"dielectric\", \"ior\": 1.5}},"
    " \"shapes\": ["
    "  {\"type\": \"box\", \"min\": [-2, -2, -5], \"max\": [2, 2, 2], \"inward\": true,"
    "   \"material\": \"wall\"},"
    "  {\"type\": \"sphere\", \"center\": [-0.8, -1.2, 0.5], \"radius\": 0.6,"
    "   \"material\": \"glass\"},"
    "  {\"type\": \"sphere\", \"center\": [0.9, -1.3, 0.2], \"radius\": 0.5,"
    "   \"material\": \"frosted\"},"
    "  {\"type\": \"quad\", \"material\": \"metal\","
    "   \"vertices\": [[-1.9, -1.9, 1.9], [1.9, -1.9, 1.9], [1.9, 1.0, 1.5], [-1.9, 1.0, 1.5]]},"
    "  {\"type\": \"quad\", \"emission\": [8, 8, 8],"
    "   \"vertices\": [[-0.5, 1.99, -0.5], [0.5, 1.99, -0.5], [0.5, 1.99, 0.5], [-0.5, 1.99, "
    "0.5]]},"
    "  {\"type\": \"sphere\", \"center\": [1.5, 1.5, -1], \"radius\": 0.2, \"emission\": 20}"
    " ]}";

static void check_mis_sums(const struct mf_scene *scene, const struct mf_bvh *bvh, enum mf_mis mis)
{
    struct mf_bdpt_options o = {
        .max_depth = 8, .rr_depth = 1000, .mis = mis, .only_s = -1, .only_t = -1};
    struct mf_bdpt *b;
    assert_int_equal(mf_bdpt_create(&b, &o), 0);
    struct mf_path_ctx ctx = {.scene = scene, .bvh = bvh};
    double w[16], worst = 0.0;
    int paths = 0, multi = 0;
    for (uint64_t i = 0; i < 200000 && paths < 3000; i++) {
        struct mf_independent_sampler is;
        mf_independent_sampler_init(&is, mf_rng_hash3(5, i, 0));
        float rx = 32.0f * mf_sampler_next(&is.base, MF_STREAM_CAMERA);
        float ry = 32.0f * mf_sampler_next(&is.base, MF_STREAM_CAMERA);
        int n = mf_bdpt_path_mis_weights(b, &ctx, &is.base, rx, ry, w);
        if (n == 0)
            continue;
        double sum = 0.0;
        int nonzero = 0;
        for (int s = 0; s < n; s++) {
            assert_true(w[s] >= 0.0 && w[s] <= 1.0 + 1e-6);
            sum += w[s];
            nonzero += w[s] > 0.0;
        }
        if (fabs(sum - 1.0) > 1e-4 && getenv("MF_DEBUG")) {
            printf("n=%d sum=%.6f:", n, sum);
            for (int k = 0; k < n; k++)
                printf(" %.4g", w[k]);
            printf("\n");
        }
        worst = fmax(worst, fabs(sum - 1.0));
        paths++;
        multi += nonzero > 1;
    }
    printf("mis %d: %d paths (%d with several strategies), worst |sum - 1| = %.3g\n", (int)mis,
           paths, multi, worst);
    assert_true(paths >= 3000);
    assert_true(multi >= 1000);
    assert_true(worst < 1e-6);
    mf_bdpt_destroy(b);
}

static void test_bdpt_strategies_mis_weights_sum_to_one(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    tstat_load(glossy_scene, &scene, &bvh);
    check_mis_sums(scene, bvh, MF_MIS_POWER);
    check_mis_sums(scene, bvh, MF_MIS_BALANCE);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_bdpt_strategies_mis_weights_sum_to_one),
        cmocka_unit_test(test_bdpt_strategies_each_unbiased),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
