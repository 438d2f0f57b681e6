/* The metrofarm command as a user runs it: exit codes, messages, outputs. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cmocka.h>

#include "image/exr.h"
#include "tstat.h"

static char tmpdir[256];

/* Runs the CLI with args through the shell; returns its exit status and
 * what it printed (both streams) in out. */
static int run(const char *args, char *out, size_t n)
{
    const char *cli = getenv("MF_CLI");
    assert_non_null(cli);
    char cmd[2048];
    snprintf(cmd, sizeof(cmd), "%s %s 2>&1", cli, args);
    FILE *p = popen(cmd, "r");
    assert_non_null(p);
    size_t len = fread(out, 1, n - 1, p);
    out[len] = '\0';
    int st = pclose(p);
    return WIFEXITED(st) ? WEXITSTATUS(st) : -1;
}

static int setup(void **state)
{
    (void)state;
    snprintf(tmpdir, sizeof(tmpdir), "%s/mf-cli-%d", P_tmpdir, (int)getpid());
    char cmd[512];
    snprintf(cmd, sizeof(cmd), "mkdir -p %s", tmpdir);
    return system(cmd);
}

static int teardown(void **state)
{
    (void)state;
    char cmd[512];
    snprintf(cmd, sizeof(cmd), "rm -rf %s", tmpdir);
    return system(cmd);
}

static void test_cli_renders_demo_scene(void **state)
{
    (void)state;
    char out[8192], args[1024];
    for (int a = 0; a < 2; a++) {
        snprintf(args, sizeof(args),
                 "render %s/scenes/cornell-box.json --algo %s --spp 1 --threads 2 "
                 "--resolution 32x24 -o %s/out.exr",
                 MF_SOURCE_DIR, a ? "bdpt" : "pt", tmpdir);
        assert_int_equal(run(args, out, sizeof(out)), 0);
        printf("%s", out);
        assert_non_null(strstr(out, "samples/s"));
        assert_non_null(strstr(out, "rays/s"));
        assert_non_null(strstr(out, "non-finite samples dropped: 0"));
        char path[512], msg[512];
        snprintf(path, sizeof(path), "%s/out.exr", tmpdir);
        int w, h;
        float *rgb;
        assert_int_equal(mf_exr_read(path, "", &w, &h, &rgb, msg, sizeof(msg)), 0);
        assert_int_equal(w, 32);
        assert_int_equal(h, 24);
        free(rgb);
        snprintf(path, sizeof(path), "%s/out.png", tmpdir);
        assert_int_equal(access(path, R_OK), 0);
    }
}

static void test_cli_bad_flags_exit_2(void **state)
{
    (void)state;
    char out[8192];
    assert_int_equal(run("render scene.json --algo mlt", out, sizeof(out)), 2);
    assert_non_null(strstr(out, "--algo"));
    assert_int_equal(run("render scene.json --spp -4", out, sizeof(out)), 2);
    assert_non_null(strstr(out, "--spp"));
    assert_int_equal(run("render scene.json --resolution 12", out, sizeof(out)), 2);
    assert_non_null(strstr(out, "--resolution"));
    assert_int_equal(run("render scene.json --step-scale 0.001", out, sizeof(out)), 2);
    assert_non_null(strstr(out, "--step-scale: expected a number from 1/64 to 32"));
    assert_int_equal(run("submit scene.json --time 1 --step-scale 33", out, sizeof(out)), 2);
    assert_non_null(strstr(out, "--step-scale 33: expected a number from 1/64 to 32"));
    assert_int_equal(run("render", out, sizeof(out)), 2);
    assert_int_equal(run("frobnicate", out, sizeof(out)), 2);
    assert_int_equal(run("render --help", out, sizeof(out)), 0);
    assert_non_null(strstr(out, "--algo"));
    /* --version names the protocol; global flags may precede the command
     * (here they reach it: a refused connection, not an unknown command). */
    assert_int_equal(run("--version", out, sizeof(out)), 0);
    assert_non_null(strstr(out, "protocol 1."));
    assert_int_not_equal(run("--coordinator 127.0.0.1:1 status", out, sizeof(out)), 2);
    assert_null(strstr(out, "unknown command"));
    assert_non_null(strstr(out, "127.0.0.1:1"));
}

static void test_cli_bad_scene_exit_3(void **state)
{
    (void)state;
    char out[8192], args[1024], path[512];
    snprintf(path, sizeof(path), "%s/broken.json", tmpdir);
    FILE *f = fopen(path, "w");
    fputs("{\"camera\": {\"position\": [0, 0, 0],\n", f);
    fclose(f);
    snprintf(args, sizeof(args), "render %s -o %s/x.exr", path, tmpdir);
    assert_int_equal(run(args, out, sizeof(out)), 3);
    assert_non_null(strstr(out, "broken.json:2:"));
}

static char *slurp(const char *path)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return NULL;
    static char buf[1 << 20];
    size_t n = fread(buf, 1, sizeof(buf) - 1, f);
    buf[n] = '\0';
    fclose(f);
    return buf;
}

static void test_cli_mcmc_writes_image_error_layer_and_report(void **state)
{
    (void)state;
    char out[8192], args[1024], path[512], msg[512];
    for (int a = 0; a < 2; a++) {
        snprintf(args, sizeof(args),
                 "render %s/scenes/cornell-box.json --algo %s --resolution 32x32 "
                 "--mutations-per-pixel 8 --chains 32 --groups 8 -o %s/m.exr",
                 MF_SOURCE_DIR, a ? "mmlt" : "pssmlt", tmpdir);
        assert_int_equal(run(args, out, sizeof(out)), 0);
        printf("%s", out);
        assert_non_null(strstr(out, "b* ="));
        assert_non_null(strstr(out, "mutations/s"));
        assert_non_null(strstr(out, "R-hat"));
        snprintf(path, sizeof(path), "%s/m.exr", tmpdir);
        int w, h;
        float *rgb;
        assert_int_equal(mf_exr_read(path, "stderr", &w, &h, &rgb, msg, sizeof(msg)), 0);
        assert_int_equal(w, 32);
        free(rgb);
        snprintf(path, sizeof(path), "%s/m.json", tmpdir);
        const char *json = slurp(path);
        assert_non_null(json);
        const char *keys[] = {"\"pool\"",
                              "\"b_se\"",
                              "\"weight_ess\"",
                              "\"acceptance\"",
                              "\"convergence\"",
                              "\"trace\"",
                              "\"replay_mismatches\"",
                              "\"separate_pass\"",
                              "\"mutations_per_second\""};
        for (size_t k = 0; k < sizeof(keys) / sizeof(keys[0]); k++)
            if (strstr(json, keys[k]) == NULL)
                fail_msg("report lacks %s", keys[k]);
    }
}

/* compare: an image against itself is exact; against a scaled copy the
 * relMSE is the closed form; masking leaves the bright pixels out. */
static void test_cli_compare(void **state)
{
    (void)state;
    enum { W = 16, H = 8 };
    float a[W * H * 3], b[W * H * 3];
    for (int i = 0; i < W * H * 3; i++) {
        a[i] = 0.5f;
        b[i] = 0.55f; /* 10 % brighter */
    }
    for (int k = 0; k < 3; k++)
        a[3 * (4 * W + 8) + k] = b[3 * (4 * W + 8) + k] = 100.0f; /* one bright pixel */
    char pa[600], pb[600], args[1400], out[4096];
    snprintf(pa, sizeof(pa), "%s/cmp_a.exr", tmpdir);
    snprintf(pb, sizeof(pb), "%s/cmp_b.exr", tmpdir);
    struct mf_exr_layer la = {"", a}, lb = {"", b};
    assert_int_equal(mf_exr_write(pa, W, H, &la, 1), 0);
    assert_int_equal(mf_exr_write(pb, W, H, &lb, 1), 0);
    snprintf(args, sizeof(args), "compare %s %s", pa, pa);
    assert_int_equal(run(args, out, sizeof(out)), 0);
    assert_non_null(strstr(out, "\"relmse\": 0,"));
    snprintf(args, sizeof(args), "compare %s %s --mask-above 10 --ring 1", pb, pa);
    assert_int_equal(run(args, out, sizeof(out)), 0);
    double rel = -1;
    const char *p = strstr(out, "\"relmse\": ");
    assert_non_null(p);
    rel = atof(p + 10);
    /* Every kept pixel: (0.05)^2 / (0.5^2 + 0.01). */
    double want = 0.05 * 0.05 / (0.25 + 0.01);
    assert_true(fabs(rel - want) < 1e-3 * want);
    assert_non_null(strstr(out, "\"pixels_used\": 119")); /* 128 - 3x3 ring */
}

/* compare reads another renderer's PFM (rows bottom to top) and box-filters
 * a reference twice the image's size down to it; relmse_rgb is the
 * per-channel closed form. */
static void test_cli_compare_pfm_and_a_larger_reference(void **state)
{
    (void)state;
    enum { W = 4, H = 2 };
    /* The reference, 8x4: each 2x2 block holds two values in turn in red,
     * averaging 0.55 in the image's top row and 0.5 in its bottom row;
     * green and blue are 0.5 throughout. */
    float ref[2 * W * 2 * H * 3];
    for (int y = 0; y < 2 * H; y++)
        for (int x = 0; x < 2 * W; x++) {
            float *p = ref + 3 * (y * 2 * W + x);
            p[0] = (x + y) % 2 ? 0.6f : 0.4f;
            if (y < 2)
                p[0] += 0.05f;
            p[1] = p[2] = 0.5f;
        }
    char pr[600], pi[600], args[1400], out[4096];
    snprintf(pr, sizeof(pr), "%s/cmp_ref.exr", tmpdir);
    snprintf(pi, sizeof(pi), "%s/cmp_img.pfm", tmpdir);
    struct mf_exr_layer lr = {"", ref};
    assert_int_equal(mf_exr_write(pr, 2 * W, 2 * H, &lr, 1), 0);
    /* The image: red 0.55 in the top row, 0.6 in the bottom row; green and
     * blue 0.5. PFM stores the bottom row first; a negative scale means
     * little-endian. Read upside down, both rows would differ. */
    FILE *f = fopen(pi, "wb");
    assert_non_null(f);
    fprintf(f, "PF\n%d %d\n-1.0\n", W, H);
    for (int y = H - 1; y >= 0; y--)
        for (int x = 0; x < W; x++) {
            float px[3] = {y == 0 ? 0.55f : 0.6f, 0.5f, 0.5f};
            assert_int_equal(fwrite(px, sizeof(float), 3, f), 3);
        }
    fclose(f);
    snprintf(args, sizeof(args), "compare %s %s", pi, pr);
    assert_int_equal(run(args, out, sizeof(out)), 0);
    assert_non_null(strstr(out, "\"reference_box\": 2"));
    const char *p = strstr(out, "\"relmse_rgb\": ");
    assert_non_null(p);
    /* The bottom row's pixels, half of them, differ by 0.1 in one channel
     * of three. */
    double want = 0.5 * (0.1 * 0.1 / (0.25 + 0.01)) / 3.0;
    double got = atof(p + 14);
    if (fabs(got - want) > 1e-4 * want)
        fail_msg("relmse_rgb %.9g, expected %.9g", got, want);
    /* A reference smaller than the image is refused, naming both sizes. */
    snprintf(args, sizeof(args), "compare %s %s", pr, pi);
    assert_int_equal(run(args, out, sizeof(out)), 2);
    assert_non_null(strstr(out, "is 8x4"));
}

static void test_cli_mcmc_black_scene_exit_4(void **state)
{
    (void)state;
    char out[8192], args[1024], path[512];
    snprintf(path, sizeof(path), "%s/black.json", tmpdir);
    FILE *f = fopen(path, "w");
    fputs("{\"camera\": {\"position\": [0, 0, -3], \"look_at\": [0, 0, 0], \"fov\": 40,"
          " \"resolution\": [8, 8]}, \"materials\": {\"w\": {\"type\": \"diffuse\"}},"
          " \"shapes\": [{\"type\": \"quad\", \"material\": \"w\", \"vertices\":"
          " [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]}]}",
          f);
    fclose(f);
    snprintf(args, sizeof(args), "render %s --algo pssmlt -o %s/black.exr", path, tmpdir);
    assert_int_equal(run(args, out, sizeof(out)), 4);
    assert_non_null(strstr(out, "no light reaches the camera"));
    snprintf(path, sizeof(path), "%s/black.exr", tmpdir);
    assert_int_equal(access(path, R_OK), 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_cli_mcmc_writes_image_error_layer_and_report),
        cmocka_unit_test(test_cli_mcmc_black_scene_exit_4),
        cmocka_unit_test(test_cli_compare),
        cmocka_unit_test(test_cli_compare_pfm_and_a_larger_reference),
        cmocka_unit_test(test_cli_renders_demo_scene),
        cmocka_unit_test(test_cli_bad_flags_exit_2),
        cmocka_unit_test(test_cli_bad_scene_exit_3),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
