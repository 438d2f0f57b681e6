/* A job's scene on this worker: its cached files placed under the job's
 * folder, the scene loaded and its BVH built once, and one render
 * thread's scratch per thread, shared by all the job's leases. A load
 * runs on the loop's thread pool, so that heartbeats go on meanwhile.
 * The list w->jobs and each job's lease count are under w->lock; the
 * executor frees jobs no lease holds. */
#ifndef MF_WORKER_WJOB_H
#define MF_WORKER_WJOB_H

#include "internal.h"
#include "render/mlt.h"

/* One render thread's scratch space, on its own cache lines (the counters
 * it bumps on every ray must not share a line with another thread's). */
struct scratch_slot {
    _Alignas(64) struct mf_mlt_worker w;
};

struct wjob {
    char id[40];
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    struct mf_mlt_setup setup;
    struct scratch_slot *scratch; /* one per render thread */
    int threads;
    int leases; /* active leases using it (under the executor lock) */
    struct wjob *next;
};

/* Under w->lock: the loaded job named id, or NULL. */
struct wjob *mf_wjob_find(struct mf_worker *w, const char *id);
/* The loaded job, held for one more lease (the executor frees jobs that
 * no lease holds), or NULL. Takes w->lock. */
struct wjob *mf_wjob_hold(struct mf_worker *w, const char *id);
/* Lets go of a hold and wakes the executor (which may free the job). */
void mf_wjob_release(struct mf_worker *w, struct wjob *j);
/* Starts loading the job of rs (whose files are all cached) on the
 * thread pool; when done, its waiting leases start or go back
 * (mf_wlease_job_loaded). rs is copied. */
int mf_wjob_start_load(struct mf_worker *w, const Metrofarm__V1__RenderSetup *rs);
void mf_wjob_destroy(struct wjob *j);

#endif
