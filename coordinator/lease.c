/* Leases on the wire: issuing a free lease (a slice of a group's chains)
 * to the least loaded worker, moving or splitting leases for a worker
 * that joins, taking them back, and expiring those not renewed. The
 * bookkeeping (epochs, revoke, refuse, split) and the policy (which
 * worker, which lease) are sched.c's. */
#include "coord_int.h"

#include <stdlib.h>
#include <string.h>

#include "base/clock.h"
#include "base/error.h"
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
        for (size_t k = 0; k < j->sj.lease_count; k++)
            if (j->sj.lease[k].worker == worker_id)
                mf_sched_revoke(&j->sj, &j->sj.lease[k]);
    }
}

/* The load table of the ready workers that may take leases, and the
 * running jobs' schedules; both arrays are the caller's to free. */
struct farm_view {
    struct mf_sched_load *w;
    struct peer **peer;
    size_t n;
    struct mf_sched_job **sj;
    struct job **job;
    size_t jobs;
};

static int takes_leases(const struct peer *p)
{
    return p->role == METROFARM__V1__ROLE__ROLE_WORKER && p->state == PEER_READY &&
           !p->conn->closing && !p->silent && !p->leaving;
}

static int view_build(struct mf_coord *co, struct farm_view *v)
{
    memset(v, 0, sizeof(*v));
    size_t peers = 0;
    for (struct peer *p = co->peers; p; p = p->next)
        peers++;
    v->w = calloc(peers + 1, sizeof(*v->w));
    v->peer = calloc(peers + 1, sizeof(*v->peer));
    v->sj = calloc(co->job_count + 1, sizeof(*v->sj));
    v->job = calloc(co->job_count + 1, sizeof(*v->job));
    if (!v->w || !v->peer || !v->sj || !v->job) {
        mf_log_error("coordinator: out of memory for the lease schedule");
        return MF_ENOMEM;
    }
    for (struct peer *p = co->peers; p; p = p->next)
        if (takes_leases(p)) {
            v->w[v->n] = (struct mf_sched_load){p->worker_id, p->cores > 0 ? p->cores : 1, 0, 0};
            v->peer[v->n++] = p;
        }
    for (size_t i = 0; i < co->job_count; i++)
        if (co->jobs[i]->state == JOB_RUNNING) {
            v->job[v->jobs] = co->jobs[i];
            v->sj[v->jobs++] = &co->jobs[i]->sj;
        }
    mf_sched_count_load(v->w, v->n, v->sj, v->jobs);
    return 0;
}

static void view_free(struct farm_view *v)
{
    free(v->w);
    free(v->peer);
    free(v->sj);
    free(v->job);
}

unsigned lease_connected_cores(const struct mf_coord *co)
{
    unsigned cores = 0;
    for (const struct peer *p = co->peers; p; p = p->next)
        if (takes_leases(p))
            cores += p->cores > 0 ? p->cores : 1;
    return cores;
}

static void send_lease(struct mf_coord *co, struct job *j, struct mf_lease *l, struct peer *w)
{
    Metrofarm__V1__RenderSetup rs = METROFARM__V1__RENDER_SETUP__INIT;
    rs.job = j->id;
    rs.scene = j->scene_rel;
    Metrofarm__V1__FileRef *refs = calloc(j->file_count, sizeof(*refs));
    Metrofarm__V1__FileRef **refp = calloc(j->file_count, sizeof(*refp));
    size_t nchains = (size_t)l->count;
    Metrofarm__V1__ChainSeed *seeds = calloc(nchains, sizeof(*seeds));
    Metrofarm__V1__ChainSeed **seedp = calloc(nchains, sizeof(*seedp));
    /* Handed-back states, borrowed from the job by these messages. */
    Metrofarm__V1__ChainState *states = calloc(nchains, sizeof(*states));
    Metrofarm__V1__PssStream *streams = calloc(nchains * MF_STREAM_COUNT, sizeof(*streams));
    Metrofarm__V1__PssStream **streamp = calloc(nchains * MF_STREAM_COUNT, sizeof(*streamp));
    if (!refs || !refp || !seeds || !seedp || !states || !streams || !streamp) {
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
    for (int i = 0; i < l->count; i++, c++) {
        int k = mf_sched_chain(&j->sj, l, i);
        metrofarm__v1__chain_seed__init(&seeds[c]);
        seeds[c].id = (uint64_t)k;
        seeds[c].pool_index = j->prep.seeds[k].pool_index;
        seeds[c].depth = j->prep.seeds[k].depth;
        seeds[c].weight = j->prep.seeds[k].weight;
        handback_seed(j, k, &seeds[c], &states[c], &streams[c * MF_STREAM_COUNT],
                      &streamp[c * MF_STREAM_COUNT]);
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
    free(states);
    free(streams);
    free(streamp);
}

/* Issues l to the least loaded worker of the view; 0 when there is none. */
static int issue_least_loaded(struct mf_coord *co, struct farm_view *v, struct job *j,
                              struct mf_lease *l)
{
    int e = mf_sched_least_loaded(v->w, v->n);
    if (e < 0)
        return 0;
    struct peer *best = v->peer[e];
    mf_sched_issue(&j->sj, l, best->worker_id, mf_clock_now(), co->opt.lease_timeout);
    best->leases++;
    v->w[e].leases++;
    v->w[e].chains += l->count;
    send_lease(co, j, l, best);
    return 1;
}

/* Free leases go to the ready worker with the fewest chains per core; the
 * running jobs take turns, so that they share the workers. */
void lease_schedule(struct mf_coord *co)
{
    struct farm_view v;
    if (view_build(co, &v) == 0)
        for (int progress = 1; progress && v.n > 0;) {
            progress = 0;
            for (size_t i = 0; i < v.jobs; i++) {
                struct job *j = v.job[i];
                struct mf_lease *l = j->stopping ? NULL : mf_sched_next_free(&j->sj);
                if (l != NULL && issue_least_loaded(co, &v, j, l))
                    progress = 1;
            }
        }
    view_free(&v);
}

/* A lease to move or split is asked back: its holder sends its last delta
 * with the chains' states (LeaseEnd with flush), and only then does it
 * go on (lease_returned), so that its chains continue on their next
 * holders and nothing the holder rendered is lost. The view counts it as
 * the receiving worker's already. */
static void ask_back(struct farm_view *v, const struct mf_sched_step *st, int how)
{
    struct job *j = v->job[st->job];
    struct mf_lease *l = &j->sj.lease[st->lease];
    struct peer *from = v->peer[st->from], *to = v->peer[st->to];
    mf_log_info("coordinator: job %s: asking worker %s for lease %llu (group %d, %d chains) back "
                "to %s it for worker %s",
                j->id, from->name, (unsigned long long)l->id, l->group, l->count,
                how == MF_SCHED_RETURN_SPLIT ? "split" : "move", to->name);
    lease_send_end(
        from, l, how == MF_SCHED_RETURN_SPLIT ? "split for a new worker" : "moved to a new worker",
        1);
    mf_sched_ask_back(&j->sj, l, how, to->worker_id, mf_clock_now());
    v->w[st->from].leases--;
    v->w[st->from].chains -= l->count;
    v->w[st->to].leases++;
    v->w[st->to].chains += l->count;
}

/* Issues l to worker `to` when it still takes leases; 0 when not. */
static int issue_to(struct mf_coord *co, struct job *j, struct mf_lease *l, int to)
{
    struct peer *w = server_find_worker(co, to);
    if (w == NULL || !takes_leases(w))
        return 0;
    mf_sched_issue(&j->sj, l, w->worker_id, mf_clock_now(), co->opt.lease_timeout);
    w->leases++;
    send_lease(co, j, l, w);
    return 1;
}

void lease_returned(struct mf_coord *co, struct job *j, uint64_t lease_id, int how, int to)
{
    struct mf_lease *l = mf_sched_find(&j->sj, lease_id);
    if (l != NULL && l->worker < 0 && !l->retired && !j->sj.frozen) {
        if (how == MF_SCHED_RETURN_MOVE) {
            if (issue_to(co, j, l, to))
                j->sj.counts.moved++;
        } else if (mf_sched_split(&j->sj, l) < 0) {
            mf_log_error("coordinator: out of memory splitting a lease");
        } else {
            /* The first half to the worker it was split for, the other
             * to the least loaded. */
            issue_to(co, j, &j->sj.lease[j->sj.lease_count - 2], to);
        }
        lease_schedule(co);
        /* Workers that joined while this lease was on its way back found
         * nothing to take then (a lease asked back is neither moved nor
         * split again): they get their turn now. */
        lease_rebalance(co);
        return;
    }
    lease_schedule(co);
}

/* A worker that joins gets work: while moving a lease from the most to the
 * least loaded worker (chains per core) lowers the larger load, it moves;
 * when no move helps and a worker holds nothing, a lease of two chains or
 * more is split (mf_sched_rebalance_step). Either way the lease is asked
 * back first (ask_back): its chains continue on the new holder from where
 * the old one left them. */
void lease_rebalance(struct mf_coord *co)
{
    struct farm_view v;
    if (view_build(co, &v) < 0) {
        view_free(&v);
        return;
    }
    for (int moves = 0; moves < 4096; moves++) {
        struct mf_sched_step st;
        enum mf_sched_action a = mf_sched_rebalance_step(v.w, v.n, v.sj, v.jobs, &st);
        if (a == MF_SCHED_NONE)
            break;
        ask_back(&v, &st, a == MF_SCHED_SPLIT ? MF_SCHED_RETURN_SPLIT : MF_SCHED_RETURN_MOVE);
    }
    view_free(&v);
}

/* Lease holders that stopped renewing lose their leases. */
void lease_expire(struct mf_coord *co)
{
    double now = mf_clock_now();
    int any = 0;
    /* The loop itself was held up (a checkpoint's copy of a large film on
     * a loaded machine): the renewals sent meanwhile are still unread in
     * the sockets, and are read right after this timer. Every lease gets
     * the time the loop lost. While the workers are not being read at all
     * (merge.c), their silence is ours: nothing expires. */
    double stall = co->expire_checked > 0 ? now - co->expire_checked - 0.5 : 0.0;
    co->expire_checked = now;
    if (co->merge_paused)
        return;
    if (stall > 0.0)
        for (size_t i = 0; i < co->job_count; i++)
            for (size_t k = 0; co->jobs[i]->state == JOB_RUNNING && k < co->jobs[i]->sj.lease_count;
                 k++)
                if (co->jobs[i]->sj.lease[k].worker >= 0)
                    co->jobs[i]->sj.lease[k].renew_by += stall;
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state != JOB_RUNNING)
            continue;
        for (size_t k = 0; k < j->sj.lease_count; k++) {
            struct mf_lease *l = &j->sj.lease[k];
            /* A holder asked for a lease back that keeps it beyond a lease
             * timeout loses it as if silent: the worker waiting for it
             * should not wait longer. */
            if (l->worker >= 0 && l->returning && now - l->asked_at > co->opt.lease_timeout)
                l->renew_by = now - 1e-9;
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
    for (size_t k = 0; k < j->sj.lease_count; k++)
        n += j->sj.lease[k].worker >= 0;
    return n;
}

/* Takes back every lease of a job (telling its holder why). */
void lease_end_all(struct job *j, const char *reason)
{
    for (size_t k = 0; k < j->sj.lease_count; k++) {
        struct mf_lease *l = &j->sj.lease[k];
        struct peer *w = l->worker >= 0 ? server_find_worker(j->co, l->worker) : NULL;
        if (w) {
            lease_send_end(w, l, reason, 0);
            w->leases--;
        }
        mf_sched_revoke(&j->sj, l);
    }
}
