/* The coordinator's life cycle: options, binding and the port file, the
 * job rows restored from the store at start, the tick (lease expiry,
 * retention, statistics), and shutdown. Also the job record's own
 * helpers (its row, its result paths, freeing it). */
#include "coord_int.h"
#include "http.h"

#include <fcntl.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

#include "admission.h"
#include "base/array.h"
#include "base/clock.h"
#include "base/error.h"
#include "base/log.h"
#include "base/path.h"
#include "net/tls.h"
#include "render/bvh.h"
#include "render/runner.h"
#include "retention.h"

void mf_coord_options_init(struct mf_coord_options *opt)
{
    memset(opt, 0, sizeof(*opt));
    opt->listen = "127.0.0.1:7878";
    opt->data_dir = "metrofarm-data";
    opt->lease_timeout = 10.0;
    opt->stats_interval = 1.0;
    opt->auth_timeout = 5.0;
    opt->max_unauthenticated = 64;
    opt->frame_limit = MF_FRAME_DEFAULT_LIMIT;
    opt->max_running = 4;
    opt->max_queued = MF_ADMISSION_DEFAULT_QUEUED;
    opt->load_timeout = 300.0;
    opt->max_film_bytes = 8.0 * (1u << 30);
    opt->checkpoint_interval = 5.0;
}

int mf_coord_port(const struct mf_coord *c)
{
    return c->port;
}

double coord_wall_clock(void)
{
    return (double)time(NULL);
}

void coord_store_job(struct job *j)
{
    if (j->t_end > 0 && j->finished_wall == 0)
        j->finished_wall = coord_wall_clock();
    struct mf_store_job row = {j->id,         j->name,          mf_wire_job_state_name(j->state),
                               j->message,    j->scene_rel,     mf_wire_kind_name(j->opt.kind),
                               j->t_submit,   j->finished_wall, j->prep.width,
                               j->prep.height};
    mf_store_put(&j->co->store, &row);
}

void coord_result_path(const struct job *j, const char *what, char *out, size_t n)
{
    const char *file = strcmp(what, "png") == 0      ? "result.png"
                       : strcmp(what, "report") == 0 ? "report.json"
                                                     : "result.exr";
    snprintf(out, n, "%s/%s", j->dir, file);
}

int coord_pool_threads(const struct mf_coord *co)
{
    return co->opt.pool_threads > 0 ? co->opt.pool_threads : mf_runner_cpu_count();
}

void coord_job_drop_scene(struct job *j)
{
    mf_bvh_destroy(j->bvh);
    j->bvh = NULL;
    mf_scene_destroy(j->scene);
    j->scene = NULL;
}

void coord_job_free(struct job *j)
{
    if (j == NULL)
        return;
    for (size_t i = 0; i < j->file_count; i++)
        free(j->file_path[i]);
    free(j->file_path);
    free(j->file_sha);
    free(j->file_size);
    coord_job_drop_scene(j);
    mf_engine_prep_close(&j->prep);
    handback_free(j);
    mf_sched_job_close(&j->sj);
    if (j->conv_ready)
        mf_conv_close(&j->conv);
    free(j->tile_rhat);
    free(j->tile_flag);
    mf_conv_sums_close(&j->sums);
    free(j->image);
    free(j->se);
    free(j->group_mean);
    free(j->ck_films);
    mf_engine_result_close(&j->res);
    free(j->workers);
    free(j->watchers);
    free(j);
}

/* --keep-days: finished jobs (their rows, folders and results) and blobs
 * no unfinished job names go once they are older than that. */
static void retention(struct mf_coord *co)
{
    double keep = co->opt.keep_days * 86400.0, cutoff = coord_wall_clock() - keep;
    if (!(keep > 0))
        return;
    size_t kept = 0, gone = 0;
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state >= JOB_DONE && j->finished_wall > 0 && j->finished_wall < cutoff) {
            mf_path_remove_tree(j->dir);
            mf_store_delete(&co->store, j->id);
            coord_job_free(j);
            gone++;
        } else {
            co->jobs[kept++] = j;
        }
    }
    co->job_count = kept;
    int swept = mf_retention_sweep_blobs(co->blob_dir, cutoff, blobs_in_use, co);
    if (gone || swept)
        mf_log_info("coordinator: retention (%g days): removed %zu jobs and %d blobs",
                    co->opt.keep_days, gone, swept);
}

static void on_tick(uv_timer_t *t)
{
    struct mf_coord *co = t->data;
    lease_expire(co);
    double now = mf_clock_now();
    if (now >= co->next_retention) {
        retention(co);
        /* Hourly, or more often for a retention shorter than a day. */
        co->next_retention = now + fmin(3600.0, fmax(0.5, co->opt.keep_days * 86400.0 / 8));
    }
    finish_tick(co, now, now - co->last_stats >= co->opt.stats_interval);
    checkpoint_tick(co, now);
}

static void on_stop(uv_async_t *a)
{
    struct mf_coord *co = a->data;
    uv_stop(&co->loop);
}

static void restore_job(void *user, const struct mf_store_job *row)
{
    struct mf_coord *co = user;
    struct job *j = calloc(1, sizeof(*j));
    if (j == NULL || mf_array_reserve((void **)&co->jobs, &co->job_cap, co->job_count + 1,
                                      sizeof(*co->jobs)) < 0) {
        free(j);
        return;
    }
    j->co = co;
    snprintf(j->id, sizeof(j->id), "%s", row->id);
    snprintf(j->name, sizeof(j->name), "%s", row->name);
    snprintf(j->scene_rel, sizeof(j->scene_rel), "%s", row->scene);
    snprintf(j->dir, sizeof(j->dir), "%s/jobs/%s", co->data_dir, row->id);
    mf_engine_options_init(&j->opt);
    mf_wire_kind_parse(row->algo, &j->opt.kind); /* anything else stays pssmlt */
    j->prep.width = row->width;
    j->prep.height = row->height;
    j->t_submit = row->created;
    /* A job that had not ended when the coordinator stopped continues
     * (checkpoint_resume_all, once the loop is up): a running one from its
     * last checkpoint, a queued one (or one in its pool) from its queue. */
    enum mf_wire_job_state s = JOB_FAILED;
    int known = mf_wire_job_state_parse(row->state, &s) == 0;
    j->state = known ? s : JOB_FAILED;
    snprintf(j->message, sizeof(j->message), "%s", row->message);
    if (known && s < JOB_DONE) {
        j->resume = s == JOB_RUNNING ? COORD_RESUME_RUN : COORD_RESUME_QUEUE;
        j->state = JOB_QUEUED;
        snprintf(j->message, sizeof(j->message), "resuming after a coordinator restart");
    } else {
        j->t_end = 1.0;
        j->finished_wall = row->finished > 0 ? row->finished : row->created;
    }
    co->jobs[co->job_count++] = j;
}

int mf_coord_create(struct mf_coord **out, const struct mf_coord_options *opt, char *why,
                    size_t why_len)
{
    struct mf_coord *co = calloc(1, sizeof(*co));
    if (co == NULL)
        return MF_ENOMEM;
    co->opt = *opt;
    if (co->opt.heartbeat <= 0)
        co->opt.heartbeat = co->opt.lease_timeout / 4;
    co->next_lease_id = 1;
    co->next_worker_id = 1;
    snprintf(co->data_dir, sizeof(co->data_dir), "%s", opt->data_dir);
    snprintf(co->blob_dir, sizeof(co->blob_dir), "%s/blobs", co->data_dir);
    struct sockaddr_storage addr;
    int rc = mf_net_resolve(opt->listen, &addr, why, why_len);
    if (rc < 0)
        goto fail;
    if (opt->client_token &&
        (rc = mf_auth_read_token(opt->client_token, co->client_token, why, why_len)) < 0)
        goto fail;
    if (opt->worker_token &&
        (rc = mf_auth_read_token(opt->worker_token, co->worker_token, why, why_len)) < 0)
        goto fail;
    if (!mf_net_is_loopback((struct sockaddr *)&addr) && co->client_token[0] == '\0') {
        snprintf(why, why_len,
                 "listening on %s (not loopback) needs a token: pass --token-file FILE",
                 opt->listen);
        rc = MF_EINVAL;
        goto fail;
    }
    if ((co->client_token[0] || co->worker_token[0]) &&
        (rc = mf_tls_ctx_create_server(&co->tls, co->client_token, co->worker_token, why,
                                       why_len)) < 0)
        goto fail;
    if (co->client_token[0] == '\0')
        mf_log_warn("coordinator: no --token-file: any local user can submit, cancel and fetch "
                    "jobs, and join as a worker");
    if (mf_path_mkdirs(co->blob_dir) < 0) {
        snprintf(why, why_len, "cannot create the data folder %s", co->blob_dir);
        rc = MF_EIO;
        goto fail;
    }
    char sub[4200];
    snprintf(sub, sizeof(sub), "%s/jobs.sqlite", co->data_dir);
    if ((rc = mf_store_open(&co->store, sub, why, why_len)) < 0)
        goto fail;
    mf_store_each(&co->store, restore_job, co);
    co->apply_log = -1;
    if (opt->apply_log &&
        (co->apply_log = open(opt->apply_log, O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644)) < 0)
        mf_log_warn("coordinator: cannot open the apply log %s", opt->apply_log);
    uv_loop_init(&co->loop);
    checkpoint_resume_all(co);
    uv_tcp_init(&co->loop, &co->server);
    co->server.data = co;
    rc = uv_tcp_bind(&co->server, (struct sockaddr *)&addr, 0);
    if (rc == 0)
        rc = uv_listen((uv_stream_t *)&co->server, 128, server_on_connection);
    if (rc < 0) {
        snprintf(why, why_len, "cannot listen on %s: %s", opt->listen, uv_strerror(rc));
        uv_close((uv_handle_t *)&co->server, NULL);
        uv_run(&co->loop, UV_RUN_DEFAULT);
        uv_loop_close(&co->loop);
        goto fail;
    }
    struct sockaddr_storage bound;
    int len = sizeof(bound);
    uv_tcp_getsockname(&co->server, (struct sockaddr *)&bound, &len);
    co->port = ntohs(bound.ss_family == AF_INET ? ((struct sockaddr_in *)&bound)->sin_port
                                                : ((struct sockaddr_in6 *)&bound)->sin6_port);
    if (opt->port_file) {
        char tmp[4200];
        snprintf(tmp, sizeof(tmp), "%s.tmp", opt->port_file);
        FILE *f = fopen(tmp, "w");
        if (f == NULL || fprintf(f, "%d\n", co->port) < 0 || fclose(f) != 0 ||
            rename(tmp, opt->port_file) != 0)
            mf_log_warn("coordinator: cannot write the port file %s", opt->port_file);
    }
    uv_timer_init(&co->loop, &co->tick);
    co->tick.data = co;
    uv_timer_start(&co->tick, on_tick, 100, 100);
    uv_async_init(&co->loop, &co->stop_async, on_stop);
    co->stop_async.data = co;
    co->last_stats = mf_clock_now();
    if (opt->http && (rc = http_start(co, why, why_len)) < 0) {
        mf_coord_destroy(co);
        return rc;
    }
    *out = co;
    return 0;
fail:
    mf_tls_ctx_destroy(co->tls);
    mf_store_close(&co->store);
    for (size_t i = 0; i < co->job_count; i++)
        coord_job_free(co->jobs[i]);
    free(co->jobs);
    free(co);
    return rc;
}

int mf_coord_run(struct mf_coord *co)
{
    mf_log_info("coordinator: listening on port %d, data in %s", co->port, co->data_dir);
    return uv_run(&co->loop, UV_RUN_DEFAULT);
}

void mf_coord_stop(struct mf_coord *co)
{
    uv_async_send(&co->stop_async);
}

void mf_coord_destroy(struct mf_coord *co)
{
    if (co == NULL)
        return;
    http_stop(co); /* its threads read nothing of ours once it returns */
    /* Connections first: closing one frees its peer and its timer. */
    for (struct peer *p = co->peers; p; p = p->next)
        mf_conn_close(p->conn, 0, "coordinator shutting down");
    uv_close((uv_handle_t *)&co->server, NULL);
    uv_close((uv_handle_t *)&co->tick, NULL);
    uv_close((uv_handle_t *)&co->stop_async, NULL);
    uv_run(&co->loop, UV_RUN_DEFAULT);
    /* The checkpoints being written have been recorded; the last ones
     * are written now (SIGTERM loses nothing merged). */
    checkpoint_all_now(co);
    uv_loop_close(&co->loop);
    mf_store_close(&co->store);
    if (co->apply_log >= 0)
        close(co->apply_log);
    for (size_t i = 0; i < co->job_count; i++)
        coord_job_free(co->jobs[i]);
    free(co->jobs);
    mf_tls_ctx_destroy(co->tls);
    free(co);
}
