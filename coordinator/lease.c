/* Leases on the wire: issuing a group's lease to the least loaded worker,
 * moving leases to a worker that joins, taking them back, and expiring
 * those not renewed. The bookkeeping (epochs, revoke, refuse) is
 * sched.c's. */
#include "coord_int.h"

#include <stdlib.h>

#include "base/clock.h"
#include "base/log.h"

void lease_send_end(struct peer *w, const struct mf_lease *l, const char *reason, int flush)
{
    Metrofarm__V1__LeaseEnd e = METROFARM__V1__LEASE_END__INIT;
    e.lease = l->id;
    e.epoch = l->epoch;
    e.reason = (char *)reason;
    e.flush = flush;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(LEASE_END);
    env.lease_end = &e;
    server_send(w, &env);
}

/* A worker left: every lease it held becomes free and goes elsewhere. */
void lease_release_worker(struct mf_coord *co, int worker_id)
{
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state != JOB_RUNNING)
            continue;
        for (int g = 0; g < j->sj.groups; g++)
            if (j->sj.lease[g].worker == worker_id)
                mf_sched_revoke(&j->sj, &j->sj.lease[g]);
    }
}

static void send_lease(struct mf_coord *co, struct job *j, struct mf_lease *l, struct peer *w)
{
    Metrofarm__V1__RenderSetup rs = METROFARM__V1__RENDER_SETUP__INIT;
    rs.job = j->id;
    rs.scene = j->scene_rel;
    Metrofarm__V1__FileRef *refs = calloc(j->file_count, sizeof(*refs));
    Metrofarm__V1__FileRef **refp = calloc(j->file_count, sizeof(*refp));
    size_t nchains = 0;
    for (int k = l->group; k < j->prep.chains; k += j->prep.groups)
        nchains++;
    Metrofarm__V1__ChainSeed *seeds = calloc(nchains, sizeof(*seeds));
    Metrofarm__V1__ChainSeed **seedp = calloc(nchains, sizeof(*seedp));
    if (!refs || !refp || !seeds || !seedp) {
        mf_log_error("coordinator: out of memory for a lease");
        goto done;
    }
    for (size_t i = 0; i < j->file_count; i++) {
        metrofarm__v1__file_ref__init(&refs[i]);
        refs[i].path = j->file_path[i];
        refs[i].sha256.data = j->file_sha[i];
        refs[i].sha256.len = MF_SHA256_BYTES;
        refs[i].size = j->file_size[i];
        refp[i] = &refs[i];
    }
    rs.n_files = j->file_count;
    rs.files = refp;
    mf_wire_setup_to_msg(&rs, &j->setup);
    size_t c = 0;
    for (int k = l->group; k < j->prep.chains; k += j->prep.groups, c++) {
        metrofarm__v1__chain_seed__init(&seeds[c]);
        seeds[c].id = (uint64_t)k;
        seeds[c].pool_index = j->prep.seeds[k].pool_index;
        seeds[c].depth = j->prep.seeds[k].depth;
        seeds[c].weight = j->prep.seeds[k].weight;
        seedp[c] = &seeds[c];
    }
    Metrofarm__V1__Lease m = METROFARM__V1__LEASE__INIT;
    m.lease = l->id;
    m.epoch = l->epoch;
    m.setup = &rs;
    m.group = (uint32_t)l->group;
    m.n_chains = nchains;
    m.chains = seedp;
    m.segment = j->segment_cap;
    m.heartbeat_seconds = co->opt.heartbeat;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(LEASE);
    env.lease = &m;
    server_send(w, &env);
done:
    free(refs);
    free(refp);
    free(seeds);
    free(seedp);
}

/* Free leases go to the ready worker with the fewest leases per core; the
 * running jobs take turns, so that they share the workers. */
void lease_schedule(struct mf_coord *co)
{
    for (int progress = 1; progress;) {
        progress = 0;
        for (size_t i = 0; i < co->job_count; i++) {
            struct job *j = co->jobs[i];
            if (j->state != JOB_RUNNING || j->stopping)
                continue;
            struct mf_lease *l = NULL;
            for (int g = 0; g < j->sj.groups && l == NULL; g++)
                if (j->sj.lease[g].worker < 0)
                    l = &j->sj.lease[g];
            if (l == NULL)
                continue;
            struct peer *best = NULL;
            for (struct peer *p = co->peers; p; p = p->next)
                if (p->role == METROFARM__V1__ROLE__ROLE_WORKER && p->state == PEER_READY &&
                    !p->conn->closing && !p->silent &&
                    (best == NULL ||
                     (double)p->leases / p->cores < (double)best->leases / best->cores))
                    best = p;
            if (best == NULL)
                return;
            mf_sched_issue(&j->sj, l, best->worker_id, mf_clock_now(), co->opt.lease_timeout);
            best->leases++;
            send_lease(co, j, l, best);
            progress = 1;
        }
    }
}

/* A worker that joins while every lease is held gets some: while moving one
 * lease from the most to the least loaded worker (per core) lowers the
 * larger load, it moves. A moved lease restarts its chains from their pool
 * starts on the new holder; at most the old holder's last second is lost. */
void lease_rebalance(struct mf_coord *co)
{
    for (int moves = 0; moves < 4096; moves++) {
        struct peer *hi = NULL, *lo = NULL;
        for (struct peer *p = co->peers; p; p = p->next) {
            if (p->role != METROFARM__V1__ROLE__ROLE_WORKER || p->state != PEER_READY ||
                p->conn->closing || p->silent)
                continue;
            double load = (double)p->leases / p->cores;
            if (hi == NULL || load > (double)hi->leases / hi->cores)
                hi = p;
            if (lo == NULL || load < (double)lo->leases / lo->cores)
                lo = p;
        }
        if (hi == NULL || hi == lo ||
            !((double)(lo->leases + 1) / lo->cores < (double)hi->leases / hi->cores))
            return;
        struct mf_lease *l = NULL;
        struct job *lj = NULL;
        for (size_t i = 0; i < co->job_count && l == NULL; i++) {
            struct job *j = co->jobs[i];
            if (j->state != JOB_RUNNING || j->stopping)
                continue;
            for (int g = 0; g < j->sj.groups && l == NULL; g++)
                if (j->sj.lease[g].worker == hi->worker_id) {
                    l = &j->sj.lease[g];
                    lj = j;
                }
        }
        if (l == NULL)
            return;
        lease_send_end(hi, l, "moved to a new worker", 0);
        hi->leases--;
        mf_sched_revoke(&lj->sj, l);
        mf_sched_issue(&lj->sj, l, lo->worker_id, mf_clock_now(), co->opt.lease_timeout);
        lj->sj.counts.moved++;
        lo->leases++;
        send_lease(co, lj, l, lo);
    }
}

/* Lease holders that stopped renewing lose their leases. */
void lease_expire(struct mf_coord *co)
{
    double now = mf_clock_now();
    int any = 0;
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state != JOB_RUNNING)
            continue;
        for (int g = 0; g < j->sj.groups; g++) {
            struct mf_lease *l = &j->sj.lease[g];
            if (l->worker < 0 || now <= l->renew_by)
                continue;
            struct peer *w = server_find_worker(co, l->worker);
            double silent_for = now - (l->renew_by - co->opt.lease_timeout);
            if (silent_for > j->sj.counts.max_reissue_delay)
                j->sj.counts.max_reissue_delay = silent_for;
            if (j->stopping) {
                if (w)
                    w->leases--;
                mf_sched_revoke(&j->sj, l);
                continue;
            }
            mf_log_warn("coordinator: job %s lease %llu (group %d) not renewed for %.1f s by "
                        "worker %s: re-issuing",
                        j->id, (unsigned long long)l->id, l->group, co->opt.lease_timeout,
                        w ? w->name : "?");
            if (w) {
                lease_send_end(w, l, "lease expired", 0);
                w->leases--;
                w->silent = 1; /* no new leases until it speaks again */
            }
            mf_sched_revoke(&j->sj, l);
            any = 1;
        }
    }
    if (any)
        lease_schedule(co);
}

int lease_held(const struct job *j)
{
    int n = 0;
    for (int g = 0; g < j->sj.groups; g++)
        n += j->sj.lease[g].worker >= 0;
    return n;
}

/* Takes back every lease of a job (telling its holder why). */
void lease_end_all(struct job *j, const char *reason)
{
    for (int g = 0; g < j->sj.groups; g++) {
        struct mf_lease *l = &j->sj.lease[g];
        struct peer *w = l->worker >= 0 ? server_find_worker(j->co, l->worker) : NULL;
        if (w) {
            lease_send_end(w, l, reason, 0);
            w->leases--;
        }
        mf_sched_revoke(&j->sj, l);
    }
}
