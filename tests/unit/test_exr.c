/* EXR output and input through OpenEXR's C API. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "base/error.h"
#include "base/rng.h"
#include "image/exr.h"
#include "tstat.h"

static void temp_path(char *out, size_t n, const char *name)
{
    snprintf(out, n, "%s/mf-test-%d-%s", P_tmpdir, (int)getpid(), name);
}

static void test_exr_round_trip_is_exact(void **state)
{
    (void)state;
    /* Odd sizes cross chunk boundaries; values span the float range. */
    const int w = 37, h = 53;
    size_t n = (size_t)w * h * 3;
    float *img = malloc(n * sizeof(float)), *err_layer = malloc(n * sizeof(float));
    struct mf_rng r;
    mf_rng_seed(&r, 1, 2);
    for (size_t i = 0; i < n; i++) {
        img[i] = ldexpf(mf_rng_next_float(&r), (int)(mf_rng_next_u32(&r) % 60) - 30);
        err_layer[i] = -mf_rng_next_float(&r);
    }
    img[0] = 0.0f;
    img[1] = 3.4e38f;
    img[2] = 1e-40f; /* subnormal */
    char path[512];
    temp_path(path, sizeof(path), "rt.exr");
    struct mf_exr_layer layers[2] = {{"", img}, {"stderr", err_layer}};
    assert_int_equal(mf_exr_write(path, w, h, layers, 2), 0);
    int rw, rh;
    float *back;
    char msg[512];
    assert_int_equal(mf_exr_read(path, "", &rw, &rh, &back, msg, sizeof(msg)), 0);
    assert_int_equal(rw, w);
    assert_int_equal(rh, h);
    assert_memory_equal(back, img, n * sizeof(float));
    free(back);
    assert_int_equal(mf_exr_read(path, "stderr", &rw, &rh, &back, msg, sizeof(msg)), 0);
    assert_memory_equal(back, err_layer, n * sizeof(float));
    free(back);
    /* A layer that is not there is named in the error. */
    assert_int_not_equal(mf_exr_read(path, "albedo", &rw, &rh, &back, msg, sizeof(msg)), 0);
    assert_non_null(strstr(msg, "albedo"));
    remove(path);
    free(img);
    free(err_layer);
}

/* One 16-line ZIP chunk of noise whose compressibility is walked byte by
 * byte (the low byte of the first k floats zeroed), so that for some k the
 * zlib output is exactly as long as the raw data: OpenEXR 3.1 then stores
 * the zlib bytes and its own reader takes them for raw pixels (without
 * the work-around in exr.c, 52 of these 3072 images read back wrong).
 * Every k must read back exactly. */
static void test_exr_round_trip_when_zip_does_not_shrink(void **state)
{
    (void)state;
    enum { W = 64, H = 16, N = W * H * 3 };
    float *img = malloc(N * sizeof(float));
    assert_non_null(img);
    char path[512], msg[512];
    temp_path(path, sizeof(path), "zip.exr");
    int bad = 0;
    for (int k = 0; k < 3072; k++) {
        uint64_t x = 88172645463325252ull;
        for (int i = 0; i < N; i++) {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            uint32_t bits = (uint32_t)(x >> 32) & 0x3fffffffu; /* finite, positive */
            if (i < k)
                bits &= 0xffffff00u;
            memcpy(&img[i], &bits, sizeof(bits));
        }
        struct mf_exr_layer layer = {"", img};
        assert_int_equal(mf_exr_write(path, W, H, &layer, 1), 0);
        int rw, rh;
        float *back;
        assert_int_equal(mf_exr_read(path, "", &rw, &rh, &back, msg, sizeof(msg)), 0);
        bad += memcmp(back, img, N * sizeof(float)) != 0;
        free(back);
    }
    printf("%d of %d chunks did not read back\n", bad, N);
    assert_int_equal(bad, 0);
    remove(path);
    free(img);
}

static void test_exr_bad_file_is_an_error(void **state)
{
    (void)state;
    char path[512], msg[512];
    temp_path(path, sizeof(path), "bad.exr");
    FILE *f = fopen(path, "wb");
    fputs("this is not an image", f);
    fclose(f);
    int w, h;
    float *rgb = NULL;
    assert_int_equal(mf_exr_read(path, "", &w, &h, &rgb, msg, sizeof(msg)), MF_EEXR);
    assert_non_null(strstr(msg, path));
    assert_null(rgb);
    remove(path);
    assert_int_equal(mf_exr_read("/nonexistent/x.exr", "", &w, &h, &rgb, msg, sizeof(msg)),
                     MF_EEXR);
    /* Writing into a missing folder fails cleanly. */
    float px[3] = {1, 2, 3};
    struct mf_exr_layer l = {"", px};
    assert_true(mf_exr_write("/nonexistent/dir/x.exr", 1, 1, &l, 1) < 0);
}

/* The published reference renders (half floats) read as float. */
/* Found by fuzzing: a header claiming 50331712 x 3 pixels (under 2^28) made
 * the reader allocate gigabytes before reading a chunk. */
static void test_exr_refuses_too_wide_before_allocating(void **state)
{
    (void)state;
    float rgb[2 * 3 * 3] = {0};
    char path[512];
    temp_path(path, sizeof(path), "wide.exr");
    struct mf_exr_layer layer = {"", rgb};
    assert_int_equal(mf_exr_write(path, 2, 3, &layer, 1), 0);
    unsigned char b[4096];
    FILE *f = fopen(path, "rb");
    assert_non_null(f);
    size_t n = fread(b, 1, sizeof(b), f);
    fclose(f);
    /* dataWindow, box2i, its size (16), then xmin, ymin, xmax, ymax. */
    static const char key[] = "dataWindow\0box2i";
    size_t at = 0;
    while (at + sizeof(key) <= n && memcmp(b + at, key, sizeof(key)) != 0)
        at++;
    assert_true(at + sizeof(key) + 16 <= n);
    at += sizeof(key) + 4 + 8;
    const uint32_t xmax = 50331711;
    memcpy(b + at, &xmax, 4); /* little-endian, as the file is */
    f = fopen(path, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(b, 1, n, f), n);
    fclose(f);
    int w, h;
    float *back = NULL;
    char msg[512];
    assert_int_equal(mf_exr_read(path, "", &w, &h, &back, msg, sizeof(msg)), MF_ETOOBIG);
    assert_null(back);
    assert_non_null(strstr(msg, "too large"));
    remove(path);
}

static void test_exr_reads_reference_render(void **state)
{
    (void)state;
    const char *ref = MF_SHARED_SCENES_DIR "/cornell-box/TungstenRender.exr";
    if (access(ref, R_OK) != 0) {
        printf("skipped: %s not present (the shared scenes are optional)\n", ref);
        skip();
    }
    int w, h;
    float *rgb;
    char msg[512];
    assert_int_equal(mf_exr_read(ref, "", &w, &h, &rgb, msg, sizeof(msg)), 0);
    assert_int_equal(w, 1024);
    assert_int_equal(h, 1024);
    double sum = 0.0;
    for (size_t i = 0; i < (size_t)w * h * 3; i++) {
        assert_true(isfinite(rgb[i]) && rgb[i] >= 0.0f);
        sum += (double)rgb[i];
    }
    printf("reference mean %.4f\n", sum / ((double)w * h * 3));
    assert_true(sum > 0.0);
    free(rgb);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_exr_round_trip_is_exact),
        cmocka_unit_test(test_exr_round_trip_when_zip_does_not_shrink),
        cmocka_unit_test(test_exr_bad_file_is_an_error),
        cmocka_unit_test(test_exr_refuses_too_wide_before_allocating),
        cmocka_unit_test(test_exr_reads_reference_render),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
