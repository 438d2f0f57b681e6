/* The coordinator's job store: SQLite (WAL, synchronous commits) in the
 * data folder. The jobs table lists every job, so that finished jobs can
 * still be listed and fetched after a restart; the checkpoint tables say
 * which film checkpoint of a running job is complete on disk and which
 * (lease, epoch, sequence) high-water marks it includes, and how often a
 * job was resumed (docs/operations.md, "Crash safety"). */
#ifndef MF_COORD_STORE_H
#define MF_COORD_STORE_H

#include <stddef.h>
#include <stdint.h>

struct sqlite3;

struct mf_store {
    struct sqlite3 *db;
};

struct mf_store_job {
    const char *id, *name, *state, *message, *scene, *algo;
    double created, finished; /* seconds since the epoch */
    int width, height;
};

int mf_store_open(struct mf_store *s, const char *path, char *why, size_t why_len);
void mf_store_close(struct mf_store *s);
/* Inserts or replaces the job's row. */
int mf_store_put(struct mf_store *s, const struct mf_store_job *job);
/* Removes the job's row (retention). */
int mf_store_delete(struct mf_store *s, const char *id);
/* Calls fn for every row, oldest first. */
int mf_store_each(struct mf_store *s, void (*fn)(void *user, const struct mf_store_job *job),
                  void *user);

/* A running job's last complete film checkpoint (checkpoint.c). */
struct mf_store_checkpoint {
    uint64_t serial;    /* 1, 2, ... per job; the film file carries the same */
    uint64_t mutations; /* in the checkpointed films */
    double elapsed;     /* the job's seconds since its pool started, at the snapshot */
    double wall;        /* seconds since the epoch, at the snapshot */
    double rate;        /* mutations per second just before the snapshot */
    int clean;          /* written at shutdown: nothing was merged after it */
};

/* What a checkpoint's films include of one lease: every delta of
 * (lease, epoch) up to sequence. */
struct mf_store_lease_mark {
    uint64_t lease, epoch, sequence;
};

/* Records a checkpoint and its leases' marks in one transaction (the
 * previous ones of the job are replaced). */
int mf_store_checkpoint_put(struct mf_store *s, const char *job,
                            const struct mf_store_checkpoint *c,
                            const struct mf_store_lease_mark *marks, size_t n);
/* Returns 1 and fills c when the job has a checkpoint, 0 when not, or
 * MF_EIO. */
int mf_store_checkpoint_get(struct mf_store *s, const char *job, struct mf_store_checkpoint *c);
/* Removes the job's checkpoint rows (it has ended). */
int mf_store_checkpoint_delete(struct mf_store *s, const char *job);
/* How often the job was resumed after a restart, and the mutations those
 * restarts lost (estimated); 0 and 0 when never. */
int mf_store_restarts_get(struct mf_store *s, const char *job, int *restarts, double *lost);
int mf_store_restarts_put(struct mf_store *s, const char *job, int restarts, double lost);

#endif
