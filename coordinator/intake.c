/* Job intake: a Submit's options and files become a job folder, the scene
 * loads on the thread pool (confined to the submitted files), and the
 * loaded job joins the queue; queued jobs start their seed pools one at a
 * time while the running ones' films leave room (M4). */
#include "coord_int.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "admission.h"
#include "base/array.h"
#include "base/clock.h"
#include "base/error.h"
#include "base/log.h"
#include "base/path.h"
#include "record.h"
#include "render/scene_file.h"

static int job_files(struct job *j, const Metrofarm__V1__Submit *s, char *why, size_t n)
{
    struct mf_coord *co = j->co;
    if (s->n_files == 0 || s->n_files > 4096) {
        snprintf(why, n, "a submit names 1 to 4096 files, not %zu", s->n_files);
        return MF_EINVAL;
    }
    j->file_path = calloc(s->n_files, sizeof(char *));
    j->file_sha = calloc(s->n_files, sizeof(*j->file_sha));
    j->file_size = calloc(s->n_files, sizeof(uint64_t));
    if (!j->file_path || !j->file_sha || !j->file_size)
        return MF_ENOMEM;
    int has_main = 0;
    for (size_t i = 0; i < s->n_files; i++) {
        const Metrofarm__V1__FileRef *f = s->files[i];
        if (!mf_path_is_safe_relative(f->path)) {
            snprintf(why, n,
                     "file path '%.200s' must be relative, without '..' or empty components, "
                     "of letters, digits and \" +,-.=@_\"",
                     f->path ? f->path : "");
            return MF_EINVAL;
        }
        for (size_t k = 0; k < i; k++)
            if (strcmp(j->file_path[k], f->path) == 0) {
                snprintf(why, n, "file '%.200s' is listed twice", f->path);
                return MF_EINVAL;
            }
        if (f->sha256.len != MF_SHA256_BYTES ||
            !mf_blob_have(co->blob_dir, f->sha256.data, f->size)) {
            snprintf(why, n, "file '%s' was not uploaded (or its SHA-256 does not match)", f->path);
            return MF_EINVAL;
        }
        j->file_path[i] = strdup(f->path);
        if (j->file_path[i] == NULL)
            return MF_ENOMEM;
        j->file_count = i + 1;
        memcpy(j->file_sha[i], f->sha256.data, MF_SHA256_BYTES);
        j->file_size[i] = f->size;
        has_main |= s->scene && strcmp(s->scene, f->path) == 0;
        char from[4200], to[4200 + 1024];
        mf_blob_path(co->blob_dir, f->sha256.data, from, sizeof(from));
        snprintf(to, sizeof(to), "%s/scene/%s", j->dir, f->path);
        char *slash = strrchr(to, '/');
        *slash = '\0';
        int rc = mf_path_mkdirs(to);
        *slash = '/';
        if (rc == 0)
            rc = blobs_copy_file(from, to);
        if (rc < 0) {
            snprintf(why, n, "cannot place file '%s' in the job's folder", f->path);
            return rc;
        }
    }
    if (!has_main) {
        snprintf(why, n, "the scene file '%s' is not among the files", s->scene ? s->scene : "");
        return MF_EINVAL;
    }
    snprintf(j->scene_rel, sizeof(j->scene_rel), "%s", s->scene);
    snprintf(j->scene_path, sizeof(j->scene_path), "%s/scene/%s", j->dir, s->scene);
    return 0;
}

/* Removes every "dir/" from text: the paths in a loader's message are the
 * job folder's copies, and the user knows the files by their own names
 * (the coordinator's folders are none of a client's business). */
static void strip_prefix(char *text, const char *dir)
{
    char pre[4300];
    snprintf(pre, sizeof(pre), "%s/", dir);
    size_t k = strlen(pre);
    for (char *at = strstr(text, pre); at; at = strstr(at, pre))
        memmove(at, at + k, strlen(at + k) + 1);
}

/* Loads a submitted scene off the loop (a big one takes seconds to
 * minutes): the scene, confined to the job's files, its resolution and
 * what it would cost. */
static void on_load_work(uv_work_t *w)
{
    struct job *j = w->data;
    char err[600], root[4200];
    snprintf(root, sizeof(root), "%s/scene", j->dir);
    j->work_rc = 0;
    /* The scene may name only its submitted files (all in root). */
    if (mf_scene_file_load_in(&j->scene, j->scene_path, root, err, sizeof(err)) < 0) {
        snprintf(j->work_why, sizeof(j->work_why), "scene does not load: %s", err);
        strip_prefix(j->work_why, root);
        j->work_rc = MF_ESCENE;
    } else if (j->want_width && mf_camera_set_resolution(&j->scene->camera, (int)j->want_width,
                                                         (int)j->want_height) < 0) {
        snprintf(j->work_why, sizeof(j->work_why), "resolution %ux%u is not 1..16384 on each axis",
                 j->want_width, j->want_height);
        j->work_rc = MF_EINVAL;
    } else {
        j->work_rc = mf_admission_job_limits(&j->opt, j->scene, j->work_why, sizeof(j->work_why));
    }
}

static void unlist_loading(struct job *j)
{
    for (struct job **pj = &j->co->loading; *pj; pj = &(*pj)->next_loading)
        if (*pj == j) {
            *pj = j->next_loading;
            break;
        }
}

/* The scene loaded (or not): the job is queued and the submitter told,
 * unless it hung up meanwhile (then the job is dropped). */
static void on_load_done(uv_work_t *w, int status)
{
    struct job *j = w->data;
    struct mf_coord *co = j->co;
    struct peer *p = j->submitter;
    unlist_loading(j);
    int rc = status < 0 ? status : j->work_rc;
    if (rc == 0 && p == NULL)
        rc = MF_EIO;
    if (rc == 0 && mf_array_reserve((void **)&co->jobs, &co->job_cap, co->job_count + 1,
                                    sizeof(*co->jobs)) < 0)
        rc = MF_ENOMEM;
    if (rc < 0) {
        mf_path_remove_tree(j->dir);
        if (p)
            server_request_error(p, j->submit_request, "%s",
                                 j->work_why[0] ? j->work_why : mf_strerror(rc));
        coord_job_free(j);
        return;
    }
    j->work_why[0] = '\0';
    j->prep.width = j->scene->camera.width;
    j->prep.height = j->scene->camera.height;
    co->jobs[co->job_count++] = j;
    j->state = JOB_QUEUED;
    snprintf(j->message, sizeof(j->message), "queued");
    /* On disk before it is acknowledged: its record, then its row. */
    if (record_job_save(j) < 0) {
        co->job_count--;
        mf_path_remove_tree(j->dir);
        server_request_error(p, j->submit_request,
                             "cannot write the job's record to the data "
                             "folder");
        coord_job_free(j);
        return;
    }
    coord_store_job(j);
    mf_log_info("coordinator: job %s (%s) queued: %dx%d %s", j->id, j->name, j->prep.width,
                j->prep.height, mf_wire_kind_name(j->opt.kind));
    Metrofarm__V1__Submitted ok = METROFARM__V1__SUBMITTED__INIT;
    ok.request = j->submit_request;
    ok.job = j->id;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(SUBMITTED);
    env.submitted = &ok;
    server_send(p, &env);
    intake_start_jobs(co);
}

/* A job the store had as queued (or in its pool) when the coordinator
 * stopped: its scene has loaded again, and it queues. */
static void on_reload_done(uv_work_t *w, int status)
{
    struct job *j = w->data;
    int rc = status < 0 ? status : j->work_rc;
    j->reloading = 0;
    if (j->state == JOB_CANCELLED)
        return; /* cancelled while it loaded */
    if (rc < 0) {
        j->state = JOB_FAILED;
        j->t_end = 1.0;
        snprintf(j->message, sizeof(j->message), "after a coordinator restart: %.500s",
                 j->work_why[0] ? j->work_why : mf_strerror(rc));
        mf_log_warn("coordinator: job %s: %s", j->id, j->message);
        coord_store_job(j);
        return;
    }
    j->work_why[0] = '\0';
    j->prep.width = j->scene->camera.width;
    j->prep.height = j->scene->camera.height;
    j->state = JOB_QUEUED;
    snprintf(j->message, sizeof(j->message), "queued (again after a coordinator restart)");
    coord_store_job(j);
    mf_log_info("coordinator: job %s (%s) queued again after a restart", j->id, j->name);
    intake_start_jobs(j->co);
}

void intake_reload(struct job *j)
{
    j->state = JOB_QUEUED;
    j->t_end = 0;
    j->finished_wall = 0;
    j->reloading = 1;
    snprintf(j->message, sizeof(j->message), "loading its scene again after a restart");
    j->work.data = j;
    if (uv_queue_work(&j->co->loop, &j->work, on_load_work, on_reload_done) < 0) {
        j->state = JOB_FAILED;
        j->t_end = 1.0;
        snprintf(j->message, sizeof(j->message), "cannot load its scene after a restart");
        coord_store_job(j);
    }
}

void intake_on_submit(struct peer *p, const Metrofarm__V1__Submit *s)
{
    struct mf_coord *co = p->co;
    struct job *j = calloc(1, sizeof(*j));
    if (j == NULL) {
        server_request_error(p, s->request, "out of memory");
        return;
    }
    j->co = co;
    j->t_submit = coord_wall_clock();
    co->job_serial++;
    uint8_t rnd[4];
    mf_auth_nonce(p->nonce); /* fresh bytes for the id */
    memcpy(rnd, p->nonce, sizeof(rnd));
    snprintf(j->id, sizeof(j->id), "%llx-%02x%02x%02x", (unsigned long long)time(NULL), rnd[0],
             rnd[1], rnd[2]);
    snprintf(j->name, sizeof(j->name), "%s", s->name && s->name[0] ? s->name : s->scene);
    snprintf(j->dir, sizeof(j->dir), "%s/jobs/%s", co->data_dir, j->id);
    char why[700] = "";
    int rc = mf_admission_job_options(&j->opt, s->options, why, sizeof(why));
    const Metrofarm__V1__JobOptions *o = s->options;
    if (rc == 0 && o && (o->width || o->height)) {
        if (o->width == 0 || o->height == 0 || o->width > 16384 || o->height > 16384) {
            snprintf(why, sizeof(why), "resolution %ux%u is not 1..16384 on each axis", o->width,
                     o->height);
            rc = MF_EINVAL;
        }
        j->want_width = o->width;
        j->want_height = o->height;
    }
    if (rc == 0 && mf_path_mkdirs(j->dir) < 0) {
        snprintf(why, sizeof(why), "cannot create the job's folder");
        rc = MF_EIO;
    }
    if (rc == 0)
        rc = job_files(j, s, why, sizeof(why));
    j->submitter = p;
    j->submit_request = s->request;
    j->work.data = j;
    if (rc == 0)
        rc = uv_queue_work(&co->loop, &j->work, on_load_work, on_load_done);
    if (rc < 0) {
        mf_path_remove_tree(j->dir); /* what job_files placed */
        server_request_error(p, s->request, "%s", why[0] ? why : mf_strerror(rc));
        coord_job_free(j);
        return;
    }
    j->next_loading = co->loading;
    co->loading = j;
}

/* What a job holds while it renders: the groups' double films, and its
 * float image, error and direct pass. */
static double job_bytes(const struct job *j)
{
    double pixels = (double)j->prep.width * (double)j->prep.height;
    return pixels * ((double)j->opt.groups * 3.0 * sizeof(double) + 9.0 * sizeof(float));
}

/* Jobs start in order while fewer than max_running render and their
 * films fit in max_film_bytes with those of the jobs already started
 * (M4); a job alone always starts (each is bounded at submit). */
void intake_start_jobs(struct mf_coord *co)
{
    if (co->pool_busy)
        return;
    int running = 0;
    double held = 0;
    for (size_t i = 0; i < co->job_count; i++) {
        running += co->jobs[i]->state == JOB_RUNNING;
        if (co->jobs[i]->state == JOB_RUNNING || co->jobs[i]->state == JOB_POOL)
            held += job_bytes(co->jobs[i]);
    }
    if (running >= co->opt.max_running)
        return;
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state != JOB_QUEUED || j->reloading)
            continue;
        if (held > 0 && held + job_bytes(j) > co->opt.max_film_bytes) {
            snprintf(j->message, sizeof(j->message),
                     "queued: the running jobs' films hold %.1f of %.1f MiB", held / (1u << 20),
                     co->opt.max_film_bytes / (1u << 20));
            return;
        }
        j->state = JOB_POOL;
        j->t_start = mf_clock_now();
        snprintf(j->message, sizeof(j->message), "computing the seed pool");
        j->work.data = j;
        j->opt.pool.cancel = &j->cancel_pool;
        co->pool_busy = 1;
        int rc = uv_queue_work(&co->loop, &j->work, seedpool_work, seedpool_done);
        if (rc < 0) {
            co->pool_busy = 0;
            j->state = JOB_FAILED;
            snprintf(j->message, sizeof(j->message), "cannot start the seed pool: %s",
                     uv_strerror(rc));
        }
        coord_store_job(j);
        return;
    }
}
