/* The HTTP layer's snapshot of the coordinator, built on the loop's
 * thread (http.h): the jobs list, each job's JSON and image, the workers
 * and the metrics. The costly parts of a job (its image, its per-group
 * regions and its per-tile R-hat and ESS) are redone only when its
 * statistics changed, and at most as often as keeps them under ~3 % of
 * the loop's time (the same rule as finish.c's statistics). */
#include "coord_int.h"
#include "http.h"

#include <jansson.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/clock.h"
#include "image/png.h"
#include "stats/convergence.h"
#include "stats/rhat.h"

/* The regions each group's estimate is given over: a coarse grid, so that
 * groups that disagree somewhere show it (the whole image's mean is b* in
 * every group by construction). */
#define REGIONS_X JOB_REGIONS_X
#define REGIONS_Y JOB_REGIONS_Y
#define TRACE_POINTS 400
#define UNKNOWN ((double)NAN)

struct http_blob *http_blob_new(const void *data, size_t len)
{
    struct http_blob *b = malloc(sizeof(*b) + len + 1);
    if (b == NULL)
        return NULL;
    atomic_init(&b->refs, 1);
    b->len = len;
    if (len)
        memcpy(b->data, data, len);
    b->data[len] = '\0';
    return b;
}

struct http_blob *http_blob_take(char *text)
{
    if (text == NULL)
        return NULL;
    struct http_blob *b = http_blob_new(text, strlen(text));
    free(text);
    return b;
}

struct http_blob *http_blob_ref(struct http_blob *b)
{
    if (b)
        atomic_fetch_add(&b->refs, 1);
    return b;
}

void http_blob_unref(struct http_blob *b)
{
    if (b && atomic_fetch_sub(&b->refs, 1) == 1)
        free(b);
}

void http_snapshot_clear(struct http_snapshot *s)
{
    http_blob_unref(s->jobs);
    http_blob_unref(s->workers);
    http_blob_unref(s->metrics);
    for (size_t i = 0; i < s->job_count; i++) {
        http_blob_unref(s->job[i].json);
        http_blob_unref(s->job[i].png);
    }
    free(s->job);
    memset(s, 0, sizeof(*s));
}

static void cache_entry_clear(struct http_cache *c)
{
    http_blob_unref(c->png);
    json_decref(c->regions);
    json_decref(c->tiles);
}

void http_cache_clear(struct mf_http *h)
{
    for (size_t i = 0; i < h->cache_count; i++)
        cache_entry_clear(&h->cache[i]);
    free(h->cache);
    h->cache = NULL;
    h->cache_count = h->cache_cap = 0;
}

static struct http_cache *cache_find(struct mf_http *h, const char *id)
{
    for (size_t i = 0; i < h->cache_count; i++)
        if (strcmp(h->cache[i].id, id) == 0)
            return &h->cache[i];
    if (mf_array_reserve((void **)&h->cache, &h->cache_cap, h->cache_count + 1, sizeof(*h->cache)) <
        0)
        return NULL;
    struct http_cache *c = &h->cache[h->cache_count++];
    memset(c, 0, sizeof(*c));
    snprintf(c->id, sizeof(c->id), "%s", id);
    c->state = -1;
    return c;
}

/* JSON has no NaN or infinity: those are written as null. */
static json_t *num(double v)
{
    return isfinite(v) ? json_real(v) : json_null();
}

/* Each group's estimate of the mean luminance of each region (the chains'
 * part of the image: P b* S / N over the region's pixels), the merge's,
 * the between-group standard error of the merge, and each group's
 * deviation from the merge in units of one group's spread. */
static json_t *regions_json(const struct job *j)
{
    int G = j->sj.groups;
    enum { R = REGIONS_X * REGIONS_Y };
    /* The last statistics' figures (finish.c): the films are not read
     * here, they may be being merged into on the thread pool. */
    if (G < 2 || G > 256 || !j->regions_valid || j->group_region_mean == NULL)
        return json_null();
    const double *gm = j->group_region_mean, *mean = j->region_mean, *sd = j->region_sd;
    json_t *out = json_pack("{s:i, s:i}", "nx", REGIONS_X, "ny", REGIONS_Y);
    json_t *merged = json_array(), *se = json_array(), *groups = json_array();
    for (int r = 0; r < R; r++) {
        int n = 0;
        for (int g = 0; g < G; g++)
            n += isfinite(gm[(size_t)g * R + r]);
        json_array_append_new(merged, num(mean[r]));
        json_array_append_new(se, num(sd[r] / sqrt((double)(n > 0 ? n : 1))));
    }
    for (int g = 0; g < G; g++) {
        json_t *m = json_array(), *z = json_array();
        for (int r = 0; r < R; r++) {
            double v = gm[(size_t)g * R + r];
            json_array_append_new(m, num(v));
            json_array_append_new(z, num(sd[r] > 0 ? (v - mean[r]) / sd[r] : UNKNOWN));
        }
        json_array_append_new(groups, json_pack("{s:i, s:I, s:o, s:o}", "group", g, "mutations",
                                                (json_int_t)j->sj.mutations[g], "mean", m, "z", z));
    }
    json_object_set_new(out, "merged", merged);
    json_object_set_new(out, "se", se);
    json_object_set_new(out, "groups", groups);
    return out;
}

/* R-hat and bulk and tail ESS of every tile, and which are flagged, from
 * the last statistics (the diagnosis is theirs, on the thread pool). */
static json_t *tiles_json(const struct job *j)
{
    const struct mf_conv *c = &j->conv;
    const struct mf_rhat *r = j->tile_rhat;
    const unsigned char *flag = j->tile_flag;
    if (!j->conv_ready || r == NULL || flag == NULL)
        return json_null();
    json_t *rhat = json_array(), *bulk = json_array(), *tail = json_array(), *fl = json_array();
    for (int t = 0; t < c->tiles; t++) {
        json_array_append_new(rhat, num(r[t].rhat));
        json_array_append_new(bulk, num(r[t].ess_bulk));
        json_array_append_new(tail, num(r[t].ess_tail));
        if (flag[t])
            json_array_append_new(fl, json_integer(t));
    }
    int batches = j->res.conv.batches; /* the diagnosis's, not conv's now */
    return json_pack("{s:i, s:i, s:i, s:i, s:f, s:o, s:o, s:o, s:o}", "tile", c->tile, "tiles_x",
                     c->tiles_x, "tiles_y", c->tiles_y, "batches", batches, "draws",
                     (double)c->groups * batches, "rhat", rhat, "ess_bulk", bulk, "ess_tail", tail,
                     "flagged", fl);
}

/* The image shown: the merged chains plus the direct pass while running,
 * the final image once ended. */
static struct http_blob *job_png(const struct job *j)
{
    size_t n = 3 * (size_t)j->prep.width * j->prep.height;
    const float *src = j->res.image;
    float *mix = NULL;
    if (src == NULL && j->state == JOB_RUNNING && j->image) {
        mix = malloc(n * sizeof(float));
        if (mix == NULL)
            return NULL;
        for (size_t i = 0; i < n; i++)
            mix[i] = j->image[i] + (j->prep.direct ? j->prep.direct[i] : 0.0f);
        src = mix;
    }
    void *png = NULL;
    size_t len = 0;
    struct http_blob *b = NULL;
    if (src && mf_png_encode_preview(j->prep.width, j->prep.height, src, 0.0f, &png, &len) == 0)
        b = http_blob_new(png, len);
    free(png);
    free(mix);
    return b;
}

/* Redoes the job's costly parts when its statistics moved on. */
static void refresh_parts(struct http_cache *c, const struct job *j, double now)
{
    if (c->trace_count == j->res.trace_count && c->state == (int)j->state)
        return;
    if (j->state == JOB_RUNNING && now < c->next_parts)
        return;
    double t0 = mf_clock_now();
    http_blob_unref(c->png);
    c->png = job_png(j);
    if (j->state == JOB_RUNNING || c->regions == NULL) {
        json_decref(c->regions);
        json_decref(c->tiles);
        c->regions = j->state == JOB_RUNNING ? regions_json(j) : json_null();
        c->tiles = j->state == JOB_RUNNING ? tiles_json(j) : json_null();
    }
    c->trace_count = j->res.trace_count;
    c->state = (int)j->state;
    c->next_parts = now + fmax(1.0, 30.0 * (mf_clock_now() - t0));
}

static double job_seconds(const struct job *j)
{
    return j->t_start > 0 ? (j->t_end > 0 ? j->t_end : mf_clock_now()) - j->t_start : 0.0;
}

/* Seconds to the end: the time budget's rest, or the progress so far
 * extrapolated; -1 when unknown. */
static double job_time_left(const struct job *j, double progress)
{
    if (j->state >= JOB_DONE)
        return 0.0;
    if (j->state != JOB_RUNNING || !(progress > 0.01))
        return -1.0;
    double t = job_seconds(j), left = t * (1.0 - progress) / progress;
    if (j->opt.time_budget > 0)
        left = fmin(left, fmax(0.0, j->opt.time_budget - t));
    return left;
}

static json_t *job_summary(const struct job *j)
{
    double p = query_progress(j);
    uint64_t mut = j->state == JOB_RUNNING ? finish_mutations(j) : j->res.mutations;
    return json_pack("{s:s, s:s, s:s, s:s, s:f, s:f, s:o, s:o, s:o, s:I, s:i, s:i, s:s}", "id",
                     j->id, "name", j->name, "state", mf_wire_job_state_name(j->state), "message",
                     j->message, "progress", p, "seconds", job_seconds(j), "time_left",
                     num(job_time_left(j, p)), "est_relmse", num(j->res.est_relmse), "rel_error",
                     num(j->res.rel_error), "mutations", (json_int_t)mut, "width", j->prep.width,
                     "height", j->prep.height, "algo", mf_wire_kind_name(j->opt.kind));
}

static json_t *trace_json(const struct mf_engine_result *r)
{
    json_t *a = json_array();
    size_t step =
        r->trace_count > TRACE_POINTS ? (r->trace_count + TRACE_POINTS - 1) / TRACE_POINTS : 1;
    for (size_t i = 0; i < r->trace_count; i++) {
        if (i % step != 0 && i + 1 != r->trace_count)
            continue;
        const struct mf_engine_trace *t = &r->trace[i];
        json_array_append_new(
            a,
            json_pack("[f, I, o, o, o, o]", t->seconds, (json_int_t)t->mutations,
                      num(t->est_relmse), t->max_rhat >= 0 ? num(t->max_rhat) : json_null(),
                      num(t->b_rel_se), t->true_relmse >= 0 ? num(t->true_relmse) : json_null()));
    }
    return a;
}

static double ratio(uint64_t a, uint64_t b)
{
    return b ? (double)a / (double)b : UNKNOWN;
}

static json_t *job_workers(const struct job *j)
{
    json_t *a = json_array();
    for (size_t i = 0; i < j->worker_count; i++) {
        const struct job_worker *w = &j->workers[i];
        struct peer *p = server_find_worker(j->co, w->worker_id);
        int leases = 0;
        for (size_t k = 0; k < j->sj.lease_count; k++)
            leases += j->sj.lease[k].worker == w->worker_id && !j->sj.lease[k].retired;
        json_array_append_new(a, json_pack("{s:s, s:I, s:f, s:i, s:b}", "name", w->name,
                                           "mutations", (json_int_t)w->mutations,
                                           "mutations_per_second", p ? p->rate : 0.0, "leases",
                                           leases, "connected", p != NULL));
    }
    return a;
}

static json_t *job_detail(const struct job *j, const struct http_cache *c)
{
    json_t *o = job_summary(j);
    const struct mf_sched_counts *k = &j->sj.counts;
    int pooled = j->prep.pool.b > 0;
    const struct mf_pool *pool = pooled ? &j->prep.pool : &j->res.pool_stats;
    json_object_set_new(o, "time_budget", json_real(j->opt.time_budget));
    json_object_set_new(o, "target_rel_error", json_real(j->opt.target_rel_error));
    json_object_set_new(o, "b", num(pool->b));
    json_object_set_new(o, "b_se", num(pool->se));
    json_object_set_new(o, "pool",
                        json_pack("{s:o, s:o, s:I}", "ess", num(pool->ess), "max_share",
                                  num(pool->max_share), "samples", (json_int_t)pool->total));
    json_object_set_new(o, "max_rhat", j->res.conv_valid ? num(j->res.conv.max_rhat) : json_null());
    json_object_set_new(o, "flagged_tiles",
                        json_integer(j->res.conv_valid ? j->res.conv.flagged : 0));
    json_object_set_new(o, "acceptance",
                        json_pack("{s:o, s:o}", "small",
                                  num(ratio(k->small_accepted, k->small_proposed)), "large",
                                  num(ratio(k->large_accepted, k->large_proposed))));
    json_object_set_new(o, "leases",
                        json_pack("{s:I, s:I, s:I, s:I}", "issued", (json_int_t)k->issued,
                                  "reissued", (json_int_t)k->reissued, "moved",
                                  (json_int_t)k->moved, "split", (json_int_t)k->split));
    json_object_set_new(o, "deltas",
                        json_pack("{s:I, s:I, s:I, s:I}", "applied", (json_int_t)k->applied,
                                  "duplicate", (json_int_t)k->duplicates, "stale",
                                  (json_int_t)k->stale, "malformed", (json_int_t)k->malformed));
    double rate = 0;
    if (j->state == JOB_RUNNING && j->t_running > 0)
        rate = (double)finish_mutations(j) / fmax(1e-9, mf_clock_now() - j->t_running);
    else if (j->res.chain_seconds > 0)
        rate = (double)j->res.mutations / j->res.chain_seconds;
    json_object_set_new(o, "mutations_per_second", json_real(rate));
    json_t *groups = json_array();
    int G = j->state == JOB_RUNNING ? j->sj.groups : 0;
    for (int g = 0; g < G; g++)
        json_array_append_new(
            groups,
            json_pack("{s:i, s:I, s:o}", "group", g, "mutations", (json_int_t)j->sj.mutations[g],
                      "rel_rms", num(j->res.group_rel_rms ? j->res.group_rel_rms[g] : UNKNOWN)));
    json_object_set_new(o, "groups", groups);
    json_object_set_new(o, "regions", c && c->regions ? json_incref(c->regions) : json_null());
    json_object_set_new(o, "tiles", c && c->tiles ? json_incref(c->tiles) : json_null());
    json_object_set_new(o, "trace", trace_json(&j->res));
    json_object_set_new(o, "workers", job_workers(j));
    return o;
}

static json_t *workers_json(const struct mf_coord *co)
{
    json_t *a = json_array();
    double now = mf_clock_now();
    for (const struct peer *w = co->peers; w; w = w->next) {
        if (w->role != METROFARM__V1__ROLE__ROLE_WORKER || w->state != PEER_READY)
            continue;
        json_array_append_new(a, json_pack("{s:s, s:s, s:i, s:i, s:f, s:f, s:s}", "name", w->name,
                                           "address", w->conn->peer, "cores", (int)w->cores,
                                           "leases", w->leases > 0 ? w->leases : 0,
                                           "mutations_per_second", w->rate, "connected_seconds",
                                           now - w->connected_at, "build", w->build));
    }
    return json_pack("{s:o}", "workers", a);
}

static struct http_blob *dump(json_t *o)
{
    struct http_blob *b = http_blob_take(json_dumps(o, JSON_COMPACT));
    json_decref(o);
    return b;
}

/* One job's view: its JSON and image. */
static int build_job(struct mf_http *h, const struct job *j, struct http_job_view *v, double now)
{
    struct http_cache *c = cache_find(h, j->id);
    if (c) {
        c->seen = 1;
        refresh_parts(c, j, now);
    }
    snprintf(v->id, sizeof(v->id), "%s", j->id);
    v->ended = j->state >= JOB_DONE;
    v->json = dump(job_detail(j, c));
    v->png = c ? http_blob_ref(c->png) : NULL;
    if (v->png == NULL && (j->state == JOB_DONE || j->state == JOB_CANCELLED))
        coord_result_path(j, "png", v->png_path, sizeof(v->png_path));
    return v->json ? 0 : -1;
}

/* Entries of jobs that are gone (retention) leave the cache. */
static void cache_prune(struct mf_http *h)
{
    size_t kept = 0;
    for (size_t i = 0; i < h->cache_count; i++) {
        if (h->cache[i].seen) {
            h->cache[i].seen = 0;
            h->cache[kept++] = h->cache[i];
        } else {
            cache_entry_clear(&h->cache[i]);
        }
    }
    h->cache_count = kept;
}

int http_snapshot_build(struct mf_http *h, struct http_snapshot *out)
{
    struct mf_coord *co = h->co;
    double now = mf_clock_now();
    memset(out, 0, sizeof(*out));
    out->job = calloc(co->job_count + 1, sizeof(*out->job));
    json_t *list = json_array();
    if (out->job == NULL || list == NULL) {
        json_decref(list);
        free(out->job);
        out->job = NULL;
        return -1;
    }
    for (size_t i = 0; i < co->job_count; i++) {
        json_array_append_new(list, job_summary(co->jobs[i]));
        if (build_job(h, co->jobs[i], &out->job[out->job_count], now) == 0)
            out->job_count++;
    }
    cache_prune(h);
    out->jobs = dump(json_pack("{s:o}", "jobs", list));
    out->workers = dump(workers_json(co));
    out->metrics = http_blob_take(http_metrics_text(co));
    return out->jobs && out->workers && out->metrics ? 0 : -1;
}
