/* A hostile coordinator on loopback, played by the test, against a real
 * worker and the CLI (the findings of issue 11, docs/security.md):
 * - a fake coordinator that does not know the token gets no lease run, and
 *   one that answers a Challenge out of turn loses the connection;
 * - a coordinator (even one that knows the token) cannot make a worker
 *   write outside its cache or read a FileRef without a hash;
 * - a worker heartbeats a lease it is still fetching, keeps its cache under
 *   its cap, and fetches a lease of many files a few at a time;
 * - the CLI accepts only a coordinator that proves the token.
 *
 * Every test listens on 127.0.0.1 with port 0; every loop and wait is
 * bounded. */
#include <errno.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmocka.h>

#include "base/clock.h"
#include "farmtest.h"
#include "net/blob.h"
#include "wiretest.h"

static char dir[256], data[300], client_tok[300], worker_tok[300], addr[64];
static pid_t child;

static void make_dir(void)
{
    snprintf(dir, sizeof(dir), "/tmp/mf-adversary-XXXXXX");
    assert_non_null(mkdtemp(dir));
    snprintf(data, sizeof(data), "%s/data", dir);
    snprintf(client_tok, sizeof(client_tok), "%s/client.token", dir);
    snprintf(worker_tok, sizeof(worker_tok), "%s/worker.token", dir);
    farmtest_token(client_tok, "client-secret");
    farmtest_token(worker_tok, "worker-secret");
}

static int listen_fd;

static int start_listener(void **state)
{
    (void)state;
    make_dir();
    listen_fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in a = {0};
    a.sin_family = AF_INET;
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    assert_int_equal(bind(listen_fd, (struct sockaddr *)&a, sizeof(a)), 0);
    assert_int_equal(listen(listen_fd, 4), 0);
    socklen_t al = sizeof(a);
    getsockname(listen_fd, (struct sockaddr *)&a, &al);
    snprintf(addr, sizeof(addr), "127.0.0.1:%d", ntohs(a.sin_port));
    return 0;
}

/* A real worker of ours on the fake coordinator's port; cache_mib NULL:
 * no cap. */
static int spawn_worker(void **state, const char *name, const char *cache_mib)
{
    start_listener(state);
    char log[300], cache[300];
    snprintf(log, sizeof(log), "%s/worker.log", dir);
    snprintf(cache, sizeof(cache), "%s/cache/w", dir);
    char *argv[] = {getenv("MF_WORKER_BIN"),
                    "--coordinator",
                    addr,
                    "--threads",
                    "1",
                    "--token-file",
                    worker_tok,
                    "--name",
                    (char *)name,
                    "--cache-dir",
                    cache,
                    "--cache-max-mib",
                    (char *)cache_mib,
                    NULL};
    if (cache_mib == NULL)
        argv[11] = NULL;
    child = farmtest_spawn(argv, log);
    return 0;
}

static int start_worker(void **state)
{
    return spawn_worker(state, "victim", NULL);
}

static int start_small_cache_worker(void **state)
{
    return spawn_worker(state, "small-cache", "1");
}

static int stop_worker(void **state)
{
    (void)state;
    close(listen_fd);
    farmtest_terminate(child);
    child = 0;
    struct farmtest_farm f = {.coordinator = 0};
    snprintf(f.dir, sizeof(f.dir), "%s", dir);
    farmtest_farm_stop(&f); /* the folder only */
    return 0;
}

/* The worker's next connection, within 10 s. */
static void accept_worker(struct mf_client *c)
{
    struct pollfd p = {listen_fd, POLLIN, 0};
    assert_int_equal(poll(&p, 1, 10000), 1);
    int fd = accept(listen_fd, NULL, NULL);
    assert_true(fd >= 0);
    wt_wrap_fd(c, fd);
}

static const char demo_scene[] = "{\"camera\": {\"position\": [0, 0, -3], \"look_at\": [0, 0, 0], "
                                 "\"up\": [0, 1, 0], \"fov\": 40, \"resolution\": [8, 8]}, "
                                 "\"materials\": {\"w\": {\"type\": \"diffuse\", \"albedo\": "
                                 "[0.5, 0.5, 0.5]}}, \"shapes\": [{\"type\": \"quad\", "
                                 "\"material\": \"w\", \"vertices\": [[-1, -1, 0], [1, -1, 0], "
                                 "[1, 1, 0], [-1, 1, 0]]}]}";

/* A lease of one chain of an 8 x 8 job, naming one file path (of size
 * bytes and SHA-256 sha; none when sha is NULL) and its scene. */
static void send_lease_of(struct mf_client *c, uint64_t id, uint64_t epoch, const char *job,
                          const char *scene, const char *path, const uint8_t *sha, uint64_t size,
                          double heartbeat)
{
    Metrofarm__V1__FileRef f = METROFARM__V1__FILE_REF__INIT, *fp = &f;
    f.path = (char *)path;
    f.sha256.data = (uint8_t *)sha;
    f.sha256.len = sha ? 32 : 0;
    f.size = size;
    Metrofarm__V1__RenderSetup rs = METROFARM__V1__RENDER_SETUP__INIT;
    rs.job = (char *)job;
    rs.scene = (char *)scene;
    rs.n_files = 1;
    rs.files = &fp;
    rs.max_depth = 3;
    rs.width = 8;
    rs.height = 8;
    Metrofarm__V1__ChainSeed seed = METROFARM__V1__CHAIN_SEED__INIT, *sp = &seed;
    Metrofarm__V1__Lease l = METROFARM__V1__LEASE__INIT;
    l.lease = id;
    l.epoch = epoch;
    l.setup = &rs;
    l.n_chains = 1;
    l.chains = &sp;
    l.segment = 1000;
    l.heartbeat_seconds = heartbeat;
    wt_send(c, WIRE(LEASE), &l);
}

/* The demo box's lease (scene is path). */
static void send_lease(struct mf_client *c, uint64_t id, const char *job, const char *scene,
                       const char *path, int with_sha)
{
    uint8_t sha[32];
    mf_sha256(demo_scene, strlen(demo_scene), sha);
    send_lease_of(c, id, 1, job, scene, path, with_sha ? sha : NULL, strlen(demo_scene), 0);
}

/* The demo box's lease of job `job` under "s.json", its hash into sha. */
static void send_demo_lease(struct mf_client *c, uint64_t id, uint64_t epoch, const char *job,
                            double heartbeat, uint8_t sha[32])
{
    mf_sha256(demo_scene, strlen(demo_scene), sha);
    send_lease_of(c, id, epoch, job, "s.json", "s.json", sha, strlen(demo_scene), heartbeat);
}

/* The worker's next connection, its handshake answered with the proof of
 * the right token. */
static void accept_proven(struct mf_client *c)
{
    accept_worker(c);
    wt_welcome_proven(c, "worker-secret");
}

/* Serves the worker's blob requests until it hands lease id back (or 10 s
 * pass, or it hangs up). Returns 1 when it returned the lease, writing
 * why; counts the blobs it asked for. */
static int await_return(struct mf_client *c, uint64_t id, char *why, size_t why_len, int *asked)
{
    double end = mf_clock_now() + 10;
    int closed = 0;
    why[0] = '\0';
    while (mf_clock_now() < end && !closed) {
        mf_envelope_t *e = wt_next(c, end - mf_clock_now(), &closed);
        if (e == NULL)
            continue;
        if (e->body_case == WIRE(BLOB_REQUEST)) {
            (*asked)++;
            uint8_t sha[32];
            mf_sha256(demo_scene, strlen(demo_scene), sha);
            wt_serve_blob(c, e->blob_request->request, sha, demo_scene, strlen(demo_scene));
        } else if (e->body_case == WIRE(FILM_DELTA) && e->film_delta->lease == id &&
                   e->film_delta->last) {
            snprintf(why, why_len, "%s", e->film_delta->refused ? e->film_delta->refused : "");
            mf_frame_free(e);
            return 1;
        }
        mf_frame_free(e);
    }
    return 0;
}

static int exists(const char *rel)
{
    char path[400];
    struct stat st;
    snprintf(path, sizeof(path), "%s/%s", dir, rel);
    return lstat(path, &st) == 0;
}

/* The worker hangs up within 5 s, having sent none of the listed kinds. */
static void expect_hang_up(struct mf_client *c, const char *what)
{
    int closed = 0;
    double end = mf_clock_now() + 5;
    while (!closed && mf_clock_now() < end) {
        mf_envelope_t *e = wt_next(c, end - mf_clock_now(), &closed);
        if (e == NULL)
            continue;
        if (e->body_case == WIRE(AUTH) || e->body_case == WIRE(BLOB_REQUEST) ||
            e->body_case == WIRE(FILM_DELTA))
            fail_msg("%s: the worker answered with %s", what, mf_frame_kind(e));
        mf_frame_free(e);
    }
    if (!closed)
        fail_msg("%s: the worker kept the connection", what);
    print_message("%s: the worker hung up\n", what);
    mf_client_close(c);
}

static void a_worker_accepts_only_a_coordinator_that_proves_the_token(void **state)
{
    (void)state;
    struct mf_client c;
    uint8_t peer[MF_NONCE_BYTES], nonce[MF_NONCE_BYTES], mac[MF_MAC_BYTES], proof[MF_MAC_BYTES];
    /* 1. Welcome without a proof, 2. with the worker's own answer
     * reflected as the proof, 3. with a proof under another token; then
     * a lease each time. */
    static const char *const what[] = {"welcome without a proof", "its own auth as the proof",
                                       "a proof under the wrong token"};
    for (int i = 0; i < 3; i++) {
        accept_worker(&c);
        wt_fake_challenge(&c, peer, nonce, mac);
        mf_auth_coordinator_proof("client-secret", peer, nonce, proof);
        wt_send_welcome(&c, i == 1 ? mac : proof, i == 0 ? 0 : MF_MAC_BYTES);
        send_lease(&c, (uint64_t)i + 1, "j1", "s.json", "s.json", 1);
        expect_hang_up(&c, what[i]);
    }
    /* 4. The right proof, then a second Challenge: a protocol error, not
     * an oracle for HMAC(token, anything). */
    accept_proven(&c);
    Metrofarm__V1__Challenge ch = METROFARM__V1__CHALLENGE__INIT;
    ch.nonce.data = nonce;
    ch.nonce.len = MF_NONCE_BYTES;
    wt_send(&c, WIRE(CHALLENGE), &ch);
    expect_hang_up(&c, "a challenge after the handshake");
    assert_int_equal(waitpid(child, NULL, WNOHANG), 0);
}

static void a_worker_refuses_unsafe_names_in_a_lease(void **state)
{
    (void)state;
    struct mf_client c;
    accept_proven(&c); /* this coordinator knows the token: the names alone must stop it */
    static const struct {
        const char *job, *scene, *path;
        int with_sha;
        const char *outside;
    } cases[] = {
        {"../../x", "s.json", "s.json", 1, "cache/x"},
        {"..", "s.json", "s.json", 1, "cache/w/s.json"},
        {"j2", "../../../y.json", "s.json", 1, NULL},
        {"j3", "s.json", "../../../../z.json", 1, "z.json"},
        {"j4", "/etc/passwd", "s.json", 1, NULL},
        {"j5", "a//s.json", "a//s.json", 1, NULL},
        {"j\n6", "s.json", "s.json", 1, NULL},
        {"j7", "s.json", "s.json", 0, NULL}, /* a FileRef without sha256 */
    };
    for (size_t i = 0; i < sizeof(cases) / sizeof(cases[0]); i++) {
        char why[300];
        int asked = 0;
        send_lease(&c, 10 + i, cases[i].job, cases[i].scene, cases[i].path, cases[i].with_sha);
        int returned = await_return(&c, 10 + i, why, sizeof(why), &asked);
        print_message("lease %zu (job '%s', scene '%s', file '%s'%s): %s%s\n", i, cases[i].job,
                      cases[i].scene, cases[i].path, cases[i].with_sha ? "" : ", no hash",
                      returned ? "returned: " : "NOT returned", why);
        if (cases[i].outside && exists(cases[i].outside))
            fail_msg("lease %zu wrote %s/%s, outside the cache", i, dir, cases[i].outside);
        assert_true(returned);
        assert_int_equal(asked, 0);
        assert_true(why[0] != '\0');
    }
    mf_client_close(&c);
    assert_int_equal(waitpid(child, NULL, WNOHANG), 0);
}

/* A worker still fetching a lease's scene names the lease in its
 * heartbeats, so a slow fetch or load does not look like a dead worker.
 * Before, heartbeats named only running leases. */
static void a_worker_heartbeats_a_lease_it_is_still_fetching(void **state)
{
    (void)state;
    struct mf_client c;
    accept_proven(&c);
    uint8_t sha[32];
    send_demo_lease(&c, 41, 3, "slow", 0.2, sha);
    /* The blob request goes unanswered for 2 s. */
    int named = 0, asked = 0;
    double end = mf_clock_now() + 2;
    while (mf_clock_now() < end) {
        mf_envelope_t *e = wt_next(&c, end - mf_clock_now(), NULL);
        asked += e && e->body_case == WIRE(BLOB_REQUEST);
        if (e && e->body_case == WIRE(HEARTBEAT))
            for (size_t i = 0; i < e->heartbeat->n_leases && i < e->heartbeat->n_epochs; i++)
                named += e->heartbeat->leases[i] == 41 && e->heartbeat->epochs[i] == 3;
        mf_frame_free(e);
    }
    print_message("heartbeats naming the fetching lease in 2 s: %d\n", named);
    assert_int_equal(asked, 1);
    assert_true(named >= 4);
    mf_client_close(&c);
    assert_int_equal(waitpid(child, NULL, WNOHANG), 0);
}

/* Bytes of the worker's cached blobs, and whether the blob sha is one. */
static uint64_t cached_bytes(const uint8_t sha[32], int *has)
{
    char blobs[400], hex[65];
    int odd;
    snprintf(blobs, sizeof(blobs), "%s/cache/w/blobs", dir);
    mf_sha256_hex(sha, hex);
    return farmtest_scan(blobs, hex, has, &odd);
}

/* L6: with --cache-max-mib 1, three scenes of 700 kB each leave at most
 * 1 MiB of blobs, the newest among them. Before, the cache only grew. */
static void a_worker_keeps_its_cache_under_its_cap(void **state)
{
    (void)state;
    struct mf_client c;
    accept_proven(&c);
    enum { BIG = 700 * 1000 };
    static char scene[BIG + 1];
    uint8_t sha[32];
    for (int k = 0; k < 3; k++) {
        /* The demo box, padded with spaces to 700 kB, and one different
         * byte per job. */
        memset(scene, ' ', BIG);
        memcpy(scene, demo_scene, strlen(demo_scene));
        scene[BIG - 1] = (char)('\n' + (k == 1) * ('\t' - '\n') + (k == 2) * ('\r' - '\n'));
        mf_sha256(scene, BIG, sha);
        char job[8];
        snprintf(job, sizeof(job), "c%d", k);
        uint64_t id = 50 + (uint64_t)k;
        send_lease_of(&c, id, 1, job, "s.json", "s.json", sha, BIG, 0);
        mf_envelope_t *e = wt_expect(&c, WIRE(BLOB_REQUEST), 10);
        wt_serve_blob(&c, e->blob_request->request, sha, scene, BIG);
        mf_frame_free(e);
        /* Its first delta: the lease ran, so its blob is no longer
         * waited for. The previous lease's deltas may be queued ahead of
         * it: a delta a second now (see the pacing case below); before,
         * a lease that made no mutation sent them as fast as they could be
         * made, up to 256 MiB queued, and reading past them under load took
         * longer than this wait. */
        double end = mf_clock_now() + 60;
        int ran = 0;
        while (!ran && mf_clock_now() < end) {
            e = wt_next(&c, end - mf_clock_now(), NULL);
            ran = e && e->body_case == WIRE(FILM_DELTA) && e->film_delta->lease == id;
            mf_frame_free(e);
        }
        assert_true(ran);
        /* Its chains see no light and flood deltas: end it. */
        Metrofarm__V1__LeaseEnd le = METROFARM__V1__LEASE_END__INIT;
        le.lease = id;
        le.epoch = 1;
        le.reason = "enough";
        wt_send(&c, WIRE(LEASE_END), &le);
    }
    int has = 0;
    uint64_t total = cached_bytes(sha, &has);
    print_message("cached blobs after three 700 kB scenes: %llu bytes\n",
                  (unsigned long long)total);
    assert_true(has);
    assert_true(total <= (1u << 20));
    mf_client_close(&c);
    assert_int_equal(waitpid(child, NULL, WNOHANG), 0);
}

/* A lease whose only chain sees no light (the demo box has no emitter)
 * makes no mutation: its rounds take no time. It still sends a delta a
 * period (--delta-seconds, 1 s), not one a round: before, it sent deltas
 * as fast as the worker could make them, about 256 MiB of them queued
 * ahead of any other lease's, and a core spun on nothing. */
static void a_worker_paces_a_lease_that_makes_no_mutation(void **state)
{
    (void)state;
    struct mf_client c;
    accept_proven(&c);
    uint8_t sha[32];
    send_demo_lease(&c, 61, 1, "dark", 0, sha);
    mf_envelope_t *e = wt_expect(&c, WIRE(BLOB_REQUEST), 10);
    wt_serve_blob(&c, e->blob_request->request, sha, demo_scene, strlen(demo_scene));
    mf_frame_free(e);
    /* From its first delta on, 2.5 s of frames. */
    double first = 0.0, end = mf_clock_now() + 20;
    int deltas = 0;
    uint64_t mutations = 0;
    while (mf_clock_now() < end) {
        e = wt_next(&c, end - mf_clock_now(), NULL);
        if (e && e->body_case == WIRE(FILM_DELTA) && e->film_delta->lease == 61) {
            if (deltas++ == 0) {
                first = mf_clock_now();
                end = first + 2.5;
            }
            mutations += e->film_delta->mutations;
        }
        mf_frame_free(e);
    }
    print_message("deltas of a lease without mutations in 2.5 s after its first: %d (%llu "
                  "mutations)\n",
                  deltas, (unsigned long long)mutations);
    assert_true(first > 0.0);
    assert_int_equal(mutations, 0);
    /* The first, then one a second; a little slack for a slow machine. */
    assert_true(deltas >= 2);
    assert_true(deltas <= 6);
    mf_client_close(&c);
    assert_int_equal(waitpid(child, NULL, WNOHANG), 0);
}

/* A lease naming more files than a coordinator sends at once: the worker
 * keeps at most MF_BLOB_MAX_SENDS requests in flight (the coordinator
 * refuses the rest, and before this the worker then never asked again),
 * asks for the next as each arrives, and runs the lease once all are in. */
static void a_worker_fetches_many_files_a_few_at_a_time(void **state)
{
    (void)state;
    struct mf_client c;
    accept_proven(&c);
    enum { FILES = 40 };
    static char body[FILES][32];
    static uint8_t sha[FILES][32];
    Metrofarm__V1__FileRef refs[FILES], *refp[FILES];
    static char paths[FILES][16];
    for (int i = 0; i < FILES; i++) {
        metrofarm__v1__file_ref__init(&refs[i]);
        const char *bytes = body[i];
        size_t len;
        if (i == 0) {
            snprintf(paths[i], sizeof(paths[i]), "s.json");
            bytes = demo_scene;
            len = strlen(demo_scene);
        } else {
            snprintf(paths[i], sizeof(paths[i]), "f%02d.bin", i);
            len = (size_t)snprintf(body[i], sizeof(body[i]), "file %d of the lease\n", i);
        }
        mf_sha256(bytes, len, sha[i]);
        refs[i].path = paths[i];
        refs[i].sha256.data = sha[i];
        refs[i].sha256.len = 32;
        refs[i].size = len;
        refp[i] = &refs[i];
    }
    Metrofarm__V1__RenderSetup rs = METROFARM__V1__RENDER_SETUP__INIT;
    rs.job = "many";
    rs.scene = "s.json";
    rs.n_files = FILES;
    rs.files = refp;
    rs.max_depth = 3;
    rs.width = 8;
    rs.height = 8;
    Metrofarm__V1__ChainSeed seed = METROFARM__V1__CHAIN_SEED__INIT, *sp = &seed;
    Metrofarm__V1__Lease l = METROFARM__V1__LEASE__INIT;
    l.lease = 70;
    l.epoch = 1;
    l.setup = &rs;
    l.n_chains = 1;
    l.chains = &sp;
    l.segment = 1000;
    wt_send(&c, WIRE(LEASE), &l);
    /* Requests arrive; each is answered only after a pause, so that a
     * worker asking for everything at once shows it. */
    int served = 0, outstanding = 0, most = 0, ran = 0;
    uint64_t waiting[FILES];
    double end = mf_clock_now() + 60;
    while (!ran && mf_clock_now() < end) {
        mf_envelope_t *e = wt_next(&c, 0.3, NULL);
        if (e && e->body_case == WIRE(BLOB_REQUEST)) {
            int k = -1;
            for (int i = 0; i < FILES; i++)
                if (memcmp(e->blob_request->sha256.data, sha[i], 32) == 0)
                    k = i;
            assert_true(k >= 0);
            assert_true(outstanding < FILES);
            waiting[outstanding++] = e->blob_request->request * FILES + (uint64_t)k;
            most = outstanding > most ? outstanding : most;
        } else if (e == NULL && outstanding > 0) {
            /* Quiet for 0.3 s: answer the oldest request. */
            uint64_t w = waiting[0];
            memmove(waiting, waiting + 1, (size_t)(--outstanding) * sizeof(waiting[0]));
            int k = (int)(w % FILES);
            const char *bytes = k == 0 ? demo_scene : body[k];
            wt_serve_blob(&c, w / FILES, sha[k], bytes, (size_t)refs[k].size);
            served++;
        } else if (e && e->body_case == WIRE(FILM_DELTA) && e->film_delta->lease == 70) {
            ran = 1;
        }
        mf_frame_free(e);
    }
    print_message("served %d files, at most %d requests in flight\n", served, most);
    assert_true(ran);
    assert_int_equal(served, FILES);
    assert_int_equal(most, MF_BLOB_MAX_SENDS);
    Metrofarm__V1__LeaseEnd le = METROFARM__V1__LEASE_END__INIT;
    le.lease = 70;
    le.epoch = 1;
    le.reason = "enough";
    wt_send(&c, WIRE(LEASE_END), &le);
    mf_client_close(&c);
    assert_int_equal(waitpid(child, NULL, WNOHANG), 0);
}

/* A fake coordinator on a thread (no cmocka calls there): challenges, then
 * welcomes without a proof and waits for the client to hang up. */
static void *welcome_without_proof(void *arg)
{
    int *hung_up = arg;
    struct pollfd p = {listen_fd, POLLIN, 0};
    int fd = poll(&p, 1, 10000) == 1 ? accept(listen_fd, NULL, NULL) : -1;
    if (fd < 0)
        return NULL;
    struct mf_client c;
    wt_wrap_fd(&c, fd);
    mf_envelope_t *e = wt_next(&c, 10, NULL);
    uint8_t nonce[MF_NONCE_BYTES] = {7};
    Metrofarm__V1__Challenge ch = METROFARM__V1__CHALLENGE__INIT;
    ch.nonce.data = nonce;
    ch.nonce.len = MF_NONCE_BYTES;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(CHALLENGE);
    env.challenge = &ch;
    if (e && e->body_case == WIRE(HELLO) && mf_client_send(&c, &env) == 0) {
        mf_frame_free(e);
        e = wt_next(&c, 10, NULL);
        if (e && e->body_case == WIRE(AUTH))
            wt_send_welcome(&c, NULL, 0);
        mf_frame_free(e);
        int closed = 0;
        e = wt_next(&c, 10, &closed);
        *hung_up = closed;
    }
    mf_frame_free(e);
    mf_client_close(&c);
    return NULL;
}

static void the_cli_accepts_only_a_coordinator_that_proves_the_token(void **state)
{
    (void)state;
    int hung_up = 0;
    pthread_t t;
    assert_int_equal(pthread_create(&t, NULL, welcome_without_proof, &hung_up), 0);
    struct mf_client c;
    char why[600] = "";
    int rc = mf_client_connect(&c, addr, "client-secret", 10, why, sizeof(why));
    mf_client_close(&c);
    pthread_join(t, NULL);
    print_message("the client: %s\n", rc < 0 ? why : "connected");
    assert_true(rc < 0);
    assert_non_null(strstr(why, "did not prove"));
    assert_true(hung_up);
}

int main(void)
{
    if (getenv("MF_WORKER_BIN") == NULL) {
        fprintf(stderr, "test_hostile_coordinator: set MF_WORKER_BIN (ctest does)\n");
        return 1;
    }
    signal(SIGPIPE, SIG_IGN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup_teardown(a_worker_accepts_only_a_coordinator_that_proves_the_token,
                                        start_worker, stop_worker),
        cmocka_unit_test_setup_teardown(a_worker_refuses_unsafe_names_in_a_lease, start_worker,
                                        stop_worker),
        cmocka_unit_test_setup_teardown(a_worker_heartbeats_a_lease_it_is_still_fetching,
                                        start_worker, stop_worker),
        cmocka_unit_test_setup_teardown(a_worker_keeps_its_cache_under_its_cap,
                                        start_small_cache_worker, stop_worker),
        cmocka_unit_test_setup_teardown(a_worker_fetches_many_files_a_few_at_a_time, start_worker,
                                        stop_worker),
        cmocka_unit_test_setup_teardown(a_worker_paces_a_lease_that_makes_no_mutation, start_worker,
                                        stop_worker),
        cmocka_unit_test_setup_teardown(the_cli_accepts_only_a_coordinator_that_proves_the_token,
                                        start_listener, stop_worker),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
