/* net/blob: a transfer lands only whole, in order and with its hash, and
 * two transfers of one file never share a temporary file. */
#include <dirent.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cmocka.h>

#include "base/error.h"
#include "net/blob.h"

static char dir[256];

static int setup(void **state)
{
    (void)state;
    const char *tmp = getenv("TMPDIR");
    snprintf(dir, sizeof(dir), "%s/test-blob-XXXXXX", tmp && tmp[0] ? tmp : "/tmp");
    return mkdtemp(dir) ? 0 : -1;
}

/* Files in dir, removing each. */
static int empty_dir(void)
{
    DIR *d = opendir(dir);
    int n = 0;
    struct dirent *de;
    while (d && (de = readdir(d)) != NULL) {
        if (strcmp(de->d_name, ".") == 0 || strcmp(de->d_name, "..") == 0)
            continue;
        char path[600];
        snprintf(path, sizeof(path), "%s/%s", dir, de->d_name);
        remove(path);
        n++;
    }
    if (d)
        closedir(d);
    return n;
}

static int teardown(void **state)
{
    (void)state;
    empty_dir();
    return rmdir(dir);
}

static void fill(uint8_t *b, size_t n, unsigned k)
{
    for (size_t i = 0; i < n; i++)
        b[i] = (uint8_t)(i * k + 1);
}

static int file_is(const char *path, const uint8_t *want, size_t n)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL)
        return 0;
    uint8_t got[4096];
    size_t m = fread(got, 1, sizeof(got), f);
    fclose(f);
    return m == n && memcmp(got, want, n) == 0;
}

static void test_blob_lands_whole_after_its_last_chunk(void **state)
{
    (void)state;
    uint8_t data[3000], sha[MF_SHA256_BYTES];
    fill(data, sizeof(data), 7);
    mf_sha256(data, sizeof(data), sha);
    char final[MF_BLOB_PATH_MAX];
    mf_blob_path(dir, sha, final, sizeof(final));
    struct mf_blob b;
    assert_int_equal(mf_blob_init(&b, final, sha, sizeof(data), 0600), 0);
    assert_true(mf_blob_is_open(&b));
    assert_int_equal(mf_blob_write(&b, 0, data, 1000), 0);
    assert_int_equal(access(final, F_OK), -1);
    assert_int_equal(mf_blob_write(&b, 1000, data + 1000, 2000), 1);
    assert_false(mf_blob_is_open(&b));
    assert_true(file_is(final, data, sizeof(data)));
    assert_true(mf_blob_have(dir, sha, sizeof(data)));
    assert_false(mf_blob_have(dir, sha, sizeof(data) - 1));
    mf_blob_close(&b); /* harmless once complete */
    assert_int_equal(empty_dir(), 1);
}

static void test_blob_with_another_hash_leaves_nothing(void **state)
{
    (void)state;
    uint8_t data[500], sha[MF_SHA256_BYTES];
    fill(data, sizeof(data), 3);
    mf_sha256(data, sizeof(data), sha);
    data[17] ^= 1;
    char final[MF_BLOB_PATH_MAX];
    mf_blob_path(dir, sha, final, sizeof(final));
    struct mf_blob b;
    assert_int_equal(mf_blob_init(&b, final, sha, sizeof(data), 0600), 0);
    assert_int_equal(mf_blob_write(&b, 0, data, sizeof(data)), MF_EINVAL);
    assert_false(mf_blob_is_open(&b));
    assert_int_equal(empty_dir(), 0);
}

static void test_blob_refuses_a_chunk_out_of_order_or_too_long(void **state)
{
    (void)state;
    uint8_t data[100] = {0}, sha[MF_SHA256_BYTES];
    mf_sha256(data, sizeof(data), sha);
    char final[MF_BLOB_PATH_MAX];
    mf_blob_path(dir, sha, final, sizeof(final));
    struct mf_blob b;
    assert_int_equal(mf_blob_init(&b, final, sha, sizeof(data), 0600), 0);
    assert_int_equal(mf_blob_write(&b, 10, data, 10), MF_EPROTO);
    assert_int_equal(empty_dir(), 0);
    assert_int_equal(mf_blob_init(&b, final, sha, sizeof(data), 0600), 0);
    assert_int_equal(mf_blob_write(&b, 0, data, 60), 0);
    assert_int_equal(mf_blob_write(&b, 60, data, 60), MF_EPROTO);
    assert_int_equal(mf_blob_write(&b, 60, data, 40), MF_EPROTO); /* closed */
    assert_int_equal(empty_dir(), 0);
}

static void test_blob_two_transfers_of_one_file_cannot_mix(void **state)
{
    (void)state;
    uint8_t good[2000], bad[2000], sha[MF_SHA256_BYTES];
    fill(good, sizeof(good), 7);
    fill(bad, sizeof(bad), 13);
    mf_sha256(good, sizeof(good), sha);
    char final[MF_BLOB_PATH_MAX];
    mf_blob_path(dir, sha, final, sizeof(final));
    struct mf_blob a, b;
    assert_int_equal(mf_blob_init(&a, final, sha, sizeof(good), 0600), 0);
    assert_int_equal(mf_blob_init(&b, final, sha, sizeof(bad), 0600), 0);
    assert_string_not_equal(a.part, b.part);
    assert_int_equal(mf_blob_write(&a, 0, good, 1000), 0);
    assert_int_equal(mf_blob_write(&b, 0, bad, 1000), 0);
    assert_int_equal(mf_blob_write(&a, 1000, good + 1000, 1000), 1);
    assert_int_equal(mf_blob_write(&b, 1000, bad + 1000, 1000), MF_EINVAL);
    assert_true(file_is(final, good, sizeof(good)));
    assert_int_equal(empty_dir(), 1);
}

static void test_blob_of_no_bytes_completes_on_its_first_write(void **state)
{
    (void)state;
    uint8_t sha[MF_SHA256_BYTES];
    mf_sha256("", 0, sha);
    char final[MF_BLOB_PATH_MAX];
    snprintf(final, sizeof(final), "%s/empty.exr", dir);
    struct mf_blob b;
    assert_int_equal(mf_blob_init(&b, final, sha, 0, 0666), 0);
    assert_int_equal(mf_blob_write(&b, 0, NULL, 0), 1);
    struct stat st;
    assert_int_equal(stat(final, &st), 0);
    assert_int_equal(st.st_size, 0);
    assert_int_equal(empty_dir(), 1);
}

static void test_blob_close_removes_a_partial_file(void **state)
{
    (void)state;
    uint8_t data[10] = {1}, sha[MF_SHA256_BYTES];
    mf_sha256(data, sizeof(data), sha);
    char final[MF_BLOB_PATH_MAX];
    snprintf(final, sizeof(final), "%s/out.exr", dir);
    struct mf_blob b;
    assert_int_equal(mf_blob_init(&b, final, sha, sizeof(data), 0666), 0);
    assert_int_equal(mf_blob_write(&b, 0, data, 5), 0);
    mf_blob_close(&b);
    mf_blob_close(&b);
    assert_int_equal(empty_dir(), 0);
}

static void test_blob_names_are_64_hex_digits(void **state)
{
    (void)state;
    uint8_t sha[MF_SHA256_BYTES];
    mf_sha256("x", 1, sha);
    char path[MF_BLOB_PATH_MAX];
    mf_blob_path("store", sha, path, sizeof(path));
    assert_true(mf_blob_is_name(path + strlen("store/")));
    char part[MF_BLOB_PATH_MAX];
    snprintf(part, sizeof(part), MF_BLOB_PART_PREFIX "%s-0123456789ab", path + strlen("store/"));
    assert_false(mf_blob_is_name(part));
    path[strlen(path) - 1] = '\0'; /* 63 digits */
    assert_false(mf_blob_is_name(path + strlen("store/")));
    assert_false(
        mf_blob_is_name("ABCDEF0123456789abcdef0123456789abcdef0123456789abcdef0123456789"));
    assert_false(mf_blob_is_name(""));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_blob_lands_whole_after_its_last_chunk),
        cmocka_unit_test(test_blob_with_another_hash_leaves_nothing),
        cmocka_unit_test(test_blob_refuses_a_chunk_out_of_order_or_too_long),
        cmocka_unit_test(test_blob_two_transfers_of_one_file_cannot_mix),
        cmocka_unit_test(test_blob_of_no_bytes_completes_on_its_first_write),
        cmocka_unit_test(test_blob_close_removes_a_partial_file),
        cmocka_unit_test(test_blob_names_are_64_hex_digits),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
