#include "net/conn.h"

#include <arpa/inet.h>
#include <netinet/in.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"
#include "net/tls.h"

struct write_req {
    uv_write_t req;
    struct mf_conn *conn;
    uint8_t *buf;
    size_t len;
    int close_after;
};

struct mf_conn *mf_conn_new(uv_loop_t *loop, const struct mf_conn_ops *ops, void *user,
                            size_t limit)
{
    struct mf_conn *c = calloc(1, sizeof(*c));
    if (c == NULL)
        return NULL;
    c->loop = loop;
    c->ops = ops;
    c->user = user;
    c->limit = limit ? limit : MF_FRAME_DEFAULT_LIMIT;
    mf_frame_reader_init(&c->reader, c->limit);
    uv_tcp_init(loop, &c->tcp);
    c->tcp.data = c;
    snprintf(c->peer, sizeof(c->peer), "?");
    return c;
}

struct mf_conn *mf_conn_new_detached(uv_loop_t *loop, const struct mf_conn_ops *ops, void *user,
                                     size_t limit)
{
    struct mf_conn *c = mf_conn_new(loop, ops, user, limit);
    if (c) {
        c->detached = 1;
        c->peer_loopback = 1;
        snprintf(c->peer, sizeof(c->peer), "detached");
    }
    return c;
}

static void on_closed(uv_handle_t *h)
{
    struct mf_conn *c = h->data;
    if (c->ops->on_close)
        c->ops->on_close(c, c->status, c->reason);
    mf_frame_reader_close(&c->reader);
    mf_tls_destroy(c->tls);
    free(c);
}

void mf_conn_close(struct mf_conn *c, int status, const char *reason)
{
    if (c->closing)
        return;
    c->closing = 1;
    c->status = status;
    if (reason != c->reason)
        snprintf(c->reason, sizeof(c->reason), "%s", reason ? reason : "closed");
    uv_read_stop((uv_stream_t *)&c->tcp);
    uv_close((uv_handle_t *)&c->tcp, on_closed);
}

static void on_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf);
static void on_read(uv_stream_t *s, ssize_t nread, const uv_buf_t *buf);

void mf_conn_pause(struct mf_conn *c, int pause)
{
    pause = pause != 0;
    if (c->detached || c->closing || c->failed || c->paused == pause)
        return;
    c->paused = pause;
    if (pause)
        uv_read_stop((uv_stream_t *)&c->tcp);
    else
        uv_read_start((uv_stream_t *)&c->tcp, on_alloc, on_read);
}

static void on_alloc(uv_handle_t *h, size_t suggested, uv_buf_t *buf)
{
    (void)h;
    buf->base = malloc(suggested);
    buf->len = buf->base ? suggested : 0;
}

static int deliver(void *user, mf_envelope_t *env)
{
    struct mf_conn *c = user;
    if (c->closing || c->failed) {
        mf_frame_free(env);
        return MF_EIO;
    }
    if (c->shut) {
        /* Read, so the kernel does not reset the connection, and dropped. */
        c->frames_in++;
        mf_frame_free(env);
        return 0;
    }
    c->frames_in++;
    int rc = c->ops->on_frame(c, env);
    if (c->closing || c->failed)
        return rc < 0 ? rc : MF_EIO; /* the handler closed or failed it: read no further */
    return rc;
}

static int write_raw(struct mf_conn *c, uint8_t *buf, size_t len, int close_after);

/* Writes whatever ciphertext the session has for the peer. Returns 1 when
 * a write was queued, 0 when there was none, or a negative code. */
static int flush_tls(struct mf_conn *c, int close_after)
{
    uint8_t *buf;
    size_t len;
    int rc = mf_tls_take_out(c->tls, &buf, &len);
    if (rc < 0 || len == 0)
        return rc;
    rc = write_raw(c, buf, len, close_after);
    return rc < 0 ? rc : 1;
}

static void on_established(struct mf_conn *c)
{
    if (!mf_tls_ctx_is_server(c->tls_ctx) && c->ops->on_connect)
        c->ops->on_connect(c, 0);
}

static int feed_tls(struct mf_conn *c, const uint8_t *data, size_t n, char *why, size_t why_len)
{
    int was = mf_tls_established(c->tls);
    int rc = mf_tls_feed_frames(c->tls, data, n, &c->reader, deliver, c, why, why_len);
    if (!c->closing && flush_tls(c, 0) < 0 && rc >= 0) {
        snprintf(why, why_len, "cannot write to the peer");
        rc = MF_EIO;
    }
    if (rc == 1) {
        snprintf(why, why_len, "peer ended the TLS session");
        return c->reader.len > 0 ? MF_EPROTO : 1;
    }
    if (rc >= 0 && !was && mf_tls_established(c->tls) && !c->closing)
        on_established(c);
    return rc;
}

/* The coordinator's side: a TLS handshake record starts TLS; plaintext is
 * taken only from a loopback peer. Returns 0, or MF_EPROTO once the
 * connection has been failed. */
static int choose_transport(struct mf_conn *c, uint8_t first)
{
    c->undecided = 0;
    if (first == MF_TLS_RECORD_HANDSHAKE) {
        int rc = mf_tls_create(&c->tls, c->tls_ctx);
        if (rc < 0)
            mf_conn_close(c, rc, "cannot start a TLS session");
        return rc;
    }
    if (c->peer_loopback)
        return 0;
    mf_conn_fail(c, 2, 0,
                 "plaintext is accepted only from loopback: connect with TLS (protocol 1.2) "
                 "and the token");
    return MF_EPROTO;
}

static void receive(struct mf_conn *c, const uint8_t *data, size_t n)
{
    char why[200];
    int rc = 0;
    if (c->undecided && (rc = choose_transport(c, data[0])) < 0)
        return;
    /* A ClientHello where no TLS is set up (a coordinator without a token)
     * would read as a frame of 369 MB: say what it is. */
    if (c->tls_ctx == NULL && c->bytes_in == n && data[0] == MF_TLS_RECORD_HANDSHAKE) {
        mf_conn_close(c, MF_ETLS, "the peer speaks TLS, and this end has no token to key it");
        return;
    }
    if (c->tls)
        rc = feed_tls(c, data, n, why, sizeof(why));
    else
        rc = mf_frame_reader_feed(&c->reader, data, n, deliver, c, why, sizeof(why));
    /* A failed connection closes once its Error is written. */
    if (rc == 1 && !c->closing && !c->failed)
        mf_conn_close(c, 0, why);
    else if (rc < 0 && !c->closing && !c->failed)
        mf_conn_close(c, rc, why);
}

/* The peer hung up: a failure when it left a frame or a TLS handshake
 * unfinished. */
static void on_eof(struct mf_conn *c)
{
    if (c->shut)
        mf_conn_close(c, 0, "peer closed the connection after our shutdown");
    else if (c->reader.len > 0)
        mf_conn_close(c, MF_EPROTO, "peer closed in the middle of a frame");
    else if (c->tls && !mf_tls_established(c->tls))
        mf_conn_close(c, MF_ETLS, "peer closed the connection during the TLS handshake");
    else
        mf_conn_close(c, 0, "peer closed the connection");
}

void mf_conn_feed(struct mf_conn *c, const uint8_t *data, size_t n)
{
    if (n > 0 && !c->closing && !c->failed) {
        c->bytes_in += (uint64_t)n;
        receive(c, data, n);
    }
}

void mf_conn_detached_written(struct mf_conn *c)
{
    if (!c->detached || c->closing)
        return;
    c->queued = 0;
    if (c->close_when_written)
        mf_conn_close(c, c->status, c->reason);
    else if (c->ops->on_written)
        c->ops->on_written(c);
}

static void on_read(uv_stream_t *s, ssize_t n, const uv_buf_t *buf)
{
    struct mf_conn *c = s->data;
    if (n > 0 && !c->closing && !c->failed) {
        c->bytes_in += (uint64_t)n;
        receive(c, (const uint8_t *)buf->base, (size_t)n);
    } else if (n < 0 && !c->closing && !c->failed) {
        if (n == UV_EOF)
            on_eof(c);
        else
            mf_conn_close(c, (int)n, uv_strerror((int)n));
    }
    free(buf->base);
}

int mf_conn_use_tls(struct mf_conn *c, struct mf_tls_ctx *ctx)
{
    c->tls_ctx = ctx;
    c->undecided = ctx != NULL && mf_tls_ctx_is_server(ctx);
    return 0;
}

const char *mf_conn_tls_identity(const struct mf_conn *c)
{
    return c->tls ? mf_tls_identity(c->tls) : NULL;
}

int mf_conn_start(struct mf_conn *c)
{
    struct sockaddr_storage ss;
    int len = sizeof(ss);
    if (uv_tcp_getpeername(&c->tcp, (struct sockaddr *)&ss, &len) == 0) {
        mf_net_format((struct sockaddr *)&ss, c->peer, sizeof(c->peer));
        c->peer_loopback = mf_net_is_loopback((struct sockaddr *)&ss);
    }
    uv_tcp_nodelay(&c->tcp, 1);
    return uv_read_start((uv_stream_t *)&c->tcp, on_alloc, on_read);
}

static void on_connected(uv_connect_t *req, int status)
{
    struct mf_conn *c = req->data;
    free(req);
    if (c->closing)
        return;
    if (status == 0)
        status = mf_conn_start(c);
    /* With TLS, on_connect waits for the TLS handshake (on_established). */
    if (status == 0 && c->tls_ctx && (status = mf_tls_create(&c->tls, c->tls_ctx)) == 0) {
        if (flush_tls(c, 0) < 0)
            mf_conn_close(c, MF_EIO, "cannot write to the coordinator");
        return;
    }
    if (c->ops->on_connect)
        c->ops->on_connect(c, status);
    if (status < 0)
        mf_conn_close(c, status, mf_strerror(status));
}

int mf_conn_connect(struct mf_conn *c, const struct sockaddr *addr)
{
    uv_connect_t *req = malloc(sizeof(*req));
    if (req == NULL)
        return MF_ENOMEM;
    req->data = c;
    mf_net_format(addr, c->peer, sizeof(c->peer));
    int rc = uv_tcp_connect(req, &c->tcp, addr, on_connected);
    if (rc < 0)
        free(req);
    return rc;
}

static void on_written(uv_write_t *req, int status)
{
    struct write_req *w = (struct write_req *)req;
    struct mf_conn *c = w->conn;
    c->queued -= w->len;
    free(w->buf);
    if (status < 0 && status != UV_ECANCELED)
        mf_conn_close(c, status, uv_strerror(status));
    else if (w->close_after)
        mf_conn_close(c, c->status, c->reason);
    else if (status == 0 && !c->closing && c->ops->on_written &&
             (c->tls == NULL || mf_tls_established(c->tls)))
        c->ops->on_written(c); /* not for the TLS handshake's own writes */
    free(w);
}

/* Takes ownership of buf. */
static int write_raw(struct mf_conn *c, uint8_t *buf, size_t len, int close_after)
{
    struct write_req *w = malloc(sizeof(*w));
    if (w == NULL) {
        free(buf);
        return MF_ENOMEM;
    }
    w->conn = c;
    w->buf = buf;
    w->len = len;
    w->close_after = close_after;
    if (c->detached) {
        /* No socket: counted as queued until mf_conn_detached_written. */
        c->queued += len;
        c->bytes_out += len;
        c->close_when_written |= close_after;
        free(buf);
        free(w);
        return 0;
    }
    uv_buf_t b = uv_buf_init((char *)w->buf, (unsigned)w->len);
    int rc = uv_write(&w->req, (uv_stream_t *)&c->tcp, &b, 1, on_written);
    if (rc < 0) {
        free(w->buf);
        free(w);
        return rc;
    }
    c->queued += w->len;
    c->bytes_out += w->len;
    return 0;
}

static int send_frame(struct mf_conn *c, const mf_envelope_t *env, int close_after)
{
    if (c->closing || c->failed || c->shut)
        return MF_EIO; /* after mf_conn_fail, its Error is the last frame */
    if (c->undecided)
        return MF_EIO; /* nothing is sent before the peer has chosen TLS or not */
    uint8_t *buf;
    size_t len;
    int rc = mf_frame_pack(env, c->limit, &buf, &len);
    if (rc < 0)
        return rc;
    c->frames_out++;
    if (c->tls == NULL)
        return write_raw(c, buf, len, close_after);
    rc = mf_tls_write(c->tls, buf, len);
    free(buf);
    if (rc == 0)
        rc = flush_tls(c, close_after);
    /* Nothing written yet (the handshake is not done): close_after cannot
     * wait for a write, and the caller closes. */
    return rc == 0 && close_after ? MF_EIO : rc < 0 ? rc : 0;
}

int mf_conn_send(struct mf_conn *c, const mf_envelope_t *env)
{
    return send_frame(c, env, 0);
}

static void on_shutdown(uv_shutdown_t *req, int status)
{
    struct mf_conn *c = req->data;
    free(req);
    if (status < 0 && status != UV_ECANCELED && !c->closing)
        mf_conn_close(c, status, uv_strerror(status));
}

int mf_conn_shutdown(struct mf_conn *c)
{
    if (c->closing || c->shut)
        return MF_EIO;
    c->shut = 1;
    if (c->detached)
        return 0;
    uv_shutdown_t *req = malloc(sizeof(*req));
    if (req == NULL)
        return MF_ENOMEM;
    req->data = c;
    /* libuv shuts the write side once the writes queued before it are done. */
    int rc = uv_shutdown(req, (uv_stream_t *)&c->tcp, on_shutdown);
    if (rc < 0)
        free(req);
    return rc;
}

void mf_conn_set_limit(struct mf_conn *c, size_t limit)
{
    c->limit = limit ? limit : MF_FRAME_DEFAULT_LIMIT;
    c->reader.limit = c->limit;
}

void mf_conn_fail(struct mf_conn *c, uint32_t code, uint64_t request, const char *fmt, ...)
{
    char msg[200];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof(msg), fmt, ap);
    va_end(ap);
    Metrofarm__V1__Error e = METROFARM__V1__ERROR__INIT;
    e.code = code;
    e.message = msg;
    e.request = request;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = METROFARM__V1__ENVELOPE__BODY_ERROR;
    env.error = &e;
    if (c->closing)
        return;
    if (c->failed) {
        /* Failed again (its Error not written yet): close now. */
        mf_conn_close(c, c->status, c->reason);
        return;
    }
    c->status = MF_EPROTO;
    snprintf(c->reason, sizeof(c->reason), "%s", msg);
    int rc = send_frame(c, &env, 1);
    c->failed = 1;
    if (rc < 0)
        mf_conn_close(c, MF_EPROTO, msg);
    else
        uv_read_stop((uv_stream_t *)&c->tcp);
}

int mf_net_resolve(const char *host_port, struct sockaddr_storage *out, char *why, size_t why_len)
{
    char host[256];
    const char *colon = strrchr(host_port, ':');
    if (colon == NULL || colon == host_port || (size_t)(colon - host_port) >= sizeof(host)) {
        snprintf(why, why_len, "'%s' is not HOST:PORT", host_port);
        return MF_EINVAL;
    }
    size_t hl = (size_t)(colon - host_port);
    memcpy(host, host_port, hl);
    host[hl] = '\0';
    if (hl >= 2 && host[0] == '[' && host[hl - 1] == ']') {
        memmove(host, host + 1, hl - 2);
        host[hl - 2] = '\0';
    }
    char *end;
    long port = strtol(colon + 1, &end, 10);
    if (*end != '\0' || end == colon + 1 || port < 0 || port > 65535) {
        snprintf(why, why_len, "'%s': port must be 0 to 65535", host_port);
        return MF_EINVAL;
    }
    memset(out, 0, sizeof(*out));
    struct sockaddr_in *a4 = (struct sockaddr_in *)out;
    struct sockaddr_in6 *a6 = (struct sockaddr_in6 *)out;
    if (uv_ip4_addr(host, (int)port, a4) == 0)
        return 0;
    if (uv_ip6_addr(host, (int)port, a6) == 0)
        return 0;
    uv_loop_t loop;
    uv_getaddrinfo_t req;
    struct addrinfo hints = {.ai_family = AF_UNSPEC, .ai_socktype = SOCK_STREAM};
    int rc = uv_loop_init(&loop);
    if (rc == 0) {
        rc = uv_getaddrinfo(&loop, &req, NULL, host, NULL, &hints);
        if (rc == 0) {
            memcpy(out, req.addrinfo->ai_addr, req.addrinfo->ai_addrlen);
            uv_freeaddrinfo(req.addrinfo);
        }
        uv_loop_close(&loop);
    }
    if (rc != 0) {
        snprintf(why, why_len, "cannot resolve '%s': %s", host, uv_strerror(rc));
        return MF_EINVAL;
    }
    if (out->ss_family == AF_INET)
        a4->sin_port = htons((uint16_t)port);
    else
        a6->sin6_port = htons((uint16_t)port);
    return 0;
}

int mf_net_is_loopback(const struct sockaddr *addr)
{
    if (addr->sa_family == AF_INET) {
        const struct sockaddr_in *a = (const struct sockaddr_in *)addr;
        return (ntohl(a->sin_addr.s_addr) >> 24) == 127;
    }
    if (addr->sa_family == AF_INET6) {
        const struct sockaddr_in6 *a = (const struct sockaddr_in6 *)addr;
        return IN6_IS_ADDR_LOOPBACK(&a->sin6_addr);
    }
    return 0;
}

void mf_net_format(const struct sockaddr *addr, char *out, size_t n)
{
    char ip[INET6_ADDRSTRLEN] = "?";
    int port = 0;
    if (addr->sa_family == AF_INET) {
        const struct sockaddr_in *a = (const struct sockaddr_in *)addr;
        uv_ip4_name(a, ip, sizeof(ip));
        port = ntohs(a->sin_port);
        snprintf(out, n, "%s:%d", ip, port);
    } else if (addr->sa_family == AF_INET6) {
        const struct sockaddr_in6 *a = (const struct sockaddr_in6 *)addr;
        uv_ip6_name(a, ip, sizeof(ip));
        port = ntohs(a->sin6_port);
        snprintf(out, n, "[%s]:%d", ip, port);
    } else {
        snprintf(out, n, "?");
    }
}
