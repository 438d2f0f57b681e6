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
#include "render/sds.h"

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

/* Records whether the caustic pass (render/caustic.h) runs, and why, with
 * what the scene analysis found that it carries (render/sds.h). */
void mf_plan_note_caustics(struct mf_plan *plan, int used, enum mf_sds_finding found);

/* Records that AUTO left the caustic pass out for its cost: one round's
 * camera side (measured, seconds) is more than its share of the time
 * budget. */
void mf_plan_note_caustics_left_out(struct mf_plan *plan, double camera, double share);

/* Records the tail pass (engine/tail.h): the depths from..to it path
 * traced because the pool's pilot found them too thin (their part of the
 * pilot's light: pilot_share), its share of a time budget (0: none), its
 * samples a pixel, its mean luminance with its standard error, its
 * seconds and its camera samples in all. */
void mf_plan_note_tail(struct mf_plan *plan, int from, int to, double pilot_share,
                       double budget_share, double spp, double mean, double se, double seconds,
                       uint64_t samples);
/* The caustic pass's photons per iteration under a time budget: a round
 * costs camera + photon * N seconds for N photons per group, and the
 * first one setup seconds more (measured: render/caustic.h,
 * mf_caustic_measure). N is `most` when a round fits in a fifth of the
 * pass's `seconds`; otherwise it is cut (down to a whole photon) until it
 * fits, but never below the count whose cost equals the camera side's
 * (up to a whole photon; nor below MF_PLAN_MIN_PHOTONS): below it a round
 * is mostly camera rays, so fewer photons save little time and cost the
 * estimate its density (its bias bound grows). Pure: the same costs give
 * the same answer. */
#define MF_PLAN_ROUND_PART 0.2
#define MF_PLAN_MIN_PHOTONS 1000.0

enum mf_plan_photons {
    MF_PLAN_PHOTONS_FIT,  /* all of them: a round fits */
    MF_PLAN_PHOTONS_KEPT, /* all of them: they cost no more than the camera side */
    MF_PLAN_PHOTONS_CUT,  /* cut until a round fits */
    MF_PLAN_PHOTONS_FLOOR /* cut to the camera side's cost; a round still does not fit */
};

struct mf_plan_caustic {
    uint64_t photons; /* per group and iteration */
    double round;     /* a round's estimated seconds with them */
    int iterations;   /* rounds expected: ceil((seconds - setup) / round), 1 ... max_iterations */
    enum mf_plan_photons why;
};

void mf_plan_caustic_photons(double camera, double photon, double setup, double seconds,
                             uint64_t most, int max_iterations, struct mf_plan_caustic *out);

struct mf_caustic_cost;

/* Records how the caustic pass was sized for a time budget: the measured
 * round, the photons chosen and why, and the rounds expected. */
void mf_plan_note_caustic_size(struct mf_plan *plan, const struct mf_caustic_cost *cost,
                               const struct mf_plan_caustic *pc, double seconds, uint64_t most);

/* 1 when a camera ray can hit an emitter: some emitter faces the pinhole
 * (or emits on both sides) and its projection overlaps the frame.
 * Conservative: occlusion is not considered, and an emitter reaching
 * behind the pinhole's plane counts as visible. */
int mf_plan_emitter_in_frame(const struct mf_scene *scene);

#endif
