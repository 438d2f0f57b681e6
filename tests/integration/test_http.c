/* The coordinator's HTTP layer (docs/http.md) against a real coordinator
 * and worker on 127.0.0.1: the routes and their JSON, the image, the
 * event stream, a cancel, the bearer token, bad requests (paths, methods,
 * ids, bodies, an oversized header, a client that stops mid-request), and
 * /metrics parsed back with httptest's exposition-format parser, its
 * counters moving while a job renders.
 *
 * Every wait is bounded; the coordinator's HTTP timeout is 10 s. */
#include <jansson.h>
#include <math.h>
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmocka.h>

#include "base/clock.h"
#include "farmtest.h"
#include "httptest.h"

#define TOKEN "client-secret"

static struct farmtest_farm farm;
static pid_t worker;
static int http_port;
static char job[64];
static pid_t alone; /* the coordinator a test of its own started, until it stops it */

/* A failed assertion leaves no coordinator behind. */
static int stop_alone(void **state)
{
    (void)state;
    if (alone > 0) {
        kill(alone, SIGKILL);
        waitpid(alone, NULL, 0);
        alone = 0;
    }
    return 0;
}

static int cli(const char *out, const char *fmt, ...) __attribute__((format(printf, 2, 3)));
static int cli(const char *out, const char *fmt, ...)
{
    char args[2048], cmd[4096];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(args, sizeof(args), fmt, ap);
    va_end(ap);
    snprintf(cmd, sizeof(cmd),
             "timeout 60 %s --coordinator %s --token-file %s %s > %s 2>>%s/cli.log",
             getenv("MF_CLI"), farm.addr, farm.client_tok, args, out ? out : "/dev/null", farm.dir);
    int rc = system(cmd);
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

static json_t *get_json(const char *path)
{
    struct httptest_response r;
    assert_int_equal(httptest_request(http_port, "GET", path, TOKEN, &r), 0);
    assert_int_equal(r.status, 200);
    char type[128];
    assert_true(httptest_header(&r, "Content-Type", type, sizeof(type)));
    assert_string_equal(type, "application/json");
    json_error_t e;
    json_t *j = json_loads(r.body, 0, &e);
    if (j == NULL)
        print_message("%s: not JSON (%s): %.200s\n", path, e.text, r.body);
    assert_non_null(j);
    httptest_free(&r);
    return j;
}

static json_t *get_job(void)
{
    char path[128];
    snprintf(path, sizeof(path), "/api/v1/jobs/%s", job);
    return get_json(path);
}

/* Waits (at most ~30 s) until the job's state is want; a 404 means the
 * snapshot (every 0.5 s) does not hold the job yet. */
static void wait_state(const char *want)
{
    char path[128];
    snprintf(path, sizeof(path), "/api/v1/jobs/%s", job);
    for (int i = 0; i < 300; i++) {
        struct httptest_response r;
        assert_int_equal(httptest_request(http_port, "GET", path, TOKEN, &r), 0);
        json_t *j = r.status == 200 ? json_loads(r.body, 0, NULL) : NULL;
        const char *state = json_string_value(json_object_get(j, "state"));
        int ok = state && strcmp(state, want) == 0;
        json_decref(j);
        httptest_free(&r);
        if (ok)
            return;
        usleep(100000);
    }
    fail_msg("job %s never reached state %s", job, want);
}

static int start_farm(void **state)
{
    (void)state;
    static const char *const extra[] = {
        "--http", "127.0.0.1:0", "--http-port-file", NULL, "--pool-threads", "1", NULL};
    static char port_file[300];
    const char *flags[8];
    memcpy(flags, extra, sizeof(extra));
    farm.dir[0] = '\0';
    /* The port file is inside the farm's folder, known once it is made. */
    char tmpl[] = "/tmp/mf-http-XXXXXX";
    char *d = mkdtemp(tmpl);
    assert_non_null(d);
    snprintf(port_file, sizeof(port_file), "%s/http.port", d);
    flags[3] = port_file;
    farmtest_farm_start(&farm, "/tmp/mf-httpfarm-XXXXXX", flags);
    http_port = farmtest_port(port_file);
    assert_true(http_port > 0);
    unlink(port_file);
    rmdir(d);
    worker = farmtest_farm_worker(&farm, "w1", "1", "0.25");
    char scene[400], idfile[400];
    snprintf(scene, sizeof(scene), "%s/scenes/cornell-box.json", MF_SOURCE_DIR);
    snprintf(idfile, sizeof(idfile), "%s/job.txt", farm.dir);
    assert_int_equal(cli(idfile, "submit %s --resolution 32x32 --time 120 --seed 7", scene), 0);
    FILE *f = fopen(idfile, "r");
    assert_non_null(f);
    assert_int_equal(fscanf(f, "%63s", job), 1);
    fclose(f);
    wait_state("running");
    return 0;
}

static int stop_farm(void **state)
{
    (void)state;
    if (worker > 0) {
        kill(worker, SIGTERM);
        waitpid(worker, NULL, 0);
    }
    farmtest_farm_stop(&farm);
    return 0;
}

static void test_http_refuses_without_the_token(void **state)
{
    (void)state;
    const char *paths[] = {"/api/v1/jobs", "/api/v1/workers", "/metrics", "/api/v1/jobs/x/cancel"};
    for (int i = 0; i < 4; i++) {
        struct httptest_response r;
        assert_int_equal(httptest_request(http_port, i == 3 ? "POST" : "GET", paths[i], NULL, &r),
                         0);
        assert_int_equal(r.status, 401);
        assert_non_null(strstr(r.body, "Bearer"));
        httptest_free(&r);
        assert_int_equal(httptest_request(http_port, "GET", paths[i], "client-secreT", &r), 0);
        assert_int_equal(r.status, 401);
        httptest_free(&r);
    }
    /* The dashboard's own files hold no data and load without it. */
    struct httptest_response r;
    assert_int_equal(httptest_request(http_port, "GET", "/", NULL, &r), 0);
    assert_int_equal(r.status, 200);
    assert_non_null(strstr(r.body, "<html"));
    httptest_free(&r);
}

static void test_http_routes_answer_json_and_png(void **state)
{
    (void)state;
    json_t *list = get_json("/api/v1/jobs");
    json_t *jobs = json_object_get(list, "jobs");
    assert_int_equal(json_array_size(jobs), 1);
    assert_string_equal(json_string_value(json_object_get(json_array_get(jobs, 0), "id")), job);
    json_decref(list);

    /* One row per group in the region table, each with one estimate per
     * region; the regions' merged means are positive on the lit box. */
    json_t *j = NULL;
    for (int i = 0; i < 100; i++) {
        json_decref(j);
        j = get_job();
        /* The regions are redone at most once a second: until the first
         * deltas are merged, their means are unknown (null). */
        json_t *rg = json_object_get(j, "regions");
        if (json_is_object(rg) && json_array_size(json_object_get(j, "trace")) >= 1 &&
            json_is_real(json_array_get(json_object_get(rg, "merged"), 5)))
            break;
        usleep(100000);
    }
    json_t *regions = json_object_get(j, "regions");
    assert_true(json_is_object(regions));
    size_t cells = (size_t)(json_integer_value(json_object_get(regions, "nx")) *
                            json_integer_value(json_object_get(regions, "ny")));
    assert_true(cells >= 4);
    json_t *groups = json_object_get(regions, "groups");
    assert_int_equal(json_array_size(groups), json_array_size(json_object_get(j, "groups")));
    assert_true(json_array_size(groups) >= 8);
    for (size_t g = 0; g < json_array_size(groups); g++)
        assert_int_equal(json_array_size(json_object_get(json_array_get(groups, g), "mean")),
                         cells);
    assert_true(json_real_value(json_array_get(json_object_get(regions, "merged"), 5)) > 0);

    /* Every tile's R-hat, from the statistics' own diagnosis (4 batches
     * and more): 32x32 in tiles of 16 is 2 x 2 of them, each R-hat at
     * least about 1 and each ESS positive. */
    json_t *tiles = NULL;
    for (int i = 0; i < 300 && !json_is_object(tiles); i++) {
        json_decref(j);
        j = get_job();
        tiles = json_object_get(j, "tiles");
        if (!json_is_object(tiles))
            usleep(100000);
    }
    assert_true(json_is_object(tiles));
    json_t *rh = json_object_get(tiles, "rhat"), *eb = json_object_get(tiles, "ess_bulk");
    assert_int_equal(json_integer_value(json_object_get(tiles, "tiles_x")), 2);
    assert_int_equal(json_array_size(rh), 4);
    assert_int_equal(json_array_size(eb), 4);
    assert_true(json_integer_value(json_object_get(tiles, "batches")) >= 4);
    for (size_t t = 0; t < 4; t++) {
        assert_true(json_number_value(json_array_get(rh, t)) > 0.9);
        assert_true(json_number_value(json_array_get(eb, t)) > 0.0);
    }
    assert_true(json_number_value(json_object_get(j, "b")) > 0);
    assert_true(json_array_size(json_object_get(j, "trace")) >= 1);
    json_decref(j);

    json_t *w = get_json("/api/v1/workers");
    json_t *ws = json_object_get(w, "workers");
    assert_int_equal(json_array_size(ws), 1);
    assert_string_equal(json_string_value(json_object_get(json_array_get(ws, 0), "name")), "w1");
    json_decref(w);

    char path[128];
    snprintf(path, sizeof(path), "/api/v1/jobs/%s/image.png", job);
    struct httptest_response r;
    assert_int_equal(httptest_request(http_port, "GET", path, TOKEN, &r), 0);
    assert_int_equal(r.status, 200);
    assert_true(r.body_len > 8);
    assert_memory_equal(r.body, "\x89PNG\r\n\x1a\n", 8);
    httptest_free(&r);
}

static void expect_error(const char *method, const char *path, int status)
{
    struct httptest_response r;
    assert_int_equal(httptest_request(http_port, method, path, TOKEN, &r), 0);
    if (r.status != status)
        print_message("%s %s: %d %s\n", method, path, r.status, r.body);
    assert_int_equal(r.status, status);
    json_t *e = json_loads(r.body, 0, NULL);
    assert_non_null(e);
    assert_true(strlen(json_string_value(json_object_get(e, "error"))) > 5);
    json_decref(e);
    httptest_free(&r);
}

static void test_http_bad_requests_get_a_named_error(void **state)
{
    (void)state;
    expect_error("GET", "/nope", 404);
    expect_error("GET", "/api/v1/jobs/no-such-job", 404);
    expect_error("GET", "/api/v1/jobs/bad%20id", 400);
    expect_error("GET", "/api/v1/jobs/x/cancel", 405);
    expect_error("DELETE", "/api/v1/jobs", 405);
    char path[128];
    snprintf(path, sizeof(path), "/api/v1/jobs/%s/nothing", job);
    expect_error("GET", path, 404);

    /* A body is refused before it is read. */
    char req[512];
    int n = snprintf(req, sizeof(req),
                     "POST /api/v1/jobs/%s/cancel HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer "
                     "%s\r\nContent-Length: 100000\r\n\r\n",
                     job, TOKEN);
    struct httptest_response r;
    assert_int_equal(httptest_raw(http_port, req, (size_t)n, 30.0, &r), 0);
    assert_int_equal(r.status, 413);
    httptest_free(&r);

    /* A 64-KiB header is more than a connection's memory holds. */
    size_t big = 64 * 1024;
    char *huge = malloc(big + 256);
    n = snprintf(huge, 256, "GET /api/v1/jobs HTTP/1.1\r\nHost: x\r\nX-Filler: ");
    memset(huge + n, 'a', big);
    memcpy(huge + n + big, "\r\n\r\n", 5);
    assert_int_equal(httptest_raw(http_port, huge, (size_t)n + big + 4, 30.0, &r), 0);
    free(huge);
    print_message("an oversized header: %d\n", r.status);
    assert_true(r.status == 431 || r.status == 413 || r.status == 400);
    httptest_free(&r);
}

/* A client that sends half a request and waits is closed by the server
 * (its 10-s timeout) before the test's own 40-s receive timeout. */
static void test_http_a_slow_client_is_closed(void **state)
{
    (void)state;
    const char *half = "GET /api/v1/jobs HTTP/1.1\r\nHost: x\r\n";
    double t0 = mf_clock_now();
    struct httptest_response r;
    assert_int_equal(httptest_raw(http_port, half, strlen(half), 40.0, &r), 0);
    double waited = mf_clock_now() - t0;
    print_message("a half request was closed after %.1f s (status %d)\n", waited, r.status);
    assert_true(r.closed_by_peer); /* by the server, not by our receive timeout */
    assert_int_not_equal(r.status, 200);
    httptest_free(&r);
}

static struct httptest_metrics read_metrics(void)
{
    struct httptest_response r;
    assert_int_equal(httptest_request(http_port, "GET", "/metrics", TOKEN, &r), 0);
    assert_int_equal(r.status, 200);
    char type[128];
    assert_true(httptest_header(&r, "Content-Type", type, sizeof(type)));
    assert_non_null(strstr(type, "version=0.0.4"));
    struct httptest_metrics m;
    char why[300] = "";
    int rc = httptest_metrics_parse(r.body, &m, why, sizeof(why));
    if (rc < 0)
        print_message("metrics: %s\n", why);
    assert_int_equal(rc, 0);
    httptest_free(&r);
    return m;
}

static void test_http_metrics_parse_and_move(void **state)
{
    (void)state;
    struct httptest_metrics a = read_metrics();
    assert_true(httptest_metric(&a, "metrofarm_jobs{state=\"running\"}") == 1.0);
    assert_true(httptest_metric(&a, "metrofarm_connections{role=\"worker\"}") == 1.0);
    assert_true(httptest_metric(&a, "metrofarm_leases_total{event=\"issued\"}") >= 1.0);
    /* The earlier test's eight refusals. */
    assert_true(httptest_metric(&a, "metrofarm_authentication_failures_total{port=\"http\"}") >=
                8.0);
    double lag_n = httptest_metric(&a, "metrofarm_event_loop_lag_seconds_count");
    assert_true(lag_n > 0);
    assert_true(httptest_metric(&a, "metrofarm_event_loop_lag_seconds_bucket{le=\"+Inf\"}") ==
                lag_n);
    double applied = httptest_metric(&a, "metrofarm_deltas_total{result=\"applied\"}");
    double bytes = httptest_metric(&a, "metrofarm_received_bytes_total");
    struct httptest_metrics b = {0};
    int moved = 0;
    for (int i = 0; i < 50 && !moved; i++) {
        usleep(200000);
        httptest_metrics_free(&b);
        b = read_metrics();
        moved = httptest_metric(&b, "metrofarm_deltas_total{result=\"applied\"}") > applied &&
                httptest_metric(&b, "metrofarm_received_bytes_total") > bytes;
    }
    assert_true(moved);
    assert_true(httptest_metric(&b, "metrofarm_http_requests_total") >
                httptest_metric(&a, "metrofarm_http_requests_total"));
    int found = 0;
    for (size_t i = 0; i < b.count; i++)
        found += strcmp(b.samples[i].name, "metrofarm_worker_mutations_per_second") == 0 &&
                 strstr(b.samples[i].series, "worker=\"w1\"") != NULL;
    assert_int_equal(found, 1);
    httptest_metrics_free(&a);
    httptest_metrics_free(&b);
}

/* The event stream sends the job's JSON as events; a cancel over HTTP
 * ends the job, and then the stream. */
static void test_http_events_and_cancel(void **state)
{
    (void)state;
    char req[512], path[128];
    int n = snprintf(req, sizeof(req),
                     "GET /api/v1/jobs/%s/events HTTP/1.1\r\nHost: x\r\nAuthorization: Bearer "
                     "%s\r\n\r\n",
                     job, TOKEN);
    pid_t canceller = fork();
    if (canceller == 0) {
        sleep(3);
        struct httptest_response r;
        snprintf(path, sizeof(path), "/api/v1/jobs/%s/cancel", job);
        int ok = httptest_request(http_port, "POST", path, TOKEN, &r) == 0 && r.status == 202;
        _exit(ok ? 0 : 1);
    }
    struct httptest_response r;
    assert_int_equal(httptest_raw(http_port, req, (size_t)n, 30.0, &r), 0);
    int status;
    waitpid(canceller, &status, 0);
    assert_true(WIFEXITED(status) && WEXITSTATUS(status) == 0);
    assert_int_equal(r.status, 200);
    char type[64];
    assert_true(httptest_header(&r, "Content-Type", type, sizeof(type)));
    assert_string_equal(type, "text/event-stream");
    int events = 0;
    for (const char *p = r.body; (p = strstr(p, "data: {")) != NULL; p++)
        events++;
    print_message("%d events before the stream ended\n", events);
    assert_true(events >= 2);
    assert_non_null(strstr(r.body, "\"state\":\"cancelled\""));
    httptest_free(&r);
    wait_state("cancelled");
    snprintf(path, sizeof(path), "/api/v1/jobs/%s/cancel", job);
    expect_error("POST", path, 409);
}

/* Without a client token on loopback the API is open; off loopback the
 * coordinator refuses to start its HTTP server without a token and HTTPS. */
static void test_http_open_on_loopback_refused_elsewhere(void **state)
{
    (void)state;
    char dir[] = "/tmp/mf-httpopen-XXXXXX";
    assert_non_null(mkdtemp(dir));
    char data[300], port_file[300], hport[300], log[300];
    snprintf(data, sizeof(data), "%s/data", dir);
    snprintf(port_file, sizeof(port_file), "%s/port", dir);
    snprintf(hport, sizeof(hport), "%s/http.port", dir);
    snprintf(log, sizeof(log), "%s/coordinator.log", dir);
    char *open_argv[] = {getenv("MF_COORD_BIN"),
                         "--listen",
                         "127.0.0.1:0",
                         "--data-dir",
                         data,
                         "--port-file",
                         port_file,
                         "--http",
                         "127.0.0.1:0",
                         "--http-port-file",
                         hport,
                         NULL};
    pid_t pid = alone = farmtest_spawn(open_argv, log);
    int port = farmtest_port(hport);
    assert_true(port > 0);
    struct httptest_response r;
    assert_int_equal(httptest_request(port, "GET", "/api/v1/jobs", NULL, &r), 0);
    assert_int_equal(r.status, 200);
    assert_string_equal(r.body, "{\"jobs\":[]}");
    httptest_free(&r);
    kill(pid, SIGTERM);
    int status;
    waitpid(pid, &status, 0);
    alone = 0;
    assert_true(WIFEXITED(status) && WEXITSTATUS(status) == 0);

    /* The address is checked before anything binds it. */
    char *wide_argv[] = {getenv("MF_COORD_BIN"),
                         "--listen",
                         "127.0.0.1:0",
                         "--data-dir",
                         data,
                         "--http",
                         "0.0.0.0:0",
                         NULL};
    pid = farmtest_spawn(wide_argv, log);
    waitpid(pid, &status, 0);
    assert_true(WIFEXITED(status) && WEXITSTATUS(status) == 1);
    assert_int_equal(farmtest_log_count(log, "needs a client token"), 1);
    /* A token alone is not enough off loopback: it would cross in clear. */
    char token[300];
    snprintf(token, sizeof(token), "%s/token", dir);
    FILE *tf = fopen(token, "w");
    assert_non_null(tf);
    fputs("0123456789abcdef0123456789abcdef\n", tf);
    fclose(tf);
    char *token_argv[] = {getenv("MF_COORD_BIN"), "--listen", "127.0.0.1:0", "--data-dir", data,
                          "--token-file",         token,      "--http",      "0.0.0.0:0",  NULL};
    pid = farmtest_spawn(token_argv, log);
    waitpid(pid, &status, 0);
    assert_true(WIFEXITED(status) && WEXITSTATUS(status) == 1);
    assert_int_equal(farmtest_log_count(log, "and HTTPS (--http-cert and --http-key)"), 1);
    char cmd[400];
    snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
    assert_int_equal(system(cmd), 0);
}

/* With --http-cert and --http-key the port speaks HTTPS (curl checks the
 * certificate); plain HTTP to it gets no answer; one of the two flags
 * alone is refused at start. */
static void test_http_serves_https_with_a_certificate(void **state)
{
    (void)state;
    if (system("command -v openssl > /dev/null && command -v curl > /dev/null") != 0) {
        print_message("skipped: needs the openssl and curl commands (scripts/setup.sh)\n");
        skip();
    }
    char dir[] = "/tmp/mf-https-XXXXXX";
    assert_non_null(mkdtemp(dir));
    char cmd[1600];
    snprintf(cmd, sizeof(cmd),
             "cd %s && openssl req -x509 -newkey rsa:2048 -nodes -keyout key.pem -out cert.pem "
             "-days 1 -subj /CN=127.0.0.1 -addext subjectAltName=IP:127.0.0.1 2> openssl.log",
             dir);
    assert_int_equal(system(cmd), 0);
    char data[300], hport[300], log[300], cert[300], key[300];
    snprintf(data, sizeof(data), "%s/data", dir);
    snprintf(hport, sizeof(hport), "%s/http.port", dir);
    snprintf(log, sizeof(log), "%s/coordinator.log", dir);
    snprintf(cert, sizeof(cert), "%s/cert.pem", dir);
    snprintf(key, sizeof(key), "%s/key.pem", dir);
    char *argv[] = {getenv("MF_COORD_BIN"),
                    "--listen",
                    "127.0.0.1:0",
                    "--data-dir",
                    data,
                    "--http",
                    "127.0.0.1:0",
                    "--http-port-file",
                    hport,
                    "--http-cert",
                    cert,
                    "--http-key",
                    key,
                    NULL};
    pid_t pid = alone = farmtest_spawn(argv, log);
    int port = farmtest_port(hport);
    assert_true(port > 0);
    snprintf(cmd, sizeof(cmd),
             "timeout 30 curl -s --cacert %s https://127.0.0.1:%d/api/v1/jobs > %s/out.json", cert,
             port, dir);
    assert_int_equal(system(cmd), 0);
    snprintf(cmd, sizeof(cmd), "grep -qx '{\"jobs\":\\[\\]}' %s/out.json", dir);
    assert_int_equal(system(cmd), 0);
    struct httptest_response r;
    assert_int_equal(httptest_request(port, "GET", "/api/v1/jobs", NULL, &r), 0);
    assert_int_not_equal(r.status, 200);
    httptest_free(&r);
    kill(pid, SIGTERM);
    int status;
    waitpid(pid, &status, 0);
    alone = 0;
    assert_true(WIFEXITED(status) && WEXITSTATUS(status) == 0);

    argv[11] = NULL; /* --http-cert without --http-key */
    pid = farmtest_spawn(argv, log);
    waitpid(pid, &status, 0);
    assert_true(WIFEXITED(status) && WEXITSTATUS(status) == 1);
    assert_int_equal(farmtest_log_count(log, "--http-cert and --http-key go together"), 1);
    snprintf(cmd, sizeof(cmd), "rm -rf %s", dir);
    assert_int_equal(system(cmd), 0);
}

int main(void)
{
    const struct CMUnitTest farm_tests[] = {
        cmocka_unit_test(test_http_refuses_without_the_token),
        cmocka_unit_test(test_http_routes_answer_json_and_png),
        cmocka_unit_test(test_http_bad_requests_get_a_named_error),
        cmocka_unit_test(test_http_a_slow_client_is_closed),
        cmocka_unit_test(test_http_metrics_parse_and_move),
        cmocka_unit_test(test_http_events_and_cancel),
    };
    const struct CMUnitTest own[] = {
        cmocka_unit_test_teardown(test_http_open_on_loopback_refused_elsewhere, stop_alone),
        cmocka_unit_test_teardown(test_http_serves_https_with_a_certificate, stop_alone),
    };
    int failed = cmocka_run_group_tests_name("http", farm_tests, start_farm, stop_farm);
    return failed + cmocka_run_group_tests_name("http_open", own, NULL, NULL);
}
