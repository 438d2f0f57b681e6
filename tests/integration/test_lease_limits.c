/* Issue 11's findings about leases and what workers send, against a real
 * coordinator on loopback (docs/security.md): a job whose budget ends
 * before any chain ran, a lease no worker can load, the role table and a
 * worker's implausible deltas, chain states handed back, and a slow load
 * that is not a dead worker.
 *
 * Every test starts its own coordinator on 127.0.0.1 with --port 0
 * (limitstest.h); fake workers and clients speak the wire protocol from
 * the test. Every loop and wait is bounded. */
#include <arpa/inet.h>
#include <dirent.h>
#include <errno.h>
#include <netinet/in.h>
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
#include <sys/wait.h>
#include <unistd.h>

#include <cmocka.h>

#include "../../cli/farm_local.h"
#include "base/clock.h"
#include "coord.h"
#include "farmtest.h"
#include "limitstest.h"
#include "net/local_film.h"
#include "wiretest.h"

/* ---- a budget that ends before any chain ran ---------------------------- */

static void a_job_whose_budget_ends_before_any_chain_is_done(void **state)
{
    (void)state;
    /* No worker: the 1 s budget ends with no mutation made. Before, the
     * job failed with "cannot write the results ...: out of memory" (the
     * report's 0/0 error estimate is not a JSON number). */
    struct mf_client c;
    lt_client(&c);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    char job[64], st[32], msg[600];
    lt_submit_demo(&c, &o, job);
    assert_true(wt_await_end(&c, job, 60, st, sizeof(st), msg, sizeof(msg)));
    print_message("%s: %s\n", st, msg);
    assert_string_equal(st, "done");
    assert_non_null(strstr(msg, "before any chain ran"));
    mf_client_close(&c);
}

/* ---- H6: a lease no worker can load ------------------------------------- */

static void a_lease_no_worker_can_load_fails_its_job(void **state)
{
    (void)state;
    struct mf_client c, w;
    lt_client(&c);
    lt_fake_worker(&w);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    o.time_budget = 200;
    char job[64], st[32] = "", msg[600] = "";
    lt_submit_demo(&c, &o, job);
    /* Every lease comes straight back refused. Before, they bounced until
     * the time budget ran out. */
    int leases = 0, ended = 0;
    double end = mf_clock_now() + 30;
    while (!ended && mf_clock_now() < end) {
        mf_envelope_t *e = wt_next(&w, 0.2, NULL);
        if (e && e->body_case == WIRE(LEASE)) {
            leases++;
            Metrofarm__V1__FilmDelta d = METROFARM__V1__FILM_DELTA__INIT;
            d.lease = e->lease->lease;
            d.epoch = e->lease->epoch;
            d.sequence = 1;
            d.last = 1;
            d.refused = "resolution 8x8 refused by this worker";
            wt_send(&w, WIRE(FILM_DELTA), &d);
        }
        mf_frame_free(e);
        wt_job_state(&c, job, st, sizeof(st), msg, sizeof(msg));
        ended = strcmp(st, "running") != 0 && strcmp(st, "pool") != 0 && strcmp(st, "queued") != 0;
    }
    print_message("after %d leases: %s: %s\n", leases, st, msg);
    assert_string_equal(st, "failed");
    assert_non_null(strstr(msg, "refused by this worker"));
    assert_true(leases >= 3 && leases <= 2 * 3);
    mf_client_close(&w);
    mf_client_close(&c);
}

/* ---- L3: the role table and a worker's deltas ---------------------------- */

/* A delta of l: dense floats (an 8x8 film of zeros), or naming a film
 * in memory (token), or both. */
static void send_token(struct mf_client *w, const Metrofarm__V1__Lease *l, uint64_t seq,
                       uint64_t mutations, uint64_t token, int with_rgb)
{
    static float rgb[8 * 8 * 3];
    Metrofarm__V1__FilmDelta d = METROFARM__V1__FILM_DELTA__INIT;
    d.lease = l->lease;
    d.epoch = l->epoch;
    d.sequence = seq;
    d.mutations = mutations;
    d.local_film = token;
    if (with_rgb) {
        d.rgb.data = (uint8_t *)rgb;
        d.rgb.len = sizeof(rgb);
    }
    wt_send(w, WIRE(FILM_DELTA), &d);
}

static void send_delta(struct mf_client *w, const Metrofarm__V1__Lease *l, uint64_t seq,
                       uint64_t mutations)
{
    send_token(w, l, seq, mutations, 0, 1);
}

/* Submits the demo box (8x8, a 60-s budget) from c and returns the Lease
 * that w, the only worker, then gets (the caller frees it). */
static mf_envelope_t *submit_for_a_lease(struct mf_client *c, struct mf_client *w, char job[64])
{
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    o.time_budget = 60;
    lt_submit_demo(c, &o, job);
    return wt_expect(w, WIRE(LEASE), 30);
}

static void a_worker_sends_only_worker_frames_and_plausible_deltas(void **state)
{
    (void)state;
    struct mf_client c, w;
    lt_client(&c);
    lt_fake_worker(&w);
    char job[64];
    mf_envelope_t *l = submit_for_a_lease(&c, &w, job);
    assert_int_equal(l->lease->setup->width, 8);
    /* A jump to UINT64_MAX, then more mutations than one second of its
     * chains can make: neither counts. Then a real first delta. */
    send_delta(&w, l->lease, UINT64_MAX, 1);
    send_delta(&w, l->lease, 1, 1ull << 62);
    send_delta(&w, l->lease, 1, 100);
    mf_frame_free(l);
    /* Any round trip on the client side: the worker's frames came first. */
    usleep(300 * 1000);
    uint64_t n = lt_job_mutations(&c, job);
    print_message("mutations counted: %llu\n", (unsigned long long)n);
    assert_int_equal(n, 100);
    /* A client's request from a worker connection closes it. Before: a
     * JobStatusList answered it. */
    Metrofarm__V1__JobQuery q = METROFARM__V1__JOB_QUERY__INIT;
    q.request = 5;
    wt_send(&w, WIRE(JOB_QUERY), &q);
    int closed = 0, statuses = 0;
    double end = mf_clock_now() + 10;
    while (!closed && mf_clock_now() < end) {
        mf_envelope_t *e = wt_next(&w, end - mf_clock_now(), &closed);
        statuses += e && e->body_case == WIRE(JOB_STATUS);
        mf_frame_free(e);
    }
    assert_int_equal(statuses, 0);
    assert_true(closed);
    mf_client_close(&w);
    /* A worker asks only for blobs its leases name. */
    lt_fake_worker(&w);
    uint8_t sha[32] = {1, 2, 3};
    Metrofarm__V1__BlobRequest br = METROFARM__V1__BLOB_REQUEST__INIT;
    br.request = 9;
    br.sha256.data = sha;
    br.sha256.len = 32;
    wt_send(&w, WIRE(BLOB_REQUEST), &br);
    mf_envelope_t *e = wt_expect(&w, WIRE(ERROR), 10);
    print_message("blob request: %s\n", e->error->message);
    assert_non_null(strstr(e->error->message, "lease"));
    mf_frame_free(e);
    mf_client_close(&w);
    mf_client_close(&c);
}

/* ---- chain states handed back --------------------------------------------- */

/* A state of chain id: two coordinates a stream at 0.5, iteration 5. */
struct fake_state {
    Metrofarm__V1__ChainState m;
    Metrofarm__V1__PssStream s[3], *ps[3];
    float value[2];
    uint64_t modified[2];
};

static void fake_state(struct fake_state *f, uint64_t id)
{
    metrofarm__v1__chain_state__init(&f->m);
    f->value[0] = f->value[1] = 0.5f;
    f->modified[0] = f->modified[1] = 0;
    for (int i = 0; i < 3; i++) {
        metrofarm__v1__pss_stream__init(&f->s[i]);
        f->s[i].n_value = f->s[i].n_modified = 2;
        f->s[i].value = f->value;
        f->s[i].modified = f->modified;
        f->ps[i] = &f->s[i];
    }
    f->m.id = id;
    f->m.rng_inc = 1;
    f->m.iteration = 5;
    f->m.target = 1.0f;
    f->m.n_streams = 3;
    f->m.streams = f->ps;
}

static const Metrofarm__V1__ChainSeed *seed_of(const Metrofarm__V1__Lease *l, uint64_t id)
{
    for (size_t i = 0; i < l->n_chains; i++)
        if (l->chains[i]->id == id)
            return l->chains[i];
    return NULL;
}

/* A worker hands a lease back with one good state and three bad ones
 * (another group's chain, a NaN coordinate, a chain given twice): the bad
 * ones are refused in one logged line, the coordinator serves on, and the
 * lease's next holder gets the good state (its random numbers to
 * continue) and nothing for the others. */
static void handed_back_states_are_checked_and_go_to_the_next_holder(void **state)
{
    (void)state;
    struct mf_client c, w1, w2;
    lt_client(&c);
    lt_fake_worker(&w1);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    o.time_budget = 60;
    char job[64];
    lt_submit_demo(&c, &o, job);
    mf_envelope_t *le = wt_expect(&w1, WIRE(LEASE), 30);
    const Metrofarm__V1__Lease *l = le->lease;
    assert_true(l->n_chains >= 2);
    uint64_t k0 = l->chains[0]->id, k1 = l->chains[1]->id;
    struct fake_state good, other, nan, twice;
    fake_state(&good, k0);
    fake_state(&other, k0 + 1); /* group (k0 + 1) mod 2: not this lease's */
    fake_state(&nan, k1);
    float bad_value[2] = {0.5f, NAN};
    nan.s[1].value = bad_value;
    fake_state(&twice, k0);
    Metrofarm__V1__ChainState *states[] = {&good.m, &other.m, &nan.m, &twice.m};
    static float rgb[8 * 8 * 3];
    Metrofarm__V1__FilmDelta d = METROFARM__V1__FILM_DELTA__INIT;
    d.lease = l->lease;
    d.epoch = l->epoch;
    d.sequence = 1;
    d.mutations = 10;
    d.rgb.data = (uint8_t *)rgb;
    d.rgb.len = sizeof(rgb);
    d.last = 1;
    d.n_chains = 4;
    d.chains = states;
    wt_send(&w1, WIRE(FILM_DELTA), &d);
    /* The next holder gets the lease with the one good state. */
    lt_fake_worker(&w2);
    mf_envelope_t *again = NULL;
    for (int i = 0; i < 4 && again == NULL; i++) {
        mf_envelope_t *e = wt_expect(&w2, WIRE(LEASE), 30);
        if (e->lease->lease == l->lease)
            again = e;
        else
            mf_frame_free(e);
    }
    assert_non_null(again);
    assert_true(again->lease->epoch > l->epoch);
    const Metrofarm__V1__ChainSeed *s0 = seed_of(again->lease, k0), *s1 = seed_of(again->lease, k1);
    assert_non_null(s0);
    assert_non_null(s1);
    assert_non_null(s0->state);
    assert_true(s0->continue_rng);
    assert_int_equal(s0->state->iteration, 5);
    assert_int_equal(s0->state->n_streams, 3);
    assert_null(s1->state);
    char log[400];
    snprintf(log, sizeof(log), "%s/coordinator.log", lt.dir);
    assert_int_equal(farmtest_log_count(log, "refused 3 of the 4 chain states"), 1);
    print_message("hand-back: 1 of 4 states kept and carried to lease %llu epoch %llu\n",
                  (unsigned long long)again->lease->lease, (unsigned long long)again->lease->epoch);
    mf_frame_free(again);
    mf_frame_free(le);
    wt_cancel(&c, job);
    mf_client_close(&w2);
    mf_client_close(&w1);
    mf_client_close(&c);
}

/* ---- a slow load is not a dead worker, up to --load-timeout -------------- */

static void heartbeats_keep_a_loading_lease_until_the_load_timeout(void **state)
{
    (void)state;
    /* --lease-timeout 1, --load-timeout 4: a worker that only heartbeats
     * its lease (still loading) keeps it past the lease timeout, and loses
     * it once the load timeout has passed with no delta. Before, the
     * heartbeats kept it forever. */
    struct mf_client c, w;
    lt_client(&c);
    lt_fake_worker(&w);
    char job[64];
    mf_envelope_t *l = submit_for_a_lease(&c, &w, job);
    uint64_t id = l->lease->lease, epoch = l->lease->epoch;
    mf_frame_free(l);
    double t0 = mf_clock_now(), ended = -1;
    while (ended < 0 && mf_clock_now() < t0 + 15) {
        Metrofarm__V1__Heartbeat h = METROFARM__V1__HEARTBEAT__INIT;
        h.n_leases = h.n_epochs = 1;
        h.leases = &id;
        h.epochs = &epoch;
        wt_send(&w, WIRE(HEARTBEAT), &h);
        mf_envelope_t *e = wt_next(&w, 0.25, NULL);
        if (e && e->body_case == WIRE(LEASE_END) && e->lease_end->lease == id &&
            e->lease_end->epoch == epoch)
            ended = mf_clock_now() - t0;
        mf_frame_free(e);
    }
    print_message("the loading lease ended after %.1f s\n", ended);
    assert_true(ended > 3.0);
    assert_true(ended < 8.0);
    mf_client_close(&w);
    mf_client_close(&c);
}

/* ---- films left in memory (1.6) ------------------------------------------- */

/* The job's mutations once they reach want (bounded: 20 s). Deltas on one
 * stream are handled in order, so those sent before the one that makes
 * want have been handled too. */
static uint64_t await_mutations(struct mf_client *c, const char *job, uint64_t want)
{
    uint64_t n = 0;
    double end = mf_clock_now() + 20;
    while ((n = lt_job_mutations(c, job)) < want && mf_clock_now() < end)
        usleep(50 * 1000);
    return n;
}

/* Only a worker of the coordinator's own process may name a film left in
 * memory. One of another process that claims to be (its MAC under its own
 * process's key) is not believed, its deltas naming films count for
 * nothing, and its connection and its real deltas still do. */
static void a_film_in_memory_counts_only_from_the_coordinators_own_process(void **state)
{
    (void)state;
    struct mf_client c, w;
    lt_client(&c);
    uint8_t nonce[MF_NONCE_BYTES], mine[MF_NONCE_BYTES];
    mf_envelope_t *e = wt_handshake_welcome(&w, lt.addr, METROFARM__V1__ROLE__ROLE_WORKER,
                                            "worker-secret", 1, nonce, mine);
    assert_int_equal(e->welcome->same_process.len, 0);
    mf_frame_free(e);
    char job[64];
    mf_envelope_t *l = submit_for_a_lease(&c, &w, job);
    /* Tokens such a worker might guess: the first, and any. */
    const uint64_t tokens[] = {1, 2, UINT64_MAX};
    for (size_t i = 0; i < sizeof(tokens) / sizeof(tokens[0]); i++)
        send_token(&w, l->lease, 1, 1000, tokens[i], 0);
    send_delta(&w, l->lease, 1, 100);
    mf_frame_free(l);
    uint64_t n = await_mutations(&c, job, 100);
    print_message("mutations counted: %llu\n", (unsigned long long)n);
    assert_int_equal(n, 100);
    mf_client_close(&w);
    mf_client_close(&c);
}

/* A coordinator in the test's own process, as the embedded farm's is:
 * dir, tokens and address in lt, as lt_start_coordinator leaves them.
 * The films a test leaves are owned by `owner` and go at teardown. */
static struct mf_coord *inproc;
static pthread_t inproc_thread;
static int owner;

static void *on_inproc(void *arg)
{
    mf_coord_run(arg);
    return NULL;
}

static int start_in_process(void **state)
{
    (void)state;
    snprintf(lt.dir, sizeof(lt.dir), "/tmp/mf-limits-XXXXXX");
    assert_non_null(mkdtemp(lt.dir));
    char client[300], worker[300];
    snprintf(client, sizeof(client), "%s/client.token", lt.dir);
    snprintf(worker, sizeof(worker), "%s/worker.token", lt.dir);
    snprintf(lt.data, sizeof(lt.data), "%s/data", lt.dir);
    farmtest_token(client, "client-secret");
    farmtest_token(worker, "worker-secret");
    struct mf_coord_options o;
    mf_coord_options_init(&o);
    o.listen = "127.0.0.1:0";
    o.data_dir = lt.data;
    o.client_token = client;
    o.worker_token = worker;
    o.pool_threads = 1;
    o.checkpoint_interval = 0;
    char why[600];
    if (mf_coord_create(&inproc, &o, why, sizeof(why)) < 0)
        fail_msg("coordinator: %s", why);
    assert_int_equal(pthread_create(&inproc_thread, NULL, on_inproc, inproc), 0);
    snprintf(lt.addr, sizeof(lt.addr), "127.0.0.1:%d", mf_coord_port(inproc));
    lt.child = 0;
    return 0;
}

static int stop_in_process(void **state)
{
    (void)state;
    mf_coord_stop(inproc);
    pthread_join(inproc_thread, NULL);
    mf_coord_destroy(inproc);
    inproc = NULL;
    mf_local_film_drop(&owner);
    lt_remove_dir();
    return 0;
}

static uint64_t leave(uint64_t session, size_t floats)
{
    float *rgb = calloc(floats, sizeof(float));
    assert_non_null(rgb);
    rgb[0] = 1.0f;
    uint64_t token = mf_local_film_put(&owner, session, rgb, floats);
    assert_true(token != 0);
    return token;
}

/* In the coordinator's own process, films left in memory under every
 * session a worker could have are neither taken nor counted when a worker
 * that did not prove it shares the process names them: for a lease it
 * holds, or for one no job has. Its real delta still counts. */
static void a_film_in_memory_is_not_taken_by_a_worker_without_the_proof(void **state)
{
    (void)state;
    struct mf_client c, w;
    lt_client(&c);
    lt_fake_worker(&w);
    char job[64];
    mf_envelope_t *l = submit_for_a_lease(&c, &w, job);
    size_t floats = (size_t)l->lease->setup->width * l->lease->setup->height * 3;
    /* Connection numbers run across the process's coordinators: cover the
     * ones this test's connections can have had. */
    enum { SESSIONS = 64 };
    uint64_t tokens[SESSIONS];
    for (int k = 0; k < SESSIONS; k++)
        tokens[k] = leave((uint64_t)k + 1, floats);
    Metrofarm__V1__Lease unknown = *l->lease;
    unknown.lease = 987654321;
    for (int k = 0; k < SESSIONS; k++) {
        send_token(&w, l->lease, 1, 1000, tokens[k], 0);
        send_token(&w, &unknown, 1, 1000, tokens[k], 0);
    }
    send_delta(&w, l->lease, 1, 100);
    mf_frame_free(l);
    uint64_t n = await_mutations(&c, job, 100);
    print_message("mutations counted: %llu; films left: %zu of %d\n", (unsigned long long)n,
                  mf_local_film_bytes(&owner) / (floats * sizeof(float)), SESSIONS);
    assert_int_equal(n, 100);
    assert_int_equal(mf_local_film_bytes(&owner), SESSIONS * floats * sizeof(float));
    mf_client_close(&w);
    mf_client_close(&c);
}

/* A worker that proves it shares the process gets the coordinator's proof
 * back (over its own Hello nonce), and its films count by token on its
 * own connection only: another connection's film stays where it is, a
 * film named beside dense floats is taken out and refused, and a film
 * alone is merged with its mutations. */
static void a_worker_that_proves_the_process_hands_films_by_token_on_its_connection(void **state)
{
    (void)state;
    struct mf_client c, w;
    lt_client(&c);
    uint8_t nonce[MF_NONCE_BYTES], mine[MF_NONCE_BYTES];
    mf_envelope_t *e = wt_handshake_welcome(&w, lt.addr, METROFARM__V1__ROLE__ROLE_WORKER,
                                            "worker-secret", 1, nonce, mine);
    assert_true(mf_local_film_check(MF_LOCAL_COORDINATOR, mine, e->welcome->same_process.data,
                                    e->welcome->same_process.len));
    uint64_t session = e->welcome->connection;
    mf_frame_free(e);
    char job[64];
    mf_envelope_t *l = submit_for_a_lease(&c, &w, job);
    size_t floats = (size_t)l->lease->setup->width * l->lease->setup->height * 3;
    size_t film = floats * sizeof(float);
    uint64_t other = leave(session + 1, floats), beside = leave(session, floats);
    uint64_t alone = leave(session, floats), small = leave(session, floats - 3);
    send_token(&w, l->lease, 1, 1000, other, 0);
    send_token(&w, l->lease, 1, 1000, beside, 1);
    send_token(&w, l->lease, 1, 1000, small, 0);
    send_token(&w, l->lease, 1, 100, alone, 0);
    mf_frame_free(l);
    uint64_t n = await_mutations(&c, job, 100);
    print_message("mutations counted: %llu; films left: %zu of 4\n", (unsigned long long)n,
                  mf_local_film_bytes(&owner) / film);
    assert_int_equal(n, 100);
    /* Only the other connection's film is left. */
    assert_int_equal(mf_local_film_bytes(&owner), film);
    size_t got = 0;
    float *rgb = mf_local_film_take(other, session + 1, &got);
    assert_non_null(rgb);
    assert_int_equal(got, floats);
    free(rgb);
    mf_client_close(&w);
    mf_client_close(&c);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test_setup_teardown(a_job_whose_budget_ends_before_any_chain_is_done,
                                        lt_start_coordinator, lt_stop),
        cmocka_unit_test_setup_teardown(a_lease_no_worker_can_load_fails_its_job,
                                        lt_start_coordinator, lt_stop),
        cmocka_unit_test_setup_teardown(a_worker_sends_only_worker_frames_and_plausible_deltas,
                                        lt_start_coordinator, lt_stop),
        cmocka_unit_test_setup_teardown(handed_back_states_are_checked_and_go_to_the_next_holder,
                                        lt_start_coordinator, lt_stop),
        cmocka_unit_test_setup_teardown(heartbeats_keep_a_loading_lease_until_the_load_timeout,
                                        lt_start_short_leases, lt_stop),
        cmocka_unit_test_setup_teardown(
            a_film_in_memory_counts_only_from_the_coordinators_own_process, lt_start_coordinator,
            lt_stop),
        cmocka_unit_test_setup_teardown(a_film_in_memory_is_not_taken_by_a_worker_without_the_proof,
                                        start_in_process, stop_in_process),
        cmocka_unit_test_setup_teardown(
            a_worker_that_proves_the_process_hands_films_by_token_on_its_connection,
            start_in_process, stop_in_process),
    };
    return lt_main("test_lease_limits", tests, sizeof(tests) / sizeof(tests[0]));
}
