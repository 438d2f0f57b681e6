/* What the engine leaves out for a scene (engine/plan.h): each thing left
 * out is checked to leave the image unchanged, within noise or exactly,
 * against a render with --keep-all. Tile comparisons use the Bonferroni and
 * chi-square bounds of tstat at family-wise false-alarm rate 1e-3. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "engine/engine.h"
#include "engine/plan.h"
#include "render/light.h"
#include "tstat.h"

#define ROOM(LIGHT)                                                                                \
    "{\"camera\": {\"position\": [0, 0, -0.9], \"look_at\": [0, 0, 1], \"fov\": 70,"               \
    " \"resolution\": [16, 16]}, \"integrator\": {\"max_depth\": 8},"                              \
    " \"materials\": {\"w\": {\"type\": \"diffuse\", \"albedo\": 0.7}},"                           \
    " \"shapes\": [{\"type\": \"box\", \"min\": [-1, -1, -1], \"max\": [1, 1, 1], \"inward\": "    \
    "true, \"material\": \"w\"}" LIGHT "]}"

/* A ceiling light above the camera's view (47 degrees up, the frame
 * reaches 35). */
#define OUT_OF_FRAME                                                                               \
    ", {\"type\": \"quad\", \"emission\": 40, \"vertices\": [[-0.2, 0.99, -0.2], [0.2, 0.99, "     \
    "-0.2], [0.2, 0.99, 0.2], [-0.2, 0.99, 0.2]]}"

static const struct mf_plan_item *find(const struct mf_plan *p, const char *prefix)
{
    for (int i = 0; i < p->count; i++)
        if (strncmp(p->item[i].name, prefix, strlen(prefix)) == 0)
            return &p->item[i];
    fail_msg("no plan item '%s'", prefix);
    return NULL;
}

static void mlt_options(struct mf_engine_options *o, enum mf_mlt_kind kind, int keep_all)
{
    mf_engine_options_init(o);
    o->kind = kind;
    o->keep_all = keep_all;
    o->mutations_per_pixel = 4000;
    o->seed = keep_all ? 500 : 600;
    /* A fixed pool size, so that only the item under test differs (the
     * pool's own sizing is tested on its own). */
    o->pool.size = 16384;
}

/* Six independent MCMC jobs each way; the two tile sets must agree. */
static void compare_mlt(const char *what, const struct mf_scene *s, const struct mf_bvh *bvh,
                        enum mf_mlt_kind kind, int tile, int lean_pool)
{
    struct tstat_tiles lean, all;
    double b[2], bse[2];
    struct mf_engine_options o;
    mlt_options(&o, kind, 0);
    if (lean_pool)
        o.pool.size = 0;
    tstat_mlt(s, bvh, &o, 6, tile, &lean, &b[0], &bse[0]);
    mlt_options(&o, kind, 1);
    if (lean_pool)
        o.pool.size = 0;
    tstat_mlt(s, bvh, &o, 6, tile, &all, &b[1], &bse[1]);
    printf("%s: b* %.5g +- %.2g (left out) vs %.5g +- %.2g (kept)\n", what, b[0], bse[0], b[1],
           bse[1]);
    assert_true(tstat_tiles_agree(what, &lean, &all, 1e-3));
    tstat_tiles_close(&lean);
    tstat_tiles_close(&all);
}

/* The separate pass is left out when no emitter can be seen: the frustum
 * and facing test, then the image with and without it. */
static void test_leave_out_separate_pass(void **state)
{
    (void)state;
    struct mf_scene *s;
    struct mf_bvh *bvh;
    tstat_load(ROOM(OUT_OF_FRAME), &s, &bvh);
    assert_false(mf_plan_emitter_in_frame(s));
    struct mf_engine_options o;
    mlt_options(&o, MF_MLT_MMLT, 0);
    o.mutations_per_pixel = 16;
    struct mf_plan p;
    mf_plan_make(s, &o, &p);
    assert_false(p.separate_pass);
    assert_false(find(&p, "separate pass")->used);
    o.keep_all = 1;
    mf_plan_make(s, &o, &p);
    assert_true(p.separate_pass);
    struct mf_engine_result r;
    o.keep_all = 0;
    assert_int_equal(mf_engine_render(s, bvh, &o, &r), 0);
    assert_int_equal(r.direct_samples, 0);
    mf_engine_result_close(&r);
    compare_mlt("separate pass left out vs kept", s, bvh, MF_MLT_MMLT, 8, 0);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);

    /* In frame but facing away (one-sided): not seen either; turned
     * round, seen. */
    const char *away = ROOM(", {\"type\": \"quad\", \"emission\": 40, \"vertices\": [[-0.2, -0.2, "
                            "0.5], [0.2, -0.2, 0.5], [0.2, 0.2, 0.5], [-0.2, 0.2, 0.5]]}");
    const char *facing = ROOM(", {\"type\": \"quad\", \"emission\": 40, \"vertices\": [[-0.2, "
                              "-0.2, 0.5], [-0.2, 0.2, 0.5], [0.2, 0.2, 0.5], [0.2, -0.2, 0.5]]}");
    tstat_load(away, &s, &bvh);
    int seen_away = mf_plan_emitter_in_frame(s);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
    tstat_load(facing, &s, &bvh);
    int seen_facing = mf_plan_emitter_in_frame(s);
    /* Whichever winding faces the camera is seen, and only that one. */
    assert_true(seen_away != seen_facing);
    struct mf_film film;
    assert_int_equal(mf_film_init(&film, 16, 16), 0);
    struct mf_runner_options ro;
    mf_runner_options_init(&ro);
    ro.max_depth = 0;
    ro.spp = 4;
    struct mf_runner_result res;
    assert_int_equal(mf_runner_render(s, bvh, &ro, &film, &res), 0);
    /* The emitters seen directly are there exactly when the plan says. */
    assert_int_equal(mf_film_mean_luminance(&film, 1.0) > 0.0, seen_facing);
    mf_film_close(&film);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

/* The pool is sized for its se(b*) target: far fewer samples than the
 * fixed pilot-and-floor sizing, the target met, the image unchanged. */
static void test_leave_out_pool(void **state)
{
    (void)state;
    struct mf_scene *s;
    struct mf_bvh *bvh;
    tstat_load_demo(&s, &bvh, 32);
    struct mf_engine_result r[2];
    for (int keep = 0; keep < 2; keep++) {
        struct mf_engine_options o;
        mlt_options(&o, MF_MLT_MMLT, keep);
        o.mutations_per_pixel = 64;
        o.pool.size = 0;
        assert_int_equal(mf_engine_render(s, bvh, &o, &r[keep]), 0);
    }
    double rel0 = r[0].pool_stats.se / r[0].pool_stats.b;
    double z =
        (r[0].pool_stats.b - r[1].pool_stats.b) /
        sqrt(r[0].pool_stats.se * r[0].pool_stats.se + r[1].pool_stats.se * r[1].pool_stats.se);
    size_t drawn[2];
    for (int i = 0; i < 2; i++)
        drawn[i] = r[i].pool_stats.total + r[i].pool_stats.pilot_total;
    printf("pool: %zu samples drawn (se/b %.4f) vs %zu (%.4f), b* z %.2f\n", drawn[0], rel0,
           drawn[1], r[1].pool_stats.se / r[1].pool_stats.b, z);
    assert_true(drawn[0] < drawn[1] / 2);
    /* Sized for 1 % from a 1024-per-depth pilot, whose own estimate of the
     * weights' spread is off by some percent: within half of the goal. */
    assert_true(rel0 <= 0.015);
    assert_true(fabs(z) < 3.0);
    mf_engine_result_close(&r[0]);
    mf_engine_result_close(&r[1]);
    compare_mlt("lean pool vs fixed sizing", s, bvh, MF_MLT_MMLT, 8, 1);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

/* Point lights only: BDPT's s = 0 strategies are exactly zero, so leaving
 * them out changes no bit of a BDPT image; MMLT, which then picks among
 * depth + 1 strategies instead of depth + 2, changes only its noise. One
 * light: chosen without a search, with probability 1. */
static void test_leave_out_s0_and_one_light(void **state)
{
    (void)state;
    const char *json = "{\"camera\": {\"position\": [0, 0, -0.9], \"look_at\": [0, 0, 1], "
                       "\"fov\": 70, \"resolution\": [16, 16]}, \"integrator\": {\"max_depth\": "
                       "8}, \"materials\": {\"w\": {\"type\": \"diffuse\", \"albedo\": 0.7}},"
                       " \"shapes\": [{\"type\": \"box\", \"min\": [-1, -1, -1], \"max\": [1, 1, "
                       "1], \"inward\": true, \"material\": \"w\"}],"
                       " \"lights\": [{\"type\": \"point\", \"position\": [0.3, 0.8, 0.2], "
                       "\"intensity\": 5}]}";
    struct mf_scene *s;
    struct mf_bvh *bvh;
    tstat_load(json, &s, &bvh);
    assert_false(mf_scene_has_area_light(s));
    struct mf_engine_options eo;
    mlt_options(&eo, MF_MLT_MMLT, 0);
    struct mf_plan p;
    mf_plan_make(s, &eo, &p);
    assert_false(find(&p, "BDPT s = 0")->used);
    assert_false(find(&p, "light selection")->used);
    for (int i = 0; i < 100; i++) {
        float pmf;
        assert_int_equal(mf_light_choose(s, (float)i / 100.0f, &pmf), 0);
        assert_true(pmf == 1.0f);
    }
    struct mf_film film[2];
    for (int keep = 0; keep < 2; keep++) {
        assert_int_equal(mf_film_init(&film[keep], 16, 16), 0);
        struct mf_runner_options ro;
        mf_runner_options_init(&ro);
        ro.algo = MF_ALGO_BDPT;
        ro.spp = 8;
        ro.keep_all = keep;
        ro.threads = 1; /* one film, summed in one order */
        struct mf_runner_result res;
        assert_int_equal(mf_runner_render(s, bvh, &ro, &film[keep], &res), 0);
    }
    assert_memory_equal(film[0].rgb, film[1].rgb, 16 * 16 * 3 * sizeof(double));
    assert_true(mf_film_mean_luminance(&film[0], 1.0) > 0.0);
    mf_film_close(&film[0]);
    mf_film_close(&film[1]);
    compare_mlt("mmlt without s = 0 vs with", s, bvh, MF_MLT_MMLT, 8, 0);
    compare_mlt("pssmlt without s = 0 vs with", s, bvh, MF_MLT_PSSMLT, 8, 0);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_leave_out_separate_pass),
        cmocka_unit_test(test_leave_out_pool),
        cmocka_unit_test(test_leave_out_s0_and_one_light),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
