/* What the coordinator accepts from a peer, without I/O (design section 7,
 * docs/security.md): how large a frame may be before authentication, how
 * many bytes may wait to be sent to one connection, and how many mutations
 * a worker's delta can plausibly carry. Which role may send which frame in
 * which state is dispatch.c's table. */
#ifndef MF_COORD_ADMISSION_H
#define MF_COORD_ADMISSION_H

#include <stddef.h>
#include <stdint.h>

#include "engine/engine.h"
#include "net/blob.h"
#include "net/frame.h"

struct mf_scene;

/* Before a good Auth a peer sends only Hello and Auth: a few hundred
 * bytes. */
#define MF_ADMISSION_PREAUTH_FRAME 4096
/* Bytes queued for one connection and not yet written, by default: past
 * it the peer is not reading, and it is dropped. */
#define MF_ADMISSION_DEFAULT_QUEUED (64u << 20)
/* Handshakes one address may have pending at once. */
#define MF_ADMISSION_PENDING_PER_HOST 16
/* Files (results, blobs) one connection may have waiting to be sent. */
#define MF_ADMISSION_MAX_SENDS MF_BLOB_MAX_SENDS
/* The fastest a chain can mutate, per second of wall time: a mutation
 * traces at least one path (about a microsecond at best), so 10^7 is far
 * above any real chain. */
#define MF_ADMISSION_CHAIN_RATE 1e7

/* The most mutations a delta may carry: chains running for seconds since
 * the lease's previous delta (or its issue), plus one second's slack. */
uint64_t mf_admission_max_mutations(size_t chains, double seconds);

/* A Submit's options into e (defaults first, converted by net/wire.c):
 * MF_EINVAL with the option and its bound in why when one is out of
 * bounds (docs/protocol.md). */
int mf_admission_job_options(struct mf_engine_options *e, const Metrofarm__V1__JobOptions *o,
                             char *why, size_t n);
/* What the job costs once its scene is loaded: the pool's weights (one
 * class per depth for MMLT) and the groups' films; MF_EINVAL with why. */
int mf_admission_job_limits(const struct mf_engine_options *opt, const struct mf_scene *scene,
                            char *why, size_t n);

#endif
