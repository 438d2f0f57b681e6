/* Leases and the merge, without sockets: a delta is applied once, a delta
 * from a lease's earlier holder (an old epoch) is rejected, and a lease
 * whose holder stops renewing is freed for re-issue. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>

#include <cmocka.h>

#include "sched.h"

static struct mf_delta delta(const struct mf_lease *l, uint64_t epoch, uint64_t seq,
                             const float *rgb, size_t n)
{
    struct mf_delta d = {0};
    d.lease = l->id;
    d.epoch = epoch;
    d.sequence = seq;
    d.mutations = 10;
    d.rgb = rgb;
    d.floats = n;
    return d;
}

static void deltas_apply_once_and_old_epochs_are_rejected(void **state)
{
    (void)state;
    struct mf_sched_job j;
    assert_int_equal(mf_sched_job_init(&j, 4, 2, 2, 100), 0);
    float rgb[12];
    for (int i = 0; i < 12; i++)
        rgb[i] = 0.5f;
    struct mf_lease *l = mf_sched_find(&j, 102);
    assert_non_null(l);
    assert_int_equal(l->group, 2);
    assert_null(mf_sched_find(&j, 104));
    mf_sched_issue(&j, l, 7, 0.0, 1.0);
    struct mf_delta d1 = delta(l, l->epoch, 1, rgb, 12);
    assert_int_equal(mf_sched_merge(&j, &d1, 7), MF_MERGE_APPLIED);
    /* The same delta again (a resend): ignored. */
    assert_int_equal(mf_sched_merge(&j, &d1, 7), MF_MERGE_DUPLICATE);
    assert_true(j.film[2].rgb[0] == 0.5);
    assert_int_equal(j.mutations[2], 10);
    /* Another worker's delta for the same lease: stale. */
    struct mf_delta d2 = delta(l, l->epoch, 2, rgb, 12);
    assert_int_equal(mf_sched_merge(&j, &d2, 8), MF_MERGE_STALE);
    /* The holder goes silent; the lease moves to worker 8 with a new epoch. */
    uint64_t old = l->epoch;
    int prev[4];
    assert_int_equal(mf_sched_expire(&j, 0.5, prev), 0);
    assert_int_equal(mf_sched_expire(&j, 2.0, prev), 1);
    assert_int_equal(prev[0], 7);
    mf_sched_issue(&j, l, 8, 2.0, 1.0);
    assert_true(l->epoch > old);
    /* The old holder wakes up and sends what it rendered: rejected. */
    struct mf_delta late = delta(l, old, 2, rgb, 12);
    assert_int_equal(mf_sched_merge(&j, &late, 7), MF_MERGE_STALE);
    assert_int_equal(mf_sched_renew(&j, l->id, old, 7, 2.1, 1.0), 0);
    /* The new holder's sequence starts again at 1. */
    struct mf_delta d3 = delta(l, l->epoch, 1, rgb, 12);
    assert_int_equal(mf_sched_merge(&j, &d3, 8), MF_MERGE_APPLIED);
    assert_true(j.film[2].rgb[0] == 1.0);
    assert_int_equal(j.mutations[2], 20);
    /* Wrong size and non-finite films are refused whole. */
    struct mf_delta bad = delta(l, l->epoch, 2, rgb, 9);
    assert_int_equal(mf_sched_merge(&j, &bad, 8), MF_MERGE_MALFORMED);
    rgb[5] = 1.0f / 0.0f;
    struct mf_delta inf = delta(l, l->epoch, 3, rgb, 12);
    assert_int_equal(mf_sched_merge(&j, &inf, 8), MF_MERGE_MALFORMED);
    assert_true(j.film[2].rgb[5] == 1.0);
    assert_int_equal(j.counts.applied, 2);
    assert_int_equal(j.counts.stale, 2);
    assert_int_equal(j.counts.duplicates, 1);
    assert_int_equal(j.counts.reissued, 1);
    assert_int_equal(j.counts.malformed, 2);
    mf_sched_job_close(&j);
}

static void renewals_keep_a_lease(void **state)
{
    (void)state;
    struct mf_sched_job j;
    assert_int_equal(mf_sched_job_init(&j, 2, 1, 1, 1), 0);
    mf_sched_issue(&j, &j.lease[0], 3, 0.0, 1.0);
    for (int k = 1; k <= 10; k++)
        assert_int_equal(mf_sched_renew(&j, 1, j.lease[0].epoch, 3, 0.5 * k, 1.0), 1);
    assert_int_equal(mf_sched_expire(&j, 5.9, NULL), 0);
    assert_int_equal(mf_sched_expire(&j, 6.1, NULL), 1);
    assert_int_equal(j.lease[0].worker, -1);
    mf_sched_job_close(&j);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(deltas_apply_once_and_old_epochs_are_rejected),
        cmocka_unit_test(renewals_keep_a_lease),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
