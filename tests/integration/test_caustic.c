/* The caustic pass (render/caustic.h) against an answer computed here,
 * independently of the renderer's light transport: a diffuse floor
 * (albedo RHO) at y = 0 under a flat water surface (a single smooth
 * dielectric quad, n = 1.33, at y = H_WATER), lit from above by a point or
 * area light at y = H_LIGHT and seen through the water.
 *
 * With paths of depth 2 and 3 only (camera - water - floor - water -
 * light), every pixel sees the floor through the water, and the floor is
 * lit only through it: the whole image is specular-diffuse-specular. Its
 * pixel value is
 *
 *     T(camera ray) / n^2 * RHO / pi * E(x)
 *
 * (1 / n^2: radiance leaving water for air, the renderer's convention for
 * camera paths), with E(x) the floor's irradiance, found by 1-D root
 * finding of the refracted ray from each light point to x (Snell), with
 * Fresnel transmittance and the flux-tube area ratio of a point source
 * seen through a flat interface, integrated over the light's area.
 *
 * Checks: PT and BDPT without the pass give the point-lit image no light
 * at all; the pass agrees with the answer within z * SE (from its groups,
 * Student-t, false-alarm rate 1e-3 per comparison) plus its own bias bound;
 * with a light large enough for PT, PT agrees with the answer and with the
 * pass; PT and BDPT with the pass on leave the whole image to it; and the
 * engine turns the pass on by itself and adds its image once. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "render/caustic.h"
#include "render/film.h"
#include "tstat.h"
#include "water.h"

#define RES 32
#define GROUPS 8

static void water_scene(double half, double le, struct mf_scene **scene, struct mf_bvh **bvh)
{
    char json[4096];
    water_scene_json(half, le, RES, json, sizeof(json));
    tstat_load(json, scene, bvh);
}

static double reference_mean(const struct mf_scene *s, double half, double le)
{
    return water_reference_mean(&s->camera, half, le);
}

struct estimate {
    double mean, se, bias; /* image mean luminance, its SE, a bound on its bias */
};

static void caustic_pass_depths(const struct mf_scene *s, const struct mf_bvh *bvh, int min_depth,
                                int max_depth, int iterations, uint64_t photons,
                                struct estimate *out)
{
    struct mf_caustic_options opt;
    mf_caustic_options_init(&opt);
    opt.max_depth = max_depth;
    opt.min_depth = min_depth;
    opt.groups = GROUPS;
    opt.iterations = iterations;
    opt.photons = photons;
    opt.seed = 17;
    opt.threads = 2;
    size_t pixels = RES * RES;
    float *image = malloc(pixels * 3 * sizeof(float));
    float *groups = malloc(GROUPS * pixels * 3 * sizeof(float));
    float *bias = malloc(pixels * sizeof(float));
    assert_non_null(image);
    assert_non_null(groups);
    assert_non_null(bias);
    struct mf_caustic_result res;
    assert_int_equal(mf_caustic_render(s, bvh, &opt, NULL, image, groups, bias, &res), 0);
    assert_int_equal(res.iterations, iterations);
    assert_true(res.stored > 0);
    assert_int_equal(res.nonfinite, 0);
    double gm[GROUPS], m = 0.0, v = 0.0, b = 0.0;
    for (int g = 0; g < GROUPS; g++) {
        gm[g] = 0.0;
        for (size_t p = 0; p < pixels; p++) {
            const float *c = groups + ((size_t)g * pixels + p) * 3;
            gm[g] += (0.2126 * (double)c[0] + 0.7152 * (double)c[1] + 0.0722 * (double)c[2]) /
                     (double)pixels;
        }
        m += gm[g] / GROUPS;
    }
    for (int g = 0; g < GROUPS; g++)
        v += (gm[g] - m) * (gm[g] - m);
    for (size_t p = 0; p < pixels; p++)
        b += (double)bias[p] / (double)pixels;
    out->mean = m;
    out->se = sqrt(v / (GROUPS * (GROUPS - 1.0)));
    out->bias = b;
    printf("caustic pass: %d iterations x %d groups, r %.4f -> %.4f, %.2f s: mean %.6f +- %.6f,"
           " bias bound %.6f (reported: mean %.6f +- %.6f, noise relMSE %.2e, bias relMSE %.2e)\n",
           res.iterations, GROUPS, res.radius0, res.radius_last, res.seconds, m, out->se, b,
           res.mean, res.mean_se, res.noise_relmse, res.bias_relmse);
    assert_true(fabs(res.mean - m) <= 1e-6 * fabs(m) + 1e-12);
    free(image);
    free(groups);
    free(bias);
}

static void caustic_pass(const struct mf_scene *s, const struct mf_bvh *bvh, int iterations,
                         uint64_t photons, struct estimate *out)
{
    caustic_pass_depths(s, bvh, 2, 3, iterations, photons, out);
}

/* PT or BDPT over `batches` independent images: the image mean and SE. */
static void runner_mean(const struct mf_scene *s, const struct mf_bvh *bvh, enum mf_algo algo,
                        int spp, int batches, int caustic, struct estimate *out)
{
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.algo = algo;
    opt.spp = spp;
    opt.seed = 5;
    opt.threads = 2;
    opt.min_depth = 2;
    opt.caustic_pass = caustic;
    struct tstat_tiles t;
    assert_int_equal(tstat_render(s, bvh, &opt, batches, 16, &t), 0);
    out->mean = t.image_mean;
    out->se = t.image_se;
    out->bias = 0.0;
    tstat_tiles_close(&t);
}

static double critical(void)
{
    return tstat_bonferroni(1e-3, 1, GROUPS - 1);
}

/* The pass agrees with the answer: |error| <= z SE + bias bound, and the
 * test could see a 10 % error. */
static void check_against(const char *what, const struct estimate *e, double exact)
{
    double z = critical(), allowed = z * e->se + e->bias;
    printf("%s: %.6f, exact %.6f, ratio %.4f, allowed +- %.6f (z %.2f x se %.6f + bias %.6f)\n",
           what, e->mean, exact, e->mean / exact, allowed, z, e->se, e->bias);
    assert_true(allowed < 0.1 * exact);
    assert_true(fabs(e->mean - exact) <= allowed);
}

static void test_caustic_point_light_under_water(void **state)
{
    (void)state;
    struct mf_scene *s;
    struct mf_bvh *bvh;
    water_scene(0.0, 20.0, &s, &bvh);
    double exact = reference_mean(s, 0.0, 20.0);
    struct estimate pt, bdpt, pm;
    runner_mean(s, bvh, MF_ALGO_PT, 4, 4, 0, &pt);
    runner_mean(s, bvh, MF_ALGO_BDPT, 4, 4, 0, &bdpt);
    printf("point light: exact %.6f, PT %.6f, BDPT %.6f\n", exact, pt.mean, bdpt.mean);
    /* No strategy samples these paths: both miss all of it. */
    assert_true(exact > 0.01);
    assert_true(pt.mean < 0.01 * exact);
    assert_true(bdpt.mean < 0.01 * exact);
    caustic_pass(s, bvh, 16, 10000, &pm);
    check_against("point light, caustic pass", &pm, exact);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

static void test_caustic_large_light_agrees_with_pt(void **state)
{
    (void)state;
    struct mf_scene *s;
    struct mf_bvh *bvh;
    water_scene(1.0, 2.0, &s, &bvh);
    double exact = reference_mean(s, 1.0, 2.0);
    struct estimate pt, pm, left;
    runner_mean(s, bvh, MF_ALGO_PT, 64, 8, 0, &pt);
    double z = tstat_bonferroni(1e-3, 1, 7);
    printf("large light: exact %.6f, PT %.6f +- %.6f (ratio %.4f)\n", exact, pt.mean, pt.se,
           pt.mean / exact);
    assert_true(z * pt.se < 0.05 * exact);
    assert_true(fabs(pt.mean - exact) <= z * pt.se);
    caustic_pass(s, bvh, 16, 10000, &pm);
    check_against("large light, caustic pass", &pm, exact);
    double d = pm.mean - pt.mean, sd = sqrt(pm.se * pm.se + pt.se * pt.se);
    printf("pass - PT: %.6f, allowed %.6f\n", d, z * sd + pm.bias);
    assert_true(fabs(d) <= z * sd + pm.bias);
    /* With the pass on, every path here is the pass's: PT and BDPT leave
     * them all out (one rule, in every strategy). */
    runner_mean(s, bvh, MF_ALGO_PT, 4, 2, 1, &left);
    assert_true(left.mean == 0.0);
    runner_mean(s, bvh, MF_ALGO_BDPT, 4, 2, 1, &left);
    assert_true(left.mean == 0.0);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

/* The partition on a scene where both parts are large: a diffuse wall
 * stands in the water behind the floor, lit directly above the water line
 * and through it below, seen directly and reflected in the water; paths
 * up to depth 4, all depths counted. PT alone against PT with the pass on
 * plus the pass, over the whole image: the two must agree within z times
 * their combined SE plus the pass's bias bound (Student-t with 7 degrees
 * of freedom, false-alarm rate 1e-3), and both parts must be a sizable
 * share of the image (so that a part counted twice or dropped would show). */
static void test_caustic_partition_with_a_wall(void **state)
{
    (void)state;
    const char *json =
        "{\"camera\": {\"position\": [0, 2.4, -2.6], \"look_at\": [0, 0.3, 0],"
        " \"fov\": 50, \"resolution\": [32, 32]},"
        " \"integrator\": {\"max_depth\": 4, \"rr_depth\": 64},"
        " \"materials\": {\"sand\": {\"type\": \"diffuse\", \"albedo\": 0.6},"
        "  \"wall\": {\"type\": \"diffuse\", \"albedo\": 0.5},"
        "  \"water\": {\"type\": \"dielectric\", \"ior\": 1.33},"
        "  \"black\": {\"type\": \"diffuse\", \"albedo\": 0}},"
        " \"shapes\": ["
        "  {\"type\": \"quad\", \"material\": \"sand\","
        "   \"vertices\": [[-4, 0, -4], [-4, 0, 4], [4, 0, 4], [4, 0, -4]]},"
        "  {\"type\": \"quad\", \"material\": \"wall\","
        "   \"vertices\": [[-4, 0, 1.5], [4, 0, 1.5], [4, 2.5, 1.5], [-4, 2.5, 1.5]]},"
        "  {\"type\": \"quad\", \"material\": \"water\","
        "   \"vertices\": [[-4, 0.5, -4], [-4, 0.5, 4], [4, 0.5, 4], [4, 0.5, -4]]},"
        "  {\"type\": \"quad\", \"material\": \"black\", \"emission\": [3, 3, 3],"
        "   \"vertices\": [[-1, 3, -1], [1, 3, -1], [1, 3, 1], [-1, 3, 1]]}]}";
    struct mf_scene *s;
    struct mf_bvh *bvh;
    tstat_load(json, &s, &bvh);
    struct estimate all, rest, pm;
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.spp = 32;
    opt.seed = 9;
    opt.threads = 2;
    struct tstat_tiles t;
    assert_int_equal(tstat_render(s, bvh, &opt, 8, 16, &t), 0);
    all = (struct estimate){t.image_mean, t.image_se, 0.0};
    tstat_tiles_close(&t);
    opt.caustic_pass = 1;
    opt.seed = 10;
    assert_int_equal(tstat_render(s, bvh, &opt, 8, 16, &t), 0);
    rest = (struct estimate){t.image_mean, t.image_se, 0.0};
    tstat_tiles_close(&t);
    caustic_pass_depths(s, bvh, 0, 4, 12, 10000, &pm);
    double z = critical(), sum = rest.mean + pm.mean;
    double se = sqrt(all.se * all.se + rest.se * rest.se + pm.se * pm.se);
    printf("partition: PT %.6f +- %.6f; PT without class C %.6f +- %.6f + pass %.6f +- %.6f"
           " (bias bound %.6f) = %.6f; allowed %.6f\n",
           all.mean, all.se, rest.mean, rest.se, pm.mean, pm.se, pm.bias, sum, z * se + pm.bias);
    assert_true(rest.mean > 0.2 * all.mean && pm.mean > 0.2 * all.mean);
    assert_true(z * se + pm.bias < 0.1 * all.mean);
    assert_true(fabs(all.mean - sum) <= z * se + pm.bias);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

static int plan_has(const struct mf_plan *p, const char *name, int used)
{
    for (int i = 0; i < p->count; i++)
        if (strcmp(p->item[i].name, name) == 0 && p->item[i].used == used)
            return 1;
    return 0;
}

/* The engine's options for the water scene's MMLT jobs. */
static void engine_options(struct mf_engine_options *opt)
{
    mf_engine_options_init(opt);
    opt->kind = MF_MLT_MMLT;
    opt->groups = 4;
    opt->threads = 2;
    opt->seed = 3;
}

/* The engine (MMLT) on the point-lit scene: with the default (auto) the
 * scene analysis turns the pass on, the plan names it, and the image has
 * the light (within 5 %: the pass's accuracy is checked above; this checks
 * that its image is added once); turned off, the plan says the light is
 * missing and the image has none. */
static void test_caustic_engine_auto_and_off(void **state)
{
    (void)state;
    struct mf_scene *s;
    struct mf_bvh *bvh;
    water_scene(0.0, 20.0, &s, &bvh);
    double exact = reference_mean(s, 0.0, 20.0);
    struct mf_engine_options opt;
    engine_options(&opt);
    opt.mutations_per_pixel = 2;
    struct mf_engine_result r;
    assert_int_equal(mf_engine_render(s, bvh, &opt, &r), 0);
    printf("engine, auto: caustic pass %d, image mean %.6f +- %.6f, exact %.6f, rel. error %.3f\n",
           r.caustic_on, r.image_mean, r.image_mean_se, exact, r.rel_error);
    assert_true(r.caustic_on);
    assert_true(plan_has(&r.plan, "caustic pass", 1));
    assert_false(plan_has(&r.plan, "specular-diffuse-specular light", 0));
    assert_true(fabs(r.image_mean - exact) < 0.05 * exact);
    assert_true(r.rel_error > 0.0);
    mf_engine_result_close(&r);
    opt.caustics = MF_CAUSTICS_OFF;
    assert_int_equal(mf_engine_render(s, bvh, &opt, &r), 0);
    printf("engine, off: image mean %.6f\n", r.image_mean);
    assert_false(r.caustic_on);
    assert_true(plan_has(&r.plan, "caustic pass", 0));
    assert_true(plan_has(&r.plan, "specular-diffuse-specular light", 0));
    assert_true(r.image_mean < 0.01 * exact);
    mf_engine_result_close(&r);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

/* The pass sized by a time budget: the measured round did real work (a
 * sub-frame of camera rays and all of a group's photons on each thread),
 * the plan says how the pass was sized, its photons obey the plan's rule
 * (engine/plan.h: test_plan checks the rule itself) and the pass did at
 * least one round. Nothing here depends on how long anything took. */
static void test_caustic_engine_sized_by_a_measured_round(void **state)
{
    (void)state;
    struct mf_scene *s;
    struct mf_bvh *bvh;
    water_scene(0.0, 20.0, &s, &bvh);
    struct mf_caustic_options co;
    mf_caustic_options_init(&co);
    co.max_depth = 3;
    co.threads = 2;
    co.photons = 10000;
    struct mf_caustic_cost cost;
    assert_int_equal(mf_caustic_measure(s, bvh, &co, &cost), 0);
    printf("measured: %llu rays, %llu photons, %.3f s CPU at %.2f of a core: camera %.4f s, "
           "%.3g s per photon, first round %.4f s more\n",
           (unsigned long long)cost.rays, (unsigned long long)cost.photons, cost.cpu, cost.share,
           cost.camera, cost.photon, cost.setup);
    assert_int_equal(cost.threads, 2);
    assert_int_equal(cost.groups, 8);
    assert_true(cost.rays >= 2 * RES * RES);     /* the whole 32 x 32 frame, per thread */
    assert_true(cost.photons % co.photons == 0); /* whole sub-rounds */
    assert_true(cost.camera > 0.0 && cost.photon > 0.0 && cost.cpu > 0.0);
    assert_true(cost.share > 0.0 && cost.share <= 1.0);

    struct mf_engine_options opt;
    engine_options(&opt);
    opt.time_budget = 2.0;
    struct mf_engine_result r;
    assert_int_equal(mf_engine_render(s, bvh, &opt, &r), 0);
    const struct mf_caustic_result *c = &r.caustic;
    uint64_t photons = c->photons / ((uint64_t)c->iterations * 8);
    printf("engine, 2 s: %d iterations of %llu photons (plan: %d rounds of %.3f s in %.3f s; "
           "done: %.3f s each)\n",
           c->iterations, (unsigned long long)photons, c->planned_iterations,
           c->planned_round_seconds, c->planned_seconds, c->round_seconds);
    assert_true(r.caustic_on);
    assert_true(plan_has(&r.plan, "caustic pass", 1));
    assert_true(plan_has(&r.plan, "caustic pass size", 1));
    assert_true(c->iterations >= 1);
    assert_true(photons >= 1000 && photons <= mf_caustic_photons_for(RES * RES));
    assert_true(c->planned_iterations >= 1 && c->planned_round_seconds > 0.0);
    assert_true(c->planned_seconds > 0.0 && c->planned_seconds <= opt.time_budget);
    assert_true(c->round_seconds > 0.0 && c->round_cpu_seconds > 0.0);
    mf_engine_result_close(&r);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_caustic_point_light_under_water),
        cmocka_unit_test(test_caustic_large_light_agrees_with_pt),
        cmocka_unit_test(test_caustic_partition_with_a_wall),
        cmocka_unit_test(test_caustic_engine_auto_and_off),
        cmocka_unit_test(test_caustic_engine_sized_by_a_measured_round),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
