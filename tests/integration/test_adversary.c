/* Hostile clients on loopback against a real coordinator, speaking the
 * wire protocol directly (the findings of issue 11, docs/security.md):
 * absurd job options are refused at submit and the coordinator serves on;
 * a file listed twice cannot truncate a stored blob; two uploads of one
 * hash cannot mix their bytes; nothing sent after a failed Auth is
 * dispatched; a protocol 1.0 peer is served without a proof. A hostile
 * coordinator against the worker and the CLI is test_hostile_coordinator.c.
 *
 * Every test starts its own coordinator on 127.0.0.1 with --port 0; every
 * loop and wait is bounded. */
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

static char dir[256], data[300], addr[64];
static pid_t child;

/* farmtest's coordinator (its tokens are the ones make_dir writes). */
static int start_coordinator(void **state)
{
    (void)state;
    static struct farmtest_farm farm;
    static const char *const extra[] = {"--pool-threads", "1", NULL};
    farmtest_farm_start(&farm, "/tmp/mf-adversary-XXXXXX", extra);
    snprintf(dir, sizeof(dir), "%s", farm.dir);
    snprintf(data, sizeof(data), "%s/data", dir);
    snprintf(addr, sizeof(addr), "%s", farm.addr);
    child = farm.coordinator;
    return 0;
}

static int stop_child(void **state)
{
    (void)state;
    farmtest_terminate(child);
    child = 0;
    struct farmtest_farm f = {.coordinator = 0};
    snprintf(f.dir, sizeof(f.dir), "%s", dir);
    farmtest_farm_stop(&f); /* the folder only */
    return 0;
}

/* Uploads the demo box; its SHA-256 and size. */
static void upload_demo(struct mf_client *c, uint8_t sha[32], uint64_t *size)
{
    char scene[400];
    snprintf(scene, sizeof(scene), "%s/scenes/cornell-box.json", MF_SOURCE_DIR);
    assert_int_equal(mf_client_upload(c, scene, sha, size), 0);
}

/* 1 when the blob stored under sha holds bytes whose SHA-256 is sha. */
static int blob_intact(const uint8_t sha[32])
{
    char hex[65], path[400];
    mf_sha256_hex(sha, hex);
    snprintf(path, sizeof(path), "%s/blobs/%s", data, hex);
    uint8_t got[32];
    uint64_t size;
    return mf_sha256_file(path, got, &size) == 0 && memcmp(got, sha, 32) == 0;
}

/* ---- against a real coordinator ----------------------------------------- */

static void expect_refused(struct mf_client *c, uint64_t request, Metrofarm__V1__JobOptions *o,
                           const uint8_t sha[32], uint64_t size, const char *words)
{
    const char *paths[] = {"box.json"};
    mf_envelope_t *e = wt_submit(c, request, paths, 1, sha, size, o);
    if (e->body_case != WIRE(ERROR))
        fail_msg("request %llu (%s) was accepted", (unsigned long long)request, words);
    assert_int_equal(e->error->request, request);
    print_message("refused: %s\n", e->error->message);
    if (strstr(e->error->message, words) == NULL)
        fail_msg("'%s' does not mention '%s'", e->error->message, words);
    mf_frame_free(e);
}

static void absurd_job_options_are_refused_and_the_coordinator_serves_on(void **state)
{
    (void)state;
    struct mf_client c;
    char why[600];
    assert_int_equal(mf_client_connect(&c, addr, "client-secret", 10, why, sizeof(why)), 0);
    uint8_t sha[32];
    uint64_t size;
    upload_demo(&c, sha, &size);
    Metrofarm__V1__JobOptions o;
    /* 2^62 samples: n * sizeof(float) wrapped to 0 in the pool's grow. */
    wt_small_options(&o);
    o.pool_size = 1ull << 62;
    expect_refused(&c, 1, &o, sha, size, "pool size");
    wt_small_options(&o);
    o.time_budget = INFINITY;
    expect_refused(&c, 2, &o, sha, size, "time budget");
    wt_small_options(&o);
    o.time_budget = 1e12;
    expect_refused(&c, 3, &o, sha, size, "time budget");
    wt_small_options(&o);
    o.mutations_per_pixel = 1e300;
    expect_refused(&c, 4, &o, sha, size, "mutations per pixel");
    wt_small_options(&o);
    o.algo = "mmlt";
    o.max_depth = 5000;
    expect_refused(&c, 5, &o, sha, size, "max depth");
    wt_small_options(&o);
    o.width = o.height = 16384;
    o.groups = 256;
    expect_refused(&c, 6, &o, sha, size, "film");
    wt_small_options(&o);
    o.target_rel_error = NAN;
    expect_refused(&c, 7, &o, sha, size, "target");
    wt_small_options(&o);
    o.rhat_max = INFINITY;
    expect_refused(&c, 8, &o, sha, size, "R-hat");
    /* Still serving, with no job created by any of them. */
    sleep(1);
    Metrofarm__V1__JobQuery q = METROFARM__V1__JOB_QUERY__INIT;
    q.request = 9;
    wt_send(&c, WIRE(JOB_QUERY), &q);
    mf_envelope_t *e = wt_expect(&c, WIRE(JOB_STATUS), 10);
    assert_int_equal(e->job_status->n_jobs, 0);
    mf_frame_free(e);
    mf_client_close(&c);
    assert_int_equal(waitpid(child, NULL, WNOHANG), 0);
}

static void a_file_listed_twice_is_refused_and_its_blob_survives(void **state)
{
    (void)state;
    struct mf_client c;
    char why[600];
    assert_int_equal(mf_client_connect(&c, addr, "client-secret", 10, why, sizeof(why)), 0);
    uint8_t sha[32];
    uint64_t size;
    upload_demo(&c, sha, &size);
    wt_sync(&c);
    assert_true(blob_intact(sha));
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    const char *twice[] = {"box.json", "box.json"};
    mf_envelope_t *e = wt_submit(&c, 1, twice, 2, sha, size, &o);
    assert_int_equal(e->body_case, WIRE(ERROR));
    print_message("refused: %s\n", e->error->message);
    assert_non_null(strstr(e->error->message, "twice"));
    mf_frame_free(e);
    assert_true(blob_intact(sha));
    /* The stored blob still serves a job without being uploaded again. */
    const char *once[] = {"box.json"};
    e = wt_submit(&c, 2, once, 1, sha, size, &o);
    assert_int_equal(e->body_case, WIRE(SUBMITTED));
    char job[64];
    snprintf(job, sizeof(job), "%s", e->submitted->job);
    mf_frame_free(e);
    wt_cancel(&c, job);
    assert_true(blob_intact(sha));
    mf_client_close(&c);
}

static void blob_chunk(struct mf_client *c, const uint8_t sha[32], uint64_t size, uint64_t offset,
                       const uint8_t *bytes, size_t n)
{
    Metrofarm__V1__BlobChunk ch = METROFARM__V1__BLOB_CHUNK__INIT;
    ch.sha256.data = (uint8_t *)sha;
    ch.sha256.len = 32;
    ch.size = size;
    ch.offset = offset;
    ch.data.data = (uint8_t *)bytes;
    ch.data.len = n;
    wt_send(c, WIRE(BLOB), &ch);
    wt_sync(c);
}

static int leftover_parts(void)
{
    char blobs[400];
    int has, odd;
    snprintf(blobs, sizeof(blobs), "%s/blobs", data);
    farmtest_scan(blobs, NULL, &has, &odd);
    return odd;
}

static void two_uploads_of_one_hash_cannot_mix_their_bytes(void **state)
{
    (void)state;
    /* The old temporary name depended on one byte of the challenge nonce:
     * find two connections whose nonces share it (60 connections miss a
     * pair with probability ~1e-3). */
    enum { MAX = 60 };
    static struct mf_client cs[MAX];
    uint8_t first[MAX];
    int a = -1, b = -1, n = 0;
    for (; n < MAX && a < 0; n++) {
        uint8_t nonce[MF_NONCE_BYTES];
        wt_handshake(&cs[n], addr, METROFARM__V1__ROLE__ROLE_CLIENT, "client-secret", nonce);
        first[n] = nonce[0];
        for (int k = 0; k < n && a < 0; k++)
            if (first[k] == first[n]) {
                a = k;
                b = n;
            }
    }
    print_message("connections %d and %d share their nonce's first byte\n", a, b);
    assert_true(a >= 0);
    uint8_t good[2000], bad[2000], sha[32];
    for (size_t i = 0; i < sizeof(good); i++) {
        good[i] = (uint8_t)(i * 7 + 1);
        bad[i] = (uint8_t)(i * 13 + 5);
    }
    mf_sha256(good, sizeof(good), sha);
    /* a starts the real bytes, b starts garbage under the same hash, a
     * finishes, then b finishes. */
    blob_chunk(&cs[a], sha, 2000, 0, good, 1000);
    blob_chunk(&cs[b], sha, 2000, 0, bad, 1000);
    blob_chunk(&cs[a], sha, 2000, 1000, good + 1000, 1000);
    assert_true(blob_intact(sha));
    blob_chunk(&cs[b], sha, 2000, 1000, bad + 1000, 1000);
    assert_true(blob_intact(sha));
    assert_int_equal(leftover_parts(), 0);
    for (int k = 0; k < n; k++)
        mf_client_close(&cs[k]);
}

static void nothing_after_a_failed_auth_is_dispatched(void **state)
{
    (void)state;
    struct mf_client c;
    uint8_t nonce[MF_NONCE_BYTES], good[MF_MAC_BYTES], bad[MF_MAC_BYTES] = {0};
    wt_handshake(&c, addr, METROFARM__V1__ROLE__ROLE_CLIENT, NULL, nonce);
    mf_auth_mac("client-secret", nonce, sizeof(nonce), good);
    /* [bad Auth, bad Auth, good Auth, JobQuery] in one write. */
    uint8_t all[4096];
    size_t len = 0;
    for (int i = 0; i < 4; i++) {
        Metrofarm__V1__Auth au = METROFARM__V1__AUTH__INIT;
        au.mac.data = i == 2 ? good : bad;
        au.mac.len = MF_MAC_BYTES;
        Metrofarm__V1__JobQuery q = METROFARM__V1__JOB_QUERY__INIT;
        q.request = 5;
        mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
        env.body_case = i == 3 ? WIRE(JOB_QUERY) : WIRE(AUTH);
        if (i == 3)
            env.job_query = &q;
        else
            env.auth = &au;
        uint8_t *buf;
        size_t n;
        assert_int_equal(mf_frame_pack(&env, 1 << 20, &buf, &n), 0);
        memcpy(all + len, buf, n);
        len += n;
        free(buf);
    }
    assert_int_equal(send(c.fd, all, len, MSG_NOSIGNAL), (ssize_t)len);
    int errors = 0, closed = 0;
    for (int i = 0; i < 20 && !closed; i++) {
        mf_envelope_t *e = wt_next(&c, 5, &closed);
        if (e == NULL)
            break;
        print_message("after the bad auth: %s\n", mf_frame_kind(e));
        assert_int_equal(e->body_case, WIRE(ERROR));
        errors++;
        mf_frame_free(e);
    }
    assert_true(closed);
    assert_int_equal(errors, 1);
    mf_client_close(&c);
}

/* Hello of the given minor version with a nonce of nonce_len bytes. */
static void send_hello(struct mf_client *c, unsigned minor, size_t nonce_len)
{
    uint8_t nonce[64] = {0};
    Metrofarm__V1__Hello h = METROFARM__V1__HELLO__INIT;
    h.role = METROFARM__V1__ROLE__ROLE_CLIENT;
    h.major = MF_PROTO_MAJOR;
    h.minor = minor;
    h.nonce.data = nonce;
    h.nonce.len = nonce_len;
    wt_send(c, WIRE(HELLO), &h);
}

static void a_protocol_1_0_peer_is_served_without_a_proof(void **state)
{
    (void)state;
    /* 1.0: no nonce in Hello, so no proof in Welcome (compatible). */
    struct mf_client c;
    wt_wrap_fd(&c, wt_connect(addr));
    send_hello(&c, 0, 0);
    mf_envelope_t *e = wt_expect(&c, WIRE(CHALLENGE), 10);
    uint8_t mac[MF_MAC_BYTES];
    mf_auth_mac("client-secret", e->challenge->nonce.data, e->challenge->nonce.len, mac);
    mf_frame_free(e);
    Metrofarm__V1__Auth a = METROFARM__V1__AUTH__INIT;
    a.mac.data = mac;
    a.mac.len = sizeof(mac);
    wt_send(&c, WIRE(AUTH), &a);
    e = wt_expect(&c, WIRE(WELCOME), 10);
    assert_int_equal(e->welcome->proof.len, 0);
    mf_frame_free(e);
    mf_client_close(&c);
    /* A nonce of any other length than 0 or 32 bytes is refused. */
    wt_wrap_fd(&c, wt_connect(addr));
    send_hello(&c, 1, 5);
    e = wt_expect(&c, WIRE(ERROR), 10);
    print_message("short nonce: %s\n", e->error->message);
    mf_frame_free(e);
    int closed = 0;
    e = wt_next(&c, 5, &closed);
    assert_null(e);
    assert_true(closed);
    mf_client_close(&c);
}

/* ---- a fake coordinator and a real worker -------------------------------- */

int main(void)
{
    if (getenv("MF_COORD_BIN") == NULL) {
        fprintf(stderr, "test_adversary: set MF_COORD_BIN (ctest does)\n");
        return 1;
    }
    signal(SIGPIPE, SIG_IGN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup_teardown(
            absurd_job_options_are_refused_and_the_coordinator_serves_on, start_coordinator,
            stop_child),
        cmocka_unit_test_setup_teardown(a_file_listed_twice_is_refused_and_its_blob_survives,
                                        start_coordinator, stop_child),
        cmocka_unit_test_setup_teardown(two_uploads_of_one_hash_cannot_mix_their_bytes,
                                        start_coordinator, stop_child),
        cmocka_unit_test_setup_teardown(nothing_after_a_failed_auth_is_dispatched,
                                        start_coordinator, stop_child),
        cmocka_unit_test_setup_teardown(a_protocol_1_0_peer_is_served_without_a_proof,
                                        start_coordinator, stop_child),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
