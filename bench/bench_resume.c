/* The cost of a coordinator crash: a job on 2 worker processes (1 thread
 * each, 0.25-s deltas), the coordinator killed with -9 a while after its
 * first film checkpoint, restarted at once on the same folder and port.
 *
 *   build/bench/bench_resume [repeats] [interval...]
 *
 * For each checkpoint interval (default 5 and 1 s), repeats (default 3)
 * kills at a different phase of the interval. Printed as Markdown, per
 * run: the work lost (mutations applied before the kill but after the
 * checkpoint, exactly, from the coordinator's --apply-log; and the
 * report's estimate), that loss in seconds of the farm's rate, and the
 * seconds from the restart to the port file (listening, jobs restored)
 * and to the first merged delta (workers reconnected, leases re-issued,
 * first delta in). The demo box at 64x64 (its default MMLT), 30-s budget.
 *
 *   build/bench/bench_resume chaos [seconds] [worker-kills] [coordinator-kills]
 *
 * The long chaos run (test_chaos is its short version): one job of
 * seconds (120) on 4 workers, worker-kills (20) SIGKILLs of random
 * workers (restarted at once) and coordinator-kills (2) kill -9 and
 * restarts spread over the job; then the checks, from the report and the
 * apply log: the job is done, restarts match, no (lease, epoch, sequence)
 * was applied twice, every restore brought back exactly what was applied
 * before its checkpoint's snapshot, and the report's mutations are the
 * last restore's plus what was applied after it. */
#include <jansson.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "farmproc.h"

static char dir[256];

static pid_t coordinator(const char *listen, const char *interval)
{
    char data[300], port[300], log[300], alog[300];
    snprintf(data, sizeof(data), "%s/data", dir);
    snprintf(port, sizeof(port), "%s/port", dir);
    snprintf(log, sizeof(log), "%s/coordinator.log", dir);
    snprintf(alog, sizeof(alog), "%s/apply.log", dir);
    unlink(port);
    char *argv[] = {MF_COORD_BIN,
                    "--listen",
                    (char *)listen,
                    "--data-dir",
                    data,
                    "--port-file",
                    port,
                    "--checkpoint-interval",
                    (char *)interval,
                    "--lease-timeout",
                    "2",
                    "--pool-threads",
                    "2",
                    "--apply-log",
                    alog,
                    NULL};
    return farmtest_spawn(argv, log);
}

static pid_t worker(const char *addr, const char *name)
{
    char log[300], cache[300];
    snprintf(log, sizeof(log), "%s/%s.log", dir, name);
    snprintf(cache, sizeof(cache), "%s/cache-%s", dir, name);
    char *argv[] = {MF_WORKER_BIN, "--coordinator",   (char *)addr, "--threads",
                    "1",           "--name",          (char *)name, "--cache-dir",
                    cache,         "--delta-seconds", "0.25",       NULL};
    return farmtest_spawn(argv, log);
}

/* Counts of the apply log: checkpoint lines, whether a restore is there,
 * and applies after it. */
struct alog {
    int checkpoints, restored, applies_after;
    unsigned long long run1, restored_mutations;
};

static void read_alog(struct alog *a)
{
    memset(a, 0, sizeof(*a));
    char path[300], line[512];
    snprintf(path, sizeof(path), "%s/apply.log", dir);
    FILE *f = fopen(path, "r");
    while (f && fgets(line, sizeof(line), f)) {
        unsigned long long s, m, x, y, z;
        if (strncmp(line, "checkpoint ", 11) == 0)
            a->checkpoints++;
        else if (sscanf(line, "restore %*s %llu %llu", &s, &m) == 2) {
            a->restored = 1;
            a->restored_mutations = m;
        } else if (sscanf(line, "apply %*s %llu %llu %llu %llu", &x, &y, &z, &m) == 4) {
            if (a->restored)
                a->applies_after++;
            else
                a->run1 += m;
        }
    }
    if (f)
        fclose(f);
}

static int run(const char *cmd)
{
    int rc = system(cmd);
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

/* One crash and resume; returns 0 when the job finished done. */
static int one(const char *interval, double phase, double out[5])
{
    snprintf(dir, sizeof(dir), "/tmp/mf-resume-XXXXXX");
    if (mkdtemp(dir) == NULL)
        return -1;
    char port_file[300], addr[64], cmd[2048];
    snprintf(port_file, sizeof(port_file), "%s/port", dir);
    pid_t c = coordinator("127.0.0.1:0", interval);
    int port = farmtest_port(port_file);
    snprintf(addr, sizeof(addr), "127.0.0.1:%d", port);
    pid_t w[2] = {worker(addr, "r0"), worker(addr, "r1")};
    snprintf(cmd, sizeof(cmd),
             "timeout 60 %s submit %s/scenes/cornell-box.json --resolution 64x64 "
             "--time 30 --seed 11 --coordinator %s > %s/job.txt 2>>%s/cli.log",
             MF_CLI_BIN, MF_SOURCE_DIR, addr, dir, dir);
    int rc = run(cmd);
    struct alog a;
    for (int i = 0; rc == 0 && i < 1200; i++) {
        read_alog(&a);
        if (a.checkpoints >= 2)
            break;
        usleep(50 * 1000);
    }
    /* Kill at a phase of the interval past the second checkpoint. */
    usleep((useconds_t)(phase * atof(interval) * 1e6));
    kill(c, SIGKILL);
    waitpid(c, NULL, 0);
    double t0 = farmtest_now(), t_port = -1, t_first = -1;
    c = coordinator(addr, interval);
    for (int i = 0; i < 6000 && t_first < 0; i++) {
        if (t_port < 0 && farmtest_port_now(port_file) > 0)
            t_port = farmtest_now() - t0;
        read_alog(&a);
        if (a.applies_after > 0)
            t_first = farmtest_now() - t0;
        else
            usleep(5 * 1000);
    }
    snprintf(cmd, sizeof(cmd),
             "timeout 120 %s watch $(cat %s/job.txt) --coordinator %s > /dev/null 2>>%s/cli.log "
             "&& timeout 60 %s fetch $(cat %s/job.txt) -o %s/r.exr --coordinator %s > /dev/null "
             "2>>%s/cli.log",
             MF_CLI_BIN, dir, addr, dir, MF_CLI_BIN, dir, dir, addr, dir);
    if (rc == 0)
        rc = run(cmd);
    char rep[300];
    snprintf(rep, sizeof(rep), "%s/r.json", dir);
    json_t *r = rc == 0 ? json_load_file(rep, 0, NULL) : NULL;
    json_t *farm = r ? json_object_get(r, "farm") : NULL;
    double mutations = r ? json_number_value(json_object_get(r, "mutations")) : 0;
    double seconds = r ? json_number_value(json_object_get(r, "seconds")) : 1;
    out[0] = (double)(a.run1 - a.restored_mutations);
    out[1] = farm ? json_number_value(json_object_get(farm, "lost_mutations_estimate")) : -1;
    out[2] = out[0] / (mutations / (seconds > 0 ? seconds : 1));
    out[3] = t_port;
    out[4] = t_first;
    if (r == NULL || json_integer_value(json_object_get(farm, "restarts")) != 1)
        rc = -1;
    json_decref(r);
    for (int i = 0; i < 2; i++) {
        kill(w[i], SIGTERM);
        waitpid(w[i], NULL, 0);
    }
    kill(c, SIGTERM);
    waitpid(c, NULL, 0);
    snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
    if (getenv("MF_KEEP") == NULL && run(cmd) != 0)
        fprintf(stderr, "cannot remove %s\n", dir);
    return rc;
}

/* Replays the apply log of a run with several restores; returns the
 * number of failed checks (printed). */
static int chaos_checks(double report_mutations, int *restores, int *applies)
{
    char path[300], line[512];
    snprintf(path, sizeof(path), "%s/apply.log", dir);
    FILE *f = fopen(path, "r");
    if (f == NULL)
        return 1;
    size_t n = 0, cap = 1 << 14;
    unsigned long long(*keys)[3] = malloc(cap * sizeof(*keys));
    unsigned long long base = 0, acc = 0, snap[4096] = {0};
    int bad = 0, dups = 0;
    *restores = 0;
    while (keys && fgets(line, sizeof(line), f)) {
        unsigned long long a, b, c, m;
        if (sscanf(line, "apply %*s %llu %llu %llu %llu", &a, &b, &c, &m) == 4) {
            for (size_t i = 0; i < n; i++)
                dups += keys[i][0] == a && keys[i][1] == b && keys[i][2] == c;
            if (n == cap && (keys = realloc(keys, (cap *= 2) * sizeof(*keys))) == NULL)
                break;
            keys[n][0] = a;
            keys[n][1] = b;
            keys[n++][2] = c;
            acc += m;
        } else if (sscanf(line, "snapshot %*s %llu %llu", &a, &m) == 2 && a < 4096) {
            snap[a] = base + acc;
            bad += m != base + acc;
        } else if (sscanf(line, "restore %*s %llu %llu", &a, &m) == 2) {
            (*restores)++;
            if (a >= 4096 || m != snap[a]) {
                printf("restore %d: %llu mutations, the snapshot had %llu\n", *restores, m,
                       a < 4096 ? snap[a] : 0);
                bad++;
            }
            base = m;
            acc = 0;
        }
    }
    fclose(f);
    free(keys);
    *applies = (int)n;
    if (dups)
        printf("%d deltas applied twice\n", dups);
    if (report_mutations != (double)(base + acc))
        printf("report: %.0f mutations, the log %llu\n", report_mutations, base + acc);
    return bad + dups + (report_mutations != (double)(base + acc));
}

static int chaos(double seconds, int worker_kills, int coord_kills)
{
    snprintf(dir, sizeof(dir), "/tmp/mf-chaos-XXXXXX");
    if (mkdtemp(dir) == NULL)
        return 1;
    char port_file[300], addr[64], cmd[2048], name[4][8];
    snprintf(port_file, sizeof(port_file), "%s/port", dir);
    pid_t c = coordinator("127.0.0.1:0", "2");
    int port = farmtest_port(port_file);
    snprintf(addr, sizeof(addr), "127.0.0.1:%d", port);
    pid_t w[4];
    for (int i = 0; i < 4; i++) {
        snprintf(name[i], sizeof(name[i]), "x%d", i);
        w[i] = worker(addr, name[i]);
    }
    snprintf(cmd, sizeof(cmd),
             "timeout 60 %s submit %s/scenes/cornell-box.json --resolution 64x64 --time %g "
             "--seed 13 --coordinator %s > %s/job.txt 2>>%s/cli.log",
             MF_CLI_BIN, MF_SOURCE_DIR, seconds, addr, dir, dir);
    int rc = run(cmd);
    struct alog a;
    for (int i = 0; rc == 0 && i < 1200; i++) {
        read_alog(&a);
        if (a.checkpoints >= 1)
            break;
        usleep(50 * 1000);
    }
    /* The kills spread over 80 % of the budget, the coordinator's among
     * the workers'. */
    srand(13);
    int events = worker_kills + coord_kills, coord_done = 0;
    double gap = 0.8 * seconds / (events > 0 ? events : 1), t0 = farmtest_now();
    for (int e = 0; rc == 0 && e < events; e++) {
        usleep((useconds_t)(gap * (0.5 + (double)rand() / RAND_MAX) * 1e6));
        if (coord_done < coord_kills && e == (coord_done + 1) * events / (coord_kills + 1)) {
            kill(c, SIGKILL);
            waitpid(c, NULL, 0);
            c = coordinator(addr, "2");
            coord_done++;
        } else {
            int k = rand() % 4;
            kill(w[k], SIGKILL);
            waitpid(w[k], NULL, 0);
            w[k] = worker(addr, name[k]);
        }
    }
    snprintf(cmd, sizeof(cmd),
             "timeout 600 %s watch $(cat %s/job.txt) --coordinator %s > /dev/null 2>>%s/cli.log "
             "&& timeout 60 %s fetch $(cat %s/job.txt) -o %s/r.exr --coordinator %s > /dev/null "
             "2>>%s/cli.log",
             MF_CLI_BIN, dir, addr, dir, MF_CLI_BIN, dir, dir, addr, dir);
    if (rc == 0)
        rc = run(cmd);
    char rep[300];
    snprintf(rep, sizeof(rep), "%s/r.json", dir);
    json_t *r = rc == 0 ? json_load_file(rep, 0, NULL) : NULL;
    json_t *farm = r ? json_object_get(r, "farm") : NULL;
    json_t *image = r ? json_object_get(r, "image") : NULL;
    int restores = 0, applies = 0;
    int bad =
        r ? chaos_checks(json_number_value(json_object_get(r, "mutations")), &restores, &applies)
          : 1;
    printf("| %g s, %d worker kills, %d coordinator kills | %s | restarts %lld (log %d) | %d "
           "deltas | re-issued %lld, stale %lld | lost (est.) %.3g | mean %.6g +- %.3g | %.0f s "
           "wall | %s |\n",
           seconds, worker_kills, coord_done, r ? "done" : "not done",
           farm ? json_integer_value(json_object_get(farm, "restarts")) : -1, restores, applies,
           farm ? json_integer_value(json_object_get(farm, "leases_reissued")) : -1,
           farm ? json_integer_value(json_object_get(farm, "stale_deltas_rejected")) : -1,
           farm ? json_number_value(json_object_get(farm, "lost_mutations_estimate")) : -1,
           image ? json_number_value(json_object_get(image, "mean_luminance")) : 0,
           image ? json_number_value(json_object_get(image, "mean_luminance_se")) : 0,
           farmtest_now() - t0,
           bad == 0 && restores == coord_done ? "checks hold" : "CHECKS FAILED");
    json_decref(r);
    for (int i = 0; i < 4; i++) {
        kill(w[i], SIGTERM);
        waitpid(w[i], NULL, 0);
    }
    kill(c, SIGTERM);
    waitpid(c, NULL, 0);
    snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
    if (getenv("MF_KEEP") == NULL && run(cmd) != 0)
        fprintf(stderr, "cannot remove %s\n", dir);
    return bad == 0 && restores == coord_done ? 0 : 1;
}

int main(int argc, char **argv)
{
    if (argc > 1 && strcmp(argv[1], "chaos") == 0)
        return chaos(argc > 2 ? atof(argv[2]) : 120, argc > 3 ? atoi(argv[3]) : 20,
                     argc > 4 ? atoi(argv[4]) : 2);
    int repeats = argc > 1 ? atoi(argv[1]) : 3;
    const char *defaults[] = {"5", "1"};
    const char *const *intervals = argc > 2 ? (const char *const *)argv + 2 : defaults;
    int n = argc > 2 ? argc - 2 : 2;
    printf("| interval s | kill phase | lost mutations | estimated | lost s of farm work | "
           "restart to listening s | restart to first merged delta s |\n"
           "|---|---|---|---|---|---|---|\n");
    for (int k = 0; k < n; k++)
        for (int r = 0; r < repeats; r++) {
            double phase = (r + 0.5) / repeats, o[5];
            int rc = one(intervals[k], phase, o);
            printf("| %s | %.2f | %.0f | %.0f | %.2f | %.3f | %.3f |%s\n", intervals[k], phase,
                   o[0], o[1], o[2], o[3], o[4], rc == 0 ? "" : " (job did not finish done)");
            fflush(stdout);
        }
    return 0;
}
