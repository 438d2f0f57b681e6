/* Fork-join over threads for work loops that share a counter: the
 * caller's thread runs one share and the others are created and joined.
 * A thread that cannot be created is left out; the ones that run take its
 * share, since they draw work until the counter is spent. */
#ifndef MF_BASE_FANOUT_H
#define MF_BASE_FANOUT_H

#include <stddef.h>

#define MF_FANOUT_MAX 64

/* Runs fn(args + t * stride) for t in [0, min(n, MF_FANOUT_MAX)), t = 0
 * on the calling thread. Returns how many ran (at least 1). */
int mf_fan_out(int n, void *(*fn)(void *), void *args, size_t stride);

#endif
