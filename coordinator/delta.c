/* What workers report: film deltas merged into their lease's group
 * (idempotently, by sched.c), leases handed back or refused, heartbeats
 * that renew leases, and each worker's credit in the job. */
#include "coord_int.h"

#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "admission.h"
#include "base/array.h"
#include "base/clock.h"
#include "base/log.h"
#include "net/local_film.h"

static struct job *job_of_lease(struct mf_coord *co, uint64_t lease_id)
{
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state == JOB_RUNNING && mf_sched_find(&j->sj, lease_id))
            return j;
    }
    return NULL;
}

/* Dense deltas (a 1.1 worker): little-endian float32 on the wire, copied
 * for the thread pool (the frame is freed when this handler returns).
 * Returns 0, or -1 when the bytes are not whole floats or there is no
 * memory. */
static int dense_copy(struct peer *p, struct job *j, const Metrofarm__V1__FilmDelta *d,
                      struct merge_item *m)
{
    if (d->rgb.len % sizeof(float) != 0) {
        j->sj.counts.malformed++;
        mf_log_warn("coordinator: delta from %s has %zu bytes, not whole floats", p->name,
                    d->rgb.len);
        return -1;
    }
    m->floats = d->rgb.len / sizeof(float);
    m->rgb = malloc(d->rgb.len ? d->rgb.len : 1);
    if (m->rgb == NULL)
        return -1;
    if (d->rgb.len > 0) /* an empty field has no data pointer */
        memcpy(m->rgb, d->rgb.data, d->rgb.len);
    return 0;
}

/* A film left in memory (1.6), taken out by its token: from a worker that
 * proved it is of this process, left under its connection, the film's
 * exact size, alone in its delta (no floats, tiles or parts). The
 * caller frees it unless it goes to the merge. NULL (the delta is
 * malformed, counted and logged) otherwise; a film the delta named is
 * taken out and freed whatever else is wrong with it, except from a peer
 * without the proof, which takes nothing. */
static float *take_local_film(struct peer *p, struct job *j, const Metrofarm__V1__FilmDelta *d,
                              size_t *floats)
{
    const char *why = NULL;
    float *rgb = NULL;
    size_t want = (size_t)j->sj.width * (size_t)j->sj.height * 3;
    if (!p->same_process)
        why = "a film in memory from a worker of another process";
    else if ((rgb = mf_local_film_take(d->local_film, p->connection, floats)) == NULL)
        why = "no film in memory under its token for this connection";
    else if (d->rgb.len > 0 || d->n_tiles > 0 || d->parts > 1)
        why = "a film in memory beside floats, tiles or parts";
    else if (*floats != want)
        why = "a film in memory of another size than the job's";
    if (why == NULL)
        return rgb;
    free(rgb);
    j->sj.counts.malformed++;
    mf_log_warn("coordinator: job %s: delta from %s refused: %s", j->id, p->name, why);
    return NULL;
}

/* d is the delta's final part: its counters. The (lease, epoch, sequence)
 * checks run here, on the loop; the film goes to the thread pool
 * (merge.c), and is counted (and logged) once added. The film is the
 * stage's tiles (tiled), a film left in memory (local not NULL: *local,
 * which becomes the merge's), or the frame's dense floats. */
static void admit_delta(struct peer *p, struct job *j, const Metrofarm__V1__FilmDelta *d, int tiled,
                        float **local, size_t local_floats)
{
    struct mf_coord *co = p->co;
    struct mf_delta md = {.lease = d->lease,
                          .epoch = d->epoch,
                          .sequence = d->sequence,
                          .mutations = d->mutations,
                          .small_proposed = d->small_proposed,
                          .small_accepted = d->small_accepted,
                          .large_proposed = d->large_proposed,
                          .large_accepted = d->large_accepted,
                          .nonfinite = d->nonfinite,
                          .replay_mismatches = d->replay_mismatches,
                          .chains_continued = d->chains_continued,
                          .chains_from_pool = d->chains_from_pool,
                          .max_mutations = 1,
                          .now = mf_clock_now()};
    const struct mf_lease *l = mf_sched_find(&j->sj, d->lease);
    if (l)
        md.max_mutations = mf_admission_max_mutations((size_t)l->count, md.now - l->heard_at);
    /* Receipt: when the delta's first part came. */
    double received = tiled ? p->stage_at : md.now;
    struct merge_item *m = l ? merge_item_new(j, l->group, p) : NULL;
    int rc = 0, in_memory = local != NULL;
    if (m && tiled) {
        delta_stage_take(&p->stage, m);
    } else if (m && local) {
        m->rgb = *local;
        m->floats = local_floats;
        *local = NULL;
    } else if (m) {
        rc = dense_copy(p, j, d, m);
    }
    if (l && (m == NULL || rc < 0)) {
        merge_item_free(m);
        mf_log_warn("coordinator: job %s: delta from %s not applied: out of memory or not "
                    "whole floats",
                    j->id, p->name);
        return;
    }
    enum mf_merge_result r = mf_sched_admit(&j->sj, &md, p->worker_id);
    if (r == MF_MERGE_APPLIED) {
        mf_sched_renew(&j->sj, d->lease, d->epoch, p->worker_id, md.now, co->opt.lease_timeout);
        m->d = md;
        m->d.now = received;
        j->deltas_in_memory += in_memory;
        merge_submit(m);
        return;
    }
    merge_item_free(m);
    if (r == MF_MERGE_STALE) {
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
        /* The job has finished (or never had this lease): nothing to add,
         * and a film left in memory for it goes. */
        size_t floats;
        if (d->local_film && p->same_process)
            free(mf_local_film_take(d->local_film, p->connection, &floats));
        return;
    }
    if (d->local_film) {
        size_t floats = 0;
        float *local = take_local_film(p, j, d, &floats);
        if (local)
            admit_delta(p, j, d, 0, &local, floats);
        free(local);
    } else if (d->tile_size > 0) {
        /* Protocol 1.2: tiles, maybe in parts; only the final part goes
         * on to the lease's hand-back below. A stage that was not kept
         * (skip) is still admitted, so that the merge counts and logs why
         * it is refused. */
        int rc = delta_stage_add(p, j, d);
        if (rc == 0)
            return;
        if (rc == 1)
            admit_delta(p, j, d, 1, NULL, 0);
    } else if (d->rgb.len > 0 || d->mutations > 0) {
        /* A lease handed back unrendered carries no film: nothing to merge. */
        admit_delta(p, j, d, 0, NULL, 0);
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
