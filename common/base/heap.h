/* The heap's settings for the programs' main(): film deltas are buffers
 * of a film's size (0.8 MB a lease at 256x256), allocated and freed every
 * round by the worker and again by the coordinator. Above glibc's default
 * threshold each came from a fresh mapping whose pages faulted on first
 * write, and freed memory went back to the kernel: in the embedded farm
 * that was about a tenth of the chains' speed (docs/BENCHMARKS.md). */
#ifndef MF_BASE_HEAP_H
#define MF_BASE_HEAP_H

/* Blocks below 32 MiB come from the heap and up to 128 MiB of free heap
 * is kept for reuse, unless GLIBC_TUNABLES sets the heap's own (an
 * operator's choice wins). Call once, before any thread starts. */
void mf_heap_tune(void);

#endif
