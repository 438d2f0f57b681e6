/* The client commands (submit, status, watch, cancel, fetch, workers) and
 * the embedded farm behind `metrofarm render --algo pssmlt|mmlt`. */
#ifndef MF_CLI_FARM_CMD_H
#define MF_CLI_FARM_CMD_H

#include "engine/engine.h"

/* Exit codes of the client commands beyond render's (render_cmd.h). */
enum {
    MF_EXIT_UNREACHABLE = 5, /* no coordinator, or it refused the connection */
    MF_EXIT_JOB_FAILED = 6,  /* the job failed or was cancelled */
    MF_EXIT_NOT_FOUND = 7,   /* no such job */
};

int mf_farm_cmd_main(int argc, char **argv);

/* Renders scene through a coordinator and one worker started in this
 * process on an ephemeral loopback port: the same code paths as a farm. */
int mf_farm_embedded(const char *scene, const struct mf_engine_options *opt, int width, int height,
                     const char *out, const char *png, int quiet);

#endif
