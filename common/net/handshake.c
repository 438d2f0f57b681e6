#include "net/handshake.h"

#include <stdio.h>
#include <string.h>

#include "base/error.h"
#include "net/local_film.h"

#define WIRE(name) METROFARM__V1__ENVELOPE__BODY_##name

int mf_handshake_start(struct mf_handshake *h, const char *token, int role, const char *name,
                       unsigned cores)
{
    memset(h, 0, sizeof(*h));
    h->token = token ? token : "";
    h->state = MF_HANDSHAKE_HELLO_SENT;
    if (mf_auth_nonce(h->nonce) < 0)
        return MF_EIO;
    metrofarm__v1__hello__init(&h->hello);
    h->hello.role = (Metrofarm__V1__Role)role;
    h->hello.major = MF_PROTO_MAJOR;
    h->hello.minor = MF_PROTO_MINOR;
    h->hello.build = (char *)MF_BUILD_ID;
    h->hello.cores = cores;
    h->hello.name = (char *)name;
    h->hello.nonce.data = h->nonce;
    h->hello.nonce.len = MF_NONCE_BYTES;
    metrofarm__v1__envelope__init(&h->out);
    h->out.body_case = WIRE(HELLO);
    h->out.hello = &h->hello;
    return 0;
}

/* The Auth: HMAC(token, nonce) over exactly the 32 bytes of the one
 * Challenge. Answering only that length, only once, is what keeps a peer
 * from being an oracle for HMAC(token, anything), the coordinator's proof
 * included. */
static int on_challenge(struct mf_handshake *h, const Metrofarm__V1__Challenge *c, char *why,
                        size_t why_len)
{
    if (h->state != MF_HANDSHAKE_HELLO_SENT) {
        snprintf(why, why_len, "the coordinator sent a second challenge");
        return MF_EPROTO;
    }
    if (c->nonce.len != MF_NONCE_BYTES) {
        snprintf(why, why_len, "the coordinator's challenge is %zu bytes, not %d", c->nonce.len,
                 MF_NONCE_BYTES);
        return MF_EPROTO;
    }
    memcpy(h->challenge, c->nonce.data, MF_NONCE_BYTES);
    mf_auth_mac(h->token, h->challenge, MF_NONCE_BYTES, h->mac);
    metrofarm__v1__auth__init(&h->auth);
    h->auth.mac.data = h->mac;
    h->auth.mac.len = MF_MAC_BYTES;
    if (h->same_process && mf_local_film_prove(MF_LOCAL_WORKER, h->challenge, h->local_mac) == 0) {
        h->auth.same_process.data = h->local_mac;
        h->auth.same_process.len = MF_MAC_BYTES;
    }
    metrofarm__v1__envelope__init(&h->out);
    h->out.body_case = WIRE(AUTH);
    h->out.auth = &h->auth;
    h->state = MF_HANDSHAKE_AUTH_SENT;
    return 0;
}

static int on_welcome(struct mf_handshake *h, const Metrofarm__V1__Welcome *w, char *why,
                      size_t why_len)
{
    if (h->state != MF_HANDSHAKE_AUTH_SENT) {
        snprintf(why, why_len, "the coordinator sent welcome before it challenged us");
        return MF_EPROTO;
    }
    if (w->proof.len == 0) {
        snprintf(why, why_len,
                 "the coordinator did not prove it knows the token (protocol 1.0?): "
                 "run a coordinator of protocol 1.1 or later");
        return MF_EPROTO;
    }
    if (!mf_auth_check_coordinator_proof(h->token, h->nonce, h->challenge, w->proof.data,
                                         w->proof.len)) {
        snprintf(why, why_len, "the coordinator's proof does not match our token");
        return MF_EPROTO;
    }
    h->coordinator_minor = w->minor > 0 ? w->minor : 1;
    h->coordinator_same_process = h->auth.same_process.len > 0 &&
                                  mf_local_film_check(MF_LOCAL_COORDINATOR, h->nonce,
                                                      w->same_process.data, w->same_process.len);
    h->connection = w->connection;
    h->state = MF_HANDSHAKE_DONE;
    return 1;
}

int mf_handshake_step(struct mf_handshake *h, const mf_envelope_t *in, char *why, size_t why_len)
{
    switch (in->body_case) {
    case WIRE(CHALLENGE):
        return on_challenge(h, in->challenge, why, why_len);
    case WIRE(WELCOME):
        return on_welcome(h, in->welcome, why, why_len);
    case WIRE(ERROR):
        snprintf(why, why_len, "coordinator refused the connection: %s",
                 in->error->message ? in->error->message : "?");
        return MF_EPROTO;
    default:
        snprintf(why, why_len, "unexpected %s during the handshake", mf_frame_kind(in));
        return MF_EPROTO;
    }
}
