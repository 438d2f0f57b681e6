/* The dispatch of a peer's frames: one table row per kind of frame a peer
 * may send, with the roles and connection states it is taken in and the
 * handler that owns it. A frame that is in no row, or comes from a role or
 * in a state its row does not allow, closes the connection here, with one
 * message that names the frame, the role and the state. */
#include "coord_int.h"

#include <stddef.h>

#define ROLE_BIT(r) (1u << (r))
#define ANY_ROLE                                                                                   \
    (ROLE_BIT(METROFARM__V1__ROLE__ROLE_UNSPECIFIED) |                                             \
     ROLE_BIT(METROFARM__V1__ROLE__ROLE_CLIENT) | ROLE_BIT(METROFARM__V1__ROLE__ROLE_WORKER))
#define BY_CLIENT ROLE_BIT(METROFARM__V1__ROLE__ROLE_CLIENT)
#define BY_WORKER ROLE_BIT(METROFARM__V1__ROLE__ROLE_WORKER)
#define IN_HELLO (1u << PEER_HELLO)
#define IN_CHALLENGED (1u << PEER_CHALLENGED)
#define IN_READY (1u << PEER_READY)

/* (kind, Envelope field, handler, roles, states). Hello and Auth are the
 * handshake (server.c); the rest need a good Auth first. */
#define DISPATCH_TABLE(X)                                                                          \
    X(HELLO, hello, server_on_hello, ANY_ROLE, IN_HELLO)                                           \
    X(AUTH, auth, server_on_auth, ANY_ROLE, IN_CHALLENGED)                                         \
    X(FILM_DELTA, film_delta, delta_on_film, BY_WORKER, IN_READY)                                  \
    X(HEARTBEAT, heartbeat, delta_on_heartbeat, BY_WORKER, IN_READY)                               \
    X(BLOB_REQUEST, blob_request, blobs_on_request, BY_WORKER, IN_READY)                           \
    X(BLOB, blob, blobs_on_chunk, BY_CLIENT, IN_READY)                                             \
    X(SUBMIT, submit, intake_on_submit, BY_CLIENT, IN_READY)                                       \
    X(JOB_QUERY, job_query, query_on_job_query, BY_CLIENT, IN_READY)                               \
    X(WATCH, watch, query_on_watch, BY_CLIENT, IN_READY)                                           \
    X(CANCEL, cancel, query_on_cancel, BY_CLIENT, IN_READY)                                        \
    X(FETCH, fetch, query_on_fetch, BY_CLIENT, IN_READY)                                           \
    X(WORKERS_QUERY, workers_query, query_on_workers, BY_CLIENT, IN_READY)

/* Each row's handler takes its own message out of the envelope. */
#define DISPATCH_ADAPTER(kind, field, handler, roles, states)                                      \
    static void dispatch_##field(struct peer *p, const mf_envelope_t *env)                         \
    {                                                                                              \
        handler(p, env->field);                                                                    \
    }
DISPATCH_TABLE(DISPATCH_ADAPTER)
#undef DISPATCH_ADAPTER

struct route {
    unsigned body_case, roles, states;
    void (*handle)(struct peer *p, const mf_envelope_t *env);
};

#define DISPATCH_ROW(kind, field, handler, roles, states)                                          \
    {WIRE(kind), roles, states, dispatch_##field},
static const struct route routes[] = {DISPATCH_TABLE(DISPATCH_ROW)};
#undef DISPATCH_ROW

static const char *role_name(int role)
{
    return role == METROFARM__V1__ROLE__ROLE_WORKER   ? "a worker"
           : role == METROFARM__V1__ROLE__ROLE_CLIENT ? "a client"
                                                      : "a peer";
}

static const char *state_name(enum peer_state s)
{
    return s == PEER_HELLO ? "before its hello" : s == PEER_CHALLENGED ? "before its auth" : "";
}

void dispatch_frame(struct peer *p, const mf_envelope_t *env)
{
    const struct route *r = NULL;
    for (size_t i = 0; i < sizeof(routes) / sizeof(routes[0]) && r == NULL; i++)
        if (routes[i].body_case == (unsigned)env->body_case)
            r = &routes[i];
    if (r == NULL || !(r->roles & ROLE_BIT(p->role)) || !(r->states & (1u << p->state))) {
        const char *state = state_name(p->state);
        server_refuse(p, &p->co->bad_frames, "%s%s%s may not send %s", role_name(p->role),
                      state[0] ? " " : "", state, mf_frame_kind(env));
        return;
    }
    r->handle(p, env);
}
