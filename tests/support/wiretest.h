/* Speaking the wire protocol by hand, for tests that play a hostile or
 * fake peer (test_adversary, test_limits): blocking framed connections,
 * raw handshakes, a fake coordinator's side of the handshake, and the
 * client requests the tests send. Every wait is bounded; a helper that
 * does not get what it waits for fails the test. */
#ifndef MF_TESTS_WIRETEST_H
#define MF_TESTS_WIRETEST_H

#include <stddef.h>
#include <stdint.h>

#include "../../cli/client.h"
#include "net/auth.h"
#include "net/frame.h"

#define WIRE(name) METROFARM__V1__ENVELOPE__BODY_##name

/* A blocking framed connection over an accepted or connected socket. */
void wt_wrap_fd(struct mf_client *c, int fd);
/* A TCP connection to 127.0.0.1:PORT of host_port. */
int wt_connect(const char *host_port);
/* The next frame within timeout seconds: NULL on timeout or close (then
 * *closed, when given, says which). */
mf_envelope_t *wt_next(struct mf_client *c, double timeout, int *closed);
/* Waits for a frame of one kind, freeing the others (heartbeats). */
mf_envelope_t *wt_expect(struct mf_client *c, int kind, double timeout);
/* Sends one envelope of kind with body (a pointer to its message). */
void wt_send(struct mf_client *c, int kind, void *body);
/* A raw handshake as role (client or worker) with addr; writes the
 * coordinator's nonce. token NULL stops after the Challenge. */
void wt_handshake(struct mf_client *c, const char *addr, int role, const char *token,
                  uint8_t nonce[MF_NONCE_BYTES]);
/* The same, writing our Hello nonce too and returning the Welcome (the
 * caller frees it); with same_process, the Auth also carries the MAC that
 * proves this process (protocol 1.6, net/local_film.h). */
mf_envelope_t *wt_handshake_welcome(struct mf_client *c, const char *addr, int role,
                                    const char *token, int same_process,
                                    uint8_t nonce[MF_NONCE_BYTES], uint8_t mine[MF_NONCE_BYTES]);
/* A round trip: every frame sent before it has been handled. */
void wt_sync(struct mf_client *c);
/* Submits files (each the given blob) and returns the reply (Error or
 * Submitted). */
mf_envelope_t *wt_submit(struct mf_client *c, uint64_t request, const char *const *paths, size_t n,
                         const uint8_t sha[32], uint64_t size, Metrofarm__V1__JobOptions *o);
/* One second at 8x8, 2 groups, a pool of 256. */
void wt_small_options(Metrofarm__V1__JobOptions *o);
void wt_cancel(struct mf_client *c, const char *job);
/* The job's status (one JobQuery round trip): writes its state and
 * message. */
void wt_job_state(struct mf_client *c, const char *job, char *state, size_t state_len,
                  char *message, size_t message_len);
/* Polls the job every 200 ms until its state is one of done, failed or
 * cancelled, or timeout seconds pass; returns 1 when it ended. */
int wt_await_end(struct mf_client *c, const char *job, double timeout, char *state,
                 size_t state_len, char *message, size_t message_len);

/* The fake coordinator's side: Hello, Challenge and the worker's Auth;
 * writes the worker's nonce, ours and its MAC. */
void wt_fake_challenge(struct mf_client *c, uint8_t peer[MF_NONCE_BYTES],
                       uint8_t nonce[MF_NONCE_BYTES], uint8_t mac[MF_MAC_BYTES]);
void wt_send_welcome(struct mf_client *c, const uint8_t *proof, size_t proof_len);
/* The fake coordinator's whole handshake, proving token. */
void wt_welcome_proven(struct mf_client *c, const char *token);
/* A blob the worker asked for (request): its FetchBegin and one chunk. */
void wt_serve_blob(struct mf_client *c, uint64_t request, const uint8_t sha[32], const void *bytes,
                   size_t n);

#endif
