/* Owns w->pending and w->leases: checking a Lease before anything touches
 * the cache, waiting for its files and its job, its chains, and its end. */
#include "wlease.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/clock.h"
#include "base/error.h"
#include "base/log.h"
#include "base/path.h"
#include "base/rng.h"
#include "fetch.h"
#include "net/wire.h"
#include "session.h"
#include "wdelta.h"
#include "wjob.h"

void mf_wlease_destroy(struct wlease *l)
{
    for (size_t i = 0; i < l->chain_count; i++) {
        mf_chain_close(&l->chains[i].c);
        mf_chain_state_close(&l->chains[i].handed);
    }
    free(l->chains);
    mf_film_close(&l->film);
    pthread_mutex_destroy(&l->lock);
    free(l);
}

static uint64_t chain_key(uint64_t id, uint64_t epoch)
{
    /* The first issue runs exactly the chain the engine would; a re-issue
     * continues with fresh random numbers from the same start. */
    return epoch <= 1 ? id : mf_rng_hash3(id, epoch, 0xe90cu);
}

/* A chain's handed-back state, checked and copied; a state that does not
 * pass leaves the chain to start from its pool sample. */
static void take_handed(struct wchain *ch, const Metrofarm__V1__ChainSeed *c, uint64_t lease)
{
    struct mf_chain_state view;
    char why[200] = "";
    if (c->state == NULL)
        return;
    if (mf_wire_chain_state_from_msg(&view, c->state, why, sizeof(why)) < 0)
        ; /* why says it */
    else if (view.id != c->id)
        snprintf(why, sizeof(why), "it is chain %llu's", (unsigned long long)view.id);
    else if (mf_chain_state_copy(&ch->handed, &view) < 0)
        snprintf(why, sizeof(why), "out of memory");
    if (why[0]) {
        mf_log_warn("worker: lease %llu: chain %llu's handed-back state is refused (%s); it "
                    "starts from its pool sample",
                    (unsigned long long)lease, (unsigned long long)c->id, why);
        return;
    }
    ch->has_handed = 1;
    ch->reseed = !c->continue_rng;
}

/* Starts a lease on its job j, which the caller holds for it (mf_wjob_hold). */
static void activate_lease(struct mf_worker *w, const Metrofarm__V1__Lease *m, struct wjob *j)
{
    const Metrofarm__V1__RenderSetup *rs = m->setup;
    struct wlease *l = calloc(1, sizeof(*l));
    if (l == NULL || mf_film_init(&l->film, (int)rs->width, (int)rs->height) < 0 ||
        (l->chains = aligned_alloc(64, (m->n_chains + 1) * sizeof(*l->chains))) == NULL) {
        if (l)
            mf_film_close(&l->film);
        free(l);
        mf_wjob_release(w, j);
        mf_wdelta_send_refusal(w, m->lease, m->epoch, 1, "out of memory for the lease");
        return;
    }
    memset(l->chains, 0, (m->n_chains + 1) * sizeof(*l->chains));
    pthread_mutex_init(&l->lock, NULL);
    l->id = m->lease;
    l->epoch = m->epoch;
    l->job = j;
    l->group = (int)m->group;
    l->segment_cap = m->segment;
    l->sent_at = mf_clock_now();
    l->chain_count = m->n_chains;
    size_t handed = 0;
    for (size_t i = 0; i < m->n_chains; i++) {
        const Metrofarm__V1__ChainSeed *c = m->chains[i];
        l->chains[i].id = c->id;
        take_handed(&l->chains[i], c, m->lease);
        handed += l->chains[i].has_handed;
        l->chains[i].key = chain_key(c->id, m->epoch);
        l->chains[i].pool_index = c->pool_index;
        l->chains[i].depth = c->depth;
        l->chains[i].weight = c->weight;
    }
    pthread_mutex_lock(&w->lock);
    l->next = w->leases;
    w->leases = l;
    w->lease_gen++;
    pthread_cond_signal(&w->cond);
    pthread_mutex_unlock(&w->lock);
    char from[64] = "";
    if (handed > 0)
        snprintf(from, sizeof(from), ", %zu from handed-back states", handed);
    mf_log_info("worker: lease %llu epoch %llu: job %s group %u, %zu chains%s",
                (unsigned long long)m->lease, (unsigned long long)m->epoch, rs->job, m->group,
                m->n_chains, from);
}

/* Its files are all cached. The count of leading ones already seen only
 * grows (the cache keeps what a waiting lease names), so a scene of many
 * files costs each lease one look at each, not one at every fetch. */
static int lease_ready(struct mf_worker *w, struct pending *p)
{
    const Metrofarm__V1__RenderSetup *rs = p->lease->setup;
    while (p->present < rs->n_files && mf_fetch_have(w, rs->files[p->present]))
        p->present++;
    return p->present == rs->n_files;
}

static int job_loading(const struct mf_worker *w, const char *job)
{
    for (const struct pending *p = w->pending; p; p = p->next)
        if (p->loading && strcmp(p->lease->setup->job, job) == 0)
            return 1;
    return 0;
}

static void free_pending(struct pending *p)
{
    mf_frame_free(p->env);
    free(p);
}

void mf_wlease_job_loaded(struct mf_worker *w, const char *job, int loaded, const char *why)
{
    for (struct pending **pp = &w->pending; *pp;) {
        struct pending *p = *pp;
        if (!p->loading || strcmp(p->lease->setup->job, job) != 0) {
            pp = &p->next;
            continue;
        }
        *pp = p->next;
        struct wjob *held = loaded ? mf_wjob_hold(w, job) : NULL;
        if (held) {
            activate_lease(w, p->lease, held);
        } else {
            mf_log_error("worker: job %s: %s; returning lease %llu", job, why,
                         (unsigned long long)p->lease->lease);
            mf_wdelta_send_refusal(w, p->lease->lease, p->lease->epoch, 1, why);
        }
        free_pending(p);
    }
}

void mf_wlease_try_pending(struct mf_worker *w)
{
    for (struct pending **pp = &w->pending; *pp;) {
        struct pending *p = *pp;
        const char *job = p->lease->setup->job;
        struct wjob *held = NULL;
        if (p->loading || !lease_ready(w, p)) {
            pp = &p->next;
        } else if ((held = mf_wjob_hold(w, job)) != NULL) {
            *pp = p->next;
            activate_lease(w, p->lease, held);
            free_pending(p);
        } else if (job_loading(w, job) || mf_wjob_start_load(w, p->lease->setup) == 0) {
            p->loading = 1;
            pp = &p->next;
        } else {
            *pp = p->next;
            mf_wdelta_send_refusal(w, p->lease->lease, p->lease->epoch, 1,
                                   "cannot start the scene load");
            free_pending(p);
        }
    }
}

/* Every name in a lease becomes a path under the cache: the job id one
 * folder, the scene and each file a safe relative path (a coordinator
 * that could name "../../x" could write anywhere this user can). A file
 * without a 32-byte hash has no blob to point at. */
static int check_setup(const Metrofarm__V1__RenderSetup *rs, char *why, size_t why_len)
{
    if (rs == NULL) {
        snprintf(why, why_len, "the lease has no render setup");
        return MF_EPROTO;
    }
    if (!mf_path_is_safe_id(rs->job)) {
        snprintf(why, why_len, "the job id is not 1 to %d letters, digits, '-' or '_'",
                 MF_PATH_ID_MAX);
        return MF_EPROTO;
    }
    if (rs->width == 0 || rs->height == 0 || rs->width > 16384 || rs->height > 16384) {
        snprintf(why, why_len, "resolution %ux%u is not 1..16384 on each axis", rs->width,
                 rs->height);
        return MF_EPROTO;
    }
    if (rs->n_files == 0 || rs->n_files > 4096) {
        snprintf(why, why_len, "the lease names %zu files, not 1 to 4096", rs->n_files);
        return MF_EPROTO;
    }
    int has_scene = 0;
    for (size_t i = 0; i < rs->n_files; i++) {
        const Metrofarm__V1__FileRef *f = rs->files[i];
        if (!mf_path_is_safe_relative(f->path)) {
            snprintf(why, why_len, "file %zu of the lease has an unsafe path", i + 1);
            return MF_EPROTO;
        }
        if (f->sha256.len != MF_SHA256_BYTES) {
            snprintf(why, why_len, "file %zu of the lease has no SHA-256", i + 1);
            return MF_EPROTO;
        }
        for (size_t k = 0; k < i; k++)
            if (strcmp(rs->files[k]->path, f->path) == 0) {
                snprintf(why, why_len, "file %zu of the lease is listed twice", i + 1);
                return MF_EPROTO;
            }
        has_scene |= rs->scene && strcmp(rs->scene, f->path) == 0;
    }
    if (!mf_path_is_safe_relative(rs->scene) || !has_scene) {
        snprintf(why, why_len, "the lease's scene is not one of its files");
        return MF_EPROTO;
    }
    return 0;
}

void mf_wlease_offer(struct mf_worker *w, mf_envelope_t *env)
{
    const Metrofarm__V1__Lease *m = env->lease;
    char why[200];
    if (check_setup(m->setup, why, sizeof(why)) < 0) {
        mf_log_error("worker: refusing lease %llu: %s", (unsigned long long)m->lease, why);
        mf_wdelta_send_refusal(w, m->lease, m->epoch, 1, why);
        mf_frame_free(env);
        return;
    }
    mf_session_set_heartbeat(w, m->heartbeat_seconds);
    mf_fetch_request_missing(w, m->setup, 0);
    struct pending *p = calloc(1, sizeof(*p));
    if (p == NULL) {
        mf_wdelta_send_refusal(w, m->lease, m->epoch, 1, "out of memory for the lease");
        mf_frame_free(env);
        return;
    }
    p->lease = env->lease;
    p->env = env;
    p->next = w->pending;
    w->pending = p;
    mf_wlease_try_pending(w);
}

void mf_wlease_end(struct mf_worker *w, const Metrofarm__V1__LeaseEnd *e)
{
    /* A lease still waiting for its scene files has rendered nothing: it
     * goes back at once (the coordinator may be waiting for its last delta). */
    for (struct pending **pp = &w->pending; *pp; pp = &(*pp)->next) {
        struct pending *p = *pp;
        if (p->lease->lease == e->lease && p->lease->epoch == e->epoch) {
            *pp = p->next;
            mf_wdelta_send_refusal(w, e->lease, e->epoch, 1, NULL);
            free_pending(p);
            break;
        }
    }
    pthread_mutex_lock(&w->lock);
    int changed = 0;
    for (struct wlease *l = w->leases; l; l = l->next)
        if (l->id == e->lease && l->epoch == e->epoch && l->state != LEASE_ENDED) {
            if (!e->flush)
                l->state = LEASE_ENDED;
            else if (l->state == LEASE_RUNNING)
                l->state = LEASE_FLUSHING;
            changed = 1;
        }
    /* The round under way stops after its chain segments, and an
     * executor waiting out an idle round wakes: a flushed lease's last
     * delta goes now, not after a round (rounds of a megapixel film's
     * leases last seconds: the job's end waited for them). An end of a
     * lease not running here leaves the round alone. */
    if (changed) {
        atomic_store(&w->cut, 1);
        pthread_cond_signal(&w->cond);
    }
    pthread_mutex_unlock(&w->lock);
    mf_log_info("worker: lease %llu epoch %llu ended: %s", (unsigned long long)e->lease,
                (unsigned long long)e->epoch, e->reason ? e->reason : "");
}

void mf_wlease_drop_all(struct mf_worker *w)
{
    /* The coordinator re-issues them elsewhere with new epochs: whatever
     * these chains did since their last delta is lost, never counted twice. */
    pthread_mutex_lock(&w->lock);
    for (struct wlease *l = w->leases; l; l = l->next)
        l->state = LEASE_ENDED;
    atomic_store(&w->cut, 1);
    pthread_cond_signal(&w->cond);
    pthread_mutex_unlock(&w->lock);
    while (w->pending) {
        struct pending *p = w->pending;
        w->pending = p->next;
        free_pending(p);
    }
}

size_t mf_wlease_list(struct mf_worker *w, uint64_t *ids, uint64_t *epochs, size_t cap)
{
    size_t n = 0;
    for (struct pending *p = w->pending; p && n < cap; p = p->next) {
        ids[n] = p->lease->lease;
        epochs[n] = p->lease->epoch;
        n++;
    }
    pthread_mutex_lock(&w->lock);
    for (struct wlease *l = w->leases; l && n < cap; l = l->next)
        if (l->state != LEASE_ENDED) {
            ids[n] = l->id;
            epochs[n] = l->epoch;
            n++;
        }
    pthread_mutex_unlock(&w->lock);
    return n;
}
