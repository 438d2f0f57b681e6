/* What a job needs to continue after a restart, as files in its folder
 * (docs/operations.md, "Crash safety"): job.rec, written before the
 * Submit is acknowledged (its options and files), and prep.rec, written
 * by the seed pool's thread before the job starts leasing (the separate
 * pass, b* and se per class, each chain's start). Every file is written
 * atomically: a temporary file, fsync, rename, fsync of the folder.
 *
 * The records hold some structs as their bytes, with the struct's size
 * in the header: a coordinator reads the records of its own build's
 * layout, and refuses others with a reason. */
#ifndef MF_COORD_RECORD_H
#define MF_COORD_RECORD_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

/* A growing byte buffer; failed is set once an allocation fails. */
struct record_buf {
    uint8_t *data;
    size_t len, cap;
    int failed;
};

void record_put(struct record_buf *b, const void *data, size_t n);
void record_put_u64(struct record_buf *b, uint64_t v);
void record_put_str(struct record_buf *b, const char *s);
void record_buf_free(struct record_buf *b);

/* A file read in order; failed is set on a short read (and stays set:
 * every later get reads zeros). */
struct record_in {
    FILE *f;
    int failed;
};

void record_get(struct record_in *r, void *out, size_t n);
uint64_t record_get_u64(struct record_in *r);
/* Reads a string written by record_put_str into out (truncated to n - 1). */
void record_get_str(struct record_in *r, char *out, size_t n);
/* Reads a size written by record_put_u64 and fails unless it is want. */
void record_expect(struct record_in *r, uint64_t want);

/* One piece of a file being written. */
struct record_part {
    const void *data;
    size_t len;
};

/* Writes the parts one after another to path, atomically and durably.
 * Returns 0 or MF_EIO (the temporary file is removed). */
int record_write_atomic(const char *path, const struct record_part *parts, size_t n);

struct job;
/* job.rec: the options, resolution, name, scene and files of a Submit. */
int record_job_save(const struct job *j);
/* Fills j's options, files, scene and name from its job.rec. */
int record_job_load(struct job *j, char *why, size_t why_len);
/* prep.rec: the job's chains' setup and the pool's result (j->setup,
 * j->prep), the separate pass's image and per-pixel variance included.
 * Called on the pool's thread. A prep.rec of the layout before the
 * variance loads with j->prep.direct_var NULL (unknown, counted as 0 in
 * the job's error), and the load logs that once. */
int record_prep_save(const struct job *j);
int record_prep_load(struct job *j, char *why, size_t why_len);

#endif
