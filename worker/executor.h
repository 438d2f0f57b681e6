/* The executor: one thread that runs the chains of every running lease in
 * rounds, each round on one thread per core, and queues each lease's delta
 * after it (wdelta.h). It never touches the socket. Between rounds it
 * flushes the leases asked for their last delta, frees ended leases and
 * the jobs nobody holds, and, while draining, ends every lease with a last
 * delta. */
#ifndef MF_WORKER_EXECUTOR_H
#define MF_WORKER_EXECUTOR_H

#include "internal.h"

int mf_executor_start(struct mf_worker *w);
/* Wakes the executor: there is a new lease, or a job it may free. */
void mf_executor_wake(struct mf_worker *w);
/* Asks the executor to end and waits for it (a no-op when not started). */
void mf_executor_stop(struct mf_worker *w);

#endif
