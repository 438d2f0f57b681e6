/* engine/plan: the caustic pass's photon count under a time budget
 * (mf_plan_caustic_photons), from made-up costs, no clock. Each case
 * checks the rule it is there for; a sweep over costs and budgets checks
 * the rule's invariants everywhere: never more photons than offered;
 * never fewer than the count whose cost equals the camera side's (or
 * MF_PLAN_MIN_PHOTONS, or all of them when fewer); all of them when a
 * round with all of them fits in MF_PLAN_ROUND_PART of the budget; a cut
 * that stops above that floor makes the round fit; and the rounds
 * expected are the ones the pass starts before its time is up. The
 * caustic pass's item follows what the scene analysis found. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>
#include <math.h>
#include <string.h>

#include "engine/caustics.h"
#include "engine/plan.h"

enum { MAX_ITERATIONS = 4096 };

static struct mf_plan_caustic plan(double camera, double photon, double setup, double seconds,
                                   uint64_t most)
{
    struct mf_plan_caustic pc;
    mf_plan_caustic_photons(camera, photon, setup, seconds, most, MAX_ITERATIONS, &pc);
    return pc;
}

/* The rounds the pass does: it starts one while its time (seconds, the
 * first round's set-up included) is not up. */
static int rounds_done(double round, double setup, double seconds)
{
    int k = 1;
    while (k < MAX_ITERATIONS && setup + k * round < seconds)
        k++;
    return k;
}

/* A small frame: a round with every photon is well inside a fifth. */
static void test_plan_keeps_photons_when_a_round_fits(void **state)
{
    (void)state;
    struct mf_plan_caustic pc = plan(0.3, 4e-6, 0.02, 7.6, 65536);
    assert_int_equal(pc.why, MF_PLAN_PHOTONS_FIT);
    assert_int_equal(pc.photons, 65536);
    assert_true(fabs(pc.round - (0.3 + 4e-6 * 65536)) < 1e-12);
    assert_int_equal(pc.iterations, rounds_done(pc.round, 0.02, 7.6));
}

/* The large frame of docs/mcmc.md (1024^2 under load): the camera side
 * is most of a round, which is longer than a fifth of the budget. Cutting
 * the photons to 1000 would save a sixth of a round; they are kept. */
static void test_plan_keeps_photons_cheaper_than_the_camera_side(void **state)
{
    (void)state;
    struct mf_plan_caustic pc = plan(6.2, 1.5e-5, 0.2, 19.3, 100000);
    assert_int_equal(pc.why, MF_PLAN_PHOTONS_KEPT);
    assert_int_equal(pc.photons, 100000);
    assert_int_equal(pc.iterations, 3); /* 0.2 + 3 x 7.7 s reaches 19.3 s; 2 do not */
}

/* Photons dear and the camera side cheap: cut until a round fits. */
static void test_plan_cuts_photons_until_a_round_fits(void **state)
{
    (void)state;
    struct mf_plan_caustic pc = plan(0.1, 1e-5, 0.0, 5.0, 100000);
    assert_int_equal(pc.why, MF_PLAN_PHOTONS_CUT);
    assert_true(pc.photons >= 89999 && pc.photons <= 90000); /* (1 - 0.1) / 1e-5 */
    assert_true(pc.round <= MF_PLAN_ROUND_PART * 5.0 + 1e-12);
    assert_int_equal(pc.iterations, 5);
}

/* No count fits: the cut stops where the photons cost what the camera
 * side does (half of the round each), not at the minimum. */
static void test_plan_stops_the_cut_at_the_camera_side(void **state)
{
    (void)state;
    struct mf_plan_caustic pc = plan(0.5, 1e-5, 0.0, 2.0, 100000);
    assert_int_equal(pc.why, MF_PLAN_PHOTONS_FLOOR);
    assert_int_equal(pc.photons, 50000);
    assert_true(fabs(1e-5 * (double)pc.photons - 0.5) < 1e-9);
    assert_int_equal(pc.iterations, 2);
    /* A camera side worth fewer photons than the minimum: the minimum. */
    pc = plan(0.001, 1e-4, 0.0, 0.05, 100000);
    assert_int_equal(pc.why, MF_PLAN_PHOTONS_FLOOR);
    assert_int_equal(pc.photons, (uint64_t)MF_PLAN_MIN_PHOTONS);
}

/* Nothing measured (the camera sees nothing to gather on): every photon,
 * and the iterations are the pass's limit, not a division by zero. */
static void test_plan_without_costs(void **state)
{
    (void)state;
    struct mf_plan_caustic pc = plan(0.0, 0.0, 0.0, 10.0, 100000);
    assert_int_equal(pc.why, MF_PLAN_PHOTONS_FIT);
    assert_int_equal(pc.photons, 100000);
    assert_int_equal(pc.iterations, MAX_ITERATIONS);
}

static void check_rule(double camera, double photon, double setup, double seconds, uint64_t most)
{
    struct mf_plan_caustic pc = plan(camera, photon, setup, seconds, most);
    double n = (double)pc.photons, n0 = (double)most;
    double least = fmin(fmax(camera / photon, MF_PLAN_MIN_PHOTONS), n0);
    double part = MF_PLAN_ROUND_PART * seconds;
    if (!(n <= n0 && n >= least && pc.photons >= 1))
        fail_msg("camera %g photon %g seconds %g: %g photons outside [%g, %g]", camera, photon,
                 seconds, n, least, n0);
    if (camera + photon * n0 <= part)
        assert_int_equal(pc.photons, most);
    if (n < n0 && n > least + 1.0 && !(pc.round <= part * (1.0 + 1e-12)))
        fail_msg("camera %g photon %g seconds %g: cut to %g, round %g > %g", camera, photon,
                 seconds, n, pc.round, part);
    /* Never cut where the photons' part of a round is below the camera
     * side's: that saves at most half a round. */
    if (n < n0 && !(photon * n >= camera * (1.0 - 1e-9) || n >= n0 || n <= MF_PLAN_MIN_PHOTONS))
        fail_msg("camera %g photon %g: cut to %g, below the camera side's cost", camera, photon, n);
    assert_true(fabs(pc.round - (camera + photon * n)) <= 1e-12 * pc.round);
    assert_int_equal(pc.iterations, rounds_done(pc.round, setup, seconds));
}

static void test_plan_rule_holds_over_a_sweep(void **state)
{
    (void)state;
    const double cameras[] = {1e-4, 0.01, 0.1, 0.5, 2.0, 8.0, 30.0};
    const double photons[] = {1e-8, 1e-7, 1e-6, 1e-5, 1e-4};
    const double budgets[] = {0.5, 2.0, 8.0, 20.0, 120.0};
    const uint64_t most[] = {10000, 65536, 100000};
    int cases = 0;
    for (size_t a = 0; a < sizeof(cameras) / sizeof(cameras[0]); a++)
        for (size_t b = 0; b < sizeof(photons) / sizeof(photons[0]); b++)
            for (size_t c = 0; c < sizeof(budgets) / sizeof(budgets[0]); c++)
                for (size_t d = 0; d < sizeof(most) / sizeof(most[0]); d++) {
                    check_rule(cameras[a], photons[b], 0.1 * cameras[a], budgets[c], most[d]);
                    cases++;
                }
    assert_int_equal(cases, 7 * 5 * 5 * 3);
}

/* The plan's caustic-pass item for an analysis, the pass on or off. */
static const struct mf_plan_item *caustic_item(const struct mf_sds_report *sds, int on)
{
    static struct mf_plan p;
    struct mf_engine_options opt;
    mf_engine_options_init(&opt);
    opt.caustics = on ? MF_CAUSTICS_ON : MF_CAUSTICS_OFF;
    memset(&p, 0, sizeof(p));
    mf_caustics_note(&p, &opt, sds);
    assert_int_equal(p.count, 1);
    assert_string_equal(p.item[0].name, "caustic pass");
    return &p.item[0];
}

/* The caustic pass's item from the scene analysis (engine/caustics.h):
 * surfaces lit only through smooth ones with the pass off say the light
 * is missing; surfaces lit in part through them (which do not turn it on
 * under auto) say that part is missing and how to run the pass; with the
 * pass on it is used. */
static void test_plan_caustic_pass_item_follows_the_analysis(void **state)
{
    (void)state;
    struct mf_sds_report sds = {.probes = 2304};
    const struct mf_plan_item *it = caustic_item(&sds, 0);
    assert_false(it->used);
    assert_non_null(strstr(it->why, "no surface seen and lit only through smooth surfaces"));
    sds.partial = 63;
    sds.partial_fraction = 63.0 / 2304.0;
    it = caustic_item(&sds, 0);
    assert_false(it->used);
    assert_non_null(strstr(it->why, "part of the light above"));
    assert_non_null(strstr(it->why, "--caustics auto"));
    it = caustic_item(&sds, 1);
    assert_true(it->used);
    assert_non_null(strstr(it->why, "asked for"));
    /* Below MF_SDS_MIN_FRACTION the partial finding is not reported. */
    sds.partial = 2;
    sds.partial_fraction = 2.0 / 2304.0;
    it = caustic_item(&sds, 0);
    assert_non_null(strstr(it->why, "no surface seen"));
    sds.hits = 2304;
    sds.fraction = 1.0;
    it = caustic_item(&sds, 0);
    assert_non_null(strstr(it->why, "turned off"));
    /* A few surfaces lit only through smooth ones (under the threshold)
     * and many lit in part: the item says what the warning says. */
    sds.hits = 5;
    sds.fraction = 5.0 / 2304.0;
    sds.partial = 63;
    sds.partial_fraction = 63.0 / 2304.0;
    assert_int_equal(mf_sds_finding(&sds), MF_SDS_FOUND_PARTIAL);
    it = caustic_item(&sds, 0);
    assert_non_null(strstr(it->why, "part of the light above"));
    it = caustic_item(&sds, 1);
    assert_non_null(strstr(it->why, "carries the light seen and lit through smooth"));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_plan_keeps_photons_when_a_round_fits),
        cmocka_unit_test(test_plan_keeps_photons_cheaper_than_the_camera_side),
        cmocka_unit_test(test_plan_cuts_photons_until_a_round_fits),
        cmocka_unit_test(test_plan_stops_the_cut_at_the_camera_side),
        cmocka_unit_test(test_plan_without_costs),
        cmocka_unit_test(test_plan_rule_holds_over_a_sweep),
        cmocka_unit_test(test_plan_caustic_pass_item_follows_the_analysis),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
