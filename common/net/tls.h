/* TLS 1.3 with the farm's tokens as external pre-shared keys (OpenSSL
 * libssl), as an engine without I/O: ciphertext read from the network
 * goes in, plaintext comes out to a callback; plaintext to send goes in,
 * ciphertext to write comes out. mf_conn (the daemons) and the command
 * line's blocking client both drive it; docs/security.md, "Transport".
 *
 * Keys: PSK(role) = HKDF-SHA256(token, salt "metrofarm/v1 tls psk",
 * info = the role's identity, "client" or "worker"), 32 bytes. The PSK
 * identity sent in the ClientHello is the role, so the coordinator picks
 * the key by identity. Only TLS 1.3, only SHA-256 suites, key exchange
 * with (EC)DHE, no session tickets, no certificates: a handshake that
 * does not use the PSK fails, so each end knows the other holds the
 * token, and nobody else can read, change, inject or replay records.
 *
 * A context is shared read-only by the sessions of one loop's thread (one
 * context per daemon). Sessions are used from one thread at a time. */
#ifndef MF_NET_TLS_H
#define MF_NET_TLS_H

#include <stddef.h>
#include <stdint.h>

#include "net/frame.h"

#define MF_TLS_PSK_BYTES 32
/* The first byte of a TLS handshake record. A frame cannot start with it
 * before authentication (its length would be 0x16xxxxxx, far over the
 * limit), so the coordinator tells TLS from a plaintext frame by it. */
#define MF_TLS_RECORD_HANDSHAKE 0x16

struct mf_tls_ctx;
struct mf_tls;

/* The PSK of role ("client" or "worker") under token (non-empty). */
int mf_tls_derive_psk(const char *token, const char *role, uint8_t psk[MF_TLS_PSK_BYTES]);

/* The coordinator's context: a ClientHello naming identity "client" is
 * keyed by client_token (NULL or empty: no client is admitted over TLS),
 * "worker" by worker_token (NULL or empty: the client token); one of
 * them must be set. Both are used now, not kept. Returns 0 or
 * MF_EINVAL / MF_ETLS with the reason in why. */
int mf_tls_ctx_create_server(struct mf_tls_ctx **out, const char *client_token,
                             const char *worker_token, char *why, size_t why_len);
/* A peer's context: it connects as role ("client" or "worker") with the
 * key derived from token (non-empty), used now, not kept. */
int mf_tls_ctx_create_client(struct mf_tls_ctx **out, const char *token, const char *role,
                             char *why, size_t why_len);
/* The rule the worker and the command line share: a peer uses TLS to a
 * coordinator whose address is not loopback, and to any with force set.
 * Then *out is a peer's context for role (token needed, else MF_EINVAL
 * with the reason); otherwise *out is NULL (plaintext on loopback). */
struct sockaddr;
int mf_tls_ctx_for_coordinator(struct mf_tls_ctx **out, const struct sockaddr *coordinator,
                               int force, const char *token, const char *role, char *why,
                               size_t why_len);
/* 1 for a coordinator's context. */
int mf_tls_ctx_is_server(const struct mf_tls_ctx *ctx);
/* No-op on NULL. Every session made from ctx must be destroyed first. */
void mf_tls_ctx_destroy(struct mf_tls_ctx *ctx);

/* A session borrows ctx for its life. A client session has its
 * ClientHello ready to send at once (mf_tls_take_out). */
int mf_tls_create(struct mf_tls **out, struct mf_tls_ctx *ctx);
void mf_tls_destroy(struct mf_tls *t);

/* Receives plaintext; a negative return stops feeding and is returned by
 * mf_tls_feed. */
typedef int (*mf_tls_plain_fn)(void *user, const uint8_t *data, size_t len);
/* Feeds n bytes read from the network: advances the handshake and passes
 * every whole record's plaintext to plain. Returns 0; 1 when the peer
 * ended the session (close_notify); MF_ETLS with the reason in why
 * ("TLS: ...", OpenSSL's words) on any failure: a record that does not
 * authenticate, a handshake without the PSK, not TLS at all. After a
 * failure the session is dead: feed no more. */
int mf_tls_feed(struct mf_tls *t, const uint8_t *in, size_t n, mf_tls_plain_fn plain, void *user,
                char *why, size_t why_len);
/* mf_tls_feed with the plaintext going into the frame reader r: each
 * whole frame goes to on_frame(user, env), as with mf_frame_reader_feed,
 * whose negative codes (and why) it returns too. */
int mf_tls_feed_frames(struct mf_tls *t, const uint8_t *in, size_t n, struct mf_frame_reader *r,
                       int (*on_frame)(void *user, mf_envelope_t *env), void *user, char *why,
                       size_t why_len);
/* Encrypts n bytes of plaintext. Before the handshake is done they are
 * held and encrypted when it completes. Returns 0 or MF_ENOMEM/MF_ETLS. */
int mf_tls_write(struct mf_tls *t, const uint8_t *data, size_t n);
/* Takes the ciphertext waiting to be sent: *buf (the caller frees it) and
 * *len, or NULL and 0 when there is none. Returns 0 or MF_ENOMEM. */
int mf_tls_take_out(struct mf_tls *t, uint8_t **buf, size_t *len);
/* 1 once the handshake is done (with the PSK). */
int mf_tls_established(const struct mf_tls *t);
/* The PSK identity the peer used ("client" or "worker"), on an
 * established coordinator session; NULL otherwise. The pointer lives as
 * long as t. */
const char *mf_tls_identity(const struct mf_tls *t);

#endif
