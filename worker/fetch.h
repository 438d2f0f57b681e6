/* Scene files fetched from the coordinator into the cache: a blob named by
 * its SHA-256 in w->blob_dir (<cache>/blobs), requested once however many
 * leases name it, and in place only once its bytes have its hash
 * (net/blob.h). Loop thread only. */
#ifndef MF_WORKER_FETCH_H
#define MF_WORKER_FETCH_H

#include "internal.h"

/* 1 when f is in the cache with its size (and marks it used). */
int mf_fetch_have(const struct mf_worker *w, const Metrofarm__V1__FileRef *f);
/* Requests every file of rs from index from on (those before it are
 * cached) that is neither cached nor already asked for. */
void mf_fetch_request_missing(struct mf_worker *w, const Metrofarm__V1__RenderSetup *rs,
                              size_t from);
/* A FetchBegin and the Blob chunks that follow it; a complete, verified
 * blob lets waiting leases start. */
void mf_fetch_on_begin(struct mf_worker *w, const Metrofarm__V1__FetchBegin *b);
void mf_fetch_on_chunk(struct mf_worker *w, const Metrofarm__V1__BlobChunk *b);
/* The coordinator refused request: its fetch is dropped. */
void mf_fetch_on_error(struct mf_worker *w, uint64_t request);
/* The connection is gone: every fetch is dropped, partial files removed. */
void mf_fetch_drop_all(struct mf_worker *w);

#endif
