/* Issue 11's findings about connections, watchers, files and memory,
 * against a real coordinator on loopback (docs/security.md): small frames
 * and fair handshakes before authentication, one watch per connection and
 * a cap on what waits for a peer that does not read, watchers told of a
 * cancel while queued, a scene that names only its submitted files,
 * memory admission across jobs, retention, and the embedded farm's token.
 * Leases and workers' frames are in test_lease_limits.c.
 *
 * Every test starts its own coordinator on 127.0.0.1 with --port 0
 * (limitstest.h); fake workers and clients speak the wire protocol from
 * the test. Every loop and wait is bounded. */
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
#include "limitstest.h"
#include "wiretest.h"
#include "worker.h"

/* ---- M2: before authentication ------------------------------------------- */

static void before_authentication_frames_are_small_and_idle_peers_yield(void **state)
{
    (void)state;
    /* A 5000-byte Hello: over the 4 KiB limit before Auth. Before, it was
     * answered with a Challenge (the limit was 64 MiB). */
    struct mf_client c;
    wt_wrap_fd(&c, wt_connect(lt.addr));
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
        fds[i] = wt_connect(lt.addr);
    usleep(200 * 1000);
    struct mf_client real;
    char why[600];
    int rc = mf_client_connect(&real, lt.addr, "client-secret", 10, why, sizeof(why));
    print_message("a client after %d idle connections: %s\n", IDLE, rc < 0 ? why : "connected");
    assert_int_equal(rc, 0);
    assert_true(lt_refused_connections(&real) >= IDLE - 64);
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
    a.sin_port = htons((uint16_t)atoi(strchr(lt.addr, ':') + 1));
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
    wt_handshake(&c, lt.addr, METROFARM__V1__ROLE__ROLE_CLIENT, NULL, nonce);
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
                  (unsigned long long)lt_refused_connections(&c));
    mf_client_close(&c);
    for (int i = 0; i < FIRST + THEN; i++)
        close(fds[i]);
}

/* ---- H7: one watch per connection, and a peer that does not read ---------- */

static void a_watch_flood_gets_one_watch_and_a_reader_that_stops_is_dropped(void **state)
{
    (void)state;
    struct mf_client c;
    lt_client(&c);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    o.time_budget = 60;
    char job[64];
    lt_submit_demo(&c, &o, job);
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
    lt_client(&flood);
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
    uint64_t refused = lt_refused_connections(&c);
    print_message("refused connections after the flood: %llu\n", (unsigned long long)refused);
    assert_true(refused >= 1);
    assert_true(lt_closed_within(&flood, 20));
    mf_client_close(&flood);
    mf_client_close(&c);
    assert_int_equal(waitpid(lt.child, NULL, WNOHANG), 0);
}

/* ---- L4 and M3: watchers and cancels before the chains ------------------- */

static void watchers_hear_of_a_cancel_while_queued_and_the_pool_stops(void **state)
{
    (void)state;
    struct mf_client c;
    lt_client(&c);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    o.time_budget = 60;
    char first[64], second[64];
    lt_submit_demo(&c, &o, first);
    /* --max-running 1: the second job waits in the queue. */
    lt_submit_demo(&c, &o, second);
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
    lt_submit_demo(&c, &o, big);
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

/* ---- M1: a scene names only its submitted files -------------------------- */

/* Submits a one-file pbrt scene whose world is body; returns the Error's
 * text (or fails when it is accepted). */
static void submit_pbrt(struct mf_client *c, const char *body, char *msg, size_t n)
{
    char path[400];
    snprintf(path, sizeof(path), "%s/evil.pbrt", lt.dir);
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
    lt_client(&c);
    char msg[700];
    for (size_t i = 0; i < sizeof(refs) / sizeof(refs[0]); i++) {
        submit_pbrt(&c, refs[i], msg, sizeof(msg));
        print_message("%s\n  -> %s\n", refs[i], msg);
        assert_non_null(strstr(msg, "not one of the scene's files"));
        assert_null(strstr(msg, lt.dir));
    }
    /* A file inside the folder but not submitted: an error, without the
     * coordinator's paths. */
    submit_pbrt(&c, "Shape \"plymesh\" \"string filename\" \"../m.ply\"", msg, sizeof(msg));
    print_message("missing ../m.ply -> %s\n", msg);
    assert_null(strstr(msg, lt.dir));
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
    lt_client(&c);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    o.time_budget = 60;
    o.width = o.height = 128;
    o.groups = 4;
    char big[64], small[64], st[32], msg[600];
    lt_submit_demo(&c, &o, big);
    double end = mf_clock_now() + 20;
    do {
        wt_job_state(&c, big, st, sizeof(st), msg, sizeof(msg));
        usleep(100 * 1000);
    } while (strcmp(st, "running") != 0 && mf_clock_now() < end);
    assert_string_equal(st, "running");
    wt_small_options(&o);
    lt_submit_demo(&c, &o, small);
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
    snprintf(path, sizeof(path), "%s/%s", lt.data, sub);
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
    lt_client(&c);
    Metrofarm__V1__JobOptions o;
    wt_small_options(&o);
    char job[64], st[32], msg[600];
    lt_submit_demo(&c, &o, job);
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
    assert_int_equal(mf_farm_local_start(&f, 1, 1, MF_DELTA_COMPRESSION_AUTO, why, sizeof(why)), 0);
    assert_int_equal(mf_farm_local_start(&g, 1, 1, MF_DELTA_COMPRESSION_AUTO, why, sizeof(why)), 0);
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
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(the_embedded_farm_admits_only_its_own_random_token),
        cmocka_unit_test_setup_teardown(before_authentication_frames_are_small_and_idle_peers_yield,
                                        lt_start_coordinator, lt_stop),
        cmocka_unit_test_setup_teardown(a_flood_from_one_address_cannot_push_out_another_handshake,
                                        lt_start_coordinator, lt_stop),
        cmocka_unit_test_setup_teardown(
            a_watch_flood_gets_one_watch_and_a_reader_that_stops_is_dropped, lt_start_small_queue,
            lt_stop),
        cmocka_unit_test_setup_teardown(watchers_hear_of_a_cancel_while_queued_and_the_pool_stops,
                                        lt_start_one_running, lt_stop),
        cmocka_unit_test_setup_teardown(a_scene_names_only_its_submitted_files,
                                        lt_start_coordinator, lt_stop),
        cmocka_unit_test_setup_teardown(a_job_waits_while_running_films_fill_the_budget,
                                        lt_start_small_films, lt_stop),
        cmocka_unit_test_setup_teardown(finished_jobs_and_unused_blobs_go_after_the_retention_time,
                                        lt_start_short_retention, lt_stop),
    };
    return lt_main("test_limits", tests, sizeof(tests) / sizeof(tests[0]));
}
