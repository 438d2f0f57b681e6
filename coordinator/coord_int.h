/* The coordinator's private state and the functions its files call in one
 * another. Everything here runs on the loop's thread, except where a
 * comment says a thread-pool callback reads a field.
 *
 * Who owns what: struct mf_coord owns its peers (a peer is freed in its
 * connection's close callback, server.c) and its jobs (coord_job_free);
 * a job owns its file lists, scene, films and result. A peer's pointer in
 * a job's watchers or submitter is borrowed and dropped when the peer
 * closes. */
#ifndef MF_COORD_COORD_INT_H
#define MF_COORD_COORD_INT_H

#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>

#include <uv.h>

#include "coord.h"
#include "engine/engine.h"
#include "net/auth.h"
#include "net/blob.h"
#include "net/conn.h"
#include "net/delta_codec.h"
#include "net/sendfile.h"
#include "net/wire.h"
#include "sched.h"
#include "store.h"

#define WIRE(name) METROFARM__V1__ENVELOPE__BODY_##name

enum peer_state { PEER_HELLO, PEER_CHALLENGED, PEER_READY };

/* A tiled delta being assembled from its parts (delta_stage.c). Its parts
 * come in order on the worker's one connection, so a peer has one. The
 * tiles are checked on the loop as they come (index order, sizes, zstd
 * frame headers) and kept compressed: they are decompressed on the
 * thread pool (merge.c). */
struct delta_stage {
    int active, skip; /* skip: not kept, the merge will refuse it anyway */
    uint64_t lease, epoch, sequence;
    uint32_t parts, next;
    struct mf_delta_grid grid;
    int codec;
    uint32_t prev;  /* the last tile's index; UINT32_MAX before the first */
    uint8_t *bytes; /* the tiles' compressed bytes, one after another */
    size_t byte_count, byte_cap;
    uint32_t *index; /* per tile: its index, and where its bytes start */
    size_t *start;
    size_t tile_count, index_cap, start_cap;
};

/* A delta admitted for merging (merge.c): what it adds to one group of
 * one job, held until the thread pool has added its film. Tiled, it
 * holds the stage's compressed tiles, decoded on the pool; dense, the
 * floats. The job outlives it: a job ends only once no item of it is
 * left. */
struct merge_item {
    uv_work_t work;
    struct merge_item *next;
    struct job *job;
    int group, worker_id;
    char worker_name[64];
    struct mf_delta d; /* the counters; its film is set on the pool */
    struct mf_delta_grid grid;
    int codec;
    uint8_t *bytes;
    size_t byte_count;
    uint32_t *index;
    size_t *start;
    size_t tile_count;
    float *rgb; /* dense: the floats; tiled: decoded on the pool */
    size_t floats;
    struct mf_delta_patch *patches;
    size_t held; /* bytes counted in the coordinator's merge_bytes */
    int rc;      /* the pool's: MF_MERGE_APPLIED or MF_MERGE_MALFORMED */
    char why[200];
};

/* What waits for a job's merges (merge.c): nothing on the pool may be
 * adding to its films while the loop reads them. */
enum merge_want {
    MERGE_WANT_STATS = 1,      /* finish_stats_now */
    MERGE_WANT_CHECKPOINT = 2, /* checkpoint_start */
    MERGE_WANT_END = 4,        /* finish_end_now, once nothing is left */
};

#define MERGE_MAX_GROUPS 256

/* A job's merges: per group a queue of admitted items, at most one of
 * them on the thread pool, so that a group's film has one writer. */
struct merge_state {
    struct merge_item *head[MERGE_MAX_GROUPS], *tail[MERGE_MAX_GROUPS];
    uint8_t busy[MERGE_MAX_GROUPS];
    int in_flight;                   /* items on the thread pool */
    size_t waiting;                  /* items queued behind them */
    int hold;                        /* a reader waits: nothing more goes to the pool */
    unsigned wants;                  /* enum merge_want */
    uint64_t merged;                 /* items done, applied or not */
    double latency_sum, latency_max; /* receipt to applied, seconds */
};

struct peer {
    struct mf_coord *co;
    struct mf_conn *conn;
    struct peer *next;
    enum peer_state state;
    int role;
    uint8_t nonce[MF_NONCE_BYTES];      /* our challenge */
    uint8_t peer_nonce[MF_NONCE_BYTES]; /* from Hello (1.1): our proof covers it */
    int wants_proof;
    int same_process;    /* a worker of this process: its deltas' films stay in memory (1.6) */
    uint64_t connection; /* the Welcome's number: the session its films are left under */
    uv_timer_t auth_timer;
    /* Workers. */
    int worker_id;
    char name[64], build[64];
    unsigned cores;
    int leases;
    int leaving;               /* handed a lease back on its own: shutting down, it gets no more */
    uint64_t window_mutations; /* since the last rate update */
    double rate;               /* mutations per second, smoothed */
    double connected_at;
    int counted; /* its refusal is already in a counter */
    int silent;  /* its leases expired and it has not been heard from since */
    double accepted_at;
    struct mf_blob up;              /* the blob being uploaded */
    struct mf_sendfile_queue sends; /* results and blobs being sent */
    struct delta_stage stage;
    double stage_at; /* when the stage's first part came */
};

/* A job's state is the protocol's (net/wire.h names them); these are its
 * values' shorter spellings in the coordinator's files. */
#define JOB_QUEUED MF_WIRE_JOB_QUEUED
#define JOB_POOL MF_WIRE_JOB_POOL
#define JOB_RUNNING MF_WIRE_JOB_RUNNING
/* The grid of regions that per-group estimates are given over (watch, the
 * dashboard). */
#define JOB_REGIONS_X 4
#define JOB_REGIONS_Y 4
#define JOB_DONE MF_WIRE_JOB_DONE
#define JOB_FAILED MF_WIRE_JOB_FAILED
#define JOB_CANCELLED MF_WIRE_JOB_CANCELLED

/* What a job restored from the store still has to do (checkpoint.c). */
enum coord_resume { COORD_RESUME_NONE, COORD_RESUME_QUEUE, COORD_RESUME_RUN };

/* A chain's state as its last holder handed it back (handback.c). */
struct handback {
    struct mf_chain_state s;
    int present; /* s holds a state */
    int issued;  /* s went out with a lease since it was handed back */
};

struct job_worker {
    int worker_id;
    char name[64];
    uint64_t mutations;
};

struct job {
    struct mf_coord *co;
    char id[40], name[128];
    enum mf_wire_job_state state;
    int cancel_requested;
    atomic_int cancel_pool; /* read by the seed pool's threads */
    char message[600];
    char flags[512]; /* which tiles are flagged and why, after the last statistics */
    char dir[4096], scene_path[4200], scene_rel[1024];
    /* The scene's files as the workers fetch them. */
    size_t file_count;
    char **file_path;
    uint8_t (*file_sha)[MF_SHA256_BYTES];
    uint64_t *file_size;
    struct mf_engine_options opt;
    /* Loaded at submit; with the BVH the pool built, kept while the
     * chains run for the second look at the end (finish.c), then freed
     * (coord_job_drop_scene; at once when no chain will run). NULL for a
     * job restored from its prep record (it takes no look). */
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    int looked;  /* the second look has run (or was left out) */
    int looking; /* it is on the thread pool: finish_stop waits for it */
    int ending;  /* the final measure and the result files are on the thread pool */
    struct mf_mlt_setup setup;
    struct mf_engine_prep prep;
    struct mf_sched_job sj;
    struct mf_conv conv;
    int conv_ready;
    /* The last statistics' diagnosis of every tile (conv.tiles entries;
     * NULL before the first with 4 batches), for the dashboard: the
     * diagnosis runs on the thread pool, which adds conv's batches. */
    struct mf_rhat *tile_rhat;
    unsigned char *tile_flag;
    struct mf_conv_sums sums; /* the statistics' per-tile and per-region sums (finish.c) */
    float *image, *se;
    /* Per group, from the last statistics update: the image mean (b* in
     * every group by construction), then, in the same block from
     * group_mean + groups, each group's deviation from the merge over the
     * JOB_REGIONS_X x JOB_REGIONS_Y regions, in units of the groups'
     * spread there (NaN while unknown): figures that can disagree. */
    double *group_mean, *group_region_z;
    double *group_region_mean; /* the same block again: each group's region means as they are */
    struct mf_engine_result res;
    double t_submit, t_start, t_running, t_end;
    double finished_wall; /* seconds since the epoch when it ended; 0 until then */
    uint64_t segment_cap;
    uint64_t last_batch_mutations;
    /* Stopping: the holders were asked for their last deltas. */
    int stopping;
    double next_stats; /* when the statistics may run again */
    int stats_busy;    /* they are being measured on the thread pool */
    enum mf_engine_stop stop_reason;
    double stop_deadline;
    uv_work_t work;
    int work_rc;
    char work_why[300];
    struct job_worker *workers;
    size_t worker_count, worker_cap;
    struct peer **watchers;
    size_t watcher_count, watcher_cap;
    /* While its scene loads at submit (on_load_work): who to answer. */
    struct peer *submitter; /* NULL once it hung up */
    uint64_t submit_request;
    unsigned want_width, want_height;
    struct job *next_loading;
    /* Crash safety (checkpoint.c). */
    enum coord_resume resume;
    int reloading;              /* queued, its scene loading again after a restart */
    int ck_busy;                /* a checkpoint is being written on the thread pool */
    uint64_t ck_serial;         /* the last one snapshotted */
    double ck_next;             /* when the next one is due */
    uint64_t ck_prev_mutations; /* at the last snapshot, for the rate */
    double ck_prev_elapsed;
    double *ck_films;          /* the last snapshot's buffer, kept for the next */
    int restarts;              /* times the job was resumed after a coordinator restart */
    double lost_mutations;     /* merged after a checkpoint and lost to restarts (estimated) */
    uint64_t deltas_in_memory; /* admitted films a worker of this process left in memory */
    char plan_name[MF_PLAN_ITEMS][64]; /* a restored plan's item names */
    /* Per chain k, the state handed back with its last lease (handback.c);
     * NULL until the first hand-back. Not checkpointed: after a restart
     * the chains start from their pool samples. */
    struct handback *handback;
    struct merge_state merge;
    /* The job's end, waiting for its merges (finish_stop). */
    enum mf_engine_stop end_stop;
    enum mf_wire_job_state end_final;
    int end_failed; /* finish_fail: no results */
    /* The regions' merged means and between-group spread, from the last
     * statistics (beside group_region_z; NaN while unknown). */
    double region_mean[JOB_REGIONS_X * JOB_REGIONS_Y], region_sd[JOB_REGIONS_X * JOB_REGIONS_Y];
    int regions_valid;
};

/* Counters that only the metrics read (/metrics, http_metrics.c). The
 * loop's lag: how late the HTTP layer's 100-ms timer fires, in buckets
 * whose upper bounds are http_metrics.c's. */
#define COORD_LAG_BUCKETS 8
struct coord_counters {
    uint64_t bytes_in, bytes_out;               /* of closed connections; open ones add their own */
    uint64_t lag_bucket[COORD_LAG_BUCKETS + 1]; /* the last: above every bound */
    uint64_t lag_count;
    double lag_sum;
    /* Counted on the HTTP server's threads. */
    atomic_uint_fast64_t http_requests, http_auth_failures, http_bad_requests;
};

struct mf_http;

struct mf_coord {
    uv_loop_t loop;
    uv_tcp_t server;
    uv_timer_t tick;
    uv_async_t stop_async;
    struct mf_coord_options opt;
    char data_dir[4096];
    char blob_dir[4200]; /* <data_dir>/blobs */
    char client_token[MF_TOKEN_MAX], worker_token[MF_TOKEN_MAX];
    struct mf_tls_ctx *tls; /* TLS keyed by the tokens; NULL without a token */
    struct peer *peers;
    int unauthenticated;
    struct job **jobs;
    size_t job_count, job_cap;
    struct job *loading; /* submits whose scene is loading, not yet in jobs */
    uint64_t next_lease_id, job_serial;
    int next_worker_id;
    int pool_busy;
    int port;
    double last_stats;
    double next_retention; /* when the next retention sweep runs */
    size_t merge_bytes;    /* held by the merge items of all jobs */
    int merge_paused;      /* the workers are not read until merge_bytes drops */
    double expire_checked; /* when lease_expire last ran (lease.c) */
    struct mf_store store;
    int apply_log; /* --apply-log: a line per applied delta and checkpoint; -1: none */
    /* Counters of what was refused, each with one logged reason. */
    uint64_t bad_frames, auth_failures, refused_connections, bad_requests;
    struct coord_counters counters;
    struct mf_http *http; /* NULL without --http */
};

/* coord.c: the life cycle, the job rows and the tick. */
double coord_wall_clock(void);
/* Writes the job's row to the store (stamping its end time once). */
void coord_store_job(struct job *j);
/* what is "exr", "png" or "report". */
void coord_result_path(const struct job *j, const char *what, char *out, size_t n);
/* Threads for a seed pool or a second look: --pool-threads, else one per
 * core. */
int coord_pool_threads(const struct mf_coord *co);
/* Frees j's scene and BVH (the job needs them no more). */
void coord_job_drop_scene(struct job *j);
/* Frees j and all it owns; NULL is a no-op. */
void coord_job_free(struct job *j);

/* server.c: connections, the handshake, admission before it, sending,
 * and the dispatch of frames by type. */
void server_on_connection(uv_stream_t *server, int status);
/* The handshake's two frames from a peer (dispatch.c routes them). */
void server_on_hello(struct peer *p, const Metrofarm__V1__Hello *h);
void server_on_auth(struct peer *p, const Metrofarm__V1__Auth *a);
/* Closes p's connection with an Error saying why, counted in *counter. */
void server_refuse(struct peer *p, uint64_t *counter, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
/* A peer that does not read what it is sent is closed here. */
void server_send(struct peer *p, mf_envelope_t *env);
/* Fails one request with an Error; the connection stays. */
void server_request_error(struct peer *p, uint64_t request, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
/* Returns UV_EBUSY while MF_ADMISSION_MAX_SENDS files are being sent. */
int server_send_file(struct peer *p, const char *path, uint64_t request);
/* The ready, open worker with that id, or NULL. */
struct peer *server_find_worker(struct mf_coord *co, int worker_id);
/* Harnesses: a peer on a connection with no socket (net/conn.h,
 * mf_conn_new_detached), before its Hello when role is 0, else
 * authenticated as that role (the wire's enum). NULL on no memory. */
struct peer *server_peer_detached(struct mf_coord *co, int role);

/* dispatch.c: the table of which role may send which frame in which
 * state, and the file that handles it; anything else closes the
 * connection with one message naming the frame and the role. */
void dispatch_frame(struct peer *p, const mf_envelope_t *env);

/* blobs.c: the content-addressed blob store. */
/* Places a blob's bytes at a new name: never opens an existing one. */
int blobs_copy_file(const char *from, const char *to);
void blobs_on_chunk(struct peer *p, const Metrofarm__V1__BlobChunk *b);
void blobs_on_request(struct peer *p, const Metrofarm__V1__BlobRequest *b);
/* For mf_retention_sweep_blobs: user is the struct mf_coord. */
int blobs_in_use(void *user, const char *name);

/* intake.c: Submit, the job's files, the scene load off the loop, and
 * the start of queued jobs. */
void intake_on_submit(struct peer *p, const Metrofarm__V1__Submit *s);
void intake_start_jobs(struct mf_coord *co);
/* A job restored from the store loads its scene again and queues. */
void intake_reload(struct job *j);

/* seedpool.c: the seed pool on the thread pool, and the job's chains. */
void seedpool_work(uv_work_t *w);
void seedpool_done(uv_work_t *w, int status);
/* A job's buffers beside its schedule: convergence, image, error, group
 * means, segment length. */
int seedpool_job_buffers(struct job *j);

/* lease.c: issuing, moving, ending and expiring leases (the policy's
 * bookkeeping is sched.c). */
void lease_schedule(struct mf_coord *co);
void lease_rebalance(struct mf_coord *co);
void lease_expire(struct mf_coord *co);
/* The cores of the ready workers that may take leases (Hello.cores). */
unsigned lease_connected_cores(const struct mf_coord *co);
void lease_release_worker(struct mf_coord *co, int worker_id);
void lease_send_end(struct peer *w, const struct mf_lease *l, const char *reason, int flush);
/* Takes back every lease of a job (telling its holder why). */
void lease_end_all(struct job *j, const char *reason);
/* The last delta of lease_id, asked back for a move or a split (how:
 * MF_SCHED_RETURN_*), has come: the lease (now free) goes to worker to,
 * or is split and its first half goes there. */
void lease_returned(struct mf_coord *co, struct job *j, uint64_t lease_id, int how, int to);
int lease_held(const struct job *j);

/* delta.c: film deltas, heartbeats and the workers' credit. */
void delta_on_film(struct peer *p, const Metrofarm__V1__FilmDelta *d);
void delta_on_heartbeat(struct peer *p, const Metrofarm__V1__Heartbeat *h);

/* handback.c: chains' states handed back with their leases. */
/* d (the final part of l's last delta, from its holder p) hands back the
 * chains' states: each is checked and kept, or refused (logged, counted). */
void handback_take(struct peer *p, struct job *j, const struct mf_lease *l,
                   const Metrofarm__V1__FilmDelta *d);
/* Chain k's kept state into seed, through msg, streams and ptrs
 * (MF_STREAM_COUNT each), which borrow it; nothing when it has none. */
void handback_seed(struct job *j, int k, Metrofarm__V1__ChainSeed *seed,
                   Metrofarm__V1__ChainState *msg, Metrofarm__V1__PssStream *streams,
                   Metrofarm__V1__PssStream **ptrs);
void handback_free(struct job *j);

/* delta_stage.c: a tiled delta's parts into one sparse delta. Returns 1
 * when d completes its delta (delta_stage_take moves its tiles to a merge
 * item; none when skip says they were not kept), 0 when more parts are to
 * come, or MF_EPROTO when d was refused (logged and counted as malformed;
 * the parts so far are dropped). */
int delta_stage_add(struct peer *p, struct job *j, const Metrofarm__V1__FilmDelta *d);
/* The complete stage's tiles go to m (which owns them from then on); the
 * stage is empty. */
void delta_stage_take(struct delta_stage *s, struct merge_item *m);
/* Frees what the stage holds (the peer is closing). */
void delta_stage_close(struct delta_stage *s);

/* merge.c: admitted deltas merged into their group's film on the thread
 * pool, one at a time per group, with back-pressure on the workers. */
/* A new item for group g of j, from worker p; NULL on no memory. */
struct merge_item *merge_item_new(struct job *j, int group, const struct peer *p);
void merge_item_free(struct merge_item *m);
/* Takes m (admitted by mf_sched_admit) and queues it. */
void merge_submit(struct merge_item *m);
/* Whether j has merges on the pool or queued. */
int merge_busy(const struct job *j);
/* Returns 1 when no merge of j is on the pool (the caller may read its
 * films now); else holds j's queue and returns 0: what is done once the
 * pool is idle (merge_want) runs it. */
int merge_quiet(struct job *j, enum merge_want want);
/* For the end: 1 when j has nothing on the pool or queued, else the end
 * runs (finish_end_now) once it has. */
int merge_drained(struct job *j);
/* A reader on the thread pool (the statistics): while held, j's merges
 * wait and j does not end; called when none is on the pool (merge_quiet
 * said so). merge_hold_end, on the loop, lets them go on. */
void merge_hold_begin(struct job *j);
void merge_hold_end(struct job *j);
/* A checkpoint's marks (n of them) lowered below the deltas admitted but
 * still queued, which its films do not hold. */
void merge_unapplied_marks(const struct job *j, struct mf_store_lease_mark *marks, size_t n);

/* checkpoint.c: film checkpoints and resuming jobs after a restart. */
/* From the tick: starts the checkpoints that are due. */
void checkpoint_tick(struct mf_coord *co, double now);
/* A due checkpoint of j, now (no merge of j is on the pool). */
void checkpoint_start(struct job *j);
/* At shutdown, after the loop drained: every running job, synchronously. */
void checkpoint_all_now(struct mf_coord *co);
/* The job ended: its film checkpoint and rows go. */
void checkpoint_job_ended(struct job *j);
/* After the loop is up: restored jobs resume (running) or queue again. */
void checkpoint_resume_all(struct mf_coord *co);
/* A line for the apply log (tests count applications from it). */
void checkpoint_note(struct mf_coord *co, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));

/* finish.c: statistics, the stop rule, results, and a job's end. */
/* The statistics, started now on the thread pool (no merge of j is on it). */
void finish_stats_now(struct job *j);
/* The end finish_stop or finish_fail put off while merges ran. */
void finish_end_now(struct job *j);
uint64_t finish_mutations(const struct job *j);
/* Runs from every tick: budgets and stops; with stats_due (every
 * stats_interval) also rates and statistics. */
void finish_tick(struct mf_coord *co, double now, int stats_due);
void finish_tell_watchers(struct job *j);
void finish_fail(struct job *j, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
void finish_stop(struct job *j, enum mf_engine_stop stop, enum mf_wire_job_state final);

/* query.c: what clients ask: status, watch, cancel, fetch, workers. */
void query_send_status(struct peer *p, struct job *only, uint64_t request);
void query_unwatch(struct peer *p);
void query_on_job_query(struct peer *p, const Metrofarm__V1__JobQuery *q);
void query_on_watch(struct peer *p, const Metrofarm__V1__Watch *w);
void query_on_cancel(struct peer *p, const Metrofarm__V1__Cancel *c);
/* Cancels j whatever its state (an ended job is left as it is). */
void query_cancel_job(struct job *j);
struct job *query_find_job(struct mf_coord *co, const char *id);
/* 0..1: the largest share of its budgets (time, mutations, error) used. */
double query_progress(const struct job *j);
void query_on_fetch(struct peer *p, const Metrofarm__V1__Fetch *f);
void query_on_workers(struct peer *p, const Metrofarm__V1__WorkersQuery *q);

#endif
