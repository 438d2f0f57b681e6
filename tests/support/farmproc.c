#include "farmproc.h"

#include <signal.h>
#include <stdio.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

pid_t farmtest_spawn(char *const argv[], const char *log)
{
    pid_t pid = fork();
    if (pid == 0) {
        if (freopen(log, "a", stderr) == NULL)
            _exit(126);
        execvp(argv[0], argv);
        _exit(127);
    }
    return pid;
}

int farmtest_port_now(const char *port_file)
{
    int port = 0;
    FILE *f = fopen(port_file, "r");
    if (f) {
        if (fscanf(f, "%d", &port) != 1)
            port = 0;
        fclose(f);
    }
    return port;
}

int farmtest_port(const char *port_file)
{
    int port = 0;
    for (int i = 0; i < 200 && (port = farmtest_port_now(port_file)) == 0; i++)
        farmtest_sleep_ms(50);
    return port;
}

double farmtest_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

void farmtest_sleep_ms(long ms)
{
    struct timespec t = {ms / 1000, (ms % 1000) * 1000000L};
    nanosleep(&t, NULL);
}

void farmtest_terminate(pid_t pid)
{
    if (pid <= 0)
        return;
    kill(pid, SIGTERM);
    int waited = 0;
    while (waitpid(pid, NULL, WNOHANG) == 0 && waited++ < 100)
        farmtest_sleep_ms(100);
    if (waited > 100) {
        kill(pid, SIGKILL);
        waitpid(pid, NULL, 0);
    }
}
