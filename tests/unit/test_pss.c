/* The primary sample space state and systematic resampling. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>

#include <cmocka.h>

#include "base/rng.h"
#include "engine/pool.h"
#include "render/pss.h"

static float next(struct mf_pss *p, enum mf_stream s)
{
    return mf_sampler_next(&p->base, s);
}

static void test_pss_replays_start_and_restores_on_reject(void **state)
{
    (void)state;
    struct mf_pss_options o;
    mf_pss_options_init(&o);
    struct mf_pss a, b;
    mf_pss_init(&a, &o, 77);
    mf_pss_init(&b, &o, 77);
    float first[3][5];
    for (int s = 0; s < 3; s++)
        for (int i = 0; i < 5; i++)
            first[s][i] = next(&a, (enum mf_stream)s);
    /* Same key, same reading order: the same numbers (a replay). */
    for (int s = 0; s < 3; s++)
        for (int i = 0; i < 5; i++)
            assert_true(next(&b, (enum mf_stream)s) == first[s][i]);
    /* Rewinding without a new iteration reads the same state again. */
    mf_pss_rewind(&a);
    for (int i = 0; i < 5; i++)
        assert_true(next(&a, MF_STREAM_CAMERA) == first[0][i]);
    /* A small step moves each read coordinate a little; reject restores. */
    for (int it = 0; it < 200; it++) {
        int large = mf_pss_start_iteration(&a);
        for (int i = 0; i < 5; i++) {
            float v = next(&a, MF_STREAM_CAMERA);
            assert_true(v >= 0.0f && v < 1.0f);
            if (!large) {
                float d = fabsf(v - first[0][i]);
                d = fminf(d, 1.0f - d); /* wrapped distance */
                assert_true(d <= 1.0f / 64.0f + 1e-6f);
            }
        }
        /* A coordinate read for the first time in this iteration (light 7). */
        next(&a, MF_STREAM_LIGHT);
        mf_pss_reject(&a);
        mf_pss_rewind(&a);
        for (int i = 0; i < 5; i++)
            assert_true(next(&a, MF_STREAM_CAMERA) == first[0][i]);
    }
    mf_pss_close(&a);
    mf_pss_close(&b);
}

/* Numbers the path does not use are passed over: a new state draws them in
 * their turn all the same (a pool sample replays whatever the path uses),
 * and a step leaves them as they were. */
static void test_pss_unused_numbers_are_passed_over(void **state)
{
    (void)state;
    struct mf_pss_options o;
    mf_pss_options_init(&o);
    o.p_large = 0.0f;
    struct mf_pss a, b;
    mf_pss_init(&a, &o, 91);
    mf_pss_init(&b, &o, 91);
    float all[4], some[4], again[4];
    mf_sampler_next_n(&a.base, MF_STREAM_CAMERA, all, 4);
    mf_sampler_next_used(&b.base, MF_STREAM_CAMERA, some, 4, 0x5u);
    assert_true(some[0] == all[0] && some[2] == all[2]);
    assert_true(some[1] == 0.5f && some[3] == 0.5f);
    for (int it = 0; it < 20; it++) {
        assert_int_equal(mf_pss_start_iteration(&b), 0);
        mf_sampler_next_used(&b.base, MF_STREAM_CAMERA, some, 4, 0x5u);
        mf_pss_accept(&b);
    }
    /* Coordinates 1 and 3 were never stepped: an iteration that does not
     * read them and is rejected leaves them at their start values. */
    mf_pss_start_iteration(&b);
    mf_sampler_next_used(&b.base, MF_STREAM_CAMERA, some, 4, 0x5u);
    mf_pss_reject(&b);
    const struct mf_pss_coord *x = b.s[MF_STREAM_CAMERA].x;
    assert_true(x[1].value == all[1] && x[3].value == all[3]);
    assert_true(x[0].value != all[0] && x[2].value != all[2]);
    /* Read at last, each is drawn afresh: the current state's path does not
     * use them. Over many such reads (each rejected, so that all start from
     * the same state) they land anywhere, not within a small step of where
     * they were left: about 2/64 of them within 1/64. */
    enum { N = 4000 };
    int near = 0;
    for (int it = 0; it < N; it++) {
        assert_int_equal(mf_pss_start_iteration(&b), 0);
        mf_pss_rewind(&b);
        mf_sampler_next_n(&b.base, MF_STREAM_CAMERA, again, 4);
        for (int i = 1; i < 4; i += 2) {
            float d = fabsf(again[i] - all[i]);
            near += fminf(d, 1.0f - d) <= 1.0f / 64.0f;
        }
        mf_pss_reject(&b);
    }
    double e = 2.0 * N * (2.0 / 64.0);
    assert_true(fabs(near - e) < 5.0 * sqrt(e));
    mf_pss_close(&a);
    mf_pss_close(&b);
}

/* A two-number path whose first number u picks a branch among 16 strips:
 * on an even strip (A) the path ends with f = 1 and passes over its second
 * number v; on an odd one (B) it reads v, and f = 4 on v's even strips and
 * 1/4 on its odd ones. *in_b and *v_even describe the evaluated path. */
static double toy_eval(struct mf_pss *p, int *in_b, int *v_even)
{
    mf_pss_rewind(p);
    float u = next(p, MF_STREAM_CAMERA), v;
    *in_b = (int)(u * 16.0f) & 1;
    mf_sampler_next_used(&p->base, MF_STREAM_CAMERA, &v, 1, *in_b ? 1u : 0u);
    *v_even = !((int)(v * 16.0f) & 1);
    return *in_b ? (*v_even ? 4.0 : 0.25) : 1.0;
}

/* Metropolis on the toy path with the PSS's mutations: the time spent on A
 * must be its share of the integral of f, 0.5 / (0.5 + 0.5 * 2.125), and
 * in B the share of v's even strips 2 / 2.125. A chain that left B with v
 * in a bright strip more often than not (4 times in 5: the exit is
 * accepted with min(1, 1 / f)) and came back with a small step from there
 * would have its way back in accepted 0.85 of the time instead of 0.625,
 * and stay in B too long: v must be drawn afresh on the way in. Batch
 * means of 64 batches, each within 5 standard errors. */
static void check_toy_chain(float p_large, uint64_t key)
{
    enum { BATCHES = 64, PER = 1 << 16 };
    struct mf_pss_options o;
    mf_pss_options_init(&o);
    o.p_large = p_large;
    struct mf_pss a;
    mf_pss_init(&a, &o, key);
    struct mf_rng rng;
    mf_rng_seed(&rng, key, 7u);
    int in_b, v_even, cur_b, cur_even;
    double cur = toy_eval(&a, &cur_b, &cur_even);
    double frac_a[BATCHES], frac_even[BATCHES];
    for (int k = 0; k < BATCHES; k++) {
        long n_a = 0, n_even = 0;
        for (int i = 0; i < PER; i++) {
            mf_pss_start_iteration(&a);
            double f = toy_eval(&a, &in_b, &v_even);
            if ((double)mf_rng_next_float(&rng) < f / cur) {
                mf_pss_accept(&a);
                cur = f;
                cur_b = in_b;
                cur_even = v_even;
            } else {
                mf_pss_reject(&a);
            }
            n_a += !cur_b;
            n_even += cur_b && cur_even;
        }
        frac_a[k] = (double)n_a / PER;
        frac_even[k] = (double)n_even / (double)(PER - n_a);
    }
    const double want[2] = {0.5 / 1.5625, 2.0 / 2.125};
    const double *got[2] = {frac_a, frac_even};
    for (int j = 0; j < 2; j++) {
        double m = 0.0, v = 0.0;
        for (int k = 0; k < BATCHES; k++)
            m += got[j][k] / BATCHES;
        for (int k = 0; k < BATCHES; k++)
            v += (got[j][k] - m) * (got[j][k] - m) / (BATCHES - 1);
        double se = sqrt(v / BATCHES);
        printf("p_large %.2f: %s %.5f +- %.5f (want %.5f)\n", (double)p_large,
               j == 0 ? "time on A" : "even v in B", m, se, want[j]);
        assert_true(fabs(m - want[j]) < 5.0 * se);
    }
    mf_pss_close(&a);
}

static void test_pss_chain_keeps_its_target_when_a_number_goes_unused(void **state)
{
    (void)state;
    check_toy_chain(0.0f, 21);
    check_toy_chain(0.3f, 22);
}

static void test_pss_accepted_large_step_refreshes_unread(void **state)
{
    (void)state;
    struct mf_pss_options o;
    mf_pss_options_init(&o);
    o.p_large = 1.0f;
    struct mf_pss a;
    mf_pss_init(&a, &o, 5);
    float x0 = next(&a, MF_STREAM_CAMERA), y0 = next(&a, MF_STREAM_CAMERA);
    assert_int_equal(mf_pss_start_iteration(&a), 1);
    float x1 = next(&a, MF_STREAM_CAMERA);
    mf_pss_accept(&a);
    assert_true(x1 != x0);
    /* The second coordinate was not read during the large step, yet after
     * its acceptance it must not keep its old value. */
    mf_pss_start_iteration(&a);
    mf_pss_rewind(&a);
    next(&a, MF_STREAM_CAMERA);
    float y2 = next(&a, MF_STREAM_CAMERA);
    assert_true(y2 != y0);
    mf_pss_close(&a);
}

/* Small steps of one coordinate, each rejected so that all start from the
 * same point: the direction is up or down with probability 1/2, and the
 * size is log-uniform between s1 and s2 in each direction (checked in 8
 * bins of log size a direction, each within 5 sigma of n / 16), for the
 * default sizes and other ones. With
 * s2 = 1 (outside the fast exponential's range) a step and its reverse land
 * on the same wrapped displacement, so only the direction is checked. */
static void check_kelemen_steps(float s1, float s2, int sizes)
{
    enum { N = 40000, BINS = 8 };
    struct mf_pss_options o;
    mf_pss_options_init(&o);
    o.p_large = 0.0f;
    o.s1 = s1;
    o.s2 = s2;
    struct mf_pss a;
    mf_pss_init(&a, &o, 11);
    float v0 = next(&a, MF_STREAM_CAMERA);
    int up = 0, bins[2][BINS] = {{0}}; /* per direction: down, up */
    double span = log((double)s2 / (double)s1);
    for (int i = 0; i < N; i++) {
        assert_int_equal(mf_pss_start_iteration(&a), 0);
        float v = next(&a, MF_STREAM_CAMERA);
        assert_true(v >= 0.0f && v < 1.0f);
        double d = (double)v - (double)v0;
        d = d > 0.5 ? d - 1.0 : (d < -0.5 ? d + 1.0 : d);
        up += d > 0.0;
        if (sizes) {
            /* Rounding of v0 + d moves the size by ulps of v0. */
            double x = log(fabs(d) / (double)s1) / span;
            assert_true(x > -1e-3 && x < 1.0 + 1e-3);
            int k = (int)(x * BINS);
            bins[d > 0.0][k < 0 ? 0 : (k >= BINS ? BINS - 1 : k)]++;
        }
        mf_pss_reject(&a);
    }
    assert_true(fabs(up - N / 2.0) < 5.0 * sqrt(N / 4.0));
    /* Sizes log-uniform in each direction alike: size and direction are
     * independent (a size that depended on the direction would make the
     * kernel asymmetric although both marginals looked right). */
    double e = (double)N / (2 * BINS), sd = sqrt(e * (1.0 - 1.0 / (2 * BINS)));
    for (int k = 0; k < BINS && sizes; k++)
        for (int dir = 0; dir < 2; dir++)
            assert_true(fabs(bins[dir][k] - e) < 5.0 * sd);
    mf_pss_close(&a);
}

static void test_pss_kelemen_step_is_symmetric_and_log_uniform(void **state)
{
    (void)state;
    /* The default ratio, at any step scale, takes its sizes from the
     * table; another ratio computes them. Both are checked below. */
    struct mf_pss_options o;
    mf_pss_options_init(&o);
    struct mf_pss a;
    for (int k = 0; k < 3; k++) {
        mf_pss_scale_steps(&o, k == 0 ? 1.0f : (k == 1 ? 0.25f : 3.0f));
        mf_pss_init(&a, &o, 1);
        assert_non_null(a.kelemen_sizes);
        mf_pss_close(&a);
    }
    o.s1 = 0.003f;
    o.s2 = 0.4f;
    mf_pss_init(&a, &o, 1);
    assert_null(a.kelemen_sizes);
    mf_pss_close(&a);
    check_kelemen_steps(1.0f / 1024.0f, 1.0f / 64.0f, 1);
    check_kelemen_steps(4.0f / 1024.0f, 4.0f / 64.0f, 1);
    check_kelemen_steps(0.003f, 0.4f, 1);
    check_kelemen_steps(0.001f, 1.0f, 0);
}

/* Over many xi, each index gets M w / sum w chains on average, and zero
 * weights never get one. */
static void test_pss_systematic_resampling_counts(void **state)
{
    (void)state;
    enum { N = 7, M = 10, TRIALS = 20000 };
    const double w[N] = {0.5, 0.0, 2.0, 0.1, 0.0, 3.3, 1.1};
    double total = 0.0, counts[N] = {0};
    for (int i = 0; i < N; i++)
        total += w[i];
    uint64_t out[M];
    for (int t = 0; t < TRIALS; t++) {
        double xi = (t + 0.5) / TRIALS;
        assert_int_equal(mf_pool_resample(w, N, M, xi, out), 0);
        for (int k = 0; k < M; k++) {
            assert_true(out[k] < N);
            assert_true(w[out[k]] > 0.0);
            if (k > 0)
                assert_true(out[k] >= out[k - 1]);
            counts[out[k]] += 1.0;
        }
        /* Each index gets floor or ceil of M w / sum w. */
        int per[N] = {0};
        for (int k = 0; k < M; k++)
            per[out[k]]++;
        for (int i = 0; i < N; i++) {
            double e = M * w[i] / total;
            assert_true(per[i] >= (int)floor(e) && per[i] <= (int)ceil(e));
        }
    }
    for (int i = 0; i < N; i++) {
        double e = M * w[i] / total;
        assert_true(fabs(counts[i] / TRIALS - e) < 1e-3);
    }
    double zero[3] = {0, 0, 0};
    assert_int_not_equal(mf_pool_resample(zero, 3, 2, 0.5, out), 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_pss_replays_start_and_restores_on_reject),
        cmocka_unit_test(test_pss_unused_numbers_are_passed_over),
        cmocka_unit_test(test_pss_accepted_large_step_refreshes_unread),
        cmocka_unit_test(test_pss_chain_keeps_its_target_when_a_number_goes_unused),
        cmocka_unit_test(test_pss_kelemen_step_is_symmetric_and_log_uniform),
        cmocka_unit_test(test_pss_systematic_resampling_counts),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
