#include "sched.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/error.h"

int mf_sched_slices(int groups, int chains, unsigned cores)
{
    int most = groups > 0 ? (chains + groups - 1) / groups : 1;
    int k = 1;
    while (k < most && (uint64_t)groups * (uint64_t)k < 2 * (uint64_t)cores)
        k *= 2;
    return k < most ? k : (most > 0 ? most : 1);
}

uint64_t mf_sched_id_span(int chains)
{
    return chains > 0 ? 2 * (uint64_t)chains : 1;
}

static struct mf_lease new_lease(const struct mf_sched_job *j, int group, int first, int count,
                                 uint64_t epoch)
{
    return (struct mf_lease){.id = j->first_id + j->lease_count,
                             .epoch = epoch,
                             .group = group,
                             .first = first,
                             .count = count,
                             .fresh = 1,
                             .worker = -1};
}

/* Group g's chains in order are g, g + groups, ...: there are this many. */
static int group_chains(const struct mf_sched_job *j, int g)
{
    return j->chains / j->groups + (g < j->chains % j->groups);
}

int mf_sched_job_init(struct mf_sched_job *j, int groups, int chains, int width, int height,
                      int slices, uint64_t first_lease_id)
{
    memset(j, 0, sizeof(*j));
    if (groups < 1 || chains < groups || slices < 1)
        return MF_EINVAL;
    j->groups = groups;
    j->chains = chains;
    j->width = width;
    j->height = height;
    j->first_id = first_lease_id;
    j->film = calloc((size_t)groups, sizeof(*j->film));
    j->mutations = calloc((size_t)groups, sizeof(*j->mutations));
    size_t want = (size_t)groups * (size_t)slices;
    if (!j->film || !j->mutations ||
        mf_array_reserve((void **)&j->lease, &j->lease_cap, want, sizeof(*j->lease)) < 0) {
        mf_sched_job_close(j);
        return MF_ENOMEM;
    }
    for (int g = 0; g < groups; g++) {
        int rc = mf_film_init(&j->film[g], width, height);
        if (rc < 0) {
            mf_sched_job_close(j);
            return rc;
        }
        int n = group_chains(j, g), k = slices < n ? slices : n;
        for (int s = 0; s < k; s++) {
            int first = (int)((int64_t)n * s / k), next = (int)((int64_t)n * (s + 1) / k);
            j->lease[j->lease_count] = new_lease(j, g, first, next - first, 0);
            j->lease_count++;
        }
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
    if (lease_id < j->first_id || lease_id - j->first_id >= j->lease_count)
        return NULL;
    return &j->lease[lease_id - j->first_id];
}

int mf_sched_chain(const struct mf_sched_job *j, const struct mf_lease *l, int i)
{
    return l->group + j->groups * (l->first + i);
}

struct mf_lease *mf_sched_next_free(struct mf_sched_job *j)
{
    if (j->frozen)
        return NULL;
    for (size_t i = 0; i < j->lease_count; i++)
        if (j->lease[i].worker < 0 && !j->lease[i].retired)
            return &j->lease[i];
    return NULL;
}

int mf_sched_split(struct mf_sched_job *j, struct mf_lease *l)
{
    /* The span cannot be reached (see mf_sched_id_span); checked so that a
     * job never takes the next job's ids. */
    if (l->worker >= 0 || l->retired || l->count < 2 ||
        j->lease_count + 2 > mf_sched_id_span(j->chains))
        return MF_EINVAL;
    size_t at = (size_t)(l - j->lease);
    if (mf_array_reserve((void **)&j->lease, &j->lease_cap, j->lease_count + 2, sizeof(*j->lease)) <
        0)
        return MF_ENOMEM;
    l = &j->lease[at];
    l->retired = 1;
    int half = l->count / 2;
    struct mf_lease a = new_lease(j, l->group, l->first, half, l->epoch);
    j->lease[j->lease_count++] = a;
    struct mf_lease b = new_lease(j, l->group, l->first + half, l->count - half, l->epoch);
    j->lease[j->lease_count++] = b;
    j->counts.split++;
    return 0;
}

void mf_sched_issue(struct mf_sched_job *j, struct mf_lease *l, int worker, double now,
                    double timeout)
{
    if (!l->fresh)
        j->counts.reissued++;
    l->fresh = 0;
    j->counts.issued++;
    l->epoch++;
    l->worker = worker;
    l->renew_by = now + timeout;
    l->last_seq = 0;
    l->issued_at = l->heard_at = now;
}

void mf_sched_ask_back(struct mf_sched_job *j, struct mf_lease *l, int how, int to, double now)
{
    (void)j;
    l->returning = how;
    l->return_to = to;
    l->asked_at = now;
}

void mf_sched_revoke(struct mf_sched_job *j, struct mf_lease *l)
{
    (void)j;
    l->worker = -1;
    l->returning = 0;
}

int mf_sched_refuse(struct mf_sched_job *j, struct mf_lease *l)
{
    j->counts.refused++;
    l->worker = -1;
    l->returning = 0;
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
    for (size_t i = 0; i < j->lease_count; i++) {
        struct mf_lease *l = &j->lease[i];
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
    c->chains_continued += d->chains_continued;
    c->chains_from_pool += d->chains_from_pool;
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

enum mf_merge_result mf_sched_admit(struct mf_sched_job *j, const struct mf_delta *d,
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
    /* Deltas are numbered 1, 2, 3, ... under each epoch (one TCP stream
     * carries them in order): a jump would make every later delta, and
     * all the real ones, look like duplicates. */
    if (d->sequence != l->last_seq + 1 ||
        (d->max_mutations > 0 && d->mutations > d->max_mutations)) {
        j->counts.implausible++;
        return MF_MERGE_IMPLAUSIBLE;
    }
    l->last_seq = d->sequence;
    l->heard_at = d->now;
    l->refusals = 0;
    return MF_MERGE_APPLIED;
}

int mf_sched_add_film(struct mf_film *film, const struct mf_delta *d)
{
    struct mf_sched_job shape = {.width = film->width, .height = film->height};
    if (!(d->patches ? patches_fit(&shape, d) : dense_fits(&shape, d)))
        return MF_MERGE_MALFORMED;
    add_delta(film, d);
    return MF_MERGE_APPLIED;
}

void mf_sched_commit(struct mf_sched_job *j, int group, const struct mf_delta *d)
{
    j->mutations[group] += d->mutations;
    add_counts(&j->counts, d);
    j->counts.applied++;
}

enum mf_merge_result mf_sched_merge(struct mf_sched_job *j, const struct mf_delta *d,
                                    int from_worker)
{
    struct mf_lease *l = mf_sched_find(j, d->lease);
    if (l && d->epoch == l->epoch && l->worker == from_worker && d->sequence > l->last_seq &&
        !(d->patches ? patches_fit(j, d) : dense_fits(j, d))) {
        j->counts.malformed++;
        return MF_MERGE_MALFORMED;
    }
    enum mf_merge_result r = mf_sched_admit(j, d, from_worker);
    if (r != MF_MERGE_APPLIED)
        return r;
    int group = mf_sched_find(j, d->lease)->group;
    add_delta(&j->film[group], d);
    mf_sched_commit(j, group, d);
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

void mf_sched_count_load(struct mf_sched_load *w, size_t n, struct mf_sched_job *const *jobs,
                         size_t njobs)
{
    for (size_t i = 0; i < n; i++)
        w[i].leases = w[i].chains = 0;
    for (size_t k = 0; k < njobs; k++)
        for (size_t i = 0; i < jobs[k]->lease_count; i++) {
            const struct mf_lease *l = &jobs[k]->lease[i];
            int holder = l->worker >= 0 && l->returning ? l->return_to : l->worker;
            for (size_t e = 0; l->worker >= 0 && e < n; e++)
                if (w[e].worker == holder) {
                    w[e].leases++;
                    w[e].chains += l->count;
                    break;
                }
        }
}

static double load_of(const struct mf_sched_load *w, int extra_chains)
{
    return (double)(w->chains + extra_chains) / (w->cores > 0 ? w->cores : 1);
}

/* Orders by chains per core, then leases per core: -1, 0 or 1. */
static int compare_load(const struct mf_sched_load *a, const struct mf_sched_load *b)
{
    double la = load_of(a, 0), lb = load_of(b, 0);
    if (la != lb)
        return la < lb ? -1 : 1;
    double ka = (double)a->leases / (a->cores > 0 ? a->cores : 1);
    double kb = (double)b->leases / (b->cores > 0 ? b->cores : 1);
    return ka < kb ? -1 : ka > kb;
}

int mf_sched_least_loaded(const struct mf_sched_load *w, size_t n)
{
    int best = -1;
    for (size_t i = 0; i < n; i++)
        if (best < 0 || compare_load(&w[i], &w[best]) < 0)
            best = (int)i;
    return best;
}

static int entry_of(const struct mf_sched_load *w, size_t n, int worker)
{
    for (size_t i = 0; i < n; i++)
        if (w[i].worker == worker)
            return (int)i;
    return -1;
}

/* hi's largest lease that lowers the larger load when it moves to lo. */
static int find_move(const struct mf_sched_load *w, int hi, int lo,
                     struct mf_sched_job *const *jobs, size_t njobs, struct mf_sched_step *step)
{
    int best = 0;
    for (size_t k = 0; k < njobs; k++)
        for (size_t i = 0; !jobs[k]->frozen && i < jobs[k]->lease_count; i++) {
            const struct mf_lease *l = &jobs[k]->lease[i];
            if (l->worker != w[hi].worker || l->returning || l->count <= best ||
                !(load_of(&w[lo], l->count) < load_of(&w[hi], 0)))
                continue;
            best = l->count;
            *step = (struct mf_sched_step){MF_SCHED_MOVE, hi, lo, k, i};
        }
    return best > 0;
}

/* The largest held lease of two chains or more, from the most loaded holder. */
static int find_split(const struct mf_sched_load *w, size_t n, int lo,
                      struct mf_sched_job *const *jobs, size_t njobs, struct mf_sched_step *step)
{
    int best = 1, from = -1;
    for (size_t k = 0; k < njobs; k++)
        for (size_t i = 0; !jobs[k]->frozen && i < jobs[k]->lease_count; i++) {
            const struct mf_lease *l = &jobs[k]->lease[i];
            int e = l->worker >= 0 ? entry_of(w, n, l->worker) : -1;
            if (e < 0 || e == lo || l->returning || l->count < best ||
                (l->count == best && from >= 0 && compare_load(&w[e], &w[from]) <= 0))
                continue;
            best = l->count;
            from = e;
            *step = (struct mf_sched_step){MF_SCHED_SPLIT, e, lo, k, i};
        }
    return from >= 0;
}

enum mf_sched_action mf_sched_rebalance_step(const struct mf_sched_load *w, size_t n,
                                             struct mf_sched_job *const *jobs, size_t njobs,
                                             struct mf_sched_step *step)
{
    int hi = -1, lo = mf_sched_least_loaded(w, n);
    for (size_t i = 0; i < n; i++)
        if (hi < 0 || compare_load(&w[i], &w[hi]) > 0)
            hi = (int)i;
    step->action = MF_SCHED_NONE;
    if (n < 2 || hi == lo)
        return MF_SCHED_NONE;
    if (find_move(w, hi, lo, jobs, njobs, step))
        return MF_SCHED_MOVE;
    if (w[lo].leases == 0 && find_split(w, n, lo, jobs, njobs, step))
        return MF_SCHED_SPLIT;
    step->action = MF_SCHED_NONE;
    return MF_SCHED_NONE;
}
