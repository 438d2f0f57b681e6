/* What clients ask of jobs and workers: status (one job or all), a watch
 * (one per connection), cancel, fetch of results, and the worker list
 * with the refusal counters. */
#include "coord_int.h"

#include <math.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>

#include "admission.h"
#include "base/array.h"
#include "base/clock.h"
#include "engine/report.h"

struct job *query_find_job(struct mf_coord *co, const char *id)
{
    for (size_t i = 0; i < co->job_count; i++)
        if (strcmp(co->jobs[i]->id, id) == 0)
            return co->jobs[i];
    return NULL;
}

double query_progress(const struct job *j)
{
    if (j->state >= JOB_DONE)
        return 1.0;
    if (j->state != JOB_RUNNING)
        return 0.0;
    double p = 0.0, t = mf_clock_now() - j->t_start;
    const struct mf_engine_options *o = &j->opt;
    if (o->time_budget > 0)
        p = fmax(p, t / o->time_budget);
    if (o->mutations_per_pixel > 0)
        p = fmax(p, (double)finish_mutations(j) /
                        (o->mutations_per_pixel * (double)j->prep.width * j->prep.height));
    if (o->target_rel_error > 0 && j->res.rel_error > 0)
        p = fmax(p, fmin(1.0, pow(o->target_rel_error / j->res.rel_error, 2.0)));
    return fmin(p, 1.0);
}

static void fill_status(struct job *j, Metrofarm__V1__JobStatus *s,
                        Metrofarm__V1__GroupEstimate *ge, Metrofarm__V1__GroupEstimate **gp,
                        Metrofarm__V1__WorkerRate *wr, Metrofarm__V1__WorkerRate **wp)
{
    metrofarm__v1__job_status__init(s);
    s->job = j->id;
    s->name = j->name;
    s->state = (char *)mf_wire_job_state_name(j->state);
    s->message = j->message;
    s->seconds = j->t_start > 0 ? (j->t_end > 0 ? j->t_end : mf_clock_now()) - j->t_start : 0.0;
    s->time_budget = j->opt.time_budget;
    s->target_rel_error = j->opt.target_rel_error;
    s->progress = query_progress(j);
    s->width = (uint32_t)j->prep.width;
    s->height = (uint32_t)j->prep.height;
    s->b = j->prep.pool.b > 0 ? j->prep.pool.b : j->res.pool_stats.b;
    s->b_se = j->prep.pool.b > 0 ? j->prep.pool.se : j->res.pool_stats.se;
    s->est_relmse = j->res.est_relmse;
    s->rel_error = j->res.rel_error;
    s->max_rhat = j->res.conv_valid ? j->res.conv.max_rhat : -1.0;
    const char *note = mf_report_estimate_note(&j->res);
    s->estimate_note = note ? (char *)note : "";
    s->flags = j->flags;
    int final = j->state == JOB_DONE && j->res.mutations > 0 && isfinite(j->res.est_relmse_se);
    s->est_relmse_se = final ? j->res.est_relmse_se : -1.0;
    s->leases_reissued = j->sj.counts.reissued;
    s->stale_deltas = j->sj.counts.stale;
    s->stop = j->state >= JOB_DONE && j->state != JOB_FAILED
                  ? (char *)mf_wire_stop_name(j->res.stop)
                  : "";
    if (j->state == JOB_RUNNING) {
        s->mutations = finish_mutations(j);
        double dt = mf_clock_now() - j->t_running;
        s->mutations_per_second = dt > 0 ? (double)s->mutations / dt : 0.0;
        int n = j->sj.groups > 256 ? 256 : j->sj.groups;
        for (int g = 0; g < n; g++) {
            metrofarm__v1__group_estimate__init(&ge[g]);
            ge[g].group = (uint32_t)g;
            ge[g].mutations = j->sj.mutations[g];
            ge[g].mean = j->group_mean ? j->group_mean[g] : 0.0;
            ge[g].rel_rms = j->res.group_rel_rms ? j->res.group_rel_rms[g] : 0.0;
            if (j->group_region_z) {
                ge[g].n_region_z = JOB_REGIONS_X * JOB_REGIONS_Y;
                ge[g].region_z = j->group_region_z + (size_t)g * ge[g].n_region_z;
            }
            gp[g] = &ge[g];
        }
        s->n_groups = (size_t)n;
        s->region_nx = JOB_REGIONS_X;
        s->region_ny = JOB_REGIONS_Y;
        s->groups = gp;
    } else {
        s->mutations = j->res.mutations;
        s->mutations_per_second =
            j->res.chain_seconds > 0 ? (double)j->res.mutations / j->res.chain_seconds : 0.0;
    }
    size_t nw = j->worker_count > 64 ? 64 : j->worker_count;
    for (size_t i = 0; i < nw; i++) {
        metrofarm__v1__worker_rate__init(&wr[i]);
        wr[i].name = j->workers[i].name;
        struct peer *p = server_find_worker(j->co, j->workers[i].worker_id);
        wr[i].mutations_per_second = p ? p->rate : 0.0;
        int leases = 0;
        for (size_t k = 0; k < j->sj.lease_count; k++)
            leases += j->sj.lease[k].worker == j->workers[i].worker_id;
        wr[i].leases = (uint32_t)leases;
        wp[i] = &wr[i];
    }
    s->n_workers = nw;
    s->workers = wp;
}

void query_send_status(struct peer *p, struct job *only, uint64_t request)
{
    struct mf_coord *co = p->co;
    size_t n = only ? 1 : co->job_count;
    Metrofarm__V1__JobStatus *st = calloc(n + 1, sizeof(*st));
    Metrofarm__V1__JobStatus **sp = calloc(n + 1, sizeof(*sp));
    Metrofarm__V1__GroupEstimate *ge = calloc(256 * (n + 1), sizeof(*ge));
    Metrofarm__V1__GroupEstimate **gp = calloc(256 * (n + 1), sizeof(*gp));
    Metrofarm__V1__WorkerRate *wr = calloc(64 * (n + 1), sizeof(*wr));
    Metrofarm__V1__WorkerRate **wp = calloc(64 * (n + 1), sizeof(*wp));
    if (st && sp && ge && gp && wr && wp) {
        for (size_t i = 0; i < n; i++) {
            fill_status(only ? only : co->jobs[i], &st[i], ge + 256 * i, gp + 256 * i, wr + 64 * i,
                        wp + 64 * i);
            sp[i] = &st[i];
        }
        Metrofarm__V1__JobStatusList list = METROFARM__V1__JOB_STATUS_LIST__INIT;
        list.request = request;
        list.n_jobs = n;
        list.jobs = sp;
        mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
        env.body_case = WIRE(JOB_STATUS);
        env.job_status = &list;
        server_send(p, &env);
    }
    free(st);
    free(sp);
    free(ge);
    free(gp);
    free(wr);
    free(wp);
}

void query_on_job_query(struct peer *p, const Metrofarm__V1__JobQuery *q)
{
    if (q->job && q->job[0]) {
        struct job *j = query_find_job(p->co, q->job);
        if (j == NULL)
            server_request_error(p, q->request, "no job '%s'", q->job);
        else
            query_send_status(p, j, q->request);
    } else {
        query_send_status(p, NULL, q->request);
    }
}

void query_unwatch(struct peer *p)
{
    struct mf_coord *co = p->co;
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        for (size_t k = 0; k < j->watcher_count; k++)
            if (j->watchers[k] == p)
                j->watchers[k--] = j->watchers[--j->watcher_count];
    }
}

void query_on_watch(struct peer *p, const Metrofarm__V1__Watch *w)
{
    struct job *j = w->job ? query_find_job(p->co, w->job) : NULL;
    if (j == NULL) {
        server_request_error(p, w->request, "no job '%s'", w->job ? w->job : "");
        return;
    }
    query_send_status(p, j, w->request);
    /* One watch per connection: a new Watch replaces the last one. */
    query_unwatch(p);
    if (j->state >= JOB_DONE)
        return;
    if (mf_array_reserve((void **)&j->watchers, &j->watcher_cap, j->watcher_count + 1,
                         sizeof(*j->watchers)) == 0)
        j->watchers[j->watcher_count++] = p;
}

void query_on_cancel(struct peer *p, const Metrofarm__V1__Cancel *c)
{
    struct job *j = c->job ? query_find_job(p->co, c->job) : NULL;
    if (j == NULL) {
        server_request_error(p, c->request, "no job '%s'", c->job ? c->job : "");
        return;
    }
    query_cancel_job(j);
    Metrofarm__V1__Cancelled ok = METROFARM__V1__CANCELLED__INIT;
    ok.request = c->request;
    ok.job = j->id;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(CANCELLED);
    env.cancelled = &ok;
    server_send(p, &env);
}

void query_cancel_job(struct job *j)
{
    if (j->state == JOB_QUEUED) {
        j->state = JOB_CANCELLED;
        j->t_end = mf_clock_now();
        snprintf(j->message, sizeof(j->message), "cancelled before it started");
        coord_store_job(j);
        finish_tell_watchers(j);
    } else if (j->state == JOB_POOL) {
        /* The pool's threads check the flag every 1024 samples. */
        j->cancel_requested = 1;
        atomic_store(&j->cancel_pool, 1);
    } else if (j->state == JOB_RUNNING) {
        finish_stop(j, MF_STOP_TIME, JOB_CANCELLED);
    }
}

void query_on_fetch(struct peer *p, const Metrofarm__V1__Fetch *f)
{
    struct job *j = f->job ? query_find_job(p->co, f->job) : NULL;
    if (j == NULL) {
        server_request_error(p, f->request, "no job '%s'", f->job ? f->job : "");
        return;
    }
    const char *what = f->what && f->what[0] ? f->what : "exr";
    if (strcmp(what, "exr") != 0 && strcmp(what, "png") != 0 && strcmp(what, "report") != 0) {
        server_request_error(p, f->request, "fetch what '%s': exr, png or report", what);
        return;
    }
    if (j->state != JOB_DONE && j->state != JOB_CANCELLED) {
        server_request_error(p, f->request, "job %s is %s: results are written when it stops",
                             j->id, mf_wire_job_state_name(j->state));
        return;
    }
    char path[4200];
    coord_result_path(j, what, path, sizeof(path));
    int rc = server_send_file(p, path, f->request);
    if (rc == UV_EBUSY)
        server_request_error(p, f->request, "%d fetches are already being sent on this connection",
                             MF_ADMISSION_MAX_SENDS);
    else if (rc < 0)
        server_request_error(p, f->request, "cannot read the %s of job %s", what, j->id);
}

void query_on_workers(struct peer *p, const Metrofarm__V1__WorkersQuery *q)
{
    struct mf_coord *co = p->co;
    size_t n = 0;
    for (struct peer *w = co->peers; w; w = w->next)
        n += w->role == METROFARM__V1__ROLE__ROLE_WORKER && w->state == PEER_READY;
    Metrofarm__V1__WorkerInfo *wi = calloc(n + 1, sizeof(*wi));
    Metrofarm__V1__WorkerInfo **wp = calloc(n + 1, sizeof(*wp));
    if (wi && wp) {
        size_t i = 0;
        double now = mf_clock_now();
        for (struct peer *w = co->peers; w; w = w->next) {
            if (w->role != METROFARM__V1__ROLE__ROLE_WORKER || w->state != PEER_READY)
                continue;
            metrofarm__v1__worker_info__init(&wi[i]);
            wi[i].name = w->name;
            wi[i].address = w->conn->peer;
            wi[i].cores = w->cores;
            wi[i].leases = (uint32_t)(w->leases > 0 ? w->leases : 0);
            wi[i].mutations_per_second = w->rate;
            wi[i].connected_seconds = now - w->connected_at;
            wi[i].build = w->build;
            wp[i] = &wi[i];
            i++;
        }
        Metrofarm__V1__WorkerList list = METROFARM__V1__WORKER_LIST__INIT;
        list.request = q->request;
        list.n_workers = n;
        list.workers = wp;
        list.bad_frames = co->bad_frames;
        list.auth_failures = co->auth_failures;
        list.refused_connections = co->refused_connections;
        list.bad_requests = co->bad_requests;
        mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
        env.body_case = WIRE(WORKER_LIST);
        env.worker_list = &list;
        server_send(p, &env);
    }
    free(wi);
    free(wp);
}
