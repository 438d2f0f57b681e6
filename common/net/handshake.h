/* The peer's side of the handshake (docs/protocol.md, "Handshake"), shared
 * by the worker and the command line client: a Hello with our nonce, an
 * Auth answering the coordinator's one Challenge, and a Welcome accepted
 * only with the coordinator's proof that it knows the token. Frames in,
 * frames out: the caller does the I/O. */
#ifndef MF_NET_HANDSHAKE_H
#define MF_NET_HANDSHAKE_H

#include <stddef.h>
#include <stdint.h>

#include "net/auth.h"
#include "net/frame.h"

enum mf_handshake_state { MF_HANDSHAKE_HELLO_SENT, MF_HANDSHAKE_AUTH_SENT, MF_HANDSHAKE_DONE };

/* The frames in out point into the struct: it must not move while out is
 * being sent. */
struct mf_handshake {
    const char *token; /* borrowed */
    enum mf_handshake_state state;
    uint8_t nonce[MF_NONCE_BYTES];     /* ours, sent in Hello */
    uint8_t challenge[MF_NONCE_BYTES]; /* the coordinator's */
    uint8_t mac[MF_MAC_BYTES];
    int same_process;                /* set before the Challenge: prove it (1.6) */
    uint8_t local_mac[MF_MAC_BYTES]; /* that proof */
    Metrofarm__V1__Hello hello;
    Metrofarm__V1__Auth auth;
    mf_envelope_t out; /* the frame to send after _start, or after a step that returned 0 */
    unsigned coordinator_minor; /* from Welcome once done: 1.2 says it; 1 before */
    /* From Welcome once done: the coordinator took our proof and proved
     * it is of this process too (1.6); and its number for this connection. */
    int coordinator_same_process;
    uint64_t connection;
};

/* Draws our nonce and makes h->out the Hello. token (NULL: no token) and
 * name are borrowed: token for the life of h, name until out is sent.
 * Returns 0, or MF_EIO when there are no random bytes. */
int mf_handshake_start(struct mf_handshake *h, const char *token, int role, const char *name,
                       unsigned cores);

/* One frame received before the handshake is done (borrowed). Returns 0
 * with h->out the Auth to send (the answer to the Challenge), 1 when the
 * Welcome carries the coordinator's proof, or MF_EPROTO with the reason in
 * why: an Error from the coordinator, a second Challenge or one whose
 * nonce is not MF_NONCE_BYTES long, a Welcome before our Auth or without a
 * valid proof, or any other frame. */
int mf_handshake_step(struct mf_handshake *h, const mf_envelope_t *in, char *why, size_t why_len);

#endif
