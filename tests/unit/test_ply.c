/* The PLY reader (render/ply.h): ASCII and both binary byte orders give the
 * same positions, normals, UVs and fan-split polygons; pbrt's UV names are
 * recognised; truncated files, bad headers and out-of-range indices are
 * refused with the file's name. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "render/ply.h"

static char path[64];

static void write_bytes(const void *b, size_t n)
{
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(b, 1, n, f), n);
    fclose(f);
}

static const float pos[4][3] = {{0, 0, 0}, {1, 0, 0}, {1, 1, 0}, {0, 1, 0}};
static const float uv[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};

static void check_quad(const struct mf_mesh *m)
{
    assert_int_equal(m->vertex_count, 4);
    assert_int_equal(m->triangle_count, 2);
    assert_non_null(m->normals);
    assert_non_null(m->uvs);
    for (int i = 0; i < 4; i++) {
        assert_true(m->positions[i].x == pos[i][0] && m->positions[i].y == pos[i][1]);
        assert_true(m->normals[i].z == 1.0f);
        assert_true(m->uvs[2 * i] == uv[i][0] && m->uvs[2 * i + 1] == uv[i][1]);
    }
    const uint32_t want[6] = {0, 1, 2, 0, 2, 3};
    assert_memory_equal(m->indices, want, sizeof(want));
}

static size_t binary_quad(unsigned char *b, int big_endian, const char *u, const char *v)
{
    int n = snprintf((char *)b, 512,
                     "ply\nformat %s 1.0\ncomment made by the test\nelement vertex 4\n"
                     "property float x\nproperty float y\nproperty float z\n"
                     "property float nx\nproperty float ny\nproperty float nz\n"
                     "property float %s\nproperty float %s\nelement face 1\n"
                     "property list uchar int vertex_indices\nend_header\n",
                     big_endian ? "binary_big_endian" : "binary_little_endian", u, v);
    size_t at = (size_t)n;
    for (int i = 0; i < 4; i++) {
        float vals[8] = {pos[i][0], pos[i][1], pos[i][2], 0, 0, 1, uv[i][0], uv[i][1]};
        for (int k = 0; k < 8; k++) {
            unsigned char f[4];
            memcpy(f, &vals[k], 4);
            for (int j = 0; j < 4; j++)
                b[at++] = big_endian ? f[3 - j] : f[j];
        }
    }
    b[at++] = 4;
    for (int i = 0; i < 4; i++)
        for (int j = 0; j < 4; j++)
            b[at++] = (unsigned char)(big_endian ? (j == 3 ? i : 0) : (j == 0 ? i : 0));
    return at;
}

static void test_ply_formats_agree(void **state)
{
    (void)state;
    unsigned char b[1024];
    char err[512];
    struct mf_mesh m;
    for (int be = 0; be < 2; be++) {
        size_t n = binary_quad(b, be, be ? "s" : "texture_u", be ? "t" : "texture_v");
        write_bytes(b, n);
        assert_true(mf_ply_is_ply(path));
        assert_int_equal(mf_ply_read(&m, path, err, sizeof(err)), 0);
        check_quad(&m);
        mf_mesh_close(&m);
    }
    const char *ascii = "ply\nformat ascii 1.0\nelement vertex 4\nproperty float x\n"
                        "property float y\nproperty float z\nproperty float nx\n"
                        "property float ny\nproperty float nz\nproperty float u\n"
                        "property float v\nelement face 1\nproperty list uchar int "
                        "vertex_indices\nend_header\n0 0 0 0 0 1 0 0\n1 0 0 0 0 1 1 0\n"
                        "1 1 0 0 0 1 1 1\n0 1 0 0 0 1 0 1\n4 0 1 2 3\n";
    write_bytes(ascii, strlen(ascii));
    assert_int_equal(mf_ply_read(&m, path, err, sizeof(err)), 0);
    check_quad(&m);
    mf_mesh_close(&m);
}

static void test_ply_bad_files_are_refused(void **state)
{
    (void)state;
    unsigned char b[1024];
    char err[512];
    struct mf_mesh m;
    size_t n = binary_quad(b, 0, "u", "v");
    /* Every truncation of the body is an error naming the file. */
    const char *body = strstr((const char *)b, "end_header\n") + strlen("end_header\n");
    for (size_t cut = (size_t)(body - (const char *)b); cut < n; cut++) {
        write_bytes(b, cut);
        assert_true(mf_ply_read(&m, path, err, sizeof(err)) < 0);
        assert_non_null(strstr(err, path));
    }
    /* An index past the vertices. */
    b[n - 4] = 9;
    write_bytes(b, n);
    assert_true(mf_ply_read(&m, path, err, sizeof(err)) < 0);
    assert_non_null(strstr(err, "out of range"));
    const char *bad[] = {
        "ply\nformat ascii 1.0\nelement vertex 99999999999\nend_header\n",
        "ply\nformat zip 1.0\nend_header\n",
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n0\n",
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty quux x\nend_header\n0\n",
    };
    for (size_t i = 0; i < sizeof(bad) / sizeof(bad[0]); i++) {
        write_bytes(bad[i], strlen(bad[i]));
        assert_true(mf_ply_read(&m, path, err, sizeof(err)) < 0);
        printf("  -> %s\n", err);
    }
    write_bytes("OFF\n", 4);
    assert_false(mf_ply_is_ply(path));
}

static int setup(void **state)
{
    (void)state;
    snprintf(path, sizeof(path), "/tmp/mf_plyXXXXXX");
    int fd = mkstemp(path);
    if (fd < 0)
        return -1;
    close(fd);
    return 0;
}

static int teardown(void **state)
{
    (void)state;
    return remove(path);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_ply_formats_agree),
        cmocka_unit_test(test_ply_bad_files_are_refused),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
