/* A soak of the coordinator (issue 12): many small jobs from concurrent
 * clients on a coordinator and 2 worker processes (1 thread each) on
 * 127.0.0.1, and what the coordinator holds before, during and after.
 *
 *   build/bench/bench_soak [jobs] [clients] [--check]
 *
 * jobs (100) are submitted by clients (4) concurrent client processes,
 * each running `metrofarm submit --wait` for its share one after the
 * other: the demo box at 16x16, a 0.5-s budget, a pool of 4096. The
 * coordinator's resident memory (VmRSS, /proc/PID/status) and open file
 * descriptors (/proc/PID/fd) are read when the workers have joined
 * (idle), every 50 ms while the jobs run (peak), and once all have
 * ended, after the clients' connections have closed (after; read again
 * every 100 ms for at most 10 s until the descriptors are back at the
 * idle count). Printed as a Markdown row. Exit 1 when a job did not end
 * `done` or, with --check (the ctest test_soak), when the descriptors
 * did not return to their idle count; memory is reported, not checked. */
#include <dirent.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include "farmproc.h"

static char dir[256], addr[64];
static pid_t coord, workers[2];

/* The process's resident kB and open descriptors; -1 when unreadable. */
static long rss_kb(pid_t pid)
{
    char path[64], line[256];
    snprintf(path, sizeof(path), "/proc/%d/status", (int)pid);
    FILE *f = fopen(path, "r");
    long kb = -1;
    while (f && fgets(line, sizeof(line), f))
        if (strncmp(line, "VmRSS:", 6) == 0)
            kb = atol(line + 6);
    if (f)
        fclose(f);
    return kb;
}

static long fds(pid_t pid)
{
    char path[64];
    snprintf(path, sizeof(path), "/proc/%d/fd", (int)pid);
    DIR *d = opendir(path);
    if (d == NULL)
        return -1;
    long n = 0;
    struct dirent *e;
    while ((e = readdir(d)) != NULL)
        n += e->d_name[0] != '.';
    closedir(d);
    return n;
}

static int start_farm(void)
{
    char data[300], port_file[300], log[300], tok[300];
    snprintf(data, sizeof(data), "%s/data", dir);
    snprintf(port_file, sizeof(port_file), "%s/port", dir);
    snprintf(log, sizeof(log), "%s/coordinator.log", dir);
    snprintf(tok, sizeof(tok), "%s/token", dir);
    FILE *f = fopen(tok, "w");
    if (f == NULL)
        return -1;
    fputs("soak-secret\n", f);
    fclose(f);
    chmod(tok, 0600);
    char *cargv[] = {MF_COORD_BIN,  "--listen",
                     "127.0.0.1:0", "--data-dir",
                     data,          "--port-file",
                     port_file,     "--token-file",
                     tok,           "--worker-token-file",
                     tok,           "--pool-threads",
                     "1",           NULL};
    coord = farmtest_spawn(cargv, log);
    int port = farmtest_port(port_file);
    if (port <= 0)
        return -1;
    snprintf(addr, sizeof(addr), "127.0.0.1:%d", port);
    for (int k = 0; k < 2; k++) {
        char name[16], cache[300], wlog[300];
        snprintf(name, sizeof(name), "s%d", k);
        snprintf(cache, sizeof(cache), "%s/cache%d", dir, k);
        snprintf(wlog, sizeof(wlog), "%s/%s.log", dir, name);
        char *wargv[] = {MF_WORKER_BIN, "--coordinator", addr, "--threads",   "1",   "--token-file",
                         tok,           "--name",        name, "--cache-dir", cache, NULL};
        workers[k] = farmtest_spawn(wargv, wlog);
    }
    /* Both joined: the coordinator's log says so (bounded wait). */
    for (int i = 0; i < 100; i++) {
        char cmd[600];
        snprintf(cmd, sizeof(cmd), "test $(grep -c ' joined from ' %s) -ge 2", log);
        if (system(cmd) == 0)
            return 0;
        farmtest_sleep_ms(100);
    }
    return -1;
}

/* Client c submits its share of jobs one after the other; its exit code
 * is the number of jobs that did not end done. */
static pid_t client(int c, int share)
{
    pid_t pid = fork();
    if (pid != 0)
        return pid;
    int bad = 0;
    for (int i = 0; i < share; i++) {
        char cmd[2048];
        snprintf(cmd, sizeof(cmd),
                 "%s submit %s/scenes/cornell-box.json --resolution 16x16 --time 0.5 "
                 "--pool-size 4096 --seed %d --wait -o %s/c%d-%d.exr --coordinator %s "
                 "--token-file %s/token > /dev/null 2>> %s/clients.log",
                 MF_CLI_BIN, MF_SOURCE_DIR, 1 + c * 1000 + i, dir, c, i, addr, dir, dir);
        int rc = system(cmd);
        bad += !(WIFEXITED(rc) && WEXITSTATUS(rc) == 0);
    }
    _exit(bad > 125 ? 125 : bad);
}

static void stop_farm(void)
{
    for (int k = 0; k < 2; k++)
        if (workers[k] > 0) {
            kill(workers[k], SIGTERM);
            waitpid(workers[k], NULL, 0);
        }
    if (coord > 0) {
        kill(coord, SIGTERM);
        waitpid(coord, NULL, 0);
    }
}

int main(int argc, char **argv)
{
    int jobs = 100, clients = 4, check = 0, pos = 0;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--check") == 0)
            check = 1;
        else if (pos++ == 0)
            jobs = atoi(argv[i]);
        else
            clients = atoi(argv[i]);
    }
    if (jobs < 1 || clients < 1 || clients > 64) {
        fprintf(stderr, "usage: bench_soak [jobs] [clients] [--check]\n");
        return 2;
    }
    snprintf(dir, sizeof(dir), "/tmp/mf-soak-XXXXXX");
    if (mkdtemp(dir) == NULL || start_farm() < 0) {
        fprintf(stderr, "bench_soak: the farm did not start (see %s)\n", dir);
        stop_farm();
        return 1;
    }
    farmtest_sleep_ms(500);
    long idle_rss = rss_kb(coord), idle_fds = fds(coord);
    long peak_rss = idle_rss, peak_fds = idle_fds;
    pid_t kids[64];
    double t0 = farmtest_now();
    for (int c = 0; c < clients; c++)
        kids[c] = client(c, jobs / clients + (c < jobs % clients));
    int running = clients, failed = 0;
    while (running > 0) {
        farmtest_sleep_ms(50);
        long r = rss_kb(coord), n = fds(coord);
        peak_rss = r > peak_rss ? r : peak_rss;
        peak_fds = n > peak_fds ? n : peak_fds;
        for (int c = 0; c < clients; c++) {
            int st;
            if (kids[c] > 0 && waitpid(kids[c], &st, WNOHANG) == kids[c]) {
                failed += WIFEXITED(st) ? WEXITSTATUS(st) : 1;
                kids[c] = 0;
                running--;
            }
        }
    }
    double seconds = farmtest_now() - t0;
    /* The clients' connections close on the coordinator's loop shortly
     * after they exit. */
    long after_fds = fds(coord);
    for (int i = 0; i < 100 && after_fds != idle_fds; i++) {
        farmtest_sleep_ms(100);
        after_fds = fds(coord);
    }
    long after_rss = rss_kb(coord);
    printf("| jobs | clients | seconds | failed | RSS idle / peak / after (MiB) | fds idle / peak "
           "/ after |\n|---|---|---|---|---|---|\n");
    printf("| %d | %d | %.1f | %d | %.1f / %.1f / %.1f | %ld / %ld / %ld |\n", jobs, clients,
           seconds, failed, idle_rss / 1024.0, peak_rss / 1024.0, after_rss / 1024.0, idle_fds,
           peak_fds, after_fds);
    stop_farm();
    int rc = failed > 0 || (check && after_fds != idle_fds);
    if (rc)
        fprintf(stderr,
                "bench_soak: %d jobs did not end done; descriptors %ld at idle, %ld after "
                "(logs in %s)\n",
                failed, idle_fds, after_fds, dir);
    else if (getenv("MF_KEEP") == NULL) {
        char cmd[300];
        snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
        if (system(cmd) != 0)
            rc = 1;
    }
    return rc;
}
