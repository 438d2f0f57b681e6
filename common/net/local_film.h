/* Film deltas between a worker and a coordinator of one process (the
 * embedded farm of `metrofarm render`): the worker leaves a delta's floats
 * here and sends a token in its FilmDelta instead of the film; the
 * coordinator takes the floats by the token. The film then crosses no
 * socket, and is neither packed, assembled, unpacked nor staged (at
 * 1024x1024, 16 leases move 200 MB a round: docs/BENCHMARKS.md).
 *
 * Only a peer that proved it runs in the coordinator's process may send
 * tokens: its Auth carries a MAC, under a key this process drew at random
 * and never sends, of the coordinator's challenge (mf_local_film_mac). */
#ifndef MF_NET_LOCAL_FILM_H
#define MF_NET_LOCAL_FILM_H

#include <stddef.h>
#include <stdint.h>

#include "net/auth.h"

/* The MAC of a challenge under this process's key; 0, or MF_EIO when no
 * random bytes could be had for the key. */
int mf_local_film_mac(const uint8_t nonce[MF_NONCE_BYTES], uint8_t mac[MF_MAC_BYTES]);
/* 1 when mac is that MAC, compared in constant time. */
int mf_local_film_check(const uint8_t nonce[MF_NONCE_BYTES], const uint8_t *mac, size_t mac_len);

/* Leaves rgb (floats floats, malloc'd) under a new token, owned by owner
 * until taken; returns the token, or 0 (rgb stays the caller's) without
 * memory. */
uint64_t mf_local_film_put(const void *owner, float *rgb, size_t floats);
/* The floats under token, now the caller's to free, or NULL when there
 * is no such token (taken already, dropped, or never put). */
float *mf_local_film_take(uint64_t token, size_t *floats);
/* Bytes left by owner and not yet taken. */
size_t mf_local_film_bytes(const void *owner);
/* Frees what owner left and nobody took (its connection went away). */
void mf_local_film_drop(const void *owner);

#endif
