#include "farmtest.h"

#include <dirent.h>
#include <math.h>
#include <setjmp.h>
#include <signal.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmocka.h>

#include "tstat.h"

int farmtest_log_count(const char *path, const char *needle)
{
    FILE *f = fopen(path, "r");
    if (f == NULL)
        return 0;
    char line[2048];
    int n = 0;
    while (fgets(line, sizeof(line), f))
        n += strstr(line, needle) != NULL;
    fclose(f);
    return n;
}

void farmtest_token(const char *path, const char *token)
{
    FILE *f = fopen(path, "w");
    assert_non_null(f);
    fprintf(f, "%s\n", token);
    fclose(f);
    chmod(path, 0600);
}

void farmtest_reference(int res, int spp, double *mean, double *se)
{
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    tstat_load_demo(&scene, &bvh, res);
    struct mf_runner_options ro;
    mf_runner_options_init(&ro);
    ro.algo = MF_ALGO_PT;
    ro.spp = spp;
    ro.seed = 77;
    struct tstat_tiles t;
    assert_int_equal(tstat_render(scene, bvh, &ro, 8, 16, &t), 0);
    *mean = t.image_mean;
    *se = t.image_se;
    tstat_tiles_close(&t);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
}

json_t *farmtest_report(const char *path)
{
    json_error_t e;
    json_t *r = json_load_file(path, 0, &e);
    if (r == NULL)
        fail_msg("cannot read %s: %s", path, e.text);
    return r;
}

double farmtest_number(json_t *r, const char *obj, const char *key)
{
    json_t *o = obj ? json_object_get(r, obj) : r;
    json_t *v = json_object_get(o, key);
    if (!json_is_number(v))
        fail_msg("report has no %s.%s", obj ? obj : "", key);
    return json_number_value(v);
}

void farmtest_check_mean(json_t *r, const char *what, double ref_mean, double ref_se)
{
    double m = farmtest_number(r, "image", "mean_luminance");
    double se = farmtest_number(r, "image", "mean_luminance_se");
    double z = (m - ref_mean) / sqrt(se * se + ref_se * ref_se);
    print_message("%s: farm mean %.6g +- %.3g, reference %.6g +- %.3g, z = %.2f\n", what, m, se,
                  ref_mean, ref_se, z);
    assert_true(se > 0 && se < 0.05 * ref_mean);
    assert_true(fabs(z) < 4.5);
}

int farmtest_wait_workers(const char *list_cmd, const char *out, const char *const *names, int n)
{
    int seen = 0;
    for (int i = 0; i < 100 && seen < n; i++) {
        char cmd[4096];
        snprintf(cmd, sizeof(cmd), "%s > %s 2>/dev/null", list_cmd, out);
        if (system(cmd) != 0)
            fprintf(stderr, "farmtest: '%s' failed\n", list_cmd);
        FILE *f = fopen(out, "r");
        char line[512];
        seen = 0;
        while (f && fgets(line, sizeof(line), f))
            for (int k = 0; k < n; k++) {
                size_t len = strlen(names[k]);
                seen += strncmp(line, names[k], len) == 0 && line[len] == ' ';
            }
        if (f)
            fclose(f);
        if (seen < n)
            usleep(100 * 1000);
    }
    return seen;
}

void farmtest_farm_start(struct farmtest_farm *f, const char *tmpl, const char *const *extra)
{
    memset(f, 0, sizeof(*f));
    snprintf(f->dir, sizeof(f->dir), "%s", tmpl);
    assert_non_null(mkdtemp(f->dir));
    snprintf(f->client_tok, sizeof(f->client_tok), "%s/client.token", f->dir);
    snprintf(f->worker_tok, sizeof(f->worker_tok), "%s/worker.token", f->dir);
    farmtest_token(f->client_tok, "client-secret");
    farmtest_token(f->worker_tok, "worker-secret");
    char data[300], port_file[300], log[300];
    snprintf(data, sizeof(data), "%s/data", f->dir);
    snprintf(port_file, sizeof(port_file), "%s/port", f->dir);
    snprintf(log, sizeof(log), "%s/coordinator.log", f->dir);
    char *argv[48] = {
        getenv("MF_COORD_BIN"), "--listen", "127.0.0.1:0",  "--data-dir",  data,
        "--port-file",          port_file,  "--token-file", f->client_tok, "--worker-token-file",
        f->worker_tok};
    int n = 11;
    for (int i = 0; extra && extra[i] && n < 47; i++)
        argv[n++] = (char *)extra[i];
    argv[n] = NULL;
    f->coordinator = farmtest_spawn(argv, log);
    int port = farmtest_port(port_file);
    assert_true(port > 0);
    snprintf(f->addr, sizeof(f->addr), "127.0.0.1:%d", port);
}

pid_t farmtest_farm_worker(const struct farmtest_farm *f, const char *name, const char *threads,
                           const char *delta_seconds)
{
    char log[300], cache[300];
    snprintf(log, sizeof(log), "%s/%s.log", f->dir, name);
    snprintf(cache, sizeof(cache), "%s/cache-%s", f->dir, name);
    char *argv[] = {getenv("MF_WORKER_BIN"),
                    "--coordinator",
                    (char *)f->addr,
                    "--threads",
                    (char *)threads,
                    "--token-file",
                    (char *)f->worker_tok,
                    "--name",
                    (char *)name,
                    "--cache-dir",
                    cache,
                    "--delta-seconds",
                    (char *)delta_seconds,
                    NULL};
    return farmtest_spawn(argv, log);
}

void farmtest_farm_stop(struct farmtest_farm *f)
{
    if (f->coordinator > 0) {
        kill(f->coordinator, SIGTERM);
        waitpid(f->coordinator, NULL, 0);
        f->coordinator = 0;
    }
    if (getenv("MF_KEEP") == NULL) {
        char cmd[400];
        snprintf(cmd, sizeof(cmd), "rm -rf %s", f->dir);
        assert_int_equal(system(cmd), 0);
    } else {
        print_message("kept %s\n", f->dir);
    }
}

uint64_t farmtest_scan(const char *folder, const char *hex, int *has, int *odd)
{
    DIR *d = opendir(folder);
    assert_non_null(d);
    uint64_t total = 0;
    *has = *odd = 0;
    struct dirent *de;
    while ((de = readdir(d)) != NULL) {
        char path[800];
        struct stat st;
        if (strcmp(de->d_name, ".") == 0 || strcmp(de->d_name, "..") == 0)
            continue;
        *odd += strlen(de->d_name) != 64;
        snprintf(path, sizeof(path), "%s/%s", folder, de->d_name);
        if (de->d_name[0] == '.' || stat(path, &st) != 0)
            continue; /* a temporary part's bytes are not the blobs' */
        total += (uint64_t)st.st_size;
        *has |= hex && strcmp(de->d_name, hex) == 0;
    }
    closedir(d);
    return total;
}
