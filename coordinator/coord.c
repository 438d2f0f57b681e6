#include "coord.h"

#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <stdarg.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

#include "admission.h"
#include "base/array.h"
#include "base/error.h"
#include "base/log.h"
#include "base/path.h"
#include "engine/engine.h"
#include "engine/report.h"
#include "image/exr.h"
#include "image/png.h"
#include "net/auth.h"
#include "net/conn.h"
#include "net/sendfile.h"
#include "render/bvh.h"
#include "render/runner.h"
#include "render/scene_file.h"
#include "retention.h"
#include "sched.h"
#include "store.h"

#define WIRE(name) METROFARM__V1__ENVELOPE__BODY_##name

enum peer_state { PEER_HELLO, PEER_CHALLENGED, PEER_READY };

/* A blob being uploaded: its own temporary file in the blob folder (a
 * unique name from mkstemp), hashed from disk when complete. */
struct upload {
    FILE *f;
    uint8_t want[MF_SHA256_BYTES];
    uint64_t size, got;
    char part[4200];
};

static void upload_drop(struct upload *u)
{
    if (u->f) {
        fclose(u->f);
        remove(u->part);
    }
    memset(u, 0, sizeof(*u));
}

struct peer {
    struct mf_coord *co;
    struct mf_conn *conn;
    struct peer *next;
    enum peer_state state;
    int role;
    uint8_t nonce[MF_NONCE_BYTES];      /* our challenge */
    uint8_t peer_nonce[MF_NONCE_BYTES]; /* from Hello (1.1): our proof covers it */
    int wants_proof;
    uv_timer_t auth_timer;
    /* Workers. */
    int worker_id;
    char name[64], build[64];
    unsigned cores;
    int leases;
    uint64_t window_mutations; /* since the last rate update */
    double rate;               /* mutations per second, smoothed */
    double connected_at;
    int counted; /* its refusal is already in a counter */
    int silent;  /* its leases expired and it has not been heard from since */
    double accepted_at;
    struct upload up;
    struct mf_sendfile_queue sends; /* results and blobs being sent */
};

enum job_state { JOB_QUEUED, JOB_POOL, JOB_RUNNING, JOB_DONE, JOB_FAILED, JOB_CANCELLED };

static const char *state_name(enum job_state s)
{
    static const char *names[] = {"queued", "pool", "running", "done", "failed", "cancelled"};
    return names[s];
}

struct job_worker {
    int worker_id;
    char name[64];
    uint64_t mutations;
};

struct job {
    struct mf_coord *co;
    char id[40], name[128];
    enum job_state state;
    int cancel_requested;
    atomic_int cancel_pool; /* read by the seed pool's threads */
    char message[600];
    char dir[4096], scene_path[4200], scene_rel[1024];
    /* The scene's files as the workers fetch them. */
    size_t file_count;
    char **file_path;
    uint8_t (*file_sha)[MF_SHA256_BYTES];
    uint64_t *file_size;
    struct mf_engine_options opt;
    struct mf_scene *scene; /* until the pool is done */
    struct mf_mlt_setup setup;
    struct mf_engine_prep prep;
    struct mf_sched_job sj;
    struct mf_conv conv;
    int conv_ready;
    float *image, *se;
    double *group_mean; /* per group, from the last statistics update */
    struct mf_engine_result res;
    double t_submit, t_start, t_running, t_end;
    double finished_wall; /* seconds since the epoch when it ended; 0 until then */
    uint64_t segment_cap;
    uint64_t last_batch_mutations;
    /* Stopping: the holders were asked for their last deltas. */
    int stopping;
    double next_stats; /* when job_stats may run again */
    enum mf_engine_stop stop_reason;
    double stop_deadline;
    uv_work_t work;
    int work_rc;
    char work_why[300];
    struct job_worker *workers;
    size_t worker_count, worker_cap;
    struct peer **watchers;
    size_t watcher_count, watcher_cap;
    /* While its scene loads at submit (on_load_work): who to answer. */
    struct peer *submitter; /* NULL once it hung up */
    uint64_t submit_request;
    unsigned want_width, want_height;
    struct job *next_loading;
};

struct mf_coord {
    uv_loop_t loop;
    uv_tcp_t server;
    uv_timer_t tick;
    uv_async_t stop_async;
    struct mf_coord_options opt;
    char data_dir[4096];
    char client_token[MF_TOKEN_MAX], worker_token[MF_TOKEN_MAX];
    struct peer *peers;
    int unauthenticated;
    struct job **jobs;
    size_t job_count, job_cap;
    struct job *loading; /* submits whose scene is loading, not yet in jobs */
    uint64_t next_lease_id, job_serial, next_connection;
    int next_worker_id;
    int pool_busy;
    int port;
    double last_stats;
    double next_retention; /* when the next retention sweep runs */
    float *scratch;        /* a delta's floats, aligned */
    size_t scratch_cap;
    struct mf_store store;
    /* Counters of what was refused, each with one logged reason. */
    uint64_t bad_frames, auth_failures, refused_connections, bad_requests;
};

static double now_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + 1e-9 * (double)ts.tv_nsec;
}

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
}

int mf_coord_port(const struct mf_coord *c)
{
    return c->port;
}

/* ---- sending ---------------------------------------------------------- */

/* A peer that lets more than max_queued bytes wait for it (before a new
 * frame) is not reading:
 * it is dropped at once (an Error would only wait behind the rest). */
static void send_env(struct peer *p, mf_envelope_t *env)
{
    size_t before = p->conn->queued;
    int rc = mf_conn_send(p->conn, env);
    if (rc < 0 && rc != MF_EIO)
        mf_log_warn("coordinator: cannot send %s to %s: %s", mf_frame_kind(env), p->conn->peer,
                    mf_strerror(rc));
    if (before > p->co->opt.max_queued && !p->conn->closing) {
        p->co->refused_connections++;
        p->counted = 1;
        mf_log_warn("coordinator: closing %s: %zu bytes wait to be sent to it (limit %zu): it "
                    "does not read",
                    p->conn->peer, p->conn->queued, p->co->opt.max_queued);
        mf_conn_close(p->conn, MF_ETOOBIG, "does not read what it is sent");
    }
}

/* Fails one request; the connection stays. */
static void request_error(struct peer *p, uint64_t request, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static void request_error(struct peer *p, uint64_t request, const char *fmt, ...)
{
    char msg[700];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof(msg), fmt, ap);
    va_end(ap);
    p->co->bad_requests++;
    mf_log_info("coordinator: request from %s failed: %s", p->conn->peer, msg);
    Metrofarm__V1__Error e = METROFARM__V1__ERROR__INIT;
    e.code = 1;
    e.message = msg;
    e.request = request;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(ERROR);
    env.error = &e;
    send_env(p, &env);
}

/* Closes one connection after telling it why; counter counts it. */
static void refuse(struct peer *p, uint64_t *counter, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));
static void refuse(struct peer *p, uint64_t *counter, const char *fmt, ...)
{
    char msg[300];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof(msg), fmt, ap);
    va_end(ap);
    (*counter)++;
    p->counted = 1;
    mf_log_warn("coordinator: closing %s: %s", p->conn->peer, msg);
    mf_conn_fail(p->conn, 2, 0, "%s", msg);
}

/* ---- jobs: lookup and the store -------------------------------------- */

static struct job *find_job(struct mf_coord *co, const char *id)
{
    for (size_t i = 0; i < co->job_count; i++)
        if (strcmp(co->jobs[i]->id, id) == 0)
            return co->jobs[i];
    return NULL;
}

static double wall_clock(void)
{
    return (double)time(NULL);
}

static void store_job(struct job *j)
{
    if (j->t_end > 0 && j->finished_wall == 0)
        j->finished_wall = wall_clock();
    struct mf_store_job row = {
        j->id,         j->name,          state_name(j->state),
        j->message,    j->scene_rel,     j->opt.kind == MF_MLT_MMLT ? "mmlt" : "pssmlt",
        j->t_submit,   j->finished_wall, j->prep.width,
        j->prep.height};
    mf_store_put(&j->co->store, &row);
}

static void job_result_path(const struct job *j, const char *what, char *out, size_t n)
{
    const char *file = strcmp(what, "png") == 0      ? "result.png"
                       : strcmp(what, "report") == 0 ? "report.json"
                                                     : "result.exr";
    snprintf(out, n, "%s/%s", j->dir, file);
}

static void job_free(struct job *j)
{
    if (j == NULL)
        return;
    for (size_t i = 0; i < j->file_count; i++)
        free(j->file_path[i]);
    free(j->file_path);
    free(j->file_sha);
    free(j->file_size);
    mf_scene_destroy(j->scene);
    mf_engine_prep_close(&j->prep);
    mf_sched_job_close(&j->sj);
    if (j->conv_ready)
        mf_conv_close(&j->conv);
    free(j->image);
    free(j->se);
    free(j->group_mean);
    mf_engine_result_close(&j->res);
    free(j->workers);
    free(j->watchers);
    free(j);
}

/* ---- workers --------------------------------------------------------- */

static struct peer *find_worker(struct mf_coord *co, int worker_id)
{
    for (struct peer *p = co->peers; p; p = p->next)
        if (p->role == METROFARM__V1__ROLE__ROLE_WORKER && p->state == PEER_READY &&
            p->worker_id == worker_id && !p->conn->closing)
            return p;
    return NULL;
}

static void schedule(struct mf_coord *co);
static void rebalance(struct mf_coord *co);
static void job_begin_stop(struct job *j, enum mf_engine_stop stop);
static void job_stop(struct job *j, enum mf_engine_stop stop, enum job_state final);
static void job_fail(struct job *j, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static void tell_watchers(struct job *j);

static void send_lease_end_flush(struct peer *w, const struct mf_lease *l, const char *reason,
                                 int flush)
{
    Metrofarm__V1__LeaseEnd e = METROFARM__V1__LEASE_END__INIT;
    e.lease = l->id;
    e.epoch = l->epoch;
    e.reason = (char *)reason;
    e.flush = flush;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(LEASE_END);
    env.lease_end = &e;
    send_env(w, &env);
}

static void send_lease_end(struct peer *w, const struct mf_lease *l, const char *reason)
{
    send_lease_end_flush(w, l, reason, 0);
}

/* A worker left: every lease it held becomes free and goes elsewhere. */
static void release_worker_leases(struct mf_coord *co, int worker_id)
{
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state != JOB_RUNNING)
            continue;
        for (int g = 0; g < j->sj.groups; g++)
            if (j->sj.lease[g].worker == worker_id)
                mf_sched_revoke(&j->sj, &j->sj.lease[g]);
    }
}

/* ---- connections and the handshake ----------------------------------- */

static void on_auth_timer_closed(uv_handle_t *h)
{
    free(h->data);
}

static void peer_on_close(struct mf_conn *c, int status, const char *reason)
{
    struct peer *p = c->user;
    struct mf_coord *co = p->co;
    if (status < 0)
        mf_log_info("coordinator: connection %s closed: %s", c->peer, reason);
    if ((status == MF_EPROTO || status == MF_ETOOBIG) && !p->counted)
        co->bad_frames++;
    if (p->state != PEER_READY)
        co->unauthenticated--;
    for (struct peer **pp = &co->peers; *pp; pp = &(*pp)->next)
        if (*pp == p) {
            *pp = p->next;
            break;
        }
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        for (size_t k = 0; k < j->watcher_count; k++)
            if (j->watchers[k] == p)
                j->watchers[k--] = j->watchers[--j->watcher_count];
    }
    for (struct job *j = co->loading; j; j = j->next_loading)
        if (j->submitter == p)
            j->submitter = NULL;
    if (p->role == METROFARM__V1__ROLE__ROLE_WORKER && p->state == PEER_READY) {
        mf_log_info("coordinator: worker %s (%s) left; its leases go to others", p->name, c->peer);
        release_worker_leases(co, p->worker_id);
    }
    upload_drop(&p->up);
    mf_sendfile_close(&p->sends);
    uv_timer_stop(&p->auth_timer);
    uv_close((uv_handle_t *)&p->auth_timer, on_auth_timer_closed);
    if (p->role == METROFARM__V1__ROLE__ROLE_WORKER && p->state == PEER_READY)
        schedule(co);
}

static void on_auth_timeout(uv_timer_t *t)
{
    struct peer *p = t->data;
    if (p->state != PEER_READY && !p->conn->closing) {
        refuse(p, &p->co->auth_failures, "not authenticated within %.1f s",
               p->co->opt.auth_timeout);
    }
}

static const char *token_for(const struct mf_coord *co, int role)
{
    if (role == METROFARM__V1__ROLE__ROLE_WORKER && co->worker_token[0])
        return co->worker_token;
    return co->client_token;
}

static void on_hello(struct peer *p, const Metrofarm__V1__Hello *h)
{
    if (h->major != MF_PROTO_MAJOR) {
        refuse(p, &p->co->bad_frames,
               "protocol version %u.%u is not supported: this coordinator speaks %u.x; "
               "run a %s of the same major version",
               h->major, h->minor, MF_PROTO_MAJOR,
               h->role == METROFARM__V1__ROLE__ROLE_WORKER ? "worker" : "client");
        return;
    }
    if (h->role != METROFARM__V1__ROLE__ROLE_CLIENT &&
        h->role != METROFARM__V1__ROLE__ROLE_WORKER) {
        refuse(p, &p->co->bad_frames, "hello names no role (client or worker)");
        return;
    }
    /* A 1.1 peer sends a nonce and accepts us only with a proof over it;
     * a 1.0 peer sends none and gets none. */
    if (h->nonce.len != 0 && h->nonce.len != MF_NONCE_BYTES) {
        refuse(p, &p->co->bad_frames, "hello nonce of %zu bytes, not %d", h->nonce.len,
               MF_NONCE_BYTES);
        return;
    }
    p->wants_proof = h->nonce.len == MF_NONCE_BYTES;
    if (p->wants_proof)
        memcpy(p->peer_nonce, h->nonce.data, MF_NONCE_BYTES);
    p->role = h->role;
    p->cores = h->cores > 0 ? h->cores : 1;
    snprintf(p->name, sizeof(p->name), "%s", h->name && h->name[0] ? h->name : p->conn->peer);
    snprintf(p->build, sizeof(p->build), "%s", h->build ? h->build : "");
    if (mf_auth_nonce(p->nonce) < 0) {
        refuse(p, &p->co->bad_frames, "no random bytes for a challenge");
        return;
    }
    Metrofarm__V1__Challenge ch = METROFARM__V1__CHALLENGE__INIT;
    ch.nonce.data = p->nonce;
    ch.nonce.len = MF_NONCE_BYTES;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(CHALLENGE);
    env.challenge = &ch;
    send_env(p, &env);
    p->state = PEER_CHALLENGED;
}

static void on_auth(struct peer *p, const Metrofarm__V1__Auth *a)
{
    struct mf_coord *co = p->co;
    if (!mf_auth_check(token_for(co, p->role), p->nonce, MF_NONCE_BYTES, a->mac.data, a->mac.len)) {
        refuse(p, &co->auth_failures, "authentication failed: wrong token for a %s",
               p->role == METROFARM__V1__ROLE__ROLE_WORKER ? "worker" : "client");
        return;
    }
    p->state = PEER_READY;
    co->unauthenticated--;
    uv_timer_stop(&p->auth_timer);
    mf_conn_set_limit(p->conn, co->opt.frame_limit);
    p->connected_at = now_s();
    Metrofarm__V1__Welcome w = METROFARM__V1__WELCOME__INIT;
    w.build = (char *)MF_BUILD_ID;
    w.connection = ++co->next_connection;
    uint8_t proof[MF_MAC_BYTES];
    if (p->wants_proof) {
        /* Only now, to a peer that proved the token: an unauthenticated
         * peer learns nothing signed. */
        mf_auth_coordinator_proof(token_for(co, p->role), p->peer_nonce, p->nonce, proof);
        w.proof.data = proof;
        w.proof.len = MF_MAC_BYTES;
    }
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(WELCOME);
    env.welcome = &w;
    send_env(p, &env);
    if (p->role == METROFARM__V1__ROLE__ROLE_WORKER) {
        p->worker_id = co->next_worker_id++;
        mf_log_info("coordinator: worker %s joined from %s with %u cores", p->name, p->conn->peer,
                    p->cores);
        schedule(co);
        rebalance(co);
    }
}

/* ---- blobs: scene files, content-addressed ---------------------------- */

static void blob_path(const struct mf_coord *co, const uint8_t *sha, char *out, size_t n)
{
    char hex[65];
    mf_sha256_hex(sha, hex);
    snprintf(out, n, "%s/blobs/%s", co->data_dir, hex);
}

static int have_blob(const struct mf_coord *co, const uint8_t *sha, uint64_t size)
{
    char path[4200];
    blob_path(co, sha, path, sizeof(path));
    struct stat st;
    if (stat(path, &st) != 0 || (uint64_t)st.st_size != size)
        return 0;
    /* A blob in use again is young again: retention goes by its last use. */
    utimensat(AT_FDCWD, path, NULL, 0);
    return 1;
}

static int upload_begin(struct mf_coord *co, struct upload *u, const Metrofarm__V1__BlobChunk *b)
{
    memcpy(u->want, b->sha256.data, MF_SHA256_BYTES);
    u->size = b->size;
    snprintf(u->part, sizeof(u->part), "%s/blobs/.part-XXXXXX", co->data_dir);
    int fd = mkstemp(u->part);
    if (fd >= 0 && (u->f = fdopen(fd, "wb")) == NULL) {
        close(fd);
        remove(u->part);
    }
    return u->f ? 0 : MF_EIO;
}

/* The upload is complete: its file is renamed into place only if the bytes
 * on disk, read back, have the stated hash. */
static int upload_finish(struct mf_coord *co, struct upload *u)
{
    int bad = fclose(u->f) != 0;
    u->f = NULL;
    uint8_t got[MF_SHA256_BYTES];
    uint64_t size = 0;
    bad = bad || mf_sha256_file(u->part, got, &size) < 0 || size != u->size ||
          memcmp(got, u->want, MF_SHA256_BYTES) != 0;
    char final[4200];
    blob_path(co, u->want, final, sizeof(final));
    if (bad || rename(u->part, final) != 0) {
        remove(u->part);
        bad = 1;
    }
    memset(u, 0, sizeof(*u));
    return bad ? MF_EINVAL : 0;
}

static void on_blob(struct peer *p, const Metrofarm__V1__BlobChunk *b)
{
    struct upload *u = &p->up;
    if (b->sha256.len != MF_SHA256_BYTES) {
        request_error(p, b->request, "blob chunk without a SHA-256");
        return;
    }
    if (b->data.len > MF_CHUNK_BYTES) {
        request_error(p, b->request, "blob chunk of %zu bytes is over the 1 MiB chunk limit",
                      b->data.len);
        return;
    }
    if (u->f && (memcmp(u->want, b->sha256.data, MF_SHA256_BYTES) != 0 || b->offset != u->got))
        upload_drop(u); /* a new blob before the last one finished */
    if (u->f == NULL) {
        if (b->offset != 0) {
            request_error(p, b->request, "blob chunk at offset %llu without its start",
                          (unsigned long long)b->offset);
            return;
        }
        if (have_blob(p->co, b->sha256.data, b->size) && b->data.len == b->size)
            return;
        if (upload_begin(p->co, u, b) < 0) {
            request_error(p, b->request, "cannot store the blob: %s", strerror(errno));
            upload_drop(u);
            return;
        }
    }
    if (u->got + b->data.len > u->size) {
        request_error(p, b->request, "blob longer than its stated size %llu",
                      (unsigned long long)u->size);
        upload_drop(u);
        return;
    }
    if (b->data.len > 0 && fwrite(b->data.data, 1, b->data.len, u->f) != b->data.len) {
        request_error(p, b->request, "cannot write the blob: %s", strerror(errno));
        upload_drop(u);
        return;
    }
    u->got += b->data.len;
    if (u->got == u->size && upload_finish(p->co, u) < 0)
        request_error(p, b->request, "blob does not match its SHA-256: not stored");
}

static int copy_bytes(FILE *in, FILE *out)
{
    char buf[1 << 16];
    size_t n;
    while ((n = fread(buf, 1, sizeof(buf), in)) > 0)
        if (fwrite(buf, 1, n, out) != n)
            return MF_EIO;
    return ferror(in) ? MF_EIO : 0;
}

/* A job's copy of a blob: a hard link when the file system allows one,
 * else a copy written to a fresh temporary file (mkstemp: never an
 * existing name) and renamed into place. Neither ever opens an existing
 * name for writing, which, were it a hard link to a blob, would truncate
 * the blob of every job that shares it. */
static int copy_file(const char *from, const char *to)
{
    if (link(from, to) == 0)
        return 0;
    char dir[4200], tmp[4300];
    mf_path_dirname(to, dir, sizeof(dir));
    snprintf(tmp, sizeof(tmp), "%s/.part-XXXXXX", dir);
    int fd = mkstemp(tmp);
    if (fd < 0)
        return MF_EIO;
    FILE *in = fopen(from, "rb"), *out = fdopen(fd, "wb");
    int rc = in && out ? copy_bytes(in, out) : MF_EIO;
    if (in)
        fclose(in);
    if (out ? fclose(out) != 0 : close(fd) != 0)
        rc = MF_EIO;
    if (rc == 0 && rename(tmp, to) != 0)
        rc = MF_EIO;
    if (rc < 0)
        remove(tmp);
    return rc;
}

/* ---- submit ----------------------------------------------------------- */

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
        if (f->sha256.len != MF_SHA256_BYTES || !have_blob(co, f->sha256.data, f->size)) {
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
        blob_path(co, f->sha256.data, from, sizeof(from));
        snprintf(to, sizeof(to), "%s/scene/%s", j->dir, f->path);
        char *slash = strrchr(to, '/');
        *slash = '\0';
        int rc = mf_path_mkdirs(to);
        *slash = '/';
        if (rc == 0)
            rc = copy_file(from, to);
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

static void start_jobs(struct mf_coord *co);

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
        mf_retention_remove_tree(j->dir);
        if (p)
            request_error(p, j->submit_request, "%s",
                          j->work_why[0] ? j->work_why : mf_strerror(rc));
        job_free(j);
        return;
    }
    j->work_why[0] = '\0';
    j->prep.width = j->scene->camera.width;
    j->prep.height = j->scene->camera.height;
    co->jobs[co->job_count++] = j;
    j->state = JOB_QUEUED;
    snprintf(j->message, sizeof(j->message), "queued");
    store_job(j);
    mf_log_info("coordinator: job %s (%s) queued: %dx%d %s", j->id, j->name, j->prep.width,
                j->prep.height, j->opt.kind == MF_MLT_MMLT ? "mmlt" : "pssmlt");
    Metrofarm__V1__Submitted ok = METROFARM__V1__SUBMITTED__INIT;
    ok.request = j->submit_request;
    ok.job = j->id;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(SUBMITTED);
    env.submitted = &ok;
    send_env(p, &env);
    start_jobs(co);
}

static void on_submit(struct peer *p, const Metrofarm__V1__Submit *s)
{
    struct mf_coord *co = p->co;
    struct job *j = calloc(1, sizeof(*j));
    if (j == NULL) {
        request_error(p, s->request, "out of memory");
        return;
    }
    j->co = co;
    j->t_submit = wall_clock();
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
        mf_retention_remove_tree(j->dir); /* what job_files placed */
        request_error(p, s->request, "%s", why[0] ? why : mf_strerror(rc));
        job_free(j);
        return;
    }
    j->next_loading = co->loading;
    co->loading = j;
}

/* ---- the seed pool, off the loop -------------------------------------- */

static void pool_work(uv_work_t *w)
{
    struct job *j = w->data;
    int threads = j->co->opt.pool_threads > 0 ? j->co->opt.pool_threads : mf_runner_cpu_count();
    struct mf_bvh *bvh = NULL;
    j->work_rc = mf_bvh_create(&bvh, j->scene, MF_BVH_MEDIUM);
    if (j->work_rc < 0) {
        snprintf(j->work_why, sizeof(j->work_why), "cannot build the BVH: %s",
                 mf_strerror(j->work_rc));
        return;
    }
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
    mf_bvh_destroy(bvh);
    j->work_rc = rc;
    if (rc < 0)
        snprintf(j->work_why, sizeof(j->work_why), "seed pool failed: %s", mf_strerror(rc));
}

static int job_begin_chains(struct job *j)
{
    size_t n = (size_t)j->prep.width * (size_t)j->prep.height * 3;
    int rc = mf_sched_job_init(&j->sj, j->prep.groups, j->prep.width, j->prep.height,
                               j->co->next_lease_id);
    j->co->next_lease_id += (uint64_t)j->prep.groups;
    if (rc == 0)
        rc = mf_conv_init(&j->conv, j->prep.groups, j->prep.width, j->prep.height, j->opt.tile, 64);
    j->conv_ready = rc == 0;
    j->image = calloc(n, sizeof(float));
    j->se = calloc(n, sizeof(float));
    j->res.group_rel_rms = calloc((size_t)j->prep.groups, sizeof(double));
    j->group_mean = calloc((size_t)j->prep.groups, sizeof(double));
    if (rc == 0 && (!j->image || !j->se || !j->res.group_rel_rms || !j->group_mean))
        rc = MF_ENOMEM;
    if (j->opt.mutations_per_pixel > 0) {
        /* At least 16 deltas per chain, so that R-hat has batches to use. */
        double budget = j->opt.mutations_per_pixel * (double)(n / 3);
        /* Clamped below 2^64 before the conversion (which is undefined
         * above it). */
        j->segment_cap = (uint64_t)fmin(fmax(1.0, floor(budget / (16.0 * j->prep.chains))), 1e18);
    }
    return rc;
}

static void pool_done(uv_work_t *w, int status)
{
    struct job *j = w->data;
    struct mf_coord *co = j->co;
    co->pool_busy = 0;
    mf_scene_destroy(j->scene);
    j->scene = NULL;
    if (j->cancel_requested && (status < 0 || j->work_rc < 0)) {
        /* The pool stopped for the cancel: nothing to write. */
        j->state = JOB_CANCELLED;
        j->t_end = now_s();
        snprintf(j->message, sizeof(j->message), "cancelled during the seed pool");
        mf_log_info("coordinator: job %s cancelled during the seed pool", j->id);
        store_job(j);
        tell_watchers(j);
    } else if (status < 0 || j->work_rc < 0) {
        j->state = JOB_FAILED;
        j->t_end = now_s();
        snprintf(j->message, sizeof(j->message), "%s",
                 j->work_rc < 0 ? j->work_why : "seed pool cancelled");
        mf_log_warn("coordinator: job %s failed: %s", j->id, j->message);
        store_job(j);
        tell_watchers(j);
    } else if (j->cancel_requested) {
        job_stop(j, MF_STOP_TIME, JOB_CANCELLED);
    } else if (!(j->prep.pool.b > 0.0)) {
        job_stop(j, MF_STOP_NO_LIGHT, JOB_DONE);
    } else if (job_begin_chains(j) < 0) {
        j->state = JOB_FAILED;
        j->t_end = now_s();
        snprintf(j->message, sizeof(j->message), "out of memory for the chain groups' films");
        store_job(j);
        tell_watchers(j);
    } else {
        j->state = JOB_RUNNING;
        j->t_running = now_s();
        snprintf(j->message, sizeof(j->message), "rendering");
        mf_log_info("coordinator: job %s: pool of %zu, b* = %.6g +- %.2g; %d chains in %d "
                    "groups",
                    j->id, j->prep.pool.total, j->prep.pool.b, j->prep.pool.se, j->prep.chains,
                    j->prep.groups);
        store_job(j);
        schedule(co);
    }
    start_jobs(co);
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
static void start_jobs(struct mf_coord *co)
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
        if (j->state != JOB_QUEUED)
            continue;
        if (held > 0 && held + job_bytes(j) > co->opt.max_film_bytes) {
            snprintf(j->message, sizeof(j->message),
                     "queued: the running jobs' films hold %.1f of %.1f MiB", held / (1u << 20),
                     co->opt.max_film_bytes / (1u << 20));
            return;
        }
        j->state = JOB_POOL;
        j->t_start = now_s();
        snprintf(j->message, sizeof(j->message), "computing the seed pool");
        j->work.data = j;
        j->opt.pool.cancel = &j->cancel_pool;
        co->pool_busy = 1;
        int rc = uv_queue_work(&co->loop, &j->work, pool_work, pool_done);
        if (rc < 0) {
            co->pool_busy = 0;
            j->state = JOB_FAILED;
            snprintf(j->message, sizeof(j->message), "cannot start the seed pool: %s",
                     uv_strerror(rc));
        }
        store_job(j);
        return;
    }
}

/* ---- leases ----------------------------------------------------------- */

static void send_lease(struct mf_coord *co, struct job *j, struct mf_lease *l, struct peer *w)
{
    Metrofarm__V1__RenderSetup rs = METROFARM__V1__RENDER_SETUP__INIT;
    rs.job = j->id;
    rs.scene = j->scene_rel;
    Metrofarm__V1__FileRef *refs = calloc(j->file_count, sizeof(*refs));
    Metrofarm__V1__FileRef **refp = calloc(j->file_count, sizeof(*refp));
    size_t nchains = 0;
    for (int k = l->group; k < j->prep.chains; k += j->prep.groups)
        nchains++;
    Metrofarm__V1__ChainSeed *seeds = calloc(nchains, sizeof(*seeds));
    Metrofarm__V1__ChainSeed **seedp = calloc(nchains, sizeof(*seedp));
    if (!refs || !refp || !seeds || !seedp) {
        mf_log_error("coordinator: out of memory for a lease");
        goto done;
    }
    for (size_t i = 0; i < j->file_count; i++) {
        metrofarm__v1__file_ref__init(&refs[i]);
        refs[i].path = j->file_path[i];
        refs[i].sha256.data = j->file_sha[i];
        refs[i].sha256.len = MF_SHA256_BYTES;
        refs[i].size = j->file_size[i];
        refp[i] = &refs[i];
    }
    rs.n_files = j->file_count;
    rs.files = refp;
    const struct mf_mlt_setup *s = &j->setup;
    rs.kind = (uint32_t)s->kind;
    rs.max_depth = s->max_depth;
    rs.min_depth = s->min_depth;
    rs.rr_depth = s->rr_depth;
    rs.mis = (uint32_t)s->mis;
    rs.width = (uint32_t)s->width;
    rs.height = (uint32_t)s->height;
    rs.seed = s->seed;
    rs.p_large = (double)s->pss.p_large;
    rs.kernel = (uint32_t)s->pss.kernel;
    rs.s_min = (double)s->pss.s1;
    rs.s_max = (double)s->pss.s2;
    rs.sigma = (double)s->pss.sigma;
    rs.skip_s0 = s->skip_s0;
    size_t c = 0;
    for (int k = l->group; k < j->prep.chains; k += j->prep.groups, c++) {
        metrofarm__v1__chain_seed__init(&seeds[c]);
        seeds[c].id = (uint64_t)k;
        seeds[c].pool_index = j->prep.seeds[k].pool_index;
        seeds[c].depth = j->prep.seeds[k].depth;
        seeds[c].weight = j->prep.seeds[k].weight;
        seedp[c] = &seeds[c];
    }
    Metrofarm__V1__Lease m = METROFARM__V1__LEASE__INIT;
    m.lease = l->id;
    m.epoch = l->epoch;
    m.setup = &rs;
    m.group = (uint32_t)l->group;
    m.n_chains = nchains;
    m.chains = seedp;
    m.segment = j->segment_cap;
    m.heartbeat_seconds = co->opt.heartbeat;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(LEASE);
    env.lease = &m;
    send_env(w, &env);
done:
    free(refs);
    free(refp);
    free(seeds);
    free(seedp);
}

/* Free leases go to the ready worker with the fewest leases per core; the
 * running jobs take turns, so that they share the workers. */
static void schedule(struct mf_coord *co)
{
    for (int progress = 1; progress;) {
        progress = 0;
        for (size_t i = 0; i < co->job_count; i++) {
            struct job *j = co->jobs[i];
            if (j->state != JOB_RUNNING || j->stopping)
                continue;
            struct mf_lease *l = NULL;
            for (int g = 0; g < j->sj.groups && l == NULL; g++)
                if (j->sj.lease[g].worker < 0)
                    l = &j->sj.lease[g];
            if (l == NULL)
                continue;
            struct peer *best = NULL;
            for (struct peer *p = co->peers; p; p = p->next)
                if (p->role == METROFARM__V1__ROLE__ROLE_WORKER && p->state == PEER_READY &&
                    !p->conn->closing && !p->silent &&
                    (best == NULL ||
                     (double)p->leases / p->cores < (double)best->leases / best->cores))
                    best = p;
            if (best == NULL)
                return;
            mf_sched_issue(&j->sj, l, best->worker_id, now_s(), co->opt.lease_timeout);
            best->leases++;
            send_lease(co, j, l, best);
            progress = 1;
        }
    }
}

/* A worker that joins while every lease is held gets some: while moving one
 * lease from the most to the least loaded worker (per core) lowers the
 * larger load, it moves. A moved lease restarts its chains from their pool
 * starts on the new holder; at most the old holder's last second is lost. */
static void rebalance(struct mf_coord *co)
{
    for (int moves = 0; moves < 4096; moves++) {
        struct peer *hi = NULL, *lo = NULL;
        for (struct peer *p = co->peers; p; p = p->next) {
            if (p->role != METROFARM__V1__ROLE__ROLE_WORKER || p->state != PEER_READY ||
                p->conn->closing || p->silent)
                continue;
            double load = (double)p->leases / p->cores;
            if (hi == NULL || load > (double)hi->leases / hi->cores)
                hi = p;
            if (lo == NULL || load < (double)lo->leases / lo->cores)
                lo = p;
        }
        if (hi == NULL || hi == lo ||
            !((double)(lo->leases + 1) / lo->cores < (double)hi->leases / hi->cores))
            return;
        struct mf_lease *l = NULL;
        struct job *lj = NULL;
        for (size_t i = 0; i < co->job_count && l == NULL; i++) {
            struct job *j = co->jobs[i];
            if (j->state != JOB_RUNNING || j->stopping)
                continue;
            for (int g = 0; g < j->sj.groups && l == NULL; g++)
                if (j->sj.lease[g].worker == hi->worker_id) {
                    l = &j->sj.lease[g];
                    lj = j;
                }
        }
        if (l == NULL)
            return;
        send_lease_end(hi, l, "moved to a new worker");
        hi->leases--;
        mf_sched_revoke(&lj->sj, l);
        mf_sched_issue(&lj->sj, l, lo->worker_id, now_s(), co->opt.lease_timeout);
        lj->sj.counts.moved++;
        lo->leases++;
        send_lease(co, lj, l, lo);
    }
}

/* Lease holders that stopped renewing lose their leases. */
static void expire_leases(struct mf_coord *co)
{
    double now = now_s();
    int any = 0;
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state != JOB_RUNNING)
            continue;
        for (int g = 0; g < j->sj.groups; g++) {
            struct mf_lease *l = &j->sj.lease[g];
            if (l->worker < 0 || now <= l->renew_by)
                continue;
            struct peer *w = find_worker(co, l->worker);
            double silent_for = now - (l->renew_by - co->opt.lease_timeout);
            if (silent_for > j->sj.counts.max_reissue_delay)
                j->sj.counts.max_reissue_delay = silent_for;
            if (j->stopping) {
                if (w)
                    w->leases--;
                mf_sched_revoke(&j->sj, l);
                continue;
            }
            mf_log_warn("coordinator: job %s lease %llu (group %d) not renewed for %.1f s by "
                        "worker %s: re-issuing",
                        j->id, (unsigned long long)l->id, l->group, co->opt.lease_timeout,
                        w ? w->name : "?");
            if (w) {
                send_lease_end(w, l, "lease expired");
                w->leases--;
                w->silent = 1; /* no new leases until it speaks again */
            }
            mf_sched_revoke(&j->sj, l);
            any = 1;
        }
    }
    if (any)
        schedule(co);
}

/* ---- deltas, heartbeats ----------------------------------------------- */

static int leases_held(const struct job *j)
{
    int n = 0;
    for (int g = 0; g < j->sj.groups; g++)
        n += j->sj.lease[g].worker >= 0;
    return n;
}

static struct job *job_of_lease(struct mf_coord *co, uint64_t lease_id)
{
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state == JOB_RUNNING && mf_sched_find(&j->sj, lease_id))
            return j;
    }
    return NULL;
}

static void credit_worker(struct job *j, struct peer *w, uint64_t mutations)
{
    w->window_mutations += mutations;
    for (size_t i = 0; i < j->worker_count; i++)
        if (j->workers[i].worker_id == w->worker_id) {
            j->workers[i].mutations += mutations;
            return;
        }
    if (mf_array_reserve((void **)&j->workers, &j->worker_cap, j->worker_count + 1,
                         sizeof(*j->workers)) < 0)
        return;
    struct job_worker *jw = &j->workers[j->worker_count++];
    jw->worker_id = w->worker_id;
    snprintf(jw->name, sizeof(jw->name), "%s", w->name);
    jw->mutations = mutations;
}

static void merge_delta(struct peer *p, struct job *j, const Metrofarm__V1__FilmDelta *d)
{
    struct mf_coord *co = p->co;
    size_t floats = d->rgb.len / sizeof(float);
    if (d->rgb.len % sizeof(float) != 0) {
        j->sj.counts.malformed++;
        mf_log_warn("coordinator: delta from %s has %zu bytes, not whole floats", p->name,
                    d->rgb.len);
        return;
    }
    /* Little-endian float32 on the wire; unpacked bytes are normally
     * malloc-aligned, else they are copied to an aligned buffer. */
    const float *rgb = (const float *)(const void *)d->rgb.data;
    if (((uintptr_t)d->rgb.data % _Alignof(float)) != 0) {
        if (mf_array_reserve((void **)&co->scratch, &co->scratch_cap, floats, sizeof(float)) < 0)
            return;
        memcpy(co->scratch, d->rgb.data, d->rgb.len);
        rgb = co->scratch;
    }
    struct mf_delta md = {d->lease,
                          d->epoch,
                          d->sequence,
                          d->mutations,
                          rgb,
                          floats,
                          d->small_proposed,
                          d->small_accepted,
                          d->large_proposed,
                          d->large_accepted,
                          d->nonfinite,
                          d->replay_mismatches,
                          1,
                          now_s()};
    const struct mf_lease *l = mf_sched_find(&j->sj, d->lease);
    if (l) {
        size_t chains = 0;
        if (l->group < j->prep.chains)
            chains = (size_t)((j->prep.chains - l->group + j->prep.groups - 1) / j->prep.groups);
        md.max_mutations = mf_admission_max_mutations(chains, md.now - l->heard_at);
    }
    enum mf_merge_result r = mf_sched_merge(&j->sj, &md, p->worker_id);
    if (r == MF_MERGE_APPLIED) {
        mf_sched_renew(&j->sj, d->lease, d->epoch, p->worker_id, now_s(), co->opt.lease_timeout);
        credit_worker(j, p, d->mutations);
    } else if (r == MF_MERGE_STALE) {
        mf_log_info("coordinator: job %s: rejected a delta of lease %llu epoch %llu from %s: "
                    "the lease was re-issued",
                    j->id, (unsigned long long)d->lease, (unsigned long long)d->epoch, p->name);
    } else if (r != MF_MERGE_DUPLICATE) {
        mf_log_warn("coordinator: job %s: delta from %s not applied: %s", j->id, p->name,
                    mf_merge_name(r));
    }
}

static void on_delta(struct peer *p, const Metrofarm__V1__FilmDelta *d)
{
    struct mf_coord *co = p->co;
    struct job *j = job_of_lease(co, d->lease);
    if (j == NULL) {
        /* The job has finished (or never had this lease): nothing to add. */
        return;
    }
    /* A lease handed back unrendered carries no film: nothing to merge. */
    if (d->rgb.len > 0 || d->mutations > 0)
        merge_delta(p, j, d);
    struct mf_lease *l = mf_sched_find(&j->sj, d->lease);
    int refused = d->last && d->refused && d->refused[0];
    if (refused)
        mf_log_warn("coordinator: job %s: worker %s refused lease %llu: %.200s", j->id, p->name,
                    (unsigned long long)d->lease, d->refused);
    if (refused && l && l->worker == p->worker_id && l->epoch == d->epoch) {
        /* A lease no worker can load would bounce between them forever. */
        p->leases--;
        if (mf_sched_refuse(&j->sj, l))
            job_fail(j, "workers cannot render it: %.400s", d->refused);
        else if (j->stopping && leases_held(j) == 0)
            job_stop(j, j->stop_reason, JOB_DONE);
        else
            schedule(co);
    } else if (d->last && l && l->worker == p->worker_id && l->epoch == d->epoch) {
        /* The worker handed the lease back (shutting down, or flushed at
         * the end of the job). Only the first is news to an operator: it
         * is the counterpart of a lease that was not renewed. */
        if (!j->stopping)
            mf_log_info("coordinator: job %s: worker %s handed lease %llu (group %d) back", j->id,
                        p->name, (unsigned long long)l->id, l->group);
        mf_sched_revoke(&j->sj, l);
        p->leases--;
        if (j->stopping && leases_held(j) == 0)
            job_stop(j, j->stop_reason, JOB_DONE);
        else
            schedule(co);
    }
}

/* Heartbeats renew the leases they name, also while the worker is still
 * fetching or loading the scene; but a lease that has sent no delta
 * load_timeout after its issue is left to expire: a worker that never
 * finishes loading is as good as dead. */
static void on_heartbeat(struct peer *p, const Metrofarm__V1__Heartbeat *h)
{
    double now = now_s();
    for (size_t i = 0; i < h->n_leases && i < h->n_epochs; i++) {
        struct job *j = job_of_lease(p->co, h->leases[i]);
        const struct mf_lease *l = j ? mf_sched_find(&j->sj, h->leases[i]) : NULL;
        if (l && l->last_seq == 0 && now - l->issued_at > p->co->opt.load_timeout)
            continue;
        if (l)
            mf_sched_renew(&j->sj, h->leases[i], h->epochs[i], p->worker_id, now,
                           p->co->opt.lease_timeout);
    }
}

/* ---- statistics and the stop rule ------------------------------------ */

static uint64_t job_mutations(const struct job *j)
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

static void send_status(struct peer *p, struct job *j, uint64_t request);

/* The stop rule fired: every holder is asked for the mutations it made
 * since its last delta; the job ends when all have answered (or after a
 * bounded wait), so no rendered work is thrown away. */
static void job_begin_stop(struct job *j, enum mf_engine_stop stop)
{
    j->stopping = 1;
    j->stop_reason = stop;
    j->stop_deadline = now_s() + fmax(3.0, 3.0 * j->co->opt.heartbeat);
    snprintf(j->message, sizeof(j->message), "collecting the last deltas");
    for (int g = 0; g < j->sj.groups; g++) {
        struct mf_lease *l = &j->sj.lease[g];
        struct peer *w = l->worker >= 0 ? find_worker(j->co, l->worker) : NULL;
        if (w)
            send_lease_end_flush(w, l, "job finished", 1);
        else if (l->worker >= 0)
            mf_sched_revoke(&j->sj, l);
    }
    if (leases_held(j) == 0)
        job_stop(j, stop, JOB_DONE);
}

static void job_stats(struct job *j)
{
    size_t pixels = (size_t)j->prep.width * (size_t)j->prep.height;
    uint64_t total = job_mutations(j);
    const double *films[256];
    group_films(j, films);
    double scale = (double)pixels * j->prep.pool.b;
    if (total > j->last_batch_mutations) {
        mf_conv_add_batch(&j->conv, films, j->sj.mutations);
        j->last_batch_mutations = total;
    }
    struct mf_engine_result *r = &j->res;
    r->conv_valid = mf_conv_diagnose(&j->conv, &r->conv) == 0;
    r->est_relmse =
        mf_conv_error(films, j->sj.mutations, j->sj.groups, pixels, scale, j->image, NULL);
    double brel = j->prep.pool.b > 0 ? j->prep.pool.se / j->prep.pool.b : 0.0;
    r->rel_error = sqrt(r->est_relmse + brel * brel);
    mf_conv_group_agreement(films, j->sj.mutations, j->sj.groups, j->prep.width, j->prep.height,
                            j->opt.tile, scale, r->group_rel_rms);
    mf_conv_group_means(films, j->sj.mutations, j->sj.groups, pixels, scale, j->group_mean, NULL);
    double t = now_s() - j->t_start;
    struct mf_engine_trace tr = {t,    total, r->est_relmse, r->conv_valid ? r->conv.max_rhat : -1,
                                 brel, -1.0,  -1.0,          -1.0};
    if (mf_array_reserve((void **)&r->trace, &r->trace_cap, r->trace_count + 1,
                         sizeof(*r->trace)) == 0)
        r->trace[r->trace_count++] = tr;
    const struct mf_engine_options *o = &j->opt;
    int stop = -1;
    if (o->mutations_per_pixel > 0 && (double)total >= o->mutations_per_pixel * (double)pixels)
        stop = MF_STOP_MUTATIONS;
    else if (o->target_rel_error > 0 && r->conv_valid && r->rel_error <= o->target_rel_error &&
             r->conv.max_rhat <= o->rhat_max)
        stop = MF_STOP_CONVERGED;
    else if (o->time_budget > 0 && t >= o->time_budget)
        stop = MF_STOP_TIME;
    if (stop >= 0)
        job_begin_stop(j, (enum mf_engine_stop)stop);
    else
        for (size_t i = 0; i < j->watcher_count; i++)
            send_status(j->watchers[i], j, 0);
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

/* A blob that a job not yet finished names stays. */
static int blob_in_use(void *user, const char *name)
{
    struct mf_coord *co = user;
    for (size_t i = 0; i < co->job_count; i++) {
        const struct job *j = co->jobs[i];
        for (size_t f = 0; j->state < JOB_DONE && f < j->file_count; f++) {
            char hex[65];
            mf_sha256_hex(j->file_sha[f], hex);
            if (strcmp(hex, name) == 0)
                return 1;
        }
    }
    return 0;
}

/* --keep-days: finished jobs (their rows, folders and results) and blobs
 * no unfinished job names go once they are older than that. */
static void retention(struct mf_coord *co)
{
    double keep = co->opt.keep_days * 86400.0, cutoff = wall_clock() - keep;
    if (!(keep > 0))
        return;
    size_t kept = 0, gone = 0;
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state >= JOB_DONE && j->finished_wall > 0 && j->finished_wall < cutoff) {
            mf_retention_remove_tree(j->dir);
            mf_store_delete(&co->store, j->id);
            job_free(j);
            gone++;
        } else {
            co->jobs[kept++] = j;
        }
    }
    co->job_count = kept;
    char blobs[4200];
    snprintf(blobs, sizeof(blobs), "%s/blobs", co->data_dir);
    int swept = mf_retention_sweep_blobs(blobs, cutoff, blob_in_use, co);
    if (gone || swept)
        mf_log_info("coordinator: retention (%g days): removed %zu jobs and %d blobs",
                    co->opt.keep_days, gone, swept);
}

static void on_tick(uv_timer_t *t)
{
    struct mf_coord *co = t->data;
    expire_leases(co);
    double now = now_s();
    if (now >= co->next_retention) {
        retention(co);
        /* Hourly, or more often for a retention shorter than a day. */
        co->next_retention = now + fmin(3600.0, fmax(0.5, co->opt.keep_days * 86400.0 / 8));
    }
    if (now - co->last_stats < co->opt.stats_interval)
        return;
    update_rates(co, now - co->last_stats);
    co->last_stats = now;
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        if (j->state != JOB_RUNNING)
            continue;
        const struct mf_engine_options *o = &j->opt;
        size_t pixels = (size_t)j->prep.width * (size_t)j->prep.height;
        if (j->stopping) {
            if (leases_held(j) == 0 || now > j->stop_deadline)
                job_stop(j, j->stop_reason, JOB_DONE);
        } else if (o->time_budget > 0 && now - j->t_start >= o->time_budget) {
            /* Budgets are checked every tick, whatever the statistics'
             * cadence (large films update those less often). */
            job_begin_stop(j, MF_STOP_TIME);
        } else if (o->mutations_per_pixel > 0 &&
                   (double)job_mutations(j) >= o->mutations_per_pixel * (double)pixels) {
            job_begin_stop(j, MF_STOP_MUTATIONS);
        } else if (now >= j->next_stats) {
            /* About once a second, but never more than ~3 % of the loop's
             * time: big films with many groups get their statistics less
             * often. */
            job_stats(j);
            double cost = now_s() - now;
            j->next_stats = now + fmax(co->opt.stats_interval, 30.0 * cost) - 0.05;
        }
    }
}

/* ---- finishing a job ---------------------------------------------------- */

static int write_results(struct job *j)
{
    struct mf_engine_result *r = &j->res;
    char exr[4200], png[4200], rep[4200];
    job_result_path(j, "exr", exr, sizeof(exr));
    job_result_path(j, "png", png, sizeof(png));
    job_result_path(j, "report", rep, sizeof(rep));
    struct mf_exr_layer layers[2] = {{"", r->image}, {"stderr", r->stderr_rgb}};
    int rc = mf_exr_write(exr, r->width, r->height, layers, 2);
    if (rc == 0)
        rc = mf_png_write_preview(png, r->width, r->height, r->image, 0.0f);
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
                                  .max_reissue_delay = c->max_reissue_delay,
                                  .deltas_applied = c->applied,
                                  .stale_deltas = c->stale,
                                  .duplicate_deltas = c->duplicates,
                                  .unknown_deltas = c->unknown,
                                  .malformed_deltas = c->malformed};
    if (rc == 0)
        rc = mf_report_write(rep, j->scene_rel, &j->opt, r, &farm);
    free(ws);
    return rc;
}

/* Every watcher gets the job's final status, and stops watching it. */
static void tell_watchers(struct job *j)
{
    for (size_t i = 0; i < j->watcher_count; i++)
        send_status(j->watchers[i], j, 0);
    j->watcher_count = 0;
}

/* Takes back every lease of a job (telling its holder why). */
static void end_leases(struct job *j, const char *reason)
{
    for (int g = 0; g < j->sj.groups; g++) {
        struct mf_lease *l = &j->sj.lease[g];
        struct peer *w = l->worker >= 0 ? find_worker(j->co, l->worker) : NULL;
        if (w) {
            send_lease_end(w, l, reason);
            w->leases--;
        }
        mf_sched_revoke(&j->sj, l);
    }
}

/* A running job fails: no results are written. */
static void job_fail(struct job *j, const char *fmt, ...)
{
    end_leases(j, "job failed");
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(j->message, sizeof(j->message), fmt, ap);
    va_end(ap);
    j->state = JOB_FAILED;
    j->t_end = now_s();
    j->res.mutations = job_mutations(j);
    mf_log_warn("coordinator: job %s failed: %s", j->id, j->message);
    store_job(j);
    tell_watchers(j);
    struct mf_sched_counts keep = j->sj.counts;
    mf_sched_job_close(&j->sj);
    j->sj.counts = keep;
    mf_pool_close(&j->prep.pool);
    schedule(j->co);
    start_jobs(j->co);
}

static void direct_only(struct job *j, size_t pixels)
{
    struct mf_engine_result *r = &j->res;
    double mean = 0;
    for (size_t i = 0; j->prep.direct && i < pixels; i++) {
        const float *d = j->prep.direct + 3 * i;
        mean += 0.2126 * (double)d[0] + 0.7152 * (double)d[1] + 0.0722 * (double)d[2];
    }
    r->est_relmse = r->rel_error = -1.0;
    r->conv_valid = 0;
    r->direct_share = 1.0;
    r->image_mean = mean / (double)pixels;
    r->image_mean_se = j->prep.direct_mean_se;
    r->mutations = 0;
}

/* Ends a job: leases back, final image (chains + separate pass), files. */
static void job_stop(struct job *j, enum mf_engine_stop stop, enum job_state final)
{
    struct mf_coord *co = j->co;
    end_leases(j, "job finished");
    j->t_end = now_s();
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
    r->plan = j->prep.plan;
    r->chain_seconds = j->t_running > 0 ? j->t_end - j->t_running : 0.0;
    int rc = mf_engine_result_set_pool(r, &j->prep.pool);
    if (r->image == NULL) {
        r->image = calloc(3 * pixels, sizeof(float));
        r->stderr_rgb = calloc(3 * pixels, sizeof(float));
    }
    if (r->group_rel_rms == NULL)
        r->group_rel_rms = calloc((size_t)r->groups + 1, sizeof(double));
    if (r->image == NULL || r->stderr_rgb == NULL || r->group_rel_rms == NULL)
        rc = MF_ENOMEM;
    /* No chain ran (the budget ran out while workers were still loading):
     * the image is the direct pass alone, and the chains' error is not
     * measured (-1), rather than 0/0 in every statistic. */
    int no_chain = j->sj.groups > 0 && stop != MF_STOP_NO_LIGHT && job_mutations(j) == 0;
    if (rc == 0 && no_chain)
        direct_only(j, pixels);
    if (rc == 0 && j->sj.groups > 0 && stop != MF_STOP_NO_LIGHT && !no_chain) {
        const double *films[256];
        group_films(j, films);
        double scale = (double)pixels * j->prep.pool.b;
        r->est_relmse = mf_conv_error(films, j->sj.mutations, j->sj.groups, pixels, scale, r->image,
                                      r->stderr_rgb);
        double brel = j->prep.pool.b > 0 ? j->prep.pool.se / j->prep.pool.b : 0.0;
        r->rel_error = sqrt(r->est_relmse + brel * brel);
        r->conv_valid = mf_conv_diagnose(&j->conv, &r->conv) == 0;
        mf_conv_group_agreement(films, j->sj.mutations, j->sj.groups, j->prep.width, j->prep.height,
                                j->opt.tile, scale, r->group_rel_rms);
        double chain_mean = 0, direct_mean = 0;
        for (size_t i = 0; i < pixels; i++) {
            const float *a = r->image + 3 * i, *d = j->prep.direct + 3 * i;
            chain_mean += 0.2126 * (double)a[0] + 0.7152 * (double)a[1] + 0.0722 * (double)a[2];
            direct_mean += 0.2126 * (double)d[0] + 0.7152 * (double)d[1] + 0.0722 * (double)d[2];
        }
        r->direct_share = direct_mean / fmax(chain_mean + direct_mean, 1e-300);
        mf_engine_image_mean(r, films, j->sj.mutations, j->sj.groups, scale, &j->prep.pool,
                             direct_mean / (double)pixels, j->prep.direct_mean_se);
        const struct mf_sched_counts *c = &j->sj.counts;
        r->mutations = job_mutations(j);
        r->small_proposed = c->small_proposed;
        r->small_accepted = c->small_accepted;
        r->large_proposed = c->large_proposed;
        r->large_accepted = c->large_accepted;
        r->nonfinite = c->nonfinite;
        r->replay_mismatches = j->prep.replay_mismatches + c->replay_mismatches;
        r->reseeded_chains = j->prep.reseeded_chains;
    }
    if (rc == 0 && j->prep.direct)
        for (size_t i = 0; i < 3 * pixels; i++)
            r->image[i] += j->prep.direct[i];
    if (rc == 0)
        rc = write_results(j);
    j->state = rc == 0 ? final : JOB_FAILED;
    static const char *stops[] = {"mutation budget reached", "time budget reached", "converged",
                                  "no light reaches the camera"};
    if (rc == 0)
        snprintf(j->message, sizeof(j->message), "%s%s%s",
                 final == JOB_CANCELLED ? "cancelled; " : "", stops[stop],
                 no_chain ? " before any chain ran: the image is the direct pass only" : "");
    else
        snprintf(j->message, sizeof(j->message), "cannot write the results: %s", mf_strerror(rc));
    mf_log_info("coordinator: job %s %s: %s (%.4g mutations, est. rel. error %.3g, %llu leases "
                "re-issued, %llu stale deltas)",
                j->id, state_name(j->state), j->message, (double)r->mutations, r->rel_error,
                (unsigned long long)j->sj.counts.reissued, (unsigned long long)j->sj.counts.stale);
    store_job(j);
    tell_watchers(j);
    /* Keep what status and fetch need; the films go. */
    struct mf_sched_counts keep = j->sj.counts;
    mf_sched_job_close(&j->sj);
    j->sj.counts = keep;
    mf_pool_close(&j->prep.pool);
    schedule(co);
    start_jobs(co);
}

/* ---- status, watch, cancel, fetch, workers ---------------------------- */

static double job_progress(const struct job *j)
{
    if (j->state >= JOB_DONE)
        return 1.0;
    if (j->state != JOB_RUNNING)
        return 0.0;
    double p = 0.0, t = now_s() - j->t_start;
    const struct mf_engine_options *o = &j->opt;
    if (o->time_budget > 0)
        p = fmax(p, t / o->time_budget);
    if (o->mutations_per_pixel > 0)
        p = fmax(p, (double)job_mutations(j) /
                        (o->mutations_per_pixel * (double)j->prep.width * j->prep.height));
    if (o->target_rel_error > 0 && j->res.rel_error > 0)
        p = fmax(p, fmin(1.0, pow(o->target_rel_error / j->res.rel_error, 2.0)));
    return fmin(p, 1.0);
}

static void fill_status(struct job *j, Metrofarm__V1__JobStatus *s,
                        Metrofarm__V1__GroupEstimate *ge, Metrofarm__V1__GroupEstimate **gp,
                        Metrofarm__V1__WorkerRate *wr, Metrofarm__V1__WorkerRate **wp)
{
    static const char *stops[] = {"mutations", "time", "converged", "no_light"};
    metrofarm__v1__job_status__init(s);
    s->job = j->id;
    s->name = j->name;
    s->state = (char *)state_name(j->state);
    s->message = j->message;
    s->seconds = j->t_start > 0 ? (j->t_end > 0 ? j->t_end : now_s()) - j->t_start : 0.0;
    s->time_budget = j->opt.time_budget;
    s->target_rel_error = j->opt.target_rel_error;
    s->progress = job_progress(j);
    s->width = (uint32_t)j->prep.width;
    s->height = (uint32_t)j->prep.height;
    s->b = j->prep.pool.b > 0 ? j->prep.pool.b : j->res.pool_stats.b;
    s->b_se = j->prep.pool.b > 0 ? j->prep.pool.se : j->res.pool_stats.se;
    s->est_relmse = j->res.est_relmse;
    s->rel_error = j->res.rel_error;
    s->max_rhat = j->res.conv_valid ? j->res.conv.max_rhat : -1.0;
    s->leases_reissued = j->sj.counts.reissued;
    s->stale_deltas = j->sj.counts.stale;
    s->stop = j->state >= JOB_DONE && j->state != JOB_FAILED ? (char *)stops[j->res.stop] : "";
    if (j->state == JOB_RUNNING) {
        s->mutations = job_mutations(j);
        double dt = now_s() - j->t_running;
        s->mutations_per_second = dt > 0 ? (double)s->mutations / dt : 0.0;
        int n = j->sj.groups > 256 ? 256 : j->sj.groups;
        for (int g = 0; g < n; g++) {
            metrofarm__v1__group_estimate__init(&ge[g]);
            ge[g].group = (uint32_t)g;
            ge[g].mutations = j->sj.mutations[g];
            ge[g].mean = j->group_mean ? j->group_mean[g] : 0.0;
            ge[g].rel_rms = j->res.group_rel_rms ? j->res.group_rel_rms[g] : 0.0;
            gp[g] = &ge[g];
        }
        s->n_groups = (size_t)n;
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
        struct peer *p = find_worker(j->co, j->workers[i].worker_id);
        wr[i].mutations_per_second = p ? p->rate : 0.0;
        int leases = 0;
        for (int g = 0; g < j->sj.groups; g++)
            leases += j->sj.lease[g].worker == j->workers[i].worker_id;
        wr[i].leases = (uint32_t)leases;
        wp[i] = &wr[i];
    }
    s->n_workers = nw;
    s->workers = wp;
}

static void send_status(struct peer *p, struct job *only, uint64_t request)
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
        send_env(p, &env);
    }
    free(st);
    free(sp);
    free(ge);
    free(gp);
    free(wr);
    free(wp);
}

static void on_job_query(struct peer *p, const Metrofarm__V1__JobQuery *q)
{
    if (q->job && q->job[0]) {
        struct job *j = find_job(p->co, q->job);
        if (j == NULL)
            request_error(p, q->request, "no job '%s'", q->job);
        else
            send_status(p, j, q->request);
    } else {
        send_status(p, NULL, q->request);
    }
}

static void unwatch(struct peer *p)
{
    struct mf_coord *co = p->co;
    for (size_t i = 0; i < co->job_count; i++) {
        struct job *j = co->jobs[i];
        for (size_t k = 0; k < j->watcher_count; k++)
            if (j->watchers[k] == p)
                j->watchers[k--] = j->watchers[--j->watcher_count];
    }
}

static void on_watch(struct peer *p, const Metrofarm__V1__Watch *w)
{
    struct job *j = w->job ? find_job(p->co, w->job) : NULL;
    if (j == NULL) {
        request_error(p, w->request, "no job '%s'", w->job ? w->job : "");
        return;
    }
    send_status(p, j, w->request);
    /* One watch per connection: a new Watch replaces the last one. */
    unwatch(p);
    if (j->state >= JOB_DONE)
        return;
    if (mf_array_reserve((void **)&j->watchers, &j->watcher_cap, j->watcher_count + 1,
                         sizeof(*j->watchers)) == 0)
        j->watchers[j->watcher_count++] = p;
}

static void on_cancel(struct peer *p, const Metrofarm__V1__Cancel *c)
{
    struct job *j = c->job ? find_job(p->co, c->job) : NULL;
    if (j == NULL) {
        request_error(p, c->request, "no job '%s'", c->job ? c->job : "");
        return;
    }
    if (j->state == JOB_QUEUED) {
        j->state = JOB_CANCELLED;
        j->t_end = now_s();
        snprintf(j->message, sizeof(j->message), "cancelled before it started");
        store_job(j);
        tell_watchers(j);
    } else if (j->state == JOB_POOL) {
        /* The pool's threads check the flag every 1024 samples. */
        j->cancel_requested = 1;
        atomic_store(&j->cancel_pool, 1);
    } else if (j->state == JOB_RUNNING) {
        job_stop(j, MF_STOP_TIME, JOB_CANCELLED);
    }
    Metrofarm__V1__Cancelled ok = METROFARM__V1__CANCELLED__INIT;
    ok.request = c->request;
    ok.job = j->id;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(CANCELLED);
    env.cancelled = &ok;
    send_env(p, &env);
}

static void peer_on_written(struct mf_conn *c)
{
    struct peer *p = c->user;
    mf_sendfile_pump(&p->sends, c);
}

/* Streams a file as FetchBegin + chunks tagged with the request, at most
 * MF_ADMISSION_MAX_SENDS at once per connection. */
static int send_file(struct peer *p, const char *path, uint64_t request)
{
    if (p->sends.count >= MF_ADMISSION_MAX_SENDS)
        return UV_EBUSY;
    return mf_sendfile_start(&p->sends, p->conn, path, request);
}

static void on_fetch(struct peer *p, const Metrofarm__V1__Fetch *f)
{
    struct job *j = f->job ? find_job(p->co, f->job) : NULL;
    if (j == NULL) {
        request_error(p, f->request, "no job '%s'", f->job ? f->job : "");
        return;
    }
    const char *what = f->what && f->what[0] ? f->what : "exr";
    if (strcmp(what, "exr") != 0 && strcmp(what, "png") != 0 && strcmp(what, "report") != 0) {
        request_error(p, f->request, "fetch what '%s': exr, png or report", what);
        return;
    }
    if (j->state != JOB_DONE && j->state != JOB_CANCELLED) {
        request_error(p, f->request, "job %s is %s: results are written when it stops", j->id,
                      state_name(j->state));
        return;
    }
    char path[4200];
    job_result_path(j, what, path, sizeof(path));
    int rc = send_file(p, path, f->request);
    if (rc == UV_EBUSY)
        request_error(p, f->request, "%d fetches are already being sent on this connection",
                      MF_ADMISSION_MAX_SENDS);
    else if (rc < 0)
        request_error(p, f->request, "cannot read the %s of job %s", what, j->id);
}

/* A worker fetches only the files of jobs in which it holds a lease. */
static int worker_may_fetch(const struct peer *p, const uint8_t *sha)
{
    const struct mf_coord *co = p->co;
    for (size_t i = 0; i < co->job_count; i++) {
        const struct job *j = co->jobs[i];
        int holds = 0;
        for (int g = 0; j->state == JOB_RUNNING && g < j->sj.groups && !holds; g++)
            holds = j->sj.lease[g].worker == p->worker_id;
        for (size_t f = 0; holds && f < j->file_count; f++)
            if (memcmp(j->file_sha[f], sha, MF_SHA256_BYTES) == 0)
                return 1;
    }
    return 0;
}

static void on_blob_request(struct peer *p, const Metrofarm__V1__BlobRequest *b)
{
    char path[4200];
    if (b->sha256.len != MF_SHA256_BYTES) {
        request_error(p, b->request, "blob request without a SHA-256");
        return;
    }
    if (!worker_may_fetch(p, b->sha256.data)) {
        request_error(p, b->request, "no lease of this worker names that blob");
        return;
    }
    blob_path(p->co, b->sha256.data, path, sizeof(path));
    int rc = send_file(p, path, b->request);
    if (rc == UV_EBUSY)
        request_error(p, b->request, "%d blobs are already being sent on this connection",
                      MF_ADMISSION_MAX_SENDS);
    else if (rc < 0)
        request_error(p, b->request, "no such blob");
}

static void on_workers_query(struct peer *p, const Metrofarm__V1__WorkersQuery *q)
{
    struct mf_coord *co = p->co;
    size_t n = 0;
    for (struct peer *w = co->peers; w; w = w->next)
        n += w->role == METROFARM__V1__ROLE__ROLE_WORKER && w->state == PEER_READY;
    Metrofarm__V1__WorkerInfo *wi = calloc(n + 1, sizeof(*wi));
    Metrofarm__V1__WorkerInfo **wp = calloc(n + 1, sizeof(*wp));
    if (wi && wp) {
        size_t i = 0;
        double now = now_s();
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
        send_env(p, &env);
    }
    free(wi);
    free(wp);
}

/* ---- dispatch ----------------------------------------------------------- */

static int on_frame(struct mf_conn *c, mf_envelope_t *env)
{
    struct peer *p = c->user;
    p->silent = 0;
    const int worker = p->role == METROFARM__V1__ROLE__ROLE_WORKER;
    switch (p->state) {
    case PEER_HELLO:
        if (env->body_case == WIRE(HELLO))
            on_hello(p, env->hello);
        else
            refuse(p, &p->co->bad_frames, "expected hello, got %s", mf_frame_kind(env));
        break;
    case PEER_CHALLENGED:
        if (env->body_case == WIRE(AUTH))
            on_auth(p, env->auth);
        else
            refuse(p, &p->co->bad_frames, "expected auth, got %s", mf_frame_kind(env));
        break;
    case PEER_READY:
        if (!mf_admission_may_send(p->role, (int)env->body_case)) {
            refuse(p, &p->co->bad_frames, "a %s may not send %s", worker ? "worker" : "client",
                   mf_frame_kind(env));
            break;
        }
        switch (env->body_case) {
        case WIRE(FILM_DELTA):
            on_delta(p, env->film_delta);
            break;
        case WIRE(HEARTBEAT):
            on_heartbeat(p, env->heartbeat);
            break;
        case WIRE(BLOB_REQUEST):
            on_blob_request(p, env->blob_request);
            break;
        case WIRE(BLOB):
            on_blob(p, env->blob);
            break;
        case WIRE(SUBMIT):
            on_submit(p, env->submit);
            break;
        case WIRE(JOB_QUERY):
            on_job_query(p, env->job_query);
            break;
        case WIRE(WATCH):
            on_watch(p, env->watch);
            break;
        case WIRE(CANCEL):
            on_cancel(p, env->cancel);
            break;
        case WIRE(FETCH):
            on_fetch(p, env->fetch);
            break;
        case WIRE(WORKERS_QUERY):
            on_workers_query(p, env->workers_query);
            break;
        default:
            p->co->bad_frames++;
            mf_log_warn("coordinator: %s sent an unexpected %s frame: ignored", c->peer,
                        mf_frame_kind(env));
            break;
        }
        break;
    }
    mf_frame_free(env);
    return 0;
}

static const struct mf_conn_ops peer_ops = {on_frame, peer_on_close, NULL, peer_on_written};

/* Too many connections are authenticating: the one that has waited
 * longest goes, so idle connections cannot lock a real peer out (a real
 * handshake takes two round trips; an idle one is always the oldest). */
static int same_host(const struct peer *a, const struct peer *b)
{
    const char *ca = strrchr(a->conn->peer, ':'), *cb = strrchr(b->conn->peer, ':');
    size_t na = ca ? (size_t)(ca - a->conn->peer) : strlen(a->conn->peer);
    size_t nb = cb ? (size_t)(cb - b->conn->peer) : strlen(b->conn->peer);
    return na == nb && memcmp(a->conn->peer, b->conn->peer, na) == 0;
}

/* The authenticating connection that waited longest, among those from
 * host's address when host is not NULL; *count says how many there are. */
static struct peer *oldest_pending(struct mf_coord *co, const struct peer *host, int *count)
{
    struct peer *oldest = NULL;
    *count = 0;
    for (struct peer *q = co->peers; q; q = q->next) {
        if (q->state == PEER_READY || q->conn->closing || q->conn->failed ||
            (host && !same_host(q, host)))
            continue;
        (*count)++;
        if (oldest == NULL || q->accepted_at <= oldest->accepted_at)
            oldest = q;
    }
    return oldest;
}

/* Fairness before authentication: one address may have at most
 * MF_ADMISSION_PENDING_PER_HOST handshakes pending (its oldest goes), so a
 * flood from one address cannot push out others' handshakes; past
 * max_unauthenticated in all, the one that waited longest goes. */
static void admit_pending(struct mf_coord *co, struct peer *p)
{
    int n = 0;
    struct peer *drop = oldest_pending(co, p, &n);
    if (n <= MF_ADMISSION_PENDING_PER_HOST) {
        drop = oldest_pending(co, NULL, &n);
        if (n <= co->opt.max_unauthenticated)
            return;
    }
    co->refused_connections++;
    drop->counted = 1;
    mf_log_warn("coordinator: closing %s: too many connections are authenticating (%d from its "
                "address at most, %d in all) and it waited longest",
                drop->conn->peer, MF_ADMISSION_PENDING_PER_HOST, co->opt.max_unauthenticated);
    mf_conn_close(drop->conn, 0, "too many unauthenticated connections");
}

static void on_connection(uv_stream_t *server, int status)
{
    struct mf_coord *co = server->data;
    if (status < 0) {
        mf_log_warn("coordinator: accept failed: %s", uv_strerror(status));
        return;
    }
    struct peer *p = calloc(1, sizeof(*p));
    /* Small frames only until the peer has authenticated (on_auth). */
    struct mf_conn *c = p ? mf_conn_new(&co->loop, &peer_ops, p, MF_ADMISSION_PREAUTH_FRAME) : NULL;
    if (c == NULL) {
        free(p);
        return;
    }
    p->co = co;
    p->conn = c;
    p->worker_id = -1;
    /* The peer is in the list, with its timer, before anything can close
     * it: peer_on_close undoes all of it and frees the peer. */
    p->next = co->peers;
    co->peers = p;
    co->unauthenticated++;
    uv_timer_init(&co->loop, &p->auth_timer);
    p->auth_timer.data = p;
    if (uv_accept(server, (uv_stream_t *)&c->tcp) != 0) {
        mf_conn_close(c, 0, "accept failed");
        return;
    }
    p->accepted_at = now_s();
    mf_conn_start(c);
    admit_pending(co, p);
    uv_timer_start(&p->auth_timer, on_auth_timeout, (uint64_t)(co->opt.auth_timeout * 1000.0), 0);
}

/* ---- life cycle -------------------------------------------------------- */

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
    j->opt.kind = strcmp(row->algo, "mmlt") == 0 ? MF_MLT_MMLT : MF_MLT_PSSMLT;
    j->prep.width = row->width;
    j->prep.height = row->height;
    j->t_submit = row->created;
    j->state = strcmp(row->state, "done") == 0        ? JOB_DONE
               : strcmp(row->state, "cancelled") == 0 ? JOB_CANCELLED
                                                      : JOB_FAILED;
    if (j->state == JOB_FAILED && strcmp(row->state, "failed") != 0)
        snprintf(j->message, sizeof(j->message), "interrupted by a coordinator restart");
    else
        snprintf(j->message, sizeof(j->message), "%s", row->message);
    j->t_end = 1.0;
    j->finished_wall = row->finished > 0 ? row->finished : row->created;
    co->jobs[co->job_count++] = j;
    if (strcmp(row->state, state_name(j->state)) != 0)
        store_job(j);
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
    if (co->client_token[0] == '\0')
        mf_log_warn("coordinator: no --token-file: any local user can submit, cancel and fetch "
                    "jobs, and join as a worker");
    char sub[4200];
    snprintf(sub, sizeof(sub), "%s/blobs", co->data_dir);
    if (mf_path_mkdirs(sub) < 0) {
        snprintf(why, why_len, "cannot create the data folder %s", sub);
        rc = MF_EIO;
        goto fail;
    }
    snprintf(sub, sizeof(sub), "%s/jobs.sqlite", co->data_dir);
    if ((rc = mf_store_open(&co->store, sub, why, why_len)) < 0)
        goto fail;
    mf_store_each(&co->store, restore_job, co);
    uv_loop_init(&co->loop);
    uv_tcp_init(&co->loop, &co->server);
    co->server.data = co;
    rc = uv_tcp_bind(&co->server, (struct sockaddr *)&addr, 0);
    if (rc == 0)
        rc = uv_listen((uv_stream_t *)&co->server, 128, on_connection);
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
    co->last_stats = now_s();
    *out = co;
    return 0;
fail:
    mf_store_close(&co->store);
    for (size_t i = 0; i < co->job_count; i++)
        job_free(co->jobs[i]);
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
    /* Connections first: closing one frees its peer and its timer. */
    for (struct peer *p = co->peers; p; p = p->next)
        mf_conn_close(p->conn, 0, "coordinator shutting down");
    uv_close((uv_handle_t *)&co->server, NULL);
    uv_close((uv_handle_t *)&co->tick, NULL);
    uv_close((uv_handle_t *)&co->stop_async, NULL);
    uv_run(&co->loop, UV_RUN_DEFAULT);
    uv_loop_close(&co->loop);
    mf_store_close(&co->store);
    for (size_t i = 0; i < co->job_count; i++)
        job_free(co->jobs[i]);
    free(co->jobs);
    free(co->scratch);
    free(co);
}
