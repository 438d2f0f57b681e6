/* A lease's life on this worker: offered by the coordinator, checked,
 * waiting for its files and its job's scene (struct pending), then running
 * (struct wlease) until the coordinator ends it or the connection drops.
 * Pending leases are the loop thread's; running ones are shared with the
 * executor under w->lock. */
#ifndef MF_WORKER_WLEASE_H
#define MF_WORKER_WLEASE_H

#include "internal.h"
#include "render/film.h"
#include "render/mlt.h"

struct wchain {
    _Alignas(64) struct mf_chain c;
    uint64_t id;  /* the chain's identity k */
    uint64_t key; /* its random numbers' (c.id is this key) */
    uint64_t pool_index;
    int depth;
    float weight;
    int started;
    /* The state it was issued with (1.4; owned), until it starts from it:
     * continued with its own random numbers unless reseed. */
    struct mf_chain_state handed;
    int has_handed, reseed;
    uint64_t reported_small_p, reported_small_a, reported_large_p, reported_large_a,
        reported_nonfinite;
};

/* A lease renders while RUNNING. The loop moves it to FLUSHING when the
 * coordinator wants its last delta (the executor sends it, then ENDED) or
 * straight to ENDED when it is revoked or the connection drops (no delta);
 * ENDED leases are reaped between rounds. */
enum lease_state { LEASE_RUNNING, LEASE_FLUSHING, LEASE_ENDED };

struct wlease {
    uint64_t id, epoch;
    struct wjob *job;
    int group;
    uint64_t segment_cap;
    struct wchain *chains;
    size_t chain_count;
    struct mf_film film;
    pthread_mutex_t lock;
    uint64_t sequence;
    double sent_at;                /* when its last delta was taken (or it started) */
    uint64_t mutations;            /* since the last delta */
    uint64_t replay_mismatches;    /* since the last delta */
    uint32_t continued, from_pool; /* chains started since the last delta, by where from */
    enum lease_state state;        /* changed under lock */
    struct wlease *next;
};

/* A lease waiting for its scene's files, or for its job's scene to load.
 * Heartbeats name it all the while, so a slow fetch or load is not taken
 * for a dead worker (the coordinator bounds how long: --load-timeout). */
struct pending {
    Metrofarm__V1__Lease *lease; /* owned (unpacked) */
    mf_envelope_t *env;
    int loading;    /* its files are here; its job is loading off the loop */
    size_t present; /* its first this many files are cached (lease_ready) */
    struct pending *next;
};

/* A Lease frame: refused at once when its names are unsafe, else fetches
 * what is not cached and waits. Takes ownership of env. */
void mf_wlease_offer(struct mf_worker *w, mf_envelope_t *env);
/* Leases whose files are all cached start once their job is loaded; the
 * first of a job starts its load. */
void mf_wlease_try_pending(struct mf_worker *w);
/* The load of job ended (loaded or not, why): its waiting leases start or
 * go back with the reason. */
void mf_wlease_job_loaded(struct mf_worker *w, const char *job, int loaded, const char *why);
/* A LeaseEnd: a waiting lease goes back at once, a running one ends or
 * flushes its last delta. */
void mf_wlease_end(struct mf_worker *w, const Metrofarm__V1__LeaseEnd *e);
/* The connection is gone: every lease ends without a delta. */
void mf_wlease_drop_all(struct mf_worker *w);
/* The ids and epochs of the leases a heartbeat names (at most cap). */
size_t mf_wlease_list(struct mf_worker *w, uint64_t *ids, uint64_t *epochs, size_t cap);
void mf_wlease_destroy(struct wlease *l);

#endif
