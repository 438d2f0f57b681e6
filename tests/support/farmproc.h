/* Process helpers for the tests and benches that run the farm's daemons:
 * starting one with its stderr in a log, reading the port it wrote, and
 * the monotonic clock. No test framework, so the benches use them too. */
#ifndef MF_TESTS_FARMPROC_H
#define MF_TESTS_FARMPROC_H

#include <sys/types.h>

/* Starts argv[0] (searched in PATH) with stderr appended to log. */
pid_t farmtest_spawn(char *const argv[], const char *log);
/* The port a coordinator wrote to port_file; 0 while there is none. */
int farmtest_port_now(const char *port_file);
/* The same, waiting up to 10 s for the file. */
int farmtest_port(const char *port_file);
/* SIGTERM, then SIGKILL after 10 s, and the exit collected; a daemon
 * fooled by a hostile peer need not stop cleanly. Nothing when pid <= 0. */
void farmtest_terminate(pid_t pid);
/* Seconds of the monotonic clock. */
double farmtest_now(void);
void farmtest_sleep_ms(long ms);

#endif
