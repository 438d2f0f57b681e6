/* The worker's state, private to worker/. Each module owns some of these
 * fields and says so in its own top comment; this struct only gathers
 * them, so that every module reaches the others through one pointer.
 * Threads: the first fields are set at creation and only read after; the
 * loop thread owns the session's, the fetches and the pending leases; the
 * executor and the loop share what follows `lock`, under it (or atomic).
 * Scene loads on the thread pool read only the first fields. */
#ifndef MF_WORKER_INTERNAL_H
#define MF_WORKER_INTERNAL_H

#include <pthread.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>
#include <sys/socket.h>
#include <uv.h>

#include "net/auth.h"
#include "net/conn.h"
#include "net/handshake.h"
#include "worker.h"

#define WIRE(name) METROFARM__V1__ENVELOPE__BODY_##name

struct fetch;
struct pending;
struct wdelta;
struct wjob;
struct wlease;

struct mf_worker {
    struct mf_worker_options opt;
    char name[128], cache[4096];
    char blob_dir[4200]; /* <cache>/blobs: the blobs by their SHA-256 */
    char token[MF_TOKEN_MAX];
    struct mf_tls_ctx *tls; /* NULL: plaintext to a loopback coordinator */
    struct sockaddr_storage addr;
    int threads; /* render threads */
    uv_loop_t loop;
    int exit_code; /* mf_worker_run's */
    /* session.c */
    uv_timer_t retry, heartbeat, drain_timer;
    uv_async_t wake, stop_async;
    struct mf_conn *conn;
    struct mf_handshake hs; /* of conn */
    int ready;              /* the handshake is done: the coordinator proved the token */
    int attempts;
    double heartbeat_seconds;
    /* fetch.c */
    uint64_t next_request;
    struct fetch *fetches;
    /* wlease.c: leases waiting for their files or their job's load */
    struct pending *pending;
    /* Shared with the executor, under lock. */
    pthread_mutex_t lock;
    pthread_cond_t cond;
    struct wlease *leases;              /* wlease.c */
    uint64_t lease_gen;                 /* under lock: bumped as each lease starts (wlease.c) */
    struct wjob *jobs;                  /* wjob.c */
    struct wdelta *out_head, *out_tail; /* wdelta.c */
    atomic_size_t queued_bytes;         /* unsent delta bytes, ours plus the socket's */
    atomic_int draining, executor_done, quit;
    /* A lease ended since the round began (or the worker stops): the
     * round stops after the chain segments under way. Cleared by the
     * executor under lock as it lists a round's leases; a lease's end
     * sets it under lock too, so none is missed. */
    atomic_int cut;
    atomic_int tiled;    /* session.c: the coordinator takes tiled deltas (1.2) */
    atomic_int handback; /* session.c: the coordinator takes the chains' states back (1.4) */
    atomic_int raw;      /* session.c: tiles go uncompressed (1.5; a loopback coordinator) */
    atomic_int local;    /* session.c: films stay in memory (1.6; a coordinator of this process) */
    uint64_t session;    /* session.c, loop thread: the Welcome's connection number */
    struct mf_worker_delta_counts sent; /* wdelta.c, under lock */
    /* executor.c */
    pthread_t executor;
    int executor_started;
};

#endif
