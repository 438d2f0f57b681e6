/* The coordinator's HTTP face (docs/http.md): a dashboard, a JSON API and
 * Prometheus metrics, served by libmicrohttpd on its own threads.
 *
 * Threads: nothing on the HTTP server's threads touches the coordinator's
 * state. The loop builds a snapshot about twice a second
 * (http_snapshot.c) and publishes it under the lock; the HTTP threads
 * answer from the published snapshot only. A cancel goes the other way:
 * the HTTP thread queues the job's id under the lock and wakes the loop
 * with uv_async_send, and the loop does the cancel (http.c).
 *
 * Ownership: struct mf_coord owns its mf_http (co->http). A blob (a
 * JSON text, a PNG) is reference counted: the loop's cache and every
 * published snapshot that names it hold a reference, and so does a
 * response being sent. */
#ifndef MF_COORD_HTTP_H
#define MF_COORD_HTTP_H

#include <pthread.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdint.h>

#include <uv.h>

#include "net/auth.h"

struct mf_coord;
struct MHD_Daemon;

struct http_blob {
    atomic_int refs;
    size_t len;
    char data[]; /* len bytes, and a terminating NUL */
};

/* A new blob holding a copy of data (one reference), or NULL. */
struct http_blob *http_blob_new(const void *data, size_t len);
/* Takes ownership of the string text (jansson's json_dumps); NULL in,
 * NULL out. */
struct http_blob *http_blob_take(char *text);
struct http_blob *http_blob_ref(struct http_blob *b);
/* NULL is a no-op. */
void http_blob_unref(struct http_blob *b);

struct http_job_view {
    char id[40];
    int ended;              /* done, failed or cancelled: no more events */
    struct http_blob *json; /* the job's JSON (docs/http.md) */
    struct http_blob *png;  /* the tone-mapped image; NULL: none, or see png_path */
    char png_path[4200];    /* a finished job's result.png on disk ("" if none) */
};

struct http_snapshot {
    uint64_t generation;
    struct http_blob *jobs;    /* GET /api/v1/jobs */
    struct http_blob *workers; /* GET /api/v1/workers */
    struct http_blob *metrics; /* GET /metrics */
    struct http_job_view *job;
    size_t job_count;
};

/* Per job, what the loop keeps between snapshots so that a costly part
 * (the image, the regions, the tiles) is redone only when the job's
 * statistics have changed, and at most as often as it is cheap. */
struct http_cache {
    char id[40];
    int seen;           /* still among the jobs at the last build */
    size_t trace_count; /* of the job when its parts were made */
    int state;
    double next_parts; /* when the parts may be made again */
    struct http_blob *png;
    void *regions, *tiles; /* json_t: per-group regions, per-tile R-hat/ESS */
};

#define HTTP_CANCEL_QUEUE 64

struct mf_http {
    struct mf_coord *co;
    struct MHD_Daemon *mhd;
    int port;
    char token[MF_TOKEN_MAX]; /* "" on loopback without a client token: open */
    char *tls_cert, *tls_key; /* PEM text with --http-cert and --http-key; NULL: plain HTTP */
    /* Under lock: the published snapshot, the stop flag, the cancels. */
    pthread_mutex_t lock;
    pthread_cond_t published;
    struct http_snapshot snap;
    int stopping;
    char cancel[HTTP_CANCEL_QUEUE][40];
    int cancel_count;
    /* The loop's own. */
    uv_async_t wake;
    uv_timer_t timer;
    double timer_due, next_publish;
    int open_handles; /* while closing: the timer and the wake-up */
    struct http_cache *cache;
    size_t cache_count, cache_cap;
};

/* http.c: starts the server on co->opt.http (after the coordinator's own
 * socket is bound); refuses a non-loopback address without a client
 * token. Writes a reason to why on failure. */
int http_start(struct mf_coord *co, char *why, size_t why_len);
/* Stops the server's threads and closes the loop's handles (the caller
 * runs the loop once more before closing it); frees the rest in its close
 * callback. NULL-safe. */
void http_stop(struct mf_coord *co);

/* http_snapshot.c, on the loop: builds a snapshot of co into out (every
 * blob with one reference), using and refreshing the cache. */
int http_snapshot_build(struct mf_http *h, struct http_snapshot *out);
/* Drops every reference a snapshot holds. */
void http_snapshot_clear(struct http_snapshot *s);
/* Frees the cache. */
void http_cache_clear(struct mf_http *h);

/* http_events.c, on an HTTP thread: answers c with job id's event
 * stream (a struct MHD_Connection; the result is an enum MHD_Result). */
struct MHD_Connection;
int http_events_send(struct mf_http *h, struct MHD_Connection *c, const char *id);

/* http_metrics.c, on the loop: the Prometheus text (format 0.0.4). */
char *http_metrics_text(struct mf_coord *co);
/* The loop's lag: the timer was due at due and fired at now (seconds). */
void http_metrics_lag(struct mf_coord *co, double due, double now);

#endif
