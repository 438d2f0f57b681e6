/* Owns w->jobs: placing a job's files, loading its scene off the loop,
 * and the scene's life while leases hold it. */
#include "wjob.h"

#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "base/error.h"
#include "base/path.h"
#include "executor.h"
#include "net/blob.h"
#include "net/wire.h"
#include "render/bvh.h"
#include "render/scene_file.h"
#include "wlease.h"

/* A job's scene loading on the loop's thread pool: the scene parse, the
 * BVH build and the render threads' scratch take seconds to minutes for a
 * big scene, and the loop must keep sending heartbeats meanwhile. */
struct load {
    uv_work_t req;
    struct mf_worker *w;
    uint8_t *setup; /* the lease's RenderSetup, packed: the load's own copy */
    size_t setup_len;
    char job[40];
    struct wjob *done;
    char why[700];
};

void mf_wjob_destroy(struct wjob *j)
{
    if (j->scratch)
        for (int t = 0; t < j->threads; t++)
            mf_mlt_worker_close(&j->scratch[t].w);
    free(j->scratch);
    mf_bvh_destroy(j->bvh);
    mf_scene_destroy(j->scene);
    free(j);
}

struct wjob *mf_wjob_find(struct mf_worker *w, const char *id)
{
    for (struct wjob *j = w->jobs; j; j = j->next)
        if (strcmp(j->id, id) == 0)
            return j;
    return NULL;
}

struct wjob *mf_wjob_hold(struct mf_worker *w, const char *id)
{
    pthread_mutex_lock(&w->lock);
    struct wjob *j = mf_wjob_find(w, id);
    if (j)
        j->leases++;
    pthread_mutex_unlock(&w->lock);
    return j;
}

void mf_wjob_release(struct mf_worker *w, struct wjob *j)
{
    pthread_mutex_lock(&w->lock);
    j->leases--;
    pthread_cond_signal(&w->cond);
    pthread_mutex_unlock(&w->lock);
}

/* Hard links from the job's folder to the cached blobs, under the paths
 * the scene names them by. */
static int place_files(struct mf_worker *w, const Metrofarm__V1__RenderSetup *rs, const char *dir,
                       char *why, size_t why_len)
{
    for (size_t i = 0; i < rs->n_files; i++) {
        const Metrofarm__V1__FileRef *f = rs->files[i];
        if (!mf_path_is_safe_relative(f->path)) {
            snprintf(why, why_len, "unsafe file path '%s' in a lease", f->path ? f->path : "");
            return MF_EPROTO;
        }
        char from[MF_BLOB_PATH_MAX], to[8400];
        mf_blob_path(w->blob_dir, f->sha256.data, from, sizeof(from));
        snprintf(to, sizeof(to), "%s/%s", dir, f->path);
        char *slash = strrchr(to, '/');
        *slash = '\0';
        mf_path_mkdirs(to);
        *slash = '/';
        remove(to);
        if (link(from, to) != 0 && symlink(from, to) != 0) {
            snprintf(why, why_len, "cannot place %s: %s", to, strerror(errno));
            return MF_EIO;
        }
    }
    return 0;
}

/* The render threads' scratch, one slot each. */
static int make_scratch(struct mf_worker *w, struct wjob *j, char *why, size_t why_len)
{
    j->threads = w->threads;
    j->scratch = aligned_alloc(64, (size_t)w->threads * sizeof(*j->scratch));
    if (j->scratch == NULL) {
        j->threads = 0;
        return MF_ENOMEM;
    }
    memset(j->scratch, 0, (size_t)w->threads * sizeof(*j->scratch));
    for (int t = 0; t < w->threads; t++)
        if (mf_mlt_worker_init(&j->scratch[t].w, &j->setup, j->scene, j->bvh) < 0) {
            j->threads = t;
            snprintf(why, why_len, "out of memory for the render threads");
            return MF_ENOMEM;
        }
    return 0;
}

/* Places the job's files (all cached) and loads the scene: a pool thread. */
static struct wjob *load_wjob(struct mf_worker *w, const Metrofarm__V1__RenderSetup *rs, char *why,
                              size_t why_len)
{
    char dir[4200];
    snprintf(dir, sizeof(dir), "%s/jobs/%s", w->cache, rs->job);
    if (place_files(w, rs, dir, why, why_len) < 0)
        return NULL;
    struct wjob *j = calloc(1, sizeof(*j));
    if (j == NULL)
        return NULL;
    snprintf(j->id, sizeof(j->id), "%s", rs->job);
    char path[8400], err[600];
    snprintf(path, sizeof(path), "%s/%s", dir, rs->scene);
    if (mf_scene_file_load_in(&j->scene, path, dir, err, sizeof(err)) < 0) {
        snprintf(why, why_len, "scene does not load: %s", err);
        free(j);
        return NULL;
    }
    if (mf_camera_set_resolution(&j->scene->camera, (int)rs->width, (int)rs->height) < 0 ||
        mf_bvh_create(&j->bvh, j->scene, MF_BVH_MEDIUM) < 0) {
        snprintf(why, why_len, "cannot prepare the scene of job %s", rs->job);
        mf_wjob_destroy(j);
        return NULL;
    }
    mf_wire_setup_from_msg(&j->setup, rs);
    if (make_scratch(w, j, why, why_len) < 0) {
        mf_wjob_destroy(j);
        return NULL;
    }
    return j;
}

static void on_load_work(uv_work_t *req)
{
    struct load *ld = req->data;
    Metrofarm__V1__RenderSetup *rs =
        metrofarm__v1__render_setup__unpack(NULL, ld->setup_len, ld->setup);
    if (rs == NULL) {
        snprintf(ld->why, sizeof(ld->why), "out of memory for the lease's setup");
        return;
    }
    ld->done = load_wjob(ld->w, rs, ld->why, sizeof(ld->why));
    metrofarm__v1__render_setup__free_unpacked(rs, NULL);
}

/* The job is loaded (or failed to): its waiting leases start (or go back
 * with the reason). */
static void on_load_done(uv_work_t *req, int status)
{
    struct load *ld = req->data;
    struct mf_worker *w = ld->w;
    struct wjob *j = ld->done;
    if (status < 0 && j == NULL)
        snprintf(ld->why, sizeof(ld->why), "the scene load was cancelled");
    pthread_mutex_lock(&w->lock);
    struct wjob *dup = j ? mf_wjob_find(w, ld->job) : NULL;
    if (j && dup == NULL) {
        j->leases = 1; /* held until its leases are running */
        j->next = w->jobs;
        w->jobs = j;
    }
    pthread_mutex_unlock(&w->lock);
    if (dup)
        mf_wjob_destroy(j);
    mf_wlease_job_loaded(w, ld->job, j != NULL, ld->why);
    if (j && dup == NULL)
        mf_wjob_release(w, j);
    free(ld->setup);
    free(ld);
    mf_wlease_try_pending(w);
}

int mf_wjob_start_load(struct mf_worker *w, const Metrofarm__V1__RenderSetup *rs)
{
    struct load *ld = calloc(1, sizeof(*ld));
    if (ld == NULL)
        return MF_ENOMEM;
    ld->w = w;
    ld->req.data = ld;
    snprintf(ld->job, sizeof(ld->job), "%s", rs->job);
    ld->setup_len = metrofarm__v1__render_setup__get_packed_size(rs);
    ld->setup = malloc(ld->setup_len + 1);
    int rc = ld->setup ? 0 : MF_ENOMEM;
    if (rc == 0) {
        metrofarm__v1__render_setup__pack(rs, ld->setup);
        rc = uv_queue_work(&w->loop, &ld->req, on_load_work, on_load_done);
    }
    if (rc < 0) {
        free(ld->setup);
        free(ld);
    }
    return rc;
}
