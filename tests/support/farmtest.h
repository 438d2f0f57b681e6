/* Helpers for tests that run the farm's processes: spawning, token files,
 * the path-traced reference of the demo box, and reading job reports. */
#ifndef MF_TESTS_FARMTEST_H
#define MF_TESTS_FARMTEST_H

#include <jansson.h>
#include <stdint.h>
#include <sys/types.h>

#include "farmproc.h"

/* How many lines of the file (a daemon's log) hold needle; 0 when it
 * cannot be read. */
int farmtest_log_count(const char *path, const char *needle);
/* Writes a token file with mode 600. */
void farmtest_token(const char *path, const char *token);
/* Mean luminance of the demo box at res x res and its standard error
 * (path tracing, 8 independent batches of spp samples). */
void farmtest_reference(int res, int spp, double *mean, double *se);
json_t *farmtest_report(const char *path);
double farmtest_number(json_t *r, const char *obj, const char *key);
/* Fails unless the report's image mean agrees with the reference:
 * |z| < 4.5 with both standard errors. */
void farmtest_check_mean(json_t *r, const char *what, double ref_mean, double ref_se);
/* Runs list_cmd (a `metrofarm workers` command line; its stdout goes to
 * out) every 100 ms, at most 100 times, until every name in names[0..n-1]
 * heads a line. Returns how many were seen the last time. */
int farmtest_wait_workers(const char *list_cmd, const char *out, const char *const *names, int n);

/* A blob folder: the bytes of its blobs (temporary parts, named with a
 * leading dot, aside), how many entries are not named by a SHA-256 (64 hex
 * digits: the parts) in *odd, and whether one is named hex in *has (hex
 * may be NULL). */
uint64_t farmtest_scan(const char *folder, const char *hex, int *has, int *odd);

/* A coordinator on 127.0.0.1 (port 0, its port file) in a fresh folder
 * made from a mkdtemp template, with client and worker tokens
 * ("client-secret", "worker-secret") in dir/client.token and
 * dir/worker.token and its log in dir/coordinator.log. */
struct farmtest_farm {
    char dir[256], addr[64], client_tok[300], worker_tok[300];
    pid_t coordinator;
};
/* extra: more flags for the coordinator, NULL-terminated (may be NULL). */
void farmtest_farm_start(struct farmtest_farm *f, const char *tmpl, const char *const *extra);
/* A worker of the farm called name, its log dir/NAME.log, its cache
 * dir/cache-NAME. */
pid_t farmtest_farm_worker(const struct farmtest_farm *f, const char *name, const char *threads,
                           const char *delta_seconds);
/* Stops the coordinator (SIGTERM) and removes the folder unless MF_KEEP
 * is set; the caller stops its workers first. */
void farmtest_farm_stop(struct farmtest_farm *f);

#endif
