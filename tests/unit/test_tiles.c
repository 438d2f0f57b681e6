/* The per-tile agreement test: Student-t tails against tabulated values,
 * and the verdict's false-alarm rate on simulated renders that agree in
 * expectation, with one side's errors estimated from few batches and far
 * larger than the other's (MMLT's few jobs against PT's batches). */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>

#include <cmocka.h>

#include "base/rng.h"
#include "stats/tiles.h"

static void test_tiles_t_tail_matches_tables(void **state)
{
    (void)state;
    /* Two-sided 5 % and 0.1 % points of t with 1, 4 and 11 degrees of
     * freedom, and the normal's. */
    static const double cases[][3] = {{12.706, 1, 0.05},  {2.776, 4, 0.05},
                                      {8.610, 4, 0.001},  {2.201, 11, 0.05},
                                      {4.437, 11, 0.001}, {1.960, INFINITY, 0.05}};
    for (size_t i = 0; i < sizeof(cases) / sizeof(cases[0]); i++) {
        double p = mf_tiles_t_tail(cases[i][0], cases[i][1]);
        printf("t %.3f, dof %g: tail %.5f (table %.3f)\n", cases[i][0], cases[i][1], p,
               cases[i][2]);
        assert_true(fabs(p / cases[i][2] - 1.0) < 2e-3);
    }
    assert_true(fabs(mf_tiles_t_tail(0.0, 4.0) - 1.0) < 1e-12);
    assert_true(fabs(mf_tiles_t_tail(-2.776, 4.0) - 0.05) < 1e-4);
    /* Far in the tail with 4 degrees of freedom: 6 / t^4 (1 + O(1/t^2)). */
    double p = mf_tiles_t_tail(1000.0, 4.0);
    assert_true(fabs(p / 6e-12 - 1.0) < 1e-3);
}

static double gauss(struct mf_rng *r)
{
    double u = mf_rng_next_double(r), v = mf_rng_next_double(r);
    return sqrt(-2.0 * log(1.0 - u)) * cos(2.0 * M_PI * v);
}

/* One simulated summary: `batches` batch means per tile, each normal about
 * 1 with standard deviation sd. */
static void simulate(struct mf_tiles *t, int batches, double sd, struct mf_rng *r)
{
    for (int i = 0; i < t->count; i++) {
        double s = 0.0, s2 = 0.0;
        for (int b = 0; b < batches; b++) {
            double x = 1.0 + sd * gauss(r);
            s += x;
            s2 += x * x;
        }
        t->mean[i] = s / batches;
        t->se[i] = sqrt((s2 / batches - t->mean[i] * t->mean[i]) / (batches - 1));
    }
    t->batches = batches;
}

/* 8 batches against 5 with ten times the spread, at a 5 % rate so that the
 * rate is measurable: each part of the verdict raises a false alarm about
 * 5 % of the time or less. (Taking the t's as having the pooled 7 + 4
 * degrees of freedom, with a chi-square bound on the sum of t^2 scaled by
 * its mean, gave 72 % and 53 % here, and 44 % at a rate of 1e-3.) */
static void test_tiles_false_alarms_with_few_batches(void **state)
{
    (void)state;
    enum { TRIALS = 4000, TILES = 84 };
    double mean_a[TILES], se_a[TILES], mean_b[TILES], se_b[TILES];
    struct mf_tiles a = {.count = TILES, .mean = mean_a, .se = se_a};
    struct mf_tiles b = {.count = TILES, .mean = mean_b, .se = se_b};
    struct mf_rng r;
    mf_rng_seed(&r, 20261215, 1);
    int chi2_alarms = 0, max_alarms = 0;
    for (int trial = 0; trial < TRIALS; trial++) {
        simulate(&a, 8, 0.01, &r);
        simulate(&b, 5, 0.1, &r);
        struct mf_tiles_verdict v;
        mf_tiles_compare(&a, &b, 0.05, &v);
        assert_int_equal(v.used, TILES);
        chi2_alarms += v.chi2 >= v.chi2_bound;
        max_alarms += fabs(v.worst_z) >= v.bound;
    }
    double chi2_rate = (double)chi2_alarms / TRIALS, max_rate = (double)max_alarms / TRIALS;
    printf("false alarms at 5 %%: chi-square %.4f, worst tile %.4f\n", chi2_rate, max_rate);
    /* Binomial sd at 5 % over 4000 trials is 0.34 %; Welch's approximation
     * and Bonferroni's are slightly conservative. */
    assert_true(chi2_rate > 0.025 && chi2_rate < 0.075);
    assert_true(max_rate > 0.02 && max_rate < 0.065);
}

/* A shift of 8 combined standard errors in one tile is found. */
static void test_tiles_finds_one_biased_tile(void **state)
{
    (void)state;
    enum { TILES = 84 };
    double mean_a[TILES], se_a[TILES], mean_b[TILES], se_b[TILES];
    struct mf_tiles a = {.count = TILES, .mean = mean_a, .se = se_a};
    struct mf_tiles b = {.count = TILES, .mean = mean_b, .se = se_b};
    for (int i = 0; i < TILES; i++) {
        mean_a[i] = mean_b[i] = 1.0;
        se_a[i] = 0.001;
        se_b[i] = 0.01;
    }
    a.batches = 16;
    b.batches = 16;
    mean_b[17] = 1.0 + 8.0 * hypot(0.001, 0.01);
    struct mf_tiles_verdict v;
    mf_tiles_compare(&a, &b, 1e-3, &v);
    assert_false(v.agree);
    assert_int_equal(v.worst_tile, 17);
    assert_true(v.worst_z < -v.bound);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_tiles_t_tail_matches_tables),
        cmocka_unit_test(test_tiles_false_alarms_with_few_batches),
        cmocka_unit_test(test_tiles_finds_one_biased_tile),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
