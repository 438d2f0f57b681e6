/* engine/stop: each reason a job stops for, which one wins when two hold
 * at one check, the segment cap a mutation budget allows (clamped, never
 * an out-of-range conversion), and the error of small group films worked
 * out by hand, with the caustic pass's error, the separate pass's
 * per-pixel variance (by hand, and against the true error of a synthetic
 * pass of 8 batches) and without chains. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>
#include <math.h>

#include "base/rng.h"
#include "engine/direct.h"
#include "engine/report.h"
#include "engine/stop.h"

/* Options with no budget set: mf_stop_check never holds for them. */
static struct mf_engine_options no_budget(void)
{
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    o.mutations_per_pixel = 0;
    o.time_budget = 0;
    o.target_rel_error = 0;
    return o;
}

/* 100 pixels, 2 s, 50 mutations, no estimate: no budget is near. */
static struct mf_stop_state early(void)
{
    struct mf_stop_state s = {2.0, 50, 100, 0, 0.0, 0.0};
    return s;
}

/* |got - want| <= tol, in double; names both on failure. */
static void assert_near(double got, double want, double tol)
{
    if (!(fabs(got - want) <= tol))
        fail_msg("%.17g is not within %g of %.17g", got, tol, want);
}

/* Sentinel for "*why was left alone". */
#define UNTOUCHED ((enum mf_engine_stop)99)

static void test_stop_mutation_budget(void **state)
{
    (void)state;
    struct mf_engine_options o = no_budget();
    o.mutations_per_pixel = 10; /* 1000 mutations over 100 pixels */
    struct mf_stop_state s = early();
    enum mf_engine_stop why = UNTOUCHED;
    s.mutations = 999;
    assert_int_equal(mf_stop_check(&o, &s, &why), 0);
    assert_int_equal(why, UNTOUCHED);
    s.mutations = 1000;
    assert_int_equal(mf_stop_check(&o, &s, &why), 1);
    assert_int_equal(why, MF_STOP_MUTATIONS);
}

static void test_stop_target_error_needs_rhat_and_an_estimate(void **state)
{
    (void)state;
    struct mf_engine_options o = no_budget();
    o.target_rel_error = 0.05;
    o.rhat_max = 1.01;
    struct mf_stop_state s = early();
    s.rel_error = 0.04;
    s.max_rhat = 1.005;
    enum mf_engine_stop why = UNTOUCHED;
    /* Without a diagnosis the numbers do not count. */
    assert_int_equal(mf_stop_check(&o, &s, &why), 0);
    s.estimate_valid = 1;
    assert_int_equal(mf_stop_check(&o, &s, &why), 1);
    assert_int_equal(why, MF_STOP_CONVERGED);
    /* Small enough an error, but chains that have not mixed. */
    why = UNTOUCHED;
    s.max_rhat = 1.02;
    assert_int_equal(mf_stop_check(&o, &s, &why), 0);
    assert_int_equal(why, UNTOUCHED);
    /* Mixed chains, an error above the target. */
    s.max_rhat = 1.005;
    s.rel_error = 0.06;
    assert_int_equal(mf_stop_check(&o, &s, &why), 0);
    /* The bounds themselves are met. */
    s.rel_error = 0.05;
    s.max_rhat = 1.01;
    assert_int_equal(mf_stop_check(&o, &s, &why), 1);
    assert_int_equal(why, MF_STOP_CONVERGED);
}

/* A prep for a width x height image with b* and se(b*), no separate
 * pass and no caustic pass. */
static struct mf_engine_prep prep_for(int width, int height, double b, double b_se)
{
    struct mf_engine_prep p;
    memset(&p, 0, sizeof(p));
    p.width = width;
    p.height = height;
    p.pool.b = b;
    p.pool.se = b_se;
    return p;
}

/* The caustic pass's error (its noise plus its bias bound squared) joins
 * the chains' in quadrature inside mf_stop_measure: two groups that agree
 * exactly (no spread) with se(b*) / b* = 0.03 and a pass at 0.04 make
 * 0.05, which a target of 0.045 does not accept and 0.05 does. A pass that
 * did not run counts nothing, whatever its field holds. */
static void test_stop_target_waits_for_the_pass_error(void **state)
{
    (void)state;
    const double g[3] = {5, 5, 5};
    const double *films[2] = {g, g};
    const uint64_t mutations[2] = {1, 1};
    struct mf_engine_prep p = prep_for(1, 1, 1.0, 0.03);
    p.caustic_relmse = 0.04 * 0.04;
    float image[3];
    struct mf_stop_error e;
    mf_stop_measure(films, mutations, 2, &p, image, NULL, 1, &e);
    assert_true(fabs(e.rel_error - 0.03) < 1e-12);
    assert_true(e.pass_relmse == 0.0);
    p.caustic_on = 1;
    mf_stop_measure(films, mutations, 2, &p, image, NULL, 1, &e);
    assert_true(fabs(e.rel_error - 0.05) < 1e-12);
    assert_true(e.pass_relmse == 0.04 * 0.04);
    struct mf_engine_options o = no_budget();
    o.target_rel_error = 0.045;
    struct mf_stop_state s = early();
    s.estimate_valid = 1;
    s.max_rhat = 1.0;
    s.rel_error = e.rel_error;
    enum mf_engine_stop why = UNTOUCHED;
    assert_int_equal(mf_stop_check(&o, &s, &why), 0);
    o.target_rel_error = 0.0500001;
    assert_int_equal(mf_stop_check(&o, &s, &why), 1);
    assert_int_equal(why, MF_STOP_CONVERGED);
}

/* The pool's per-pixel scale errors (prep.scale_rel2) join each pixel's
 * variance, times the chains' luminance squared, and then replace the
 * global se(b*) / b* term: two groups that agree exactly on a 2 x 1 image
 * (luminance 10 in both pixels) with rel2 0.04 and 0 give (0.04 * 100 /
 * (100 + 0.01) + 0) / 2; without scale_rel2, se(b*) / b* = 0.03 is the
 * error. */
static void test_stop_measure_takes_per_pixel_scale_errors(void **state)
{
    (void)state;
    const double g[6] = {5, 5, 5, 5, 5, 5};
    const double *films[2] = {g, g};
    const uint64_t mutations[2] = {1, 1};
    struct mf_engine_prep p = prep_for(2, 1, 1.0, 0.03);
    float image[6];
    struct mf_stop_error e;
    mf_stop_measure(films, mutations, 2, &p, image, NULL, 1, &e);
    assert_true(fabs(e.rel_error - 0.03) < 1e-12);
    float rel2[2] = {0.04f, 0.0f};
    p.scale_rel2 = rel2;
    mf_stop_measure(films, mutations, 2, &p, image, NULL, 1, &e);
    double want = 0.5 * (double)rel2[0] * 100.0 / 100.01;
    assert_true(fabs(e.est_relmse - want) < 1e-9);
    assert_true(fabs(e.rel_error - sqrt(want)) < 1e-9);
    assert_true(fabs(e.b_rel_se - 0.03) < 1e-12); /* still reported */
}

/* A depth class with at least 1 % of b* whose weights' effective sample
 * size is below 10 makes the estimate not mature; a smaller class, a
 * class with enough samples, and a class whose ESS is unknown (0) do not. */
static void test_thin_depth_class_makes_the_estimate_immature(void **state)
{
    (void)state;
    int depth[3] = {1, 2, 3};
    double b[3] = {0.9, 0.095, 0.005}, se[3] = {0.01, 0.05, 0.005}, ess[3] = {5000, 40, 1};
    struct mf_engine_result r;
    memset(&r, 0, sizeof(r));
    r.classes = 3;
    r.class_depth = depth;
    r.class_b = b;
    r.class_se = se;
    r.class_ess = ess;
    r.pool_stats.b = 1.0;
    r.conv_valid = 1;
    r.conv.batches = MF_REPORT_MATURE_BATCHES;
    assert_int_equal(mf_report_thin_class(&r), -1); /* depth 3 holds 0.5 % */
    assert_null(mf_report_estimate_note(&r));
    ess[1] = 9.0;
    assert_int_equal(mf_report_thin_class(&r), 1);
    assert_non_null(mf_report_estimate_note(&r));
    ess[1] = 0.0;
    assert_int_equal(mf_report_thin_class(&r), -1);
    /* One pixel holding most of the estimate makes it not mature either. */
    r.est_top_share = MF_REPORT_TOP_SHARE;
    assert_null(mf_report_estimate_note(&r));
    r.est_top_share = 0.71;
    assert_non_null(mf_report_estimate_note(&r));
}

/* No chain ran (groups == 0). With b* = 0 there was nothing for them: the
 * error is the caustic pass's alone (0 without it). With b* > 0 their
 * light is missing from the image: not measured (-1), pass or not. */
static void test_stop_measure_without_chains(void **state)
{
    (void)state;
    struct mf_engine_prep p = prep_for(4, 4, 0.0, 0.0);
    struct mf_stop_error e;
    mf_stop_measure(NULL, NULL, 0, &p, NULL, NULL, 1, &e);
    assert_true(e.est_relmse == 0.0 && e.rel_error == 0.0);
    assert_true(e.est_top_share == 0.0);
    p.caustic_on = 1;
    p.caustic_relmse = 0.02 * 0.02;
    mf_stop_measure(NULL, NULL, 0, &p, NULL, NULL, 1, &e);
    assert_true(e.est_relmse == 0.0);
    assert_true(fabs(e.rel_error - 0.02) < 1e-12);
    p.pool.b = 1.0;
    mf_stop_measure(NULL, NULL, 0, &p, NULL, NULL, 1, &e);
    assert_true(e.est_relmse == -1.0 && e.rel_error == -1.0);
}

/* The separate pass's per-pixel variance joins the chains' in each
 * pixel's term: (var_chains + var_pass) / (D^2 + 0.01). One pixel, grey,
 * so every luminance is the channel value. */
static void test_stop_measure_adds_the_pass_variance(void **state)
{
    (void)state;
    const double same[3] = {5, 5, 5}, g0[3] = {2, 2, 2}, g1[3] = {4, 4, 4};
    const double *agree[2] = {same, same}, *spread[2] = {g0, g1};
    const uint64_t mutations[2] = {1, 1};
    struct mf_engine_prep p = prep_for(1, 1, 1.0, 0.1);
    float direct[3] = {7, 7, 7}, var[1] = {1.0f}, image[3];
    p.direct = direct;
    p.direct_var = var;
    struct mf_stop_error e;
    /* Groups that agree exactly: the pass's variance alone, over the final
     * pixel 5 + 7 = 12 (known to 10 %: 1 <= 0.01 * 144); b* in quadrature. */
    mf_stop_measure(agree, mutations, 2, &p, image, NULL, 1, &e);
    assert_near(e.est_relmse, 1.0 / 144.01, 1e-12);
    assert_near(e.rel_error, sqrt(1.0 / 144.01 + 0.01), 1e-12);
    /* Groups 2 and 4 (variance of their mean 1) and a pass variance of
     * 0.5: they add, over (3 + 7)^2 + 0.01. */
    var[0] = 0.5f;
    mf_stop_measure(spread, mutations, 2, &p, image, NULL, 1, &e);
    assert_near(e.est_relmse, 1.5 / 100.01, 1e-12);
    /* Unknown (a prep from before the variance was kept): counted as 0. */
    p.direct_var = NULL;
    mf_stop_measure(spread, mutations, 2, &p, image, NULL, 1, &e);
    assert_near(e.est_relmse, 1.0 / 100.01, 1e-12);
    /* No chain and nothing for them (b* = 0): the pass's error alone. */
    p.direct_var = var;
    p.pool.b = 0.0;
    mf_stop_measure(NULL, NULL, 0, &p, NULL, NULL, 1, &e);
    assert_near(e.est_relmse, 0.5 / 49.01, 1e-12);
    assert_near(e.rel_error, sqrt(0.5 / 49.01), 1e-12);
}

/* One batch value of a synthetic pass pixel with true mean mu: lit pixels
 * mu plus uniform noise of standard deviation 2; dark ones by Russian
 * roulette as direct.c samples them, an exponential sample of mean mu in a
 * share q = 1/8 of the batches, weighted 1 / q, else 0. */
static double synthetic_batch(struct mf_rng *r, int dark, double mu)
{
    double u = mf_rng_next_double(r);
    if (!dark)
        return mu + 2.0 * sqrt(3.0) * (2.0 * u - 1.0);
    const double q = 1.0 / 8.0;
    if (u >= q)
        return 0.0;
    return -mu * log1p(-mf_rng_next_double(r)) / q;
}

/* The estimate's scale against the truth: a synthetic pass of 8 batches
 * per pixel (half the pixels lit, mu = 5, half dark by roulette, mu = 0.5)
 * under chains that agree exactly (500 in every pixel, so that the
 * denominator is known to 0.1 %: with 50 the ratio read 0.976, a dark
 * pixel's large variance coming with a large mean and so a large D).
 * Over 2000 trials the mean estimated relMSE must match the mean true
 * relMSE of the pass's mean, (mean - mu)^2 / ((500 + mu)^2 + 0.01),
 * within 4 standard errors of their mean difference (measured: 1.002,
 * 0.4 %; seeds 1-3 gave 0.997-1.001); a variance left undivided by the 8
 * batches would read 8 times the truth, one divided twice an eighth. */
static void test_stop_pass_variance_matches_the_pass_error(void **state)
{
    (void)state;
    enum { W = 8, H = 8, PIX = W * H, TRIALS = 2000 };
    static double chains[3 * PIX];
    for (int i = 0; i < 3 * PIX; i++)
        chains[i] = 500.0;
    const double *films[2] = {chains, chains};
    const uint64_t mutations[2] = {1, 1};
    struct mf_engine_prep p = prep_for(W, H, 1.0 / PIX, 0.0); /* scale 1 */
    float direct[3 * PIX], var[PIX], image[3 * PIX];
    double s1[PIX], s2[PIX], sum_d = 0.0, sum_d2 = 0.0, sum_true = 0.0;
    p.direct = direct;
    p.direct_var = var;
    struct mf_rng r;
    mf_rng_seed(&r, 15, 8);
    for (int t = 0; t < TRIALS; t++) {
        double truth = 0.0;
        for (int i = 0; i < PIX; i++) {
            int dark = i % 2;
            double mu = dark ? 0.5 : 5.0;
            s1[i] = s2[i] = 0.0;
            for (int b = 0; b < MF_DIRECT_BATCHES; b++) {
                double v = synthetic_batch(&r, dark, mu);
                s1[i] += v;
                s2[i] += v * v;
            }
            double m = s1[i] / MF_DIRECT_BATCHES;
            direct[3 * i] = direct[3 * i + 1] = direct[3 * i + 2] = (float)m;
            truth += (m - mu) * (m - mu) / ((500.0 + mu) * (500.0 + mu) + 0.01);
        }
        truth /= PIX;
        mf_direct_batch_variance(s1, s2, PIX, var);
        struct mf_stop_error e;
        mf_stop_measure(films, mutations, 2, &p, image, NULL, 1, &e);
        double d = e.est_relmse - truth;
        sum_d += d;
        sum_d2 += d * d;
        sum_true += truth;
    }
    double mean_d = sum_d / TRIALS, mean_true = sum_true / TRIALS;
    double se_d = sqrt((sum_d2 / TRIALS - mean_d * mean_d) / (TRIALS - 1));
    print_message("pass variance: mean estimate / mean truth %.4f (truth %.4g, difference "
                  "%.3g +- %.3g)\n",
                  (mean_true + mean_d) / mean_true, mean_true, mean_d, se_d);
    assert_true(fabs(mean_d) <= 4.0 * se_d);
    assert_true(4.0 * se_d < 0.1 * mean_true); /* the test can tell 10 % apart */
}

static void test_stop_time_budget(void **state)
{
    (void)state;
    struct mf_engine_options o = no_budget();
    o.time_budget = 10.0;
    struct mf_stop_state s = early();
    enum mf_engine_stop why = UNTOUCHED;
    s.seconds = 9.99;
    assert_int_equal(mf_stop_check(&o, &s, &why), 0);
    s.seconds = 10.0;
    assert_int_equal(mf_stop_check(&o, &s, &why), 1);
    assert_int_equal(why, MF_STOP_TIME);
}

static void test_stop_none_without_a_budget(void **state)
{
    (void)state;
    struct mf_engine_options o = no_budget();
    /* Far past anything a budget would allow, and a perfect estimate. */
    struct mf_stop_state s = {1e9, UINT64_MAX, 1, 1, 0.0, 1.0};
    enum mf_engine_stop why = UNTOUCHED;
    assert_int_equal(mf_stop_check(&o, &s, &why), 0);
    assert_int_equal(why, UNTOUCHED);
}

/* Where two budgets are reached at one check, the engine's order
 * decides: mutations, then the target error, then time. */
static void test_stop_precedence_when_two_hold(void **state)
{
    (void)state;
    struct mf_engine_options o = no_budget();
    o.mutations_per_pixel = 10;
    o.time_budget = 10.0;
    struct mf_stop_state s = {10.0, 1000, 100, 0, 0.0, 0.0};
    enum mf_engine_stop why = UNTOUCHED;
    assert_int_equal(mf_stop_check(&o, &s, &why), 1);
    assert_int_equal(why, MF_STOP_MUTATIONS);

    o.mutations_per_pixel = 0;
    o.target_rel_error = 0.1;
    s.estimate_valid = 1;
    s.rel_error = 0.01;
    s.max_rhat = 1.0;
    assert_int_equal(mf_stop_check(&o, &s, &why), 1);
    assert_int_equal(why, MF_STOP_CONVERGED);

    o.mutations_per_pixel = 10;
    assert_int_equal(mf_stop_check(&o, &s, &why), 1);
    assert_int_equal(why, MF_STOP_MUTATIONS);
}

/* The statistics take about 3 % of the time in one process and on the
 * farm alike: 30 times their cost between updates, never under the floor. */
static void test_stop_stats_period_keeps_the_statistics_near_3_percent(void **state)
{
    (void)state;
    assert_true(fabs(mf_stop_stats_period(0.1, 1.0) - 3.0) < 1e-12);
    assert_true(fabs(mf_stop_stats_period(0.5, 0.25) - 15.0) < 1e-12);
    assert_true(mf_stop_stats_period(0.01, 1.0) == 1.0);
    assert_true(mf_stop_stats_period(0.0, 0.25) == 0.25);
    double stats = 0.37, period = mf_stop_stats_period(stats, 1.0);
    assert_true(fabs(stats / (stats + period) - 1.0 / 31.0) < 1e-12);
}

static void test_stop_segment_cap_gives_each_chain_16_batches(void **state)
{
    (void)state;
    struct mf_engine_options o = no_budget();
    assert_int_equal(mf_stop_segment_cap(&o, 1000, 4), 0); /* no mutation budget */
    o.mutations_per_pixel = 10;
    /* 10 * 100 mutations over 4 chains, 16 segments each: floor(15.6). */
    assert_int_equal(mf_stop_segment_cap(&o, 100, 4), 15);
    assert_int_equal(mf_stop_segment_cap(&o, 6400, 4), 1000);
    /* A budget smaller than one mutation per segment still gives one. */
    o.mutations_per_pixel = 0.001;
    assert_int_equal(mf_stop_segment_cap(&o, 1, 64), 1);
}

static void test_stop_segment_cap_is_clamped_for_huge_budgets(void **state)
{
    (void)state;
    struct mf_engine_options o = no_budget();
    const uint64_t cap = 1000000000000000000ull;
    /* 1e300 per pixel overflows every integer type: clamped, not cast. */
    o.mutations_per_pixel = 1e300;
    assert_int_equal(mf_stop_segment_cap(&o, SIZE_MAX, 1), cap);
    o.mutations_per_pixel = HUGE_VAL;
    assert_int_equal(mf_stop_segment_cap(&o, 1, 1), cap);
    /* Just under the clamp stays what it is. */
    o.mutations_per_pixel = 16e17;
    assert_int_equal(mf_stop_segment_cap(&o, 1, 2), 5 * 10000000000000000ull);
    /* NaN is no budget at all. */
    o.mutations_per_pixel = NAN;
    assert_int_equal(mf_stop_segment_cap(&o, 100, 4), 0);
}

/* One pixel, two groups with grey films: group values 2 and 4 (film sum
 * over mutations, times width * height * b* = 1). The merged pixel is 3;
 * the groups' spread gives a variance of the mean of 2 / 2 = 1 (se 1).
 * The pixel is not known to 10 %, but with one pixel every window is the
 * pixel itself, so the relMSE is 1 / (3^2 + 0.01); se(b*) / b* = 0.1
 * adds 0.01. */
static void test_stop_measure_two_groups_one_pixel(void **state)
{
    (void)state;
    const double g0[3] = {2, 2, 2}, g1[3] = {4, 4, 4};
    const double *films[2] = {g0, g1};
    const uint64_t mutations[2] = {1, 1};
    struct mf_engine_prep p = prep_for(1, 1, 1.0, 0.1);
    float image[3], se[3];
    struct mf_stop_error e;
    mf_stop_measure(films, mutations, 2, &p, image, se, 1, &e);
    for (int k = 0; k < 3; k++) {
        assert_near((double)image[k], 3.0, 1e-6);
        assert_near((double)se[k], 1.0, 1e-6);
    }
    assert_near(e.est_relmse, 1.0 / 9.01, 1e-12);
    assert_near(e.b_rel_se, 0.1, 1e-12);
    assert_near(e.rel_error, sqrt(1.0 / 9.01 + 0.01), 1e-12);

    /* With a separate pass of 7 the final pixel is 10: the error is
     * relative to it (1 / (10^2 + 0.01)), the image stays the chains'. */
    float direct[3] = {7, 7, 7};
    p.direct = direct;
    mf_stop_measure(films, mutations, 2, &p, image, se, 1, &e);
    assert_near((double)image[0], 3.0, 1e-6);
    assert_near(e.est_relmse, 1.0 / 100.01, 1e-12);
}

/* Groups weigh by their mutations in the merged image: 60 over 3 and 22
 * over 1 merge to 82 / 4 = 20.5 per mutation, while the groups' own
 * values (20 and 22) give a variance of the mean of 1, small enough
 * (under 0.1^2 * 20.5^2) for the pixel's own value to be the
 * denominator. A group without mutations is left out whatever its film
 * holds. The second pixel of the 2x1 image is black in both groups: no
 * variance, no relMSE there, so the image's relMSE is half the first
 * pixel's. b* = 0 gives no se(b*) term. */
static void test_stop_measure_weights_groups_by_mutations(void **state)
{
    (void)state;
    const double g0[6] = {60, 60, 60, 0, 0, 0}, g1[6] = {22, 22, 22, 0, 0, 0};
    const double g2[6] = {1e9, 1e9, 1e9, 1e9, 1e9, 1e9};
    const double *films[3] = {g0, g1, g2};
    const uint64_t mutations[3] = {3, 1, 0};
    struct mf_engine_prep p = prep_for(2, 1, 0.5, 0.0); /* scale = width * height * b* = 1 */
    float image[6], se[6];
    struct mf_stop_error e;
    mf_stop_measure(films, mutations, 3, &p, image, se, 1, &e);
    for (int k = 0; k < 3; k++) {
        assert_near((double)image[k], 20.5, 1e-5);
        assert_near((double)se[k], 1.0, 1e-6);
        assert_near((double)image[3 + k], 0.0, 0.0);
        assert_near((double)se[3 + k], 0.0, 0.0);
    }
    assert_near(e.est_relmse, 0.5 / (20.5 * 20.5 + 0.01), 1e-12);
    assert_near(e.b_rel_se, 0.0, 0.0);
    assert_near(e.rel_error, sqrt(0.5 / (20.5 * 20.5 + 0.01)), 1e-12);

    p.pool.b = 0.0;
    p.pool.se = 1.0;
    mf_stop_measure(films, mutations, 3, &p, image, NULL, 1, &e);
    assert_near(e.b_rel_se, 0.0, 0.0);
}

/* The largest pixel's share reaches mf_stop_measure's caller: of two
 * pixels, only the first differs between the groups, so it holds all of
 * the estimate; with both differing alike (and, that noisy, both taking
 * the two-pixel window's mean as denominator), each holds half. */
static void test_stop_measure_gives_the_top_share(void **state)
{
    (void)state;
    const double a[6] = {1, 1, 1, 5, 5, 5}, b[6] = {3, 3, 3, 5, 5, 5}, c[6] = {3, 3, 3, 7, 7, 7};
    const double *lone[2] = {a, b}, *both[2] = {a, c};
    const uint64_t mutations[2] = {1, 1};
    struct mf_engine_prep p = prep_for(2, 1, 1.0, 0.0);
    float image[6];
    struct mf_stop_error e;
    mf_stop_measure(lone, mutations, 2, &p, image, NULL, 1, &e);
    assert_true(e.est_relmse > 0.0);
    assert_true(fabs(e.est_top_share - 1.0) < 1e-12);
    mf_stop_measure(both, mutations, 2, &p, image, NULL, 1, &e);
    assert_true(e.est_top_share > 0.5 - 1e-9 && e.est_top_share < 0.51);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_stop_mutation_budget),
        cmocka_unit_test(test_stop_target_error_needs_rhat_and_an_estimate),
        cmocka_unit_test(test_stop_target_waits_for_the_pass_error),
        cmocka_unit_test(test_stop_time_budget),
        cmocka_unit_test(test_stop_none_without_a_budget),
        cmocka_unit_test(test_stop_precedence_when_two_hold),
        cmocka_unit_test(test_stop_stats_period_keeps_the_statistics_near_3_percent),
        cmocka_unit_test(test_stop_segment_cap_gives_each_chain_16_batches),
        cmocka_unit_test(test_stop_segment_cap_is_clamped_for_huge_budgets),
        cmocka_unit_test(test_stop_measure_two_groups_one_pixel),
        cmocka_unit_test(test_stop_measure_weights_groups_by_mutations),
        cmocka_unit_test(test_stop_measure_without_chains),
        cmocka_unit_test(test_stop_measure_gives_the_top_share),
        cmocka_unit_test(test_stop_measure_takes_per_pixel_scale_errors),
        cmocka_unit_test(test_thin_depth_class_makes_the_estimate_immature),
        cmocka_unit_test(test_stop_measure_adds_the_pass_variance),
        cmocka_unit_test(test_stop_pass_variance_matches_the_pass_error),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
