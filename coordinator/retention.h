/* Removing what the coordinator no longer needs (issue 11, L6): the
 * folders of finished jobs past the retention time, the folders failed
 * submits leave behind, and blobs that no unfinished job names. The
 * decisions (which job, which blob) are the caller's; this module does the
 * file system work (a folder goes with base/path.c's mf_path_remove_tree). */
#ifndef MF_COORD_RETENTION_H
#define MF_COORD_RETENTION_H

/* Removes from blob_dir every blob (a 64-hex-digit name) and every upload
 * left behind (".part-*") last modified before cutoff (seconds since the
 * epoch), except blobs for which in_use(user, name) returns 1. Returns how
 * many files went. */
int mf_retention_sweep_blobs(const char *blob_dir, double cutoff,
                             int (*in_use)(void *user, const char *name), void *user);

#endif
