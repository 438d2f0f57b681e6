/* Film deltas between a worker and a coordinator of one process (the
 * embedded farm of `metrofarm render`): the worker leaves a delta's floats
 * here and sends a token in its FilmDelta instead of the film; the
 * coordinator takes the floats by the token. The film then crosses no
 * socket, and is neither packed, assembled, unpacked nor staged (at
 * 1024x1024, 16 leases move 200 MB a round: docs/BENCHMARKS.md).
 *
 * Each side proves that it runs in this process with a MAC, under a key
 * the process drew at random and never sends, of the other side's nonce:
 * the worker's Auth over the coordinator's challenge, the coordinator's
 * Welcome over the worker's Hello nonce. The labels differ, so neither
 * MAC can be replayed as the other. A film is left under the session
 * (the Welcome's connection number) it was sent on, and only that
 * session's peer can take it. */
#ifndef MF_NET_LOCAL_FILM_H
#define MF_NET_LOCAL_FILM_H

#include <stddef.h>
#include <stdint.h>

#include "net/auth.h"

enum mf_local_side { MF_LOCAL_WORKER, MF_LOCAL_COORDINATOR };

/* The MAC side proves with over the peer's nonce; 0, or MF_EIO when no
 * random bytes could be had for the key. */
int mf_local_film_prove(enum mf_local_side side, const uint8_t nonce[MF_NONCE_BYTES],
                        uint8_t mac[MF_MAC_BYTES]);
/* 1 when mac is side's MAC of nonce under this process's key (constant
 * time). */
int mf_local_film_check(enum mf_local_side side, const uint8_t nonce[MF_NONCE_BYTES],
                        const uint8_t *mac, size_t mac_len);

/* A connection number no other connection of this process has had, from
 * 1 on, for every coordinator of the process alike (a film is left under
 * it, so two coordinators' numbers must not meet). */
uint64_t mf_local_film_next_session(void);

/* Leaves rgb (floats floats, malloc'd) under a new token for session,
 * owned by owner until taken; returns the token, or 0 (rgb stays the
 * caller's) without memory. */
uint64_t mf_local_film_put(const void *owner, uint64_t session, float *rgb, size_t floats);
/* The floats under token, now the caller's to free, or NULL when there
 * is none for session (taken already, dropped, never put, or another
 * session's, which stays). */
float *mf_local_film_take(uint64_t token, uint64_t session, size_t *floats);
/* Bytes left by owner and not yet taken. */
size_t mf_local_film_bytes(const void *owner);
/* Frees what owner left and nobody took (its connection went away). */
void mf_local_film_drop(const void *owner);

#endif
