/* The coordinator's bookkeeping for one running job, without I/O: chain
 * leases with epochs, the idempotent merge of film deltas into the chain
 * groups' films, and the policy that decides how finely a job is sliced
 * and which worker gets, gives up or splits a lease. Tested without
 * sockets or threads (tests/unit/test_sched.c). */
#ifndef MF_COORD_SCHED_H
#define MF_COORD_SCHED_H

#include <stddef.h>
#include <stdint.h>

#include "render/film.h"

/* One lease is a slice of one chain group's chains: chain k belongs to
 * group k mod groups, so the group's chains in order are g, g + groups,
 * g + 2 groups, ..., and a slice is positions first .. first + count - 1
 * of that list (mf_sched_chain). A lease is held by at most one worker at
 * a time; every (re-)issue gets a new epoch, and a delta is applied only
 * under the epoch it was rendered for. A split lease is retired: its two
 * halves are new leases whose epochs continue from its own, so that a
 * chain's (chain, epoch) random-number key never repeats. */
struct mf_lease {
    uint64_t id;
    uint64_t epoch; /* the last issued; 0: never issued */
    int group;
    int first, count;  /* the slice of the group's chains */
    int retired;       /* split in two: never issued again */
    int fresh;         /* not issued yet (its first issue is not a re-issue) */
    int worker;        /* the holder's id; -1 when free */
    double renew_by;   /* seconds on the coordinator's clock */
    uint64_t last_seq; /* the last sequence applied under this epoch */
    double issued_at;  /* when this epoch was issued */
    double heard_at;   /* when its last delta was applied (or issued_at) */
    int refusals;      /* workers that returned it unrendered since it last rendered */
    /* Asked back from its holder (mf_sched_ask_back) for a move or a
     * split: it stays the holder's until its last delta, which brings the
     * chains' states, and then goes to return_to (a move) or is split
     * (the first half to return_to). */
    int returning;   /* 0, MF_SCHED_RETURN_MOVE or MF_SCHED_RETURN_SPLIT */
    int return_to;   /* a worker id */
    double asked_at; /* when it was asked back */
};

#define MF_SCHED_RETURN_MOVE 1
#define MF_SCHED_RETURN_SPLIT 2

/* A group whose lease comes back unrendered this many times in a row (from
 * one worker or several) fails its job: no worker can load it. */
#define MF_SCHED_MAX_REFUSALS 3

struct mf_sched_counts {
    uint64_t applied, duplicates, stale, unknown, malformed;
    uint64_t issued, reissued;
    uint64_t moved;           /* of the re-issues: leases moved to a joining worker */
    uint64_t split;           /* leases split in two for a worker with none */
    double max_reissue_delay; /* longest silence before an expired lease moved, seconds */
    uint64_t small_proposed, small_accepted, large_proposed, large_accepted;
    uint64_t nonfinite, replay_mismatches;
    uint64_t refused;     /* leases returned unrendered, with a reason */
    uint64_t implausible; /* deltas refused for a sequence jump or too many mutations */
    /* Chain states handed back with leases (kept, or refused as not
     * valid), and chains first run by a holder: from a handed-back
     * state, or from their pool start. */
    uint64_t chains_handed_back, handbacks_refused;
    uint64_t chains_continued, chains_from_pool;
};

struct mf_sched_job {
    int groups, chains, width, height;
    struct mf_film *film; /* per group: the sums S of its slices' splats */
    uint64_t *mutations;  /* per group: the sum over its slices */
    /* Every lease the job has had, retired ones included; lease i has id
     * first_id + i. The array grows when a lease splits: pointers into
     * it are valid until the next mf_sched_split. */
    struct mf_lease *lease;
    size_t lease_count, lease_cap;
    uint64_t first_id;
    int frozen; /* the job is stopping: no lease of it is issued, moved or split */
    struct mf_sched_counts counts;
};

/* How many slices each group starts with: the smallest power of two k
 * with groups * k >= 2 * cores (every connected core gets about two
 * leases), at most the most chains a group has (a group with fewer
 * chains gets one slice per chain), at least 1. */
int mf_sched_slices(int groups, int chains, unsigned cores);

/* How many lease ids a job of this many chains may use, retired ones
 * included: a group of n chains can be split into at most 2n - 1 leases
 * over the job's life (halves are never merged again). The job's ids are
 * first_lease_id .. first_lease_id + mf_sched_id_span(chains) - 1. */
uint64_t mf_sched_id_span(int chains);

/* chains >= groups >= 1. Each group's chains are cut into min(slices,
 * its chains) slices of sizes that differ by at most one, numbered from
 * first_lease_id in group order. */
int mf_sched_job_init(struct mf_sched_job *j, int groups, int chains, int width, int height,
                      int slices, uint64_t first_lease_id);
void mf_sched_job_close(struct mf_sched_job *j);

/* The lease with this id (also a retired one), or NULL. */
struct mf_lease *mf_sched_find(struct mf_sched_job *j, uint64_t lease_id);
/* The identity k of chain i (0 <= i < l->count) of lease l. */
int mf_sched_chain(const struct mf_sched_job *j, const struct mf_lease *l, int i);
/* A free lease that is neither retired nor of a frozen job, or NULL. */
struct mf_lease *mf_sched_next_free(struct mf_sched_job *j);

/* Retires the free lease l (worker -1, count >= 2) and adds its two
 * halves, free, with l's epoch, so that their first issue has the next
 * one. Returns 0, MF_EINVAL (held, retired or a single chain) or
 * MF_ENOMEM. Invalidates pointers into j->lease. */
int mf_sched_split(struct mf_sched_job *j, struct mf_lease *l);

/* Hands a free lease to worker: a new epoch, renew_by = now + timeout. */
void mf_sched_issue(struct mf_sched_job *j, struct mf_lease *l, int worker, double now,
                    double timeout);
/* Asks the held lease l back for a move (to worker `to`) or a split
 * (MF_SCHED_RETURN_*): the holder keeps it until its last delta. */
void mf_sched_ask_back(struct mf_sched_job *j, struct mf_lease *l, int how, int to, double now);
/* The holder is gone or silent: the lease becomes free for re-issue (and
 * is no longer being asked back), and whatever still arrives under its
 * old epoch will be rejected. */
void mf_sched_revoke(struct mf_sched_job *j, struct mf_lease *l);
/* The holder returned l unrendered (it cannot load the scene, or refuses
 * the lease): l becomes free. Returns 1 when the job should fail, after
 * MF_SCHED_MAX_REFUSALS refusals of l with no delta applied in between. */
int mf_sched_refuse(struct mf_sched_job *j, struct mf_lease *l);
/* A heartbeat or delta from the holder under the current epoch. */
int mf_sched_renew(struct mf_sched_job *j, uint64_t lease_id, uint64_t epoch, int worker,
                   double now, double timeout);
/* Leases whose holder has not renewed by now are revoked; returns how
 * many, and writes their previous holders to workers (may be NULL). */
int mf_sched_expire(struct mf_sched_job *j, double now, int *workers);

/* A rectangle of a sparse delta: 3 * w * h floats, row by row. */
struct mf_delta_patch {
    int x, y, w, h;
    const float *rgb;
};

struct mf_delta {
    uint64_t lease, epoch, sequence, mutations;
    const float *rgb; /* 3 per pixel; unused when patches is set */
    size_t floats;
    uint64_t small_proposed, small_accepted, large_proposed, large_accepted;
    uint64_t nonfinite, replay_mismatches;
    uint64_t chains_continued, chains_from_pool;
    uint64_t
        max_mutations; /* what the lease's chains can have made since its last delta; 0: no bound */
    double now;        /* the coordinator's clock: becomes the lease's heard_at */
    /* A sparse (tiled) delta: the film is zero outside these rectangles,
     * which must lie inside the film and not overlap (the codec's tiles). */
    const struct mf_delta_patch *patches;
    size_t patch_count;
};

enum mf_merge_result {
    MF_MERGE_APPLIED,
    MF_MERGE_DUPLICATE,   /* sequence already applied: ignored */
    MF_MERGE_STALE,       /* an old epoch: the lease was re-issued since */
    MF_MERGE_UNKNOWN,     /* no such lease in this job */
    MF_MERGE_MALFORMED,   /* wrong film size or non-finite values */
    MF_MERGE_IMPLAUSIBLE, /* a sequence jump, or more mutations than its chains can make */
};

/* Applies d once, dense or sparse, whole or not at all: keyed by (lease,
 * epoch, sequence), so a re-sent delta
 * changes nothing and a delta from a lease's earlier holder is rejected.
 * from_worker must be the current holder. A sequence that skips ahead, or
 * more mutations than d->max_mutations, is refused as implausible. */
enum mf_merge_result mf_sched_merge(struct mf_sched_job *j, const struct mf_delta *d,
                                    int from_worker);

/* mf_sched_merge in three steps, for a merge whose film addition runs on
 * another thread. mf_sched_admit makes the checks of (lease, epoch,
 * sequence), the holder and the mutation bound, and on success
 * (MF_MERGE_APPLIED) moves the lease's sequence on, so that the same
 * delta is never admitted twice; the film is not looked at.
 * mf_sched_add_film checks d's film against film's size and values and
 * adds it (MF_MERGE_APPLIED) or changes nothing (MF_MERGE_MALFORMED); it
 * touches film alone, so it may run off the job's thread while nothing
 * else reads or writes that film. mf_sched_commit then adds d's mutations
 * and counters to group's. A delta admitted but malformed adds nothing:
 * its mutations are not counted, as its film is not. */
enum mf_merge_result mf_sched_admit(struct mf_sched_job *j, const struct mf_delta *d,
                                    int from_worker);
int mf_sched_add_film(struct mf_film *film, const struct mf_delta *d);
void mf_sched_commit(struct mf_sched_job *j, int group, const struct mf_delta *d);

const char *mf_merge_name(enum mf_merge_result r);

/* The policy across workers and jobs. A worker's load is the chains it
 * holds per core (a worker runs one lease's chains on all its threads). */
struct mf_sched_load {
    int worker; /* its id, as in mf_lease.worker */
    unsigned cores;
    int leases, chains; /* what it holds in the jobs counted */
};

/* Sets every entry's leases and chains from what the jobs' leases hold; a
 * lease being asked back counts for the worker it goes to. */
void mf_sched_count_load(struct mf_sched_load *w, size_t n, struct mf_sched_job *const *jobs,
                         size_t njobs);
/* The entry with the fewest chains per core (then the fewest leases per
 * core), or -1 when n is 0. */
int mf_sched_least_loaded(const struct mf_sched_load *w, size_t n);

enum mf_sched_action { MF_SCHED_NONE, MF_SCHED_MOVE, MF_SCHED_SPLIT };

/* One step of rebalancing, decided from the loads: the most loaded
 * worker (per core) gives one of its leases in a job that is not frozen
 * to the least loaded, when that strictly lowers the larger load (MOVE);
 * failing that, when the least loaded holds nothing, the most loaded
 * worker's largest lease of two chains or more is split in two (SPLIT).
 * A lease being asked back is neither moved nor split again.
 * Writes the lease's job and index; returns MF_SCHED_NONE when neither
 * applies. */
struct mf_sched_step {
    enum mf_sched_action action;
    int from, to; /* entries of the load table */
    size_t job;   /* index into jobs */
    size_t lease; /* index into that job's lease array */
};
enum mf_sched_action mf_sched_rebalance_step(const struct mf_sched_load *w, size_t n,
                                             struct mf_sched_job *const *jobs, size_t njobs,
                                             struct mf_sched_step *step);

#endif
