/* The worker daemon: connects out to a coordinator, fetches each job's
 * scene once (cached by content hash), runs the chains of its leases on
 * one thread per core, and streams one film delta per lease about every
 * second (design section 3). Only the loop thread touches the socket;
 * render threads hand deltas to it through a queue and uv_async_send. */
#ifndef MF_WORKER_WORKER_H
#define MF_WORKER_WORKER_H

#include <stddef.h>
#include <stdint.h>

struct mf_worker_options {
    const char *coordinator; /* HOST:PORT */
    const char *token_file;  /* NULL: no token (loopback coordinators) */
    const char *name;        /* NULL: host name and pid */
    const char *cache_dir;   /* NULL: $XDG_CACHE_HOME/metrofarm or ~/.cache/metrofarm */
    int threads;             /* 0: one per core */
    double delta_seconds;    /* target time between deltas (default 1) */
    size_t queue_cap;        /* bytes of unsent deltas before rendering pauses (256 MiB) */
    size_t frame_limit;      /* bytes (default 64 MiB) */
    size_t delta_part_bytes; /* a tiled delta's compressed tiles per frame (0: frame_limit / 4) */
    double backoff_max;      /* seconds between reconnect attempts at most (default 10) */
    int exit_when_idle;      /* tests: exit once the coordinator has gone away */
    uint64_t cache_max;      /* > 0: bytes the cached blobs may take (least recently used go) */
    int tls;                 /* TLS even to a loopback coordinator (always off loopback) */
    int delta_compression;   /* MF_DELTA_COMPRESSION_*: AUTO leaves it out on loopback */
    int local_films;         /* the coordinator may be in this process: films stay in memory */
};

enum {
    MF_DELTA_COMPRESSION_AUTO = 0,
    MF_DELTA_COMPRESSION_ON,
    MF_DELTA_COMPRESSION_OFF,
};

struct mf_worker;

void mf_worker_options_init(struct mf_worker_options *opt);
int mf_worker_create(struct mf_worker **out, const struct mf_worker_options *opt, char *why,
                     size_t why_len);
/* Runs until mf_worker_stop (or a fatal error); returns 0 after a clean
 * shutdown, in which the last deltas were sent and the leases returned. */
int mf_worker_run(struct mf_worker *w);
/* Asks for a clean shutdown; async-signal-safe. */
void mf_worker_stop(struct mf_worker *w);
void mf_worker_destroy(struct mf_worker *w);

/* What the worker has sent of film deltas (benchmarks): deltas, frames
 * and their bytes on the wire, and the bytes the same deltas would take
 * dense (12 a pixel); first and last are when (mf_clock_now, ms) the
 * first and the last were sent. Any thread; a snapshot. */
struct mf_worker_delta_counts {
    uint64_t deltas, frames, bytes, dense_bytes, first_ms, last_ms;
};
void mf_worker_get_delta_counts(struct mf_worker *w, struct mf_worker_delta_counts *out);

#endif
