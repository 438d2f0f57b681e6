/* Receiving a blob (a file named by its SHA-256, or any file whose hash is
 * known beforehand) a chunk at a time, as the coordinator does for
 * uploads, the worker for scene files and the client for results. The
 * chunks go, in order, to a temporary file with a unique name (O_EXCL)
 * in the destination's folder, so that two receivers of one file never
 * share one; when the stated size has arrived, the file is closed, its
 * bytes are read back and hashed, and only a file whose hash matches is
 * renamed into place, atomically. Nothing else ever opens the destination
 * for writing.
 *
 * A content-addressed folder names each blob by its hash in hex
 * (mf_blob_path); temporary files there start with MF_BLOB_PART_PREFIX
 * and are never taken for blobs (mf_blob_is_name). File system work only: no sockets, no threads.
 */
#ifndef MF_NET_BLOB_H
#define MF_NET_BLOB_H

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

#include "net/auth.h"

#define MF_BLOB_PATH_MAX 4400
/* How every temporary file a transfer creates is named: ".part-..." */
#define MF_BLOB_PART_PREFIX ".part-"
/* Blobs a coordinator sends at once on one connection; it refuses further
 * requests until one is done, so a worker keeps no more in flight. */
#define MF_BLOB_MAX_SENDS 16

/* One transfer. The caller owns the memory (embed it where the transfer
 * lives); fields are read-only for the caller: want and size as begun,
 * got the bytes written so far. */
struct mf_blob {
    FILE *f; /* NULL: nothing open (before init, after close or completion) */
    uint8_t want[MF_SHA256_BYTES];
    uint64_t size, got;
    char part[MF_BLOB_PATH_MAX];  /* the temporary file */
    char final[MF_BLOB_PATH_MAX]; /* where it goes */
};

/* Begins receiving size bytes whose SHA-256 is sha into final_path: creates
 * the temporary file with mode (narrowed by the umask; the file keeps it
 * once in place: 0600 for a store only its owner reads, 0666 for a user's
 * output). Returns 0, or MF_EIO (errno says why), after which nothing is
 * open. */
int mf_blob_init(struct mf_blob *b, const char *final_path, const uint8_t sha[MF_SHA256_BYTES],
                 uint64_t size, int mode);
/* Writes len bytes at offset, which must be b->got. Returns 0 while more
 * is due, 1 when the last byte came and the verified file is in place.
 * On failure the transfer is closed (its file removed) and the code says
 * why: MF_EPROTO for a chunk out of order or past the stated size, MF_EIO
 * when the file cannot be written or renamed, MF_EINVAL when the bytes do
 * not have the stated hash. len may be 0 (a blob of size 0 completes on
 * its first write). */
int mf_blob_write(struct mf_blob *b, uint64_t offset, const void *data, size_t len);
/* 1 while a transfer is open (begun and neither completed nor failed). */
int mf_blob_is_open(const struct mf_blob *b);
/* Gives up: closes and removes the temporary file. Harmless when nothing
 * is open. */
void mf_blob_close(struct mf_blob *b);

/* The path of the blob with hash sha in the content-addressed folder dir. */
void mf_blob_path(const char *dir, const uint8_t sha[MF_SHA256_BYTES], char *out, size_t n);
/* 1 when dir holds the blob sha with the given size; its modification
 * time becomes now (its last use, for retention and cache trimming). */
int mf_blob_have(const char *dir, const uint8_t sha[MF_SHA256_BYTES], uint64_t size);
/* 1 when name (a file name, no folder) names a blob in a content-addressed
 * folder: 64 lowercase hex digits, as mf_blob_path writes them. */
int mf_blob_is_name(const char *name);

#endif
