/* A coordinator and workers in this process, on an ephemeral loopback port,
 * each on its own thread with its own event loop: what `metrofarm render
 * --algo pssmlt|mmlt` renders through (the same code paths as a farm), and
 * what tests and benchmarks start a farm with. Both roles use one random
 * token, made for this farm (in token, and in the file token_path with
 * mode 600): other local users cannot join it or submit to it. */
#ifndef MF_CLI_FARM_LOCAL_H
#define MF_CLI_FARM_LOCAL_H

#include <pthread.h>

#include "engine/engine.h"

#define MF_FARM_LOCAL_MAX 16
struct mf_coord;
struct mf_worker;
struct mf_farm_local {
    char dir[4096], addr[64];
    char token[72], token_path[4200];
    struct mf_coord *coord;
    pthread_t coord_thread;
    struct mf_worker *worker[MF_FARM_LOCAL_MAX];
    pthread_t worker_thread[MF_FARM_LOCAL_MAX];
    int workers;
};
/* delta_compression: the workers' (MF_DELTA_COMPRESSION_*, worker.h;
 * AUTO leaves it out, since they reach the coordinator on loopback). */
int mf_farm_local_start(struct mf_farm_local *f, int workers, int threads, int delta_compression,
                        char *why, size_t why_len);
void mf_farm_local_stop(struct mf_farm_local *f);

/* Renders scene through a local farm of workers: submits it, watches it
 * (quiet: only its last status), fetches out (and png) and prints the
 * summary; returns an exit code (render_cmd.h, farm_cmd.h). */
int mf_farm_local_render(const char *scene, const struct mf_engine_options *opt, int width,
                         int height, const char *out, const char *png, int quiet, int workers);

#endif
