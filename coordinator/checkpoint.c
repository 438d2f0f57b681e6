/* Crash safety (docs/operations.md, "Crash safety"): every few seconds a
 * running job's group films, mutation counts, lease table and counters
 * are copied on the loop and written on the thread pool to films.ckpt
 * (atomically: record_write_atomic), then recorded in the store with the
 * (lease, epoch, sequence) high-water marks the films include. After a
 * restart, a running job resumes from its last recorded checkpoint: its
 * films and counts are restored, the pool is not re-run, and every lease
 * gets an epoch above any it had before (restarts << 32), so that nothing
 * rendered for an old epoch is ever merged and no (chain, epoch) random
 * key repeats. Queued jobs (and jobs whose pool had not finished) load
 * their scene again and queue. */
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdarg.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "base/array.h"
#include "base/clock.h"
#include "base/error.h"
#include "base/log.h"
#include "coord_int.h"
#include "record.h"

#define FILM_MAGIC 0x324d4c49464dULL /* "MFILM2" */

struct ck_work {
    uv_work_t work;
    struct mf_coord *co;
    char id[40], path[4300];
    struct record_buf head; /* everything but the films */
    double *films;          /* groups x pixels x 3, copied */
    size_t film_doubles;
    struct mf_store_checkpoint row;
    struct mf_store_lease_mark *marks;
    size_t mark_count;
    int rc;
    double snapshot_seconds, write_seconds; /* on the loop, on the thread pool */
};

void checkpoint_note(struct mf_coord *co, const char *fmt, ...)
{
    if (co->apply_log < 0)
        return;
    char line[400];
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(line, sizeof(line), fmt, ap);
    va_end(ap);
    /* One write per line with O_APPEND: what was written survives kill -9. */
    if (n > 0 && (size_t)n < sizeof(line) && write(co->apply_log, line, (size_t)n) != n)
        mf_log_warn("coordinator: cannot write the apply log");
}

/* The calling thread's CPU seconds: what a copy costs the loop, apart
 * from the waits of a busy machine. */
static double thread_cpu(void)
{
    struct timespec t;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

/* Seconds since the epoch, finer than coord_wall_clock's. */
static double wall_now(void)
{
    struct timespec t;
    clock_gettime(CLOCK_REALTIME, &t);
    return (double)t.tv_sec + 1e-9 * (double)t.tv_nsec;
}

static void film_path(const struct job *j, char *out, size_t n)
{
    snprintf(out, n, "%s/films.ckpt", j->dir);
}

static void ck_free(struct ck_work *w)
{
    record_buf_free(&w->head);
    free(w->films);
    free(w->marks);
    free(w);
}

/* Copies what the job's checkpoint holds; the films are copied so that
 * the thread pool writes them while the loop merges on. */
static struct ck_work *snapshot(struct job *j, double now)
{
    struct mf_sched_job *sj = &j->sj;
    struct ck_work *w = calloc(1, sizeof(*w));
    size_t pixels3 = (size_t)sj->width * (size_t)sj->height * 3;
    if (w == NULL)
        return NULL;
    w->co = j->co;
    snprintf(w->id, sizeof(w->id), "%s", j->id);
    film_path(j, w->path, sizeof(w->path));
    w->film_doubles = pixels3 * (size_t)sj->groups;
    /* The last checkpoint's buffer again: its pages are mapped already. */
    w->films = j->ck_films;
    j->ck_films = NULL;
    if (w->films == NULL)
        w->films = malloc(w->film_doubles * sizeof(double));
    w->marks = calloc(sj->lease_count + 1, sizeof(*w->marks));
    if (w->films == NULL || w->marks == NULL) {
        ck_free(w);
        return NULL;
    }
    for (int g = 0; g < sj->groups; g++)
        memcpy(w->films + (size_t)g * pixels3, sj->film[g].rgb, pixels3 * sizeof(double));
    uint64_t total = finish_mutations(j);
    double elapsed = now - j->t_start;
    w->row = (struct mf_store_checkpoint){.serial = ++j->ck_serial,
                                          .mutations = total,
                                          .elapsed = elapsed,
                                          .wall = wall_now(),
                                          .rate = elapsed > j->ck_prev_elapsed
                                                      ? (double)(total - j->ck_prev_mutations) /
                                                            (elapsed - j->ck_prev_elapsed)
                                                      : 0.0};
    j->ck_prev_mutations = total;
    j->ck_prev_elapsed = elapsed;
    struct record_buf *b = &w->head;
    record_put_u64(b, FILM_MAGIC);
    record_put_u64(b, w->row.serial);
    int dims[3] = {sj->groups, sj->width, sj->height};
    record_put(b, dims, sizeof(dims));
    double times[2] = {elapsed, j->t_running > 0 ? now - j->t_running : 0.0};
    record_put(b, times, sizeof(times));
    record_put_u64(b, sizeof(struct mf_lease));
    record_put_u64(b, sj->lease_count);
    record_put_u64(b, sj->first_id);
    record_put(b, sj->lease, sj->lease_count * sizeof(*sj->lease));
    record_put_u64(b, sizeof(sj->counts));
    record_put(b, &sj->counts, sizeof(sj->counts));
    record_put(b, sj->mutations, (size_t)sj->groups * sizeof(uint64_t));
    for (int g = 0; g < sj->groups; g++)
        record_put_u64(b, sj->film[g].nonfinite);
    record_put_u64(b, sizeof(struct job_worker));
    record_put_u64(b, j->worker_count);
    record_put(b, j->workers, j->worker_count * sizeof(*j->workers));
    for (size_t i = 0; i < sj->lease_count; i++) {
        const struct mf_lease *l = &sj->lease[i];
        w->marks[w->mark_count++] = (struct mf_store_lease_mark){l->id, l->epoch, l->last_seq};
    }
    merge_unapplied_marks(j, w->marks, w->mark_count);
    if (b->failed) {
        ck_free(w);
        return NULL;
    }
    checkpoint_note(j->co, "snapshot %s %llu %llu\n", j->id, (unsigned long long)w->row.serial,
                    (unsigned long long)total);
    return w;
}

static void ck_write(struct ck_work *w)
{
    struct record_part parts[2] = {{w->head.data, w->head.len},
                                   {w->films, w->film_doubles * sizeof(double)}};
    double t0 = mf_clock_now();
    w->rc = record_write_atomic(w->path, parts, 2);
    w->write_seconds = mf_clock_now() - t0;
}

static void ck_work(uv_work_t *u)
{
    ck_write(u->data);
}

static struct job *find_job(struct mf_coord *co, const char *id)
{
    for (size_t i = 0; i < co->job_count; i++)
        if (strcmp(co->jobs[i]->id, id) == 0)
            return co->jobs[i];
    return NULL;
}

/* The film file is complete on disk: the store says so, with its marks. */
static void ck_record(struct ck_work *w, struct job *j)
{
    if (w->rc < 0) {
        mf_log_warn("coordinator: job %s: cannot write checkpoint %llu: %s", w->id,
                    (unsigned long long)w->row.serial, mf_strerror(w->rc));
        return;
    }
    if (j == NULL || j->state != JOB_RUNNING) {
        unlink(w->path); /* it ended meanwhile: its checkpoint is of no use */
        return;
    }
    double t0 = mf_clock_now();
    int rc = mf_store_checkpoint_put(&w->co->store, w->id, &w->row, w->marks, w->mark_count);
    mf_log(MF_LOG_DEBUG,
           "coordinator: job %s: checkpoint %llu of %.1f MiB: copy %.1f ms of loop CPU, "
           "write %.1f ms on the thread pool, record %.1f ms",
           w->id, (unsigned long long)w->row.serial,
           (double)(w->head.len + w->film_doubles * sizeof(double)) / (1u << 20),
           1e3 * w->snapshot_seconds, 1e3 * w->write_seconds, 1e3 * (mf_clock_now() - t0));
    if (rc == 0)
        checkpoint_note(w->co, "checkpoint %s %llu %llu\n", w->id,
                        (unsigned long long)w->row.serial, (unsigned long long)w->row.mutations);
}

static void ck_done(uv_work_t *u, int status)
{
    struct ck_work *w = u->data;
    struct job *j = find_job(w->co, w->id);
    if (status < 0)
        w->rc = status;
    if (j)
        j->ck_busy = 0;
    ck_record(w, j);
    if (j && j->state == JOB_RUNNING && j->ck_films == NULL) {
        j->ck_films = w->films;
        w->films = NULL;
    }
    ck_free(w);
}

void checkpoint_start(struct job *j)
{
    struct mf_coord *co = j->co;
    if (j->state != JOB_RUNNING || j->ck_busy || j->stopping)
        return;
    double t0 = thread_cpu();
    struct ck_work *w = snapshot(j, mf_clock_now());
    if (w == NULL) {
        mf_log_warn("coordinator: job %s: out of memory for a checkpoint", j->id);
        return;
    }
    w->snapshot_seconds = thread_cpu() - t0;
    w->work.data = w;
    if (uv_queue_work(&co->loop, &w->work, ck_work, ck_done) < 0) {
        ck_free(w);
        return;
    }
    j->ck_busy = 1;
}

/* A checkpoint copies the films: once none of the job's merges is on the
 * thread pool (merge.c), now or when the last one is done. */
void checkpoint_tick(struct mf_coord *co, double now)
{
    double every = co->opt.checkpoint_interval;
    if (!(every > 0))
        return;
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state != JOB_RUNNING || j->ck_busy || j->stopping)
            continue;
        if (j->ck_next == 0)
            j->ck_next = now + every;
        if (now < j->ck_next)
            continue;
        j->ck_next = now + every;
        if (merge_quiet(j, MERGE_WANT_CHECKPOINT))
            checkpoint_start(j);
    }
}

/* Shutting down (SIGTERM): the loop has drained; each running job's
 * checkpoint is written here and marked clean (nothing after it is lost). */
void checkpoint_all_now(struct mf_coord *co)
{
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state != JOB_RUNNING)
            continue;
        struct ck_work *w = snapshot(j, mf_clock_now());
        if (w == NULL)
            continue;
        w->row.clean = 1;
        ck_write(w);
        ck_record(w, j);
        mf_log_info("coordinator: job %s: checkpoint %llu at shutdown (%llu mutations)", j->id,
                    (unsigned long long)w->row.serial, (unsigned long long)w->row.mutations);
        ck_free(w);
    }
}

void checkpoint_job_ended(struct job *j)
{
    free(j->ck_films);
    j->ck_films = NULL;
    char path[4300];
    film_path(j, path, sizeof(path));
    unlink(path);
    mf_store_checkpoint_delete(&j->co->store, j->id);
}

/* Reads films.ckpt into the job's freshly initialized schedule. */
static int load_films(struct job *j, const struct mf_store_checkpoint *row, char *why, size_t n)
{
    char path[4300];
    film_path(j, path, sizeof(path));
    struct mf_sched_job *sj = &j->sj;
    struct record_in r = {fopen(path, "rb"), 0};
    if (r.f == NULL) {
        snprintf(why, n, "its checkpoint %llu is recorded but films.ckpt is missing",
                 (unsigned long long)row->serial);
        return MF_EIO;
    }
    record_expect(&r, FILM_MAGIC);
    uint64_t serial = record_get_u64(&r);
    if (serial < row->serial)
        r.failed = 1;
    int dims[3];
    record_get(&r, dims, sizeof(dims));
    if (dims[0] != sj->groups || dims[1] != sj->width || dims[2] != sj->height)
        r.failed = 1;
    double times[2];
    record_get(&r, times, sizeof(times));
    record_expect(&r, sizeof(struct mf_lease));
    uint64_t leases = record_get_u64(&r);
    uint64_t first_id = record_get_u64(&r);
    if (r.failed || leases < 1 || leases > mf_sched_id_span(sj->chains) ||
        mf_array_reserve((void **)&sj->lease, &sj->lease_cap, leases, sizeof(*sj->lease)) < 0)
        r.failed = 1;
    else
        sj->lease_count = leases;
    sj->first_id = first_id;
    record_get(&r, sj->lease, sj->lease_count * sizeof(*sj->lease));
    /* Slices inside their group's chains, numbered in order. */
    for (size_t i = 0; !r.failed && i < sj->lease_count; i++) {
        const struct mf_lease *l = &sj->lease[i];
        int g = l->group, chains = g >= 0 && g < sj->groups
                                       ? sj->chains / sj->groups + (g < sj->chains % sj->groups)
                                       : 0;
        if (l->id != first_id + i || chains == 0 || l->first < 0 || l->count < 1 ||
            l->count > chains - l->first)
            r.failed = 1;
    }
    record_expect(&r, sizeof(sj->counts));
    record_get(&r, &sj->counts, sizeof(sj->counts));
    record_get(&r, sj->mutations, (size_t)sj->groups * sizeof(uint64_t));
    for (int g = 0; g < sj->groups; g++)
        sj->film[g].nonfinite = record_get_u64(&r);
    record_expect(&r, sizeof(struct job_worker));
    uint64_t workers = record_get_u64(&r);
    if (!r.failed && workers > 0 && workers < 100000 &&
        mf_array_reserve((void **)&j->workers, &j->worker_cap, workers, sizeof(*j->workers)) == 0) {
        record_get(&r, j->workers, workers * sizeof(*j->workers));
        j->worker_count = workers;
        /* Worker ids start again at a restart: the credits before it keep
         * their names and match no new worker. */
        for (size_t i = 0; i < j->worker_count; i++)
            j->workers[i].worker_id = -1 - (int)i;
    } else if (workers > 0) {
        r.failed = 1;
    }
    size_t pixels3 = (size_t)sj->width * (size_t)sj->height * 3;
    for (int g = 0; g < sj->groups; g++)
        record_get(&r, sj->film[g].rgb, pixels3 * sizeof(double));
    fclose(r.f);
    if (r.failed) {
        snprintf(why, n, "films.ckpt is truncated or does not match the job");
        return MF_EINVAL;
    }
    double now = mf_clock_now();
    j->t_start = now - times[0];
    j->t_running = now - times[1];
    j->ck_serial = serial;
    j->ck_prev_mutations = finish_mutations(j);
    j->ck_prev_elapsed = times[0];
    return 0;
}

/* A running job's chains continue: films from the checkpoint (or none
 * yet), leases free under epochs above any issued before. */
static int resume_running(struct job *j, char *why, size_t n)
{
    struct mf_coord *co = j->co;
    struct mf_store_checkpoint row;
    int have = mf_store_checkpoint_get(&co->store, j->id, &row);
    int rc = record_prep_load(j, why, n);
    if (rc < 0)
        return rc;
    int slices = have > 0 ? 1 : mf_sched_slices(j->prep.groups, j->prep.chains, 0);
    rc = mf_sched_job_init(&j->sj, j->prep.groups, j->prep.chains, j->prep.width, j->prep.height,
                           slices, co->next_lease_id);
    if (rc == 0)
        rc = seedpool_job_buffers(j);
    if (rc < 0) {
        snprintf(why, n, "out of memory for the chain groups' films");
        return rc;
    }
    if (have > 0 && (rc = load_films(j, &row, why, n)) < 0)
        return rc;
    if (have <= 0)
        j->t_start = j->t_running = mf_clock_now();
    uint64_t span_end = j->sj.first_id + mf_sched_id_span(j->prep.chains);
    if (span_end > co->next_lease_id)
        co->next_lease_id = span_end;
    int restarts;
    double lost;
    mf_store_restarts_get(&co->store, j->id, &restarts, &lost);
    restarts++;
    /* What was merged after the checkpoint is gone: at its rate, at
     * most one interval of it (none after a clean shutdown). */
    double since = have > 0 ? fmax(0.0, wall_now() - row.wall) : 0.0;
    double lost_now =
        have > 0 && !row.clean ? row.rate * fmin(since, co->opt.checkpoint_interval) : 0.0;
    lost += lost_now;
    if (mf_store_restarts_put(&co->store, j->id, restarts, lost) < 0) {
        snprintf(why, n, "cannot record the restart in the job store");
        return MF_EIO;
    }
    j->restarts = restarts;
    j->lost_mutations = lost;
    uint64_t floor = (uint64_t)restarts << 32;
    for (size_t i = 0; i < j->sj.lease_count; i++) {
        struct mf_lease *l = &j->sj.lease[i];
        l->worker = -1;
        l->returning = 0;
        l->fresh = 0;
        l->last_seq = 0;
        l->refusals = 0;
        if (l->epoch < floor)
            l->epoch = floor;
    }
    j->state = JOB_RUNNING;
    snprintf(j->message, sizeof(j->message), "rendering (resumed after a restart)");
    checkpoint_note(co, "restore %s %llu %llu\n", j->id,
                    (unsigned long long)(have > 0 ? row.serial : 0),
                    (unsigned long long)finish_mutations(j));
    mf_log_info("coordinator: job %s resumed from checkpoint %llu: %llu mutations kept, about "
                "%.3g lost; restart %d",
                j->id, (unsigned long long)(have > 0 ? row.serial : 0),
                (unsigned long long)finish_mutations(j), lost_now, restarts);
    return 0;
}

static void resume_fail(struct job *j, const char *why)
{
    mf_log_warn("coordinator: job %s cannot resume: %s", j->id, why);
    j->state = JOB_FAILED;
    snprintf(j->message, sizeof(j->message), "interrupted by a coordinator restart: %.400s", why);
    j->t_end = 1.0;
    j->finished_wall = coord_wall_clock();
    coord_store_job(j);
}

/* Undoes a resume that failed half way: the job's pool runs again. */
static void unresume(struct job *j)
{
    mf_engine_prep_close(&j->prep);
    handback_free(j);
    mf_sched_job_close(&j->sj);
    free(j->image);
    free(j->se);
    free(j->group_mean);
    free(j->res.group_rel_rms);
    j->image = j->se = NULL;
    j->group_mean = j->group_region_z = j->group_region_mean = j->res.group_rel_rms = NULL;
    free(j->workers);
    j->workers = NULL;
    j->worker_count = j->worker_cap = 0;
    if (j->conv_ready)
        mf_conv_close(&j->conv);
    j->conv_ready = 0;
    free(j->tile_rhat);
    free(j->tile_flag);
    j->tile_rhat = NULL;
    j->tile_flag = NULL;
    checkpoint_job_ended(j); /* of the pool that is thrown away */
}

void checkpoint_resume_all(struct mf_coord *co)
{
    /* Running jobs with a film checkpoint first: they bring their lease
     * ids; the others take ids after them. */
    for (int pass = 0; pass < 2; pass++)
        for (size_t i = 0; i < co->job_count; i++) {
            struct job *j = co->jobs[i];
            struct mf_store_checkpoint row;
            if (j->resume != COORD_RESUME_RUN ||
                (mf_store_checkpoint_get(&co->store, j->id, &row) > 0) != (pass == 0))
                continue;
            char why[500] = "";
            if (record_job_load(j, why, sizeof(why)) < 0) {
                resume_fail(j, why);
                j->resume = COORD_RESUME_NONE;
                continue;
            }
            j->resume = COORD_RESUME_NONE;
            if (resume_running(j, why, sizeof(why)) < 0) {
                mf_log_warn("coordinator: job %s: %s; its seed pool runs again", j->id, why);
                unresume(j);
                j->resume = COORD_RESUME_QUEUE;
            }
        }
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->resume != COORD_RESUME_QUEUE)
            continue;
        j->resume = COORD_RESUME_NONE;
        char why[500] = "";
        if (j->file_count == 0 && record_job_load(j, why, sizeof(why)) < 0) {
            resume_fail(j, why);
            continue;
        }
        intake_reload(j);
    }
}
