/* net/wire: the conversions give back what they were given, the defaults
 * fill what a message leaves unset, and every name table reads back its
 * own names. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "base/error.h"
#include "net/wire.h"

static void test_wire_setup_survives_the_round_trip(void **state)
{
    (void)state;
    struct mf_mlt_setup s, back;
    memset(&s, 0, sizeof(s));
    memset(&back, 0, sizeof(back));
    s.kind = MF_MLT_MMLT;
    s.max_depth = 9;
    s.min_depth = 2;
    s.rr_depth = 4;
    s.mis = MF_MIS_BALANCE;
    mf_pss_options_init(&s.pss);
    s.pss.p_large = 0.25f;
    s.pss.kernel = MF_PSS_GAUSSIAN;
    s.pss.s1 = 0.001f;
    s.pss.s2 = 0.02f;
    s.pss.sigma = 0.03f;
    s.width = 320;
    s.height = 200;
    s.seed = 1234567890123ull;
    s.skip_s0 = 1;
    Metrofarm__V1__RenderSetup rs = METROFARM__V1__RENDER_SETUP__INIT;
    mf_wire_setup_to_msg(&rs, &s);
    mf_wire_setup_from_msg(&back, &rs);
    assert_memory_equal(&s, &back, sizeof(s));
}

static void test_wire_setup_reads_an_unknown_mis_as_power(void **state)
{
    (void)state;
    Metrofarm__V1__RenderSetup rs = METROFARM__V1__RENDER_SETUP__INIT;
    rs.mis = 77;
    struct mf_mlt_setup s;
    mf_wire_setup_from_msg(&s, &rs);
    assert_int_equal(s.mis, MF_MIS_POWER);
    assert_int_equal(s.kind, MF_MLT_PSSMLT);
}

static void test_wire_options_survive_the_round_trip(void **state)
{
    (void)state;
    struct mf_engine_options e, back;
    mf_engine_options_init(&e);
    e.kind = MF_MLT_MMLT;
    e.time_budget = 12.5;
    e.target_rel_error = 0.02;
    e.mutations_per_pixel = 300;
    e.chains = 64;
    e.groups = 8;
    e.seed = 99;
    e.max_depth = 7;
    e.pool.size = 50000;
    e.pss.p_large = 0.5f;
    e.pss.kernel = MF_PSS_GAUSSIAN;
    mf_pss_scale_steps(&e.pss, 2.0f);
    e.separate_emitters = 0;
    e.separate_direct = 1;
    e.mis = MF_MIS_BALANCE;
    e.rhat_max = 1.05;
    e.keep_all = 1;
    Metrofarm__V1__JobOptions o = METROFARM__V1__JOB_OPTIONS__INIT;
    mf_wire_options_to_msg(&o, &e, 640, 480);
    assert_string_equal(o.algo, "mmlt");
    assert_string_equal(o.kernel, "gaussian");
    assert_string_equal(o.mis, "balance");
    assert_int_equal(o.width, 640);
    assert_int_equal(o.height, 480);
    char why[200];
    assert_int_equal(mf_wire_options_from_msg(&back, &o, why, sizeof(why)), 0);
    assert_int_equal(back.kind, e.kind);
    assert_true(back.time_budget == e.time_budget);
    assert_true(back.target_rel_error == e.target_rel_error);
    assert_true(back.mutations_per_pixel == e.mutations_per_pixel);
    assert_int_equal(back.chains, e.chains);
    assert_int_equal(back.groups, e.groups);
    assert_int_equal(back.seed, e.seed);
    assert_int_equal(back.max_depth, e.max_depth);
    assert_int_equal(back.pool.size, e.pool.size);
    assert_true(back.pss.p_large == e.pss.p_large);
    assert_int_equal(back.pss.kernel, e.pss.kernel);
    assert_true(o.step_scale == 2.0);
    assert_true(back.pss.sigma == e.pss.sigma && back.pss.s1 == e.pss.s1 &&
                back.pss.s2 == e.pss.s2);
    assert_int_equal(back.separate_emitters, e.separate_emitters);
    assert_int_equal(back.separate_direct, e.separate_direct);
    assert_int_equal(back.mis, e.mis);
    assert_true(back.rhat_max == e.rhat_max);
    assert_int_equal(back.keep_all, e.keep_all);
}

static void test_wire_options_unset_are_the_defaults(void **state)
{
    (void)state;
    struct mf_engine_options e, def;
    mf_engine_options_init(&def);
    Metrofarm__V1__JobOptions o = METROFARM__V1__JOB_OPTIONS__INIT;
    o.p_large = 1.5;
    o.rhat_max = 0.9;
    o.kernel = "no such kernel";
    char why[200];
    assert_int_equal(mf_wire_options_from_msg(&e, &o, why, sizeof(why)), 0);
    assert_int_equal(e.kind, MF_MLT_PSSMLT);
    assert_int_equal(e.groups, def.groups);
    assert_int_equal(e.max_depth, -1);
    assert_true(e.pss.p_large == def.pss.p_large);
    assert_int_equal(e.pss.kernel, def.pss.kernel);
    assert_int_equal(e.mis, def.mis);
    assert_true(e.rhat_max == def.rhat_max);
    assert_true(e.pss.s1 == def.pss.s1 && e.pss.s2 == def.pss.s2 && e.pss.sigma == def.pss.sigma);
    o.step_scale = 64;
    assert_int_equal(mf_wire_options_from_msg(&e, &o, why, sizeof(why)), MF_EINVAL);
    assert_non_null(strstr(why, "step_scale 64"));
    /* So small that the float step sizes would underflow to 0. */
    o.step_scale = 1e-44;
    assert_int_equal(mf_wire_options_from_msg(&e, &o, why, sizeof(why)), MF_EINVAL);
    o.step_scale = 0;
    o.algo = "bdpt";
    assert_int_equal(mf_wire_options_from_msg(&e, &o, why, sizeof(why)), MF_EINVAL);
    assert_non_null(strstr(why, "bdpt"));
}

static void test_wire_names_read_back(void **state)
{
    (void)state;
    enum mf_algo a;
    assert_int_equal(mf_wire_algo_parse("bdpt", &a), 0);
    assert_int_equal(a, MF_ALGO_BDPT);
    assert_string_equal(mf_wire_algo_name(MF_ALGO_PT), "pt");
    enum mf_mlt_kind k;
    assert_int_equal(mf_wire_kind_parse("pssmlt", &k), 0);
    assert_int_equal(k, MF_MLT_PSSMLT);
    assert_string_equal(mf_wire_kind_name(MF_MLT_MMLT), "mmlt");
    enum mf_sampler_kind s;
    assert_int_equal(mf_wire_sampler_parse("independent", &s), 0);
    assert_int_equal(s, MF_SAMPLER_INDEPENDENT);
    assert_int_equal(mf_wire_sampler_parse("halton", &s), MF_EINVAL);
    assert_int_equal(s, MF_SAMPLER_INDEPENDENT);
    assert_null(mf_wire_mis_name(MF_MIS_NONE));
    enum mf_engine_stop st;
    assert_int_equal(mf_wire_stop_parse("no_light", &st), 0);
    assert_int_equal(st, MF_STOP_NO_LIGHT);
    assert_string_equal(mf_wire_stop_message(MF_STOP_TIME), "time budget reached");
#define STATE_ROW(value, name)                                                                     \
    {                                                                                              \
        enum mf_wire_job_state js;                                                                 \
        assert_int_equal(mf_wire_job_state_parse(name, &js), 0);                                   \
        assert_int_equal(js, value);                                                               \
        assert_string_equal(mf_wire_job_state_name(value), name);                                  \
        assert_true(mf_wire_job_state_is(name, value));                                            \
        assert_int_equal(mf_wire_job_state_ended(name), value >= MF_WIRE_JOB_DONE);                \
    }
    MF_WIRE_JOB_STATES(STATE_ROW)
#undef STATE_ROW
    assert_false(mf_wire_job_state_ended("finished"));
    assert_false(mf_wire_job_state_is("done ", MF_WIRE_JOB_DONE));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_wire_setup_survives_the_round_trip),
        cmocka_unit_test(test_wire_setup_reads_an_unknown_mis_as_power),
        cmocka_unit_test(test_wire_options_survive_the_round_trip),
        cmocka_unit_test(test_wire_options_unset_are_the_defaults),
        cmocka_unit_test(test_wire_names_read_back),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
