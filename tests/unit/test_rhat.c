/* The convergence diagnostics catch chains that have not mixed, and accept
 * chains that have. Includes the survey's Fig. 2 toy: Metropolis-Hastings on
 * pi(u) ~ (u - 0.5)^2 over [0, 1], whose two modes a local mutation cannot
 * connect. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "base/rng.h"
#include "stats/convergence.h"
#include "stats/dist.h"
#include "stats/rhat.h"

static double gauss(struct mf_rng *r)
{
    double u1 = 1.0 - mf_rng_next_double(r), u2 = mf_rng_next_double(r);
    return sqrt(-2.0 * log(u1)) * cos(2.0 * M_PI * u2);
}

static double target(double u)
{
    return (u - 0.5) * (u - 0.5);
}

/* m chains of n steps; half start near 0, half near 1. Local steps are
 * Gaussian (sigma 0.02) and rejected outside [0, 1]; with p_large > 0 a step
 * is a fresh uniform draw instead (the survey's Q_C). */
static void run_toy(double p_large, int m, int n, double *draws, uint64_t seed)
{
    for (int c = 0; c < m; c++) {
        struct mf_rng r;
        mf_rng_seed(&r, seed, (uint64_t)c);
        /* Start just off the boundary so that pi(u) > 0. */
        double u = c < m / 2 ? 0.001 : 0.999;
        for (int i = 0; i < n; i++) {
            double v =
                mf_rng_next_double(&r) < p_large ? mf_rng_next_double(&r) : u + 0.02 * gauss(&r);
            if (v >= 0.0 && v <= 1.0 && mf_rng_next_double(&r) * target(u) < target(v))
                u = v;
            draws[(size_t)c * n + i] = u;
        }
    }
}

static void test_rhat_toy_local_mutation_is_caught(void **state)
{
    (void)state;
    enum { M = 8, N = 20000 };
    double *d = malloc(sizeof(double) * M * N);
    run_toy(0.0, M, N, d, 1);
    struct mf_rhat r;
    assert_int_equal(mf_rhat_compute(d, M, N, &r), 0);
    printf("local mutation only: rhat bulk %.3f tail %.3f, ess bulk %.1f\n", r.rhat_bulk,
           r.rhat_tail, r.ess_bulk);
    assert_true(r.rhat > 1.1);
    /* The chains started low spend most of their time low: pi gives each
     * half exactly 50 %. */
    double above = 0.0;
    for (int c = 0; c < M / 2; c++)
        for (int i = 0; i < N; i++)
            above += d[(size_t)c * N + i] > 0.5;
    above /= (double)(M / 2) * N;
    printf("chains started low spend %.1f %% above 0.5\n", 100.0 * above);
    assert_true(above < 0.45);
    free(d);
}

static void test_rhat_toy_mixed_mutation_converges(void **state)
{
    (void)state;
    enum { M = 8, N = 20000, BINS = 10 };
    double *d = malloc(sizeof(double) * M * N);
    run_toy(0.3, M, N, d, 2);
    struct mf_rhat r;
    assert_int_equal(mf_rhat_compute(d, M, N, &r), 0);
    printf("mixed mutation: rhat bulk %.4f tail %.4f, ess bulk %.0f tail %.0f\n", r.rhat_bulk,
           r.rhat_tail, r.ess_bulk, r.ess_tail);
    assert_true(r.rhat < 1.01);
    /* The histogram follows pi: 12 (u - 0.5)^2 integrated over each bin,
     * within 4 standard errors at the effective sample size. */
    double hist[BINS] = {0};
    for (size_t i = 0; i < (size_t)M * N; i++)
        hist[(int)fmin(d[i] * BINS, BINS - 1)] += 1.0;
    for (int b = 0; b < BINS; b++) {
        double a = (double)b / BINS - 0.5, z = (double)(b + 1) / BINS - 0.5;
        double p = 4.0 * (z * z * z - a * a * a);
        double ph = hist[b] / ((double)M * N);
        double se = sqrt(p * (1 - p) / r.ess_bulk);
        assert_true(fabs(ph - p) < 4.0 * se + 1e-3);
    }
    free(d);
}

static void test_rhat_iid_and_shifted(void **state)
{
    (void)state;
    enum { M = 16, N = 64 };
    double d[M * N];
    struct mf_rng rng;
    mf_rng_seed(&rng, 3, 3);
    for (int i = 0; i < M * N; i++)
        d[i] = gauss(&rng);
    struct mf_rhat r;
    assert_int_equal(mf_rhat_compute(d, M, N, &r), 0);
    printf("iid: rhat %.4f, ess bulk %.0f tail %.0f of %d\n", r.rhat, r.ess_bulk, r.ess_tail,
           M * N);
    assert_true(r.rhat < 1.02);
    assert_true(r.ess_bulk > 0.6 * M * N && r.ess_bulk < 1.6 * M * N);
    /* One chain offset by two standard deviations: a missed mode. */
    for (int i = 0; i < N; i++)
        d[i] += 2.0;
    assert_int_equal(mf_rhat_compute(d, M, N, &r), 0);
    printf("one chain shifted: rhat %.4f\n", r.rhat);
    assert_true(r.rhat > 1.05);
    /* A chain with a drift (not stationary) is caught by the split. */
    mf_rng_seed(&rng, 4, 4);
    for (int i = 0; i < M * N; i++)
        d[i] = gauss(&rng) + ((i % N) < N / 2 ? 0.0 : 1.5);
    assert_int_equal(mf_rhat_compute(d, M, N, &r), 0);
    printf("drifting chains: rhat %.4f\n", r.rhat);
    assert_true(r.rhat > 1.1);
    /* Autocorrelated AR(1) chains, phi = 0.9: ESS near m n (1 - phi) / (1 + phi). */
    mf_rng_seed(&rng, 5, 5);
    enum { NL = 4000 };
    double *ar = malloc(sizeof(double) * 4 * NL);
    for (int c = 0; c < 4; c++) {
        double x = gauss(&rng) / sqrt(1 - 0.81);
        for (int i = 0; i < NL; i++) {
            x = 0.9 * x + gauss(&rng);
            ar[c * NL + i] = x;
        }
    }
    assert_int_equal(mf_rhat_compute(ar, 4, NL, &r), 0);
    double expect = 4.0 * NL * 0.1 / 1.9;
    printf("ar(1): ess bulk %.0f, theory %.0f\n", r.ess_bulk, expect);
    assert_true(r.ess_bulk > 0.6 * expect && r.ess_bulk < 1.5 * expect);
    free(ar);
}

/* Values the diagnosis and the error estimate gave before they were made
 * faster (9ac2875: three sorts a tile and a normal quantile per draw; the
 * group loop's sums in arrays), on inputs made here: the rewrites keep
 * every number bit for bit, ties among the draws included. */
static uint64_t gold_x = 5;

static double gold_u(void)
{
    gold_x = gold_x * 6364136223846793005ull + 1442695040888963407ull;
    return (double)(gold_x >> 11) * 0x1p-53;
}

static void test_rhat_and_error_keep_their_old_numbers(void **state)
{
    (void)state;
    double d[6 * 21];
    for (int i = 0; i < 6 * 21; i++) /* eighths: many ties */
        d[i] = (double)(int)(gold_u() * 40) / 8.0 + (i % 21 > 14 ? 0.5 : 0.0);
    struct mf_rhat r;
    assert_int_equal(mf_rhat_compute(d, 6, 21, &r), 0);
    assert_true(r.rhat_bulk == 0x1.f729e88da3ecap-1);
    assert_true(r.rhat_tail == 0x1.fa09bd95e10c4p-1);
    assert_true(r.rhat == 0x1.fa09bd95e10c4p-1);
    assert_true(r.ess_bulk == 0x1.ab337547f466ep+7);
    assert_true(r.ess_tail == 0x1.8a899ff8eb6bcp+6);
    enum { G = 4, W = 9, H = 7, P = W * H };
    static double f[G][3 * P];
    const double *films[G];
    uint64_t mu[G];
    for (int g = 0; g < G; g++) {
        films[g] = f[g];
        mu[g] = 100 + 7 * (uint64_t)g;
        for (int i = 0; i < 3 * P; i++)
            f[g][i] = gold_u() * (1 + (i / 3) % 5);
    }
    float direct[3 * P], dvar[P], img[3 * P], se[3 * P];
    for (int i = 0; i < 3 * P; i++)
        direct[i] = (float)(i % 4) * 0.05f;
    for (int i = 0; i < P; i++)
        dvar[i] = 1e-4f * (float)(i % 3);
    double jk;
    struct mf_conv_look look = {.want = 4};
    double e = mf_conv_error(films, mu, G, W, H, 3.0, direct, dvar, NULL, img, se, &jk, &look);
    assert_true(e == 0x1.e471a3a4dfc99p-8);
    assert_true(jk == 0x1.bc40ef11854fbp-12);
    assert_true((double)img[5] == 0x1.4def7ap-5);
    assert_true((double)se[7] == 0x1.5639e8p-6);
    assert_int_equal(look.found, 4);
    assert_int_equal(look.pixels[0], 4);
}

/* The estimate's pass over the groups spread over threads gives the
 * numbers of one thread, bit for bit: a film of several of its blocks of
 * pixels (16384), odd in size, with a separate pass, its variance, a
 * shared scale error and the jackknife. */
static void test_conv_error_threads_give_the_same_numbers(void **state)
{
    (void)state;
    enum { G = 5, W = 301, H = 157, P = W * H };
    static double f[G][3 * P];
    static float direct[3 * P], dvar[P], rel2[P], img1[3 * P], img3[3 * P], se1[3 * P], se3[3 * P];
    const double *films[G];
    uint64_t muts[G];
    uint64_t x = 9;
    for (int g = 0; g < G; g++) {
        films[g] = f[g];
        muts[g] = 1000 + 17 * (uint64_t)g;
        for (int i = 0; i < 3 * P; i++) {
            x = x * 6364136223846793005ull + 1442695040888963407ull;
            f[g][i] = (double)(x >> 40) * 1e-4 * (1 + (i / 3) % 7);
        }
    }
    for (int i = 0; i < 3 * P; i++)
        direct[i] = (float)(i % 5) * 0.01f;
    for (int i = 0; i < P; i++) {
        dvar[i] = 1e-5f * (float)(i % 3);
        rel2[i] = 1e-4f;
    }
    double j1, j3;
    struct mf_conv_look l1 = {.want = 8}, l3 = {.want = 8};
    double e1 = mf_conv_error_threads(films, muts, G, W, H, 2.0, direct, dvar, rel2, img1, se1, &j1,
                                      &l1, 1);
    double e3 = mf_conv_error_threads(films, muts, G, W, H, 2.0, direct, dvar, rel2, img3, se3, &j3,
                                      &l3, 3);
    printf("estimate %.17g on 1 thread, %.17g on 3\n", e1, e3);
    assert_true(e1 > 0.0 && isfinite(e1));
    assert_memory_equal(&e1, &e3, sizeof(e1));
    assert_memory_equal(&j1, &j3, sizeof(j1));
    assert_memory_equal(img1, img3, sizeof(img1));
    assert_memory_equal(se1, se3, sizeof(se1));
    assert_int_equal(l1.found, l3.found);
    assert_memory_equal(l1.pixels, l3.pixels, sizeof(l1.pixels[0]) * (size_t)l1.found);
}

static void test_rhat_group_error_and_tiles(void **state)
{
    (void)state;
    /* Four groups, two pixels: known between-group spread. */
    double f0[6] = {1, 1, 1, 2, 2, 2}, f1[6] = {3, 3, 3, 2, 2, 2};
    double f2[6] = {1, 1, 1, 2, 2, 2}, f3[6] = {3, 3, 3, 2, 2, 2};
    const double *films[4] = {f0, f1, f2, f3};
    uint64_t muts[4] = {1, 1, 1, 1};
    float img[6], se[6];
    double rel = mf_conv_error(films, muts, 4, 2, 1, 1.0, NULL, NULL, NULL, img, se, NULL, NULL);
    /* Pixel 0: values 1, 3, 1, 3 -> mean 2, sd 1.1547, se 0.57735. */
    assert_true(fabsf(img[0] - 2.0f) < 1e-6f);
    assert_true(fabsf(se[0] - 0.57735f) < 1e-5f);
    assert_true(se[3] == 0.0f);
    double expect = (0.57735 * 0.57735 / (4.0 + 0.01)) / 2.0;
    assert_true(fabs(rel - expect) < 1e-6);
    /* The whole error per channel: a shared scale error of 10 % in pixel 0
     * (0.01 times the chains' value 2 squared) and a separate pass of
     * colour (0.5, 1, 0) with luminance variance 0.04 in pixel 1, which
     * each channel takes by the square of its share of the pass's
     * luminance (0.5 / 0.8216 and 1 / 0.8216; none for blue). */
    float direct[6] = {0, 0, 0, 0.5f, 1.0f, 0.0f}, dvar[2] = {0.0f, 0.04f}, rel2[2] = {0.01f, 0};
    mf_conv_error(films, muts, 4, 2, 1, 1.0, direct, dvar, rel2, img, se, NULL, NULL);
    double ld = 0.2126 * 0.5 + 0.7152;
    assert_true(fabsf(se[0] - (float)sqrt(0.57735 * 0.57735 + 0.01 * 4.0)) < 1e-5f);
    assert_true(fabsf(se[3] - (float)(0.2 * 0.5 / ld)) < 1e-5f);
    assert_true(fabsf(se[4] - (float)(0.2 * 1.0 / ld)) < 1e-5f);
    assert_true(se[5] == 0.0f);

    /* Tile series: identical groups give R-hat 1; a stuck group is caught. */
    struct mf_conv c;
    assert_int_equal(mf_conv_init(&c, 4, 2, 1, 1, 8), 0);
    double acc[4][6] = {{0}};
    uint64_t n[4] = {0};
    struct mf_rng rng;
    mf_rng_seed(&rng, 6, 6);
    for (int b = 0; b < 40; b++) {
        for (int g = 0; g < 4; g++) {
            for (int k = 0; k < 6; k++)
                acc[g][k] += 10.0 + gauss(&rng) + (g == 3 && k < 3 ? 5.0 : 0.0);
            n[g] += 10;
        }
        const double *fs[4] = {acc[0], acc[1], acc[2], acc[3]};
        mf_conv_add_batch(&c, fs, n);
    }
    assert_true(c.batches <= 8 && c.batches >= 4);
    struct mf_conv_summary s;
    assert_int_equal(mf_conv_diagnose(&c, &s), 0);
    printf("tiles: max rhat %.3f at tile %d\n", s.max_rhat, s.worst_tile);
    assert_int_equal(s.worst_tile, 0);
    assert_true(s.max_rhat > 1.5);
    /* Per tile (the dashboard's heat maps): the same R-hat and flags. */
    struct mf_rhat per[2];
    unsigned char flagged[2];
    assert_int_equal(mf_conv_diagnose_all(&c, NULL, per, flagged), 0);
    assert_true(per[0].rhat == s.max_rhat);
    assert_true(per[1].rhat < per[0].rhat);
    assert_int_equal(flagged[0] + flagged[1], s.flagged);
    assert_int_equal(flagged[0], 1);
    mf_conv_close(&c);
}

/* The incomplete beta function at closed forms, and F quantiles against
 * tabulated values. */
static void test_dist_known_values(void **state)
{
    (void)state;
    for (double x = 0.05; x < 1.0; x += 0.1) {
        assert_true(fabs(mf_dist_beta_inc(1.0, 1.0, x) - x) < 1e-12);
        assert_true(fabs(mf_dist_beta_inc(3.0, 1.0, x) - x * x * x) < 1e-12);
        assert_true(fabs(mf_dist_beta_inc(1.0, 2.5, x) - (1.0 - pow(1.0 - x, 2.5))) < 1e-12);
        double a = mf_dist_beta_inc(2.5, 7.0, x), b = mf_dist_beta_inc(7.0, 2.5, 1.0 - x);
        assert_true(fabs(a + b - 1.0) < 1e-12);
    }
    assert_true(isnan(mf_dist_beta_inc(1.0, 1.0, 1.5)));
    /* Upper 5 % and 1 % points of F tables. */
    assert_true(fabs(mf_dist_f_upper_quantile(0.05, 5, 10) - 3.3258) < 1e-4);
    assert_true(fabs(mf_dist_f_upper_quantile(0.01, 2, 20) - 5.8489) < 1e-4);
    assert_true(fabs(mf_dist_f_upper_quantile(0.05, 4, 30) - 2.6896) < 1e-4);
    /* F(1, d) is the square of Student's t: t(0.025, 10) = 2.2281. */
    assert_true(fabs(mf_dist_f_upper_quantile(0.05, 1, 10) - 2.2281 * 2.2281) < 1e-3);
    /* The tail inverts: P(F > quantile(p)) = p, deep in the tail too. */
    for (double p = 1e-2; p > 1e-12; p /= 100.0) {
        double f = mf_dist_f_upper_quantile(p, 31, 96);
        assert_true(fabs(mf_dist_f_upper(f, 31, 96) / p - 1.0) < 1e-6);
    }
    assert_true(isnan(mf_dist_f_upper_quantile(0.0, 3, 3)));
}

/* Chains that mix exceed the null bound at the rate it promises: for
 * independent normal draws, the share of R-hats above mf_rhat_null_bound(p)
 * is p, within 5 binomial standard errors plus the F model's own error
 * (bench/rhat_null measures it finer; it is a few percent of p). */
static void test_rhat_null_bound_matches_simulation(void **state)
{
    (void)state;
    const int shape[2][2] = {{16, 8}, {4, 16}};
    enum { REPS = 20000 };
    struct mf_rng rng;
    mf_rng_seed(&rng, 11, 11);
    for (int k = 0; k < 2; k++) {
        int m = shape[k][0], n = shape[k][1];
        double *d = malloc(sizeof(double) * m * n);
        assert_non_null(d);
        const double p[2] = {1e-2, 1e-3};
        double bound[2] = {mf_rhat_null_bound(m, n, p[0]), mf_rhat_null_bound(m, n, p[1])};
        int over[2][2] = {{0, 0}, {0, 0}}; /* [p][bulk, tail] */
        for (int r = 0; r < REPS; r++) {
            for (int i = 0; i < m * n; i++)
                d[i] = gauss(&rng);
            struct mf_rhat h;
            assert_int_equal(mf_rhat_compute(d, m, n, &h), 0);
            for (int j = 0; j < 2; j++) {
                over[j][0] += h.rhat_bulk > bound[j];
                over[j][1] += h.rhat_tail > bound[j];
            }
        }
        for (int j = 0; j < 2; j++) {
            double expect = p[j] * REPS, sd = sqrt(expect * (1.0 - p[j]));
            printf("%d groups x %d batches, p %g: bound %.4f, bulk %d tail %d over, expected "
                   "%.0f\n",
                   m, n, p[j], bound[j], over[j][0], over[j][1], expect);
            for (int t = 0; t < 2; t++)
                assert_true(fabs(over[j][t] - expect) < 5.0 * sd + 0.15 * expect);
        }
        free(d);
    }
}

/* A whole image of tiles whose groups mix is flagged at most at the stated
 * family-wise rate, even with only 6 batches (where R-hat 1.2, the old
 * fixed bound, is passed by several percent of healthy tiles); a tile that
 * a quarter of the groups see 4 standard deviations brighter (a feature
 * they found and the others did not) is flagged. One group apart of 16 is
 * not detectable at this rate with 6 batches: with ranks its draws can at
 * most be the top 6, which mixing groups also reach now and then. */
static void test_conv_flags_null_and_stuck(void **state)
{
    (void)state;
    enum { G = 16, W = 8, H = 8, JOBS = 20, BATCHES = 6 };
    struct mf_rng rng;
    mf_rng_seed(&rng, 12, 12);
    double acc[G][3 * W * H];
    uint64_t n[G];
    int flagged = 0, over_old = 0, stuck_flagged = 0;
    for (int job = 0; job < 2 * JOBS; job++) {
        int stuck = job >= JOBS; /* the second half: pixel 0 is 4 sd brighter in 4 groups */
        struct mf_conv c;
        assert_int_equal(mf_conv_init(&c, G, W, H, 1, 64), 0);
        memset(acc, 0, sizeof(acc));
        memset(n, 0, sizeof(n));
        for (int b = 0; b < BATCHES; b++) {
            for (int g = 0; g < G; g++) {
                for (int k = 0; k < W * H; k++) {
                    double v =
                        100.0 + 10.0 * gauss(&rng) + (stuck && k == 0 && g < G / 4 ? 40.0 : 0);
                    for (int ch = 0; ch < 3; ch++)
                        acc[g][3 * k + ch] += v;
                }
                n[g] += 100;
            }
            const double *fs[G];
            for (int g = 0; g < G; g++)
                fs[g] = acc[g];
            mf_conv_add_batch(&c, fs, n);
        }
        struct mf_conv_summary s;
        assert_int_equal(mf_conv_diagnose(&c, &s), 0);
        assert_int_equal(s.batches, BATCHES);
        assert_true(fabs(s.rhat_bound -
                         mf_rhat_null_bound(G, BATCHES, MF_CONV_FLAG_ALPHA / (2.0 * W * H))) <
                    1e-12);
        if (!stuck) {
            flagged += s.flagged;
            for (int t = 0; t < W * H; t++) {
                /* Count what the fixed bound would have flagged. */
                double draws[G * BATCHES];
                for (int g = 0; g < G; g++)
                    memcpy(draws + (size_t)g * BATCHES, c.series + ((size_t)t * G + g) * 64,
                           BATCHES * sizeof(double));
                struct mf_rhat h;
                assert_int_equal(mf_rhat_compute(draws, G, BATCHES, &h), 0);
                over_old += h.rhat > 1.2;
            }
        } else {
            stuck_flagged += s.flagged >= 1 && s.flags[0].tile == 0;
            flagged += s.flagged - (s.flagged >= 1 && s.flags[0].tile == 0);
        }
        mf_conv_close(&c);
    }
    printf("bound %.3f: %d healthy tiles flagged of %d (R-hat 1.2 would flag %d of %d); the stuck "
           "tile flagged in %d of %d images\n",
           mf_rhat_null_bound(G, BATCHES, MF_CONV_FLAG_ALPHA / (2.0 * W * H)), flagged,
           2 * JOBS * W * H - JOBS, over_old, JOBS * W * H, stuck_flagged, JOBS);
    /* Expected healthy flags: at most 1e-3 x 40 images = 0.04; 3 or more
     * would need the bound to be off by far more than the F model's error. */
    assert_true(flagged <= 2);
    assert_int_equal(stuck_flagged, JOBS);
}

/* The error estimate's denominator: on a flat image of true luminance 1,
 * the estimate matches the true relMSE, (a) with Gaussian group noise that
 * makes every pixel's own value uncertain (D = I was 12 % high here: E[1 /
 * I^2] > 1), (b) with sparse splats, one in 16 groups per pixel on average
 * (D = I was about half the truth: a bright pixel's SE and I^2 are large
 * together, a dark one has SE 0). */
static void test_conv_error_denominator_is_not_the_noisy_pixel(void **state)
{
    (void)state;
    enum { G = 16, W = 64, H = 64 };
    static double f[G][3 * W * H];
    const double *films[G];
    uint64_t muts[G];
    struct mf_rng rng;
    mf_rng_seed(&rng, 13, 13);
    for (int sparse = 0; sparse < 2; sparse++) {
        double truth = 0.0;
        for (int g = 0; g < G; g++) {
            for (int p = 0; p < W * H; p++) {
                double v = sparse ? (mf_rng_next_double(&rng) < 1.0 / G ? (double)G : 0.0)
                                  : 1.0 + 0.8 * gauss(&rng);
                for (int k = 0; k < 3; k++)
                    f[g][3 * p + k] = v;
            }
            films[g] = f[g];
            muts[g] = 1;
        }
        /* scale 1 with one mutation per group: group images are the films. */
        static float img[3 * W * H];
        double est =
            mf_conv_error(films, muts, G, W, H, 1.0, NULL, NULL, NULL, img, NULL, NULL, NULL);
        for (int p = 0; p < W * H; p++)
            truth += ((double)img[3 * p + 1] - 1.0) * ((double)img[3 * p + 1] - 1.0) / 1.01;
        truth /= W * H;
        printf("%s: estimated relMSE %.4f, true %.4f (ratio %.3f)\n",
               sparse ? "sparse splats" : "gaussian noise", est, truth, est / truth);
        assert_true(fabs(est / truth - 1.0) < (sparse ? 0.1 : 0.04));
    }
}

/* The estimate's jackknife standard error over groups matches the spread of
 * the estimate itself over independent replicates (flat image, Gaussian
 * group noise; 200 replicates: the spread is known to about 5 %). */
static void test_conv_error_jackknife_matches_the_spread(void **state)
{
    (void)state;
    enum { G = 16, W = 16, H = 16, REPS = 200 };
    static double f[G][3 * W * H];
    const double *films[G];
    uint64_t muts[G];
    struct mf_rng rng;
    mf_rng_seed(&rng, 14, 14);
    double sum = 0.0, sum2 = 0.0, se_sum = 0.0;
    for (int r = 0; r < REPS; r++) {
        for (int g = 0; g < G; g++) {
            for (int p = 0; p < W * H; p++) {
                double v = 1.0 + 0.8 * gauss(&rng);
                for (int k = 0; k < 3; k++)
                    f[g][3 * p + k] = v;
            }
            films[g] = f[g];
            muts[g] = 1;
        }
        double se = 0.0;
        double est =
            mf_conv_error(films, muts, G, W, H, 1.0, NULL, NULL, NULL, NULL, NULL, &se, NULL);
        assert_true(isfinite(se) && se > 0.0);
        sum += est;
        sum2 += est * est;
        se_sum += se;
    }
    double mean = sum / REPS, sd = sqrt((sum2 / REPS - mean * mean) * REPS / (REPS - 1));
    printf("estimate %.4f: spread over replicates %.5f, mean jackknife se %.5f (ratio %.3f)\n",
           mean, sd, se_sum / REPS, se_sum / REPS / sd);
    assert_true(se_sum / REPS > 0.75 * sd && se_sum / REPS < 1.33 * sd);
}

/* Region means: four groups agree everywhere except one region, where
 * one group is twice as bright; only that region has a spread, and the
 * merge there is the mutation-weighted mean of the groups. */
static void test_conv_region_means_show_where_groups_disagree(void **state)
{
    (void)state;
    enum { G = 4, W = 8, H = 8, NX = 4, NY = 4, R = NX * NY };
    static double film[G][W * H * 3];
    const double *films[G];
    uint64_t muts[G] = {100, 100, 100, 100};
    for (int g = 0; g < G; g++) {
        for (int p = 0; p < W * H; p++)
            for (int c = 0; c < 3; c++)
                film[g][3 * p + c] = 1.0; /* luminance 1 */
        films[g] = film[g];
    }
    /* Region (1, 0) is pixels x 2..3, y 0..1. */
    for (int y = 0; y < 2; y++)
        for (int x = 2; x < 4; x++)
            for (int c = 0; c < 3; c++)
                film[2][3 * (y * W + x) + c] = 2.0;
    double gm[G * R], merged[R], sd[R];
    assert_int_equal(mf_conv_region_means(films, muts, G, W, H, 1.0, NX, NY, gm, merged, sd), 0);
    for (int r = 0; r < R; r++) {
        int odd = r == 1;
        assert_true(fabs(merged[r] - (odd ? 0.0125 : 0.01)) < 1e-12);
        assert_true(fabs(sd[r] - (odd ? 0.005 : 0.0)) < 1e-12);
        for (int g = 0; g < G; g++)
            assert_true(fabs(gm[g * R + r] - (odd && g == 2 ? 0.02 : 0.01)) < 1e-12);
    }
    /* A group without mutations has no estimate anywhere. */
    muts[3] = 0;
    assert_int_equal(mf_conv_region_means(films, muts, G, W, H, 1.0, NX, NY, gm, merged, sd), 0);
    assert_true(isnan(gm[3 * R]) && isfinite(gm[0]));
}

/* One pass of sums gives what the film-reading functions give: R-hat's
 * batches, the groups' agreement, their means and their regions, on a
 * film whose size is not a multiple of the tile or of the regions. */
static void test_conv_sums_match_the_film_passes(void **state)
{
    (void)state;
    enum { G = 3, W = 37, H = 23, T = 8, NX = 4, NY = 4, R = NX * NY };
    static double film[G][W * H * 3];
    const double *films[G];
    uint64_t muts[G] = {50, 70, 90};
    uint64_t x = 12345;
    for (int g = 0; g < G; g++) {
        for (int i = 0; i < W * H * 3; i++) {
            x = x * 6364136223846793005ULL + 1442695040888963407ULL;
            film[g][i] = (double)(x >> 40) / (double)(1u << 24);
        }
        films[g] = film[g];
    }
    struct mf_conv_sums s;
    assert_int_equal(mf_conv_sums_init(&s, G, W, H, T, NX, NY), 0);
    mf_conv_sums_update(&s, films);
    double a[G], b[G], gm[G * R], merged[R], sd[R], gm2[G * R], merged2[R], sd2[R];
    assert_int_equal(mf_conv_group_agreement(films, muts, G, W, H, T, 2.0, a), 0);
    assert_int_equal(mf_conv_group_agreement_sums(&s, muts, 2.0, b), 0);
    for (int g = 0; g < G; g++)
        assert_true(fabs(a[g] - b[g]) <= 1e-9 * fabs(a[g]));
    mf_conv_group_means(films, muts, G, (size_t)W * H, 2.0, a, NULL);
    mf_conv_group_means_sums(&s, muts, 2.0, b);
    for (int g = 0; g < G; g++)
        assert_true(fabs(a[g] - b[g]) <= 1e-9 * fabs(a[g]));
    assert_int_equal(mf_conv_region_means(films, muts, G, W, H, 2.0, NX, NY, gm, merged, sd), 0);
    mf_conv_region_means_sums(&s, muts, 2.0, gm2, merged2, sd2);
    for (int r = 0; r < R; r++) {
        assert_true(fabs(merged[r] - merged2[r]) <= 1e-9 * fabs(merged[r]));
        assert_true(fabs(sd[r] - sd2[r]) <= 1e-9 * fabs(sd[r]) + 1e-15);
        for (int g = 0; g < G; g++)
            assert_true(fabs(gm[g * R + r] - gm2[g * R + r]) <= 1e-9 * fabs(gm[g * R + r]));
    }
    struct mf_conv c1, c2;
    assert_int_equal(mf_conv_init(&c1, G, W, H, T, 8), 0);
    assert_int_equal(mf_conv_init(&c2, G, W, H, T, 8), 0);
    mf_conv_add_batch(&c1, films, muts);
    mf_conv_add_batch_sums(&c2, &s, muts);
    assert_int_equal(c1.batches, 1);
    assert_int_equal(c2.batches, 1);
    for (size_t i = 0; i < (size_t)G * (size_t)c1.tiles * 8; i++)
        assert_true(fabs(c1.series[i] - c2.series[i]) <= 1e-12 * fabs(c1.series[i]) + 1e-300);
    mf_conv_close(&c1);
    mf_conv_close(&c2);
    mf_conv_sums_close(&s);
}

/* The largest pixel's part of the estimate: tiny on a flat noisy image,
 * most of it when one group's splat lit one pixel of a dark image far
 * above its neighbours (the one-pixel highlight whose denominator the
 * window cannot know). */
static void test_conv_error_top_share_finds_a_lone_pixel(void **state)
{
    (void)state;
    enum { G = 16, W = 32, H = 32 };
    static double f[G][3 * W * H];
    const double *films[G];
    uint64_t muts[G];
    struct mf_rng rng;
    mf_rng_seed(&rng, 15, 15);
    for (int lone = 0; lone < 2; lone++) {
        for (int g = 0; g < G; g++) {
            for (int p = 0; p < W * H; p++) {
                double v = lone ? 0.03 * (1.0 + 0.1 * gauss(&rng)) : 1.0 + 0.8 * gauss(&rng);
                if (lone && g == 5 && p == 17 * W + 9)
                    v = 16.0 * 2.7;
                for (int k = 0; k < 3; k++)
                    f[g][3 * p + k] = v;
            }
            films[g] = f[g];
            muts[g] = 1;
        }
        struct mf_conv_look look = {.want = 4};
        double est =
            mf_conv_error(films, muts, G, W, H, 1.0, NULL, NULL, NULL, NULL, NULL, NULL, &look);
        double top = look.top_share;
        printf("%s: estimate %.4g, largest pixel's share %.4f\n", lone ? "lone pixel" : "flat", est,
               top);
        assert_true(est > 0.0 && top >= 0.0 && top <= 1.0);
        if (lone) {
            assert_true(top > 0.9);
            /* Only the lone pixel's own value is too noisy for its D. */
            assert_int_equal(look.found, 1);
            assert_int_equal(look.pixels[0], 17 * W + 9);
        } else {
            assert_true(top < 0.01);
        }
    }
}

/* A second look at the lone pixel of the test above: known to 10 %, it
 * replaces the window's denominator there and nowhere else (the estimate
 * moves by exactly that pixel's two terms); known only to 60 %, it is
 * not used (the estimate is unchanged); far from the image, its view of
 * the pixel's squared error replaces the groups' spread there; at a pixel
 * whose own value is known it is not used. */
static void test_conv_error_second_look_gives_the_pixels_term(void **state)
{
    (void)state;
    enum { G = 16, W = 32, H = 32, P = W * H, LONE = 17 * W + 9 };
    static double f[G][3 * P];
    static float mean[P], var[P];
    const double *films[G];
    uint64_t muts[G];
    struct mf_rng rng;
    mf_rng_seed(&rng, 16, 16);
    double s1 = 0.0, s2 = 0.0;
    for (int g = 0; g < G; g++) {
        for (int p = 0; p < P; p++) {
            double v = p == LONE && g == 5 ? 16.0 * 2.7 : 0.03 * (1.0 + 0.1 * gauss(&rng));
            for (int k = 0; k < 3; k++)
                f[g][3 * p + k] = v;
            if (p == LONE) {
                s1 += v;
                s2 += v * v;
            }
        }
        films[g] = f[g];
        muts[g] = 1;
    }
    for (int p = 0; p < P; p++)
        mean[p] = var[p] = NAN;
    struct mf_conv_look none = {0}, look = {.mean = mean, .var = var};
    double est0 =
        mf_conv_error(films, muts, G, W, H, 1.0, NULL, NULL, NULL, NULL, NULL, NULL, &none);
    double lone_var = (s2 - s1 * s1 / G) / (G - 1) / G; /* the pixel's SE^2 */
    mean[LONE] = 2.7f;
    var[LONE] = (float)(0.6 * 0.6 * 2.7 * 2.7);
    double vague =
        mf_conv_error(films, muts, G, W, H, 1.0, NULL, NULL, NULL, NULL, NULL, NULL, &look);
    assert_true(vague == est0);
    var[LONE] = (float)(0.1 * 0.1 * 2.7 * 2.7);
    double est1 =
        mf_conv_error(films, muts, G, W, H, 1.0, NULL, NULL, NULL, NULL, NULL, NULL, &look);
    double d2 = (double)mean[LONE] * (double)mean[LONE] - (double)var[LONE];
    double with_look = lone_var / (d2 + 0.01), with_window = none.top_share * est0 * P;
    printf("estimate %.5g without the look, %.5g with it; the pixel's term %.4g -> %.4g\n", est0,
           est1, with_window, with_look);
    assert_true(with_window > 10.0 * with_look);
    assert_true(fabs((est0 - est1) * P - (with_window - with_look)) < 1e-9 * est0 * P);
    /* A look far from the image: its view of the squared error, larger
     * than the groups' spread, becomes the numerator. */
    mean[LONE] = 8.0f;
    var[LONE] = (float)(0.1 * 0.1 * 8.0 * 8.0);
    double est2 =
        mf_conv_error(films, muts, G, W, H, 1.0, NULL, NULL, NULL, NULL, NULL, NULL, &look);
    double lum = s1 / G, dm = lum - 8.0, seen = dm * dm - (double)var[LONE];
    d2 = 64.0 - (double)var[LONE];
    printf("a look at 8 against the image's %.4g: error^2 %.4g seen, %.4g from the spread\n", lum,
           seen, lone_var);
    assert_true(seen > 2.0 * lone_var);
    assert_true(fabs((est0 - est2) * P - (with_window - seen / (d2 + 0.01))) < 1e-9 * est0 * P);
    /* A look at a pixel the chains know to 10 % changes nothing. */
    mean[0] = 5.0f;
    var[0] = 0.01f;
    assert_true(mf_conv_error(films, muts, G, W, H, 1.0, NULL, NULL, NULL, NULL, NULL, NULL,
                              &look) == est2);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_rhat_toy_local_mutation_is_caught),
        cmocka_unit_test(test_rhat_toy_mixed_mutation_converges),
        cmocka_unit_test(test_rhat_iid_and_shifted),
        cmocka_unit_test(test_rhat_group_error_and_tiles),
        cmocka_unit_test(test_dist_known_values),
        cmocka_unit_test(test_rhat_null_bound_matches_simulation),
        cmocka_unit_test(test_conv_flags_null_and_stuck),
        cmocka_unit_test(test_conv_error_denominator_is_not_the_noisy_pixel),
        cmocka_unit_test(test_conv_error_jackknife_matches_the_spread),
        cmocka_unit_test(test_conv_region_means_show_where_groups_disagree),
        cmocka_unit_test(test_conv_sums_match_the_film_passes),
        cmocka_unit_test(test_conv_error_top_share_finds_a_lone_pixel),
        cmocka_unit_test(test_conv_error_second_look_gives_the_pixels_term),
        cmocka_unit_test(test_conv_error_threads_give_the_same_numbers),
        cmocka_unit_test(test_rhat_and_error_keep_their_old_numbers),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
