/* The fixture of the coordinator-limit tests (test_limits,
 * test_lease_limits): one coordinator on 127.0.0.1 per test, started by a
 * cmocka setup with the options the test needs, and the client and fake
 * worker calls those tests share. */
#ifndef MF_TESTS_LIMITSTEST_H
#define MF_TESTS_LIMITSTEST_H

#include <stddef.h>
#include <stdint.h>
#include <sys/types.h>

#include "wiretest.h"

/* The running coordinator: its folder, data folder, address, pid. */
struct lt_coordinator {
    char dir[256], data[300], addr[64];
    pid_t child;
};
extern struct lt_coordinator lt;

/* cmocka setups: the default coordinator (one pool thread), and with a
 * 1-MiB queue, one running job, 1-s leases with a 4-s load timeout,
 * 1-MiB films, or a retention time of about 1.7 s. */
int lt_start_coordinator(void **state);
int lt_start_small_queue(void **state);
int lt_start_one_running(void **state);
int lt_start_short_leases(void **state);
int lt_start_small_films(void **state);
int lt_start_short_retention(void **state);
/* cmocka teardown: stops the coordinator, removes its folder (unless
 * MF_KEEP is set). */
int lt_stop(void **state);
/* Removes lt.dir (kept, and named, when MF_KEEP is set). */
void lt_remove_dir(void);

/* Connects as a client, or as a fake worker "fake" with one core. */
void lt_client(struct mf_client *c);
void lt_fake_worker(struct mf_client *c);
/* Uploads the demo box and submits it with o; writes the job id. */
void lt_submit_demo(struct mf_client *c, Metrofarm__V1__JobOptions *o, char job[64]);
uint64_t lt_job_mutations(struct mf_client *c, const char *job);
uint64_t lt_refused_connections(struct mf_client *c);
/* The connection is closed by the other end within timeout seconds
 * (frames still arriving are read and dropped). */
int lt_closed_within(struct mf_client *c, double timeout);

/* Runs the tests (cmocka's group) once MF_COORD_BIN is set, with SIGPIPE
 * ignored; name labels the messages. */
struct CMUnitTest;
int lt_main(const char *name, const struct CMUnitTest *tests, size_t n);

#endif
