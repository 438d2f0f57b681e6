/* The caustic pass (render/caustic.h) in a job: whether it runs
 * (mf_engine_caustics_resolve, engine.h, is defined here), its share of a
 * time budget, its size from a measured round (the rule is in
 * engine/plan.h), and what the plan says about it. */
#ifndef MF_ENGINE_CAUSTICS_H
#define MF_ENGINE_CAUSTICS_H

#include "engine/engine.h"
#include "render/sds.h"

/* After the pool: runs the pass for setup's depths and adds its image to
 * prep->direct (and its error to direct_mean_se and caustic_relmse);
 * elapsed is the job's time so far. Returns 0 or a negative MF_E* code. */
int mf_caustics_pass(const struct mf_scene *scene, const struct mf_bvh *bvh,
                     const struct mf_engine_options *opt, const struct mf_mlt_setup *setup,
                     int threads, double elapsed, struct mf_engine_prep *prep);

/* The plan's item for the pass: on, off and why (sds: the scene
 * analysis), or left out by AUTO for its cost. */
void mf_caustics_note(struct mf_plan *plan, const struct mf_engine_options *opt,
                      const struct mf_sds_report *sds);

#endif
