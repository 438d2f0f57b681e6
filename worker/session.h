/* The worker's connection to its coordinator: connecting (again, with
 * capped exponential back-off and jitter), the handshake in which the
 * coordinator proves it knows the token, heartbeats, the dispatch of the
 * frames it sends, and the clean shutdown (last deltas out, then close).
 * Loop thread only, except mf_worker_stop's async. */
#ifndef MF_WORKER_SESSION_H
#define MF_WORKER_SESSION_H

#include "internal.h"

/* The session's timers and asyncs on w->loop (heartbeats start now). */
void mf_session_init(struct mf_worker *w);
/* Connects for the first time. */
void mf_session_start(struct mf_worker *w);
/* Closes the connection and the session's handles; the caller runs the
 * loop until they are closed. */
void mf_session_close(struct mf_worker *w);
/* The seam for in-process harnesses (tests/fuzz/fuzz_worker_frames.c):
 * the session on a detached connection (net/conn.h: mf_conn_feed in, a
 * counting sink out) instead of a socket to the coordinator; with ready,
 * as if a 1.3 coordinator had proved the token, else its Hello is sent
 * and the handshake awaits a Challenge. 0 or MF_ENOMEM. */
int mf_session_attach_detached(struct mf_worker *w, int ready);
/* Sends env on the connection, if there is one (env is borrowed): 0 when
 * it is queued, else an error (no connection, one closing, or the frame
 * could not be packed or queued). */
int mf_session_send(struct mf_worker *w, mf_envelope_t *env);
/* The coordinator's heartbeat period (seconds; ignored when not positive, over an hour
 * or unchanged). */
void mf_session_set_heartbeat(struct mf_worker *w, double seconds);

#endif
