/* A coordinator that survives its own death (issue 12, item 3): a job on
 * two worker processes, the coordinator killed with -9 once a film
 * checkpoint of the job is recorded (or stopped with SIGTERM, which must
 * exit 0), then restarted on the same data folder and port. The workers
 * reconnect by themselves; the job must finish `done`, its report must
 * count one restart, and its image mean must agree with a path-traced
 * reference (|z| < 4.5, as test_farm).
 *
 * Exact bookkeeping from the coordinator's --apply-log (a line per
 * applied delta, per checkpoint snapshot and per restore): no (lease,
 * epoch, sequence) is applied twice across both runs; the restored
 * mutations are exactly those applied before the recorded checkpoint's
 * snapshot; and the report's mutations are the restored ones plus those
 * applied after the restart. After SIGTERM nothing merged is lost.
 *
 * Built with MF_CHAOS it is test_chaos (label chaos, about a minute): one
 * 40-s job on two workers that are SIGKILLed and restarted six times at
 * random (fixed seed) moments, and one coordinator kill -9 among them,
 * with the same checks. */
#include <jansson.h>
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmocka.h>

#include "farmtest.h"

static struct farmtest_farm farm;
static pid_t workers[2];
static double ref_mean, ref_se;
static char apply_log[400];

static const char *const coord_flags[] = {"--checkpoint-interval",
                                          "1",
                                          "--lease-timeout",
                                          "2",
                                          "--pool-threads",
                                          "2",
                                          "--apply-log",
                                          apply_log,
                                          NULL};

static int cli(const char *out, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int cli(const char *out, const char *fmt, ...)
{
    char args[2048], cmd[4096];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(args, sizeof(args), fmt, ap);
    va_end(ap);
    snprintf(cmd, sizeof(cmd),
             "timeout 120 %s %s --coordinator %s --token-file %s > %s 2>>%s/cli.log",
             getenv("MF_CLI"), args, farm.addr, farm.client_tok, out ? out : "/dev/null", farm.dir);
    int rc = system(cmd);
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

/* The coordinator on listen (port 0 the first time, then the same
 * port), with the farm's data folder, tokens and apply log. */
static void start_coordinator(const char *listen)
{
    char data[300], port_file[300], log[300], where[64];
    snprintf(data, sizeof(data), "%s/data", farm.dir);
    snprintf(port_file, sizeof(port_file), "%s/port", farm.dir);
    snprintf(log, sizeof(log), "%s/coordinator.log", farm.dir);
    snprintf(where, sizeof(where), "%s", listen);
    unlink(port_file);
    char *argv[24] = {
        getenv("MF_COORD_BIN"), "--listen", where,          "--data-dir",    data,
        "--port-file",          port_file,  "--token-file", farm.client_tok, "--worker-token-file",
        farm.worker_tok};
    int n = 11;
    for (int i = 0; coord_flags[i]; i++)
        argv[n++] = (char *)coord_flags[i];
    argv[n] = NULL;
    farm.coordinator = farmtest_spawn(argv, log);
    int port = farmtest_port(port_file);
    assert_true(port > 0);
    snprintf(farm.addr, sizeof(farm.addr), "127.0.0.1:%d", port);
}

static int setup(void **state)
{
    (void)state;
    memset(&farm, 0, sizeof(farm));
    snprintf(farm.dir, sizeof(farm.dir), "/tmp/mf-crash-XXXXXX");
    assert_non_null(mkdtemp(farm.dir));
    snprintf(farm.client_tok, sizeof(farm.client_tok), "%s/client.token", farm.dir);
    snprintf(farm.worker_tok, sizeof(farm.worker_tok), "%s/worker.token", farm.dir);
    farmtest_token(farm.client_tok, "client-secret");
    farmtest_token(farm.worker_tok, "worker-secret");
    snprintf(apply_log, sizeof(apply_log), "%s/apply.log", farm.dir);
    start_coordinator("127.0.0.1:0");
    workers[0] = farmtest_farm_worker(&farm, "c0", "1", "0.25");
    workers[1] = farmtest_farm_worker(&farm, "c1", "1", "0.25");
    farmtest_reference(32, 512, &ref_mean, &ref_se);
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    for (int i = 0; i < 2; i++)
        if (workers[i] > 0) {
            kill(workers[i], SIGTERM);
            waitpid(workers[i], NULL, 0);
        }
    farmtest_farm_stop(&farm);
    return 0;
}

/* The coordinator again, on the same port, data folder and apply log. */
static void restart_coordinator(void)
{
    char listen[64];
    snprintf(listen, sizeof(listen), "%s", farm.addr);
    start_coordinator(listen);
}

static void submit(double seconds, int seed, char job[64])
{
    char scene[400], idfile[400];
    snprintf(scene, sizeof(scene), "%s/scenes/cornell-box.json", MF_SOURCE_DIR);
    snprintf(idfile, sizeof(idfile), "%s/job-%d.txt", farm.dir, seed);
    assert_int_equal(
        cli(idfile, "submit %s --resolution 32x32 --time %g --seed %d", scene, seconds, seed), 0);
    FILE *f = fopen(idfile, "r");
    assert_non_null(f);
    assert_int_equal(fscanf(f, "%63s", job), 1);
    fclose(f);
}

/* Lines of the apply log naming job whose first word is what. */
static int count_lines(const char *what, const char *job)
{
    FILE *f = fopen(apply_log, "r");
    char line[512], w[32], id[64];
    int n = 0;
    while (f && fgets(line, sizeof(line), f))
        n += sscanf(line, "%31s %63s", w, id) == 2 && strcmp(w, what) == 0 && strcmp(id, job) == 0;
    if (f)
        fclose(f);
    return n;
}

struct tally {
    unsigned long long before_snapshot; /* applied before the restored checkpoint's snapshot */
    unsigned long long run1, run2;      /* applied before and after the restore */
    unsigned long long restored, snapshot_mutations;
    int restores, applies, duplicates;
};

/* Reads the apply log of job: the restore's checkpoint serial picks the
 * snapshot whose applies it must hold. */
static void tally(const char *job, struct tally *t)
{
    memset(t, 0, sizeof(*t));
    FILE *f = fopen(apply_log, "r");
    assert_non_null(f);
    char line[512], w[32], id[64];
    unsigned long long serial = 0;
    /* First pass: which checkpoint was restored. */
    while (fgets(line, sizeof(line), f)) {
        unsigned long long s, m;
        if (sscanf(line, "restore %63s %llu %llu", id, &s, &m) == 3 && strcmp(id, job) == 0) {
            serial = s;
            t->restored = m;
            t->restores++;
        }
    }
    rewind(f);
    size_t cap = 4096, n = 0;
    unsigned long long(*keys)[3] = malloc(cap * sizeof(*keys));
    assert_non_null(keys);
    int restored = 0, past_snapshot = 0;
    while (fgets(line, sizeof(line), f)) {
        unsigned long long a, b, c, m;
        if (sscanf(line, "%31s %63s", w, id) != 2 || strcmp(id, job) != 0)
            continue;
        if (strcmp(w, "restore") == 0) {
            restored = 1;
        } else if (strcmp(w, "snapshot") == 0 && !restored &&
                   sscanf(line, "snapshot %*s %llu %llu", &a, &m) == 2 && a == serial) {
            past_snapshot = 1;
            t->snapshot_mutations = m;
        } else if (strcmp(w, "apply") == 0 &&
                   sscanf(line, "apply %*s %llu %llu %llu %llu", &a, &b, &c, &m) == 4) {
            for (size_t i = 0; i < n; i++)
                t->duplicates += keys[i][0] == a && keys[i][1] == b && keys[i][2] == c;
            if (n == cap) {
                cap *= 2;
                keys = realloc(keys, cap * sizeof(*keys));
                assert_non_null(keys);
            }
            keys[n][0] = a;
            keys[n][1] = b;
            keys[n++][2] = c;
            t->applies++;
            if (restored)
                t->run2 += m;
            else
                t->run1 += m;
            if (!restored && !past_snapshot)
                t->before_snapshot += m;
        }
    }
    free(keys);
    fclose(f);
}

/* Common to both cases: the job finishes done after one restart, its
 * mean agrees with the reference, and its mutations add up exactly. */
static void check_resumed(const char *job, const char *name, int clean)
{
    char out[400], exr[400], rep[400];
    snprintf(out, sizeof(out), "%s/status-%s.txt", farm.dir, name);
    assert_int_equal(cli(NULL, "watch %s", job), 0);
    assert_int_equal(cli(out, "status %s", job), 0);
    assert_true(farmtest_log_count(out, "done") >= 1);
    snprintf(exr, sizeof(exr), "%s/%s.exr", farm.dir, name);
    snprintf(rep, sizeof(rep), "%s/%s.json", farm.dir, name);
    assert_int_equal(cli(NULL, "fetch %s -o %s", job, exr), 0);
    json_t *r = farmtest_report(rep);
    double restarts = farmtest_number(r, "farm", "restarts");
    double lost = farmtest_number(r, "farm", "lost_mutations_estimate");
    double mutations = farmtest_number(r, NULL, "mutations");
    struct tally t;
    tally(job, &t);
    print_message("%s: restarts %.0f; mutations %.0f = %llu restored + %llu after; %llu applied "
                  "before the restart, %llu of them after the checkpoint (estimated %.0f); %d "
                  "deltas, %d applied twice\n",
                  name, restarts, mutations, t.restored, t.run2, t.run1, t.run1 - t.restored, lost,
                  t.applies, t.duplicates);
    assert_true(restarts == 1);
    assert_int_equal(t.restores, 1);
    assert_int_equal(t.duplicates, 0);
    assert_true(t.restored > 0);
    assert_true(t.restored == t.snapshot_mutations);
    assert_true(t.restored == t.before_snapshot);
    assert_true(mutations == (double)(t.restored + t.run2));
    assert_true(t.run2 > 0);
    if (clean) {
        /* SIGTERM: the last checkpoint holds everything merged. */
        assert_true(t.restored == t.run1);
        assert_true(lost == 0);
    }
    farmtest_check_mean(r, name, ref_mean, ref_se);
    json_decref(r);
}

/* Waits (bounded, 60 s) until the apply log records a checkpoint of job. */
static void wait_checkpoint(const char *job, int at_least)
{
    for (int i = 0; i < 600 && count_lines("checkpoint", job) < at_least; i++)
        usleep(100 * 1000);
    assert_true(count_lines("checkpoint", job) >= at_least);
}

#ifndef MF_CHAOS
static void kill_9_resumes_from_the_last_checkpoint(void **state)
{
    (void)state;
    char job[64];
    submit(8.0, 7, job);
    wait_checkpoint(job, 2);
    /* Half a checkpoint interval later: some merged deltas are not in it. */
    usleep(500 * 1000);
    kill(farm.coordinator, SIGKILL);
    waitpid(farm.coordinator, NULL, 0);
    restart_coordinator();
    check_resumed(job, "kill9", 0);
}

static void sigterm_checkpoints_exits_0_and_resumes(void **state)
{
    (void)state;
    char job[64];
    submit(8.0, 8, job);
    wait_checkpoint(job, 1);
    usleep(500 * 1000);
    kill(farm.coordinator, SIGTERM);
    int status = -1;
    waitpid(farm.coordinator, &status, 0);
    assert_true(WIFEXITED(status) && WEXITSTATUS(status) == 0);
    restart_coordinator();
    check_resumed(job, "sigterm", 1);
}

#else
/* Kills worker i and starts it again under its name. */
static void kill_worker(int i)
{
    kill(workers[i], SIGKILL);
    waitpid(workers[i], NULL, 0);
    workers[i] = farmtest_farm_worker(&farm, i ? "c1" : "c0", "1", "0.25");
}

static void chaos_of_worker_kills_and_a_coordinator_kill(void **state)
{
    (void)state;
    char job[64];
    submit(40.0, 9, job);
    wait_checkpoint(job, 1);
    /* Six worker kills 1.5 to 5 s apart; the coordinator dies after the
     * third, once the job has a newer checkpoint. */
    srand(12);
    for (int k = 0; k < 6; k++) {
        usleep((useconds_t)(1500 + rand() % 3500) * 1000);
        kill_worker(rand() % 2);
        if (k == 2) {
            wait_checkpoint(job, count_lines("checkpoint", job) + 1);
            usleep((useconds_t)(rand() % 1000) * 1000);
            kill(farm.coordinator, SIGKILL);
            waitpid(farm.coordinator, NULL, 0);
            restart_coordinator();
        }
    }
    check_resumed(job, "chaos", 0);
}
#endif

int main(void)
{
#ifdef MF_CHAOS
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(chaos_of_worker_kills_and_a_coordinator_kill),
    };
#else
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(kill_9_resumes_from_the_last_checkpoint),
        cmocka_unit_test(sigterm_checkpoints_exits_0_and_resumes),
    };
#endif
    return cmocka_run_group_tests(tests, setup, teardown);
}
