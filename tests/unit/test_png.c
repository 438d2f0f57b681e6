/* The PNG preview's tone map and file output. */
#include <math.h>
#include <png.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "image/png.h"

static void test_png_tonemap_is_srgb_clamped(void **state)
{
    (void)state;
    assert_int_equal(mf_png_tonemap(0.0f), 0);
    assert_int_equal(mf_png_tonemap(-1.0f), 0);
    assert_int_equal(mf_png_tonemap(NAN), 0);
    assert_int_equal(mf_png_tonemap(1.0f), 255);
    assert_int_equal(mf_png_tonemap(100.0f), 255);
    assert_int_equal(mf_png_tonemap(INFINITY), 255);
    /* sRGB: linear 0.5 encodes to 0.735, i.e. 188. */
    assert_int_equal(mf_png_tonemap(0.5f), 188);
    /* The linear toe: 12.92 * 0.0015654 * 255 = 5.16. */
    assert_int_equal(mf_png_tonemap(0.0031308f * 0.5f), 5);
}

static void test_png_writes_readable_file(void **state)
{
    (void)state;
    float rgb[2 * 3 * 3];
    for (int i = 0; i < 18; i++)
        rgb[i] = (float)i / 17.0f;
    char path[256];
    snprintf(path, sizeof(path), "%s/mf-test-%d.png", P_tmpdir, (int)getpid());
    assert_int_equal(mf_png_write_preview(path, 3, 2, rgb, 1.0f), 0);
    png_image img;
    memset(&img, 0, sizeof(img));
    img.version = PNG_IMAGE_VERSION;
    assert_true(png_image_begin_read_from_file(&img, path));
    assert_int_equal(img.width, 3);
    assert_int_equal(img.height, 2);
    img.format = PNG_FORMAT_RGB;
    unsigned char px[18];
    assert_true(png_image_finish_read(&img, NULL, px, 0, NULL));
    /* Exposure +1 doubles before the curve. */
    assert_int_equal(px[5], mf_png_tonemap(2.0f * 5.0f / 17.0f));
    remove(path);
    assert_true(mf_png_write_preview("/nonexistent/dir/x.png", 3, 2, rgb, 0.0f) < 0);
}

/* The in-memory PNG decodes to the same pixels as the file. */
static void test_png_encodes_in_memory(void **state)
{
    (void)state;
    float rgb[2 * 3 * 3];
    for (int i = 0; i < 18; i++)
        rgb[i] = (float)(17 - i) / 17.0f;
    void *buf = NULL;
    size_t len = 0;
    assert_int_equal(mf_png_encode_preview(3, 2, rgb, 0.0f, &buf, &len), 0);
    assert_true(len > 8);
    assert_memory_equal(buf, "\x89PNG\r\n\x1a\n", 8);
    png_image img;
    memset(&img, 0, sizeof(img));
    img.version = PNG_IMAGE_VERSION;
    assert_true(png_image_begin_read_from_memory(&img, buf, len));
    assert_int_equal(img.width, 3);
    assert_int_equal(img.height, 2);
    img.format = PNG_FORMAT_RGB;
    unsigned char px[18];
    assert_true(png_image_finish_read(&img, NULL, px, 0, NULL));
    for (int i = 0; i < 18; i++)
        assert_int_equal(px[i], mf_png_tonemap(rgb[i]));
    free(buf);
    assert_true(mf_png_encode_preview(0, 2, rgb, 0.0f, &buf, &len) < 0);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_png_tonemap_is_srgb_clamped),
        cmocka_unit_test(test_png_writes_readable_file),
        cmocka_unit_test(test_png_encodes_in_memory),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
