/* The fixture of the coordinator-limit tests: see limitstest.h. */
#include "limitstest.h"

#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmocka.h>

#include "base/clock.h"
#include "farmtest.h"

struct lt_coordinator lt;

static void start_with(const char *const *extra)
{
    const char *flags[32] = {"--pool-threads", "1"};
    int n = 2;
    for (int i = 0; extra && extra[i] && n < 31; i++)
        flags[n++] = extra[i];
    flags[n] = NULL;
    struct farmtest_farm f;
    farmtest_farm_start(&f, "/tmp/mf-limits-XXXXXX", flags);
    snprintf(lt.dir, sizeof(lt.dir), "%s", f.dir);
    snprintf(lt.data, sizeof(lt.data), "%s/data", lt.dir);
    snprintf(lt.addr, sizeof(lt.addr), "%s", f.addr);
    lt.child = f.coordinator;
}

int lt_start_coordinator(void **state)
{
    (void)state;
    start_with(NULL);
    return 0;
}

int lt_start_small_queue(void **state)
{
    (void)state;
    static const char *const extra[] = {"--max-queued-mib", "1", NULL};
    start_with(extra);
    return 0;
}

int lt_start_one_running(void **state)
{
    (void)state;
    static const char *const extra[] = {"--max-running", "1", NULL};
    start_with(extra);
    return 0;
}

int lt_start_short_leases(void **state)
{
    (void)state;
    static const char *const extra[] = {"--lease-timeout", "1", "--load-timeout", "4", NULL};
    start_with(extra);
    return 0;
}

int lt_start_small_films(void **state)
{
    (void)state;
    static const char *const extra[] = {"--max-film-mib", "1", NULL};
    start_with(extra);
    return 0;
}

int lt_start_short_retention(void **state)
{
    (void)state;
    /* About 1.7 s. */
    static const char *const extra[] = {"--keep-days", "0.00002", NULL};
    start_with(extra);
    return 0;
}

void lt_remove_dir(void)
{
    char cmd[400];
    if (getenv("MF_KEEP") == NULL) {
        snprintf(cmd, sizeof(cmd), "rm -rf %s", lt.dir);
        assert_int_equal(system(cmd), 0);
    } else {
        print_message("kept %s\n", lt.dir);
    }
}

int lt_stop(void **state)
{
    (void)state;
    farmtest_terminate(lt.child);
    lt.child = 0;
    lt_remove_dir();
    return 0;
}

void lt_client(struct mf_client *c)
{
    char why[600];
    if (mf_client_connect(c, lt.addr, "client-secret", 10, why, sizeof(why)) < 0)
        fail_msg("client: %s", why);
}

void lt_fake_worker(struct mf_client *c)
{
    char why[600];
    if (mf_client_connect_as(c, lt.addr, "worker-secret", METROFARM__V1__ROLE__ROLE_WORKER, "fake",
                             1, 10, why, sizeof(why)) < 0)
        fail_msg("worker: %s", why);
}

void lt_submit_demo(struct mf_client *c, Metrofarm__V1__JobOptions *o, char job[64])
{
    char scene[400];
    snprintf(scene, sizeof(scene), "%s/scenes/cornell-box.json", MF_SOURCE_DIR);
    uint8_t sha[32];
    uint64_t size;
    assert_int_equal(mf_client_upload(c, scene, sha, &size), 0);
    const char *paths[] = {"box.json"};
    mf_envelope_t *e = wt_submit(c, 1, paths, 1, sha, size, o);
    if (e->body_case != WIRE(SUBMITTED))
        fail_msg("submit refused: %s", e->body_case == WIRE(ERROR) ? e->error->message : "?");
    snprintf(job, 64, "%s", e->submitted->job);
    mf_frame_free(e);
}

uint64_t lt_job_mutations(struct mf_client *c, const char *job)
{
    Metrofarm__V1__JobQuery q = METROFARM__V1__JOB_QUERY__INIT;
    q.request = 31;
    q.job = (char *)job;
    wt_send(c, WIRE(JOB_QUERY), &q);
    mf_envelope_t *e = NULL;
    do {
        mf_frame_free(e);
        e = wt_expect(c, WIRE(JOB_STATUS), 10);
    } while (e->job_status->request != 31);
    uint64_t n = e->job_status->jobs[0]->mutations;
    mf_frame_free(e);
    return n;
}

uint64_t lt_refused_connections(struct mf_client *c)
{
    Metrofarm__V1__WorkersQuery q = METROFARM__V1__WORKERS_QUERY__INIT;
    q.request = 32;
    wt_send(c, WIRE(WORKERS_QUERY), &q);
    mf_envelope_t *e = wt_expect(c, WIRE(WORKER_LIST), 10);
    uint64_t n = e->worker_list->refused_connections;
    mf_frame_free(e);
    return n;
}

int lt_closed_within(struct mf_client *c, double timeout)
{
    double end = mf_clock_now() + timeout;
    int closed = 0;
    while (!closed && mf_clock_now() < end)
        mf_frame_free(wt_next(c, end - mf_clock_now(), &closed));
    return closed;
}

int lt_main(const char *name, const struct CMUnitTest *tests, size_t n)
{
    if (getenv("MF_COORD_BIN") == NULL) {
        fprintf(stderr, "%s: set MF_COORD_BIN (ctest does)\n", name);
        return 1;
    }
    signal(SIGPIPE, SIG_IGN);
    return _cmocka_run_group_tests(name, tests, n, NULL, NULL);
}
