#include "engine/caustics.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/clock.h"
#include "base/error.h"
#include "base/rng.h"
#include "render/runner.h"

/* After the pool: the caustic pass's share of a time budget, and its
 * iterations without one (each: one camera ray per pixel and
 * mf_caustic_photons_for() photons, per group). With only a target error
 * it runs until its own error is below half the target, or
 * CAUSTIC_MAX_ITERATIONS. */
#define CAUSTIC_SHARE 0.25
enum { CAUSTIC_ITERATIONS = 64, CAUSTIC_MAX_ITERATIONS = 4096 };

static void caustic_options(const struct mf_scene *scene, const struct mf_engine_options *opt,
                            int threads, struct mf_caustic_options *co)
{
    mf_caustic_options_init(co);
    co->max_depth = opt->max_depth >= 0 ? opt->max_depth : scene->integrator.max_depth;
    co->rr_depth = opt->rr_depth >= 0 ? opt->rr_depth : scene->integrator.rr_depth;
    co->seed = mf_rng_hash3(opt->seed, 0xca0u, 0);
    co->threads = threads;
    co->photons =
        mf_caustic_photons_for((uint64_t)scene->camera.width * (uint64_t)scene->camera.height);
}

/* The share of a time budget AUTO holds one round's camera side to: a
 * quarter (what the pass gets when the chains have light of their own),
 * or the part of the frame the scene analysis found only the pass can
 * carry, if larger: with all of it (a floor seen only under water) the
 * chains have nothing to render, the pass gets the whole budget, and
 * leaving it out would leave the image black. */
static double auto_share(const struct mf_engine_options *opt, const struct mf_sds_report *r)
{
    return fmax(CAUSTIC_SHARE, r->fraction) * opt->time_budget;
}

enum mf_caustics mf_engine_caustics_resolve(const struct mf_scene *scene, const struct mf_bvh *bvh,
                                            struct mf_engine_options *opt)
{
    opt->caustic_left_out = 0;
    memset(&opt->caustic_cost, 0, sizeof(opt->caustic_cost));
    int automatic = opt->caustics == MF_CAUSTICS_AUTO;
    struct mf_sds_report r = {0};
    if (automatic) {
        mf_sds_analyze(scene, bvh, &r);
        opt->caustics = r.hits > 0 ? MF_CAUSTICS_ON : MF_CAUSTICS_OFF;
    }
    if (opt->caustics != MF_CAUSTICS_ON || !(opt->time_budget > 0.0))
        return opt->caustics;
    struct mf_caustic_options co;
    caustic_options(scene, opt, opt->threads > 0 ? opt->threads : mf_runner_cpu_count(), &co);
    if (mf_caustic_measure(scene, bvh, &co, &opt->caustic_cost) < 0)
        memset(&opt->caustic_cost, 0, sizeof(opt->caustic_cost)); /* prepare tries again */
    /* Not when one round's camera rays alone would take its share of the
     * budget (a frame too large for it): the chains would be left without
     * time. */
    if (automatic && opt->caustic_cost.camera > auto_share(opt, &r)) {
        opt->caustics = MF_CAUSTICS_OFF;
        opt->caustic_left_out = 1;
    }
    return opt->caustics;
}

/* With a time budget: the photons per iteration from a measured round
 * (engine/plan.h has the rule): the one mf_engine_caustics_resolve()
 * made, or one made here, whose own time then comes out of the pass's. */
static int caustic_size(const struct mf_scene *scene, const struct mf_bvh *bvh,
                        const struct mf_engine_options *opt, double seconds,
                        struct mf_caustic_options *co, struct mf_engine_prep *prep,
                        struct mf_plan_caustic *pc, struct mf_caustic_cost *cost)
{
    double t0 = mf_clock_now();
    *cost = opt->caustic_cost;
    int measured = cost->cpu > 0.0 && cost->groups == co->groups &&
                   cost->threads == (co->threads < co->groups ? co->threads : co->groups);
    int rc = measured ? 0 : mf_caustic_measure(scene, bvh, co, cost);
    if (rc < 0)
        return rc;
    /* At least a moment: seconds = 0 would mean no limit. */
    co->seconds = fmax(seconds - (mf_clock_now() - t0), 1e-3);
    uint64_t most = co->photons;
    mf_plan_caustic_photons(cost->camera, cost->photon, cost->setup, co->seconds, most,
                            co->iterations, pc);
    co->photons = pc->photons;
    mf_plan_note_caustic_size(&prep->plan, cost, pc, co->seconds, most);
    return 0;
}

int mf_caustics_pass(const struct mf_scene *scene, const struct mf_bvh *bvh,
                     const struct mf_engine_options *opt, const struct mf_mlt_setup *setup,
                     int threads, double elapsed, struct mf_engine_prep *prep)
{
    struct mf_caustic_options co;
    caustic_options(scene, opt, threads, &co);
    co.max_depth = setup->max_depth;
    co.min_depth = setup->min_depth;
    co.rr_depth = setup->rr_depth;
    co.iterations = CAUSTIC_ITERATIONS;
    struct mf_plan_caustic pc = {0};
    struct mf_caustic_cost cost = {0};
    int rc = 0;
    if (opt->time_budget > 0.0) {
        /* Chains with no light of their own (everything the camera sees
         * is the pass's) leave it the whole budget. A round is never cut
         * short, so the photons per iteration are sized from a measured
         * round. */
        double seconds =
            prep->pool.b > 0.0 ? CAUSTIC_SHARE * opt->time_budget : opt->time_budget - elapsed;
        co.iterations = CAUSTIC_MAX_ITERATIONS;
        rc = caustic_size(scene, bvh, opt, seconds, &co, prep, &pc, &cost);
    } else if (opt->target_rel_error > 0.0 && !(opt->mutations_per_pixel > 0.0)) {
        co.target_rel = 0.5 * opt->target_rel_error;
        co.iterations = CAUSTIC_MAX_ITERATIONS;
    }
    size_t n = (size_t)prep->width * (size_t)prep->height * 3;
    float *image = rc == 0 ? malloc(n * sizeof(float)) : NULL;
    if (rc == 0 && image == NULL)
        rc = MF_ENOMEM;
    if (rc == 0)
        rc = mf_caustic_render(scene, bvh, &co, prep->direct, image, NULL, NULL, &prep->caustic);
    if (rc == 0) {
        for (size_t i = 0; i < n; i++)
            prep->direct[i] += image[i];
        prep->direct_mean_se = sqrt(prep->direct_mean_se * prep->direct_mean_se +
                                    prep->caustic.mean_se * prep->caustic.mean_se);
        prep->caustic_relmse = prep->caustic.noise_relmse + prep->caustic.bias_relmse;
        prep->caustic_on = 1;
        struct mf_caustic_result *c = &prep->caustic;
        c->planned_seconds = opt->time_budget > 0.0 ? co.seconds : 0.0;
        c->planned_round_seconds = pc.round;
        c->planned_round_cpu_seconds = cost.cpu_camera + cost.cpu_photon * (double)pc.photons;
        c->planned_setup_seconds = cost.setup;
        c->planned_iterations = pc.iterations;
    }
    free(image);
    return rc;
}

void mf_caustics_note(struct mf_plan *plan, const struct mf_engine_options *opt,
                      const struct mf_sds_report *sds)
{
    int on = opt->caustics == MF_CAUSTICS_ON;
    if (!on && opt->caustic_left_out) {
        mf_plan_note_caustics_left_out(plan, opt->caustic_cost.camera, auto_share(opt, sds));
        return;
    }
    /* Run: auto runs it for any surface lit only through smooth ones. Not
     * run: what the warning says is missing (mf_sds_finding). */
    enum mf_sds_finding found =
        on ? (sds->hits > 0 ? MF_SDS_FOUND_ONLY : MF_SDS_FOUND_NONE) : mf_sds_finding(sds);
    mf_plan_note_caustics(plan, on, found);
}
