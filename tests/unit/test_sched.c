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

/* Issue 11, L3: a worker cannot skip its sequence to UINT64_MAX (every
 * later delta would look like a duplicate) nor claim more mutations than
 * its chains can make. */
static void sequence_jumps_and_implausible_mutations_are_refused(void **state)
{
    (void)state;
    struct mf_sched_job j;
    assert_int_equal(mf_sched_job_init(&j, 2, 2, 2, 1), 0);
    float rgb[12] = {0};
    struct mf_lease *l = &j.lease[0];
    mf_sched_issue(&j, l, 3, 0.0, 1.0);
    struct mf_delta jump = delta(l, l->epoch, UINT64_MAX, rgb, 12);
    assert_int_equal(mf_sched_merge(&j, &jump, 3), MF_MERGE_IMPLAUSIBLE);
    struct mf_delta two = delta(l, l->epoch, 2, rgb, 12);
    assert_int_equal(mf_sched_merge(&j, &two, 3), MF_MERGE_IMPLAUSIBLE);
    struct mf_delta many = delta(l, l->epoch, 1, rgb, 12);
    many.mutations = UINT64_MAX;
    many.max_mutations = 1000;
    assert_int_equal(mf_sched_merge(&j, &many, 3), MF_MERGE_IMPLAUSIBLE);
    struct mf_delta one = delta(l, l->epoch, 1, rgb, 12);
    one.max_mutations = 1000;
    one.now = 4.0;
    assert_int_equal(mf_sched_merge(&j, &one, 3), MF_MERGE_APPLIED);
    assert_int_equal(j.mutations[0], 10);
    assert_true(l->heard_at == 4.0);
    assert_int_equal(j.counts.implausible, 3);
    mf_sched_job_close(&j);
}

/* Issue 11, H6: a lease that keeps coming back unrendered fails its job
 * after MF_SCHED_MAX_REFUSALS refusals in a row; a delta in between
 * starts the count again. */
static void a_lease_refused_again_and_again_fails_the_job(void **state)
{
    (void)state;
    struct mf_sched_job j;
    assert_int_equal(mf_sched_job_init(&j, 2, 2, 2, 1), 0);
    float rgb[12] = {0};
    struct mf_lease *l = &j.lease[1];
    mf_sched_issue(&j, l, 1, 0.0, 1.0);
    assert_int_equal(mf_sched_refuse(&j, l), 0);
    assert_int_equal(l->worker, -1);
    mf_sched_issue(&j, l, 2, 0.0, 1.0);
    struct mf_delta d = delta(l, l->epoch, 1, rgb, 12);
    assert_int_equal(mf_sched_merge(&j, &d, 2), MF_MERGE_APPLIED);
    for (int k = 1; k < MF_SCHED_MAX_REFUSALS; k++) {
        mf_sched_issue(&j, l, k, 0.0, 1.0);
        assert_int_equal(mf_sched_refuse(&j, l), 0);
    }
    mf_sched_issue(&j, l, 1, 0.0, 1.0);
    assert_int_equal(mf_sched_refuse(&j, l), 1);
    assert_int_equal(j.counts.refused, MF_SCHED_MAX_REFUSALS + 1);
    mf_sched_job_close(&j);
}

/* A sparse delta adds its rectangles only, once; one rectangle outside
 * the film or with a non-finite value refuses the whole delta. */
static void sparse_deltas_apply_whole_or_not_at_all(void **state)
{
    (void)state;
    struct mf_sched_job j;
    assert_int_equal(mf_sched_job_init(&j, 1, 5, 3, 1), 0);
    struct mf_lease *l = mf_sched_find(&j, 1);
    mf_sched_issue(&j, l, 3, 0.0, 1.0);
    float a[2 * 2 * 3], b[1 * 3 * 3];
    for (int i = 0; i < 12; i++)
        a[i] = 1.0f;
    for (int i = 0; i < 9; i++)
        b[i] = 2.0f;
    struct mf_delta_patch ok[] = {{0, 0, 2, 2, a}, {4, 0, 1, 3, b}};
    struct mf_delta d = delta(l, l->epoch, 1, NULL, 0);
    d.patches = ok;
    d.patch_count = 2;
    assert_int_equal(mf_sched_merge(&j, &d, 3), MF_MERGE_APPLIED);
    assert_int_equal(mf_sched_merge(&j, &d, 3), MF_MERGE_DUPLICATE);
    const double *rgb = j.film[0].rgb;
    assert_true(rgb[0] == 1.0 && rgb[(1 * 5 + 1) * 3 + 2] == 1.0);
    assert_true(rgb[(2 * 5 + 4) * 3] == 2.0 && rgb[2 * 3] == 0.0 && rgb[(2 * 5 + 0) * 3] == 0.0);
    assert_int_equal(j.mutations[0], 10);

    struct mf_delta_patch outside[] = {{0, 0, 2, 2, a}, {4, 1, 1, 3, b}};
    d = delta(l, l->epoch, 2, NULL, 0);
    d.patches = outside;
    d.patch_count = 2;
    assert_int_equal(mf_sched_merge(&j, &d, 3), MF_MERGE_MALFORMED);
    outside[1] = (struct mf_delta_patch){-1, 0, 1, 3, b};
    assert_int_equal(mf_sched_merge(&j, &d, 3), MF_MERGE_MALFORMED);
    b[4] = 1.0f / 0.0f;
    d.patches = ok;
    assert_int_equal(mf_sched_merge(&j, &d, 3), MF_MERGE_MALFORMED);
    assert_true(rgb[0] == 1.0);
    assert_int_equal(j.mutations[0], 10);
    /* No rectangles at all: only the mutations. */
    d.patch_count = 0;
    assert_int_equal(mf_sched_merge(&j, &d, 3), MF_MERGE_APPLIED);
    assert_true(rgb[0] == 1.0);
    assert_int_equal(j.mutations[0], 20);
    mf_sched_job_close(&j);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(deltas_apply_once_and_old_epochs_are_rejected),
        cmocka_unit_test(renewals_keep_a_lease),
        cmocka_unit_test(sequence_jumps_and_implausible_mutations_are_refused),
        cmocka_unit_test(a_lease_refused_again_and_again_fails_the_job),
        cmocka_unit_test(sparse_deltas_apply_whole_or_not_at_all),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
