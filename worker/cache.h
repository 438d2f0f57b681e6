/* The worker's scene cache kept under a size (issue 11, L6): blobs named
 * by their SHA-256, least recently used first out. A blob's modification
 * time is its last use (mf_blob_have touches it whenever a lease names it).
 * File system work only; what is in use is the caller's to say. */
#ifndef MF_WORKER_CACHE_H
#define MF_WORKER_CACHE_H

#include <stdint.h>

/* Removes the least recently used blobs of blob_dir (64-hex-digit names)
 * until they take at most max_bytes, skipping those for which
 * in_use(user, name) returns 1. Returns how many went. */
int mf_cache_trim(const char *blob_dir, uint64_t max_bytes,
                  int (*in_use)(void *user, const char *name), void *user);

/* Removes every job folder of jobs_dir (hard links to blobs, which would
 * otherwise keep their bytes) for which in_use(user, job) returns 0. */
int mf_cache_sweep_jobs(const char *jobs_dir, int (*in_use)(void *user, const char *job),
                        void *user);

#endif
