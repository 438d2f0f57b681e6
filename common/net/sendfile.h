/* Streaming files to one connection as FetchBegin + BlobChunks (chunks of
 * at most MF_CHUNK_BYTES, design section 4), each chunk read and sent as
 * the connection's earlier writes complete: a connection holds about two
 * chunks of its files at once, however big they are. Loop thread only. */
#ifndef MF_NET_SENDFILE_H
#define MF_NET_SENDFILE_H

#include <stdint.h>

#include "net/conn.h"

struct mf_sendfile;

/* A connection's files, sent in order. Zeroed memory is an empty queue. */
struct mf_sendfile_queue {
    struct mf_sendfile *head;
    int count;
};

/* Sends FetchBegin for path (its SHA-256 and size, tagged with request)
 * now, and queues its chunks. Returns 0, MF_EIO when the file cannot be
 * read, or MF_ENOMEM. */
int mf_sendfile_start(struct mf_sendfile_queue *q, struct mf_conn *c, const char *path,
                      uint64_t request);
/* Sends chunks while fewer than two chunks' bytes wait to be written: call
 * it from the connection's on_written. */
void mf_sendfile_pump(struct mf_sendfile_queue *q, struct mf_conn *c);
/* Drops what is still queued (the connection is closing). */
void mf_sendfile_close(struct mf_sendfile_queue *q);

#endif
