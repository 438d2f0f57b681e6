/* Owns w->conn, the handshake state and the session's timers and asyncs
 * (retry, heartbeat, drain_timer, wake, stop_async). */
#include "session.h"

#include <math.h>
#include <stdio.h>

#include "base/error.h"
#include "base/log.h"
#include "executor.h"
#include "fetch.h"
#include "net/local_film.h"
#include "wdelta.h"
#include "wlease.h"

int mf_session_send(struct mf_worker *w, mf_envelope_t *env)
{
    if (w->conn == NULL || w->conn->closing)
        return MF_EIO;
    int rc = mf_conn_send(w->conn, env);
    if (rc < 0 && rc != MF_EIO)
        mf_log_warn("worker: cannot send %s: %s", mf_frame_kind(env), mf_strerror(rc));
    return rc < 0 ? rc : 0;
}

static void on_drain_timer(uv_timer_t *t)
{
    struct mf_worker *w = t->data;
    uv_async_send(&w->wake);
}

/* How long a shutting-down worker waits for the coordinator to close
 * after its own last frame. */
#define LINGER_MS 5000

static void on_linger_timeout(uv_timer_t *t)
{
    struct mf_worker *w = t->data;
    mf_log_warn("worker %s: the coordinator did not close within %d s of our last frame", w->name,
                LINGER_MS / 1000);
    if (w->conn)
        mf_conn_close(w->conn, 0, "worker shutting down");
    uv_stop(&w->loop);
}

/* The executor queued deltas, or has ended. */
static void on_wake(uv_async_t *a)
{
    struct mf_worker *w = a->data;
    mf_wdelta_flush(w);
    if (!atomic_load(&w->executor_done) || (w->conn && w->conn->shut))
        return;
    /* Clean shutdown: the last deltas and hand-backs are queued. The write
     * side is shut after them, and what the coordinator still sends is
     * read and dropped until it closes (on_close), so that no unread frame
     * makes the kernel reset the connection under our last deltas. */
    uv_timer_stop(&w->drain_timer);
    if (w->conn == NULL || !w->ready || mf_conn_shutdown(w->conn) < 0) {
        if (w->conn)
            mf_conn_close(w->conn, 0, "worker shutting down");
        uv_stop(&w->loop);
        return;
    }
    uv_timer_start(&w->drain_timer, on_linger_timeout, LINGER_MS, 0);
}

static void on_heartbeat(uv_timer_t *t)
{
    struct mf_worker *w = t->data;
    if (!w->ready)
        return;
    uint64_t ids[256], epochs[256];
    size_t n = mf_wlease_list(w, ids, epochs, 256);
    Metrofarm__V1__Heartbeat h = METROFARM__V1__HEARTBEAT__INIT;
    h.n_leases = h.n_epochs = n;
    h.leases = ids;
    h.epochs = epochs;
    size_t q =
        atomic_load(&w->queued_bytes) + mf_local_film_bytes(w) + (w->conn ? w->conn->queued : 0);
    h.queued_bytes = q > UINT32_MAX ? UINT32_MAX : (uint32_t)q;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(HEARTBEAT);
    env.heartbeat = &h;
    mf_session_send(w, &env);
}

/* A coordinator asks for heartbeats every lease timeout / 4: an hour is
 * far past any real one (and the period's milliseconds must fit). */
#define MAX_HEARTBEAT_SECONDS 3600.0

void mf_session_set_heartbeat(struct mf_worker *w, double seconds)
{
    if (seconds > MAX_HEARTBEAT_SECONDS) {
        mf_log_warn("worker: ignoring a heartbeat period of %g s from the coordinator (over %g s)",
                    seconds, MAX_HEARTBEAT_SECONDS);
        return;
    }
    if (seconds > 0.01 && fabs(seconds - w->heartbeat_seconds) > 1e-3) {
        w->heartbeat_seconds = seconds;
        uint64_t ms = (uint64_t)(w->heartbeat_seconds * 1000.0);
        uv_timer_start(&w->heartbeat, on_heartbeat, ms, ms);
    }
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
        mf_session_send(w, &w->hs.out);
    } else if (rc == 1) {
        w->ready = 1;
        w->attempts = 0;
        atomic_store(&w->tiled, w->hs.coordinator_minor >= 3);
        atomic_store(&w->handback, w->hs.coordinator_minor >= 4);
        /* Over loopback the bytes cost a copy in the kernel, and zstd more
         * of the render threads' time than that (docs/BENCHMARKS.md). */
        int raw = w->opt.delta_compression == MF_DELTA_COMPRESSION_OFF ||
                  (w->opt.delta_compression == MF_DELTA_COMPRESSION_AUTO && c->peer_loopback);
        atomic_store(&w->raw, raw && w->hs.coordinator_minor >= 5);
        /* Films left by an earlier connection went with it. */
        mf_local_film_drop(w);
        w->session = w->hs.connection;
        atomic_store(&w->local, w->hs.coordinator_same_process);
        mf_log_info("worker %s: connected to %s (%s), film deltas %s", w->name, c->peer, build,
                    atomic_load(&w->local) ? "in memory (the same process)"
                    : atomic_load(&w->raw) ? "uncompressed"
                                           : "compressed");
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
    case WIRE(ERROR):
        mf_log_error("worker: coordinator says: %s",
                     env->error->message ? env->error->message : "?");
        mf_fetch_on_error(w, env->error->request);
        break;
    case WIRE(LEASE):
        if (!atomic_load(&w->draining)) {
            mf_wlease_offer(w, env);
            return 0; /* it owns env */
        }
        break;
    case WIRE(LEASE_END):
        mf_wlease_end(w, env->lease_end);
        break;
    case WIRE(FETCH_BEGIN):
        mf_fetch_on_begin(w, env->fetch_begin);
        break;
    case WIRE(BLOB):
        mf_fetch_on_chunk(w, env->blob);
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
    mf_wlease_drop_all(w);
    mf_fetch_drop_all(w);
    if (atomic_load(&w->executor_done) || atomic_load(&w->quit)) {
        /* A clean shutdown ends here: the coordinator closed after our
         * last frame (not so in mf_worker_destroy, whose loop runs on until
         * every handle is closed). */
        if (c->shut && !atomic_load(&w->quit)) {
            uv_timer_stop(&w->drain_timer);
            uv_stop(&w->loop);
        }
        return;
    }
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
    /* Only a coordinator of this process can check the proof; over
     * loopback, since no other could be one. */
    w->hs.same_process = w->opt.local_films && c->peer_loopback;
    mf_session_send(w, &w->hs.out);
}

static const struct mf_conn_ops worker_ops = {on_frame, on_close, on_connect, NULL};

static void on_retry(uv_timer_t *t)
{
    struct mf_worker *w = t->data;
    if (atomic_load(&w->draining) || w->conn)
        return;
    w->conn = mf_conn_new(&w->loop, &worker_ops, w, w->opt.frame_limit);
    if (w->conn == NULL) {
        schedule_reconnect(w);
        return;
    }
    mf_conn_use_tls(w->conn, w->tls);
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
    uv_timer_start(&w->retry, on_retry, (uint64_t)(1000.0 * base * jitter), 0);
}

/* mf_worker_stop: the executor sends the last deltas and hands the leases
 * back; on_wake closes once they are written. */
static void on_stop(uv_async_t *a)
{
    struct mf_worker *w = a->data;
    if (atomic_exchange(&w->draining, 1))
        return;
    mf_log_info("worker %s: stopping: sending the last deltas and returning the leases", w->name);
    uv_timer_stop(&w->retry);
    atomic_store(&w->cut, 1);
    mf_executor_wake(w);
    /* Give up on an unresponsive socket after 5 s. */
    uv_timer_start(&w->drain_timer, on_drain_timer, 5000, 100);
}

int mf_session_attach_detached(struct mf_worker *w, int ready)
{
    w->conn = mf_conn_new_detached(&w->loop, &worker_ops, w, w->opt.frame_limit);
    if (w->conn == NULL)
        return MF_ENOMEM;
    if (ready) {
        w->ready = 1;
        atomic_store(&w->tiled, 1);
        atomic_store(&w->handback, 1);
    } else {
        on_connect(w->conn, 0);
    }
    return 0;
}

void mf_session_init(struct mf_worker *w)
{
    uv_timer_init(&w->loop, &w->retry);
    uv_timer_init(&w->loop, &w->heartbeat);
    uv_timer_init(&w->loop, &w->drain_timer);
    uv_async_init(&w->loop, &w->wake, on_wake);
    uv_async_init(&w->loop, &w->stop_async, on_stop);
    w->retry.data = w->heartbeat.data = w->drain_timer.data = w;
    w->wake.data = w->stop_async.data = w;
    w->heartbeat_seconds = 2.5;
    uv_timer_start(&w->heartbeat, on_heartbeat, 2500, 2500);
}

void mf_session_start(struct mf_worker *w)
{
    uv_timer_start(&w->retry, on_retry, 0, 0);
}

void mf_session_close(struct mf_worker *w)
{
    if (w->conn)
        mf_conn_close(w->conn, 0, "worker shutting down");
    uv_close((uv_handle_t *)&w->retry, NULL);
    uv_close((uv_handle_t *)&w->heartbeat, NULL);
    uv_close((uv_handle_t *)&w->drain_timer, NULL);
    uv_close((uv_handle_t *)&w->wake, NULL);
    uv_close((uv_handle_t *)&w->stop_async, NULL);
}
