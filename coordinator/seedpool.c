/* The seed pool stage: on the thread pool, the BVH, the separate pass,
 * the pool and the chains' starts (mf_engine_prepare); back on the loop,
 * the job either ends (cancelled, failed, no light) or gets its chain
 * groups' films and starts leasing. */
#include "coord_int.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>

#include "base/clock.h"
#include "base/error.h"
#include "base/log.h"
#include "engine/stop.h"
#include "record.h"
#include "render/bvh.h"

void seedpool_work(uv_work_t *w)
{
    struct job *j = w->data;
    int threads = coord_pool_threads(j->co);
    struct mf_bvh *bvh = NULL;
    j->work_rc = mf_bvh_create(&bvh, j->scene, MF_BVH_MEDIUM);
    if (j->work_rc < 0) {
        snprintf(j->work_why, sizeof(j->work_why), "cannot build the BVH: %s",
                 mf_strerror(j->work_rc));
        return;
    }
    /* Resolved once, here: the setup the workers get and the prep record
     * carry the decision, so a restart does not take it again. */
    mf_engine_caustics_resolve(j->scene, bvh, &j->opt);
    mf_engine_setup(j->scene, &j->opt, &j->setup);
    struct mf_mlt_worker *ws = calloc((size_t)threads, sizeof(*ws));
    struct mf_mlt_worker **wp = calloc((size_t)threads, sizeof(*wp));
    int made = 0, rc = ws && wp ? 0 : MF_ENOMEM;
    for (; rc == 0 && made < threads; made++) {
        rc = mf_mlt_worker_init(&ws[made], &j->setup, j->scene, bvh);
        wp[made] = &ws[made];
    }
    if (rc == 0)
        rc = mf_engine_prepare(j->scene, bvh, &j->opt, wp, threads, &j->prep);
    for (int t = 0; t < made; t++)
        mf_mlt_worker_close(&ws[t]);
    free(ws);
    free(wp);
    j->bvh = bvh; /* for the second look; freed in seedpool_done when no chain will run */
    /* What the job needs to continue after a restart is on disk before
     * it starts leasing (record.h); a job that cannot write it renders
     * on, and a restart would run its pool again. */
    if (rc == 0 && j->prep.pool.b > 0.0)
        record_prep_save(j);
    j->work_rc = rc;
    if (rc < 0)
        snprintf(j->work_why, sizeof(j->work_why), "seed pool failed: %s", mf_strerror(rc));
}

int seedpool_job_buffers(struct job *j)
{
    size_t n = (size_t)j->prep.width * (size_t)j->prep.height * 3;
    int rc = mf_conv_init(&j->conv, j->prep.groups, j->prep.width, j->prep.height, j->opt.tile, 64);
    j->conv_ready = rc == 0;
    j->image = calloc(n, sizeof(float));
    j->se = calloc(n, sizeof(float));
    j->res.group_rel_rms = calloc((size_t)j->prep.groups, sizeof(double));
    size_t regions = JOB_REGIONS_X * JOB_REGIONS_Y;
    j->group_mean = calloc((size_t)j->prep.groups * (1 + 2 * regions), sizeof(double));
    j->group_region_z = j->group_mean ? j->group_mean + j->prep.groups : NULL;
    j->group_region_mean =
        j->group_mean ? j->group_region_z + (size_t)j->prep.groups * regions : NULL;
    if (rc == 0 && (!j->image || !j->se || !j->res.group_rel_rms || !j->group_mean))
        rc = MF_ENOMEM;
    /* The pool's per-depth figures, so that the job's status can say
     * while it runs that a depth class is too thin to trust. */
    if (rc == 0)
        rc = mf_engine_result_set_pool(&j->res, &j->prep.pool);
    /* At least 16 deltas per chain, so that R-hat has batches to use. */
    j->segment_cap = mf_stop_segment_cap(&j->opt, n / 3, j->prep.chains);
    return rc;
}

static int job_begin_chains(struct job *j)
{
    /* Enough slices that every connected core gets about two leases
     * (docs/operations.md, "Leases"); workers that join later get moved
     * or split ones (lease_rebalance). */
    int slices = mf_sched_slices(j->prep.groups, j->prep.chains, lease_connected_cores(j->co));
    int rc = mf_sched_job_init(&j->sj, j->prep.groups, j->prep.chains, j->prep.width,
                               j->prep.height, slices, j->co->next_lease_id);
    j->co->next_lease_id += mf_sched_id_span(j->prep.chains);
    return rc == 0 ? seedpool_job_buffers(j) : rc;
}

void seedpool_done(uv_work_t *w, int status)
{
    struct job *j = w->data;
    struct mf_coord *co = j->co;
    co->pool_busy = 0;
    if (status < 0 || j->work_rc < 0 || j->cancel_requested || !(j->prep.pool.b > 0.0))
        coord_job_drop_scene(j);
    if (j->cancel_requested && (status < 0 || j->work_rc < 0)) {
        /* The pool stopped for the cancel: nothing to write. */
        j->state = JOB_CANCELLED;
        j->t_end = mf_clock_now();
        snprintf(j->message, sizeof(j->message), "cancelled during the seed pool");
        mf_log_info("coordinator: job %s cancelled during the seed pool", j->id);
        coord_store_job(j);
        finish_tell_watchers(j);
    } else if (status < 0 || j->work_rc < 0) {
        j->state = JOB_FAILED;
        j->t_end = mf_clock_now();
        snprintf(j->message, sizeof(j->message), "%s",
                 j->work_rc < 0 ? j->work_why : "seed pool cancelled");
        mf_log_warn("coordinator: job %s failed: %s", j->id, j->message);
        coord_store_job(j);
        finish_tell_watchers(j);
    } else if (j->cancel_requested) {
        finish_stop(j, MF_STOP_TIME, JOB_CANCELLED);
    } else if (!(j->prep.pool.b > 0.0)) {
        finish_stop(j, MF_STOP_NO_LIGHT, JOB_DONE);
    } else if (job_begin_chains(j) < 0) {
        coord_job_drop_scene(j);
        j->state = JOB_FAILED;
        j->t_end = mf_clock_now();
        snprintf(j->message, sizeof(j->message), "out of memory for the chain groups' films");
        coord_store_job(j);
        finish_tell_watchers(j);
    } else {
        j->state = JOB_RUNNING;
        j->t_running = mf_clock_now();
        snprintf(j->message, sizeof(j->message), "rendering");
        mf_log_info("coordinator: job %s: pool of %zu, b* = %.6g +- %.2g; %d chains in %d "
                    "groups, %zu leases",
                    j->id, j->prep.pool.total, j->prep.pool.b, j->prep.pool.se, j->prep.chains,
                    j->prep.groups, j->sj.lease_count);
        coord_store_job(j);
        lease_schedule(co);
    }
    intake_start_jobs(co);
}
