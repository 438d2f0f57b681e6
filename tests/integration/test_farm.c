/* The farm end to end on loopback: a coordinator and two worker processes
 * render a job submitted from the CLI, and a 3840x2160 one whose deltas
 * are tiled, compressed from k0 and raw from k1, which sends them in several
 * parts; a worker paused past the lease
 * timeout and later killed loses its chains to the other worker without
 * double counting; and malformed or unauthorized input closes only its
 * own connection while the coordinator serves on.
 *
 * Correctness is statistical: the farm's image mean against a path-traced
 * reference, |z| < 4.5 with z from the report's between-group standard
 * error (with se(b*)) and the reference's own (false alarm ~7e-6 per
 * check). */
#include <errno.h>
#include <jansson.h>
#include <math.h>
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
#include <sys/stat.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

#include <cmocka.h>

#include "../../cli/client.h"
#include "farmtest.h"
#include "net/auth.h"
#include "net/frame.h"

#define WIRE(name) METROFARM__V1__ENVELOPE__BODY_##name

static char dir[256], addr[64], client_tok[300], worker_tok[300];
static int cli_timeout = 120; /* seconds a CLI command may take */
static pid_t coord_pid, workers[2];
static double ref_mean, ref_se;

/* Runs the CLI with the given arguments; stdout goes to out. */
static int cli(const char *out, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int cli(const char *out, const char *fmt, ...)
{
    char args[2048], cmd[4096];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(args, sizeof(args), fmt, ap);
    va_end(ap);
    snprintf(cmd, sizeof(cmd),
             "timeout %d %s %s --coordinator %s --token-file %s > %s 2>>%s/cli.log", cli_timeout,
             getenv("MF_CLI"), args, addr, client_tok, out ? out : "/dev/null", dir);
    int rc = system(cmd);
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

static pid_t start_worker(const char *name)
{
    char log[300], cache[300];
    snprintf(log, sizeof(log), "%s/%s.log", dir, name);
    snprintf(cache, sizeof(cache), "%s/cache-%s", dir, name);
    char *argv[] = {getenv("MF_WORKER_BIN"), "--coordinator", addr, "--threads", "1",
                    "--token-file", worker_tok, "--name", (char *)name, "--cache-dir", cache,
                    "--delta-seconds", "0.25",
                    /* k1 sends a large delta in parts of <= 512 KiB,
                     * uncompressed (the default to a loopback
                     * coordinator); k0 compresses its tiles. */
                    strcmp(name, "k1") == 0   ? "--delta-part-kib"
                    : strcmp(name, "k0") == 0 ? "--delta-compression"
                                              : NULL,
                    strcmp(name, "k1") == 0 ? "512" : "on", NULL};
    return farmtest_spawn(argv, log);
}

/* Starts a coordinator with its data, port file and log named with
 * suffix, and writes its address. */
static pid_t start_coordinator(const char *suffix, const char *lease_timeout, char where[64])
{
    char data[300], port_file[300], log[300];
    snprintf(data, sizeof(data), "%s/data%s", dir, suffix);
    snprintf(port_file, sizeof(port_file), "%s/port%s", dir, suffix);
    snprintf(log, sizeof(log), "%s/coordinator%s.log", dir, suffix);
    char *argv[] = {getenv("MF_COORD_BIN"),
                    "--listen",
                    "127.0.0.1:0",
                    "--data-dir",
                    data,
                    "--port-file",
                    port_file,
                    "--token-file",
                    client_tok,
                    "--worker-token-file",
                    worker_tok,
                    "--lease-timeout",
                    (char *)lease_timeout,
                    "--pool-threads",
                    "2",
                    NULL};
    pid_t pid = farmtest_spawn(argv, log);
    int port = farmtest_port(port_file);
    assert_true(port > 0);
    snprintf(where, 64, "127.0.0.1:%d", port);
    return pid;
}

static int setup(void **state)
{
    (void)state;
    snprintf(dir, sizeof(dir), "/tmp/mf-farm-XXXXXX");
    assert_non_null(mkdtemp(dir));
    snprintf(client_tok, sizeof(client_tok), "%s/client.token", dir);
    snprintf(worker_tok, sizeof(worker_tok), "%s/worker.token", dir);
    farmtest_token(client_tok, "client-secret");
    farmtest_token(worker_tok, "worker-secret");
    coord_pid = start_coordinator("", "0.5", addr);
    workers[0] = start_worker("w0");
    workers[1] = start_worker("w1");
    /* The reference: path tracing, 8 independent batches. */
    farmtest_reference(32, 512, &ref_mean, &ref_se);
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    for (int i = 0; i < 2; i++)
        if (workers[i] > 0) {
            kill(workers[i], SIGTERM);
            waitpid(workers[i], NULL, 0);
        }
    kill(coord_pid, SIGTERM);
    waitpid(coord_pid, NULL, 0);
    char cmd[400];
    if (getenv("MF_KEEP") == NULL) {
        snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
        assert_int_equal(system(cmd), 0);
    } else {
        print_message("kept %s\n", dir);
    }
    return 0;
}

static json_t *load_report(const char *name)
{
    char path[400];
    snprintf(path, sizeof(path), "%s/%s", dir, name);
    return farmtest_report(path);
}

static void check_mean(json_t *r, const char *what)
{
    farmtest_check_mean(r, what, ref_mean, ref_se);
}

static void two_workers_render_a_submitted_job(void **state)
{
    (void)state;
    char out[400];
    snprintf(out, sizeof(out), "%s/workers.txt", dir);
    /* Both workers are connected (bounded wait). */
    char list[2048];
    snprintf(list, sizeof(list), "timeout 120 %s workers --coordinator %s --token-file %s",
             getenv("MF_CLI"), addr, client_tok);
    const char *const names[2] = {"w0", "w1"};
    assert_int_equal(farmtest_wait_workers(list, out, names, 2), 2);
    char scene[400];
    snprintf(scene, sizeof(scene), "%s/scenes/cornell-box.json", MF_SOURCE_DIR);
    assert_int_equal(
        cli(NULL, "submit %s --resolution 32x32 --time 5 --seed 3 --wait -o %s/a.exr", scene, dir),
        0);
    json_t *r = load_report("a.json");
    json_t *ws = json_object_get(json_object_get(r, "farm"), "workers");
    assert_int_equal(json_array_size(ws), 2);
    for (size_t i = 0; i < 2; i++)
        assert_true(json_number_value(json_object_get(json_array_get(ws, i), "mutations")) > 0);
    assert_true(farmtest_number(r, "counts", "nonfinite_splats") == 0);
    /* It stopped on its time budget, not before. */
    assert_string_equal(json_string_value(json_object_get(r, "stop")), "time budget");
    assert_true(farmtest_number(r, NULL, "seconds") >= 5.0);
    check_mean(r, "two workers");
    json_decref(r);
    /* Two mutations per pixel leave most lit pixels known to no one but
     * their neighbours: the coordinator takes its second look at them. */
    assert_int_equal(cli(NULL,
                         "submit %s --resolution 32x32 --mutations-per-pixel 2 --seed 5 "
                         "--wait -o %s/look.exr",
                         scene, dir),
                     0);
    r = load_report("look.json");
    json_t *look = json_object_get(json_object_get(r, "convergence"), "second_look");
    double pixels = json_number_value(json_object_get(look, "pixels"));
    double known = json_number_value(json_object_get(look, "known"));
    json_t *before = json_object_get(look, "est_relmse_before");
    print_message(
        "second look: %.0f pixels, %.0f known, %.3f s, estimate %.4g before, %.4g after\n", pixels,
        known, json_number_value(json_object_get(look, "seconds")), json_number_value(before),
        farmtest_number(r, "convergence", "est_relmse"));
    assert_true(pixels >= 1 && pixels <= 64 && known >= 1 && known <= pixels);
    /* The known pixels' terms changed: the final estimate is not the one
     * before the look. */
    assert_true(json_number_value(before) != farmtest_number(r, "convergence", "est_relmse"));
    assert_true(json_number_value(json_object_get(look, "seconds")) > 0.0);
    assert_true(json_is_number(before) && json_number_value(before) > 0.0);
    json_decref(r);
}

/* 3840x2160: 99.5 MB a dense delta, more than a frame may hold (64 MiB).
 * Tiled, the job finishes on both workers, and its image mean agrees with
 * an in-process render of the same options and seed: |z| < 4.5 with both
 * reports' standard errors (4 groups each: the z is a t with few degrees
 * of freedom, so this bound is looser than its nominal 7e-6). */
static void a_4k_job_is_delivered_in_tiles_and_matches_an_in_process_render(void **state)
{
    (void)state;
    char scene[400], cmd[2048];
    snprintf(scene, sizeof(scene), "%s/scenes/cornell-box.json", MF_SOURCE_DIR);
    /* Short paths and a small pool: the film's size is what is tested. */
    const char *opts = "--resolution 3840x2160 --mutations-per-pixel 0.02 --seed 9 --groups 4 "
                       "--max-depth 3 --pool-size 4000";
    /* Its own coordinator and workers: the first delta holds the whole
     * film (the separate pass), and merging it on a loaded machine can
     * take longer than the 0.5 s lease timeout of the others. */
    char main_addr[64];
    snprintf(main_addr, sizeof(main_addr), "%s", addr);
    pid_t coord = start_coordinator("-4k", "10", addr);
    pid_t k[2] = {start_worker("k0"), start_worker("k1")};
    char out[400], list[2048];
    snprintf(out, sizeof(out), "%s/workers-4k.txt", dir);
    snprintf(list, sizeof(list), "timeout 120 %s workers --coordinator %s --token-file %s",
             getenv("MF_CLI"), addr, client_tok);
    const char *const names[2] = {"k0", "k1"};
    int joined = farmtest_wait_workers(list, out, names, 2);
    cli_timeout = 900;
    int rc = cli(NULL, "submit %s %s --wait -o %s/k.exr", scene, opts, dir);
    cli_timeout = 120;
    for (int i = 0; i < 2; i++) {
        kill(k[i], SIGTERM);
        waitpid(k[i], NULL, 0);
    }
    kill(coord, SIGTERM);
    waitpid(coord, NULL, 0);
    snprintf(addr, sizeof(addr), "%s", main_addr);
    assert_int_equal(joined, 2);
    assert_int_equal(rc, 0);
    json_t *r = load_report("k.json");
    assert_string_equal(json_string_value(json_object_get(r, "stop")), "mutation budget");
    json_t *ws = json_object_get(json_object_get(r, "farm"), "workers");
    assert_int_equal(json_array_size(ws), 2);
    for (size_t i = 0; i < 2; i++)
        assert_true(json_number_value(json_object_get(json_array_get(ws, i), "mutations")) > 0);
    /* One worker's deltas came compressed, the other's raw (protocol 1.5),
     * and both were merged into the mean checked below. */
    char log[400];
    snprintf(log, sizeof(log), "%s/k0.log", dir);
    assert_true(farmtest_log_count(log, "film deltas compressed") >= 1);
    assert_int_equal(farmtest_log_count(log, "film deltas uncompressed"), 0);
    snprintf(log, sizeof(log), "%s/k1.log", dir);
    assert_true(farmtest_log_count(log, "film deltas uncompressed") >= 1);
    snprintf(cmd, sizeof(cmd),
             "timeout 900 %s render %s %s --in-process --threads 2 --quiet -o %s/kref.exr "
             "2>>%s/cli.log",
             getenv("MF_CLI"), scene, opts, dir, dir);
    assert_int_equal(system(cmd), 0);
    json_t *ref = load_report("kref.json");
    double m = farmtest_number(r, "image", "mean_luminance");
    double se = farmtest_number(r, "image", "mean_luminance_se");
    double rm = farmtest_number(ref, "image", "mean_luminance");
    double rse = farmtest_number(ref, "image", "mean_luminance_se");
    double z = (m - rm) / sqrt(se * se + rse * rse);
    print_message("4K: farm %.5g +- %.2g, in process %.5g +- %.2g, z = %.2f\n", m, se, rm, rse, z);
    assert_true(m > 0.0 && se > 0.0 && rse > 0.0);
    assert_true(fabs(z) < 4.5);
    json_decref(ref);
    json_decref(r);
}

/* The embedded farm of `metrofarm render` (protocol 1.6): its worker
 * proves it shares the coordinator's process, and every delta's film then
 * stays in memory instead of crossing the socket. The image agrees with
 * the path-traced reference as the wire's does (check_mean: |z| < 4.5). */
static void the_embedded_farm_keeps_its_films_in_memory_and_agrees_with_the_reference(void **state)
{
    (void)state;
    char scene[400], cmd[2048];
    snprintf(scene, sizeof(scene), "%s/scenes/cornell-box.json", MF_SOURCE_DIR);
    snprintf(cmd, sizeof(cmd),
             "timeout 300 %s render %s --resolution 32x32 --time 4 --seed 7 --threads 2 "
             "-o %s/e.exr >/dev/null 2>>%s/cli.log",
             getenv("MF_CLI"), scene, dir, dir);
    assert_int_equal(system(cmd), 0);
    json_t *r = load_report("e.json");
    double applied = farmtest_number(r, "farm", "deltas_applied");
    double in_memory = farmtest_number(r, "farm", "deltas_in_memory");
    print_message("embedded farm: %.0f deltas applied, %.0f in memory\n", applied, in_memory);
    assert_true(applied >= 2);
    assert_true(in_memory == applied);
    assert_true(farmtest_number(r, "farm", "malformed_deltas") == 0);
    check_mean(r, "embedded farm");
    json_decref(r);
}

/* Submits the demo box at 32x32 without waiting; writes the job id. */
static void submit_demo(double seconds, int seed, char job[64])
{
    char scene[400], idfile[400];
    snprintf(scene, sizeof(scene), "%s/scenes/cornell-box.json", MF_SOURCE_DIR);
    snprintf(idfile, sizeof(idfile), "%s/job-%d.txt", dir, seed);
    assert_int_equal(
        cli(idfile, "submit %s --resolution 32x32 --time %g --seed %d", scene, seconds, seed), 0);
    FILE *f = fopen(idfile, "r");
    assert_non_null(f);
    assert_int_equal(fscanf(f, "%63s", job), 1);
    fclose(f);
}

static void a_paused_then_killed_worker_loses_its_chains_cleanly(void **state)
{
    (void)state;
    char job[64];
    submit_demo(7.0, 4, job);
    sleep(2);
    /* Paused past the lease timeout (0.5 s): its leases move. */
    kill(workers[0], SIGSTOP);
    usleep(1500 * 1000);
    kill(workers[0], SIGCONT);
    sleep(1);
    kill(workers[0], SIGKILL);
    waitpid(workers[0], NULL, 0);
    workers[0] = 0;
    assert_int_equal(cli(NULL, "watch %s", job), 0);
    assert_int_equal(cli(NULL, "fetch %s -o %s/b.exr", job, dir), 0);
    json_t *r = load_report("b.json");
    double reissued = farmtest_number(r, "farm", "leases_reissued");
    double stale = farmtest_number(r, "farm", "stale_deltas_rejected");
    double delay = farmtest_number(r, "farm", "max_reissue_delay_seconds");
    print_message("leases re-issued %.0f, stale deltas rejected %.0f, longest silence before a "
                  "lease moved %.3f s\n",
                  reissued, stale, delay);
    assert_true(reissued >= 1);
    /* Re-issued within the lease timeout (0.5 s) + 2 heartbeats (0.125 s
     * each) + one tick of the expiry timer (0.1 s). */
    assert_true(delay > 0.5 && delay <= 0.5 + 2 * 0.125 + 0.1);
    check_mean(r, "after pause and kill");
    json_decref(r);
    /* A finished job's status carries the estimate's own standard error
     * (the jackknife over groups, the report's est_relmse_se) and says
     * whether the estimate is mature. */
    char status[400];
    snprintf(status, sizeof(status), "%s/status.json", dir);
    assert_int_equal(cli(status, "status %s --json", job), 0);
    json_t *st = json_load_file(status, 0, NULL);
    assert_non_null(st);
    double se = json_number_value(json_object_get(st, "est_relmse_se"));
    print_message("status: est_relmse %.3g +- %.2g, note \"%s\"\n",
                  json_number_value(json_object_get(st, "est_relmse")), se,
                  json_string_value(json_object_get(st, "estimate_note")));
    assert_true(se > 0.0);
    assert_non_null(json_string_value(json_object_get(st, "estimate_note")));
    json_decref(st);
    /* An unknown job is its own exit code; the daemon still answers. */
    assert_int_equal(cli(NULL, "status no-such-job"), 7);
    assert_int_equal(cli(NULL, "status"), 0);
}

static void sigterm_hands_leases_back_and_exits_0(void **state)
{
    (void)state;
    char job[64];
    submit_demo(6.0, 5, job);
    sleep(2);
    /* The only worker left is told to stop: last deltas, leases back. */
    kill(workers[1], SIGTERM);
    int status = -1;
    assert_int_equal(waitpid(workers[1], &status, 0), workers[1]);
    workers[1] = 0;
    assert_true(WIFEXITED(status) && WEXITSTATUS(status) == 0);
    /* A new worker picks the returned leases up, and their chains go on
     * from the states w1 handed back. */
    workers[0] = start_worker("w2");
    char log[400];
    snprintf(log, sizeof(log), "%s/w2.log", dir);
    for (int i = 0; i < 100 && farmtest_log_count(log, "from handed-back states") == 0; i++)
        usleep(50 * 1000);
    /* A third joins: leases are asked back from w2 and moved or split,
     * their chains' states with them. */
    sleep(1);
    workers[1] = start_worker("w3");
    assert_int_equal(cli(NULL, "watch %s", job), 0);
    assert_int_equal(cli(NULL, "fetch %s -o %s/c.exr", job, dir), 0);
    json_t *r = load_report("c.json");
    double reissued = farmtest_number(r, "farm", "leases_reissued");
    double moved = farmtest_number(r, "farm", "leases_moved");
    double split = farmtest_number(r, "farm", "leases_split");
    json_t *ch = json_object_get(json_object_get(r, "farm"), "chains");
    double back = json_number_value(json_object_get(ch, "handed_back"));
    double refused = json_number_value(json_object_get(ch, "handbacks_refused"));
    double continued = json_number_value(json_object_get(ch, "continued"));
    double from_pool = json_number_value(json_object_get(ch, "from_pool"));
    print_message("after SIGTERM and a join: leases re-issued %.0f, moved %.0f, split %.0f; "
                  "chains handed back %.0f (refused %.0f), continued %.0f, from their pool "
                  "starts %.0f\n",
                  reissued, moved, split, back, refused, continued, from_pool);
    assert_true(reissued >= 1);
    /* Every state handed back was continued by the next holder (the same
     * build replays it exactly): none restarted from the pool. */
    assert_true(back >= 1);
    assert_true(refused == 0);
    assert_true(continued == back);
    assert_true(moved + split >= 1);
    assert_true(farmtest_log_count(log, "from handed-back states") >= 1);
    json_t *ws = json_object_get(json_object_get(r, "farm"), "workers");
    assert_true(json_array_size(ws) >= 2); /* w1 before, w2 (and w3) after */
    check_mean(r, "after SIGTERM and a join");
    json_decref(r);
}

static int raw_connect(void)
{
    int fd = socket(AF_INET, SOCK_STREAM, 0);
    struct sockaddr_in a = {0};
    a.sin_family = AF_INET;
    a.sin_port = htons((uint16_t)atoi(strchr(addr, ':') + 1));
    a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    assert_int_equal(connect(fd, (struct sockaddr *)&a, sizeof(a)), 0);
    struct timeval tv = {5, 0};
    setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof(tv));
    return fd;
}

/* Sends bytes and expects the coordinator to close the connection,
 * possibly after an Error frame; returns what it sent back. */
static size_t expect_closed(const void *bytes, size_t n, int close_write, char *back, size_t cap)
{
    int fd = raw_connect();
    assert_int_equal(send(fd, bytes, n, MSG_NOSIGNAL), (ssize_t)n);
    if (close_write)
        shutdown(fd, SHUT_WR);
    size_t got = 0;
    for (int i = 0; i < 100; i++) {
        ssize_t k = recv(fd, back + got, cap - got - 1, 0);
        if (k == 0)
            break;
        if (k < 0)
            fail_msg("the coordinator did not close the connection within 5 s");
        got += (size_t)k;
    }
    back[got] = '\0';
    close(fd);
    return got;
}

static void send_frame(int fd, mf_envelope_t *env)
{
    uint8_t *buf;
    size_t len;
    assert_int_equal(mf_frame_pack(env, 1 << 20, &buf, &len), 0);
    assert_int_equal(send(fd, buf, len, MSG_NOSIGNAL), (ssize_t)len);
    free(buf);
}

/* The coordinator's refusal counters. */
static void counters(double *bad_frames, double *auth_failures, double *bad_requests)
{
    struct mf_client c;
    char why[600];
    assert_int_equal(mf_client_connect(&c, addr, "client-secret", 10, why, sizeof(why)), 0);
    Metrofarm__V1__WorkersQuery q = METROFARM__V1__WORKERS_QUERY__INIT;
    q.request = 5;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(WORKERS_QUERY);
    env.workers_query = &q;
    assert_int_equal(mf_client_send(&c, &env), 0);
    mf_envelope_t *e = NULL;
    assert_int_equal(mf_client_recv(&c, 10, &e, why, sizeof(why)), 0);
    assert_int_equal(e->body_case, WIRE(WORKER_LIST));
    *bad_frames = (double)e->worker_list->bad_frames;
    *auth_failures = (double)e->worker_list->auth_failures;
    *bad_requests = (double)e->worker_list->bad_requests;
    mf_frame_free(e);
    mf_client_close(&c);
}

static void bad_input_closes_only_its_connection(void **state)
{
    (void)state;
    char back[4096];
    double bad0, auth0, req0;
    counters(&bad0, &auth0, &req0);
    /* Garbage bytes. */
    expect_closed("\x00\x00\x00\x05garbage", 11, 0, back, sizeof(back));
    /* A length over the 64 MiB limit. */
    expect_closed("\x7f\xff\xff\xff", 4, 0, back, sizeof(back));
    /* A frame cut short, then end of stream. */
    expect_closed("\x00\x00\x01\x00\x0a\x02", 6, 1, back, sizeof(back));
    /* Wrong protocol major version: an Error frame with a readable reason. */
    Metrofarm__V1__Hello h = METROFARM__V1__HELLO__INIT;
    h.role = METROFARM__V1__ROLE__ROLE_CLIENT;
    h.major = 2;
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(HELLO);
    env.hello = &h;
    uint8_t *buf;
    size_t len;
    assert_int_equal(mf_frame_pack(&env, 1 << 20, &buf, &len), 0);
    size_t got = expect_closed(buf, len, 0, back, sizeof(back));
    free(buf);
    assert_true(got > 4);
    mf_envelope_t *e = NULL;
    assert_int_equal(mf_frame_unpack((uint8_t *)back + 4, got - 4, 1 << 16, &e), 0);
    assert_int_equal(e->body_case, WIRE(ERROR));
    print_message("version refusal: %s\n", e->error->message);
    assert_non_null(strstr(e->error->message, "not supported"));
    mf_frame_free(e);
    /* Wrong tokens: the worker's token does not make a client. */
    struct mf_client c;
    char why[600];
    assert_true(mf_client_connect(&c, addr, "worker-secret", 10, why, sizeof(why)) < 0);
    print_message("wrong token: %s\n", why);
    assert_non_null(strstr(why, "authentication failed"));
    mf_client_close(&c);
    /* A worker may not submit or cancel. */
    assert_int_equal(mf_client_connect(&c, addr, "client-secret", 10, why, sizeof(why)), 0);
    /* A scene that fails to load on the coordinator: the loader's text
     * comes back to the submitter. */
    const char *broken = "{\"camera\": {}, \"materials\": {\"m\": {\"type\": \"velvet\"}}}";
    char path[400];
    snprintf(path, sizeof(path), "%s/broken.json", dir);
    FILE *f = fopen(path, "w");
    fputs(broken, f);
    fclose(f);
    uint8_t sha[32];
    uint64_t size;
    assert_int_equal(mf_client_upload(&c, path, sha, &size), 0);
    Metrofarm__V1__FileRef ref = METROFARM__V1__FILE_REF__INIT, *refp = &ref;
    ref.path = "broken.json";
    ref.sha256.data = sha;
    ref.sha256.len = 32;
    ref.size = size;
    Metrofarm__V1__JobOptions o = METROFARM__V1__JOB_OPTIONS__INIT;
    o.time_budget = 1;
    Metrofarm__V1__Submit s = METROFARM__V1__SUBMIT__INIT;
    s.request = 42;
    s.scene = "broken.json";
    s.n_files = 1;
    s.files = &refp;
    s.options = &o;
    env = (mf_envelope_t)METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(SUBMIT);
    env.submit = &s;
    assert_int_equal(mf_client_send(&c, &env), 0);
    assert_int_equal(mf_client_recv(&c, 10, &e, why, sizeof(why)), 0);
    assert_int_equal(e->body_case, WIRE(ERROR));
    assert_int_equal(e->error->request, 42);
    print_message("broken scene: %s\n", e->error->message);
    assert_non_null(strstr(e->error->message, "scene does not load"));
    assert_non_null(strstr(e->error->message, "camera.position"));
    mf_frame_free(e);
    /* A path that leaves the job folder is refused. */
    ref.path = "../../escape.json";
    s.scene = ref.path;
    s.request = 43;
    assert_int_equal(mf_client_send(&c, &env), 0);
    assert_int_equal(mf_client_recv(&c, 10, &e, why, sizeof(why)), 0);
    assert_int_equal(e->body_case, WIRE(ERROR));
    assert_non_null(strstr(e->error->message, "relative"));
    mf_frame_free(e);
    /* An unknown body kind closes this connection. */
    send_frame(c.fd, &env); /* still fine */
    uint8_t unknown[] = {0, 0, 0, 3, 0x9a, 0x06, 0x00};
    assert_int_equal(send(c.fd, unknown, sizeof(unknown), MSG_NOSIGNAL), 7);
    int closed = 0;
    for (int i = 0; i < 50 && !closed; i++) {
        int rc = mf_client_recv(&c, 0.2, &e, why, sizeof(why));
        if (rc == 0)
            mf_frame_free(e);
        closed = rc < 0;
    }
    assert_true(closed);
    mf_client_close(&c);
    /* A client that leaves in the middle of an upload: its partial blob
     * is dropped, nothing else. */
    assert_int_equal(mf_client_connect(&c, addr, "client-secret", 10, why, sizeof(why)), 0);
    uint8_t part[1000] = {0}, fake_sha[32] = {1};
    Metrofarm__V1__BlobChunk ch = METROFARM__V1__BLOB_CHUNK__INIT;
    ch.sha256.data = fake_sha;
    ch.sha256.len = 32;
    ch.size = 5000;
    ch.data.data = part;
    ch.data.len = sizeof(part);
    env = (mf_envelope_t)METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(BLOB);
    env.blob = &ch;
    assert_int_equal(mf_client_send(&c, &env), 0);
    mf_client_close(&c);
    /* An unauthenticated connection that says nothing is dropped after 5 s
     * (not waited for here); the daemon serves others meanwhile. */
    int idle = raw_connect();
    assert_int_equal(cli(NULL, "workers"), 0);
    close(idle);
    /* Every refusal above was counted: garbage, over the limit, cut short,
     * wrong version and unknown body as bad frames; the wrong token as an
     * authentication failure; the two bad submits as failed requests. */
    double bad1, auth1, req1;
    counters(&bad1, &auth1, &req1);
    print_message("counters: bad frames +%.0f, auth failures +%.0f, bad requests +%.0f\n",
                  bad1 - bad0, auth1 - auth0, req1 - req0);
    assert_true(bad1 - bad0 >= 5);
    assert_true(auth1 - auth0 >= 1);
    assert_true(req1 - req0 >= 2);
}

int main(void)
{
    if (getenv("MF_CLI") == NULL || getenv("MF_COORD_BIN") == NULL ||
        getenv("MF_WORKER_BIN") == NULL) {
        fprintf(stderr, "test_farm: set MF_CLI, MF_COORD_BIN and MF_WORKER_BIN (ctest does)\n");
        return 1;
    }
    signal(SIGPIPE, SIG_IGN);
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(two_workers_render_a_submitted_job),
        cmocka_unit_test(a_4k_job_is_delivered_in_tiles_and_matches_an_in_process_render),
        cmocka_unit_test(the_embedded_farm_keeps_its_films_in_memory_and_agrees_with_the_reference),
        cmocka_unit_test(a_paused_then_killed_worker_loses_its_chains_cleanly),
        cmocka_unit_test(sigterm_hands_leases_back_and_exits_0),
        cmocka_unit_test(bad_input_closes_only_its_connection),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
