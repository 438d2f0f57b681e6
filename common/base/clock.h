/* The one clock that durations, deadlines and budgets are measured on. */
#ifndef MF_BASE_CLOCK_H
#define MF_BASE_CLOCK_H

/* Seconds on the monotonic clock (CLOCK_MONOTONIC): only differences
 * mean anything; wall-clock jumps do not move it. Safe from any thread. */
double mf_clock_now(void);

#endif
