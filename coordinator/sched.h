/* The coordinator's bookkeeping for one running job, without I/O: chain
 * leases with epochs, the idempotent merge of film deltas into the chain
 * groups' films, and which worker should get a free lease. Tested without
 * sockets or threads (tests/unit/test_sched.c). */
#ifndef MF_COORD_SCHED_H
#define MF_COORD_SCHED_H

#include <stddef.h>
#include <stdint.h>

#include "render/film.h"

/* One lease is one chain group's chains. A lease is held by at most one
 * worker at a time; every (re-)issue gets a new epoch, and a delta is
 * applied only under the epoch it was rendered for. */
struct mf_lease {
    uint64_t id;
    uint64_t epoch; /* 0: never issued */
    int group;
    int worker;        /* the holder's id; -1 when free */
    double renew_by;   /* seconds on the coordinator's clock */
    uint64_t last_seq; /* the last sequence applied under this epoch */
    double issued_at;  /* when this epoch was issued */
    double heard_at;   /* when its last delta was applied (or issued_at) */
    int refusals;      /* workers that returned it unrendered since it last rendered */
};

/* A group whose lease comes back unrendered this many times in a row (from
 * one worker or several) fails its job: no worker can load it. */
#define MF_SCHED_MAX_REFUSALS 3

struct mf_sched_counts {
    uint64_t applied, duplicates, stale, unknown, malformed;
    uint64_t issued, reissued;
    uint64_t moved;           /* of the re-issues: leases moved to a joining worker */
    double max_reissue_delay; /* longest silence before an expired lease moved, seconds */
    uint64_t small_proposed, small_accepted, large_proposed, large_accepted;
    uint64_t nonfinite, replay_mismatches;
    uint64_t refused;     /* leases returned unrendered, with a reason */
    uint64_t implausible; /* deltas refused for a sequence jump or too many mutations */
};

struct mf_sched_job {
    int groups, width, height;
    struct mf_film *film;   /* per group: the sums S of the chains' splats */
    uint64_t *mutations;    /* per group */
    struct mf_lease *lease; /* per group */
    struct mf_sched_counts counts;
};

/* first_lease_id numbers the job's leases (ids first .. first + groups - 1). */
int mf_sched_job_init(struct mf_sched_job *j, int groups, int width, int height,
                      uint64_t first_lease_id);
void mf_sched_job_close(struct mf_sched_job *j);

/* The lease with this id, or NULL. */
struct mf_lease *mf_sched_find(struct mf_sched_job *j, uint64_t lease_id);

/* Hands a free lease to worker: a new epoch, renew_by = now + timeout. */
void mf_sched_issue(struct mf_sched_job *j, struct mf_lease *l, int worker, double now,
                    double timeout);
/* The holder is gone or silent: the lease becomes free for re-issue, and
 * whatever still arrives under its old epoch will be rejected. */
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

const char *mf_merge_name(enum mf_merge_result r);

#endif
