/* Each BDPT strategy (s, t) on its own, unweighted, is an unbiased
 * estimator of the paths of depth s + t - 2: compared with PT restricted to
 * exactly that depth. The MIS weights of all strategies that could produce
 * a path sum to one. And one strategy traced alone (MMLT's) gives what it
 * gives among all of them, for the same numbers. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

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

/* Numbers that depend only on their place: (key, stream, index), and for
 * the connection stream index mod 4 only, since all strategies' s = 1
 * connections read one group of four each, in turn, when traced together
 * and only their own group alone. */
struct placed_sampler {
    struct mf_sampler base;
    uint64_t key;
    uint32_t next[MF_STREAM_COUNT];
};

static float placed_next(struct mf_sampler *self, enum mf_stream stream)
{
    struct placed_sampler *p = (struct placed_sampler *)self;
    uint32_t i = p->next[stream]++;
    if (stream == MF_STREAM_CONNECT)
        i %= 4u;
    struct mf_rng r;
    mf_rng_seed(&r, mf_rng_hash3(p->key, (uint64_t)stream, i), 1u);
    return mf_rng_next_float(&r);
}

static void placed_init(struct placed_sampler *p, uint64_t key)
{
    memset(p, 0, sizeof(*p));
    p->base.next = placed_next;
    p->key = key;
}

/* For many sample vectors, every strategy (s, t) up to depth 5 traced with
 * mf_bdpt_sample_strategy (which samples no light subpath for s = 1 and no
 * camera subpath for t = 1) gives the splat that mf_bdpt_sample gives with
 * only (s, t) wanted, after tracing both subpaths in full: the same
 * position and value to 1e-6, the MIS weight included. Also counts the
 * strategies that were non-zero, so that the check cannot pass empty. */
static void check_alone_as_among_all(const struct mf_scene *scene, const struct mf_bvh *bvh,
                                     const char *what)
{
    enum { DEPTH = 5, VECTORS = 3000 };
    struct mf_bdpt_options o = {
        .max_depth = DEPTH, .rr_depth = 1 << 30, .mis = MF_MIS_POWER, .only_s = -1, .only_t = -1};
    /* all[s]: the full tracer wanting only (s, t), t = d + 2 - s. */
    struct mf_bdpt *alone, *all[DEPTH + 1][DEPTH + 2];
    assert_int_equal(mf_bdpt_create(&alone, &o), 0);
    for (int d = 0; d <= DEPTH; d++)
        for (int s = 0; s <= d + 1; s++) {
            struct mf_bdpt_options os = o;
            os.only_s = s;
            os.only_t = d + 2 - s;
            assert_int_equal(mf_bdpt_create(&all[d][s], &os), 0);
        }
    struct mf_path_ctx ctx = {.scene = scene, .bvh = bvh};
    struct mf_splats a = {0}, b = {0};
    int nonzero_s1 = 0, nonzero_t1 = 0, nonzero = 0, differ = 0;
    float w = (float)scene->camera.width, h = (float)scene->camera.height;
    for (uint64_t i = 0; i < VECTORS; i++) {
        struct mf_rng r;
        mf_rng_seed(&r, mf_rng_hash3(17, i, 0), 2u);
        float rx = w * mf_rng_next_float(&r), ry = h * mf_rng_next_float(&r);
        for (int d = 0; d <= DEPTH; d++) {
            for (int s = 0; s <= d + 1; s++) {
                int t = d + 2 - s;
                if (s == 1 && t == 1)
                    continue;
                struct placed_sampler pa, pb;
                placed_init(&pa, i);
                placed_init(&pb, i);
                assert_int_equal(mf_bdpt_sample_strategy(alone, &ctx, &pa.base, rx, ry, s, t, &a),
                                 0);
                assert_int_equal(mf_bdpt_sample(all[d][s], &ctx, &pb.base, rx, ry, &b), 0);
                int bad = a.count != b.count;
                for (size_t k = 0; !bad && k < a.count; k++) {
                    struct mf_splat x = a.items[k], y = b.items[k];
                    float m = fmaxf(mf_rgb_max(x.value), mf_rgb_max(y.value));
                    float e =
                        fmaxf(fmaxf(fabsf(x.value.r - y.value.r), fabsf(x.value.g - y.value.g)),
                              fabsf(x.value.b - y.value.b));
                    bad = x.x != y.x || x.y != y.y || !(e <= 1e-6f * m);
                }
                if (bad && differ++ < 5)
                    printf("%s: vector %llu, s=%d t=%d: %zu splats alone, %zu among all\n", what,
                           (unsigned long long)i, s, t, a.count, b.count);
                nonzero += a.count > 0;
                nonzero_s1 += s == 1 && a.count > 0;
                nonzero_t1 += t == 1 && a.count > 0;
            }
        }
    }
    printf("%s: %d non-zero strategies (%d with s = 1, %d with t = 1), %d differ\n", what, nonzero,
           nonzero_s1, nonzero_t1, differ);
    assert_int_equal(differ, 0);
    assert_true(nonzero_s1 >= 500 && nonzero_t1 >= 200);
    mf_splats_close(&a);
    mf_splats_close(&b);
    mf_bdpt_destroy(alone);
    for (int d = 0; d <= DEPTH; d++)
        for (int s = 0; s <= d + 1; s++)
            mf_bdpt_destroy(all[d][s]);
}

/* A diffuse sphere on a floor under an environment and a distant light:
 * light subpaths and s = 1 connections that start at infinity. */
static const char *const outdoor_scene =
    "{\"camera\": {\"position\": [0.3, 1.0, -4], \"look_at\": [0, 0, 0], \"fov\": 40,"
    " \"resolution\": [24, 24]},"
    " \"materials\": {\"m\": {\"type\": \"diffuse\", \"albedo\": 0.6}},"
    " \"shapes\": [{\"type\": \"sphere\", \"center\": [0, 0, 0], \"radius\": 1,"
    " \"material\": \"m\"},"
    "  {\"type\": \"quad\", \"material\": \"m\","
    "   \"vertices\": [[-3, -1, -3], [-3, -1, 3], [3, -1, 3], [3, -1, -3]]}],"
    " \"lights\": [{\"type\": \"environment\", \"radiance\": 0.5},"
    "  {\"type\": \"distant\", \"direction\": [0.3, -1, 0.2], \"irradiance\": 2}]}";

static void test_bdpt_strategies_alone_as_among_all(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    tstat_load_demo(&scene, &bvh, 32);
    check_alone_as_among_all(scene, bvh, "demo box");
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
    tstat_load(glossy_scene, &scene, &bvh);
    check_alone_as_among_all(scene, bvh, "glossy");
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
    tstat_load(outdoor_scene, &scene, &bvh);
    check_alone_as_among_all(scene, bvh, "outdoor");
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_bdpt_strategies_mis_weights_sum_to_one),
        cmocka_unit_test(test_bdpt_strategies_alone_as_among_all),
        cmocka_unit_test(test_bdpt_strategies_each_unbiased),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
