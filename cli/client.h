/* A blocking client of the coordinator for the command line: connect and
 * authenticate, send frames, wait for frames with a timeout. Off loopback
 * (or when asked) the frames travel in TLS 1.3 keyed by the token
 * (net/tls.h), the rule the worker follows too. */
#ifndef MF_CLI_CLIENT_H
#define MF_CLI_CLIENT_H

#include <stddef.h>
#include <stdint.h>

#include "net/frame.h"

struct mf_client_frame;
struct mf_tls;
struct mf_tls_ctx;

struct mf_client {
    int fd;
    struct mf_frame_reader reader;
    struct mf_client_frame *head, *tail;
    size_t limit;
    uint64_t next_request;
    struct mf_tls_ctx *tls_ctx; /* owned when made by a connect, else borrowed */
    struct mf_tls *tls;         /* NULL: plaintext */
    int owns_ctx;
};

/* Connects to HOST:PORT and completes the handshake as a client. token may
 * be NULL (no token). Returns 0, or a negative code with the reason (then
 * nothing is left to close; closing again is harmless). */
int mf_client_connect(struct mf_client *c, const char *host_port, const char *token, double timeout,
                      char *why, size_t why_len);
/* The same in another role (benchmarks speak the worker protocol). */
int mf_client_connect_as(struct mf_client *c, const char *host_port, const char *token, int role,
                         const char *name, unsigned cores, double timeout, char *why,
                         size_t why_len);
/* mf_client_connect with TLS even to a loopback coordinator when force_tls
 * is set (the command line's --tls). */
int mf_client_connect_tls(struct mf_client *c, const char *host_port, const char *token,
                          int force_tls, double timeout, char *why, size_t why_len);
/* Starts TLS on a connected socket (c->fd, as after wt_wrap_fd) with ctx,
 * borrowed for the client's life: a peer's context sends its ClientHello
 * now, a coordinator's waits for one (tests that play a coordinator).
 * Returns 0 or a negative code. */
int mf_client_use_tls(struct mf_client *c, struct mf_tls_ctx *ctx);
int mf_client_send(struct mf_client *c, const mf_envelope_t *env);
/* Waits up to timeout seconds for the next frame: 0 with *out set (free
 * with mf_frame_free), 1 on timeout, or a negative code (connection lost,
 * with why). */
int mf_client_recv(struct mf_client *c, double timeout, mf_envelope_t **out, char *why,
                   size_t why_len);
void mf_client_close(struct mf_client *c);

/* Uploads a file as blob chunks; writes its SHA-256 and size. */
int mf_client_upload(struct mf_client *c, const char *path, uint8_t sha[32], uint64_t *size);
/* Receives a FetchBegin + chunks for request into path (atomically). */
int mf_client_receive_file(struct mf_client *c, uint64_t request, const char *path, double timeout,
                           char *why, size_t why_len);

#endif
