/* The seed pool refuses a size whose weights do not fit in memory, before
 * it evaluates a single sample (issue 11, C2: n * sizeof(float) wrapped
 * and the fill wrote past a 4-byte allocation). */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "base/error.h"
#include "engine/pool.h"

static void test_pool_refuses_a_size_that_wraps(void **state)
{
    (void)state;
    struct mf_mlt_setup setup;
    memset(&setup, 0, sizeof(setup));
    setup.kind = MF_MLT_PSSMLT;
    struct mf_pool_options opt;
    mf_pool_options_init(&opt);
    /* Workers are never reached: the allocation is refused first. */
    opt.threads = 1;
    struct mf_pool pool;
    opt.size = SIZE_MAX / sizeof(float) + 2; /* times 4: wraps to 4 bytes */
    assert_int_equal(mf_pool_build(&pool, &setup, NULL, &opt), MF_ENOMEM);
    opt.size = SIZE_MAX;
    assert_int_equal(mf_pool_build(&pool, &setup, NULL, &opt), MF_ENOMEM);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_pool_refuses_a_size_that_wraps),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
