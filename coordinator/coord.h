/* The coordinator daemon: one libuv loop serving clients and workers
 * (design section 3). Jobs are queued, their seed pools computed on the
 * loop's thread pool, their chain groups leased to workers, the returned
 * film deltas merged, convergence measured about once a second, and the
 * results written to the data folder. */
#ifndef MF_COORD_COORD_H
#define MF_COORD_COORD_H

#include <stddef.h>

struct mf_coord_options {
    const char *listen;       /* HOST:PORT; port 0 picks a free one */
    const char *data_dir;     /* created if missing */
    const char *client_token; /* NULL: none; required unless listen is loopback */
    const char *worker_token; /* NULL: the client token */
    const char *port_file;    /* optional: the bound port is written here */
    double lease_timeout;     /* seconds (default 10) */
    double heartbeat;         /* seconds workers are asked to use (default timeout / 4) */
    double stats_interval;    /* seconds between convergence updates (default 1) */
    double auth_timeout;      /* seconds an unauthenticated connection may stay (5) */
    int max_unauthenticated;  /* connections (default 64) */
    size_t frame_limit;       /* bytes (default 64 MiB) */
    int pool_threads;         /* 0: one per core */
    int max_running;          /* jobs rendering at once (default 4) */
    size_t max_queued;        /* bytes waiting for one connection before it is dropped (64 MiB) */
    double load_timeout;      /* seconds heartbeats keep a lease that sent no delta yet (300) */
    double keep_days;         /* > 0: finished jobs and unused blobs go after this many days */
    double max_film_bytes;    /* the running jobs' films together (8 GiB; one job always runs) */

    /* Seconds between a running job's film checkpoints (5; 0: none). */
    double checkpoint_interval;
    /* Tests: append a line per applied delta and checkpoint (NULL: none). */
    const char *apply_log;
    /* HOST:PORT of the dashboard, the JSON API and /metrics; NULL: none
     * (http.c). http_port_file (optional) gets the bound HTTP port;
     * http_cert and http_key (PEM files, both or neither) make it HTTPS. */
    const char *http, *http_port_file, *http_cert, *http_key;
};

struct mf_coord;

void mf_coord_options_init(struct mf_coord_options *opt);

/* Binds and prepares; writes a reason to why on failure. */
int mf_coord_create(struct mf_coord **out, const struct mf_coord_options *opt, char *why,
                    size_t why_len);
/* Serves until mf_coord_stop; then closes everything. */
int mf_coord_run(struct mf_coord *c);
/* Safe from any thread and from signal handlers' loop callbacks. */
void mf_coord_stop(struct mf_coord *c);
void mf_coord_destroy(struct mf_coord *c);
int mf_coord_port(const struct mf_coord *c);

#endif
