/* Texture images: TGA, PNG, PFM and EXR decoded to linear floats, and
 * hostile or truncated files refused. */
#include <math.h>
#include <png.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "base/error.h"
#include "image/exr.h"
#include "image/png.h"
#include "image/teximage.h"

#define SRGB_128 0.2158605f

struct bytes {
    uint8_t b[4096];
    size_t n;
};

static void put(struct bytes *f, const void *p, size_t n)
{
    assert_true(f->n + n <= sizeof(f->b));
    memcpy(f->b + f->n, p, n);
    f->n += n;
}

static void put_u8(struct bytes *f, int v)
{
    uint8_t c = (uint8_t)v;
    put(f, &c, 1);
}

static void temp_path(char *out, size_t n, const char *name)
{
    snprintf(out, n, "%s/mf-test-%d-%s", P_tmpdir, (int)getpid(), name);
}

static void write_file(const char *path, const void *b, size_t n)
{
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(b, 1, n, f), n);
    assert_int_equal(fclose(f), 0);
}

static void read_whole(const char *path, struct bytes *f)
{
    FILE *fp = fopen(path, "rb");
    assert_non_null(fp);
    f->n = fread(f->b, 1, sizeof(f->b), fp);
    assert_true(feof(fp));
    fclose(fp);
}

static float srgb(int v)
{
    double c = v / 255.0;
    return (float)(c <= 0.04045 ? c / 12.92 : pow((c + 0.055) / 1.055, 2.4));
}

static void decode_ok(const struct bytes *f, enum mf_teximage_encoding enc, float gamma,
                      struct mf_teximage *img)
{
    char err[256] = "";
    int rc = mf_teximage_decode(f->b, f->n, "test", enc, gamma, img, err, sizeof(err));
    if (rc != 0)
        fail_msg("decode failed: %s", err);
}

/* Every strict prefix of a valid file is refused, and leaves out zeroed. */
static void assert_prefixes_refused(const struct bytes *f)
{
    for (size_t n = 0; n < f->n; n++) {
        struct mf_teximage img = {1, 1, 1, NULL};
        char err[256];
        int rc =
            mf_teximage_decode(f->b, n, "cut.img", MF_TEXIMAGE_SRGB, 1.0f, &img, err, sizeof(err));
        if (rc >= 0)
            fail_msg("a prefix of %zu of %zu bytes decoded", n, f->n);
        assert_null(img.pixels);
        assert_int_equal(img.width, 0);
        assert_non_null(strstr(err, "cut.img"));
    }
}

static void tga_header(struct bytes *f, int type, int w, int h, int bpp, int top_down)
{
    uint8_t hd[18] = {0};
    hd[2] = (uint8_t)type;
    hd[12] = (uint8_t)(w & 255);
    hd[13] = (uint8_t)(w >> 8);
    hd[14] = (uint8_t)(h & 255);
    hd[15] = (uint8_t)(h >> 8);
    hd[16] = (uint8_t)bpp;
    hd[17] = (uint8_t)((top_down ? 0x20 : 0) | (bpp == 32 ? 8 : 0));
    f->n = 0;
    put(f, hd, sizeof(hd));
}

static void put_bgr(struct bytes *f, int r, int g, int b)
{
    put_u8(f, b);
    put_u8(f, g);
    put_u8(f, r);
}

/* A 2x2 true-colour TGA stored bottom row first (TGA's default origin). */
static void make_tga_raw(struct bytes *f)
{
    tga_header(f, 2, 2, 2, 24, 0);
    put_bgr(f, 10, 20, 30);  /* bottom left */
    put_bgr(f, 40, 50, 60);  /* bottom right */
    put_bgr(f, 128, 0, 255); /* top left */
    put_bgr(f, 1, 2, 3);     /* top right */
}

static void test_teximage_tga_uncompressed_srgb_and_orientation(void **state)
{
    (void)state;
    struct bytes f;
    make_tga_raw(&f);
    struct mf_teximage img;
    decode_ok(&f, MF_TEXIMAGE_SRGB, 1.0f, &img);
    assert_int_equal(img.width, 2);
    assert_int_equal(img.height, 2);
    assert_int_equal(img.channels, 3);
    assert_float_equal(img.pixels[0], SRGB_128, 1e-7);
    assert_float_equal(img.pixels[1], 0.0f, 0.0f);
    assert_float_equal(img.pixels[2], 1.0f, 0.0f);
    assert_float_equal(img.pixels[3], srgb(1), 0.0f);
    assert_float_equal(img.pixels[6], srgb(10), 0.0f); /* row 1 is the bottom */
    assert_float_equal(img.pixels[11], srgb(60), 0.0f);
    mf_teximage_close(&img);
    decode_ok(&f, MF_TEXIMAGE_LINEAR, 1.0f, &img);
    assert_float_equal(img.pixels[0], 128.0f / 255.0f, 0.0f);
    mf_teximage_close(&img);
    decode_ok(&f, MF_TEXIMAGE_GAMMA, 2.2f, &img);
    assert_float_equal(img.pixels[0], (float)pow(128.0 / 255.0, 2.2), 1e-7);
    mf_teximage_close(&img);
    mf_teximage_close(&img); /* a closed image is zeroed and closes again */
    assert_prefixes_refused(&f);
}

/* A 3x2 RGBA TGA, top row first, RLE: one run of 4 pixels across the row
 * boundary, then a raw packet of 2. */
static void make_tga_rle(struct bytes *f)
{
    tga_header(f, 10, 3, 2, 32, 1);
    put_u8(f, 0x80 | 3);
    put_bgr(f, 128, 64, 32);
    put_u8(f, 128); /* alpha */
    put_u8(f, 1);
    put_bgr(f, 255, 255, 255);
    put_u8(f, 255);
    put_bgr(f, 0, 0, 0);
    put_u8(f, 0);
}

static void test_teximage_tga_rle_alpha_is_linear(void **state)
{
    (void)state;
    struct bytes f;
    make_tga_rle(&f);
    struct mf_teximage img;
    decode_ok(&f, MF_TEXIMAGE_SRGB, 1.0f, &img);
    assert_int_equal(img.width, 3);
    assert_int_equal(img.height, 2);
    assert_int_equal(img.channels, 4);
    for (int i = 0; i < 4; i++) {
        assert_float_equal(img.pixels[4 * i + 0], SRGB_128, 1e-7);
        assert_float_equal(img.pixels[4 * i + 1], srgb(64), 0.0f);
        assert_float_equal(img.pixels[4 * i + 2], srgb(32), 0.0f);
        assert_float_equal(img.pixels[4 * i + 3], 128.0f / 255.0f, 0.0f);
    }
    assert_float_equal(img.pixels[16], 1.0f, 0.0f);
    assert_float_equal(img.pixels[19], 1.0f, 0.0f);
    assert_float_equal(img.pixels[23], 0.0f, 0.0f);
    mf_teximage_close(&img);
    assert_prefixes_refused(&f);
}

static void test_teximage_tga_grey_has_one_channel(void **state)
{
    (void)state;
    struct bytes f;
    tga_header(&f, 3, 2, 1, 8, 1);
    put_u8(&f, 128);
    put_u8(&f, 255);
    struct mf_teximage img;
    decode_ok(&f, MF_TEXIMAGE_SRGB, 1.0f, &img);
    assert_int_equal(img.channels, 1);
    assert_float_equal(img.pixels[0], SRGB_128, 1e-7);
    assert_float_equal(img.pixels[1], 1.0f, 0.0f);
    mf_teximage_close(&img);
}

static void test_teximage_tga_colour_mapped(void **state)
{
    (void)state;
    struct bytes f;
    tga_header(&f, 1, 2, 1, 8, 1);
    f.b[1] = 1; /* a colour map of 2 entries of 24 bits, from entry 0 */
    f.b[5] = 2;
    f.b[7] = 24;
    put_bgr(&f, 128, 0, 0);
    put_bgr(&f, 0, 0, 255);
    put_u8(&f, 1);
    put_u8(&f, 0);
    struct mf_teximage img;
    decode_ok(&f, MF_TEXIMAGE_SRGB, 1.0f, &img);
    assert_int_equal(img.channels, 3);
    assert_float_equal(img.pixels[2], 1.0f, 0.0f);
    assert_float_equal(img.pixels[3], SRGB_128, 1e-7);
    mf_teximage_close(&img);
    assert_prefixes_refused(&f);
}

static void test_teximage_png_8_bit(void **state)
{
    (void)state;
    /* The preview writer's tone map is sRGB in 8 bits: 0.2158605 is 128. */
    const float rgb[2 * 2 * 3] = {SRGB_128, 0, 1, 0.5f, 0.25f, 0.125f, 0, 0, 0, 1, 1, 1};
    char path[256];
    temp_path(path, sizeof(path), "tex8.png");
    assert_int_equal(mf_png_write_preview(path, 2, 2, rgb, 0.0f), 0);
    struct mf_teximage img;
    char err[256];
    assert_int_equal(mf_teximage_read(path, MF_TEXIMAGE_SRGB, 1.0f, &img, err, sizeof(err)), 0);
    assert_int_equal(img.width, 2);
    assert_int_equal(img.height, 2);
    assert_int_equal(img.channels, 3);
    assert_float_equal(img.pixels[0], SRGB_128, 1e-7);
    assert_float_equal(img.pixels[2], 1.0f, 0.0f);
    for (int i = 3; i < 6; i++)
        assert_float_equal(img.pixels[i], srgb(mf_png_tonemap(rgb[i])), 0.0f);
    assert_float_equal(img.pixels[9], 1.0f, 0.0f); /* bottom right */
    mf_teximage_close(&img);
    assert_int_equal(mf_teximage_read(path, MF_TEXIMAGE_LINEAR, 1.0f, &img, err, sizeof(err)), 0);
    assert_float_equal(img.pixels[0], 128.0f / 255.0f, 0.0f);
    mf_teximage_close(&img);
    struct bytes f;
    read_whole(path, &f);
    assert_prefixes_refused(&f);
    remove(path);
}

static void write_png(const char *path, int w, int h, png_uint_32 format, const void *px)
{
    png_image pi;
    memset(&pi, 0, sizeof(pi));
    pi.version = PNG_IMAGE_VERSION;
    pi.width = (png_uint_32)w;
    pi.height = (png_uint_32)h;
    pi.format = format;
    assert_true(png_image_write_to_file(&pi, path, 0, px, 0, NULL));
}

static void test_teximage_png_16_bit_and_grey_alpha(void **state)
{
    (void)state;
    char path[256];
    temp_path(path, sizeof(path), "tex16.png");
    const uint16_t grey[3] = {0, 32768, 65535};
    write_png(path, 3, 1, PNG_FORMAT_LINEAR_Y, grey);
    struct mf_teximage img;
    char err[256];
    assert_int_equal(mf_teximage_read(path, MF_TEXIMAGE_LINEAR, 1.0f, &img, err, sizeof(err)), 0);
    assert_int_equal(img.channels, 1);
    assert_float_equal(img.pixels[0], 0.0f, 0.0f);
    assert_float_equal(img.pixels[1], 32768.0f / 65535.0f, 0.0f);
    assert_float_equal(img.pixels[2], 1.0f, 0.0f);
    mf_teximage_close(&img);
    assert_int_equal(mf_teximage_read(path, MF_TEXIMAGE_SRGB, 1.0f, &img, err, sizeof(err)), 0);
    double c = 32768.0 / 65535.0;
    assert_float_equal(img.pixels[1], (float)pow((c + 0.055) / 1.055, 2.4), 1e-7);
    mf_teximage_close(&img);
    /* Grey and alpha widens to RGBA, the alpha linear. */
    const uint8_t ga[4] = {128, 128, 255, 0};
    write_png(path, 2, 1, PNG_FORMAT_GA, ga);
    assert_int_equal(mf_teximage_read(path, MF_TEXIMAGE_SRGB, 1.0f, &img, err, sizeof(err)), 0);
    assert_int_equal(img.channels, 4);
    for (int c2 = 0; c2 < 3; c2++)
        assert_float_equal(img.pixels[c2], SRGB_128, 1e-7);
    assert_float_equal(img.pixels[3], 128.0f / 255.0f, 0.0f);
    assert_float_equal(img.pixels[7], 0.0f, 0.0f);
    mf_teximage_close(&img);
    remove(path);
}

static void put_f32(struct bytes *f, float v, int little_endian)
{
    uint32_t u;
    memcpy(&u, &v, sizeof(u));
    for (int i = 0; i < 4; i++)
        put_u8(f, (int)(u >> (little_endian ? 8 * i : 24 - 8 * i)) & 255);
}

/* A w x 2 PFM: the file's first row is the bottom one. */
static void make_pfm(struct bytes *f, const char *header, int channels, int little_endian)
{
    f->n = 0;
    put(f, header, strlen(header));
    for (int i = 0; i < 2 * 2 * channels; i++)
        put_f32(f, (float)i + 0.5f, little_endian);
}

static void test_teximage_pfm_both_endiannesses_flipped(void **state)
{
    (void)state;
    struct bytes f;
    struct mf_teximage img;
    make_pfm(&f, "PF\n2 2\n-1.0\n", 3, 1);
    decode_ok(&f, MF_TEXIMAGE_SRGB, 1.0f, &img);
    assert_int_equal(img.channels, 3);
    assert_int_equal(img.width, 2);
    assert_int_equal(img.height, 2);
    assert_float_equal(img.pixels[0], 6.5f, 0.0f); /* the top row was stored second */
    assert_float_equal(img.pixels[5], 11.5f, 0.0f);
    assert_float_equal(img.pixels[6], 0.5f, 0.0f);
    mf_teximage_close(&img);
    assert_prefixes_refused(&f);
    make_pfm(&f, "Pf 2\t2 1\n", 1, 0);
    decode_ok(&f, MF_TEXIMAGE_SRGB, 1.0f, &img);
    assert_int_equal(img.channels, 1);
    const float grey[4] = {2.5f, 3.5f, 0.5f, 1.5f};
    assert_memory_equal(img.pixels, grey, sizeof(grey));
    mf_teximage_close(&img);
    assert_prefixes_refused(&f);
    /* A scale other than 1 multiplies, as in pbrt-v4. */
    make_pfm(&f, "Pf\n2 2\n-2\n", 1, 1);
    decode_ok(&f, MF_TEXIMAGE_SRGB, 1.0f, &img);
    assert_float_equal(img.pixels[0], 5.0f, 0.0f);
    mf_teximage_close(&img);
    const char *bad[] = {"PF\n2 2\n0\n", "PF\n-2 2\n-1\n", "PF\n2 2\nx\n", "PF\n2 2.0\n-1\n",
                         "PG\n2 2\n-1\n"};
    for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
        make_pfm(&f, bad[i], 3, 1);
        char err[256];
        assert_true(mf_teximage_decode(f.b, f.n, "bad.pfm", MF_TEXIMAGE_SRGB, 1.0f, &img, err,
                                       sizeof(err)) < 0);
        assert_non_null(strstr(err, "bad.pfm"));
    }
}

static void test_teximage_exr_through_mf_exr_write(void **state)
{
    (void)state;
    float rgb[3 * 2 * 3];
    for (int i = 0; i < 18; i++)
        rgb[i] = (float)i * 0.25f - 1.0f;
    char path[256];
    temp_path(path, sizeof(path), "tex.exr");
    struct mf_exr_layer layer = {"", rgb};
    assert_int_equal(mf_exr_write(path, 3, 2, &layer, 1), 0);
    struct mf_teximage img;
    char err[256];
    assert_int_equal(mf_teximage_read(path, MF_TEXIMAGE_SRGB, 1.0f, &img, err, sizeof(err)), 0);
    assert_int_equal(img.width, 3);
    assert_int_equal(img.height, 2);
    assert_int_equal(img.channels, 3);
    assert_memory_equal(img.pixels, rgb, sizeof(rgb));
    mf_teximage_close(&img);
    struct bytes f;
    read_whole(path, &f);
    assert_prefixes_refused(&f);
    remove(path);
}

static void test_teximage_refuses_huge_before_allocating(void **state)
{
    (void)state;
    struct bytes f = {.n = 0};
    const char *pfm = "PF\n100000 100000\n-1\n";
    put(&f, pfm, strlen(pfm));
    put_f32(&f, 1.0f, 1);
    struct mf_teximage img;
    char err[256];
    assert_int_equal(
        mf_teximage_decode(f.b, f.n, "huge.pfm", MF_TEXIMAGE_SRGB, 1.0f, &img, err, sizeof(err)),
        MF_ETOOBIG);
    assert_non_null(strstr(err, "huge.pfm"));
    assert_non_null(strstr(err, "too large"));
    /* Within the limits, but far more pixels than the file holds. */
    f.n = 0;
    pfm = "PF\n16384 16384\n-1\n";
    put(&f, pfm, strlen(pfm));
    put_f32(&f, 1.0f, 1);
    assert_int_equal(
        mf_teximage_decode(f.b, f.n, "big.pfm", MF_TEXIMAGE_SRGB, 1.0f, &img, err, sizeof(err)),
        MF_EIMAGE);
    /* A PNG header claiming 100000 x 100000. */
    char path[256];
    temp_path(path, sizeof(path), "huge.png");
    const uint8_t px[3] = {1, 2, 3};
    write_png(path, 1, 1, PNG_FORMAT_RGB, px);
    read_whole(path, &f);
    const uint8_t side[4] = {0, 1, 0x86, 0xa0}; /* 100000, big-endian */
    memcpy(f.b + 16, side, 4);
    memcpy(f.b + 20, side, 4);
    assert_int_equal(
        mf_teximage_decode(f.b, f.n, "huge.png", MF_TEXIMAGE_SRGB, 1.0f, &img, err, sizeof(err)),
        MF_ETOOBIG);
    /* 16384 x 16384 RGBA (1 GiB of samples) from a few bytes of IDAT. */
    const uint8_t max_side[4] = {0, 0, 0x40, 0};
    memcpy(f.b + 16, max_side, 4);
    memcpy(f.b + 20, max_side, 4);
    assert_true(mf_teximage_decode(f.b, f.n, "big.png", MF_TEXIMAGE_SRGB, 1.0f, &img, err,
                                   sizeof(err)) < 0);
    /* A TGA of 65535 x 65535. */
    tga_header(&f, 2, 65535, 65535, 24, 0);
    assert_int_equal(
        mf_teximage_decode(f.b, f.n, "huge.tga", MF_TEXIMAGE_SRGB, 1.0f, &img, err, sizeof(err)),
        MF_ETOOBIG);
    remove(path);
}

static void test_teximage_refuses_non_image_naming_the_file(void **state)
{
    (void)state;
    char path[256];
    temp_path(path, sizeof(path), "notes.tga");
    const char text[] = "These are notes, not an image.\n";
    write_file(path, text, sizeof(text) - 1);
    struct mf_teximage img;
    char err[512];
    assert_int_equal(mf_teximage_read(path, MF_TEXIMAGE_SRGB, 1.0f, &img, err, sizeof(err)),
                     MF_EUNSUPPORTED);
    assert_non_null(strstr(err, path));
    assert_null(img.pixels);
    remove(path);
    assert_int_equal(mf_teximage_read(path, MF_TEXIMAGE_SRGB, 1.0f, &img, err, sizeof(err)),
                     MF_EIO);
    assert_non_null(strstr(err, path));
    /* An invalid gamma is refused whatever the file. */
    struct bytes f;
    make_tga_raw(&f);
    assert_int_equal(
        mf_teximage_decode(f.b, f.n, "g.tga", MF_TEXIMAGE_GAMMA, 0.0f, &img, err, sizeof(err)),
        MF_EINVAL);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_teximage_tga_uncompressed_srgb_and_orientation),
        cmocka_unit_test(test_teximage_tga_rle_alpha_is_linear),
        cmocka_unit_test(test_teximage_tga_grey_has_one_channel),
        cmocka_unit_test(test_teximage_tga_colour_mapped),
        cmocka_unit_test(test_teximage_png_8_bit),
        cmocka_unit_test(test_teximage_png_16_bit_and_grey_alpha),
        cmocka_unit_test(test_teximage_pfm_both_endiannesses_flipped),
        cmocka_unit_test(test_teximage_exr_through_mf_exr_write),
        cmocka_unit_test(test_teximage_refuses_huge_before_allocating),
        cmocka_unit_test(test_teximage_refuses_non_image_naming_the_file),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
