/* The coordinator's job store: one SQLite table in the data folder, so
 * that finished jobs can still be listed and fetched after a restart, and
 * jobs a restart interrupted are reported as such. */
#ifndef MF_COORD_STORE_H
#define MF_COORD_STORE_H

#include <stddef.h>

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

#endif
