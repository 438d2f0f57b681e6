#include "worker.h"

#include <errno.h>
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "base/array.h"
#include "base/error.h"
#include "base/log.h"
#include "base/path.h"
#include "base/rng.h"
#include "cache.h"
#include "net/auth.h"
#include "net/conn.h"
#include "net/handshake.h"
#include "render/bvh.h"
#include "render/mlt.h"
#include "render/runner.h"
#include "render/scene_file.h"

#define WIRE(name) METROFARM__V1__ENVELOPE__BODY_##name

/* One render thread's scratch space, on its own cache lines (the counters
 * it bumps on every ray must not share a line with another thread's). */
struct scratch_slot {
    _Alignas(64) struct mf_mlt_worker w;
};

/* A job's scene on this worker: loaded once, shared by its leases. */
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

struct wchain {
    _Alignas(64) struct mf_chain c;
    uint64_t key;
    uint64_t pool_index;
    int depth;
    float weight;
    int started;
    uint64_t reported_small_p, reported_small_a, reported_large_p, reported_large_a,
        reported_nonfinite;
};

/* A lease renders while RUNNING. The loop moves it to FLUSHING when the
 * coordinator wants its last delta (the executor sends it, then ENDED) or
 * straight to ENDED when it is revoked or the connection drops (no delta);
 * ENDED leases are reaped between rounds. */
enum lease_state { LEASE_RUNNING, LEASE_FLUSHING, LEASE_ENDED };

struct wlease {
    uint64_t id, epoch;
    struct wjob *job;
    int group;
    uint64_t segment_cap;
    struct wchain *chains;
    size_t chain_count;
    struct mf_film film;
    pthread_mutex_t lock;
    uint64_t sequence;
    uint64_t mutations;         /* since the last delta */
    uint64_t replay_mismatches; /* since the last delta */
    enum lease_state state;     /* changed under lock */
    struct wlease *next;
};

/* A lease waiting for its scene's files, or for its job's scene to load.
 * Heartbeats name it all the while, so a slow fetch or load is not taken
 * for a dead worker (the coordinator bounds how long: --load-timeout). */
struct pending {
    Metrofarm__V1__Lease *lease; /* owned (unpacked) */
    mf_envelope_t *env;
    int loading; /* its files are here; its job is loading off the loop */
    struct pending *next;
};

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

struct fetch {
    uint64_t request;
    uint8_t sha[MF_SHA256_BYTES];
    FILE *f;
    struct mf_sha256_ctx *ctx;
    uint64_t size, got;
    int begun;
    char part[4200];
    struct fetch *next;
};

struct outmsg {
    mf_envelope_t env;
    Metrofarm__V1__FilmDelta d;
    float *rgb;
    struct outmsg *next;
};

struct mf_worker {
    struct mf_worker_options opt;
    char name[128], cache[4096];
    char token[MF_TOKEN_MAX];
    struct sockaddr_storage addr;
    uv_loop_t loop;
    uv_timer_t retry, heartbeat, drain_timer;
    uv_async_t wake, stop_async;
    struct mf_conn *conn;
    struct mf_handshake hs; /* of conn */
    int ready;              /* the handshake is done: the coordinator proved the token */
    int attempts;
    double heartbeat_seconds;
    uint64_t next_request;
    struct fetch *fetches;
    struct pending *pending;
    /* Shared with the executor, under lock. */
    pthread_mutex_t lock;
    pthread_cond_t cond;
    struct wlease *leases;
    struct wjob *jobs;
    struct outmsg *out_head, *out_tail;
    atomic_size_t queued_bytes; /* unsent delta bytes, ours plus the socket's */
    atomic_int draining, executor_done, quit;
    pthread_t executor;
    int executor_started;
    int threads;
    int exit_code;
};

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

void mf_worker_options_init(struct mf_worker_options *opt)
{
    memset(opt, 0, sizeof(*opt));
    opt->coordinator = "127.0.0.1:7878";
    opt->delta_seconds = 1.0;
    opt->queue_cap = 256u << 20;
    opt->frame_limit = MF_FRAME_DEFAULT_LIMIT;
    opt->backoff_max = 10.0;
}

/* ---- the executor ----------------------------------------------------- */

struct round {
    struct mf_worker *w;
    struct wlease **leases;
    size_t lease_count;
    size_t items;
    atomic_size_t next;
    uint64_t per_chain;
    atomic_int error;
};

struct round_arg {
    struct round *r;
    int thread;
};

static void *round_thread(void *arg)
{
    struct round_arg *ra = arg;
    struct round *r = ra->r;
    for (;;) {
        size_t k = atomic_fetch_add(&r->next, 1);
        if (k >= r->items || atomic_load(&r->error))
            break;
        /* Item k: chain k / n of lease k % n, so that consecutive items
         * belong to different leases and threads rarely wait for one
         * lease's film. */
        size_t l = k % r->lease_count, c = k / r->lease_count;
        struct wlease *ls = r->leases[l];
        if (c >= ls->chain_count)
            continue;
        struct wchain *ch = &ls->chains[c];
        struct mf_mlt_worker *mw = &ls->job->scratch[ra->thread].w;
        const struct mf_mlt_setup *s = &ls->job->setup;
        pthread_mutex_lock(&ls->lock);
        int rc = 0;
        if (!ch->started) {
            rc = mf_chain_start(&ch->c, mw, s, ch->key, ch->pool_index, ch->depth, ch->weight);
            if (rc == 1) {
                /* The replay disagrees with the pool (a different build or
                 * CPU): counted, and the chain runs from what it replayed. */
                ls->replay_mismatches++;
                rc = 0;
            }
            ch->started = rc == 0;
        }
        if (rc == 0 && ch->started && ch->c.c_cur > 0.0f) {
            rc = mf_chain_run(&ch->c, mw, s, r->per_chain, &ls->film);
            ls->mutations += r->per_chain;
        }
        pthread_mutex_unlock(&ls->lock);
        if (rc < 0)
            atomic_store(&r->error, rc);
    }
    return NULL;
}

static void free_wjob(struct wjob *j)
{
    if (j->scratch)
        for (int t = 0; t < j->threads; t++)
            mf_mlt_worker_close(&j->scratch[t].w);
    free(j->scratch);
    mf_bvh_destroy(j->bvh);
    mf_scene_destroy(j->scene);
    free(j);
}

static void free_wlease(struct wlease *l)
{
    for (size_t i = 0; i < l->chain_count; i++)
        mf_chain_close(&l->chains[i].c);
    free(l->chains);
    mf_film_close(&l->film);
    pthread_mutex_destroy(&l->lock);
    free(l);
}

/* Takes the lease's film since the last delta as a message for the loop. */
static struct outmsg *make_delta(struct wlease *l, double seconds, int last)
{
    size_t n = (size_t)l->film.width * (size_t)l->film.height * 3;
    struct outmsg *m = calloc(1, sizeof(*m));
    float *rgb = m ? malloc(n * sizeof(float)) : NULL;
    if (rgb == NULL) {
        free(m);
        return NULL;
    }
    mf_film_take(&l->film, rgb);
    metrofarm__v1__film_delta__init(&m->d);
    m->rgb = rgb;
    m->d.lease = l->id;
    m->d.epoch = l->epoch;
    m->d.sequence = ++l->sequence;
    m->d.mutations = l->mutations;
    m->d.rgb.data = (uint8_t *)rgb;
    m->d.rgb.len = n * sizeof(float);
    m->d.render_seconds = seconds;
    m->d.last = last;
    m->d.replay_mismatches = l->replay_mismatches;
    for (size_t i = 0; i < l->chain_count; i++) {
        struct wchain *c = &l->chains[i];
        m->d.small_proposed += c->c.small_proposed - c->reported_small_p;
        m->d.small_accepted += c->c.small_accepted - c->reported_small_a;
        m->d.large_proposed += c->c.large_proposed - c->reported_large_p;
        m->d.large_accepted += c->c.large_accepted - c->reported_large_a;
        m->d.nonfinite += c->c.nonfinite - c->reported_nonfinite;
        c->reported_small_p = c->c.small_proposed;
        c->reported_small_a = c->c.small_accepted;
        c->reported_large_p = c->c.large_proposed;
        c->reported_large_a = c->c.large_accepted;
        c->reported_nonfinite = c->c.nonfinite;
    }
    l->mutations = 0;
    l->replay_mismatches = 0;
    metrofarm__v1__envelope__init(&m->env);
    m->env.body_case = WIRE(FILM_DELTA);
    m->env.film_delta = &m->d;
    return m;
}

static void push_out(struct mf_worker *w, struct outmsg *m)
{
    if (m == NULL)
        return;
    atomic_fetch_add(&w->queued_bytes, m->d.rgb.len);
    if (w->out_tail)
        w->out_tail->next = m;
    else
        w->out_head = m;
    w->out_tail = m;
}

/* Under w->lock: drops ended leases and jobs nobody uses. */
static void reap(struct mf_worker *w)
{
    for (struct wlease **pl = &w->leases; *pl;) {
        struct wlease *l = *pl;
        if (l->state == LEASE_ENDED) {
            *pl = l->next;
            l->job->leases--;
            free_wlease(l);
        } else {
            pl = &l->next;
        }
    }
    for (struct wjob **pj = &w->jobs; *pj;) {
        struct wjob *j = *pj;
        if (j->leases == 0) {
            *pj = j->next;
            free_wjob(j);
        } else {
            pj = &j->next;
        }
    }
}

static void *executor_main(void *arg)
{
    struct mf_worker *w = arg;
    uint64_t per_chain = 16;
    struct wlease **ls = NULL;
    size_t ls_cap = 0;
    while (!atomic_load(&w->quit)) {
        pthread_mutex_lock(&w->lock);
        /* Leases asked to flush between rounds: their last delta now. */
        int flushed = 0;
        for (struct wlease *l = w->leases; l; l = l->next)
            if (l->state == LEASE_FLUSHING) {
                push_out(w, make_delta(l, 0.0, 1));
                l->state = LEASE_ENDED;
                flushed = 1;
            }
        if (flushed)
            uv_async_send(&w->wake);
        reap(w);
        size_t n = 0, most = 0;
        uint64_t cap = 0;
        for (struct wlease *l = w->leases; l; l = l->next) {
            if (mf_array_reserve((void **)&ls, &ls_cap, n + 1, sizeof(*ls)) < 0)
                break;
            ls[n++] = l;
            if (l->chain_count > most)
                most = l->chain_count;
            if (l->segment_cap && (cap == 0 || l->segment_cap < cap))
                cap = l->segment_cap;
        }
        int draining = atomic_load(&w->draining);
        if (draining) {
            /* Last deltas, and every lease handed back. */
            for (size_t i = 0; i < n; i++) {
                push_out(w, make_delta(ls[i], 0.0, 1));
                ls[i]->state = LEASE_ENDED;
            }
            reap(w);
            atomic_store(&w->executor_done, 1);
            pthread_mutex_unlock(&w->lock);
            uv_async_send(&w->wake);
            break;
        }
        int blocked = atomic_load(&w->queued_bytes) > w->opt.queue_cap;
        if (n == 0 || blocked) {
            /* Nothing to do, or the socket is behind: wait rather than
             * pile up deltas. */
            struct timespec ts;
            clock_gettime(CLOCK_REALTIME, &ts);
            ts.tv_nsec += 50 * 1000 * 1000;
            if (ts.tv_nsec >= 1000000000L) {
                ts.tv_sec++;
                ts.tv_nsec -= 1000000000L;
            }
            pthread_cond_timedwait(&w->cond, &w->lock, &ts);
            pthread_mutex_unlock(&w->lock);
            continue;
        }
        pthread_mutex_unlock(&w->lock);
        if (cap && per_chain > cap)
            per_chain = cap;
        struct round r = {
            .w = w, .leases = ls, .lease_count = n, .items = n * most, .per_chain = per_chain};
        atomic_init(&r.next, 0);
        atomic_init(&r.error, 0);
        struct round_arg args[64];
        pthread_t tids[64];
        int threads = w->threads < 64 ? w->threads : 64, started = 1;
        double t0 = now_s();
        for (int t = 0; t < threads; t++)
            args[t] = (struct round_arg){&r, t};
        for (int t = 1; t < threads; t++) {
            if (pthread_create(&tids[t], NULL, round_thread, &args[t]) != 0)
                break;
            started++;
        }
        round_thread(&args[0]);
        for (int t = 1; t < started; t++)
            pthread_join(tids[t], NULL);
        double dt = now_s() - t0;
        if (atomic_load(&r.error))
            mf_log_error("worker: a chain failed: %s", mf_strerror(atomic_load(&r.error)));
        pthread_mutex_lock(&w->lock);
        for (size_t i = 0; i < n; i++)
            if (ls[i]->state != LEASE_ENDED) {
                int last = ls[i]->state == LEASE_FLUSHING;
                push_out(w, make_delta(ls[i], dt, last));
                if (last)
                    ls[i]->state = LEASE_ENDED;
            }
        pthread_mutex_unlock(&w->lock);
        uv_async_send(&w->wake);
        /* Rounds of about delta_seconds, longer when the deltas would
         * otherwise exceed ~32 MiB/s (dense films of a megapixel and more:
         * every lease sends 12 bytes per pixel per round). */
        double bytes = 0.0;
        for (size_t i = 0; i < n; i++)
            bytes += 12.0 * (double)ls[i]->film.width * (double)ls[i]->film.height;
        double period = fmax(w->opt.delta_seconds, bytes / (32.0 * 1024.0 * 1024.0));
        double f = fmin(fmax(period / fmax(dt, 1e-6), 0.5), 4.0);
        per_chain = (uint64_t)fmax(1.0, fmin((double)per_chain * f, 1e7));
    }
    free(ls);
    return NULL;
}

/* ---- the loop: sending ------------------------------------------------ */

static void send_env(struct mf_worker *w, mf_envelope_t *env)
{
    if (w->conn == NULL || w->conn->closing)
        return;
    int rc = mf_conn_send(w->conn, env);
    if (rc < 0 && rc != MF_EIO)
        mf_log_warn("worker: cannot send %s: %s", mf_frame_kind(env), mf_strerror(rc));
}

static void free_out(struct outmsg *m)
{
    free(m->rgb);
    free(m);
}

/* Moves the executor's deltas onto the socket. The queued-bytes count
 * keeps covering them until the socket has written them. */
static void flush_out(struct mf_worker *w)
{
    pthread_mutex_lock(&w->lock);
    struct outmsg *m = w->out_head;
    w->out_head = w->out_tail = NULL;
    pthread_mutex_unlock(&w->lock);
    size_t before = w->conn ? w->conn->queued : 0;
    while (m) {
        struct outmsg *next = m->next;
        atomic_fetch_sub(&w->queued_bytes, m->d.rgb.len);
        if (w->ready)
            send_env(w, &m->env);
        free_out(m);
        m = next;
    }
    (void)before;
}

static void on_wake(uv_async_t *a)
{
    struct mf_worker *w = a->data;
    flush_out(w);
    if (atomic_load(&w->executor_done)) {
        /* Clean shutdown: once the socket has written everything, close. */
        uv_timer_stop(&w->drain_timer);
        if (w->conn == NULL || w->conn->queued == 0 || !w->ready) {
            if (w->conn)
                mf_conn_close(w->conn, 0, "worker shutting down");
            uv_stop(&w->loop);
        } else {
            uv_timer_again(&w->drain_timer);
        }
    }
}

static void on_drain_timer(uv_timer_t *t)
{
    struct mf_worker *w = t->data;
    uv_async_send(&w->wake);
}

static void send_heartbeat(uv_timer_t *t)
{
    struct mf_worker *w = t->data;
    if (!w->ready)
        return;
    uint64_t ids[256], epochs[256];
    size_t n = 0;
    for (struct pending *p = w->pending; p && n < 256; p = p->next) {
        ids[n] = p->lease->lease;
        epochs[n] = p->lease->epoch;
        n++;
    }
    pthread_mutex_lock(&w->lock);
    for (struct wlease *l = w->leases; l && n < 256; l = l->next)
        if (l->state != LEASE_ENDED) {
            ids[n] = l->id;
            epochs[n] = l->epoch;
            n++;
        }
    pthread_mutex_unlock(&w->lock);
    Metrofarm__V1__Heartbeat h = METROFARM__V1__HEARTBEAT__INIT;
    h.n_leases = h.n_epochs = n;
    h.leases = ids;
    h.epochs = epochs;
    size_t q = atomic_load(&w->queued_bytes) + (w->conn ? w->conn->queued : 0);
    h.queued_bytes = q > UINT32_MAX ? UINT32_MAX : (uint32_t)q;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(HEARTBEAT);
    env.heartbeat = &h;
    send_env(w, &env);
}

/* ---- scenes: cache by content hash ------------------------------------ */

static void cached_blob(const struct mf_worker *w, const uint8_t *sha, char *out, size_t n)
{
    char hex[65];
    mf_sha256_hex(sha, hex);
    snprintf(out, n, "%s/blobs/%s", w->cache, hex);
}

static int have_cached(const struct mf_worker *w, const Metrofarm__V1__FileRef *f)
{
    char path[4200];
    if (f->sha256.len != MF_SHA256_BYTES)
        return 0;
    cached_blob(w, f->sha256.data, path, sizeof(path));
    struct stat st;
    if (stat(path, &st) != 0 || (uint64_t)st.st_size != f->size)
        return 0;
    mf_cache_touch(path); /* its last use, for --cache-max-mib */
    return 1;
}

static struct wjob *find_wjob(struct mf_worker *w, const char *id)
{
    for (struct wjob *j = w->jobs; j; j = j->next)
        if (strcmp(j->id, id) == 0)
            return j;
    return NULL;
}

/* Places the job's files (all cached) and loads the scene: loop thread. */
static struct wjob *load_wjob(struct mf_worker *w, const Metrofarm__V1__RenderSetup *rs, char *why,
                              size_t why_len)
{
    char dir[4200];
    snprintf(dir, sizeof(dir), "%s/jobs/%s", w->cache, rs->job);
    for (size_t i = 0; i < rs->n_files; i++) {
        const Metrofarm__V1__FileRef *f = rs->files[i];
        if (!mf_path_is_safe_relative(f->path)) {
            snprintf(why, why_len, "unsafe file path '%s' in a lease", f->path ? f->path : "");
            return NULL;
        }
        char from[4200], to[8400];
        cached_blob(w, f->sha256.data, from, sizeof(from));
        snprintf(to, sizeof(to), "%s/%s", dir, f->path);
        char *slash = strrchr(to, '/');
        *slash = '\0';
        mf_path_mkdirs(to);
        *slash = '/';
        remove(to);
        if (link(from, to) != 0 && symlink(from, to) != 0) {
            snprintf(why, why_len, "cannot place %s: %s", to, strerror(errno));
            return NULL;
        }
    }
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
        free_wjob(j);
        return NULL;
    }
    struct mf_mlt_setup *s = &j->setup;
    s->kind = rs->kind == 1 ? MF_MLT_MMLT : MF_MLT_PSSMLT;
    s->max_depth = rs->max_depth;
    s->min_depth = rs->min_depth;
    s->rr_depth = rs->rr_depth;
    s->mis = (enum mf_mis)(rs->mis <= 2 ? rs->mis : 0);
    s->width = (int)rs->width;
    s->height = (int)rs->height;
    s->seed = rs->seed;
    mf_pss_options_init(&s->pss);
    s->pss.p_large = (float)rs->p_large;
    s->pss.kernel = (enum mf_pss_kernel)rs->kernel;
    s->pss.s1 = (float)rs->s_min;
    s->pss.s2 = (float)rs->s_max;
    s->pss.sigma = (float)rs->sigma;
    s->skip_s0 = rs->skip_s0;
    j->threads = w->threads;
    j->scratch = aligned_alloc(64, (size_t)w->threads * sizeof(*j->scratch));
    if (j->scratch)
        memset(j->scratch, 0, (size_t)w->threads * sizeof(*j->scratch));
    for (int t = 0; j->scratch && t < w->threads; t++)
        if (mf_mlt_worker_init(&j->scratch[t].w, s, j->scene, j->bvh) < 0) {
            j->threads = t;
            free_wjob(j);
            snprintf(why, why_len, "out of memory for the render threads");
            return NULL;
        }
    if (j->scratch == NULL) {
        j->threads = 0;
        free_wjob(j);
        return NULL;
    }
    return j;
}

static void send_return(struct mf_worker *w, uint64_t lease, uint64_t epoch, uint64_t seq,
                        const char *refused)
{
    /* A lease this worker cannot run goes straight back, saying why. */
    Metrofarm__V1__FilmDelta d = METROFARM__V1__FILM_DELTA__INIT;
    d.lease = lease;
    d.epoch = epoch;
    d.sequence = seq;
    d.last = 1;
    d.refused = (char *)(refused ? refused : "");
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(FILM_DELTA);
    env.film_delta = &d;
    send_env(w, &env);
}

static uint64_t chain_key(uint64_t id, uint64_t epoch)
{
    /* The first issue runs exactly the chain the engine would; a re-issue
     * continues with fresh random numbers from the same start. */
    return epoch <= 1 ? id : mf_rng_hash3(id, epoch, 0xe90cu);
}

/* The loaded job, held for one more lease (the executor frees jobs that
 * no lease holds), or NULL. */
static struct wjob *hold_job(struct mf_worker *w, const char *job)
{
    pthread_mutex_lock(&w->lock);
    struct wjob *j = find_wjob(w, job);
    if (j)
        j->leases++;
    pthread_mutex_unlock(&w->lock);
    return j;
}

/* Starts a lease on its job j, which the caller holds for it (hold_job). */
static void activate_lease(struct mf_worker *w, const Metrofarm__V1__Lease *m, struct wjob *j)
{
    const Metrofarm__V1__RenderSetup *rs = m->setup;
    struct wlease *l = calloc(1, sizeof(*l));
    if (l == NULL || mf_film_init(&l->film, (int)rs->width, (int)rs->height) < 0 ||
        (l->chains = aligned_alloc(64, (m->n_chains + 1) * sizeof(*l->chains))) == NULL) {
        if (l)
            mf_film_close(&l->film);
        free(l);
        pthread_mutex_lock(&w->lock);
        j->leases--;
        pthread_mutex_unlock(&w->lock);
        send_return(w, m->lease, m->epoch, 1, "out of memory for the lease");
        return;
    }
    memset(l->chains, 0, (m->n_chains + 1) * sizeof(*l->chains));
    pthread_mutex_init(&l->lock, NULL);
    l->id = m->lease;
    l->epoch = m->epoch;
    l->job = j;
    l->group = (int)m->group;
    l->segment_cap = m->segment;
    l->chain_count = m->n_chains;
    for (size_t i = 0; i < m->n_chains; i++) {
        const Metrofarm__V1__ChainSeed *c = m->chains[i];
        l->chains[i].key = chain_key(c->id, m->epoch);
        l->chains[i].pool_index = c->pool_index;
        l->chains[i].depth = c->depth;
        l->chains[i].weight = c->weight;
    }
    pthread_mutex_lock(&w->lock);
    l->next = w->leases;
    w->leases = l;
    pthread_cond_signal(&w->cond);
    pthread_mutex_unlock(&w->lock);
    mf_log_info("worker: lease %llu epoch %llu: job %s group %u, %zu chains",
                (unsigned long long)m->lease, (unsigned long long)m->epoch, rs->job, m->group,
                m->n_chains);
}

static int lease_ready(const struct mf_worker *w, const Metrofarm__V1__Lease *m)
{
    for (size_t i = 0; i < m->setup->n_files; i++)
        if (!have_cached(w, m->setup->files[i]))
            return 0;
    return 1;
}

static int fetching(const struct mf_worker *w, const uint8_t *sha)
{
    for (const struct fetch *f = w->fetches; f; f = f->next)
        if (memcmp(f->sha, sha, MF_SHA256_BYTES) == 0)
            return 1;
    return 0;
}

static int job_loading(const struct mf_worker *w, const char *job)
{
    for (const struct pending *p = w->pending; p; p = p->next)
        if (p->loading && strcmp(p->lease->setup->job, job) == 0)
            return 1;
    return 0;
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

static void try_pending(struct mf_worker *w);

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
    struct wjob *dup = j ? find_wjob(w, ld->job) : NULL;
    if (j && dup == NULL) {
        j->leases = 1; /* held until its leases are running */
        j->next = w->jobs;
        w->jobs = j;
    }
    pthread_mutex_unlock(&w->lock);
    if (dup)
        free_wjob(j);
    for (struct pending **pp = &w->pending; *pp;) {
        struct pending *p = *pp;
        if (!p->loading || strcmp(p->lease->setup->job, ld->job) != 0) {
            pp = &p->next;
            continue;
        }
        *pp = p->next;
        struct wjob *held = j ? hold_job(w, ld->job) : NULL;
        if (held) {
            activate_lease(w, p->lease, held);
        } else {
            mf_log_error("worker: job %s: %s; returning lease %llu", ld->job, ld->why,
                         (unsigned long long)p->lease->lease);
            send_return(w, p->lease->lease, p->lease->epoch, 1, ld->why);
        }
        mf_frame_free(p->env);
        free(p);
    }
    if (j && dup == NULL) {
        pthread_mutex_lock(&w->lock);
        j->leases--;
        pthread_cond_signal(&w->cond);
        pthread_mutex_unlock(&w->lock);
    }
    free(ld->setup);
    free(ld);
    try_pending(w);
}

static int start_load(struct mf_worker *w, const Metrofarm__V1__RenderSetup *rs)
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

/* Leases whose files are all cached start once their job is loaded; the
 * first of a job starts its load. */
static void try_pending(struct mf_worker *w)
{
    for (struct pending **pp = &w->pending; *pp;) {
        struct pending *p = *pp;
        const char *job = p->lease->setup->job;
        struct wjob *held = NULL;
        if (p->loading || !lease_ready(w, p->lease)) {
            pp = &p->next;
        } else if ((held = hold_job(w, job)) != NULL) {
            *pp = p->next;
            activate_lease(w, p->lease, held);
            mf_frame_free(p->env);
            free(p);
        } else if (job_loading(w, job) || start_load(w, p->lease->setup) == 0) {
            p->loading = 1;
            pp = &p->next;
        } else {
            *pp = p->next;
            send_return(w, p->lease->lease, p->lease->epoch, 1, "cannot start the scene load");
            mf_frame_free(p->env);
            free(p);
        }
    }
}

/* Every name in a lease becomes a path under the cache: the job id one
 * folder, the scene and each file a safe relative path (a coordinator
 * that could name "../../x" could write anywhere this user can). A file
 * without a 32-byte hash has no blob to point at. */
static int check_setup(const Metrofarm__V1__RenderSetup *rs, char *why, size_t why_len)
{
    if (rs == NULL) {
        snprintf(why, why_len, "the lease has no render setup");
        return MF_EPROTO;
    }
    if (!mf_path_is_safe_id(rs->job)) {
        snprintf(why, why_len, "the job id is not 1 to %d letters, digits, '-' or '_'",
                 MF_PATH_ID_MAX);
        return MF_EPROTO;
    }
    if (rs->width == 0 || rs->height == 0 || rs->width > 16384 || rs->height > 16384) {
        snprintf(why, why_len, "resolution %ux%u is not 1..16384 on each axis", rs->width,
                 rs->height);
        return MF_EPROTO;
    }
    if (rs->n_files == 0 || rs->n_files > 4096) {
        snprintf(why, why_len, "the lease names %zu files, not 1 to 4096", rs->n_files);
        return MF_EPROTO;
    }
    int has_scene = 0;
    for (size_t i = 0; i < rs->n_files; i++) {
        const Metrofarm__V1__FileRef *f = rs->files[i];
        if (!mf_path_is_safe_relative(f->path)) {
            snprintf(why, why_len, "file %zu of the lease has an unsafe path", i + 1);
            return MF_EPROTO;
        }
        if (f->sha256.len != MF_SHA256_BYTES) {
            snprintf(why, why_len, "file %zu of the lease has no SHA-256", i + 1);
            return MF_EPROTO;
        }
        for (size_t k = 0; k < i; k++)
            if (strcmp(rs->files[k]->path, f->path) == 0) {
                snprintf(why, why_len, "file %zu of the lease is listed twice", i + 1);
                return MF_EPROTO;
            }
        has_scene |= rs->scene && strcmp(rs->scene, f->path) == 0;
    }
    if (!mf_path_is_safe_relative(rs->scene) || !has_scene) {
        snprintf(why, why_len, "the lease's scene is not one of its files");
        return MF_EPROTO;
    }
    return 0;
}

static void on_lease(struct mf_worker *w, mf_envelope_t *env)
{
    const Metrofarm__V1__Lease *m = env->lease;
    char why[200];
    if (check_setup(m->setup, why, sizeof(why)) < 0) {
        mf_log_error("worker: refusing lease %llu: %s", (unsigned long long)m->lease, why);
        send_return(w, m->lease, m->epoch, 1, why);
        mf_frame_free(env);
        return;
    }
    if (m->heartbeat_seconds > 0.01 && fabs(m->heartbeat_seconds - w->heartbeat_seconds) > 1e-3) {
        w->heartbeat_seconds = m->heartbeat_seconds;
        uint64_t ms = (uint64_t)(w->heartbeat_seconds * 1000.0);
        uv_timer_start(&w->heartbeat, send_heartbeat, ms, ms);
    }
    for (size_t i = 0; i < m->setup->n_files; i++) {
        const Metrofarm__V1__FileRef *f = m->setup->files[i];
        if (have_cached(w, f) || fetching(w, f->sha256.data))
            continue;
        struct fetch *fe = calloc(1, sizeof(*fe));
        if (fe == NULL)
            continue;
        fe->request = ++w->next_request;
        memcpy(fe->sha, f->sha256.data, MF_SHA256_BYTES);
        fe->next = w->fetches;
        w->fetches = fe;
        Metrofarm__V1__BlobRequest br = METROFARM__V1__BLOB_REQUEST__INIT;
        br.sha256 = f->sha256;
        br.request = fe->request;
        mf_envelope_t e = METROFARM__V1__ENVELOPE__INIT;
        e.body_case = WIRE(BLOB_REQUEST);
        e.blob_request = &br;
        send_env(w, &e);
    }
    struct pending *p = calloc(1, sizeof(*p));
    if (p == NULL) {
        send_return(w, m->lease, m->epoch, 1, "out of memory for the lease");
        mf_frame_free(env);
        return;
    }
    p->lease = env->lease;
    p->env = env;
    p->next = w->pending;
    w->pending = p;
    try_pending(w);
}

static struct fetch *find_fetch(struct mf_worker *w, uint64_t request)
{
    for (struct fetch *f = w->fetches; f; f = f->next)
        if (f->request == request)
            return f;
    return NULL;
}

static void drop_fetch(struct mf_worker *w, struct fetch *fe)
{
    for (struct fetch **pf = &w->fetches; *pf; pf = &(*pf)->next)
        if (*pf == fe) {
            *pf = fe->next;
            break;
        }
    if (fe->f) {
        fclose(fe->f);
        remove(fe->part);
    }
    if (fe->ctx)
        mf_sha256_end(fe->ctx, NULL);
    free(fe);
}

static void on_fetch_begin(struct mf_worker *w, const Metrofarm__V1__FetchBegin *b)
{
    struct fetch *fe = find_fetch(w, b->request);
    if (fe == NULL || fe->begun)
        return;
    char final[4200];
    cached_blob(w, fe->sha, final, sizeof(final));
    snprintf(fe->part, sizeof(fe->part), "%s.part", final);
    fe->f = fopen(fe->part, "wb");
    fe->ctx = mf_sha256_begin();
    fe->size = b->size;
    fe->begun = 1;
    if (fe->f == NULL || fe->ctx == NULL) {
        mf_log_error("worker: cannot write %s: %s", fe->part, strerror(errno));
        drop_fetch(w, fe);
    }
}

/* A blob that a lease waiting here names stays in the cache. */
static int blob_wanted(void *user, const char *name)
{
    const struct mf_worker *w = user;
    for (const struct pending *p = w->pending; p; p = p->next)
        for (size_t i = 0; i < p->lease->setup->n_files; i++) {
            char hex[65];
            mf_sha256_hex(p->lease->setup->files[i]->sha256.data, hex);
            if (strcmp(hex, name) == 0)
                return 1;
        }
    return 0;
}

/* A job folder stays while its job is loaded or a lease waits for it. */
static int job_wanted(void *user, const char *job)
{
    struct mf_worker *w = user;
    for (const struct pending *p = w->pending; p; p = p->next)
        if (strcmp(p->lease->setup->job, job) == 0)
            return 1;
    pthread_mutex_lock(&w->lock);
    int loaded = find_wjob(w, job) != NULL;
    pthread_mutex_unlock(&w->lock);
    return loaded;
}

/* --cache-max-mib: the folders of jobs no longer here go (their hard links
 * hold bytes), then the least recently used blobs. A loaded job's scene is
 * in memory; a reload links its files again. */
static void trim_cache(struct mf_worker *w)
{
    if (w->opt.cache_max == 0)
        return;
    char dir[4200];
    snprintf(dir, sizeof(dir), "%s/jobs", w->cache);
    mf_cache_sweep_jobs(dir, job_wanted, w);
    snprintf(dir, sizeof(dir), "%s/blobs", w->cache);
    int n = mf_cache_trim(dir, w->opt.cache_max, blob_wanted, w);
    if (n > 0)
        mf_log_info("worker: removed %d cached scene files (over %llu MiB)", n,
                    (unsigned long long)(w->opt.cache_max >> 20));
}

static void on_blob(struct mf_worker *w, const Metrofarm__V1__BlobChunk *b)
{
    struct fetch *fe = find_fetch(w, b->request);
    if (fe == NULL || !fe->begun)
        return;
    if (b->offset != fe->got || fe->got + b->data.len > fe->size ||
        fwrite(b->data.data, 1, b->data.len, fe->f) != b->data.len) {
        mf_log_error("worker: scene file transfer broke at offset %llu",
                     (unsigned long long)fe->got);
        drop_fetch(w, fe);
        return;
    }
    mf_sha256_update(fe->ctx, b->data.data, b->data.len);
    fe->got += b->data.len;
    if (fe->got < fe->size)
        return;
    uint8_t got[MF_SHA256_BYTES];
    mf_sha256_end(fe->ctx, got);
    fe->ctx = NULL;
    int bad = fclose(fe->f) != 0 || memcmp(got, fe->sha, MF_SHA256_BYTES) != 0;
    fe->f = NULL;
    char final[4200];
    cached_blob(w, fe->sha, final, sizeof(final));
    if (bad || rename(fe->part, final) != 0) {
        mf_log_error("worker: fetched scene file does not match its SHA-256");
        remove(fe->part);
    }
    drop_fetch(w, fe);
    trim_cache(w);
    try_pending(w);
}

static void on_lease_end(struct mf_worker *w, const Metrofarm__V1__LeaseEnd *e)
{
    /* A lease still waiting for its scene files has rendered nothing: it
     * goes back at once (the coordinator may be waiting for its last delta). */
    for (struct pending **pp = &w->pending; *pp; pp = &(*pp)->next) {
        struct pending *p = *pp;
        if (p->lease->lease == e->lease && p->lease->epoch == e->epoch) {
            *pp = p->next;
            send_return(w, e->lease, e->epoch, 1, NULL);
            mf_frame_free(p->env);
            free(p);
            break;
        }
    }
    pthread_mutex_lock(&w->lock);
    for (struct wlease *l = w->leases; l; l = l->next)
        if (l->id == e->lease && l->epoch == e->epoch) {
            if (!e->flush)
                l->state = LEASE_ENDED;
            else if (l->state == LEASE_RUNNING)
                l->state = LEASE_FLUSHING;
        }
    pthread_mutex_unlock(&w->lock);
    mf_log_info("worker: lease %llu epoch %llu ended: %s", (unsigned long long)e->lease,
                (unsigned long long)e->epoch, e->reason ? e->reason : "");
}

/* ---- the connection --------------------------------------------------- */

static void drop_all_leases(struct mf_worker *w)
{
    /* The coordinator re-issues them elsewhere with new epochs: whatever
     * these chains did since their last delta is lost, never counted twice. */
    pthread_mutex_lock(&w->lock);
    for (struct wlease *l = w->leases; l; l = l->next)
        l->state = LEASE_ENDED;
    pthread_mutex_unlock(&w->lock);
    while (w->pending) {
        struct pending *p = w->pending;
        w->pending = p->next;
        mf_frame_free(p->env);
        free(p);
    }
    while (w->fetches)
        drop_fetch(w, w->fetches);
}

static void schedule_reconnect(struct mf_worker *w);

/* Before the coordinator has proved it knows the token, only the
 * handshake's frames are read; any other frame, a failed proof or an Error
 * closes the connection (and the back-off tries again). */
static int on_handshake_frame(struct mf_worker *w, struct mf_conn *c, mf_envelope_t *env)
{
    char why[300];
    int rc = mf_handshake_step(&w->hs, env, why, sizeof(why));
    const char *build = rc == 1 && env->welcome->build ? env->welcome->build : "?";
    if (rc == 0) {
        send_env(w, &w->hs.out);
    } else if (rc == 1) {
        w->ready = 1;
        w->attempts = 0;
        mf_log_info("worker %s: connected to %s (%s)", w->name, c->peer, build);
    } else {
        mf_conn_close(c, rc, why);
    }
    mf_frame_free(env);
    return rc < 0 ? rc : 0;
}

static int on_frame(struct mf_conn *c, mf_envelope_t *env)
{
    struct mf_worker *w = c->user;
    if (!w->ready)
        return on_handshake_frame(w, c, env);
    switch (env->body_case) {
    case WIRE(CHALLENGE):
    case WIRE(WELCOME):
        /* Answering a Challenge now would sign whatever a peer chose. */
        mf_conn_close(c, MF_EPROTO, "the coordinator sent a handshake frame after the handshake");
        mf_frame_free(env);
        return MF_EPROTO;
    case WIRE(ERROR): {
        struct fetch *fe = env->error->request ? find_fetch(w, env->error->request) : NULL;
        mf_log_error("worker: coordinator says: %s",
                     env->error->message ? env->error->message : "?");
        if (fe)
            drop_fetch(w, fe);
        break;
    }
    case WIRE(LEASE):
        if (!atomic_load(&w->draining)) {
            on_lease(w, env);
            return 0; /* on_lease owns env */
        }
        break;
    case WIRE(LEASE_END):
        on_lease_end(w, env->lease_end);
        break;
    case WIRE(FETCH_BEGIN):
        on_fetch_begin(w, env->fetch_begin);
        break;
    case WIRE(BLOB):
        on_blob(w, env->blob);
        break;
    default:
        mf_log_warn("worker: ignoring an unexpected %s frame", mf_frame_kind(env));
        break;
    }
    mf_frame_free(env);
    return 0;
}

static void on_close(struct mf_conn *c, int status, const char *reason)
{
    struct mf_worker *w = c->user;
    if (w->conn == c)
        w->conn = NULL;
    int was_ready = w->ready;
    w->ready = 0;
    drop_all_leases(w);
    if (atomic_load(&w->executor_done) || atomic_load(&w->quit))
        return;
    if (was_ready || status < 0)
        mf_log_warn("worker %s: connection to the coordinator ended: %s", w->name, reason);
    if (w->opt.exit_when_idle && was_ready) {
        uv_stop(&w->loop);
        return;
    }
    schedule_reconnect(w);
}

static void on_connect(struct mf_conn *c, int status)
{
    struct mf_worker *w = c->user;
    if (status < 0)
        return; /* on_close follows and schedules the next attempt */
    if (mf_handshake_start(&w->hs, w->token, METROFARM__V1__ROLE__ROLE_WORKER, w->name,
                           (unsigned)w->threads) < 0) {
        mf_conn_close(c, MF_EIO, "no random bytes for the handshake");
        return;
    }
    send_env(w, &w->hs.out);
}

static const struct mf_conn_ops worker_ops = {on_frame, on_close, on_connect, NULL};

static void do_connect(uv_timer_t *t)
{
    struct mf_worker *w = t->data;
    if (atomic_load(&w->draining) || w->conn)
        return;
    w->conn = mf_conn_new(&w->loop, &worker_ops, w, w->opt.frame_limit);
    if (w->conn == NULL) {
        schedule_reconnect(w);
        return;
    }
    int rc = mf_conn_connect(w->conn, (struct sockaddr *)&w->addr);
    if (rc < 0)
        mf_conn_close(w->conn, rc, uv_strerror(rc));
}

/* Capped exponential back-off with jitter: 0.2 s, 0.4 s, ... up to
 * backoff_max, each scaled by a random factor in [0.5, 1.5). */
static void schedule_reconnect(struct mf_worker *w)
{
    double base = fmin(0.2 * pow(2.0, w->attempts), w->opt.backoff_max);
    w->attempts = w->attempts < 30 ? w->attempts + 1 : 30;
    uint8_t r[MF_NONCE_BYTES] = {0};
    mf_auth_nonce(r); /* any random bytes do */
    double jitter = 0.5 + (double)(r[0] | r[1] << 8) / 65536.0;
    uv_timer_start(&w->retry, do_connect, (uint64_t)(1000.0 * base * jitter), 0);
}

static void on_stop(uv_async_t *a)
{
    struct mf_worker *w = a->data;
    if (atomic_exchange(&w->draining, 1))
        return;
    mf_log_info("worker %s: stopping: sending the last deltas and returning the leases", w->name);
    uv_timer_stop(&w->retry);
    pthread_mutex_lock(&w->lock);
    pthread_cond_signal(&w->cond);
    pthread_mutex_unlock(&w->lock);
    /* Give up on an unresponsive socket after 5 s. */
    uv_timer_start(&w->drain_timer, on_drain_timer, 5000, 100);
}

/* ---- life cycle -------------------------------------------------------- */

static void default_cache(char *out, size_t n)
{
    const char *xdg = getenv("XDG_CACHE_HOME"), *home = getenv("HOME");
    if (xdg && xdg[0])
        snprintf(out, n, "%s/metrofarm", xdg);
    else if (home && home[0])
        snprintf(out, n, "%s/.cache/metrofarm", home);
    else
        snprintf(out, n, "/tmp/metrofarm-cache-%d", (int)getuid());
}

int mf_worker_create(struct mf_worker **out, const struct mf_worker_options *opt, char *why,
                     size_t why_len)
{
    struct mf_worker *w = calloc(1, sizeof(*w));
    if (w == NULL)
        return MF_ENOMEM;
    w->opt = *opt;
    int rc = mf_net_resolve(opt->coordinator, &w->addr, why, why_len);
    if (rc == 0 && opt->token_file)
        rc = mf_auth_read_token(opt->token_file, w->token, why, why_len);
    if (rc < 0) {
        free(w);
        return rc;
    }
    w->threads = opt->threads > 0 ? opt->threads : mf_runner_cpu_count();
    if (opt->name)
        snprintf(w->name, sizeof(w->name), "%s", opt->name);
    else {
        char host[64] = "worker";
        gethostname(host, sizeof(host) - 1);
        snprintf(w->name, sizeof(w->name), "%s-%d", host, (int)getpid());
    }
    if (opt->cache_dir)
        snprintf(w->cache, sizeof(w->cache), "%s", opt->cache_dir);
    else
        default_cache(w->cache, sizeof(w->cache));
    char blobs[4200];
    snprintf(blobs, sizeof(blobs), "%s/blobs", w->cache);
    if (mf_path_mkdirs(blobs) < 0) {
        snprintf(why, why_len, "cannot create the scene cache %s", blobs);
        free(w);
        return MF_EIO;
    }
    pthread_mutex_init(&w->lock, NULL);
    pthread_cond_init(&w->cond, NULL);
    atomic_init(&w->queued_bytes, 0);
    uv_loop_init(&w->loop);
    uv_timer_init(&w->loop, &w->retry);
    uv_timer_init(&w->loop, &w->heartbeat);
    uv_timer_init(&w->loop, &w->drain_timer);
    uv_async_init(&w->loop, &w->wake, on_wake);
    uv_async_init(&w->loop, &w->stop_async, on_stop);
    w->retry.data = w->heartbeat.data = w->drain_timer.data = w;
    w->wake.data = w->stop_async.data = w;
    w->heartbeat_seconds = 2.5;
    uv_timer_start(&w->heartbeat, send_heartbeat, 2500, 2500);
    *out = w;
    return 0;
}

int mf_worker_run(struct mf_worker *w)
{
    if (pthread_create(&w->executor, NULL, executor_main, w) != 0)
        return MF_ENOMEM;
    w->executor_started = 1;
    uv_timer_start(&w->retry, do_connect, 0, 0);
    uv_run(&w->loop, UV_RUN_DEFAULT);
    return w->exit_code;
}

void mf_worker_stop(struct mf_worker *w)
{
    uv_async_send(&w->stop_async);
}

void mf_worker_destroy(struct mf_worker *w)
{
    if (w == NULL)
        return;
    atomic_store(&w->quit, 1);
    pthread_mutex_lock(&w->lock);
    pthread_cond_signal(&w->cond);
    pthread_mutex_unlock(&w->lock);
    if (w->executor_started)
        pthread_join(w->executor, NULL);
    if (w->conn)
        mf_conn_close(w->conn, 0, "worker shutting down");
    uv_close((uv_handle_t *)&w->retry, NULL);
    uv_close((uv_handle_t *)&w->heartbeat, NULL);
    uv_close((uv_handle_t *)&w->drain_timer, NULL);
    uv_close((uv_handle_t *)&w->wake, NULL);
    uv_close((uv_handle_t *)&w->stop_async, NULL);
    uv_run(&w->loop, UV_RUN_DEFAULT);
    uv_loop_close(&w->loop);
    drop_all_leases(w);
    for (struct wlease *l = w->leases; l;) {
        struct wlease *next = l->next;
        free_wlease(l);
        l = next;
    }
    for (struct wjob *j = w->jobs; j;) {
        struct wjob *next = j->next;
        free_wjob(j);
        j = next;
    }
    for (struct outmsg *m = w->out_head; m;) {
        struct outmsg *next = m->next;
        free_out(m);
        m = next;
    }
    pthread_mutex_destroy(&w->lock);
    pthread_cond_destroy(&w->cond);
    free(w);
}
