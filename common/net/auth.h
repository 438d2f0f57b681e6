/* Authentication and content hashes (OpenSSL libcrypto): the handshake's
 * HMAC-SHA256 proofs over random nonces, token files, SHA-256 of blobs. */
#ifndef MF_NET_AUTH_H
#define MF_NET_AUTH_H

#include <stddef.h>
#include <stdint.h>

#define MF_NONCE_BYTES 32
#define MF_MAC_BYTES 32
#define MF_SHA256_BYTES 32
#define MF_TOKEN_MAX 512

int mf_auth_nonce(uint8_t nonce[MF_NONCE_BYTES]);
void mf_auth_mac(const char *token, const uint8_t *nonce, size_t nonce_len,
                 uint8_t mac[MF_MAC_BYTES]);
/* 1 when mac is HMAC(token, nonce), compared in constant time. */
int mf_auth_check(const char *token, const uint8_t *nonce, size_t nonce_len, const uint8_t *mac,
                  size_t mac_len);

/* The coordinator's proof that it knows the token (protocol 1.1):
 * HMAC-SHA256(token, "metrofarm/v1 coordinator proof" || peer_nonce ||
 * nonce), peer_nonce from Hello and nonce from Challenge. A peer's Auth is
 * the HMAC of exactly MF_NONCE_BYTES bytes, this one of 94: neither can be
 * replayed as the other, as long as a peer answers only 32-byte nonces. */
void mf_auth_coordinator_proof(const char *token, const uint8_t peer_nonce[MF_NONCE_BYTES],
                               const uint8_t nonce[MF_NONCE_BYTES], uint8_t mac[MF_MAC_BYTES]);
/* 1 when proof is that proof, compared in constant time. */
int mf_auth_check_coordinator_proof(const char *token, const uint8_t peer_nonce[MF_NONCE_BYTES],
                                    const uint8_t nonce[MF_NONCE_BYTES], const uint8_t *proof,
                                    size_t proof_len);

/* Reads a token (first line, surrounding white space removed) into out.
 * Refuses, with the reason in why, a file that others can read or write,
 * an empty token, or one longer than MF_TOKEN_MAX - 1. */
int mf_auth_read_token(const char *path, char out[MF_TOKEN_MAX], char *why, size_t why_len);

void mf_sha256(const void *data, size_t n, uint8_t out[MF_SHA256_BYTES]);
/* SHA-256 of a file's bytes; also returns its size. */
int mf_sha256_file(const char *path, uint8_t out[MF_SHA256_BYTES], uint64_t *size);
/* Incremental SHA-256; NULL when out of memory. */
struct mf_sha256_ctx;
struct mf_sha256_ctx *mf_sha256_begin(void);
void mf_sha256_update(struct mf_sha256_ctx *c, const void *data, size_t n);
/* Writes the digest (when out is not NULL) and frees c. */
void mf_sha256_end(struct mf_sha256_ctx *c, uint8_t out[MF_SHA256_BYTES]);

/* 64 lower-case hex digits and a NUL. */
void mf_sha256_hex(const uint8_t sha[MF_SHA256_BYTES], char hex[65]);

#endif
