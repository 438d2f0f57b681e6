/* Lights at infinity in the estimators: a diffuse sphere under a constant
 * environment against its closed form (PT, BDPT, MMLT and PSSMLT), and PT
 * against BDPT and MMLT with a distant light and an environment image.
 * Statistical, with fixed seeds: every comparison states its standard
 * error and false-alarm control. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "engine/plan.h"
#include "render/envmap.h"
#include "render/scene_json.h"
#include "tstat.h"

/* A convex diffuse object of albedo a lit by a constant environment L sees
 * L in every direction of its hemisphere and nothing of itself: every point
 * of it the camera sees has radiance a L, and the background is L. */
static const double ENV_L = 1.5, ALBEDO = 0.6;

static void load_sphere(int res, struct mf_scene **scene, struct mf_bvh **bvh)
{
    char json[1024];
    snprintf(json, sizeof(json),
             "{\"camera\": {\"position\": [0.3, 0.2, -4], \"look_at\": [0, 0, 0], \"fov\": 40,"
             " \"resolution\": [%d, %d]},"
             " \"integrator\": {\"max_depth\": 6, \"rr_depth\": 3},"
             " \"materials\": {\"m\": {\"type\": \"diffuse\", \"albedo\": %.3f}},"
             " \"shapes\": [{\"type\": \"sphere\", \"center\": [0, 0, 0], \"radius\": 1,"
             " \"material\": \"m\"}],"
             " \"lights\": [{\"type\": \"environment\", \"radiance\": %.3f,"
             " \"transform\": {\"rotate\": {\"axis\": [1, 0, 0], \"angle\": -90}}}]}",
             res, res, ALBEDO, ENV_L);
    tstat_load(json, scene, bvh);
}

/* Which pixels lie wholly on the sphere (1), wholly off it (-1), or on its
 * outline (0): the angle of the pixel centre from the sphere's centre
 * against the silhouette cone, with a margin of 1.5 pixels. */
static int classify(const struct mf_camera *cam, int x, int y)
{
    struct mf_v3 c = mf_v3_neg(cam->position);
    float d = mf_v3_length(c);
    double alpha = asin(1.0 / (double)d);
    struct mf_v3 w = mf_camera_direction(cam, (float)x + 0.5f, (float)y + 0.5f);
    double angle = acos(fmin(1.0, (double)mf_v3_dot(w, mf_v3_scale(c, 1.0f / d))));
    double pixel = 2.0 * (double)cam->tan_half_y / cam->height;
    if (angle < alpha - 1.5 * pixel)
        return 1;
    if (angle > alpha + 1.5 * pixel)
        return -1;
    return 0;
}

/* Per pixel (tiles of one pixel): every pixel on the sphere is a L and off
 * it L, each within a Bonferroni bound at family-wise rate 1e-3, and the
 * mean over each group within 4 standard errors of its value. group_se
 * gives those errors when pixels' errors are correlated (MCMC: one b* and
 * one set of chains per run); NULL takes the pixels as independent. The
 * test must be sharp: each group's standard error below sharp times its
 * value. */
static void check_sphere(const char *what, const struct mf_scene *scene,
                         const struct tstat_tiles *t, const double *group_se, double sharp)
{
    const struct mf_camera *cam = &scene->camera;
    double sum[2] = {0, 0}, var[2] = {0, 0}, worst = 0.0;
    int n[2] = {0, 0};
    double bound = tstat_bonferroni(1e-3, t->count, t->batches - 1);
    for (int y = 0; y < cam->height; y++)
        for (int x = 0; x < cam->width; x++) {
            int k = classify(cam, x, y);
            if (k == 0)
                continue;
            int g = k > 0 ? 0 : 1;
            double expect = k > 0 ? ALBEDO * ENV_L : ENV_L;
            size_t i = (size_t)y * (size_t)cam->width + (size_t)x;
            double m = t->mean[i], se = t->se[i];
            /* A pixel the estimator gets exactly (the background seen
             * directly) has no spread: it must then be exact. */
            if (se == 0.0)
                assert_true(fabs(m - expect) < 1e-5 * expect);
            else
                worst = fmax(worst, fabs(m - expect) / se);
            sum[g] += m;
            var[g] += se * se;
            n[g]++;
        }
    assert_true(n[0] > 50 && n[1] > 50);
    for (int g = 0; g < 2; g++) {
        double expect = g == 0 ? ALBEDO * ENV_L : ENV_L;
        double m = sum[g] / n[g], se = group_se ? group_se[g] : sqrt(var[g]) / n[g];
        double z = se > 0.0 ? (m - expect) / se : 0.0;
        printf("%s %s: %.5f +- %.5f over %d pixels, exact %.5f, z %.2f\n", what,
               g == 0 ? "sphere" : "background", m, se, n[g], expect, z);
        assert_true(se < sharp * expect);
        assert_true(fabs(z) < 4.0);
        assert_true(fabs(m - expect) < 1e-5 * expect || se > 0.0);
    }
    printf("%s: worst pixel |z| %.2f (bound %.2f)\n", what, worst, bound);
    assert_true(worst < bound);
}

static void sphere_runner(enum mf_algo algo, int spp)
{
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    load_sphere(32, &scene, &bvh);
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.algo = algo;
    opt.spp = spp;
    opt.seed = 5;
    struct tstat_tiles t;
    assert_int_equal(tstat_render(scene, bvh, &opt, 16, 1, &t), 0);
    /* Sharp enough to see a 1 % error at 4 standard errors. */
    check_sphere(algo == MF_ALGO_PT ? "pt" : "bdpt", scene, &t, NULL, 0.0025);
    tstat_tiles_close(&t);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

static void test_env_sphere_pt(void **state)
{
    (void)state;
    sphere_runner(MF_ALGO_PT, 16);
}

static void test_env_sphere_bdpt(void **state)
{
    (void)state;
    sphere_runner(MF_ALGO_BDPT, 8);
}

/* Independent engine runs: per pixel mean and standard error over the
 * runs, and each group's mean per run for its standard error. */
static void mlt_runs(const struct mf_scene *scene, const struct mf_bvh *bvh,
                     const struct mf_engine_options *base, int runs, struct tstat_tiles *t,
                     double *group_se)
{
    const struct mf_camera *cam = &scene->camera;
    size_t pixels = (size_t)cam->width * (size_t)cam->height;
    double *sum = calloc(pixels, sizeof(double)), *sum2 = calloc(pixels, sizeof(double));
    t->mean = calloc(pixels, sizeof(double));
    t->se = calloc(pixels, sizeof(double));
    assert_true(sum && sum2 && t->mean && t->se);
    double g1[2] = {0, 0}, g2[2] = {0, 0};
    for (int r = 0; r < runs; r++) {
        struct mf_engine_options o = *base;
        o.seed = base->seed + (uint64_t)r;
        struct mf_engine_result res;
        assert_int_equal(mf_engine_render(scene, bvh, &o, &res), 0);
        assert_int_equal(res.replay_mismatches, 0);
        assert_int_equal(res.nonfinite, 0);
        double gm[2] = {0, 0};
        int gn[2] = {0, 0};
        for (size_t p = 0; p < pixels; p++) {
            const float *c = res.image + 3 * p;
            double lum = 0.2126 * (double)c[0] + 0.7152 * (double)c[1] + 0.0722 * (double)c[2];
            assert_true(isfinite(lum));
            sum[p] += lum;
            sum2[p] += lum * lum;
            int k = classify(cam, (int)(p % (size_t)cam->width), (int)(p / (size_t)cam->width));
            if (k != 0) {
                gm[k > 0 ? 0 : 1] += lum;
                gn[k > 0 ? 0 : 1]++;
            }
        }
        for (int g = 0; g < 2; g++) {
            g1[g] += gm[g] / gn[g];
            g2[g] += (gm[g] / gn[g]) * (gm[g] / gn[g]);
        }
        mf_engine_result_close(&res);
    }
    for (size_t p = 0; p < pixels; p++) {
        double m = sum[p] / runs;
        t->mean[p] = m;
        t->se[p] = sqrt(fmax(sum2[p] / runs - m * m, 0.0) * runs / (runs - 1) / runs);
    }
    for (int g = 0; g < 2; g++) {
        double m = g1[g] / runs;
        group_se[g] = sqrt(fmax(g2[g] / runs - m * m, 0.0) * runs / (runs - 1) / runs);
    }
    t->count = (int)pixels;
    t->batches = runs;
    free(sum);
    free(sum2);
}

static void sphere_mlt(enum mf_mlt_kind kind, int chains_see_emitters)
{
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    load_sphere(32, &scene, &bvh);
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    o.kind = kind;
    /* Chains that carry the background too give most of their number to
     * it (MMLT's depth 0): more of them, so that the few on the sphere's
     * depths are not a coarse share. */
    o.mutations_per_pixel = chains_see_emitters ? 1024 : 512;
    o.seed = 300;
    o.groups = 8;
    o.chains = chains_see_emitters ? 256 : 64;
    o.threads = 2;
    o.separate_emitters = !chains_see_emitters;
    struct tstat_tiles t;
    double group_se[2];
    mlt_runs(scene, bvh, &o, 10, &t, group_se);
    char what[64];
    snprintf(what, sizeof(what), "%s%s", kind == MF_MLT_MMLT ? "mmlt" : "pssmlt",
             chains_see_emitters ? " (chains see the background)" : "");
    /* MCMC's error is mostly a scale common to all pixels of a run (b*, the
     * chains' share of each depth): a 2 % error at 4 standard errors, 4 %
     * when the chains also carry the background. */
    check_sphere(what, scene, &t, group_se, chains_see_emitters ? 0.01 : 0.005);
    tstat_tiles_close(&t);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

static void test_env_sphere_mmlt(void **state)
{
    (void)state;
    sphere_mlt(MF_MLT_MMLT, 0);
    sphere_mlt(MF_MLT_MMLT, 1);
}

static void test_env_sphere_pssmlt(void **state)
{
    (void)state;
    sphere_mlt(MF_MLT_PSSMLT, 0);
}

/* A 16 x 16 environment image: a dim sky brighter towards +z, a bright
 * patch (a low sun), a coloured band and black corners (below the horizon). */
static struct mf_envmap *test_image(void)
{
    enum { N = 16 };
    float rgb[N * N * 3];
    for (int y = 0; y < N; y++)
        for (int x = 0; x < N; x++) {
            float *p = rgb + 3 * (y * N + x);
            float u = ((float)x + 0.5f) / N, v = ((float)y + 0.5f) / N;
            float inner = fabsf(2.0f * u - 1.0f) + fabsf(2.0f * v - 1.0f) < 1.0f ? 1.0f : 0.1f;
            p[0] = 0.3f * inner + 0.2f * u;
            p[1] = 0.4f * inner;
            p[2] = 0.6f * inner + (y == 3 ? 0.8f : 0.0f);
            if (x == 11 && y == 6) {
                p[0] = 40.0f;
                p[1] = 35.0f;
                p[2] = 25.0f;
            }
            if ((x < 2 || x > 13) && (y < 2 || y > 13))
                p[0] = p[1] = p[2] = 0.0f;
        }
    struct mf_envmap *m = malloc(sizeof(*m));
    assert_non_null(m);
    assert_int_equal(mf_envmap_init(m, rgb, N), 0);
    return m;
}

/* A floor, a box and a glossy sphere under a distant light (or not) and
 * an environment image, turned so that its +z is the scene's +y. */
static void load_outdoor(int distant, struct mf_scene **scene, struct mf_bvh **bvh)
{
    const char *json =
        "{\"camera\": {\"position\": [0, 1.5, -5], \"look_at\": [0, 0.5, 0], \"fov\": 45,"
        " \"resolution\": [48, 32]},"
        " \"integrator\": {\"max_depth\": 5, \"rr_depth\": 3},"
        " \"materials\": {\"floor\": {\"type\": \"diffuse\", \"albedo\": [0.6, 0.5, 0.4]},"
        "   \"box\": {\"type\": \"diffuse\", \"albedo\": 0.7},"
        "   \"metal\": {\"type\": \"conductor\", \"roughness\": 0.3}},"
        " \"shapes\": [{\"type\": \"quad\", \"material\": \"floor\", \"vertices\":"
        "   [[-4, 0, -4], [-4, 0, 4], [4, 0, 4], [4, 0, -4]]},"
        "  {\"type\": \"box\", \"min\": [-1.6, 0, -0.5], \"max\": [-0.6, 1.2, 0.5],"
        "   \"material\": \"box\"},"
        "  {\"type\": \"sphere\", \"center\": [0.8, 0.7, 0], \"radius\": 0.7,"
        "   \"material\": \"metal\"}],"
        " \"lights\": [{\"type\": \"distant\", \"direction\": [0.4, -1, 0.5],"
        "   \"irradiance\": [2, 1.8, 1.5]}]}";
    char err[1024], text[2048];
    snprintf(text, sizeof(text), "%s", json);
    if (!distant)
        *strstr(text, ", \"lights\"") = '\0';
    if (!distant)
        strcat(text, "}");
    int rc = mf_scene_json_parse(scene, text, "outdoor", MF_SOURCE_DIR, err, sizeof(err));
    if (rc < 0)
        fail_msg("scene: %s", err);
    struct mf_frame frame = {mf_v3(1, 0, 0), mf_v3(0, 0, -1), mf_v3(0, 1, 0)};
    assert_int_equal(mf_scene_add_infinite_light(*scene, mf_rgb(1, 1, 1), &frame, test_image()), 0);
    assert_int_equal(mf_scene_finalize(*scene, err, sizeof(err)), 0);
    assert_int_equal(mf_bvh_create(bvh, *scene, MF_BVH_MEDIUM), 0);
}

/* PT and BDPT per 8 x 8 tile: Bonferroni over the tiles plus a chi-square
 * over all of them, family-wise rate 1e-3; then MMLT against the same PT. */
static void test_env_outdoor_pt_matches_bdpt(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    load_outdoor(1, &scene, &bvh);
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.spp = 16;
    opt.seed = 21;
    struct tstat_tiles pt, bd, mm;
    assert_int_equal(tstat_render(scene, bvh, &opt, 20, 8, &pt), 0);
    opt.algo = MF_ALGO_BDPT;
    opt.spp = 8;
    opt.seed = 22;
    assert_int_equal(tstat_render(scene, bvh, &opt, 20, 8, &bd), 0);
    assert_true(tstat_tiles_agree("outdoor pt vs bdpt", &pt, &bd, 1e-3));
    assert_true(pt.image_se < 0.01 * pt.image_mean && bd.image_se < 0.01 * bd.image_mean);
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    o.kind = MF_MLT_MMLT;
    o.mutations_per_pixel = 256;
    o.seed = 500;
    o.groups = 8;
    o.chains = 64;
    o.threads = 2;
    double b, b_se;
    tstat_mlt(scene, bvh, &o, 10, 8, &mm, &b, &b_se);
    assert_true(tstat_tiles_agree("outdoor mmlt vs pt", &mm, &pt, 1e-3));
    tstat_tiles_close(&pt);
    tstat_tiles_close(&bd);
    tstat_tiles_close(&mm);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

/* Each BDPT strategy alone (no MIS) against PT at depths 1 and 2 under the
 * environment image alone: s = 0 collects it on escape, s = 1 samples it,
 * the others start on the disk. Family-wise rate 1e-3 per comparison. */
static void test_env_strategies_unbiased(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    load_outdoor(0, &scene, &bvh);
    int failures = 0;
    for (int depth = 1; depth <= 2; depth++) {
        struct mf_runner_options opt;
        mf_runner_options_init(&opt);
        opt.max_depth = opt.min_depth = depth;
        opt.rr_depth = 1000;
        opt.spp = 16;
        opt.seed = 40 + (uint64_t)depth;
        struct tstat_tiles pt;
        assert_int_equal(tstat_render(scene, bvh, &opt, 16, 8, &pt), 0);
        for (int s = 0; s <= depth + 1; s++) {
            int t = depth + 2 - s;
            if (s == 1 && t == 1)
                continue;
            struct mf_runner_options b = opt;
            b.algo = MF_ALGO_BDPT;
            b.mis = MF_MIS_NONE;
            b.only_s = s;
            b.only_t = t;
            b.min_depth = 0;
            /* Escaping onto the sun's pixel by chance (s = 0) is rare: give
             * it more samples. */
            b.spp = s == 0 ? 64 : 16;
            b.seed = 9 + 31 * (uint64_t)s + 7 * (uint64_t)depth;
            struct tstat_tiles st;
            assert_int_equal(tstat_render(scene, bvh, &b, 16, 8, &st), 0);
            char what[64];
            snprintf(what, sizeof(what), "env depth %d strategy s=%d t=%d", depth, s, t);
            failures += !tstat_tiles_agree(what, &pt, &st, 1e-3);
            tstat_tiles_close(&st);
        }
        tstat_tiles_close(&pt);
    }
    assert_int_equal(failures, 0);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

/* The MIS weights of every strategy that could make a path that escaped
 * into the environment sum to one (power and balance heuristics). */
static void test_env_mis_weights_sum_to_one(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    load_outdoor(1, &scene, &bvh);
    for (int mis = MF_MIS_POWER; mis <= MF_MIS_BALANCE; mis++) {
        struct mf_bdpt_options o = {
            .max_depth = 5, .rr_depth = 1000, .mis = (enum mf_mis)mis, .only_s = -1, .only_t = -1};
        struct mf_bdpt *b;
        assert_int_equal(mf_bdpt_create(&b, &o), 0);
        struct mf_path_ctx ctx = {.scene = scene, .bvh = bvh};
        double w[16], worst = 0.0;
        int paths = 0, multi = 0;
        for (uint64_t i = 0; i < 20000; i++) {
            struct mf_independent_sampler is;
            mf_independent_sampler_init(&is, mf_rng_hash3(8, i, 0));
            float rx = 48.0f * mf_sampler_next(&is.base, MF_STREAM_CAMERA);
            float ry = 32.0f * mf_sampler_next(&is.base, MF_STREAM_CAMERA);
            int n = mf_bdpt_path_mis_weights(b, &ctx, &is.base, rx, ry, w);
            double sum = 0.0;
            int nonzero = 0;
            for (int k = 0; k < n; k++) {
                assert_true(w[k] >= 0.0 && w[k] <= 1.0 + 1e-6);
                sum += w[k];
                nonzero += w[k] > 0.0;
            }
            if (n == 0)
                continue;
            worst = fmax(worst, fabs(sum - 1.0));
            paths++;
            multi += nonzero > 1;
        }
        printf("env mis %d: %d escaped paths (%d with several strategies), worst |sum - 1| "
               "%.3g\n",
               mis, paths, multi, worst);
        assert_true(paths >= 5000 && multi >= 1000);
        assert_true(worst < 1e-5);
        mf_bdpt_destroy(b);
    }
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

/* The scene analysis: an environment is seen by the camera (the separate
 * pass is kept) and collected by escaping paths (s = 0 is kept); with a
 * distant light alone s = 0 is exactly zero, and leaving it out changes no
 * pixel of a BDPT image. */
static void test_env_plan(void **state)
{
    (void)state;
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    load_outdoor(1, &scene, &bvh);
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    struct mf_plan plan;
    mf_plan_make(scene, &o, &plan);
    assert_true(plan.separate_pass);
    assert_true(mf_plan_emitter_in_frame(scene));
    assert_true(mf_scene_has_hittable_light(scene));
    for (int i = 0; i < plan.count; i++) {
        printf("  %s: %s (%s)\n", plan.item[i].name, plan.item[i].used ? "used" : "left out",
               plan.item[i].why);
        if (strncmp(plan.item[i].name, "BDPT s = 0", 10) == 0)
            assert_true(plan.item[i].used);
    }
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);

    const char *sun_only =
        "{\"camera\": {\"position\": [0, 1.5, -5], \"look_at\": [0, 0.5, 0], \"fov\": 45,"
        " \"resolution\": [24, 16]},"
        " \"materials\": {\"m\": {\"type\": \"diffuse\", \"albedo\": 0.5}},"
        " \"shapes\": [{\"type\": \"quad\", \"material\": \"m\", \"vertices\":"
        "   [[-4, 0, -4], [-4, 0, 4], [4, 0, 4], [4, 0, -4]]},"
        "  {\"type\": \"sphere\", \"center\": [0, 0.7, 0], \"radius\": 0.7, \"material\": \"m\"}],"
        " \"lights\": [{\"type\": \"distant\", \"direction\": [0.4, -1, 0.5]}]}";
    tstat_load(sun_only, &scene, &bvh);
    assert_false(mf_scene_has_hittable_light(scene));
    assert_false(mf_plan_emitter_in_frame(scene));
    struct mf_runner_options ro;
    mf_runner_options_init(&ro);
    ro.algo = MF_ALGO_BDPT;
    ro.spp = 4;
    ro.threads = 1;
    struct mf_film a, b;
    struct mf_runner_result res;
    assert_int_equal(mf_film_init(&a, 24, 16), 0);
    assert_int_equal(mf_film_init(&b, 24, 16), 0);
    assert_int_equal(mf_runner_render(scene, bvh, &ro, &a, &res), 0);
    ro.keep_all = 1;
    assert_int_equal(mf_runner_render(scene, bvh, &ro, &b, &res), 0);
    double sum = 0.0;
    for (size_t i = 0; i < 24 * 16 * 3; i++) {
        assert_true(a.rgb[i] == b.rgb[i]);
        sum += a.rgb[i];
    }
    printf("distant light alone: BDPT image sum %g, the same with and without s = 0\n", sum);
    assert_true(sum > 0.0);
    mf_film_close(&a);
    mf_film_close(&b);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_env_sphere_pt),
        cmocka_unit_test(test_env_sphere_bdpt),
        cmocka_unit_test(test_env_sphere_mmlt),
        cmocka_unit_test(test_env_sphere_pssmlt),
        cmocka_unit_test(test_env_outdoor_pt_matches_bdpt),
        cmocka_unit_test(test_env_strategies_unbiased),
        cmocka_unit_test(test_env_mis_weights_sum_to_one),
        cmocka_unit_test(test_env_plan),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
