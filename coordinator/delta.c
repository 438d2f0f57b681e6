/* What workers report: film deltas merged into their lease's group
 * (idempotently, by sched.c), leases handed back or refused, heartbeats
 * that renew leases, and each worker's credit in the job. */
#include "coord_int.h"

#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include "admission.h"
#include "base/array.h"
#include "base/clock.h"
#include "base/log.h"

static struct job *job_of_lease(struct mf_coord *co, uint64_t lease_id)
{
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state == JOB_RUNNING && mf_sched_find(&j->sj, lease_id))
            return j;
    }
    return NULL;
}

static void credit_worker(struct job *j, struct peer *w, uint64_t mutations)
{
    w->window_mutations += mutations;
    for (size_t i = 0; i < j->worker_count; i++)
        if (j->workers[i].worker_id == w->worker_id) {
            j->workers[i].mutations += mutations;
            return;
        }
    if (mf_array_reserve((void **)&j->workers, &j->worker_cap, j->worker_count + 1,
                         sizeof(*j->workers)) < 0)
        return;
    struct job_worker *jw = &j->workers[j->worker_count++];
    jw->worker_id = w->worker_id;
    snprintf(jw->name, sizeof(jw->name), "%s", w->name);
    jw->mutations = mutations;
}

/* Dense deltas (a 1.1 worker): little-endian float32 on the wire;
 * unpacked bytes are normally malloc-aligned, else they are copied to an
 * aligned buffer. Returns NULL when the bytes are not whole floats. */
static const float *dense_floats(struct peer *p, struct job *j, const Metrofarm__V1__FilmDelta *d,
                                 size_t *floats)
{
    struct mf_coord *co = p->co;
    *floats = d->rgb.len / sizeof(float);
    if (d->rgb.len % sizeof(float) != 0) {
        j->sj.counts.malformed++;
        mf_log_warn("coordinator: delta from %s has %zu bytes, not whole floats", p->name,
                    d->rgb.len);
        return NULL;
    }
    const float *rgb = (const float *)(const void *)d->rgb.data;
    if (((uintptr_t)d->rgb.data % _Alignof(float)) != 0) {
        if (mf_array_reserve((void **)&co->scratch, &co->scratch_cap, *floats, sizeof(float)) < 0)
            return NULL;
        memcpy(co->scratch, d->rgb.data, d->rgb.len);
        rgb = co->scratch;
    }
    return rgb;
}

/* d is the delta's final part: its counters; md holds the film, dense or
 * sparse. */
static void merge_delta(struct peer *p, struct job *j, const Metrofarm__V1__FilmDelta *d,
                        struct mf_delta md)
{
    struct mf_coord *co = p->co;
    md.lease = d->lease;
    md.epoch = d->epoch;
    md.sequence = d->sequence;
    md.mutations = d->mutations;
    md.small_proposed = d->small_proposed;
    md.small_accepted = d->small_accepted;
    md.large_proposed = d->large_proposed;
    md.large_accepted = d->large_accepted;
    md.nonfinite = d->nonfinite;
    md.replay_mismatches = d->replay_mismatches;
    md.chains_continued = d->chains_continued;
    md.chains_from_pool = d->chains_from_pool;
    md.max_mutations = 1;
    md.now = mf_clock_now();
    const struct mf_lease *l = mf_sched_find(&j->sj, d->lease);
    if (l)
        md.max_mutations = mf_admission_max_mutations((size_t)l->count, md.now - l->heard_at);
    enum mf_merge_result r = mf_sched_merge(&j->sj, &md, p->worker_id);
    if (r == MF_MERGE_APPLIED) {
        mf_sched_renew(&j->sj, d->lease, d->epoch, p->worker_id, mf_clock_now(),
                       co->opt.lease_timeout);
        credit_worker(j, p, d->mutations);
        checkpoint_note(co, "apply %s %llu %llu %llu %llu\n", j->id, (unsigned long long)d->lease,
                        (unsigned long long)d->epoch, (unsigned long long)d->sequence,
                        (unsigned long long)d->mutations);
    } else if (r == MF_MERGE_STALE) {
        mf_log_info("coordinator: job %s: rejected a delta of lease %llu epoch %llu from %s: "
                    "the lease was re-issued",
                    j->id, (unsigned long long)d->lease, (unsigned long long)d->epoch, p->name);
    } else if (r != MF_MERGE_DUPLICATE) {
        mf_log_warn("coordinator: job %s: delta from %s not applied: %s", j->id, p->name,
                    mf_merge_name(r));
    }
}

void delta_on_film(struct peer *p, const Metrofarm__V1__FilmDelta *d)
{
    struct mf_coord *co = p->co;
    struct job *j = job_of_lease(co, d->lease);
    if (j == NULL) {
        /* The job has finished (or never had this lease): nothing to add. */
        return;
    }
    if (d->tile_size > 0) {
        /* Protocol 1.2: tiles, maybe in parts; only the final part goes
         * on to the lease's hand-back below. */
        static const struct mf_delta_patch none;
        int rc = delta_stage_add(p, j, d);
        if (rc == 0)
            return;
        if (rc == 1) {
            struct delta_stage *s = &p->stage;
            merge_delta(p, j, d,
                        (struct mf_delta){.patches = s->patch_count ? s->patches : &none,
                                          .patch_count = s->patch_count});
            delta_stage_release(s);
        }
    } else if (d->rgb.len > 0 || d->mutations > 0) {
        /* A lease handed back unrendered carries no film: nothing to merge. */
        size_t floats;
        const float *rgb = dense_floats(p, j, d, &floats);
        if (rgb)
            merge_delta(p, j, d, (struct mf_delta){.rgb = rgb, .floats = floats});
    }
    struct mf_lease *l = mf_sched_find(&j->sj, d->lease);
    int refused = d->last && d->refused && d->refused[0];
    if (refused)
        mf_log_warn("coordinator: job %s: worker %s refused lease %llu: %.200s", j->id, p->name,
                    (unsigned long long)d->lease, d->refused);
    if (refused && l && l->worker == p->worker_id && l->epoch == d->epoch) {
        /* A lease no worker can load would bounce between them forever. */
        p->leases--;
        if (mf_sched_refuse(&j->sj, l))
            finish_fail(j, "workers cannot render it: %.400s", d->refused);
        else if (j->stopping && lease_held(j) == 0)
            finish_stop(j, j->stop_reason, JOB_DONE);
        else
            lease_schedule(co);
    } else if (d->last && l && l->worker == p->worker_id && l->epoch == d->epoch) {
        /* The worker handed the lease back: asked to (a move or a split),
         * shutting down, or flushed at the end of the job. Its chains'
         * states go with it to their next holder. */
        int asked = l->returning, to = l->return_to;
        uint64_t id = l->id;
        if (!j->stopping) {
            handback_take(p, j, l, d);
            if (!asked) {
                /* Only this is news to an operator: it is the counterpart
                 * of a lease that was not renewed. */
                mf_log_info("coordinator: job %s: worker %s handed lease %llu (group %d) back "
                            "with %zu chain states",
                            j->id, p->name, (unsigned long long)l->id, l->group, d->n_chains);
                /* It is shutting down: a lease issued to it now would come
                 * back at once, and frames sent to a closing socket can
                 * make it reset the connection before its other last
                 * deltas are read. */
                p->leaving = 1;
            }
        }
        mf_sched_revoke(&j->sj, l);
        p->leases--;
        if (j->stopping && lease_held(j) == 0)
            finish_stop(j, j->stop_reason, JOB_DONE);
        else if (asked && !j->stopping)
            lease_returned(co, j, id, asked, to);
        else
            lease_schedule(co);
    }
}

/* Heartbeats renew the leases they name, also while the worker is still
 * fetching or loading the scene; but a lease that has sent no delta
 * load_timeout after its issue is left to expire: a worker that never
 * finishes loading is as good as dead. */
void delta_on_heartbeat(struct peer *p, const Metrofarm__V1__Heartbeat *h)
{
    double now = mf_clock_now();
    for (size_t i = 0; i < h->n_leases && i < h->n_epochs; i++) {
        struct job *j = job_of_lease(p->co, h->leases[i]);
        const struct mf_lease *l = j ? mf_sched_find(&j->sj, h->leases[i]) : NULL;
        if (l && l->last_seq == 0 && now - l->issued_at > p->co->opt.load_timeout)
            continue;
        if (l)
            mf_sched_renew(&j->sj, h->leases[i], h->epochs[i], p->worker_id, now,
                           p->co->opt.lease_timeout);
    }
}
