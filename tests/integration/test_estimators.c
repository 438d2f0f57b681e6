/* PT and BDPT against analytic answers (white furnace) and against each
 * other (Cornell box, per tile). Statistical: every comparison states its
 * standard error and false-alarm control; seeds are fixed, so a run is
 * repeatable. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>

#include <cmocka.h>

#include "render/scene_json.h"
#include "tstat.h"

/* A closed box, seen from inside, whose every wall emits le and reflects
 * albedo rho: the radiance everywhere is le * sum_{d <= k} rho^d. */
static void furnace(enum mf_algo algo, double rho, int max_depth)
{
    char json[2048];
    snprintf(json, sizeof(json),
             "{\"camera\": {\"position\": [0.1, -0.2, 0.05], \"look_at\": [0.3, 0.1, 1],"
             " \"fov\": 70, \"resolution\": [16, 16]},"
             " \"integrator\": {\"max_depth\": %d, \"rr_depth\": 3},"
             " \"materials\": {\"wall\": {\"type\": \"diffuse\", \"albedo\": %.4f}},"
             " \"shapes\": [{\"type\": \"box\", \"min\": [-1, -1, -1], \"max\": [1, 1, 1],"
             " \"inward\": true, \"material\": \"wall\", \"emission\": 1.0}]}",
             max_depth, rho);
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    tstat_load(json, &scene, &bvh);
    double exact = (1.0 - pow(rho, max_depth + 1)) / (1.0 - rho);
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.algo = algo;
    opt.spp = algo == MF_ALGO_PT ? 16 : 4;
    opt.seed = 11;
    struct tstat_tiles t;
    assert_int_equal(tstat_render(scene, bvh, &opt, 20, 16, &t), 0);
    double z = (t.image_mean - exact) / t.image_se;
    printf("furnace %s rho %.2f depth %d: %.5f +- %.5f, exact %.5f, z %.2f\n",
           algo == MF_ALGO_PT ? "pt" : "bdpt", rho, max_depth, t.image_mean, t.image_se, exact, z);
    /* The test must be able to see a 1 % error. */
    assert_true(t.image_se < 0.005 * exact);
    assert_true(fabs(z) < 3.0);
    tstat_tiles_close(&t);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

static void test_estimators_furnace_pt(void **state)
{
    (void)state;
    furnace(MF_ALGO_PT, 0.5, 4096);
    furnace(MF_ALGO_PT, 0.95, 4096);
    furnace(MF_ALGO_PT, 0.5, 2);
    furnace(MF_ALGO_PT, 0.95, 3);
}

static void test_estimators_furnace_bdpt(void **state)
{
    (void)state;
    furnace(MF_ALGO_BDPT, 0.5, 4096);
    furnace(MF_ALGO_BDPT, 0.95, 4096);
    furnace(MF_ALGO_BDPT, 0.5, 2);
    furnace(MF_ALGO_BDPT, 0.95, 3);
}

/* PT and BDPT per 8x8 tile on the demo Cornell box: Bonferroni over the
 * tiles plus a chi-square over all of them, family-wise rate 1e-3. */
static void test_estimators_cornell_pt_matches_bdpt(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    tstat_load_demo(&scene, &bvh, 64);
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.spp = 8;
    opt.seed = 1;
    struct tstat_tiles pt, bd;
    assert_int_equal(tstat_render(scene, bvh, &opt, 24, 8, &pt), 0);
    opt.algo = MF_ALGO_BDPT;
    opt.spp = 4;
    opt.seed = 2;
    assert_int_equal(tstat_render(scene, bvh, &opt, 24, 8, &bd), 0);
    assert_true(tstat_tiles_agree("cornell pt vs bdpt", &pt, &bd, 1e-3));
    /* The comparison must be sharp enough to matter: image error < 1 %. */
    assert_true(pt.image_se < 0.01 * pt.image_mean && bd.image_se < 0.01 * bd.image_mean);
    /* Balance heuristic too: a different set of MIS weights, same answer. */
    struct tstat_tiles bal;
    opt.mis = MF_MIS_BALANCE;
    opt.seed = 3;
    assert_int_equal(tstat_render(scene, bvh, &opt, 24, 8, &bal), 0);
    assert_true(tstat_tiles_agree("cornell pt vs bdpt balance", &pt, &bal, 1e-3));
    tstat_tiles_close(&pt);
    tstat_tiles_close(&bd);
    tstat_tiles_close(&bal);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_estimators_furnace_pt),
        cmocka_unit_test(test_estimators_furnace_bdpt),
        cmocka_unit_test(test_estimators_cornell_pt_matches_bdpt),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
