/* One int carries our codes and libuv's/errno's; mf_strerror names both. */
#include <errno.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <string.h>

#include <cmocka.h>

#include "base/error.h"

static void test_error_names_every_code(void **state)
{
    (void)state;
    assert_string_equal(mf_strerror(0), "success");
    for (int c = MF_ERRNO_BASE + 1; c < MF_ERRNO_END; c++) {
        assert_true(c < -4096);
        assert_string_not_equal(mf_strerror(c), "unknown error");
    }
    assert_string_equal(mf_strerror(MF_ESCENE), "invalid scene");
    assert_string_equal(mf_strerror(-ENOENT), strerror(ENOENT));
    assert_string_equal(mf_strerror(-1000000), "unknown error");
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_error_names_every_code),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
