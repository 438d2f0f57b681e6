/* Connections: accepting them, admission before authentication (per
 * address and in all), the handshake (Hello, Challenge, Auth, Welcome),
 * the helpers every handler sends through, and the dispatch of a ready
 * peer's frames by type to the file that owns them. A peer is freed only
 * in its connection's close callback, which first unlinks it from every
 * job and lease that names it. */
#include "coord_int.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "admission.h"
#include "base/clock.h"
#include "base/error.h"
#include "base/log.h"
#include "net/local_film.h"

/* A peer that lets more than max_queued bytes wait for it (before a new
 * frame) is not reading:
 * it is dropped at once (an Error would only wait behind the rest). */
void server_send(struct peer *p, mf_envelope_t *env)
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

void server_request_error(struct peer *p, uint64_t request, const char *fmt, ...)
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
    server_send(p, &env);
}

void server_refuse(struct peer *p, uint64_t *counter, const char *fmt, ...)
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

struct peer *server_find_worker(struct mf_coord *co, int worker_id)
{
    for (struct peer *p = co->peers; p; p = p->next)
        if (p->role == METROFARM__V1__ROLE__ROLE_WORKER && p->state == PEER_READY &&
            p->worker_id == worker_id && !p->conn->closing)
            return p;
    return NULL;
}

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
    co->counters.bytes_in += c->bytes_in;
    co->counters.bytes_out += c->bytes_out;
    for (struct peer **pp = &co->peers; *pp; pp = &(*pp)->next)
        if (*pp == p) {
            *pp = p->next;
            break;
        }
    query_unwatch(p);
    for (struct job *j = co->loading; j; j = j->next_loading)
        if (j->submitter == p)
            j->submitter = NULL;
    if (p->role == METROFARM__V1__ROLE__ROLE_WORKER && p->state == PEER_READY) {
        mf_log_info("coordinator: worker %s (%s) left; its leases go to others", p->name, c->peer);
        lease_release_worker(co, p->worker_id);
    }
    mf_blob_close(&p->up);
    delta_stage_close(&p->stage);
    mf_sendfile_close(&p->sends);
    uv_timer_stop(&p->auth_timer);
    uv_close((uv_handle_t *)&p->auth_timer, on_auth_timer_closed);
    if (p->role == METROFARM__V1__ROLE__ROLE_WORKER && p->state == PEER_READY)
        lease_schedule(co);
}

static void on_auth_timeout(uv_timer_t *t)
{
    struct peer *p = t->data;
    if (p->state != PEER_READY && !p->conn->closing) {
        server_refuse(p, &p->co->auth_failures, "not authenticated within %.1f s",
                      p->co->opt.auth_timeout);
    }
}

static const char *token_for(const struct mf_coord *co, int role)
{
    if (role == METROFARM__V1__ROLE__ROLE_WORKER && co->worker_token[0])
        return co->worker_token;
    return co->client_token;
}

void server_on_hello(struct peer *p, const Metrofarm__V1__Hello *h)
{
    if (h->major != MF_PROTO_MAJOR) {
        server_refuse(p, &p->co->bad_frames,
                      "protocol version %u.%u is not supported: this coordinator speaks %u.x; "
                      "run a %s of the same major version",
                      h->major, h->minor, MF_PROTO_MAJOR,
                      h->role == METROFARM__V1__ROLE__ROLE_WORKER ? "worker" : "client");
        return;
    }
    if (h->role != METROFARM__V1__ROLE__ROLE_CLIENT &&
        h->role != METROFARM__V1__ROLE__ROLE_WORKER) {
        server_refuse(p, &p->co->bad_frames, "hello names no role (client or worker)");
        return;
    }
    /* Over TLS, the role is the one whose key the peer used. */
    const char *role = h->role == METROFARM__V1__ROLE__ROLE_WORKER ? "worker" : "client";
    const char *tls_role = mf_conn_tls_identity(p->conn);
    if (tls_role && strcmp(tls_role, role) != 0) {
        server_refuse(p, &p->co->auth_failures, "hello as a %s over TLS keyed for a %s", role,
                      tls_role);
        return;
    }
    /* A 1.1 peer sends a nonce and accepts us only with a proof over it;
     * a 1.0 peer sends none and gets none. */
    if (h->nonce.len != 0 && h->nonce.len != MF_NONCE_BYTES) {
        server_refuse(p, &p->co->bad_frames, "hello nonce of %zu bytes, not %d", h->nonce.len,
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
        server_refuse(p, &p->co->bad_frames, "no random bytes for a challenge");
        return;
    }
    Metrofarm__V1__Challenge ch = METROFARM__V1__CHALLENGE__INIT;
    ch.nonce.data = p->nonce;
    ch.nonce.len = MF_NONCE_BYTES;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(CHALLENGE);
    env.challenge = &ch;
    server_send(p, &env);
    p->state = PEER_CHALLENGED;
}

static void admit_ready(struct peer *p);

void server_on_auth(struct peer *p, const Metrofarm__V1__Auth *a)
{
    struct mf_coord *co = p->co;
    if (!mf_auth_check(token_for(co, p->role), p->nonce, MF_NONCE_BYTES, a->mac.data, a->mac.len)) {
        server_refuse(p, &co->auth_failures, "authentication failed: wrong token for a %s",
                      p->role == METROFARM__V1__ROLE__ROLE_WORKER ? "worker" : "client");
        return;
    }
    /* A worker of this very process (the embedded farm) leaves its films
     * in memory; nobody else can make this MAC. */
    p->same_process =
        p->role == METROFARM__V1__ROLE__ROLE_WORKER && p->wants_proof &&
        mf_local_film_check(MF_LOCAL_WORKER, p->nonce, a->same_process.data, a->same_process.len);
    admit_ready(p);
}

/* The peer proved its role's token (or is a harness's, server_peer_detached):
 * welcomed, and a worker gets leases. */
static void admit_ready(struct peer *p)
{
    struct mf_coord *co = p->co;
    p->state = PEER_READY;
    co->unauthenticated--;
    uv_timer_stop(&p->auth_timer);
    mf_conn_set_limit(p->conn, co->opt.frame_limit);
    p->connected_at = mf_clock_now();
    Metrofarm__V1__Welcome w = METROFARM__V1__WELCOME__INIT;
    w.build = (char *)MF_BUILD_ID;
    /* Numbered across the process: the embedded farm's films are left
     * under this number, and a process may run coordinators in turn. */
    w.connection = mf_local_film_next_session();
    w.minor = MF_PROTO_MINOR;
    p->connection = w.connection;
    uint8_t proof[MF_MAC_BYTES], same[MF_MAC_BYTES];
    if (p->same_process && mf_local_film_prove(MF_LOCAL_COORDINATOR, p->peer_nonce, same) == 0) {
        w.same_process.data = same;
        w.same_process.len = MF_MAC_BYTES;
    } else {
        p->same_process = 0;
    }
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
    server_send(p, &env);
    if (p->role == METROFARM__V1__ROLE__ROLE_WORKER) {
        p->worker_id = co->next_worker_id++;
        mf_log_info("coordinator: worker %s joined from %s with %u cores%s", p->name, p->conn->peer,
                    p->cores, p->conn->tls ? " over TLS" : "");
        lease_schedule(co);
        lease_rebalance(co);
    }
}

static void peer_on_written(struct mf_conn *c)
{
    struct peer *p = c->user;
    mf_sendfile_pump(&p->sends, c);
}

/* Streams a file as FetchBegin + chunks tagged with the request, at most
 * MF_ADMISSION_MAX_SENDS at once per connection. */
int server_send_file(struct peer *p, const char *path, uint64_t request)
{
    if (p->sends.count >= MF_ADMISSION_MAX_SENDS)
        return UV_EBUSY;
    return mf_sendfile_start(&p->sends, p->conn, path, request);
}

/* Every frame of every peer: dispatch.c's table says who may send it and
 * which file handles it. */
static int on_frame(struct mf_conn *c, mf_envelope_t *env)
{
    struct peer *p = c->user;
    int was_silent = p->silent;
    p->silent = 0;
    dispatch_frame(p, env);
    mf_frame_free(env);
    /* A worker whose leases expired speaks again (its link came back):
     * it gets work as a joining one does. */
    if (was_silent && p->role == METROFARM__V1__ROLE__ROLE_WORKER && p->state == PEER_READY &&
        !c->closing) {
        mf_log_info("coordinator: worker %s speaks again", p->name);
        lease_schedule(p->co);
        lease_rebalance(p->co);
    }
    return 0;
}

static const struct mf_conn_ops peer_ops = {on_frame, peer_on_close, NULL, peer_on_written};

/* Whether two connections come from one address (their ports aside). */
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
 * max_unauthenticated in all, the one that waited longest goes.
 * Idle connections cannot lock a real peer out that way: a real handshake
 * takes two round trips, so an idle one is always the oldest. */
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

/* A new peer on c, in the list with its auth timer (not started) before
 * anything can close it: peer_on_close undoes all of it and frees it. */
static struct peer *peer_new(struct mf_coord *co, struct mf_conn *c, struct peer *p)
{
    p->co = co;
    p->conn = c;
    p->worker_id = -1;
    p->next = co->peers;
    co->peers = p;
    co->unauthenticated++;
    uv_timer_init(&co->loop, &p->auth_timer);
    p->auth_timer.data = p;
    p->accepted_at = mf_clock_now();
    return p;
}

void server_on_connection(uv_stream_t *server, int status)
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
    mf_conn_use_tls(c, co->tls); /* TLS, or plaintext from loopback only */
    peer_new(co, c, p);
    if (uv_accept(server, (uv_stream_t *)&c->tcp) != 0) {
        mf_conn_close(c, 0, "accept failed");
        return;
    }
    mf_conn_start(c);
    admit_pending(co, p);
    uv_timer_start(&p->auth_timer, on_auth_timeout, (uint64_t)(co->opt.auth_timeout * 1000.0), 0);
}

/* The seam for in-process harnesses (tests/fuzz/fuzz_coord_dispatch.c):
 * the same peer and dispatch as an accepted connection's, on a detached
 * connection (net/conn.h: mf_conn_feed in, a counting sink out). A role
 * skips the handshake as a good Auth would end it; no auth timer runs. */
struct peer *server_peer_detached(struct mf_coord *co, int role)
{
    struct peer *p = calloc(1, sizeof(*p));
    struct mf_conn *c =
        p ? mf_conn_new_detached(&co->loop, &peer_ops, p, MF_ADMISSION_PREAUTH_FRAME) : NULL;
    if (c == NULL) {
        free(p);
        return NULL;
    }
    peer_new(co, c, p);
    if (role == METROFARM__V1__ROLE__ROLE_CLIENT || role == METROFARM__V1__ROLE__ROLE_WORKER) {
        p->role = role;
        p->cores = 1;
        snprintf(p->name, sizeof(p->name), "detached");
        admit_ready(p);
    }
    return p;
}
