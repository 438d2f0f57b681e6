/* The one clock that durations, deadlines and budgets are measured on. */
#ifndef MF_BASE_CLOCK_H
#define MF_BASE_CLOCK_H

/* Seconds on the monotonic clock (CLOCK_MONOTONIC): only differences
 * mean anything; wall-clock jumps do not move it. Safe from any thread. */
double mf_clock_now(void);

/* CPU seconds the calling thread has run (CLOCK_THREAD_CPUTIME_ID): the
 * work a measurement did, whatever share of a core the machine's load
 * left it. Only differences on one thread mean anything. */
double mf_clock_thread_cpu(void);

#endif
