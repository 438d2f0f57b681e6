/* Issue 11's remaining findings, against a real coordinator on loopback
 * (docs/security.md): a job whose budget ends before any chain ran, a
 * lease no worker can load, the role table and a worker's implausible
 * deltas, small frames and fair handshakes before authentication, one
 * watch per connection and a cap on what waits for a peer that does not
 * read, watchers told of a cancel while queued, and a cancel during the
 * seed pool.
 *
 * Every test starts its own coordinator on 127.0.0.1 with --port 0 (with
 * the extra options it needs); fake workers and clients speak the wire
 * protocol from the test. Every loop and wait is bounded. */
#include <arpa/inet.h>
#include <dirent.h>
#include <errno.h>
#include <netinet/in.h>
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
#include "farmtest.h"
#include "wiretest.h"

static char dir[256], data[300], client_tok[300], worker_tok[300], addr[64];
static pid_t child;

static void start_with(const char *const *extra)
{
    const char *flags[32] = {"--pool-threads", "1"};
    int n = 2;
    for (int i = 0; extra && extra[i] && n < 31; i++)
        flags[n++] = extra[i];
    flags[n] = NULL;
    struct farmtest_farm f;
    farmtest_farm_start(&f, "/tmp/mf-limits-XXXXXX", flags);
    snprintf(dir, sizeof(dir), "%s", f.dir);
    snprintf(data, sizeof(data), "%s/data", dir);
    snprintf(client_tok, sizeof(client_tok), "%s", f.client_tok);
    snprintf(worker_tok, sizeof(worker_tok), "%s", f.worker_tok);
    snprintf(addr, sizeof(addr), "%s", f.addr);
    child = f.coordinator;
}

static int start_coordinator(void **state)
{
    (void)state;
    start_with(NULL);
    return 0;
}

static int start_small_queue(void **state)
{
    (void)state;
    static const char *const extra[] = {"--max-queued-mib", "1", NULL};
    start_with(extra);
    return 0;
}

static int start_one_running(void **state)
{
    (void)state;
    static const char *const extra[] = {"--max-running", "1", NULL};
    start_with(extra);
    return 0;
}

static int start_short_leases(void **state)
{
    (void)state;
    static const char *const extra[] = {"--lease-timeout", "1", "--load-timeout", "4", NULL};
    start_with(extra);
    return 0;
}

static int start_small_films(void **state)
{
    (void)state;
    static const char *const extra[] = {"--max-film-mib", "1", NULL};
    start_with(extra);
    return 0;
}

static int start_short_retention(void **state)
{
    (void)state;
    /* About 1.7 s. */
    static const char *const extra[] = {"--keep-days", "0.00002", NULL};
    start_with(extra);
    return 0;
}

static int stop_child(void **state)
{
    (void)state;
    if (child > 0) {
        kill(child, SIGTERM);
        int waited = 0;
        while (waitpid(child, NULL, WNOHANG) == 0 && waited++ < 100)
            usleep(100 * 1000);
        if (waited > 100) {
            kill(child, SIGKILL);
            waitpid(child, NULL, 0);
        }
        child = 0;
    }
    char cmd[400];
    if (getenv("MF_KEEP") == NULL) {
        snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
        assert_int_equal(system(cmd), 0);
    } else {
        print_message("kept %s\n", dir);
    }
    return 0;
}

static void client(struct mf_client *c)
{
    char why[600];
    if (mf_client_connect(c, addr, "client-secret", 10, why, sizeof(why)) < 0)
        fail_msg("client: %s", why);
}

static void fake_worker(struct mf_client *c)
{
    char why[600];
    if (mf_client_connect_as(c, addr, "worker-secret", METROFARM__V1__ROLE__ROLE_WORKER, "fake", 1,
                             10, why, sizeof(why)) < 0)
        fail_msg("worker: %s", why);
}

/* Uploads the demo box and submits it with o; writes the job id. */
static void submit_demo(struct mf_client *c, Metrofarm__V1__JobOptions *o, char job[64])
{
    char scene[400];
    snprintf(scene, sizeof(scene), "%s/scenes/cornell-box.json", MF_SOURCE_DIR);
    uint8_t sha[32];
    uint64_t size;
    assert_int_equal(mf_client_upload(c, scene, sha, &size), 0);
    const char *paths[] = {"box.json"};
    mf_envelope_t *e = wt_submit(c, 1, paths, 1, sha, size, o);
    if (e->body_case != WIRE(SUBMITTED))
        fail_msg("submit refused: %s", e->body_case == WIRE(ERROR) ? e->error->message : "?");
    snprintf(job, 64, "%s", e->submitted->job);
    mf_frame_free(e);
}

static uint64_t job_mutations(struct mf_client *c, const char *job)
{
    Metrofarm__V1__JobQuery q = METROFARM__V1__JOB_QUERY__INIT;
    q.request = 31;
    q.job = (char *)job;
    wt_send(c, WIRE(JOB_QUERY), &q);
    mf_envelope_t *e = NULL;
    do {
        mf_frame_free(e);
        e = wt_expect(c, WIRE(JOB_STATUS), 10);
    } while (e->job_status->request != 31);
    uint64_t n = e->job_status->jobs[0]->mutations;
    mf_frame_free(e);
    return n;
}

static uint64_t refused_connections(struct mf_client *c)
{
    Metrofarm__V1__WorkersQuery q = METROFARM__V1__WORKERS_QUERY__INIT;
    q.request = 32;
    wt_send(c, WIRE(WORKERS_QUERY), &q);
    mf_envelope_t *e = wt_expect(c, WIRE(WORKER_LIST), 10);
    uint64_t n = e->worker_list->refused_connections;
    mf_frame_free(e);
    return n;
}

/* The connection is closed by the other end within timeout seconds
 * (frames still arriving are read and dropped). */
static int closed_within(struct mf_client *c, double timeout)
{
    double end = mf_clock_now() + timeout;
    int closed = 0;
    while (!closed && mf_clock_now() < end)
        mf_frame_free(wt_next(c, end - mf_clock_now(), &closed));
    return closed;
}

/* ---- a budget that ends before any chain ran ---------------------------- */

static void a_job_whose_budget_ends_before_any_chain_is_done(void **state)
{
    (void)state;
    /* No worker: the 1 s budget ends with no mutation made. Before, the
     * job failed with "cannot write the results ...: out of memory" (the
     * report's 0/0 error estimate is not a JSON number). */
    struct mf_client c;
    client(&c);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    char job[64], st[32], msg[600];
    submit_demo(&c, &o, job);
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
    client(&c);
    fake_worker(&w);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    o.time_budget = 200;
    char job[64], st[32] = "", msg[600] = "";
    submit_demo(&c, &o, job);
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

static void send_delta(struct mf_client *w, const Metrofarm__V1__Lease *l, uint64_t seq,
                       uint64_t mutations)
{
    static float rgb[8 * 8 * 3];
    Metrofarm__V1__FilmDelta d = METROFARM__V1__FILM_DELTA__INIT;
    d.lease = l->lease;
    d.epoch = l->epoch;
    d.sequence = seq;
    d.mutations = mutations;
    d.rgb.data = (uint8_t *)rgb;
    d.rgb.len = sizeof(rgb);
    wt_send(w, WIRE(FILM_DELTA), &d);
}

static void a_worker_sends_only_worker_frames_and_plausible_deltas(void **state)
{
    (void)state;
    struct mf_client c, w;
    client(&c);
    fake_worker(&w);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    o.time_budget = 60;
    char job[64];
    submit_demo(&c, &o, job);
    mf_envelope_t *l = wt_expect(&w, WIRE(LEASE), 30);
    assert_int_equal(l->lease->setup->width, 8);
    /* A jump to UINT64_MAX, then more mutations than one second of its
     * chains can make: neither counts. Then a real first delta. */
    send_delta(&w, l->lease, UINT64_MAX, 1);
    send_delta(&w, l->lease, 1, 1ull << 62);
    send_delta(&w, l->lease, 1, 100);
    mf_frame_free(l);
    /* Any round trip on the client side: the worker's frames came first. */
    usleep(300 * 1000);
    uint64_t n = job_mutations(&c, job);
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
    fake_worker(&w);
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
    client(&c);
    fake_worker(&w1);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    o.time_budget = 60;
    char job[64];
    submit_demo(&c, &o, job);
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
    fake_worker(&w2);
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
    snprintf(log, sizeof(log), "%s/coordinator.log", dir);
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

/* ---- M2: before authentication ------------------------------------------- */

static void before_authentication_frames_are_small_and_idle_peers_yield(void **state)
{
    (void)state;
    /* A 5000-byte Hello: over the 4 KiB limit before Auth. Before, it was
     * answered with a Challenge (the limit was 64 MiB). */
    struct mf_client c;
    wt_wrap_fd(&c, wt_connect(addr));
    char name[5000];
    memset(name, 'n', sizeof(name) - 1);
    name[sizeof(name) - 1] = '\0';
    Metrofarm__V1__Hello h = METROFARM__V1__HELLO__INIT;
    h.role = METROFARM__V1__ROLE__ROLE_CLIENT;
    h.major = MF_PROTO_MAJOR;
    h.minor = MF_PROTO_MINOR;
    h.name = name;
    wt_send(&c, WIRE(HELLO), &h);
    int closed = 0, challenged = 0;
    double end = mf_clock_now() + 10;
    while (!closed && mf_clock_now() < end) {
        mf_envelope_t *e = wt_next(&c, end - mf_clock_now(), &closed);
        challenged += e && e->body_case == WIRE(CHALLENGE);
        mf_frame_free(e);
    }
    assert_int_equal(challenged, 0);
    assert_true(closed);
    mf_client_close(&c);
    /* 80 idle connections (the cap is 64) do not lock a real client out:
     * the longest waiting go. Before, the client was refused. */
    enum { IDLE = 80 };
    int fds[IDLE];
    for (int i = 0; i < IDLE; i++)
        fds[i] = wt_connect(addr);
    usleep(200 * 1000);
    struct mf_client real;
    char why[600];
    int rc = mf_client_connect(&real, addr, "client-secret", 10, why, sizeof(why));
    print_message("a client after %d idle connections: %s\n", IDLE, rc < 0 ? why : "connected");
    assert_int_equal(rc, 0);
    assert_true(refused_connections(&real) >= IDLE - 64);
    mf_client_close(&real);
    for (int i = 0; i < IDLE; i++)
        close(fds[i]);
}

/* A TCP connection to the coordinator from the loopback address src. */
static int connect_from(const char *src)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in a = {0};
    a.sin_family = AF_INET;
    inet_pton(AF_INET, src, &a.sin_addr);
    assert_int_equal(bind(fd, (struct sockaddr *)&a, sizeof(a)), 0);
    a.sin_port = htons((uint16_t)atoi(strchr(addr, ':') + 1));
    inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
    assert_int_equal(connect(fd, (struct sockaddr *)&a, sizeof(a)), 0);
    return fd;
}

static void a_flood_from_one_address_cannot_push_out_another_handshake(void **state)
{
    (void)state;
    /* 40 idle connections from 127.0.0.2, a handshake from 127.0.0.1 that
     * has its Challenge, then 80 more idle ones from 127.0.0.2: the
     * handshake still completes. With only the oldest-goes rule (64 in
     * all) it was the oldest by then, and went. */
    enum { FIRST = 40, THEN = 80 };
    int fds[FIRST + THEN];
    for (int i = 0; i < FIRST; i++)
        fds[i] = connect_from("127.0.0.2");
    struct mf_client c;
    uint8_t nonce[MF_NONCE_BYTES];
    wt_handshake(&c, addr, METROFARM__V1__ROLE__ROLE_CLIENT, NULL, nonce);
    for (int i = FIRST; i < FIRST + THEN; i++)
        fds[i] = connect_from("127.0.0.2");
    usleep(300 * 1000);
    uint8_t mac[MF_MAC_BYTES];
    mf_auth_mac("client-secret", nonce, MF_NONCE_BYTES, mac);
    Metrofarm__V1__Auth a = METROFARM__V1__AUTH__INIT;
    a.mac.data = mac;
    a.mac.len = sizeof(mac);
    wt_send(&c, WIRE(AUTH), &a);
    mf_envelope_t *e = wt_expect(&c, WIRE(WELCOME), 10);
    mf_frame_free(e);
    print_message("refused while the flood came: %llu\n",
                  (unsigned long long)refused_connections(&c));
    mf_client_close(&c);
    for (int i = 0; i < FIRST + THEN; i++)
        close(fds[i]);
}

/* ---- H7: one watch per connection, and a peer that does not read ---------- */

static void a_watch_flood_gets_one_watch_and_a_reader_that_stops_is_dropped(void **state)
{
    (void)state;
    struct mf_client c;
    client(&c);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    o.time_budget = 60;
    char job[64];
    submit_demo(&c, &o, job);
    /* 1000 Watch frames for one running job: one watch. Before, every
     * statistics update sent 1000 status frames. */
    for (int i = 0; i < 1000; i++) {
        Metrofarm__V1__Watch wa = METROFARM__V1__WATCH__INIT;
        wa.request = 100 + (uint64_t)i;
        wa.job = job;
        wt_send(&c, WIRE(WATCH), &wa);
    }
    wt_sync(&c);
    int updates = 0;
    double end = mf_clock_now() + 3;
    while (mf_clock_now() < end) {
        mf_envelope_t *e = wt_next(&c, end - mf_clock_now(), NULL);
        updates += e && e->body_case == WIRE(JOB_STATUS) && e->job_status->request == 0;
        mf_frame_free(e);
    }
    print_message("status updates in 3 s after 1000 watches: %d\n", updates);
    assert_true(updates >= 1 && updates <= 10);
    /* A peer that asks and never reads: past 1 MiB waiting for it, it is
     * dropped. Before, the coordinator queued every reply. */
    struct mf_client flood;
    client(&flood);
    static uint8_t burst[1 << 20];
    size_t len = 0;
    Metrofarm__V1__JobQuery q = METROFARM__V1__JOB_QUERY__INIT;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(JOB_QUERY);
    env.job_query = &q;
    uint8_t *one;
    size_t one_len;
    assert_int_equal(mf_frame_pack(&env, 1 << 20, &one, &one_len), 0);
    while (len + one_len <= sizeof(burst)) {
        memcpy(burst + len, one, one_len);
        len += one_len;
    }
    free(one);
    /* Each query is a few bytes and its answer about 30 times more. */
    int sent_ok = 1;
    for (int k = 0; k < 40 && sent_ok; k++) {
        ssize_t n = send(flood.fd, burst, len, MSG_NOSIGNAL);
        sent_ok = n == (ssize_t)len;
    }
    uint64_t refused = refused_connections(&c);
    print_message("refused connections after the flood: %llu\n", (unsigned long long)refused);
    assert_true(refused >= 1);
    assert_true(closed_within(&flood, 20));
    mf_client_close(&flood);
    mf_client_close(&c);
    assert_int_equal(waitpid(child, NULL, WNOHANG), 0);
}

/* ---- L4 and M3: watchers and cancels before the chains ------------------- */

static void watchers_hear_of_a_cancel_while_queued_and_the_pool_stops(void **state)
{
    (void)state;
    struct mf_client c;
    client(&c);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    o.time_budget = 60;
    char first[64], second[64];
    submit_demo(&c, &o, first);
    /* --max-running 1: the second job waits in the queue. */
    submit_demo(&c, &o, second);
    char st[32], msg[600];
    wt_job_state(&c, second, st, sizeof(st), msg, sizeof(msg));
    assert_string_equal(st, "queued");
    Metrofarm__V1__Watch wa = METROFARM__V1__WATCH__INIT;
    wa.request = 3;
    wa.job = second;
    wt_send(&c, WIRE(WATCH), &wa);
    mf_frame_free(wt_expect(&c, WIRE(JOB_STATUS), 10));
    Metrofarm__V1__Cancel k = METROFARM__V1__CANCEL__INIT;
    k.request = 4;
    k.job = second;
    wt_send(&c, WIRE(CANCEL), &k);
    /* Before, the watcher heard nothing more. */
    int told = 0;
    double end = mf_clock_now() + 5;
    while (!told && mf_clock_now() < end) {
        mf_envelope_t *e = wt_next(&c, end - mf_clock_now(), NULL);
        told = e && e->body_case == WIRE(JOB_STATUS) && e->job_status->request == 0 &&
               strcmp(e->job_status->jobs[0]->state, "cancelled") == 0;
        mf_frame_free(e);
    }
    assert_true(told);
    wt_cancel(&c, first);
    /* A seed pool of 2^24 samples takes far longer than 10 s on one
     * thread; a cancel ends it within a few seconds. Before, the pool ran
     * to its end. */
    o.pool_size = 1u << 24;
    char big[64];
    submit_demo(&c, &o, big);
    double t0 = mf_clock_now();
    do {
        wt_job_state(&c, big, st, sizeof(st), msg, sizeof(msg));
        usleep(100 * 1000);
    } while (strcmp(st, "pool") != 0 && mf_clock_now() < t0 + 10);
    assert_string_equal(st, "pool");
    wt_cancel(&c, big);
    double t1 = mf_clock_now();
    assert_true(wt_await_end(&c, big, 30, st, sizeof(st), msg, sizeof(msg)));
    print_message("pool cancelled after %.1f s: %s: %s\n", mf_clock_now() - t1, st, msg);
    assert_string_equal(st, "cancelled");
    assert_true(mf_clock_now() - t1 < 5);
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
    client(&c);
    fake_worker(&w);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    o.time_budget = 60;
    char job[64];
    submit_demo(&c, &o, job);
    mf_envelope_t *l = wt_expect(&w, WIRE(LEASE), 30);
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

/* ---- M1: a scene names only its submitted files -------------------------- */

/* Submits a one-file pbrt scene whose world is body; returns the Error's
 * text (or fails when it is accepted). */
static void submit_pbrt(struct mf_client *c, const char *body, char *msg, size_t n)
{
    char path[400];
    snprintf(path, sizeof(path), "%s/evil.pbrt", dir);
    FILE *f = fopen(path, "w");
    assert_non_null(f);
    fprintf(f,
            "Film \"rgb\" \"integer xresolution\" [8] \"integer yresolution\" [8]\n"
            "Camera \"perspective\" \"float fov\" [40]\nWorldBegin\n%s\n",
            body);
    fclose(f);
    uint8_t sha[32];
    uint64_t size;
    assert_int_equal(mf_client_upload(c, path, sha, &size), 0);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    const char *paths[] = {"a/evil.pbrt"};
    mf_envelope_t *e = wt_submit(c, 2, paths, 1, sha, size, &o);
    if (e->body_case != WIRE(ERROR))
        fail_msg("the scene '%s' was accepted", body);
    snprintf(msg, n, "%s", e->error->message);
    mf_frame_free(e);
}

static void a_scene_names_only_its_submitted_files(void **state)
{
    (void)state;
    /* Before, "/etc/passwd" was opened ("no suitable reader", against
     * "cannot open" for a missing file: an oracle for the coordinator's
     * files), and errors named the coordinator's data folder. */
    static const char *const refs[] = {
        "Shape \"plymesh\" \"string filename\" \"/etc/passwd\"",
        "Shape \"plymesh\" \"string filename\" \"../../../../../../etc/passwd\"",
        "Shape \"plymesh\" \"string filename\" \"../../../../scene/x.ply\"",
        "Texture \"t\" \"spectrum\" \"imagemap\" \"string filename\" \"/etc/hostname\"",
    };
    struct mf_client c;
    client(&c);
    char msg[700];
    for (size_t i = 0; i < sizeof(refs) / sizeof(refs[0]); i++) {
        submit_pbrt(&c, refs[i], msg, sizeof(msg));
        print_message("%s\n  -> %s\n", refs[i], msg);
        assert_non_null(strstr(msg, "not one of the scene's files"));
        assert_null(strstr(msg, dir));
    }
    /* A file inside the folder but not submitted: an error, without the
     * coordinator's paths. */
    submit_pbrt(&c, "Shape \"plymesh\" \"string filename\" \"../m.ply\"", msg, sizeof(msg));
    print_message("missing ../m.ply -> %s\n", msg);
    assert_null(strstr(msg, dir));
    assert_non_null(strstr(msg, "a/evil.pbrt"));
    mf_client_close(&c);
}

/* ---- M4: memory admission across jobs ------------------------------------ */

static void a_job_waits_while_running_films_fill_the_budget(void **state)
{
    (void)state;
    /* --max-film-mib 1: a 128x128 job with 4 groups holds about 2 MiB, so
     * a second job waits for it (each alone is bounded at submit: 4 GiB).
     * Before, any 4 jobs ran at once whatever their films. */
    struct mf_client c;
    client(&c);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    o.time_budget = 60;
    o.width = o.height = 128;
    o.groups = 4;
    char big[64], small[64], st[32], msg[600];
    submit_demo(&c, &o, big);
    double end = mf_clock_now() + 20;
    do {
        wt_job_state(&c, big, st, sizeof(st), msg, sizeof(msg));
        usleep(100 * 1000);
    } while (strcmp(st, "running") != 0 && mf_clock_now() < end);
    assert_string_equal(st, "running");
    wt_small_options(&o);
    submit_demo(&c, &o, small);
    sleep(1);
    wt_job_state(&c, small, st, sizeof(st), msg, sizeof(msg));
    print_message("the second job: %s: %s\n", st, msg);
    assert_string_equal(st, "queued");
    assert_non_null(strstr(msg, "films hold"));
    wt_cancel(&c, big);
    assert_true(wt_await_end(&c, small, 30, st, sizeof(st), msg, sizeof(msg)));
    assert_string_equal(st, "done");
    mf_client_close(&c);
}

/* ---- L6: retention --------------------------------------------------------- */

static int entries(const char *sub)
{
    char path[400];
    snprintf(path, sizeof(path), "%s/%s", data, sub);
    DIR *d = opendir(path);
    if (d == NULL)
        return -1;
    int n = 0;
    struct dirent *de;
    while ((de = readdir(d)) != NULL)
        n += de->d_name[0] != '.';
    closedir(d);
    return n;
}

static void finished_jobs_and_unused_blobs_go_after_the_retention_time(void **state)
{
    (void)state;
    /* --keep-days 0.00002 (1.7 s). Before, nothing was ever removed, and
     * a failed submit left its folder. */
    struct mf_client c;
    client(&c);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    char job[64], st[32], msg[600];
    submit_demo(&c, &o, job);
    assert_true(wt_await_end(&c, job, 60, st, sizeof(st), msg, sizeof(msg)));
    assert_int_equal(entries("jobs"), 1);
    /* A submit that fails after its files were placed leaves nothing. */
    o.width = 0;
    o.height = 5;
    char scene[400];
    snprintf(scene, sizeof(scene), "%s/scenes/cornell-box.json", MF_SOURCE_DIR);
    uint8_t sha[32];
    uint64_t size;
    assert_int_equal(mf_client_upload(&c, scene, sha, &size), 0);
    const char *paths[] = {"box.json"};
    mf_envelope_t *e = wt_submit(&c, 3, paths, 1, sha, size, &o);
    assert_int_equal(e->body_case, WIRE(ERROR));
    mf_frame_free(e);
    assert_true(entries("jobs") <= 1);
    int gone = 0;
    double end = mf_clock_now() + 15;
    while (!gone && mf_clock_now() < end) {
        usleep(250 * 1000);
        Metrofarm__V1__JobQuery q = METROFARM__V1__JOB_QUERY__INIT;
        q.request = 8;
        wt_send(&c, WIRE(JOB_QUERY), &q);
        e = wt_expect(&c, WIRE(JOB_STATUS), 10);
        gone = e->job_status->n_jobs == 0;
        mf_frame_free(e);
    }
    print_message("jobs left: %d folders, %d blobs\n", entries("jobs"), entries("blobs"));
    assert_true(gone);
    assert_int_equal(entries("jobs"), 0);
    end = mf_clock_now() + 10;
    while (entries("blobs") > 0 && mf_clock_now() < end)
        usleep(250 * 1000);
    assert_int_equal(entries("blobs"), 0);
    mf_client_close(&c);
}

/* ---- M6: the embedded farm's token ---------------------------------------- */

static void the_embedded_farm_admits_only_its_own_random_token(void **state)
{
    (void)state;
    /* Before, its coordinator had no token: any local user was a client
     * (and a worker). */
    struct mf_farm_local f, g;
    char why[600];
    assert_int_equal(mf_farm_local_start(&f, 1, 1, why, sizeof(why)), 0);
    assert_int_equal(mf_farm_local_start(&g, 1, 1, why, sizeof(why)), 0);
    assert_int_equal(strlen(f.token), 64);
    assert_string_not_equal(f.token, g.token);
    struct mf_client c;
    assert_true(mf_client_connect(&c, f.addr, NULL, 10, why, sizeof(why)) < 0);
    print_message("without the token: %s\n", why);
    assert_true(mf_client_connect(&c, f.addr, g.token, 10, why, sizeof(why)) < 0);
    assert_int_equal(mf_client_connect(&c, f.addr, f.token, 10, why, sizeof(why)), 0);
    mf_client_close(&c);
    mf_farm_local_stop(&g);
    mf_farm_local_stop(&f);
}

int main(void)
{
    if (getenv("MF_COORD_BIN") == NULL) {
        fprintf(stderr, "test_limits: set MF_COORD_BIN (ctest does)\n");
        return 1;
    }
    signal(SIGPIPE, SIG_IGN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(the_embedded_farm_admits_only_its_own_random_token),
        cmocka_unit_test_setup_teardown(a_job_whose_budget_ends_before_any_chain_is_done,
                                        start_coordinator, stop_child),
        cmocka_unit_test_setup_teardown(a_lease_no_worker_can_load_fails_its_job, start_coordinator,
                                        stop_child),
        cmocka_unit_test_setup_teardown(a_worker_sends_only_worker_frames_and_plausible_deltas,
                                        start_coordinator, stop_child),
        cmocka_unit_test_setup_teardown(handed_back_states_are_checked_and_go_to_the_next_holder,
                                        start_coordinator, stop_child),
        cmocka_unit_test_setup_teardown(before_authentication_frames_are_small_and_idle_peers_yield,
                                        start_coordinator, stop_child),
        cmocka_unit_test_setup_teardown(a_flood_from_one_address_cannot_push_out_another_handshake,
                                        start_coordinator, stop_child),
        cmocka_unit_test_setup_teardown(
            a_watch_flood_gets_one_watch_and_a_reader_that_stops_is_dropped, start_small_queue,
            stop_child),
        cmocka_unit_test_setup_teardown(watchers_hear_of_a_cancel_while_queued_and_the_pool_stops,
                                        start_one_running, stop_child),
        cmocka_unit_test_setup_teardown(heartbeats_keep_a_loading_lease_until_the_load_timeout,
                                        start_short_leases, stop_child),
        cmocka_unit_test_setup_teardown(a_scene_names_only_its_submitted_files, start_coordinator,
                                        stop_child),
        cmocka_unit_test_setup_teardown(a_job_waits_while_running_films_fill_the_budget,
                                        start_small_films, stop_child),
        cmocka_unit_test_setup_teardown(finished_jobs_and_unused_blobs_go_after_the_retention_time,
                                        start_short_retention, stop_child),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
