/* Self-intersection handling scales with the scene: the demo Cornell box
 * scaled by 1e-4 and 1e4 and translated by 1e5 renders the same image, per
 * tile and in the mean, within the estimators' noise. (A fixed ray epsilon
 * shifts the mean by tens of percent here.) */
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

static char *read_file(const char *path)
{
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    char *buf = malloc((size_t)n + 1);
    assert_int_equal(fread(buf, 1, (size_t)n, f), (size_t)n);
    buf[n] = '\0';
    fclose(f);
    return buf;
}

/* The demo scene with a top-level transform put in front of everything. */
static void render_variant(const char *transform, enum mf_algo algo, uint64_t seed,
                           struct tstat_tiles *out)
{
    char *text = read_file(MF_SOURCE_DIR "/scenes/cornell-box.json");
    size_t n = strlen(text) + strlen(transform) + 64;
    char *json = malloc(n);
    const char *brace = strchr(text, '{');
    snprintf(json, n, "{\"transform\": %s,%s", transform, brace + 1);
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    tstat_load(json, &scene, &bvh);
    assert_int_equal(mf_camera_set_resolution(&scene->camera, 32, 32), 0);
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.algo = algo;
    opt.spp = algo == MF_ALGO_PT ? 32 : 24;
    opt.seed = seed;
    assert_int_equal(tstat_render(scene, bvh, &opt, 16, 8, out), 0);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
    free(json);
    free(text);
}

static void check(enum mf_algo algo)
{
    static const char *const variants[] = {
        "{\"scale\": 1e-4}",
        "{\"scale\": 1e4}",
        "{\"translate\": [1e5, -1e5, 1e5]}",
        "[{\"scale\": 1e-4}, {\"translate\": [10, 10, -10]}]",
    };
    struct tstat_tiles base;
    render_variant("[]", algo, 1, &base);
    int failures = 0;
    for (size_t i = 0; i < sizeof(variants) / sizeof(variants[0]); i++) {
        struct tstat_tiles v;
        render_variant(variants[i], algo, 100 + i, &v);
        char what[128];
        snprintf(what, sizeof(what), "%s %s", algo == MF_ALGO_PT ? "pt" : "bdpt", variants[i]);
        /* Four comparisons per estimator at family-wise 1e-3 each. */
        failures += !tstat_tiles_agree(what, &base, &v, 1e-3);
        double z = (v.image_mean - base.image_mean) /
                   sqrt(v.image_se * v.image_se + base.image_se * base.image_se);
        failures += fabs(z) > 4.0;
        /* The means are sharp to well under 1 %: a 2 % leak would show. */
        assert_true(base.image_se < 0.005 * base.image_mean);
        tstat_tiles_close(&v);
    }
    tstat_tiles_close(&base);
    assert_int_equal(failures, 0);
}

static void test_scale_invariance_pt(void **state)
{
    (void)state;
    check(MF_ALGO_PT);
}

static void test_scale_invariance_bdpt(void **state)
{
    (void)state;
    check(MF_ALGO_BDPT);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_scale_invariance_pt),
        cmocka_unit_test(test_scale_invariance_bdpt),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
