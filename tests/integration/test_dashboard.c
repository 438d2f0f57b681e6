/* The dashboard end to end: a coordinator (loopback, no token, so the page
 * needs none) with --http, a worker and a submitted job, and headless
 * Chromium (Debian's chromium) reading the pages: the job appears in the
 * jobs list, its progress advances between two reads of its page, its
 * image decodes and is not blank (the page measures it into data-lit),
 * and the groups-by-region table has one row per chain group. A
 * screenshot of the job page goes to $MF_SCREENSHOT (the build folder).
 *
 * Skipped (exit 77) with a message only when Chromium cannot start.
 * Every Chromium run is bounded by timeout(1). */
#include <jansson.h>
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

#include "farmtest.h"
#include "httptest.h"

static char dir[256], addr[64];
static int http_port;
static pid_t coord, worker;
static char job[64];

static int run(const char *fmt, ...) __attribute__((format(printf, 1, 2)));
static int run(const char *fmt, ...)
{
    char cmd[4096];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(cmd, sizeof(cmd), fmt, ap);
    va_end(ap);
    int rc = system(cmd);
    return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

/* Chromium's DOM after the page ran for budget_ms of virtual time, read
 * into a malloc'd string; screenshot (may be NULL) also gets a PNG. */
static char *chromium(const char *url, int budget_ms, const char *screenshot)
{
    char out[400], shot[600] = "";
    snprintf(out, sizeof(out), "%s/dom.html", dir);
    if (screenshot)
        snprintf(shot, sizeof(shot), "--screenshot=%s --window-size=1400,1400", screenshot);
    int rc =
        run("cd %s && timeout 90 chromium --headless --disable-gpu --no-sandbox "
            "--user-data-dir=%s/chrome --virtual-time-budget=%d %s '%s' > %s 2>>%s/chromium.log",
            dir, dir, budget_ms, screenshot ? shot : "--dump-dom", url,
            screenshot ? "/dev/null" : out, dir);
    if (rc != 0)
        return NULL;
    if (screenshot)
        return strdup("");
    FILE *f = fopen(out, "r");
    if (f == NULL)
        return NULL;
    char *buf = calloc(1, 4 << 20);
    size_t n = fread(buf, 1, (4 << 20) - 1, f);
    buf[n] = '\0';
    fclose(f);
    return buf;
}

static int count(const char *hay, const char *needle)
{
    int n = 0;
    for (const char *p = hay; (p = strstr(p, needle)) != NULL; p += strlen(needle))
        n++;
    return n;
}

/* The progress the job page shows, in percent; -1 if absent. */
static double progress_of(const char *dom)
{
    const char *p = strstr(dom, "id=\"stat-progress\"");
    if (p == NULL || (p = strchr(p, '>')) == NULL)
        return -1;
    double v;
    return sscanf(p + 1, "%lf %%", &v) == 1 ? v : -1;
}

static double lit_of(const char *dom)
{
    const char *p = strstr(dom, "data-lit=\"");
    double v;
    return p && sscanf(p + 10, "%lf", &v) == 1 ? v : -1;
}

static void test_dashboard_shows_a_rendering_job(void **state)
{
    (void)state;
    char url[256];
    snprintf(url, sizeof(url), "http://127.0.0.1:%d/?poll#/", http_port);
    char *dom = chromium(url, 3000, NULL);
    assert_non_null(dom);
    assert_true(count(dom, "class=\"job-row\"") == 1);
    assert_non_null(strstr(dom, job));
    free(dom);

    snprintf(url, sizeof(url), "http://127.0.0.1:%d/?poll#/job/%s", http_port, job);
    char *first = chromium(url, 4000, NULL);
    assert_non_null(first);
    double p1 = progress_of(first);
    sleep(2);
    char *second = chromium(url, 4000, NULL);
    assert_non_null(second);
    double p2 = progress_of(second);
    print_message("progress %.1f %% then %.1f %%; image lit %.3f\n", p1, p2, lit_of(second));
    assert_true(p1 >= 0);
    assert_true(p2 > p1);
    /* The image decoded in the page and holds a lit scene. */
    assert_true(lit_of(second) > 0.2);

    /* One row per group, as many as the API's job has. */
    char path[128];
    snprintf(path, sizeof(path), "/api/v1/jobs/%s", job);
    struct httptest_response r;
    assert_int_equal(httptest_request(http_port, "GET", path, NULL, &r), 0);
    json_t *j = json_loads(r.body, 0, NULL);
    assert_non_null(j);
    int groups = (int)json_array_size(json_object_get(j, "groups"));
    json_decref(j);
    httptest_free(&r);
    print_message("%d group rows for %d groups\n", count(second, "class=\"group-row\""), groups);
    assert_true(groups >= 8);
    assert_int_equal(count(second, "class=\"group-row\""), groups);
    free(first);
    free(second);

    const char *shot = getenv("MF_SCREENSHOT");
    if (shot) {
        char *s = chromium(url, 4000, shot);
        assert_non_null(s);
        free(s);
        FILE *f = fopen(shot, "rb");
        assert_non_null(f);
        unsigned char sig[8];
        assert_int_equal(fread(sig, 1, 8, f), 8);
        fclose(f);
        assert_memory_equal(sig, "\x89PNG\r\n\x1a\n", 8);
        print_message("screenshot: %s\n", shot);
    }
}

static int start(void **state)
{
    (void)state;
    char data[300], port_file[300], hport[300], log[300];
    snprintf(data, sizeof(data), "%s/data", dir);
    snprintf(port_file, sizeof(port_file), "%s/port", dir);
    snprintf(hport, sizeof(hport), "%s/http.port", dir);
    snprintf(log, sizeof(log), "%s/coordinator.log", dir);
    char *argv[] = {getenv("MF_COORD_BIN"),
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
                    "--pool-threads",
                    "1",
                    NULL};
    coord = farmtest_spawn(argv, log);
    int port = farmtest_port(port_file);
    http_port = farmtest_port(hport);
    assert_true(port > 0 && http_port > 0);
    snprintf(addr, sizeof(addr), "127.0.0.1:%d", port);
    char wlog[300], cache[300];
    snprintf(wlog, sizeof(wlog), "%s/w1.log", dir);
    snprintf(cache, sizeof(cache), "%s/cache-w1", dir);
    char *wargv[] = {
        getenv("MF_WORKER_BIN"), "--coordinator", addr, "--threads", "1", "--name", "w1",
        "--cache-dir",           cache,           NULL};
    worker = farmtest_spawn(wargv, wlog);
    char idfile[300];
    snprintf(idfile, sizeof(idfile), "%s/job.txt", dir);
    assert_int_equal(run("timeout 60 %s --coordinator %s submit %s/scenes/cornell-box.json "
                         "--resolution 64x64 --time 300 --seed 11 > %s 2>>%s/cli.log",
                         getenv("MF_CLI"), addr, MF_SOURCE_DIR, idfile, dir),
                     0);
    FILE *f = fopen(idfile, "r");
    assert_non_null(f);
    assert_int_equal(fscanf(f, "%63s", job), 1);
    fclose(f);
    /* Until the job renders (its first statistics, ~1 s after its pool). */
    char path[128];
    snprintf(path, sizeof(path), "/api/v1/jobs/%s", job);
    for (int i = 0; i < 300; i++) {
        struct httptest_response r;
        assert_int_equal(httptest_request(http_port, "GET", path, NULL, &r), 0);
        json_t *j = r.status == 200 ? json_loads(r.body, 0, NULL) : NULL;
        int ready = j && json_array_size(json_object_get(j, "trace")) >= 2;
        json_decref(j);
        httptest_free(&r);
        if (ready)
            return 0;
        usleep(100000);
    }
    fail_msg("job %s never rendered", job);
    return -1;
}

static int stop(void **state)
{
    (void)state;
    if (worker > 0) {
        kill(worker, SIGTERM);
        waitpid(worker, NULL, 0);
    }
    if (coord > 0) {
        kill(coord, SIGTERM);
        waitpid(coord, NULL, 0);
    }
    if (getenv("MF_KEEP") == NULL)
        run("rm -rf %s", dir);
    return 0;
}

int main(void)
{
    snprintf(dir, sizeof(dir), "/tmp/mf-dash-XXXXXX");
    if (mkdtemp(dir) == NULL)
        return 1;
    /* Chromium must start and render a page at all, or the test skips. */
    if (run("cd %s && timeout 60 chromium --headless --disable-gpu --no-sandbox "
            "--user-data-dir=%s/chrome --dump-dom 'data:text/html,<p>ok</p>' 2>/dev/null | grep -q "
            "ok",
            dir, dir) != 0) {
        printf("test_dashboard: skipped: headless chromium cannot start here (is the chromium "
               "package installed? scripts/setup.sh installs it)\n");
        run("rm -rf %s", dir);
        return 77;
    }
    const struct CMUnitTest tests[] = {cmocka_unit_test(test_dashboard_shows_a_rendering_job)};
    return cmocka_run_group_tests_name("dashboard", tests, start, stop);
}
