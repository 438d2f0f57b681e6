/* The client commands (submit, status, watch, cancel, fetch, workers) and
 * the embedded farm behind `metrofarm render --algo pssmlt|mmlt`. */
#ifndef MF_CLI_FARM_CMD_H
#define MF_CLI_FARM_CMD_H

#include <pthread.h>

#include "engine/engine.h"
#include "net/frame.h"

/* Exit codes of the client commands beyond render's (render_cmd.h). */
enum {
    MF_EXIT_UNREACHABLE = 5, /* no coordinator, or it refused the connection */
    MF_EXIT_JOB_FAILED = 6,  /* the job failed or was cancelled */
    MF_EXIT_NOT_FOUND = 7,   /* no such job */
};

int mf_farm_cmd_main(int argc, char **argv);

/* What the commands are made of, for the embedded farm and benchmarks. */
struct mf_client;
int mf_farm_submit(struct mf_client *c, const char *scene, Metrofarm__V1__JobOptions *o,
                   const char *name, char *job, size_t job_len);
int mf_farm_fetch(struct mf_client *c, const char *job, const char *out, const char *png);
/* Follows job until it ends, printing nothing; its last state into
 * final_state. */
int mf_farm_wait(struct mf_client *c, const char *job, char *final_state, size_t n);

/* A coordinator and workers in this process, on an ephemeral loopback port,
 * each on its own thread with its own event loop. Both roles use one
 * random token, made for this farm (in token, and in the file token_path
 * with mode 600): other local users cannot join it or submit to it. */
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
int mf_farm_local_start(struct mf_farm_local *f, int workers, int threads, char *why,
                        size_t why_len);
void mf_farm_local_stop(struct mf_farm_local *f);

/* Renders scene through a coordinator and one worker started in this
 * process on an ephemeral loopback port: the same code paths as a farm. */
int mf_farm_embedded(const char *scene, const struct mf_engine_options *opt, int width, int height,
                     const char *out, const char *png, int quiet, int workers);

#endif
