#include "sched.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"

int mf_sched_job_init(struct mf_sched_job *j, int groups, int width, int height,
                      uint64_t first_lease_id)
{
    memset(j, 0, sizeof(*j));
    j->groups = groups;
    j->width = width;
    j->height = height;
    j->film = calloc((size_t)groups, sizeof(*j->film));
    j->mutations = calloc((size_t)groups, sizeof(*j->mutations));
    j->lease = calloc((size_t)groups, sizeof(*j->lease));
    if (!j->film || !j->mutations || !j->lease) {
        mf_sched_job_close(j);
        return MF_ENOMEM;
    }
    for (int g = 0; g < groups; g++) {
        int rc = mf_film_init(&j->film[g], width, height);
        if (rc < 0) {
            mf_sched_job_close(j);
            return rc;
        }
        j->lease[g] =
            (struct mf_lease){first_lease_id + (uint64_t)g, 0, g, -1, 0.0, 0, 0.0, 0.0, 0};
    }
    return 0;
}

void mf_sched_job_close(struct mf_sched_job *j)
{
    if (j->film)
        for (int g = 0; g < j->groups; g++)
            mf_film_close(&j->film[g]);
    free(j->film);
    free(j->mutations);
    free(j->lease);
    memset(j, 0, sizeof(*j));
}

struct mf_lease *mf_sched_find(struct mf_sched_job *j, uint64_t lease_id)
{
    if (j->groups == 0 || lease_id < j->lease[0].id)
        return NULL;
    uint64_t g = lease_id - j->lease[0].id;
    return g < (uint64_t)j->groups ? &j->lease[g] : NULL;
}

void mf_sched_issue(struct mf_sched_job *j, struct mf_lease *l, int worker, double now,
                    double timeout)
{
    if (l->epoch > 0)
        j->counts.reissued++;
    j->counts.issued++;
    l->epoch++;
    l->worker = worker;
    l->renew_by = now + timeout;
    l->last_seq = 0;
    l->issued_at = l->heard_at = now;
}

void mf_sched_revoke(struct mf_sched_job *j, struct mf_lease *l)
{
    (void)j;
    l->worker = -1;
}

int mf_sched_refuse(struct mf_sched_job *j, struct mf_lease *l)
{
    j->counts.refused++;
    l->worker = -1;
    return ++l->refusals >= MF_SCHED_MAX_REFUSALS;
}

int mf_sched_renew(struct mf_sched_job *j, uint64_t lease_id, uint64_t epoch, int worker,
                   double now, double timeout)
{
    struct mf_lease *l = mf_sched_find(j, lease_id);
    if (l == NULL || l->epoch != epoch || l->worker != worker)
        return 0;
    l->renew_by = now + timeout;
    return 1;
}

int mf_sched_expire(struct mf_sched_job *j, double now, int *workers)
{
    int n = 0;
    for (int g = 0; g < j->groups; g++) {
        struct mf_lease *l = &j->lease[g];
        if (l->worker >= 0 && now > l->renew_by) {
            if (workers)
                workers[n] = l->worker;
            n++;
            mf_sched_revoke(j, l);
        }
    }
    return n;
}

static void add_counts(struct mf_sched_counts *c, const struct mf_delta *d)
{
    c->small_proposed += d->small_proposed;
    c->small_accepted += d->small_accepted;
    c->large_proposed += d->large_proposed;
    c->large_accepted += d->large_accepted;
    c->nonfinite += d->nonfinite;
    c->replay_mismatches += d->replay_mismatches;
}

static int all_finite(const float *v, size_t n)
{
    for (size_t i = 0; i < n; i++)
        if (!isfinite(v[i]))
            return 0;
    return 1;
}

static int dense_fits(const struct mf_sched_job *j, const struct mf_delta *d)
{
    size_t n = (size_t)j->width * (size_t)j->height * 3;
    return d->floats == n && all_finite(d->rgb, n);
}

/* Overlap is the codec's to refuse (tiles in increasing order); here each
 * rectangle must be inside the film and finite. */
static int patches_fit(const struct mf_sched_job *j, const struct mf_delta *d)
{
    for (size_t i = 0; i < d->patch_count; i++) {
        const struct mf_delta_patch *p = &d->patches[i];
        if (p->x < 0 || p->y < 0 || p->w < 1 || p->h < 1 || p->w > j->width - p->x ||
            p->h > j->height - p->y || p->rgb == NULL ||
            !all_finite(p->rgb, (size_t)p->w * (size_t)p->h * 3))
            return 0;
    }
    return 1;
}

static void add_delta(struct mf_film *film, const struct mf_delta *d)
{
    if (d->patches == NULL) {
        size_t n = (size_t)film->width * (size_t)film->height * 3;
        for (size_t i = 0; i < n; i++)
            film->rgb[i] += (double)d->rgb[i];
        return;
    }
    for (size_t i = 0; i < d->patch_count; i++) {
        const struct mf_delta_patch *p = &d->patches[i];
        size_t row = (size_t)p->w * 3;
        for (int y = 0; y < p->h; y++) {
            double *dst = film->rgb + ((size_t)(p->y + y) * (size_t)film->width + (size_t)p->x) * 3;
            const float *src = p->rgb + (size_t)y * row;
            for (size_t k = 0; k < row; k++)
                dst[k] += (double)src[k];
        }
    }
}

enum mf_merge_result mf_sched_merge(struct mf_sched_job *j, const struct mf_delta *d,
                                    int from_worker)
{
    struct mf_lease *l = mf_sched_find(j, d->lease);
    if (l == NULL) {
        j->counts.unknown++;
        return MF_MERGE_UNKNOWN;
    }
    if (d->epoch != l->epoch || l->worker != from_worker) {
        j->counts.stale++;
        return MF_MERGE_STALE;
    }
    if (d->sequence <= l->last_seq) {
        j->counts.duplicates++;
        return MF_MERGE_DUPLICATE;
    }
    if (!(d->patches ? patches_fit(j, d) : dense_fits(j, d))) {
        j->counts.malformed++;
        return MF_MERGE_MALFORMED;
    }
    /* Deltas are numbered 1, 2, 3, ... under each epoch (one TCP stream
     * carries them in order): a jump would make every later delta, and
     * all the real ones, look like duplicates. */
    if (d->sequence != l->last_seq + 1 ||
        (d->max_mutations > 0 && d->mutations > d->max_mutations)) {
        j->counts.implausible++;
        return MF_MERGE_IMPLAUSIBLE;
    }
    add_delta(&j->film[l->group], d);
    j->mutations[l->group] += d->mutations;
    l->last_seq = d->sequence;
    l->heard_at = d->now;
    l->refusals = 0;
    add_counts(&j->counts, d);
    j->counts.applied++;
    return MF_MERGE_APPLIED;
}

const char *mf_merge_name(enum mf_merge_result r)
{
    switch (r) {
    case MF_MERGE_APPLIED:
        return "applied";
    case MF_MERGE_DUPLICATE:
        return "duplicate";
    case MF_MERGE_STALE:
        return "stale epoch";
    case MF_MERGE_UNKNOWN:
        return "unknown lease";
    case MF_MERGE_MALFORMED:
        return "malformed film";
    case MF_MERGE_IMPLAUSIBLE:
        return "implausible sequence or mutation count";
    }
    return "?";
}
