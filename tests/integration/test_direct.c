/* engine/direct: the separate pass's per-pixel variance (direct_var, from
 * its 8 batches) against the spread of the pass's image over independent
 * passes, on the demo box: the emitters seen directly (the light's edges
 * carry the variance), and with direct light too (the walls lit, and the
 * pixels black in the pilot sampled by Russian roulette, weighted 1/q).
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
#include "tstat.h"

enum { RES = 32, PIXELS = RES * RES, PASSES = 256 };

static double luminance(const float *c)
{
    return 0.2126 * (double)c[0] + 0.7152 * (double)c[1] + 0.0722 * (double)c[2];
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
 * sample variance's divisor) fails. Measured: ratios 1.026 and 0.997,
 * bounds 12 % and 9 % of B. */
static void check_variance(const struct mf_engine_options *o, const char *what)
{
    struct mf_scene *scene;
    struct mf_bvh *bvh;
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
    printf("%s: reported variance %.4g, spread over %d passes %.4g (ratio %.3f, bound +-%.3g)\n",
           what, ma, PASSES, mb, ma / mb, 4.0 * se);
    assert_true(mb > 0.0);
    assert_true(fabs(ma - mb) <= 4.0 * se);
    assert_true(4.0 * se < 0.25 * mb);
    free(lum);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

static void test_direct_variance_matches_the_spread_of_emitters(void **state)
{
    (void)state;
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    check_variance(&o, "emitters seen directly");
}

static void test_direct_variance_matches_the_spread_with_direct_light(void **state)
{
    (void)state;
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    o.separate_direct = 1;
    check_variance(&o, "with direct light");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_direct_variance_matches_the_spread_of_emitters),
        cmocka_unit_test(test_direct_variance_matches_the_spread_with_direct_light),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
