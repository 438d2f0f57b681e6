/* More worker processes than chain groups on one job: a lease is a slice
 * of a group's chains, so every worker gets one. A coordinator and
 * MF_MANY_WORKERS (48 unless set) workers of one thread each render the
 * demo box at 64x64 with 8 groups; every worker must be credited with
 * mutations in the job's report (it held a lease and its deltas were
 * merged), the job must finish on its time budget, and its image mean must
 * agree with a path-traced reference, |z| < 4.5 with the report's error and
 * the reference's (as test_farm). Two workers are there when the job
 * starts, so it is cut into one slice per group (8 leases); the others join
 * while it renders and get moved leases, then halves of split ones. */
#include <jansson.h>
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmocka.h>

#include "farmtest.h"

#define MAX_WORKERS 128

static struct farmtest_farm farm;
static pid_t workers[MAX_WORKERS];
static char names[MAX_WORKERS][16];
static int worker_count;
static double ref_mean, ref_se;

/* Waits (bounded) until workers [0, n) are listed by `metrofarm workers`. */
static int wait_workers(int n)
{
    char out[400], list[2048];
    snprintf(out, sizeof(out), "%s/workers.txt", farm.dir);
    snprintf(list, sizeof(list), "timeout 120 %s workers --coordinator %s --token-file %s",
             getenv("MF_CLI"), farm.addr, farm.client_tok);
    const char *ns[MAX_WORKERS];
    for (int i = 0; i < n; i++)
        ns[i] = names[i];
    return farmtest_wait_workers(list, out, ns, n);
}

static int setup(void **state)
{
    (void)state;
    const char *env = getenv("MF_MANY_WORKERS");
    worker_count = env ? atoi(env) : 48;
    if (worker_count < 2 || worker_count > MAX_WORKERS)
        worker_count = 48;
    static const char *const flags[] = {"--pool-threads", "2", NULL};
    farmtest_farm_start(&farm, "/tmp/mf-many-XXXXXX", flags);
    for (int i = 0; i < worker_count; i++)
        snprintf(names[i], sizeof(names[i]), "m%02d", i);
    farmtest_reference(64, 128, &ref_mean, &ref_se);
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    for (int i = 0; i < worker_count; i++)
        if (workers[i] > 0)
            kill(workers[i], SIGTERM);
    for (int i = 0; i < worker_count; i++)
        if (workers[i] > 0)
            waitpid(workers[i], NULL, 0);
    farmtest_farm_stop(&farm);
    return 0;
}

static pid_t start_worker(const char *name)
{
    return farmtest_farm_worker(&farm, name, "1", "0.5");
}

/* Waits (bounded) until one of the first two workers runs a lease. */
static int wait_rendering(void)
{
    for (int t = 0; t < 1200; t++) {
        for (int i = 0; i < 2; i++) {
            char log[300], line[512];
            snprintf(log, sizeof(log), "%s/%s.log", farm.dir, names[i]);
            FILE *f = fopen(log, "r");
            int found = 0;
            while (f && !found && fgets(line, sizeof(line), f))
                found = strstr(line, "worker: lease ") != NULL;
            if (f)
                fclose(f);
            if (found)
                return 1;
        }
        usleep(100 * 1000);
    }
    return 0;
}

/* The mutations the report credits to the worker called name; -1 if none. */
static double credited(json_t *ws, const char *name)
{
    for (size_t i = 0; i < json_array_size(ws); i++) {
        json_t *w = json_array_get(ws, i);
        const char *n = json_string_value(json_object_get(w, "name"));
        if (n && strcmp(n, name) == 0)
            return json_number_value(json_object_get(w, "mutations"));
    }
    return -1;
}

static void every_worker_of_more_than_the_groups_renders(void **state)
{
    (void)state;
    int early = 2;
    for (int i = 0; i < early; i++)
        workers[i] = start_worker(names[i]);
    assert_int_equal(wait_workers(early), early);
    char scene[400], cmd[4096];
    snprintf(scene, sizeof(scene), "%s/scenes/cornell-box.json", MF_SOURCE_DIR);
    snprintf(cmd, sizeof(cmd),
             "timeout 300 %s submit %s --resolution 64x64 --groups 8 --time 12 --seed 7 --wait "
             "-o %s/a.exr --coordinator %s --token-file %s > /dev/null 2>>%s/cli.log &",
             getenv("MF_CLI"), scene, farm.dir, farm.addr, farm.client_tok, farm.dir);
    assert_int_equal(system(cmd), 0);
    /* The others join while the job runs. */
    assert_true(wait_rendering());
    for (int i = early; i < worker_count; i++)
        workers[i] = start_worker(names[i]);
    assert_int_equal(wait_workers(worker_count), worker_count);
    char report[400];
    snprintf(report, sizeof(report), "%s/a.json", farm.dir);
    struct stat st;
    for (int i = 0; i < 3000 && stat(report, &st) != 0; i++)
        usleep(100 * 1000);
    usleep(500 * 1000); /* the CLI writes the report last; let it close */
    json_t *r = farmtest_report(report);
    json_t *fs = json_object_get(r, "farm");
    json_t *ws = json_object_get(fs, "workers");
    int held = 0;
    for (int i = 0; i < worker_count; i++) {
        double m = credited(ws, names[i]);
        if (m > 0)
            held++;
        else
            print_message("worker %s was not credited\n", names[i]);
    }
    print_message("%d workers, %d credited; leases issued %.0f, moved %.0f, split %.0f\n",
                  worker_count, held, farmtest_number(r, "farm", "leases_issued"),
                  farmtest_number(r, "farm", "leases_moved"),
                  farmtest_number(r, "farm", "leases_split"));
    assert_int_equal(held, worker_count);
    /* The job started with 8 leases for 2 workers: the rest came from splits. */
    assert_true(farmtest_number(r, "farm", "leases_split") >= 1);
    assert_true(farmtest_number(r, "farm", "leases") >= worker_count);
    assert_string_equal(json_string_value(json_object_get(r, "stop")), "time budget");
    assert_true(farmtest_number(r, "counts", "nonfinite_splats") == 0);
    farmtest_check_mean(r, "many workers", ref_mean, ref_se);
    json_decref(r);
}

int main(void)
{
    if (getenv("MF_CLI") == NULL || getenv("MF_COORD_BIN") == NULL ||
        getenv("MF_WORKER_BIN") == NULL) {
        fprintf(stderr, "test_many_workers: set MF_CLI, MF_COORD_BIN and MF_WORKER_BIN (ctest "
                        "does)\n");
        return 1;
    }
    signal(SIGPIPE, SIG_IGN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(every_worker_of_more_than_the_groups_renders),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
