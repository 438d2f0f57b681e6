#include "wiretest.h"

#include <netinet/in.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cmocka.h>

#include "base/clock.h"
#include "net/local_film.h"

void wt_wrap_fd(struct mf_client *c, int fd)
{
    memset(c, 0, sizeof(*c));
    c->fd = fd;
    c->limit = MF_FRAME_DEFAULT_LIMIT;
    mf_frame_reader_init(&c->reader, c->limit);
}

int wt_connect(const char *host_port)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in a = {0};
    a.sin_family = AF_INET;
    a.sin_port = htons((uint16_t)atoi(strchr(host_port, ':') + 1));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    assert_int_equal(connect(fd, (struct sockaddr *)&a, sizeof(a)), 0);
    return fd;
}

mf_envelope_t *wt_next(struct mf_client *c, double timeout, int *closed)
{
    mf_envelope_t *e = NULL;
    char why[300];
    int rc = mf_client_recv(c, timeout, &e, why, sizeof(why));
    if (closed)
        *closed = rc < 0;
    return rc == 0 ? e : NULL;
}

mf_envelope_t *wt_expect(struct mf_client *c, int kind, double timeout)
{
    double end = mf_clock_now() + timeout;
    while (mf_clock_now() < end) {
        mf_envelope_t *e = wt_next(c, end - mf_clock_now(), NULL);
        if (e == NULL)
            break;
        if ((int)e->body_case == kind)
            return e;
        mf_frame_free(e);
    }
    fail_msg("no %d frame within %.0f s", kind, timeout);
    return NULL;
}

void wt_send(struct mf_client *c, int kind, void *body)
{
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = (Metrofarm__V1__Envelope__BodyCase)kind;
    /* Every body is one pointer in the oneof's union. */
    env.hello = body;
    assert_int_equal(mf_client_send(c, &env), 0);
}

mf_envelope_t *wt_handshake_welcome(struct mf_client *c, const char *addr, int role,
                                    const char *token, int same_process,
                                    uint8_t nonce[MF_NONCE_BYTES], uint8_t mine[MF_NONCE_BYTES])
{
    wt_wrap_fd(c, wt_connect(addr));
    assert_int_equal(mf_auth_nonce(mine), 0);
    Metrofarm__V1__Hello h = METROFARM__V1__HELLO__INIT;
    h.role = (Metrofarm__V1__Role)role;
    h.major = MF_PROTO_MAJOR;
    h.minor = MF_PROTO_MINOR;
    h.cores = 1;
    h.nonce.data = mine;
    h.nonce.len = MF_NONCE_BYTES;
    wt_send(c, WIRE(HELLO), &h);
    mf_envelope_t *e = wt_expect(c, WIRE(CHALLENGE), 10);
    assert_int_equal(e->challenge->nonce.len, MF_NONCE_BYTES);
    memcpy(nonce, e->challenge->nonce.data, MF_NONCE_BYTES);
    mf_frame_free(e);
    if (token == NULL)
        return NULL;
    uint8_t mac[MF_MAC_BYTES], claim[MF_MAC_BYTES];
    mf_auth_mac(token, nonce, MF_NONCE_BYTES, mac);
    Metrofarm__V1__Auth a = METROFARM__V1__AUTH__INIT;
    a.mac.data = mac;
    a.mac.len = sizeof(mac);
    if (same_process) {
        assert_int_equal(mf_local_film_prove(MF_LOCAL_WORKER, nonce, claim), 0);
        a.same_process.data = claim;
        a.same_process.len = sizeof(claim);
    }
    wt_send(c, WIRE(AUTH), &a);
    e = wt_expect(c, WIRE(WELCOME), 10);
    /* A serial number, not a heap address (L1). */
    assert_true(e->welcome->connection > 0 && e->welcome->connection < 100000);
    return e;
}

void wt_handshake(struct mf_client *c, const char *addr, int role, const char *token,
                  uint8_t nonce[MF_NONCE_BYTES])
{
    uint8_t mine[MF_NONCE_BYTES];
    mf_frame_free(wt_handshake_welcome(c, addr, role, token, 0, nonce, mine));
}

void wt_sync(struct mf_client *c)
{
    Metrofarm__V1__WorkersQuery q = METROFARM__V1__WORKERS_QUERY__INIT;
    q.request = 999;
    wt_send(c, WIRE(WORKERS_QUERY), &q);
    mf_frame_free(wt_expect(c, WIRE(WORKER_LIST), 10));
}

mf_envelope_t *wt_submit(struct mf_client *c, uint64_t request, const char *const *paths, size_t n,
                         const uint8_t sha[32], uint64_t size, Metrofarm__V1__JobOptions *o)
{
    Metrofarm__V1__FileRef refs[4], *refp[4];
    assert_true(n <= 4);
    for (size_t i = 0; i < n; i++) {
        refs[i] = (Metrofarm__V1__FileRef)METROFARM__V1__FILE_REF__INIT;
        refs[i].path = (char *)paths[i];
        refs[i].sha256.data = (uint8_t *)sha;
        refs[i].sha256.len = 32;
        refs[i].size = size;
        refp[i] = &refs[i];
    }
    Metrofarm__V1__Submit s = METROFARM__V1__SUBMIT__INIT;
    s.request = request;
    s.scene = (char *)paths[0];
    s.n_files = n;
    s.files = refp;
    s.options = o;
    wt_send(c, WIRE(SUBMIT), &s);
    mf_envelope_t *e = NULL;
    do {
        mf_frame_free(e);
        e = wt_next(c, 60, NULL);
        assert_non_null(e);
    } while (e->body_case != WIRE(ERROR) && e->body_case != WIRE(SUBMITTED));
    return e;
}

void wt_small_options(Metrofarm__V1__JobOptions *o)
{
    *o = (Metrofarm__V1__JobOptions)METROFARM__V1__JOB_OPTIONS__INIT;
    o->time_budget = 1;
    o->width = 8;
    o->height = 8;
    o->groups = 2;
    o->pool_size = 256;
}

void wt_cancel(struct mf_client *c, const char *job)
{
    Metrofarm__V1__Cancel k = METROFARM__V1__CANCEL__INIT;
    k.request = 77;
    k.job = (char *)job;
    wt_send(c, WIRE(CANCEL), &k);
    mf_frame_free(wt_expect(c, WIRE(CANCELLED), 10));
}

void wt_job_state(struct mf_client *c, const char *job, char *state, size_t state_len,
                  char *message, size_t message_len)
{
    Metrofarm__V1__JobQuery q = METROFARM__V1__JOB_QUERY__INIT;
    q.request = 4242;
    q.job = (char *)job;
    wt_send(c, WIRE(JOB_QUERY), &q);
    mf_envelope_t *e = NULL;
    do {
        mf_frame_free(e);
        e = wt_expect(c, WIRE(JOB_STATUS), 10);
    } while (e->job_status->request != 4242);
    assert_int_equal(e->job_status->n_jobs, 1);
    snprintf(state, state_len, "%s", e->job_status->jobs[0]->state);
    snprintf(message, message_len, "%s", e->job_status->jobs[0]->message);
    mf_frame_free(e);
}

int wt_await_end(struct mf_client *c, const char *job, double timeout, char *state,
                 size_t state_len, char *message, size_t message_len)
{
    double end = mf_clock_now() + timeout;
    do {
        wt_job_state(c, job, state, state_len, message, message_len);
        if (strcmp(state, "done") == 0 || strcmp(state, "failed") == 0 ||
            strcmp(state, "cancelled") == 0)
            return 1;
        usleep(200 * 1000);
    } while (mf_clock_now() < end);
    return 0;
}

void wt_fake_challenge(struct mf_client *c, uint8_t peer[MF_NONCE_BYTES],
                       uint8_t nonce[MF_NONCE_BYTES], uint8_t mac[MF_MAC_BYTES])
{
    mf_envelope_t *e = wt_expect(c, WIRE(HELLO), 10);
    memset(peer, 0, MF_NONCE_BYTES);
    if (e->hello->nonce.len == MF_NONCE_BYTES)
        memcpy(peer, e->hello->nonce.data, MF_NONCE_BYTES);
    mf_frame_free(e);
    assert_int_equal(mf_auth_nonce(nonce), 0);
    Metrofarm__V1__Challenge ch = METROFARM__V1__CHALLENGE__INIT;
    ch.nonce.data = nonce;
    ch.nonce.len = MF_NONCE_BYTES;
    wt_send(c, WIRE(CHALLENGE), &ch);
    e = wt_expect(c, WIRE(AUTH), 10);
    assert_int_equal(e->auth->mac.len, MF_MAC_BYTES);
    memcpy(mac, e->auth->mac.data, MF_MAC_BYTES);
    mf_frame_free(e);
}

void wt_send_welcome(struct mf_client *c, const uint8_t *proof, size_t proof_len)
{
    Metrofarm__V1__Welcome w = METROFARM__V1__WELCOME__INIT;
    w.build = "fake";
    w.proof.data = (uint8_t *)proof;
    w.proof.len = proof_len;
    wt_send(c, WIRE(WELCOME), &w);
}

void wt_welcome_proven(struct mf_client *c, const char *token)
{
    uint8_t peer[MF_NONCE_BYTES], nonce[MF_NONCE_BYTES], mac[MF_MAC_BYTES], proof[MF_MAC_BYTES];
    wt_fake_challenge(c, peer, nonce, mac);
    mf_auth_coordinator_proof(token, peer, nonce, proof);
    wt_send_welcome(c, proof, sizeof(proof));
}

void wt_serve_blob(struct mf_client *c, uint64_t request, const uint8_t sha[32], const void *bytes,
                   size_t n)
{
    Metrofarm__V1__FetchBegin fb = METROFARM__V1__FETCH_BEGIN__INIT;
    fb.request = request;
    fb.sha256.data = (uint8_t *)sha;
    fb.sha256.len = 32;
    fb.size = n;
    wt_send(c, WIRE(FETCH_BEGIN), &fb);
    Metrofarm__V1__BlobChunk ch = METROFARM__V1__BLOB_CHUNK__INIT;
    ch.sha256 = fb.sha256;
    ch.size = n;
    ch.data.data = (uint8_t *)bytes;
    ch.data.len = n;
    ch.request = request;
    wt_send(c, WIRE(BLOB), &ch);
}
