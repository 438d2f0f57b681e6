/* The client commands (submit, status, watch, cancel, fetch, workers), and
 * the steps they are made of, for the embedded farm and benchmarks. */
#ifndef MF_CLI_FARM_CMD_H
#define MF_CLI_FARM_CMD_H

#include <stddef.h>

#include "net/frame.h"

/* Exit codes of the client commands beyond render's (render_cmd.h). */
enum {
    MF_EXIT_UNREACHABLE = 5, /* no coordinator, or it refused the connection */
    MF_EXIT_JOB_FAILED = 6,  /* the job failed or was cancelled */
    MF_EXIT_NOT_FOUND = 7,   /* no such job */
};

int mf_farm_cmd_main(int argc, char **argv);

struct mf_client;
int mf_farm_submit(struct mf_client *c, const char *scene, Metrofarm__V1__JobOptions *o,
                   const char *name, char *job, size_t job_len);
int mf_farm_fetch(struct mf_client *c, const char *job, const char *out, const char *png);
/* Follows job until it ends, printing nothing; its last state into
 * final_state. */
int mf_farm_wait(struct mf_client *c, const char *job, char *final_state, size_t n);
/* The same, showing the job as watch does (quiet: only its last status). */
int mf_farm_watch(struct mf_client *c, const char *job, int quiet, char *final_state, size_t n);

#endif
