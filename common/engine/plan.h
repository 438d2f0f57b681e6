/* What a scene needs. Before rendering, the engine works out which of its
 * techniques can contribute to this scene, leaves out the rest, and says
 * so in the job report ("techniques": used or left out, and why).
 *
 * Everything left out here either cannot change the image (a strategy
 * whose contributions are exactly zero for this scene, a pass with nothing
 * to render) or only stops work past the job's own accuracy target (pool
 * samples beyond the se(b*) goal). --keep-all turns the analysis off; the
 * leave-out tests and bench/bench_leaveout.c compare the two. */
#ifndef MF_ENGINE_PLAN_H
#define MF_ENGINE_PLAN_H

#include "render/scene.h"

enum { MF_PLAN_ITEMS = 16, MF_PLAN_WHY = 400 };

struct mf_plan_item {
    const char *name;
    int used;
    char why[MF_PLAN_WHY];
};

struct mf_plan {
    int separate_pass; /* render the separate pass at all */
    int lean_pool;     /* grow the pool only to the se(b*) target */
    int count;
    struct mf_plan_item item[MF_PLAN_ITEMS];
};

struct mf_engine_options;

/* Analyses scene for a job with these options. */
void mf_plan_make(const struct mf_scene *scene, const struct mf_engine_options *opt,
                  struct mf_plan *plan);

/* Records light the job's algorithm cannot sample (render/sds.h) as an
 * item of the plan: a technique that would be needed and is missing. */
void mf_plan_note_missing(struct mf_plan *plan, const char *sentence);

/* Records whether the caustic pass (render/caustic.h) runs, and why:
 * found is whether the scene analysis found light that needs it. */
void mf_plan_note_caustics(struct mf_plan *plan, int used, int found);

/* 1 when a camera ray can hit an emitter: some emitter faces the pinhole
 * (or emits on both sides) and its projection overlaps the frame.
 * Conservative: occlusion is not considered, and an emitter reaching
 * behind the pinhole's plane counts as visible. */
int mf_plan_emitter_in_frame(const struct mf_scene *scene);

#endif
