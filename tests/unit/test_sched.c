/* Leases and the merge, without sockets: a delta is applied once, a delta
 * from a lease's earlier holder (an old epoch) is rejected, and a lease
 * whose holder stops renewing is freed for re-issue. Leases are slices of
 * a group's chains: the slices cover each group's chains once, a group's
 * film is the sum of its slices', and the policy gives every worker a
 * lease while there are chains for them. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "base/error.h"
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
    assert_int_equal(mf_sched_job_init(&j, 4, 4, 2, 2, 1, 100), 0);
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
    assert_int_equal(mf_sched_job_init(&j, 2, 2, 1, 1, 1, 1), 0);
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
    assert_int_equal(mf_sched_job_init(&j, 2, 2, 2, 2, 1, 1), 0);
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
    assert_int_equal(mf_sched_job_init(&j, 2, 2, 2, 2, 1, 1), 0);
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

/* Every chain of the job is in exactly one live (not retired) lease, of
 * the group k mod groups. */
static void assert_cover(struct mf_sched_job *j)
{
    int *seen = calloc((size_t)j->chains, sizeof(*seen));
    assert_non_null(seen);
    for (size_t i = 0; i < j->lease_count; i++) {
        const struct mf_lease *l = &j->lease[i];
        assert_true(l->id == j->first_id + i);
        if (l->retired)
            continue;
        assert_true(l->count >= 1);
        for (int c = 0; c < l->count; c++) {
            int k = mf_sched_chain(j, l, c);
            assert_true(k >= 0 && k < j->chains);
            assert_int_equal(k % j->groups, l->group);
            seen[k]++;
        }
    }
    for (int k = 0; k < j->chains; k++)
        assert_int_equal(seen[k], 1);
    assert_true(j->lease_count <= mf_sched_id_span(j->chains));
    free(seen);
}

static void slices_follow_the_connected_cores(void **state)
{
    (void)state;
    assert_int_equal(mf_sched_slices(16, 256, 0), 1);
    assert_int_equal(mf_sched_slices(16, 256, 8), 1);
    assert_int_equal(mf_sched_slices(16, 256, 9), 2);
    assert_int_equal(mf_sched_slices(16, 256, 24), 4);
    assert_int_equal(mf_sched_slices(8, 256, 24), 8);
    assert_int_equal(mf_sched_slices(8, 256, 48), 16);
    /* Never more slices than a group has chains. */
    assert_int_equal(mf_sched_slices(8, 16, 1000), 2);
    assert_int_equal(mf_sched_slices(8, 20, 1000), 3);
}

static void slices_cover_each_groups_chains_once(void **state)
{
    (void)state;
    const int chains[] = {8, 100, 256, 257};
    for (size_t t = 0; t < sizeof(chains) / sizeof(chains[0]); t++)
        for (unsigned cores = 1; cores <= 300; cores += 37) {
            struct mf_sched_job j;
            int k = mf_sched_slices(8, chains[t], cores);
            assert_int_equal(mf_sched_job_init(&j, 8, chains[t], 1, 1, k, 1000), 0);
            assert_cover(&j);
            /* Splitting, again and again, keeps the cover. */
            for (int round = 0; round < 40; round++) {
                size_t i = (size_t)(round * 7919) % j.lease_count;
                if (!j.lease[i].retired && j.lease[i].count >= 2)
                    assert_int_equal(mf_sched_split(&j, &j.lease[i]), 0);
            }
            assert_cover(&j);
            mf_sched_job_close(&j);
        }
}

static void a_groups_film_is_the_sum_of_its_slices(void **state)
{
    (void)state;
    struct mf_sched_job j;
    /* 2 groups of 4 chains, 4 slices each: 8 leases of one chain. */
    assert_int_equal(mf_sched_job_init(&j, 2, 8, 2, 2, 4, 1), 0);
    assert_int_equal(j.lease_count, 8);
    float rgb[12];
    double want[2] = {0, 0};
    uint64_t muts[2] = {0, 0};
    for (size_t i = 0; i < j.lease_count; i++) {
        struct mf_lease *l = &j.lease[i];
        mf_sched_issue(&j, l, (int)i, 0.0, 1.0);
        for (int p = 0; p < 12; p++)
            rgb[p] = 0.25f * (float)(i + 1);
        struct mf_delta d = delta(l, l->epoch, 1, rgb, 12);
        d.mutations = i + 1;
        assert_int_equal(mf_sched_merge(&j, &d, (int)i), MF_MERGE_APPLIED);
        want[l->group] += 0.25 * (double)(i + 1);
        muts[l->group] += i + 1;
    }
    for (int g = 0; g < 2; g++) {
        for (int p = 0; p < 12; p++)
            assert_true(j.film[g].rgb[p] == want[g]);
        assert_int_equal(j.mutations[g], muts[g]);
    }
    /* One slice's delta leaves the other group alone. */
    struct mf_lease *l = &j.lease[0];
    struct mf_delta d = delta(l, l->epoch, 2, rgb, 12);
    assert_int_equal(mf_sched_merge(&j, &d, 0), MF_MERGE_APPLIED);
    assert_true(j.film[1].rgb[0] == want[1]);
    mf_sched_job_close(&j);
}

static void a_refused_expired_or_split_slice_is_issued_again(void **state)
{
    (void)state;
    struct mf_sched_job j;
    assert_int_equal(mf_sched_job_init(&j, 2, 8, 1, 1, 1, 1), 0);
    assert_int_equal(j.lease_count, 2);
    float rgb[3] = {1, 1, 1};
    struct mf_lease *l = mf_sched_next_free(&j);
    assert_ptr_equal(l, &j.lease[0]);
    mf_sched_issue(&j, l, 1, 0.0, 1.0);
    mf_sched_issue(&j, &j.lease[1], 2, 0.0, 1.0);
    assert_null(mf_sched_next_free(&j));
    /* Refused: free again, and its next issue has a new epoch. */
    assert_int_equal(mf_sched_refuse(&j, l), 0);
    assert_ptr_equal(mf_sched_next_free(&j), l);
    mf_sched_issue(&j, l, 3, 0.0, 1.0);
    assert_int_equal(l->epoch, 2);
    /* Expired: the same. */
    assert_int_equal(mf_sched_renew(&j, j.lease[1].id, j.lease[1].epoch, 2, 5.0, 1.0), 1);
    int prev[2];
    assert_int_equal(mf_sched_expire(&j, 2.0, prev), 1);
    assert_int_equal(prev[0], 3);
    assert_ptr_equal(mf_sched_next_free(&j), l);
    mf_sched_issue(&j, l, 4, 2.0, 1.0);
    uint64_t parent_epoch = l->epoch, parent_id = l->id;
    struct mf_delta d = delta(l, l->epoch, 1, rgb, 3);
    assert_int_equal(mf_sched_merge(&j, &d, 4), MF_MERGE_APPLIED);
    /* Split: the held lease cannot be; once revoked it retires, and its
     * halves are free, with epochs that continue its own. */
    assert_int_equal(mf_sched_split(&j, l), MF_EINVAL);
    mf_sched_revoke(&j, l);
    assert_int_equal(mf_sched_split(&j, l), 0);
    l = mf_sched_find(&j, parent_id);
    assert_true(l->retired);
    assert_int_equal(j.lease_count, 4);
    assert_int_equal(j.lease[2].count + j.lease[3].count, 4);
    assert_cover(&j);
    /* A late delta of the split lease is stale; its film stays. */
    struct mf_delta late = delta(l, parent_epoch, 2, rgb, 3);
    assert_int_equal(mf_sched_merge(&j, &late, 4), MF_MERGE_STALE);
    assert_true(j.film[0].rgb[0] == 1.0);
    struct mf_lease *a = mf_sched_next_free(&j);
    assert_ptr_equal(a, &j.lease[2]);
    mf_sched_issue(&j, a, 5, 3.0, 1.0);
    assert_int_equal(a->epoch, parent_epoch + 1);
    mf_sched_issue(&j, &j.lease[3], 6, 3.0, 1.0);
    assert_null(mf_sched_next_free(&j));
    /* A frozen (stopping) job issues nothing. */
    mf_sched_revoke(&j, &j.lease[3]);
    j.frozen = 1;
    assert_null(mf_sched_next_free(&j));
    assert_int_equal(j.counts.split, 1);
    assert_int_equal(j.counts.issued, 6);
    assert_int_equal(j.counts.reissued, 2);
    mf_sched_job_close(&j);
}

/* What lease.c does with the policy, without sockets: free leases to the
 * least loaded, then rebalancing steps (move, or split for an idle one). */
static void sim_schedule(struct mf_sched_job *j, struct mf_sched_load *w, size_t n)
{
    struct mf_lease *l;
    while (n > 0 && (l = mf_sched_next_free(j)) != NULL) {
        int e = mf_sched_least_loaded(w, n);
        mf_sched_issue(j, l, w[e].worker, 0.0, 1.0);
        w[e].leases++;
        w[e].chains += l->count;
    }
}

static void sim_rebalance(struct mf_sched_job *j, struct mf_sched_load *w, size_t n)
{
    struct mf_sched_job *jobs[1] = {j};
    struct mf_sched_step st;
    for (int steps = 0; steps < 4096; steps++) {
        enum mf_sched_action a = mf_sched_rebalance_step(w, n, jobs, 1, &st);
        if (a == MF_SCHED_NONE)
            break;
        struct mf_lease *l = &j->lease[st.lease];
        w[st.from].leases--;
        w[st.from].chains -= l->count;
        mf_sched_revoke(j, l);
        if (a == MF_SCHED_SPLIT)
            assert_int_equal(mf_sched_split(j, l), 0);
        sim_schedule(j, w, n);
    }
    /* The load table agrees with what the leases say. */
    struct mf_sched_load *check = calloc(n, sizeof(*check));
    assert_non_null(check);
    memcpy(check, w, n * sizeof(*w));
    mf_sched_count_load(check, n, jobs, 1);
    for (size_t i = 0; i < n; i++) {
        assert_int_equal(check[i].leases, w[i].leases);
        assert_int_equal(check[i].chains, w[i].chains);
    }
    free(check);
}

static void every_worker_gets_a_lease(void **state)
{
    (void)state;
    const int groups = 8, chains = 128;
    const size_t ns[] = {1, 2, 3, 7, 16, 24, 48, 100, 127, 128};
    for (size_t t = 0; t < sizeof(ns) / sizeof(ns[0]); t++) {
        size_t n = ns[t];
        for (int joining = 0; joining < 2; joining++) {
            struct mf_sched_load *w = calloc(n, sizeof(*w));
            assert_non_null(w);
            for (size_t i = 0; i < n; i++)
                w[i] = (struct mf_sched_load){(int)i + 1, 1, 0, 0};
            /* All connected at the start, or one at first and the others
             * joining one by one. */
            size_t at_start = joining ? 1 : n;
            struct mf_sched_job j;
            int k = mf_sched_slices(groups, chains, (unsigned)at_start);
            assert_int_equal(mf_sched_job_init(&j, groups, chains, 1, 1, k, 1), 0);
            sim_schedule(&j, w, at_start);
            for (size_t m = at_start; m <= n; m++)
                sim_rebalance(&j, w, m);
            for (size_t i = 0; i < n; i++)
                assert_true(w[i].leases >= 1);
            assert_cover(&j);
            /* Nobody holds more than about its share plus one lease's worth. */
            for (size_t i = 0; i < n; i++)
                assert_true(w[i].chains <= 2 * (chains / (int)n) + 2);
            mf_sched_job_close(&j);
            free(w);
        }
    }
}

/* lease.c's rebalancing with hand-back: a lease to move or split is asked
 * back and stays its holder's until its last delta; meanwhile it counts
 * for the worker it goes to and is not picked again, so the steps end
 * with every lease asked back at most once; delivered, the moves and
 * splits leave both workers with work. */
static void leases_asked_back_are_not_moved_twice(void **state)
{
    (void)state;
    struct mf_sched_load w[2] = {{1, 1, 0, 0}, {2, 1, 0, 0}};
    struct mf_sched_job j;
    assert_int_equal(mf_sched_job_init(&j, 4, 64, 1, 1, mf_sched_slices(4, 64, 1), 1), 0);
    sim_schedule(&j, w, 1);
    struct mf_sched_job *jobs[1] = {&j};
    struct mf_sched_step st;
    int steps = 0;
    while (mf_sched_rebalance_step(w, 2, jobs, 1, &st) != MF_SCHED_NONE && steps < 100) {
        struct mf_lease *l = &j.lease[st.lease];
        assert_int_equal(l->returning, 0);
        mf_sched_ask_back(
            &j, l, st.action == MF_SCHED_SPLIT ? MF_SCHED_RETURN_SPLIT : MF_SCHED_RETURN_MOVE,
            w[st.to].worker, 0.0);
        w[st.from].leases--;
        w[st.from].chains -= l->count;
        w[st.to].leases++;
        w[st.to].chains += l->count;
        steps++;
    }
    assert_true(steps >= 1 && steps < 100);
    struct mf_sched_load check[2] = {w[0], w[1]};
    mf_sched_count_load(check, 2, jobs, 1);
    for (int i = 0; i < 2; i++) {
        assert_int_equal(check[i].leases, w[i].leases);
        assert_int_equal(check[i].chains, w[i].chains);
    }
    /* The last deltas come: each lease goes where it was asked for. */
    for (size_t i = 0; i < j.lease_count; i++) {
        struct mf_lease *l = &j.lease[i];
        if (!l->returning)
            continue;
        int how = l->returning, to = l->return_to;
        mf_sched_revoke(&j, l);
        assert_int_equal(l->returning, 0);
        if (how == MF_SCHED_RETURN_SPLIT) {
            assert_int_equal(mf_sched_split(&j, l), 0);
            l = &j.lease[j.lease_count - 2];
        }
        mf_sched_issue(&j, l, to, 0.0, 1.0);
    }
    w[0].leases = w[0].chains = w[1].leases = w[1].chains = 0;
    sim_schedule(&j, w, 2);
    mf_sched_count_load(w, 2, jobs, 1);
    assert_true(w[0].leases >= 1 && w[1].leases >= 1);
    assert_int_equal(w[0].chains + w[1].chains, 64);
    assert_cover(&j);
    mf_sched_job_close(&j);
}

/* A worker with more cores takes proportionally more chains, and one that
 * leaves has its leases go to the others. */
static void loads_are_weighted_by_cores_and_survive_a_leaver(void **state)
{
    (void)state;
    struct mf_sched_load w[3] = {{1, 1, 0, 0}, {2, 1, 0, 0}, {3, 4, 0, 0}};
    struct mf_sched_job j;
    int k = mf_sched_slices(8, 192, 6);
    assert_int_equal(mf_sched_job_init(&j, 8, 192, 1, 1, k, 1), 0);
    sim_schedule(&j, w, 3);
    sim_rebalance(&j, w, 3);
    assert_true(w[2].chains >= 3 * w[0].chains);
    assert_true(w[2].chains >= 3 * w[1].chains);
    /* Worker 3 leaves: its leases are free and go to the other two. */
    for (size_t i = 0; i < j.lease_count; i++)
        if (j.lease[i].worker == 3)
            mf_sched_revoke(&j, &j.lease[i]);
    w[2].leases = w[2].chains = 0;
    sim_schedule(&j, w, 2);
    assert_int_equal(w[0].chains + w[1].chains, 192);
    assert_true(abs(w[0].chains - w[1].chains) <= 192 / (8 * k) + 1);
    mf_sched_job_close(&j);
}

/* A sparse delta adds its rectangles only, once; one rectangle outside
 * the film or with a non-finite value refuses the whole delta. */
static void sparse_deltas_apply_whole_or_not_at_all(void **state)
{
    (void)state;
    struct mf_sched_job j;
    assert_int_equal(mf_sched_job_init(&j, 1, 1, 5, 3, 1, 1), 0);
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

/* The merge in three steps (the coordinator adds films on its thread
 * pool): admission moves the sequence on at once, so the same delta is
 * never admitted twice while its film is being added; a malformed film
 * adds nothing, and nothing is counted until the commit. */
static void admitted_deltas_are_counted_only_when_committed(void **state)
{
    (void)state;
    struct mf_sched_job j;
    assert_int_equal(mf_sched_job_init(&j, 1, 1, 5, 3, 1, 1), 0);
    struct mf_lease *l = mf_sched_find(&j, 1);
    mf_sched_issue(&j, l, 3, 0.0, 1.0);
    float a[2 * 2 * 3];
    for (int i = 0; i < 12; i++)
        a[i] = 1.0f;
    struct mf_delta_patch ok[] = {{0, 0, 2, 2, a}};
    struct mf_delta d = delta(l, l->epoch, 1, NULL, 0);
    d.patches = ok;
    d.patch_count = 1;
    assert_int_equal(mf_sched_admit(&j, &d, 3), MF_MERGE_APPLIED);
    assert_int_equal(mf_sched_admit(&j, &d, 3), MF_MERGE_DUPLICATE);
    assert_int_equal(mf_sched_admit(&j, &d, 4), MF_MERGE_STALE);
    assert_int_equal(j.mutations[0], 0);
    assert_int_equal(j.counts.applied, 0);
    assert_int_equal(mf_sched_add_film(&j.film[0], &d), MF_MERGE_APPLIED);
    mf_sched_commit(&j, 0, &d);
    assert_true(j.film[0].rgb[0] == 1.0);
    assert_int_equal(j.mutations[0], 10);
    assert_int_equal(j.counts.applied, 1);
    /* The next one is admitted, but its film does not fit: nothing added. */
    struct mf_delta_patch outside[] = {{4, 0, 2, 2, a}};
    d = delta(l, l->epoch, 2, NULL, 0);
    d.patches = outside;
    d.patch_count = 1;
    assert_int_equal(mf_sched_admit(&j, &d, 3), MF_MERGE_APPLIED);
    assert_int_equal(mf_sched_add_film(&j.film[0], &d), MF_MERGE_MALFORMED);
    assert_true(j.film[0].rgb[0] == 1.0 && j.film[0].rgb[4 * 3] == 0.0);
    assert_int_equal(j.mutations[0], 10);
    /* A sequence that skips one is still refused. */
    d = delta(l, l->epoch, 4, NULL, 0);
    assert_int_equal(mf_sched_admit(&j, &d, 3), MF_MERGE_IMPLAUSIBLE);
    mf_sched_job_close(&j);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(deltas_apply_once_and_old_epochs_are_rejected),
        cmocka_unit_test(renewals_keep_a_lease),
        cmocka_unit_test(sequence_jumps_and_implausible_mutations_are_refused),
        cmocka_unit_test(a_lease_refused_again_and_again_fails_the_job),
        cmocka_unit_test(slices_follow_the_connected_cores),
        cmocka_unit_test(slices_cover_each_groups_chains_once),
        cmocka_unit_test(a_groups_film_is_the_sum_of_its_slices),
        cmocka_unit_test(a_refused_expired_or_split_slice_is_issued_again),
        cmocka_unit_test(every_worker_gets_a_lease),
        cmocka_unit_test(loads_are_weighted_by_cores_and_survive_a_leaver),
        cmocka_unit_test(leases_asked_back_are_not_moved_twice),
        cmocka_unit_test(sparse_deltas_apply_whole_or_not_at_all),
        cmocka_unit_test(admitted_deltas_are_counted_only_when_committed),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
