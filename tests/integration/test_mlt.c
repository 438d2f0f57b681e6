/* The MCMC engine: unbiased against BDPT per tile, b* equal to the mean of
 * what the chains target, the furnace's closed form, bit-identical chains
 * on 1 and 2 threads, non-finite contributions dropped, black scenes, and
 * the pool's b* stable across job seeds. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "engine/engine.h"
#include "engine/look.h"
#include "engine/tail.h"
#include "tstat.h"

static void engine_defaults(struct mf_engine_options *o, enum mf_mlt_kind kind)
{
    mf_engine_options_init(o);
    o->kind = kind;
    o->mutations_per_pixel = kind == MF_MLT_MMLT ? 256 : 64;
    o->seed = 1000;
    o->groups = 8;
    o->chains = 64;
    o->max_depth = 8;
}

/* A long BDPT reference of the demo box at 64x64, per 16x16 tile, and of
 * the part the chains target (paths of depth >= 1). */
static void bdpt_depths(const struct mf_scene *scene, const struct mf_bvh *bvh, int min_depth,
                        int max_depth, struct tstat_tiles *out)
{
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.algo = MF_ALGO_BDPT;
    opt.spp = 16;
    opt.seed = 77;
    opt.max_depth = max_depth;
    opt.min_depth = min_depth;
    assert_int_equal(tstat_render(scene, bvh, &opt, 24, 16, out), 0);
}

static void bdpt_reference(const struct mf_scene *scene, const struct mf_bvh *bvh, int min_depth,
                           struct tstat_tiles *out)
{
    bdpt_depths(scene, bvh, min_depth, 8, out);
}

static void check_unbiased(enum mf_mlt_kind kind)
{
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    tstat_load_demo(&scene, &bvh, 64);
    struct tstat_tiles ref, target, mlt;
    bdpt_reference(scene, bvh, 0, &ref);
    bdpt_reference(scene, bvh, 1, &target);
    struct mf_engine_options o;
    engine_defaults(&o, kind);
    double b, b_se;
    tstat_mlt(scene, bvh, &o, 12, 16, &mlt, &b, &b_se);
    const char *name = kind == MF_MLT_MMLT ? "mmlt" : "pssmlt";
    char what[64];
    snprintf(what, sizeof(what), "%s vs bdpt", name);
    assert_true(tstat_tiles_agree(what, &mlt, &ref, 1e-3));
    /* With luminance as the target, b* is the image mean of what the chains
     * target: the BDPT image without the directly seen emitters. */
    double z = (b - target.image_mean) / sqrt(b_se * b_se + target.image_se * target.image_se);
    printf("%s: b* %.6f +- %.2g vs bdpt depth >= 1 mean %.6f +- %.2g (z %.2f)\n", name, b, b_se,
           target.image_mean, target.image_se, z);
    assert_true(fabs(z) < 3.0);
    assert_true(mlt.image_se < 0.01 * mlt.image_mean);
    tstat_tiles_close(&ref);
    tstat_tiles_close(&target);
    tstat_tiles_close(&mlt);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

static void test_mlt_pssmlt_unbiased(void **state)
{
    (void)state;
    check_unbiased(MF_MLT_PSSMLT);
}

static void test_mlt_mmlt_unbiased(void **state)
{
    (void)state;
    check_unbiased(MF_MLT_MMLT);
}

/* MMLT's deepest classes left to the tail pass (engine/tail.h): with a
 * pilot of 16 samples a class the pilot cannot vouch for the demo box's
 * deep classes, so path tracing carries them. b* is then BDPT's mean over
 * the depths the chains keep (1 to tail - 1: a depth counted twice or
 * missed at the boundary would move it), and the image, chains and pass
 * together, agrees with BDPT per tile and in mean. */
static void test_mlt_tail_pass_unbiased(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    tstat_load_demo(&scene, &bvh, 64);
    struct mf_engine_options o;
    engine_defaults(&o, MF_MLT_MMLT);
    o.pool.pilot = 16;
    struct mf_engine_result r;
    assert_int_equal(mf_engine_render(scene, bvh, &o, &r), 0);
    int tail = r.pool_stats.tail_depth, noted = 0;
    for (int i = 0; i < r.plan.count; i++)
        noted += strcmp(r.plan.item[i].name, "tail pass") == 0 && r.plan.item[i].used;
    assert_true(tail > 1 && tail <= o.max_depth);
    assert_int_equal(noted, 1);
    struct tstat_tiles kept, ref, mlt;
    bdpt_depths(scene, bvh, 1, tail - 1, &kept);
    double b = r.pool_stats.b, b_se = r.pool_stats.se;
    double z = (b - kept.image_mean) / sqrt(b_se * b_se + kept.image_se * kept.image_se);
    printf("tail pass from depth %d of %d: b* %.6f +- %.2g vs bdpt depths 1..%d %.6f +- %.2g "
           "(z %.2f)\n",
           tail, o.max_depth, b, b_se, tail - 1, kept.image_mean, kept.image_se, z);
    assert_true(fabs(z) < 4.0);
    mf_engine_result_close(&r);
    bdpt_reference(scene, bvh, 0, &ref);
    double b_mean, b_mean_se;
    tstat_mlt(scene, bvh, &o, 12, 16, &mlt, &b_mean, &b_mean_se);
    assert_true(tstat_tiles_agree("mmlt with a tail pass vs bdpt", &mlt, &ref, 1e-3));
    z = (mlt.image_mean - ref.image_mean) /
        sqrt(mlt.image_se * mlt.image_se + ref.image_se * ref.image_se);
    assert_true(fabs(z) < 4.0);
    tstat_tiles_close(&kept);
    tstat_tiles_close(&ref);
    tstat_tiles_close(&mlt);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

/* The furnace at res x res: a closed box whose every wall emits 1 and
 * reflects half, paths up to depth 6; returns its exact radiance. */
static double load_furnace(int res, struct mf_scene **scene, struct mf_bvh **bvh)
{
    char json[1024];
    snprintf(json, sizeof(json),
             "{\"camera\": {\"position\": [0.1, -0.2, 0.05], \"look_at\": [0.3, 0.1, 1],"
             " \"fov\": 70, \"resolution\": [%d, %d]}, \"integrator\": {\"max_depth\": 6},"
             " \"materials\": {\"wall\": {\"type\": \"diffuse\", \"albedo\": 0.5}},"
             " \"shapes\": [{\"type\": \"box\", \"min\": [-1, -1, -1], \"max\": [1, 1, 1],"
             " \"inward\": true, \"material\": \"wall\", \"emission\": 1.0}]}",
             res, res);
    tstat_load(json, scene, bvh);
    return (1.0 - pow(0.5, 7)) / 0.5;
}

static void test_mlt_furnace(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    double exact = load_furnace(16, &scene, &bvh);
    for (int k = 0; k < 2; k++) {
        struct mf_engine_options o;
        engine_defaults(&o, k ? MF_MLT_MMLT : MF_MLT_PSSMLT);
        o.max_depth = 6;
        o.mutations_per_pixel = 512;
        struct tstat_tiles t;
        double b, b_se;
        tstat_mlt(scene, bvh, &o, 8, 16, &t, &b, &b_se);
        double z = (t.image_mean - exact) / t.image_se;
        printf("furnace %s: %.5f +- %.5f, exact %.5f, z %.2f\n", k ? "mmlt" : "pssmlt",
               t.image_mean, t.image_se, exact, z);
        assert_true(fabs(z) < 3.0);
        assert_true(t.image_se < 0.005 * exact);
        tstat_tiles_close(&t);
    }
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

/* The second look path-traces the pixels it is given: on the furnace each
 * looked-at pixel's mean is the closed form within 4 of its standard
 * errors and known to MF_CONV_LOOK_REL_SE, every other pixel is NAN; with
 * no time to spare it keeps the first pixel only (the largest term). */
static void test_mlt_second_look_sees_the_furnace(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    double exact = load_furnace(16, &scene, &bvh);
    struct mf_engine_options o;
    engine_defaults(&o, MF_MLT_MMLT);
    struct mf_mlt_setup setup = {.max_depth = 6, .rr_depth = 3, .width = 16, .height = 16};
    struct mf_engine_prep prep;
    memset(&prep, 0, sizeof(prep));
    prep.width = prep.height = 16;
    const uint32_t pixels[3] = {17, 0, 255};
    struct mf_look_result look;
    assert_int_equal(mf_look_render(scene, bvh, &o, &setup, 2, pixels, 3, 1e9, &prep, &look), 0);
    assert_int_equal(look.pixels, 3);
    assert_int_equal(look.known, 3);
    assert_true(look.samples >= 3u * MF_LOOK_BATCHES * MF_LOOK_SPP);
    for (int i = 0; i < 3; i++) {
        double m = prep.look_mean[pixels[i]], se = sqrt(prep.look_var[pixels[i]]);
        printf("look at pixel %u: %.5f +- %.5f, exact %.5f\n", pixels[i], m, se, exact);
        assert_true(se > 0.0 && se < 0.05 * exact);
        assert_true(fabs(m - exact) < 4.0 * se);
    }
    assert_true(isnan(prep.look_mean[1]) && isnan(prep.look_var[254]));
    assert_int_equal(mf_look_render(scene, bvh, &o, &setup, 2, pixels, 3, 0.0, &prep, &look), 0);
    assert_int_equal(look.pixels, 1);
    assert_false(isnan(prep.look_mean[17]));
    assert_true(isnan(prep.look_mean[0]) && isnan(prep.look_mean[255]));
    free(prep.look_mean);
    free(prep.look_var);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

/* The tail pass with pixel roulette (fewer samples a batch than pixels:
 * here 2 samples a pixel over 8 batches, so each batch samples a quarter
 * of the pixels, each weighing 4) agrees in mean with the same pass at 32
 * samples a pixel a batch, within 4 of their joint standard error, and
 * both with the closed form, on the furnace's depths 3 to 6; the plan
 * notes the 2 samples a pixel. */
static void tail_pass_mean(const struct mf_scene *scene, const struct mf_bvh *bvh, int spp,
                           uint64_t seed, double *mean, double *se, char *note, size_t note_len)
{
    struct mf_engine_options o;
    engine_defaults(&o, MF_MLT_MMLT);
    o.direct_spp = spp;
    o.seed = seed;
    struct mf_mlt_setup setup = {.max_depth = 6, .rr_depth = 3, .width = 16, .height = 16};
    struct mf_engine_prep prep;
    memset(&prep, 0, sizeof(prep));
    prep.width = prep.height = 16;
    prep.pool.tail_depth = 3;
    prep.direct = calloc(3 * 256, sizeof(float));
    prep.direct_var = calloc(256, sizeof(float));
    assert_non_null(prep.direct);
    assert_non_null(prep.direct_var);
    assert_int_equal(mf_tail_pass(scene, bvh, &o, &setup, 2, &prep), 0);
    double sum = 0.0;
    for (int p = 0; p < 256; p++)
        for (int k = 0; k < 3; k++)
            sum += (double)prep.direct[3 * p + k] / 3.0;
    *mean = sum / 256.0;
    *se = prep.direct_mean_se;
    assert_true(prep.plan.count >= 1);
    snprintf(note, note_len, "%s", prep.plan.item[prep.plan.count - 1].why);
    free(prep.direct);
    free(prep.direct_var);
}

static void test_mlt_tail_pass_roulette_unbiased(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    load_furnace(16, &scene, &bvh);
    char note[MF_PLAN_WHY];
    double m_full, se_full, m = 0.0, var = 0.0;
    tail_pass_mean(scene, bvh, 256, 1, &m_full, &se_full, note, sizeof(note));
    /* Four roulette passes of independent seeds, pooled. */
    for (uint64_t seed = 2; seed < 6; seed++) {
        double mk, sek;
        tail_pass_mean(scene, bvh, 2, seed, &mk, &sek, note, sizeof(note));
        assert_non_null(strstr(note, "(2 samples a pixel"));
        assert_true(sek > 0.0);
        m += mk / 4.0;
        var += sek * sek / 16.0;
    }
    double z = (m - m_full) / sqrt(var + se_full * se_full);
    printf("tail pass, depths 3..6: roulette %.5f +- %.2g, full %.5f +- %.2g, z %.2f\n", m,
           sqrt(var), m_full, se_full, z);
    assert_true(m_full > 0.0 && se_full < 0.02 * m_full);
    assert_true(fabs(z) < 4.0);
    /* Both against the closed form: emission 1 and albedo 1/2 at every
     * bounce, so depths 3 to 6 carry 1/8 + 1/16 + 1/32 + 1/64. */
    const double exact = 0.234375;
    assert_true(fabs(m_full - exact) < 4.0 * se_full);
    assert_true(fabs(m - exact) < 4.0 * sqrt(var));
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

/* With a time budget the pool fits in a share of it: on a budget far too
 * small for any pilot, every class keeps the first 64 pilot samples and
 * the pool proper's floor of 16 (but the classes the pilot left to the
 * tail pass, which hold none), whatever the machine's speed; with one
 * far larger than the job (which stops on its mutations) the pilot has
 * its full 1024 per class. Counts, not times: the clock only decides
 * which side of the budget the build is on, and both are extreme. */
static void test_mlt_pool_fits_the_time_budget(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    load_furnace(8, &scene, &bvh);
    struct mf_engine_options o;
    engine_defaults(&o, MF_MLT_MMLT);
    o.max_depth = 6;
    o.mutations_per_pixel = 1;
    const double budgets[2] = {1e-6, 1e6};
    for (int k = 0; k < 2; k++) {
        o.time_budget = budgets[k];
        struct mf_engine_result r;
        assert_int_equal(mf_engine_render(scene, bvh, &o, &r), 0);
        printf("time budget %g s: pilot %zu, pool %zu samples over %d classes (tail pass from "
               "depth %d), b* %.4f +- %.4f\n",
               budgets[k], r.pool_stats.pilot_total, r.pool_stats.total, r.classes,
               r.pool_stats.tail_depth, r.pool_stats.b, r.pool_stats.se);
        int classes = r.classes; /* one per depth the chains carry */
        assert_true(classes >= o.max_depth - 1);
        /* Classes left to the tail pass (engine/tail.h) hold no samples. */
        int kept = 0;
        for (int c = 0; c < classes; c++)
            kept += r.pool_stats.tail_depth == 0 || r.class_depth[c] < r.pool_stats.tail_depth;
        if (k == 0) {
            assert_int_equal(r.pool_stats.pilot_total, (size_t)(64 * classes));
            assert_int_equal(r.pool_stats.total, (size_t)(16 * kept));
        } else {
            assert_int_equal(r.pool_stats.pilot_total, (size_t)(1024 * classes));
            assert_true(r.pool_stats.total >= (size_t)(256 * kept));
        }
        assert_true(r.pool_stats.b > 0.0 && isfinite(r.pool_stats.se));
        mf_engine_result_close(&r);
    }
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

/* One chain per group: a group's film is its chain's film. */
static void test_mlt_same_result_on_1_and_2_threads(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    tstat_load_demo(&scene, &bvh, 32);
    for (int k = 0; k < 2; k++) {
        struct mf_engine_options o;
        engine_defaults(&o, k ? MF_MLT_MMLT : MF_MLT_PSSMLT);
        o.groups = o.chains = 16;
        o.segment = 500;
        o.mutations_per_pixel = 16;
        o.separate_emitters = 0; /* its thread films would add in another order */
        struct mf_engine_result r1, r2;
        o.threads = 1;
        assert_int_equal(mf_engine_render(scene, bvh, &o, &r1), 0);
        o.threads = 2;
        assert_int_equal(mf_engine_render(scene, bvh, &o, &r2), 0);
        assert_int_equal(r1.mutations, r2.mutations);
        size_t n = (size_t)r1.width * r1.height * 3;
        assert_memory_equal(r1.image, r2.image, n * sizeof(float));
        assert_memory_equal(r1.stderr_rgb, r2.stderr_rgb, n * sizeof(float));
        assert_true(r1.small_accepted == r2.small_accepted);
        mf_engine_result_close(&r1);
        mf_engine_result_close(&r2);
    }
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

static void test_mlt_nonfinite_is_dropped(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    tstat_load_demo(&scene, &bvh, 32);
    struct mf_engine_options o;
    engine_defaults(&o, MF_MLT_PSSMLT);
    o.mutations_per_pixel = 16;
    o.inject_nonfinite = 7;
    struct mf_engine_result r;
    assert_int_equal(mf_engine_render(scene, bvh, &o, &r), 0);
    printf("injected: %llu non-finite proposals dropped of %llu\n", (unsigned long long)r.nonfinite,
           (unsigned long long)r.mutations);
    /* About one in seven proposals. */
    assert_true(r.nonfinite > r.mutations / 10 && r.nonfinite < r.mutations / 5);
    for (size_t i = 0; i < (size_t)r.width * r.height * 3; i++)
        assert_true(isfinite(r.image[i]) && isfinite(r.stderr_rgb[i]));
    assert_int_equal(r.film_nonfinite, 0);
    mf_engine_result_close(&r);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

static void test_mlt_black_scene(void **state)
{
    (void)state;
    /* The only light faces away from everything the camera sees. */
    const char *json =
        "{\"camera\": {\"position\": [0, 0, -3], \"look_at\": [0, 0, 0], \"fov\": 40,"
        " \"resolution\": [16, 16]},"
        " \"materials\": {\"w\": {\"type\": \"diffuse\", \"albedo\": 0.5}},"
        " \"shapes\": [{\"type\": \"quad\", \"material\": \"w\","
        "  \"vertices\": [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]},"
        " {\"type\": \"quad\", \"emission\": 5,"
        "  \"vertices\": [[-1, -1, 1], [-1, 1, 1], [1, 1, 1], [1, -1, 1]]}]}";
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    tstat_load(json, &scene, &bvh);
    struct mf_engine_options o;
    engine_defaults(&o, MF_MLT_PSSMLT);
    o.mutations_per_pixel = 4;
    struct mf_engine_result r;
    assert_int_equal(mf_engine_render(scene, bvh, &o, &r), 0);
    assert_int_equal(r.stop, MF_STOP_NO_LIGHT);
    assert_true(r.pool_stats.b == 0.0);
    for (size_t i = 0; i < (size_t)r.width * r.height * 3; i++)
        assert_true(r.image[i] == 0.0f);
    mf_engine_result_close(&r);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

/* With the default pool, the image mean over 5 job seeds varies by less
 * than 3 se(b*). */
static void test_mlt_pool_stable_across_seeds(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    tstat_load_demo(&scene, &bvh, 64);
    double means[5], se = 0.0, avg = 0.0;
    for (int s = 0; s < 5; s++) {
        struct mf_engine_options o;
        engine_defaults(&o, MF_MLT_PSSMLT);
        o.max_depth = 64;
        o.seed = 31 + (uint64_t)s * 1000;
        o.mutations_per_pixel = 1;
        struct mf_engine_result r;
        assert_int_equal(mf_engine_render(scene, bvh, &o, &r), 0);
        means[s] = r.pool_stats.b;
        se = fmax(se, r.pool_stats.se);
        avg += means[s] / 5;
        printf("seed %d: b* %.6f +- %.2g (pool %zu)\n", s, r.pool_stats.b, r.pool_stats.se,
               r.pool_stats.total);
        assert_true(r.pool_stats.se < 0.011 * r.pool_stats.b);
        mf_engine_result_close(&r);
    }
    for (int s = 0; s < 5; s++)
        assert_true(fabs(means[s] - avg) < 3.0 * se);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

/* The reference-free error estimate against the truth, where the truth is
 * exact: the furnace's every pixel is (1 - 0.5^7) / 0.5. From 1 mutation per
 * pixel (most pixels have a few splats, many groups none) to 64, for both
 * kinds and two seeds, the estimated relMSE (with se(b*)^2, which the true
 * error also holds) is within 0.75-1.33 of the true relMSE of the same
 * image (measured: 0.91-1.13); both are means over 1024 pixels and noisy
 * by several percent. The walls are seen directly, so the separate pass
 * carries half of every pixel: an estimate relative to the chains' part
 * alone was 3.6-4.5 times the truth. */
static void test_mlt_error_estimate_matches_the_truth(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    double exact = load_furnace(32, &scene, &bvh);
    const double mpp[3] = {1, 8, 64};
    for (int k = 0; k < 2; k++)
        for (int m = 0; m < 3; m++)
            for (int seed = 0; seed < 2; seed++) {
                struct mf_engine_options o;
                engine_defaults(&o, k ? MF_MLT_MMLT : MF_MLT_PSSMLT);
                o.groups = 16;
                o.chains = 64;
                o.max_depth = 6;
                o.seed = 77 + (uint64_t)seed;
                o.mutations_per_pixel = mpp[m];
                struct mf_engine_result r;
                assert_int_equal(mf_engine_render(scene, bvh, &o, &r), 0);
                double truth = 0.0;
                for (int p = 0; p < 32 * 32; p++) {
                    const float *c = r.image + 3 * p;
                    double l =
                        0.2126 * (double)c[0] + 0.7152 * (double)c[1] + 0.0722 * (double)c[2];
                    truth += (l - exact) * (l - exact) / (exact * exact + 0.01);
                }
                truth /= 32 * 32;
                double b_rel = r.pool_stats.se / r.pool_stats.b;
                double est = r.est_relmse + b_rel * b_rel;
                printf("%s, %g mutations per pixel, seed %d: estimated relMSE %.4g, true %.4g "
                       "(ratio %.3f)\n",
                       k ? "mmlt" : "pssmlt", mpp[m], seed, est, truth, est / truth);
                assert_true(est / truth > 0.75 && est / truth < 1.33);
                mf_engine_result_close(&r);
            }
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

int main(void)
{
    if (getenv("F"))
        cmocka_set_test_filter(getenv("F"));
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_mlt_same_result_on_1_and_2_threads),
        cmocka_unit_test(test_mlt_nonfinite_is_dropped),
        cmocka_unit_test(test_mlt_black_scene),
        cmocka_unit_test(test_mlt_pool_stable_across_seeds),
        cmocka_unit_test(test_mlt_furnace),
        cmocka_unit_test(test_mlt_second_look_sees_the_furnace),
        cmocka_unit_test(test_mlt_tail_pass_roulette_unbiased),
        cmocka_unit_test(test_mlt_pool_fits_the_time_budget),
        cmocka_unit_test(test_mlt_error_estimate_matches_the_truth),
        cmocka_unit_test(test_mlt_pssmlt_unbiased),
        cmocka_unit_test(test_mlt_mmlt_unbiased),
        cmocka_unit_test(test_mlt_tail_pass_unbiased),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
