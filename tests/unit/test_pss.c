/* The primary sample space state and systematic resampling. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>

#include <cmocka.h>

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
        cmocka_unit_test(test_pss_accepted_large_step_refreshes_unread),
        cmocka_unit_test(test_pss_systematic_resampling_counts),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
