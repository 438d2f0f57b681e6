/* Owns the executor thread and the round threads it starts, and frees the
 * leases and jobs that have ended (reap). */
#include "executor.h"

#include <math.h>
#include <stdlib.h>
#include <time.h>

#include "base/array.h"
#include "base/clock.h"
#include "base/error.h"
#include "base/fanout.h"
#include "base/log.h"
#include "net/local_film.h"
#include "wdelta.h"
#include "wjob.h"
#include "wlease.h"

struct round {
    struct mf_worker *w;
    struct wlease **leases;
    size_t lease_count;
    size_t items;
    atomic_size_t next;
    uint64_t per_chain;
    atomic_int error;
    atomic_int advanced; /* some chain made mutations */
};

struct round_arg {
    struct round *r;
    int thread;
};

/* A chain's first mutations: from the state a previous holder handed back
 * when it replays (the same C* as it had there), else from its pool
 * sample. Under the lease's lock. */
static int start_chain(struct wlease *ls, struct wchain *ch, struct mf_mlt_worker *mw,
                       const struct mf_mlt_setup *s)
{
    int rc = 1;
    if (ch->has_handed) {
        rc = mf_chain_resume(&ch->c, mw, s, ch->pool_index, ch->depth, &ch->handed, ch->reseed,
                             ch->key);
        /* A state that does not replay here (another build or CPU) is
         * counted like a pool sample that does not. */
        ls->replay_mismatches += rc == 1;
        mf_chain_state_close(&ch->handed);
        ch->has_handed = 0;
        if (rc == 0) {
            ls->continued++;
            ch->started = 1;
            return 0;
        }
    }
    rc = mf_chain_start(&ch->c, mw, s, ch->key, ch->pool_index, ch->depth, ch->weight);
    if (rc == 1) {
        /* The replay disagrees with the pool (a different build or
         * CPU): counted, and the chain runs from what it replayed. */
        ls->replay_mismatches++;
        rc = 0;
    }
    ls->from_pool += rc == 0;
    ch->started = rc == 0;
    return rc;
}

static void *on_round_thread(void *arg)
{
    struct round_arg *ra = arg;
    struct round *r = ra->r;
    for (;;) {
        size_t k = atomic_fetch_add(&r->next, 1);
        if (k >= r->items || atomic_load(&r->error) || atomic_load(&r->w->cut))
            break;
        /* Item k: chain k / n of lease k % n, so that consecutive items
         * belong to different leases and threads rarely wait for one
         * lease's film. */
        size_t l = k % r->lease_count, c = k / r->lease_count;
        struct wlease *ls = r->leases[l];
        if (c >= ls->chain_count)
            continue;
        struct wchain *ch = &ls->chains[c];
        struct mf_mlt_worker *mw = &ls->job->scratch[ra->thread].w;
        const struct mf_mlt_setup *s = &ls->job->setup;
        pthread_mutex_lock(&ls->lock);
        int rc = 0;
        if (!ch->started)
            rc = start_chain(ls, ch, mw, s);
        if (rc == 0 && ch->started && ch->c.c_cur > 0.0f) {
            rc = mf_chain_run(&ch->c, mw, s, r->per_chain, &ls->film);
            ls->mutations += r->per_chain;
            atomic_store_explicit(&r->advanced, 1, memory_order_relaxed);
        }
        pthread_mutex_unlock(&ls->lock);
        if (rc < 0)
            atomic_store(&r->error, rc);
    }
    return NULL;
}

/* Under w->lock: drops ended leases and jobs nobody uses. */
static void reap(struct mf_worker *w)
{
    for (struct wlease **pl = &w->leases; *pl;) {
        struct wlease *l = *pl;
        if (l->state == LEASE_ENDED) {
            *pl = l->next;
            l->job->leases--;
            mf_wlease_destroy(l);
        } else {
            pl = &l->next;
        }
    }
    for (struct wjob **pj = &w->jobs; *pj;) {
        struct wjob *j = *pj;
        if (j->leases == 0) {
            *pj = j->next;
            mf_wjob_destroy(j);
        } else {
            pj = &j->next;
        }
    }
}

/* Under w->lock: a lease's last delta, encoded at once (it ends). */
static void take_now(struct mf_worker *w, struct wlease *l)
{
    struct wdelta *m = mf_wdelta_take(w, l, 0.0, 1);
    if (mf_wdelta_encode(w, m) < 0) {
        mf_wdelta_free(m);
        return;
    }
    mf_wdelta_push(w, m);
}

/* The deltas a round took, their films taken and encoded by all render
 * threads together: one thread alone would leave the others waiting (a
 * film a lease a round; 16 leases of 256x256 take about 50 ms, 5 % of a
 * one-second round on two threads, and at 1024x1024 taking the films
 * alone took 0.2-0.4 s). Encodings touch only their own delta, its
 * lease's film and w's options. */
struct encode_work {
    struct mf_worker *w;
    struct wdelta **items;
    size_t count;
    atomic_size_t next;
};

struct encode_arg {
    struct encode_work *work;
};

static void *on_encode_thread(void *arg)
{
    struct encode_work *e = ((struct encode_arg *)arg)->work;
    for (;;) {
        size_t k = atomic_fetch_add(&e->next, 1);
        if (k >= e->count)
            break;
        if (mf_wdelta_encode(e->w, e->items[k]) < 0)
            e->items[k]->parts = 0; /* nothing to send; freed by the caller */
    }
    return NULL;
}

static void encode_all(struct mf_worker *w, struct wdelta *taken)
{
    size_t n = 0;
    for (struct wdelta *m = taken; m; m = m->next)
        n++;
    struct wdelta **items = n > 1 && w->threads > 1 ? malloc(n * sizeof(*items)) : NULL;
    if (items == NULL) { /* one delta, one thread, or no memory for the list */
        for (struct wdelta *m = taken; m; m = m->next)
            if (mf_wdelta_encode(w, m) < 0)
                m->parts = 0;
        return;
    }
    struct encode_work e = {.w = w, .items = items, .count = n};
    atomic_init(&e.next, 0);
    size_t i = 0;
    for (struct wdelta *m = taken; m; m = m->next)
        items[i++] = m;
    struct encode_arg args[MF_FANOUT_MAX];
    int threads = w->threads < MF_FANOUT_MAX ? w->threads : MF_FANOUT_MAX;
    for (int t = 0; t < threads; t++)
        args[t].work = &e;
    mf_fan_out(threads, on_encode_thread, args, sizeof(args[0]));
    free(items);
}

/* The time between a lease's deltas: delta_seconds, longer when the
 * deltas would otherwise exceed ~32 MiB/s (dense films of a megapixel and
 * more: every lease sends 12 bytes per pixel). */
static double delta_period(const struct mf_worker *w, struct wlease **ls, size_t n)
{
    double bytes = 0.0;
    for (size_t i = 0; i < n; i++)
        bytes += 12.0 * (double)ls[i]->film.width * (double)ls[i]->film.height;
    return fmax(w->opt.delta_seconds, bytes / (32.0 * 1024.0 * 1024.0));
}

/* Whether l's delta goes after this round: when it ends; after every
 * round of a job with a mutation budget (its rounds are capped so that
 * each chain reports 16 times, and the coordinator stops the job on the
 * mutations it has merged); otherwise a delta period after its last, and
 * its first a delta_seconds after its start (a megapixel job's period is
 * seconds, and a lease that sends nothing within the coordinator's load
 * timeout is let go). The short rounds while the round length grows from
 * 16 mutations a chain add to the film and send nothing: each sent every
 * lease's whole film before (at 1024x1024, 16 leases of 12 MB in each of
 * the first five rounds, for a few hundred thousand mutations). */
static int delta_due(const struct mf_worker *w, const struct wlease *l, double period, double now)
{
    if (l->state == LEASE_FLUSHING || l->segment_cap)
        return 1;
    double wait = l->sequence == 0 ? w->opt.delta_seconds : period;
    return now - l->sent_at >= 0.9 * wait;
}

/* The deltas due after a round, taken under w->lock, are encoded outside
 * it (the loop thread's heartbeats need the lock), then queued. */
static void send_round(struct mf_worker *w, struct wlease **ls, size_t n, double period)
{
    struct wdelta *taken = NULL, **tail = &taken;
    double now = mf_clock_now();
    pthread_mutex_lock(&w->lock);
    for (size_t i = 0; i < n; i++)
        if (ls[i]->state != LEASE_ENDED) {
            int last = ls[i]->state == LEASE_FLUSHING;
            if (!delta_due(w, ls[i], period, now))
                continue;
            struct wdelta *m = mf_wdelta_take(w, ls[i], now - ls[i]->sent_at, last);
            ls[i]->sent_at = now;
            if (m) {
                *tail = m;
                tail = &m->next;
            }
            if (last)
                ls[i]->state = LEASE_ENDED;
        }
    pthread_mutex_unlock(&w->lock);
    encode_all(w, taken);
    pthread_mutex_lock(&w->lock);
    while (taken) {
        struct wdelta *next = taken->next;
        taken->next = NULL;
        if (taken->parts > 0)
            mf_wdelta_push(w, taken);
        else
            mf_wdelta_free(taken);
        taken = next;
    }
    pthread_mutex_unlock(&w->lock);
}

/* Under w->lock: leases asked to flush between rounds send their last
 * delta now. */
static void flush_leases(struct mf_worker *w)
{
    int flushed = 0;
    for (struct wlease *l = w->leases; l; l = l->next)
        if (l->state == LEASE_FLUSHING) {
            take_now(w, l);
            l->state = LEASE_ENDED;
            flushed = 1;
        }
    if (flushed)
        uv_async_send(&w->wake);
}

/* Under w->lock, while draining: last deltas, and every lease handed back. */
static void drain(struct mf_worker *w, struct wlease **ls, size_t n)
{
    for (size_t i = 0; i < n; i++) {
        take_now(w, ls[i]);
        ls[i]->state = LEASE_ENDED;
    }
    reap(w);
    atomic_store(&w->executor_done, 1);
}

/* Under w->lock: nothing to do, or the socket is behind: wait rather than
 * pile up deltas. */
static void idle(struct mf_worker *w)
{
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    ts.tv_nsec += 50 * 1000 * 1000;
    if (ts.tv_nsec >= 1000000000L) {
        ts.tv_sec++;
        ts.tv_nsec -= 1000000000L;
    }
    pthread_cond_timedwait(&w->cond, &w->lock, &ts);
}

/* A round in which no chain moved (every chain stuck at C* = 0, or none
 * started) took no time: the next one waits out a delta period, or until
 * a lease comes, ends or the worker stops. Without the wait such a lease
 * sent a delta a round, as fast as the worker could make them (a spinning
 * core, and up to the queue cap of deltas ahead of any other lease's). */
static void pause_after_idle_round(struct mf_worker *w, uint64_t gen)
{
    pthread_mutex_lock(&w->lock);
    /* What came since the round's leases were listed (a lease ended, one
     * started) signalled before this wait began: it is seen here. */
    if (!atomic_load(&w->quit) && !atomic_load(&w->draining) && !atomic_load(&w->cut) &&
        w->lease_gen == gen) {
        struct timespec ts;
        clock_gettime(CLOCK_REALTIME, &ts);
        double s = (double)ts.tv_sec + ts.tv_nsec * 1e-9 + w->opt.delta_seconds;
        ts.tv_sec = (time_t)s;
        ts.tv_nsec = (long)((s - (double)ts.tv_sec) * 1e9);
        pthread_cond_timedwait(&w->cond, &w->lock, &ts);
    }
    pthread_mutex_unlock(&w->lock);
}

/* One round: per_chain mutations of every chain of the n leases, spread
 * over the render threads. Returns its wall time; *advanced says whether
 * any chain made mutations. */
static double run_round(struct mf_worker *w, struct wlease **ls, size_t n, size_t most,
                        uint64_t per_chain, int *advanced)
{
    struct round r = {
        .w = w, .leases = ls, .lease_count = n, .items = n * most, .per_chain = per_chain};
    atomic_init(&r.next, 0);
    atomic_init(&r.error, 0);
    atomic_init(&r.advanced, 0);
    struct round_arg args[64];
    pthread_t tids[64];
    int threads = w->threads < 64 ? w->threads : 64, started = 1;
    double t0 = mf_clock_now();
    for (int t = 0; t < threads; t++)
        args[t] = (struct round_arg){&r, t};
    for (int t = 1; t < threads; t++) {
        if (pthread_create(&tids[t], NULL, on_round_thread, &args[t]) != 0)
            break;
        started++;
    }
    on_round_thread(&args[0]);
    for (int t = 1; t < started; t++)
        pthread_join(tids[t], NULL);
    double dt = mf_clock_now() - t0;
    if (atomic_load(&r.error))
        mf_log_error("worker: a chain failed: %s", mf_strerror(atomic_load(&r.error)));
    *advanced = atomic_load(&r.advanced);
    return dt;
}

/* Rounds of about a delta period. */
static uint64_t next_per_chain(uint64_t per_chain, double period, double dt)
{
    double f = fmin(fmax(period / fmax(dt, 1e-6), 0.5), 4.0);
    return (uint64_t)fmax(1.0, fmin((double)per_chain * f, 1e7));
}

static void *on_executor_thread(void *arg)
{
    struct mf_worker *w = arg;
    uint64_t per_chain = 16;
    struct wlease **ls = NULL;
    size_t ls_cap = 0;
    while (!atomic_load(&w->quit)) {
        pthread_mutex_lock(&w->lock);
        /* Ends from here on cut the coming round; those before are
         * flushed and reaped now. */
        atomic_store(&w->cut, 0);
        uint64_t gen = w->lease_gen;
        flush_leases(w);
        reap(w);
        size_t n = 0, most = 0;
        uint64_t cap = 0;
        for (struct wlease *l = w->leases; l; l = l->next) {
            if (mf_array_reserve((void **)&ls, &ls_cap, n + 1, sizeof(*ls)) < 0)
                break;
            ls[n++] = l;
            if (l->chain_count > most)
                most = l->chain_count;
            if (l->segment_cap && (cap == 0 || l->segment_cap < cap))
                cap = l->segment_cap;
        }
        if (atomic_load(&w->draining)) {
            drain(w, ls, n);
            pthread_mutex_unlock(&w->lock);
            uv_async_send(&w->wake);
            break;
        }
        /* Films left in memory for a coordinator of this process count
         * as queued until it takes them. */
        if (n == 0 || atomic_load(&w->queued_bytes) + mf_local_film_bytes(w) > w->opt.queue_cap) {
            idle(w);
            pthread_mutex_unlock(&w->lock);
            continue;
        }
        pthread_mutex_unlock(&w->lock);
        if (cap && per_chain > cap)
            per_chain = cap;
        int advanced = 0;
        double dt = run_round(w, ls, n, most, per_chain, &advanced);
        double period = delta_period(w, ls, n);
        send_round(w, ls, n, period);
        uv_async_send(&w->wake);
        if (!advanced) {
            pause_after_idle_round(w, gen);
            continue;
        }
        /* A cut round's time says nothing of a whole one's. */
        if (!atomic_load(&w->cut))
            per_chain = next_per_chain(per_chain, period, dt);
    }
    free(ls);
    return NULL;
}

int mf_executor_start(struct mf_worker *w)
{
    if (pthread_create(&w->executor, NULL, on_executor_thread, w) != 0)
        return MF_ENOMEM;
    w->executor_started = 1;
    return 0;
}

void mf_executor_wake(struct mf_worker *w)
{
    pthread_mutex_lock(&w->lock);
    pthread_cond_signal(&w->cond);
    pthread_mutex_unlock(&w->lock);
}

void mf_executor_stop(struct mf_worker *w)
{
    atomic_store(&w->quit, 1);
    atomic_store(&w->cut, 1);
    mf_executor_wake(w);
    if (w->executor_started)
        pthread_join(w->executor, NULL);
    w->executor_started = 0;
}
