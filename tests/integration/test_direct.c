/* engine/direct: the separate pass's per-pixel variance (direct_var, from
 * its 8 batches) against the spread of the pass's image over independent
 * passes, on the demo box: the emitters seen directly (the light's edges
 * carry the variance), and with direct light too (the walls lit, and the
 * pixels black in the pilot sampled by Russian roulette, weighted 1/q);
 * and on a wall with a window onto a constant sky (an infinite light,
 * whose edge the pilot finds, not the emitters' projection); and a
 * sphere light a third of a pixel across on a pixel corner, which the
 * pilot misses in most of the pixels it touches.
 * The variance is what the error estimate adds per pixel, so a wrong
 * scale here is a wrong estimate there. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "engine/direct.h"
#include "render/scene_json.h"
#include "tstat.h"

enum { RES = 32, PIXELS = RES * RES, PASSES = 256 };
#define MEDIAN_MIN 0.75

static double luminance(const float *c)
{
    return 0.2126 * (double)c[0] + 0.7152 * (double)c[1] + 0.0722 * (double)c[2];
}

/* The camera, 32 x 32 pixels, and a diffuse material, before the shapes. */
#define SCENE_HEAD                                                                                 \
    "{\"camera\": {\"position\": [0, 0, -5], \"look_at\": [0, 0, 0], \"fov\": 45,"                 \
    " \"resolution\": [32, 32]},"                                                                  \
    " \"materials\": {\"wall\": {\"type\": \"diffuse\", \"albedo\": 0.5}},"                        \
    " \"shapes\": ["

/* A JSON scene, finalized, and its BVH. */
static void load_json(const char *json, const char *name, struct mf_scene **scene,
                      struct mf_bvh **bvh)
{
    char err[1024];
    int rc = mf_scene_json_parse(scene, json, name, MF_SOURCE_DIR, err, sizeof(err));
    if (rc < 0)
        fail_msg("scene: %s", err);
    assert_int_equal(mf_scene_finalize(*scene, err, sizeof(err)), 0);
    assert_int_equal(mf_bvh_create(bvh, *scene, MF_BVH_MEDIUM), 0);
}

/* A wall facing the camera with a window of about 10 x 8 pixels (edges
 * off the pixel grid, so its edge pixels are partly sky) and a constant
 * environment behind it: the only light is an infinite one, which no
 * emitter's projected edge marks. */
static void load_window(struct mf_scene **scene, struct mf_bvh **bvh)
{
    const char *json =
        SCENE_HEAD "  {\"type\": \"quad\", \"material\": \"wall\", \"vertices\":"
                   "   [[-9, -9, 0], [-9, -0.57, 0], [9, -0.57, 0], [9, -9, 0]]},"
                   "  {\"type\": \"quad\", \"material\": \"wall\", \"vertices\":"
                   "   [[-9, 0.49, 0], [-9, 9, 0], [9, 9, 0], [9, 0.49, 0]]},"
                   "  {\"type\": \"quad\", \"material\": \"wall\", \"vertices\":"
                   "   [[-9, -0.57, 0], [-9, 0.49, 0], [-0.73, 0.49, 0], [-0.73, -0.57, 0]]},"
                   "  {\"type\": \"quad\", \"material\": \"wall\", \"vertices\":"
                   "   [[0.61, -0.57, 0], [0.61, 0.49, 0], [9, 0.49, 0], [9, -0.57, 0]]}],"
                   " \"lights\": [{\"type\": \"environment\", \"radiance\": [2, 2, 2]}]}";
    load_json(json, "window", scene, bvh);
}

/* A sphere light 0.3 pixels across, seen directly, over the corner where
 * four pixels meet (raster 16, 16 is the view's centre), in front of a
 * dark wall. Unmarked, a pilot of 4 samples a pixel misses it in most of
 * them, and roulette then samples those in one batch of eight.
 * Measured: reported 0.138 against a spread of 0.129 (ratio 1.072), one
 * pass's median 0.989. With the pilot alone to find it (before sphere
 * lights were marked) the passes reported 3869 against a spread of 3672,
 * one pass's median was 0, and the bound check failed. */
static void load_tiny_sphere(struct mf_scene **scene, struct mf_bvh **bvh)
{
    const char *json = SCENE_HEAD
        "  {\"type\": \"quad\", \"material\": \"wall\", \"vertices\":"
        "   [[-9, -9, 2], [-9, 9, 2], [9, 9, 2], [9, -9, 2]]},"
        "  {\"type\": \"sphere\", \"material\": \"wall\", \"center\": [0.006, -0.004, 0],"
        "   \"radius\": 0.02, \"emission\": [300, 300, 300]}]}";
    load_json(json, "tiny", scene, bvh);
}

static int cmp_double(const void *x, const void *y)
{
    double a = *(const double *)x, b = *(const double *)y;
    return (a > b) - (a < b);
}

/* One pass with job seed `seed`: each pixel's luminance into lum and its
 * variance (direct_var) into var. */
static void one_pass(const struct mf_scene *scene, const struct mf_bvh *bvh,
                     const struct mf_engine_options *base, uint64_t seed, double *lum, double *var)
{
    struct mf_engine_options o = *base;
    o.seed = seed;
    struct mf_engine_prep p;
    memset(&p, 0, sizeof(p));
    p.width = p.height = RES;
    p.direct = calloc(3 * PIXELS, sizeof(float));
    p.direct_var = calloc(PIXELS, sizeof(float));
    assert_true(p.direct && p.direct_var);
    assert_int_equal(mf_direct_pass(scene, bvh, &o, 2, &p), 0);
    for (int i = 0; i < PIXELS; i++) {
        lum[i] = luminance(p.direct + 3 * i);
        var[i] = (double)p.direct_var[i];
    }
    free(p.direct);
    free(p.direct_var);
}

/* Over PASSES independent passes: the image's summed variance as the
 * passes report it (the mean of their sums, A) against the summed
 * variance of their images around the mean image (B, the passes' sample
 * variance per pixel). Each sum over pixels is a per-pass statistic, so
 * both get a standard error from their spread over the passes; they must
 * agree within 4 of the combined one, and that bound must be tighter than
 * 25 % of B, so that a variance off by the 8 batches (or by 7/8, the
 * sample variance's divisor) fails. Measured: ratios 1.026, 0.997 and
 * 0.988 (the window), bounds 12 %, 9 % and 20 % of B.
 *
 * A variance right on average can still be wrong in almost every pass:
 * one that is mostly 0 and once huge (a window's edge pixel left to
 * roulette, its rare sky hit weighted 1 / q). So one pass's reported sum
 * over B must also have a median above MEDIAN_MIN. Measured: 1.006, 0.952
 * and 1.084 (standard error from the order statistics about 0.02); before
 * the window's edge was marked the window read 0.529 (and the bound was
 * 36 % of B, its variance 200 times today's), so both checks failed. */
enum scene_kind { DEMO, WINDOW, TINY_SPHERE };

static void check_variance(const struct mf_engine_options *o, const char *what,
                           enum scene_kind kind)
{
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    if (kind == WINDOW)
        load_window(&scene, &bvh);
    else if (kind == TINY_SPHERE)
        load_tiny_sphere(&scene, &bvh);
    else
        tstat_load_demo(&scene, &bvh, RES);
    double *lum = malloc(PASSES * PIXELS * sizeof(double)), var[PIXELS], mean[PIXELS] = {0};
    double a[PASSES] = {0}, d[PASSES] = {0};
    assert_non_null(lum);
    for (int k = 0; k < PASSES; k++) {
        one_pass(scene, bvh, o, 1 + (uint64_t)k, lum + (size_t)k * PIXELS, var);
        for (int i = 0; i < PIXELS; i++) {
            a[k] += var[i];
            mean[i] += lum[(size_t)k * PIXELS + i] / PASSES;
        }
    }
    for (int k = 0; k < PASSES; k++)
        for (int i = 0; i < PIXELS; i++) {
            double e = lum[(size_t)k * PIXELS + i] - mean[i];
            d[k] += e * e * PASSES / (PASSES - 1.0); /* mean over k: sum of variances */
        }
    double ma = 0, mb = 0, sa = 0, sb = 0;
    for (int k = 0; k < PASSES; k++) {
        ma += a[k] / PASSES;
        mb += d[k] / PASSES;
    }
    for (int k = 0; k < PASSES; k++) {
        sa += (a[k] - ma) * (a[k] - ma) / (PASSES - 1.0);
        sb += (d[k] - mb) * (d[k] - mb) / (PASSES - 1.0);
    }
    double se = sqrt((sa + sb) / PASSES);
    qsort(a, PASSES, sizeof(double), cmp_double);
    double median = 0.5 * (a[PASSES / 2 - 1] + a[PASSES / 2]) / mb;
    /* The order statistics 1.96 sqrt(n) / 2 either side of the median
     * bound its 95 % interval. */
    int h = (int)ceil(0.98 * sqrt((double)PASSES));
    double se_median = (a[PASSES / 2 + h] - a[PASSES / 2 - h]) / (2.0 * 1.96) / mb;
    printf("%s: reported variance %.4g, spread over %d passes %.4g (ratio %.3f, bound +-%.3g; "
           "one pass's median %.3f +- %.3f, 5th percentile %.3f)\n",
           what, ma, PASSES, mb, ma / mb, 4.0 * se, median, se_median, a[PASSES / 20] / mb);
    assert_true(mb > 0.0);
    assert_true(fabs(ma - mb) <= 4.0 * se);
    assert_true(4.0 * se < 0.25 * mb);
    assert_true(median > MEDIAN_MIN);
    free(lum);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

static void test_direct_variance_matches_the_spread_of_emitters(void **state)
{
    (void)state;
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    check_variance(&o, "emitters seen directly", DEMO);
}

static void test_direct_variance_matches_the_spread_with_direct_light(void **state)
{
    (void)state;
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    o.separate_direct = 1;
    check_variance(&o, "with direct light", DEMO);
}

static void test_direct_variance_matches_the_spread_of_a_sky_window(void **state)
{
    (void)state;
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    check_variance(&o, "sky through a window", WINDOW);
}

static void test_direct_variance_matches_the_spread_of_a_tiny_sphere_light(void **state)
{
    (void)state;
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    check_variance(&o, "a sphere light smaller than a pixel", TINY_SPHERE);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_direct_variance_matches_the_spread_of_emitters),
        cmocka_unit_test(test_direct_variance_matches_the_spread_with_direct_light),
        cmocka_unit_test(test_direct_variance_matches_the_spread_of_a_sky_window),
        cmocka_unit_test(test_direct_variance_matches_the_spread_of_a_tiny_sphere_light),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
