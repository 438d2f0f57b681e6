/* One framed TCP connection on a libuv loop. Only the loop's thread may
 * call these. Frames arrive whole through ops->on_frame; a frame that is
 * malformed, too long or over its allocation budget closes this
 * connection alone, with its reason passed to ops->on_close. With TLS
 * (mf_conn_use_tls) the frames travel inside a TLS 1.3 session keyed by
 * the token (net/tls.h); a record that fails closes the connection with
 * a reason that starts "TLS". */
#ifndef MF_NET_CONN_H
#define MF_NET_CONN_H

#include <stddef.h>
#include <stdint.h>
#include <sys/socket.h>
#include <uv.h>

#include "net/frame.h"

struct mf_conn;
struct mf_tls;
struct mf_tls_ctx;

struct mf_conn_ops {
    /* Takes ownership of env. A negative return closes the connection
     * (the handler may already have closed it with its own reason). */
    int (*on_frame)(struct mf_conn *c, mf_envelope_t *env);
    /* Called once, just before the connection is freed; reason is never
     * NULL. status < 0 when the connection ended on an error. */
    void (*on_close)(struct mf_conn *c, int status, const char *reason);
    /* Optional: outcome of mf_conn_connect (0 or a libuv code). With TLS,
     * 0 comes once the TLS handshake is done; a failed TLS handshake
     * closes the connection with its reason instead. */
    void (*on_connect)(struct mf_conn *c, int status);
    /* Optional: a queued frame was written (c->queued has fallen), so a
     * sender that paces itself on c->queued may send more. */
    void (*on_written)(struct mf_conn *c);
};

struct mf_conn {
    uv_tcp_t tcp;
    uv_loop_t *loop;
    struct mf_frame_reader reader;
    const struct mf_conn_ops *ops;
    void *user;
    size_t queued; /* bytes handed to libuv and not yet written (ciphertext with TLS) */
    size_t limit;  /* frame limit, both directions */
    int closing, status;
    int failed;                 /* mf_conn_fail ran: nothing more is read or dispatched */
    struct mf_tls_ctx *tls_ctx; /* borrowed; NULL: plaintext */
    struct mf_tls *tls;         /* this connection's session, once it is TLS */
    int undecided;              /* accepting with TLS: the first byte decides */
    int peer_loopback;          /* the peer's address is a loopback address */
    int shut;                   /* mf_conn_shutdown ran: nothing more is sent or dispatched */
    int detached;               /* no socket (mf_conn_new_detached) */
    int close_when_written;     /* detached: mf_conn_fail's Error waits to be "written" */
    int paused;                 /* mf_conn_pause: the socket is not read */
    uint64_t frames_in, frames_out, bytes_in, bytes_out;
    char peer[64];
    char reason[200];
};

/* A new, unconnected connection (uv_tcp_init done); NULL on no memory. */
struct mf_conn *mf_conn_new(uv_loop_t *loop, const struct mf_conn_ops *ops, void *user,
                            size_t limit);
/* A connection with no socket, for in-process harnesses (tests/fuzz): what
 * it is sent is counted (frames_out, bytes_out, queued) and dropped, what
 * mf_conn_feed gives it is read as if from a loopback peer in plaintext,
 * and mf_conn_detached_written stands for libuv finishing the writes.
 * Closing it closes its unopened handle as usual. */
struct mf_conn *mf_conn_new_detached(uv_loop_t *loop, const struct mf_conn_ops *ops, void *user,
                                     size_t limit);
/* Bytes "read" by a detached connection: framed, dispatched and refused
 * exactly as bytes from its socket would be. */
void mf_conn_feed(struct mf_conn *c, const uint8_t *data, size_t n);
/* A detached connection's queued bytes count as written: queued falls to
 * 0, then ops->on_written runs (or the connection closes, after
 * mf_conn_fail). */
void mf_conn_detached_written(struct mf_conn *c);
/* TLS for this connection, before mf_conn_start or mf_conn_connect; ctx is
 * borrowed for the connection's life. With a peer's context
 * (mf_tls_ctx_create_client) mf_conn_connect starts a TLS handshake and
 * frames sent before it completes wait for it. With the coordinator's
 * (mf_tls_ctx_create_server) the first byte the peer sends decides: a TLS
 * handshake record starts TLS; anything else is taken as plaintext
 * frames from a loopback peer only, and from any other peer gets an
 * Error and the connection closes. Returns 0. */
int mf_conn_use_tls(struct mf_conn *c, struct mf_tls_ctx *ctx);
/* The TLS identity ("client" or "worker") the peer's key was chosen by on
 * an accepted TLS connection; NULL on plaintext or before the handshake. */
const char *mf_conn_tls_identity(const struct mf_conn *c);
/* After uv_accept into c->tcp (or a successful connect): starts reading. */
int mf_conn_start(struct mf_conn *c);
/* Connects to addr; ops->on_connect reports the outcome, and reading
 * starts by itself on success. */
int mf_conn_connect(struct mf_conn *c, const struct sockaddr *addr);
int mf_conn_send(struct mf_conn *c, const mf_envelope_t *env);
/* Changes the frame limit of both directions from the next frame on, even
 * for bytes already read (the coordinator raises it after a good Auth). */
void mf_conn_set_limit(struct mf_conn *c, size_t limit);
/* Sends an Error frame, then closes once it is written. No frame is
 * dispatched after it, not even one already read in the same buffer. */
void mf_conn_fail(struct mf_conn *c, uint32_t code, uint64_t request, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));
void mf_conn_close(struct mf_conn *c, int status, const char *reason);
/* Back-pressure: with pause set, nothing more is read from the socket
 * (frames already read are still dispatched) until it is called again
 * with pause 0. A no-op on a closing, failed or detached connection. */
void mf_conn_pause(struct mf_conn *c, int pause);
/* A clean end from this side: once every frame queued so far is written,
 * the write side is shut, so the peer reads our last frame and then the
 * end of the stream (closing at once instead, with the peer's frames
 * unread, makes the kernel reset the connection, and the peer may lose
 * what we sent last). Nothing more can be sent; frames still read are
 * dropped unread; the connection closes (ops->on_close, status 0) when the
 * peer closes its side. The caller bounds the wait with mf_conn_close.
 * Returns 0, MF_EIO when already closing or shut, or a libuv code. */
int mf_conn_shutdown(struct mf_conn *c);

/* Parses "HOST:PORT" ("[v6]:PORT" for IPv6); HOST may be a name, resolved
 * now. Returns 0 or MF_EINVAL with the reason in why. */
int mf_net_resolve(const char *host_port, struct sockaddr_storage *out, char *why, size_t why_len);
/* 1 when the address is a loopback address (127/8 or ::1). */
int mf_net_is_loopback(const struct sockaddr *addr);
void mf_net_format(const struct sockaddr *addr, char *out, size_t n);

#endif
