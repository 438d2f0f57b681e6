#include "admission.h"

#include <math.h>

#include "net/frame.h"

#define WIRE(name) METROFARM__V1__ENVELOPE__BODY_##name

/* One row per kind a peer may send after the handshake: who may send it.
 * A kind that is in no row (Hello, Auth, and everything only the
 * coordinator sends) closes the connection. */
#define MF_ADMISSION_ROLES(X)                                                                      \
    X(FILM_DELTA, 0, 1)                                                                            \
    X(HEARTBEAT, 0, 1)                                                                             \
    X(BLOB_REQUEST, 0, 1)                                                                          \
    X(BLOB, 1, 0)                                                                                  \
    X(SUBMIT, 1, 0)                                                                                \
    X(JOB_QUERY, 1, 0)                                                                             \
    X(WATCH, 1, 0)                                                                                 \
    X(CANCEL, 1, 0)                                                                                \
    X(FETCH, 1, 0)                                                                                 \
    X(WORKERS_QUERY, 1, 0)

int mf_admission_may_send(int role, int body_case)
{
    int worker = role == METROFARM__V1__ROLE__ROLE_WORKER;
    int client = role == METROFARM__V1__ROLE__ROLE_CLIENT;
#define MF_ADMISSION_ROW(kind, by_client, by_worker)                                               \
    if (body_case == (int)WIRE(kind))                                                              \
        return (client && (by_client)) || (worker && (by_worker));
    MF_ADMISSION_ROLES(MF_ADMISSION_ROW)
#undef MF_ADMISSION_ROW
    return 0;
}

uint64_t mf_admission_max_mutations(size_t chains, double seconds)
{
    double n =
        (double)(chains > 0 ? chains : 1) * MF_ADMISSION_CHAIN_RATE * (fmax(seconds, 0.0) + 1.0);
    return n >= 1e18 ? (uint64_t)1e18 : (uint64_t)n;
}
