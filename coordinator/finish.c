/* A running job's statistics about once a second, the stop rule
 * (engine/stop.c, the same as a local render's), the wait for the last
 * deltas, and the end of a job: the final image, its results on disk, or
 * its failure. */
#include "coord_int.h"

#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/clock.h"
#include "base/error.h"
#include "base/log.h"
#include "engine/look.h"
#include "engine/report.h"
#include "engine/stop.h"
#include "image/exr.h"
#include "image/png.h"

uint64_t finish_mutations(const struct job *j)
{
    uint64_t n = 0;
    for (int g = 0; g < j->sj.groups; g++)
        n += j->sj.mutations[g];
    return n;
}

static void group_films(const struct job *j, const double **films)
{
    for (int g = 0; g < j->sj.groups; g++)
        films[g] = j->sj.film[g].rgb;
}

/* The stop rule fired: every holder is asked for the mutations it made
 * since its last delta; the job ends when all have answered (or after a
 * bounded wait), so no rendered work is thrown away. */
static void job_begin_stop(struct job *j, enum mf_engine_stop stop)
{
    j->stopping = 1;
    j->stop_reason = stop;
    j->stop_deadline = mf_clock_now() + fmax(3.0, 3.0 * j->co->opt.heartbeat);
    snprintf(j->message, sizeof(j->message), "collecting the last deltas");
    j->sj.frozen = 1;
    for (size_t k = 0; k < j->sj.lease_count; k++) {
        struct mf_lease *l = &j->sj.lease[k];
        struct peer *w = l->worker >= 0 ? server_find_worker(j->co, l->worker) : NULL;
        if (w)
            lease_send_end(w, l, "job finished", 1);
        else if (l->worker >= 0)
            mf_sched_revoke(&j->sj, l);
    }
    if (lease_held(j) == 0)
        finish_stop(j, stop, JOB_DONE);
}

/* A round of statistics, measured on the thread pool while the job's
 * merges are held (merge_hold_begin), so that the films stand still; the
 * figures are written to this work's own buffers and taken over on the
 * loop (stats_done), where the loop's readers (status, the dashboard)
 * find them. */
struct stats_work {
    uv_work_t work;
    struct job *job;
    const double *films[256];
    uint64_t mutations[256];
    uint64_t total; /* their sum */
    float *image;   /* the loop's previous image, swapped in when done */
    struct mf_stop_error e;
    /* R-hat's batch and the diagnosis, on the pool: at a megapixel and
     * 64 batches the diagnosis of 4096 tiles takes about 0.2 s, which
     * held the loop every round before. */
    struct mf_conv_summary conv;
    int conv_valid;
    struct mf_rhat *tile_rhat;
    unsigned char *tile_flag;
    double *rms, *means, *gm; /* groups, groups, groups x regions */
    double region_mean[JOB_REGIONS_X * JOB_REGIONS_Y], region_sd[JOB_REGIONS_X * JOB_REGIONS_Y];
    int sums;
    double started, seconds;
};

static void stats_free(struct stats_work *w)
{
    if (w == NULL)
        return;
    free(w->image);
    free(w->rms);
    free(w->tile_rhat);
    free(w->tile_flag);
    free(w);
}

/* On the thread pool: reads the films and the job's setup, which nothing
 * changes meanwhile; writes only w, j->sums, j->conv and
 * j->last_batch_mutations (which only the statistics use, one at a time;
 * the loop's readers take the diagnosis from w once it is done). */
static void on_stats_work(uv_work_t *u)
{
    struct stats_work *w = u->data;
    struct job *j = w->job;
    int G = j->sj.groups;
    double t0 = mf_clock_now();
    double scale = (double)j->prep.width * (double)j->prep.height * j->prep.pool.b;
    if (w->sums) {
        mf_conv_sums_update(&j->sums, w->films);
        mf_conv_group_agreement_sums(&j->sums, w->mutations, scale, w->rms);
        mf_conv_group_means_sums(&j->sums, w->mutations, scale, w->means);
        mf_conv_region_means_sums(&j->sums, w->mutations, scale, w->gm, w->region_mean,
                                  w->region_sd);
    }
    mf_stop_measure(w->films, w->mutations, G, &j->prep, w->image, NULL, coord_pool_threads(j->co),
                    &w->e);
    if (w->sums && w->total > j->last_batch_mutations) {
        mf_conv_add_batch_sums(&j->conv, &j->sums, w->mutations);
        j->last_batch_mutations = w->total;
    }
    w->conv_valid = mf_conv_diagnose_all(&j->conv, &w->conv, w->tile_rhat, w->tile_flag) == 0;
    w->seconds = mf_clock_now() - t0;
}

/* j->group_region_z: each group's region means against the merge's, in
 * units of the groups' spread (as mf_conv_region_means). */
static void take_regions(struct job *j, const struct stats_work *w)
{
    enum { R = JOB_REGIONS_X * JOB_REGIONS_Y };
    int G = j->sj.groups;
    double *z = j->group_region_z;
    if (z == NULL || !w->sums)
        return;
    memcpy(j->region_mean, w->region_mean, sizeof(j->region_mean));
    memcpy(j->region_sd, w->region_sd, sizeof(j->region_sd));
    if (j->group_region_mean)
        memcpy(j->group_region_mean, w->gm, (size_t)G * R * sizeof(double));
    for (int g = 0; g < G; g++)
        for (int r = 0; r < R; r++) {
            double v = w->gm[(size_t)g * R + r], sd = w->region_sd[r];
            z[(size_t)g * R + r] = sd > 0.0 ? (v - w->region_mean[r]) / sd : (double)NAN;
        }
    j->regions_valid = 1;
}

/* Back on the loop: the diagnosis and the figures taken over, the trace
 * and the stop rule. */
static void stats_apply(struct job *j, struct stats_work *w)
{
    size_t pixels = (size_t)j->prep.width * (size_t)j->prep.height;
    int G = j->sj.groups;
    uint64_t total = w->total;
    struct mf_engine_result *r = &j->res;
    r->conv_valid = w->conv_valid;
    if (w->conv_valid) {
        r->conv = w->conv;
        struct mf_rhat *tr = j->tile_rhat;
        unsigned char *tf = j->tile_flag;
        j->tile_rhat = w->tile_rhat;
        j->tile_flag = w->tile_flag;
        w->tile_rhat = tr;
        w->tile_flag = tf;
    }
    mf_report_flag_sentence(r, j->flags, sizeof(j->flags));
    float *image = j->image;
    j->image = w->image;
    w->image = image;
    r->est_relmse = w->e.est_relmse;
    r->est_top_share = w->e.est_top_share;
    r->rel_error = w->e.rel_error;
    if (w->sums) {
        memcpy(r->group_rel_rms, w->rms, (size_t)G * sizeof(double));
        memcpy(j->group_mean, w->means, (size_t)G * sizeof(double));
        take_regions(j, w);
    }
    double t = mf_clock_now() - j->t_start;
    struct mf_engine_trace tr = {
        t,    total, r->est_relmse, r->conv_valid ? r->conv.max_rhat : -1, w->e.b_rel_se,
        -1.0, -1.0,  -1.0};
    if (mf_array_reserve((void **)&r->trace, &r->trace_cap, r->trace_count + 1,
                         sizeof(*r->trace)) == 0)
        r->trace[r->trace_count++] = tr;
    struct mf_stop_state st = {t, total, pixels, r->conv_valid, r->rel_error, r->conv.max_rhat};
    enum mf_engine_stop why;
    if (mf_stop_check(&j->opt, &st, &why))
        job_begin_stop(j, why);
    else
        for (size_t i = 0; i < j->watcher_count; i++)
            query_send_status(j->watchers[i], j, 0);
}

static void on_stats_done(uv_work_t *u, int status)
{
    struct stats_work *w = u->data;
    struct job *j = w->job;
    j->stats_busy = 0;
    /* Never more than ~3 % of the pool's time (the in-process engine's
     * rule as well): big films with many groups get their statistics less
     * often. */
    j->next_stats = w->started + mf_stop_stats_period(w->seconds, j->co->opt.stats_interval) - 0.05;
    if (status == 0)
        j->res.stats_seconds += w->seconds;
    if (status == 0 && j->state == JOB_RUNNING && !j->stopping)
        stats_apply(j, w);
    stats_free(w);
    merge_hold_end(j);
}

/* The statistics read the group films: no merge of j is on the pool, and
 * none goes there until they are done. Each film is read twice: once for
 * its luminance sums per tile and per region (R-hat's batches, the
 * groups' agreement, means and regions all come from those), once by
 * mf_stop_measure for the image and its error. */
void finish_stats_now(struct job *j)
{
    if (j->state != JOB_RUNNING || j->stopping || j->stats_busy)
        return;
    int G = j->sj.groups;
    size_t pixels = (size_t)j->prep.width * (size_t)j->prep.height;
    enum { R = JOB_REGIONS_X * JOB_REGIONS_Y };
    struct stats_work *w = calloc(1, sizeof(*w));
    if (w == NULL || G > 256)
        goto fail;
    w->work.data = w;
    w->job = j;
    w->started = mf_clock_now();
    group_films(j, w->films);
    memcpy(w->mutations, j->sj.mutations, (size_t)G * sizeof(uint64_t));
    w->total = finish_mutations(j);
    w->image = malloc(3 * pixels * sizeof(float));
    w->rms = calloc((size_t)G * (2 + R), sizeof(double));
    if (w->image == NULL || w->rms == NULL)
        goto fail;
    w->means = w->rms + G;
    w->gm = w->means + G;
    w->tile_rhat = malloc((size_t)j->conv.tiles * sizeof(*w->tile_rhat));
    w->tile_flag = malloc((size_t)j->conv.tiles);
    if (w->tile_rhat == NULL || w->tile_flag == NULL)
        goto fail;
    w->sums = j->sums.tile_sum != NULL ||
              mf_conv_sums_init(&j->sums, G, j->prep.width, j->prep.height, j->opt.tile,
                                JOB_REGIONS_X, JOB_REGIONS_Y) == 0;
    if (uv_queue_work(&j->co->loop, &w->work, on_stats_work, on_stats_done) < 0)
        goto fail;
    j->stats_busy = 1;
    merge_hold_begin(j);
    return;
fail:
    stats_free(w);
    mf_log_warn("coordinator: job %s: out of memory for its statistics", j->id);
}

static void update_rates(struct mf_coord *co, double dt)
{
    for (struct peer *p = co->peers; p; p = p->next) {
        if (p->role != METROFARM__V1__ROLE__ROLE_WORKER)
            continue;
        double r = (double)p->window_mutations / dt;
        p->rate = p->rate > 0 ? 0.5 * p->rate + 0.5 * r : r;
        p->window_mutations = 0;
    }
}

static uint64_t live_leases(const struct mf_sched_job *sj)
{
    uint64_t n = 0;
    for (size_t k = 0; k < sj->lease_count; k++)
        n += !sj->lease[k].retired;
    return n;
}

/* The report, on the loop (it reads the job's counters and workers); the
 * image files were written on the thread pool before it. */
static int write_report(struct job *j)
{
    struct mf_engine_result *r = &j->res;
    char rep[4200];
    coord_result_path(j, "report", rep, sizeof(rep));
    struct mf_report_worker *ws = calloc(j->worker_count + 1, sizeof(*ws));
    double chain_s = r->chain_seconds > 0 ? r->chain_seconds : 1e-9;
    for (size_t i = 0; ws && i < j->worker_count; i++)
        ws[i] = (struct mf_report_worker){j->workers[i].name, j->workers[i].mutations,
                                          (double)j->workers[i].mutations / chain_s};
    const struct mf_sched_counts *c = &j->sj.counts;
    struct mf_report_farm farm = {.job = j->id,
                                  .worker_count = (int)j->worker_count,
                                  .workers = ws,
                                  .leases_issued = c->issued,
                                  .leases_reissued = c->reissued,
                                  .leases_moved = c->moved,
                                  .leases_split = c->split,
                                  .leases = live_leases(&j->sj),
                                  .max_reissue_delay = c->max_reissue_delay,
                                  .deltas_applied = c->applied,
                                  .stale_deltas = c->stale,
                                  .duplicate_deltas = c->duplicates,
                                  .unknown_deltas = c->unknown,
                                  .malformed_deltas = c->malformed,
                                  .deltas_in_memory = j->deltas_in_memory,
                                  .restarts = j->restarts,
                                  .lost_mutations = j->lost_mutations,
                                  .chains_handed_back = c->chains_handed_back,
                                  .handbacks_refused = c->handbacks_refused,
                                  .chains_continued = c->chains_continued,
                                  .chains_from_pool = c->chains_from_pool};
    int rc = mf_report_write(rep, j->scene_rel, &j->opt, r, &farm);
    free(ws);
    return rc;
}

/* Every watcher gets the job's final status, and stops watching it. */
void finish_tell_watchers(struct job *j)
{
    for (size_t i = 0; i < j->watcher_count; i++)
        query_send_status(j->watchers[i], j, 0);
    j->watcher_count = 0;
}

/* A job has ended (its state and message set): its row is written, its
 * watchers told, and its films go (status and fetch need only the
 * counts); its workers and its films' room go to the other jobs. */
static void job_ended(struct job *j)
{
    coord_job_drop_scene(j);
    free(j->prep.look_mean);
    free(j->prep.look_var);
    j->prep.look_mean = j->prep.look_var = NULL;
    coord_store_job(j);
    checkpoint_job_ended(j);
    finish_tell_watchers(j);
    struct mf_sched_counts keep = j->sj.counts;
    handback_free(j);
    mf_conv_sums_close(&j->sums);
    mf_sched_job_close(&j->sj);
    j->sj.counts = keep;
    mf_pool_close(&j->prep.pool);
    lease_schedule(j->co);
    intake_start_jobs(j->co);
}

/* A running job fails: no results are written. */
void finish_fail(struct job *j, const char *fmt, ...)
{
    if (j->ending) /* every lease has ended and the results are being written */
        return;
    lease_end_all(j, "job failed");
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(j->message, sizeof(j->message), fmt, ap);
    va_end(ap);
    j->state = JOB_FAILED;
    j->t_end = mf_clock_now();
    mf_log_warn("coordinator: job %s failed: %s", j->id, j->message);
    j->end_failed = 1;
    /* Its films are freed at the end: after its merges. */
    if (merge_drained(j)) {
        j->res.mutations = finish_mutations(j);
        job_ended(j);
    }
}

static void end_job(struct job *j, enum mf_engine_stop stop, enum mf_wire_job_state final);

static void direct_only(struct job *j, size_t pixels)
{
    struct mf_engine_result *r = &j->res;
    double mean = 0;
    for (size_t i = 0; j->prep.direct && i < pixels; i++) {
        const float *d = j->prep.direct + 3 * i;
        mean += 0.2126 * (double)d[0] + 0.7152 * (double)d[1] + 0.0722 * (double)d[2];
    }
    struct mf_stop_error e;
    mf_stop_measure(NULL, NULL, 0, &j->prep, NULL, NULL, 1, &e);
    r->est_relmse = e.est_relmse;
    r->est_relmse_se = e.est_relmse_se; /* NAN: the report writes null */
    r->est_top_share = e.est_top_share;
    r->rel_error = e.rel_error;
    r->conv_valid = 0;
    r->direct_share = 1.0;
    r->image_mean = mean / (double)pixels;
    r->image_mean_se = j->prep.direct_mean_se;
    r->mutations = 0;
}

/* Ends a job: leases back, final image (chains + separate pass), files.
 * With merges on the pool or queued, the leases go back now (nothing
 * more is admitted) and the rest runs once the merges are done. */
void finish_stop(struct job *j, enum mf_engine_stop stop, enum mf_wire_job_state final)
{
    if (j->ending) /* the results are being written: they stand */
        return;
    if (j->looking) {
        /* The job ends when the look is done; a cancel meanwhile still
         * ends it as cancelled. */
        if (final == JOB_CANCELLED) {
            j->end_stop = stop;
            j->end_final = final;
        }
        return;
    }
    lease_end_all(j, "job finished");
    if (j->end_failed)
        return;
    j->end_stop = stop;
    j->end_final = final;
    if (!merge_drained(j))
        return;
    end_job(j, stop, final);
}

void finish_end_now(struct job *j)
{
    if (j->end_failed) {
        j->res.mutations = finish_mutations(j);
        job_ended(j);
    } else if (j->state == JOB_RUNNING) {
        end_job(j, j->end_stop, j->end_final);
    }
}

/* The second look (engine/look.h) on the thread pool, after the last
 * deltas and before the final measure: the merges are held, so the films
 * stand still; it writes only w and j->prep's look arrays, which nothing
 * on the loop reads until end_job. */
struct look_work {
    uv_work_t work;
    struct job *job;
    const double *films[256];
    uint64_t mutations[256];
    double budget;
    struct mf_look_result look;
    int rc;
};

static void on_look_work(uv_work_t *u)
{
    struct look_work *w = u->data;
    struct job *j = w->job;
    w->rc = mf_look_take(w->films, w->mutations, j->sj.groups, j->scene, j->bvh, &j->opt, &j->setup,
                         coord_pool_threads(j->co), w->budget, &j->prep, &w->look);
}

static void on_look_done(uv_work_t *u, int status)
{
    struct look_work *w = u->data;
    struct job *j = w->job;
    j->looking = 0;
    if (status < 0 || w->rc < 0) /* mf_look_take left no look in prep */
        mf_log_warn("coordinator: job %s: the second look failed (%s); the error estimate "
                    "keeps its window denominators",
                    j->id, status < 0 ? uv_strerror(status) : mf_strerror(w->rc));
    else
        mf_look_report(&w->look, &j->res);
    free(w);
    /* A cancel or a failure meanwhile waited for this (merge_drained):
     * the hold's end runs it; else the job ends now, once drained. */
    merge_hold_end(j);
    if (j->state == JOB_RUNNING && !j->end_failed && merge_drained(j))
        end_job(j, j->end_stop, j->end_final);
}

/* Starts the second look when the job has chains' light and its scene;
 * 1 when started (end_job runs again when it is done), 0 when the job
 * ends without one. */
static int look_start(struct job *j, enum mf_engine_stop stop, enum mf_wire_job_state final)
{
    int G = j->sj.groups;
    if (j->looked || j->scene == NULL || j->bvh == NULL || G == 0 || G > 256 ||
        final == JOB_CANCELLED || stop == MF_STOP_NO_LIGHT || finish_mutations(j) == 0)
        return 0;
    j->looked = 1;
    struct look_work *w = calloc(1, sizeof(*w));
    if (w == NULL)
        return 0;
    w->work.data = w;
    w->job = j;
    group_films(j, w->films);
    memcpy(w->mutations, j->sj.mutations, (size_t)G * sizeof(uint64_t));
    double chains = j->t_running > 0 ? mf_clock_now() - j->t_running : 0.0;
    w->budget = MF_LOOK_SHARE * chains;
    if (uv_queue_work(&j->co->loop, &w->work, on_look_work, on_look_done) < 0) {
        free(w);
        return 0;
    }
    j->end_stop = stop;
    j->end_final = final;
    /* No lease goes out again (all have ended) and the loop's statistics
     * and stop rule leave the job alone until the look is done. */
    j->looking = 1;
    j->stopping = 1;
    j->sj.frozen = 1;
    snprintf(j->message, sizeof(j->message), "a second look at the error's largest pixels");
    merge_hold_begin(j);
    return 1;
}

/* The final measure and the image files on the thread pool: at a
 * megapixel the measure (its jackknife over the groups) and the EXR's
 * compression take seconds, which held the loop (every other job's
 * deltas and heartbeats) before. The merges are held and every lease
 * has ended, so the films, the diagnosis's series and j->prep stand
 * still; the work writes only its own result buffers, which the loop
 * takes over when it is done (until then its readers see the last
 * statistics' image). */
struct final_work {
    uv_work_t work;
    struct job *job;
    const double *films[256];
    uint64_t mutations[256];
    int chains;   /* the chains' light is measured; else the image is the direct pass */
    int no_chain; /* because none ran before the budget ended */
    struct mf_engine_result r;
    struct mf_conv_summary conv;
    int conv_valid;
    int rc;
    char exr[4200], png[4200];
};

static void final_free(struct final_work *w)
{
    free(w->r.image);
    free(w->r.stderr_rgb);
    free(w->r.group_rel_rms);
    free(w);
}

static void on_final_work(uv_work_t *u)
{
    struct final_work *w = u->data;
    struct job *j = w->job;
    struct mf_engine_result *r = &w->r;
    size_t pixels = (size_t)r->width * (size_t)r->height;
    if (w->chains) {
        mf_engine_chain_image(r, w->films, w->mutations, j->sj.groups, j->opt.tile, &j->prep);
        w->conv_valid = mf_conv_diagnose(&j->conv, &w->conv) == 0;
    }
    if (j->prep.direct)
        for (size_t i = 0; i < 3 * pixels; i++)
            r->image[i] += j->prep.direct[i];
    struct mf_exr_layer layers[2] = {{"", r->image}, {"stderr", r->stderr_rgb}};
    w->rc = mf_exr_write(w->exr, r->width, r->height, layers, 2);
    if (w->rc == 0)
        w->rc = mf_png_write_preview(w->png, r->width, r->height, r->image, 0.0f);
}

/* Moves what the final measure found into the job's result. */
static void take_final(struct job *j, struct final_work *w)
{
    struct mf_engine_result *r = &j->res, *f = &w->r;
    free(r->image);
    free(r->stderr_rgb);
    free(r->group_rel_rms);
    r->image = f->image;
    r->stderr_rgb = f->stderr_rgb;
    r->group_rel_rms = f->group_rel_rms;
    f->image = f->stderr_rgb = NULL;
    f->group_rel_rms = NULL;
    if (!w->chains)
        return;
    r->est_relmse = f->est_relmse;
    r->est_relmse_se = f->est_relmse_se;
    r->est_top_share = f->est_top_share;
    r->rel_error = f->rel_error;
    r->direct_share = f->direct_share;
    r->image_mean = f->image_mean;
    r->image_mean_se = f->image_mean_se;
    r->conv_valid = w->conv_valid;
    r->conv = w->conv;
    mf_report_flag_sentence(r, j->flags, sizeof(j->flags));
    const struct mf_sched_counts *c = &j->sj.counts;
    r->mutations = finish_mutations(j);
    r->small_proposed = c->small_proposed;
    r->small_accepted = c->small_accepted;
    r->large_proposed = c->large_proposed;
    r->large_accepted = c->large_accepted;
    r->nonfinite = c->nonfinite;
    r->replay_mismatches = j->prep.replay_mismatches + c->replay_mismatches;
    r->reseeded_chains = j->prep.reseeded_chains;
}

static void on_final_done(uv_work_t *u, int status)
{
    struct final_work *w = u->data;
    struct job *j = w->job;
    j->ending = 0;
    int rc = status < 0 ? MF_EIO : w->rc, no_chain = w->no_chain;
    take_final(j, w);
    final_free(w);
    if (rc == 0)
        rc = write_report(j);
    enum mf_engine_stop stop = j->end_stop;
    enum mf_wire_job_state final = j->end_final;
    j->state = rc == 0 ? final : JOB_FAILED;
    struct mf_engine_result *r = &j->res;
    if (rc == 0)
        snprintf(j->message, sizeof(j->message), "%s%s%s",
                 final == JOB_CANCELLED ? "cancelled; " : "", mf_wire_stop_message(stop),
                 no_chain ? " before any chain ran: the image is the direct pass only" : "");
    else
        snprintf(j->message, sizeof(j->message), "cannot write the results: %s", mf_strerror(rc));
    mf_log_info("coordinator: job %s %s: %s (%.4g mutations, est. rel. error %.3g, %llu leases "
                "re-issued, %llu stale deltas)",
                j->id, mf_wire_job_state_name(j->state), j->message, (double)r->mutations,
                r->rel_error, (unsigned long long)j->sj.counts.reissued,
                (unsigned long long)j->sj.counts.stale);
    merge_hold_end(j); /* the job no longer runs: nothing waits on the hold */
    job_ended(j);
}

/* The job fails without results: why says what stood in the way. */
static void end_unwritten(struct job *j, const char *why)
{
    j->state = JOB_FAILED;
    snprintf(j->message, sizeof(j->message), "cannot write the results: %s", why);
    mf_log_warn("coordinator: job %s failed: %s", j->id, j->message);
    job_ended(j);
}

static void end_job(struct job *j, enum mf_engine_stop stop, enum mf_wire_job_state final)
{
    if (j->ending || look_start(j, stop, final))
        return;
    j->t_end = mf_clock_now();
    struct mf_engine_result *r = &j->res;
    size_t pixels = (size_t)j->prep.width * (size_t)j->prep.height;
    r->width = j->prep.width;
    r->height = j->prep.height;
    r->stop = stop;
    r->chains = j->prep.chains;
    r->groups = j->prep.groups;
    r->seconds = j->t_end - j->t_start;
    r->direct_seconds = j->prep.direct_seconds;
    r->direct_samples = j->prep.direct_samples;
    r->direct_refined = j->prep.direct_refined;
    r->direct_var_unknown = j->prep.direct_var == NULL;
    r->plan = j->prep.plan;
    r->caustic_on = j->prep.caustic_on;
    r->caustic = j->prep.caustic;
    r->chain_seconds = j->t_running > 0 ? j->t_end - j->t_running - r->look_seconds : 0.0;
    int rc = mf_engine_result_set_pool(r, &j->prep.pool);
    struct final_work *w = rc == 0 ? calloc(1, sizeof(*w)) : NULL;
    if (w) {
        w->work.data = w;
        w->job = j;
        w->r.width = r->width;
        w->r.height = r->height;
        w->r.groups = r->groups;
        w->r.image = calloc(3 * pixels, sizeof(float));
        w->r.stderr_rgb = calloc(3 * pixels, sizeof(float));
        w->r.group_rel_rms = calloc((size_t)r->groups + 1, sizeof(double));
        coord_result_path(j, "exr", w->exr, sizeof(w->exr));
        coord_result_path(j, "png", w->png, sizeof(w->png));
    }
    if (w == NULL || w->r.image == NULL || w->r.stderr_rgb == NULL || w->r.group_rel_rms == NULL) {
        if (w)
            final_free(w);
        end_unwritten(j, mf_strerror(MF_ENOMEM));
        return;
    }
    /* No chain ran (the budget ran out while workers were still loading):
     * the image is the direct pass alone, and the chains' error is not
     * measured (-1), rather than 0/0 in every statistic. */
    int no_chain = j->sj.groups > 0 && stop != MF_STOP_NO_LIGHT && finish_mutations(j) == 0;
    int passes = j->prep.caustic_on || j->prep.pool.tail_depth > 0; /* light of their own */
    if (no_chain || (stop == MF_STOP_NO_LIGHT && passes))
        direct_only(j, pixels);
    w->no_chain = no_chain;
    w->chains = j->sj.groups > 0 && stop != MF_STOP_NO_LIGHT && !no_chain;
    if (w->chains) {
        group_films(j, w->films);
        memcpy(w->mutations, j->sj.mutations, (size_t)j->sj.groups * sizeof(uint64_t));
    }
    j->end_stop = stop;
    j->end_final = final;
    if (uv_queue_work(&j->co->loop, &w->work, on_final_work, on_final_done) < 0) {
        final_free(w);
        end_unwritten(j, "the thread pool refused the work");
        return;
    }
    j->ending = 1;
    j->stopping = 1;
    j->sj.frozen = 1;
    snprintf(j->message, sizeof(j->message), "the final measure and the result files");
    merge_hold_begin(j);
}

/* A job whose end waits for its merges gets no more statistics. */
static int merge_busy_ending(const struct job *j)
{
    return (j->merge.wants & MERGE_WANT_END) != 0;
}

/* From every tick (100 ms): for each running job the end of its stop or
 * a budget reached; once per stats_interval (stats_due) also the
 * workers' rates and the jobs' statistics. Before, budgets were checked
 * at the statistics' cadence, so a job could run a second past its time
 * budget. */
void finish_tick(struct mf_coord *co, double now, int stats_due)
{
    if (stats_due) {
        update_rates(co, now - co->last_stats);
        co->last_stats = now;
    }
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state != JOB_RUNNING)
            continue;
        /* The budgets alone (no new estimate) are checked every time,
         * whatever the statistics' cadence (large films update those less
         * often). */
        struct mf_stop_state budgets = {.seconds = now - j->t_start,
                                        .mutations = finish_mutations(j),
                                        .pixels = (size_t)j->prep.width * (size_t)j->prep.height};
        enum mf_engine_stop why;
        if (j->stopping) {
            if (lease_held(j) == 0 || now > j->stop_deadline)
                finish_stop(j, j->stop_reason, JOB_DONE);
        } else if (mf_stop_check(&j->opt, &budgets, &why)) {
            job_begin_stop(j, why);
        } else if (stats_due && now >= j->next_stats && !merge_busy_ending(j)) {
            /* About once a second; once the job's merges on the thread
             * pool are done (the statistics read the films). */
            j->next_stats = now + co->opt.stats_interval - 0.05;
            if (merge_quiet(j, MERGE_WANT_STATS))
                finish_stats_now(j);
        }
    }
}
