/* The JSON report written next to an MCMC render's EXR. Uses jansson. */
#ifndef MF_CLI_REPORT_H
#define MF_CLI_REPORT_H

#include "engine/engine.h"

/* Writes the report atomically (temporary file + rename). */
int mf_report_write(const char *path, const char *scene, const struct mf_engine_options *opt,
                    const struct mf_engine_result *res);

#endif
