/* Film deltas: the executor takes a lease's film since its last delta and
 * the chains' counters into a FilmDelta (under w->lock), queues it, and
 * wakes the loop, which alone sends it. w->queued_bytes covers a delta
 * from its queueing until the socket has written it, so that the executor
 * can pause while the connection is behind. */
#ifndef MF_WORKER_WDELTA_H
#define MF_WORKER_WDELTA_H

#include "internal.h"
#include "net/delta_codec.h"
#include "render/mlt.h"

struct wlease;

/* One delta, in parts frames: one dense FilmDelta to a 1.1 coordinator;
 * to a 1.2 one its non-zero tiles, compressed (common/net/delta_codec.h;
 * raw to a loopback 1.5 one), a range of them per frame. The counters are
 * in the final part. */
struct wdelta {
    Metrofarm__V1__FilmDelta head; /* taken under the lock: lease, sequence, counters */
    int width, height, tiled, codec;
    int local; /* its film stays in memory for a coordinator of this process (1.6) */
    size_t parts;
    mf_envelope_t *env;          /* parts */
    Metrofarm__V1__FilmDelta *d; /* parts */
    Metrofarm__V1__FilmTile *tiles, **tile_ptrs;
    struct mf_delta_encoding enc;
    float *rgb;           /* a dense delta's floats */
    struct mf_film *film; /* the lease's, borrowed until encoded: taken into rgb then */
    size_t bytes;         /* what it holds of w->queued_bytes */
    size_t dense_bytes;   /* its film as dense floats (benchmarks) */
    /* A lease handed back (1.4): its chains' states, owned, and their
     * messages in head, borrowing them. */
    struct mf_chain_state *states;
    size_t state_count, bytes_states;
    Metrofarm__V1__ChainState *state_msgs, **state_ptrs;
    Metrofarm__V1__PssStream *streams, **stream_ptrs;
    struct wdelta *next;
};

/* The counters of l since its last delta, and room for its film, which
 * mf_wdelta_encode takes (the executor's, between rounds: no lock needed,
 * so that the leases' films are taken on all render threads at once); or
 * NULL when out of memory (the film is then kept for the next one). Under
 * w->lock. */
struct wdelta *mf_wdelta_take(struct mf_worker *w, struct wlease *l, double seconds, int last);
/* Takes the lease's film into m, then makes m's frames (m NULL:
 * nothing): tiles compressed, one dense frame, or for a coordinator of
 * this process one frame naming the film, which is left in memory when it
 * is sent. The executor calls it outside w->lock, before pushing m, so
 * that a 4K film's compression does not hold up the loop thread's
 * heartbeats. Returns 0 or MF_ENOMEM (m must then be freed, not
 * pushed). */
int mf_wdelta_encode(struct mf_worker *w, struct wdelta *m);
/* Queues m (NULL: nothing), encoded, for the loop; takes ownership. Under
 * w->lock. */
void mf_wdelta_push(struct mf_worker *w, struct wdelta *m);
/* Loop thread: sends what the executor queued (while the handshake is
 * done; otherwise drops it). Takes w->lock. */
void mf_wdelta_flush(struct mf_worker *w);
void mf_wdelta_free(struct wdelta *m);
/* Loop thread: hands a lease back at once, with the reason it cannot run
 * (refused may be NULL: it ended before it rendered anything). */
void mf_wdelta_send_refusal(struct mf_worker *w, uint64_t lease, uint64_t epoch, uint64_t seq,
                            const char *refused);

#endif
