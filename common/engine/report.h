/* The JSON report written next to an MCMC render's EXR. Uses jansson. */
#ifndef MF_ENGINE_REPORT_H
#define MF_ENGINE_REPORT_H

#include "engine/engine.h"

/* What a farm job adds: who rendered and how the leases went. */
struct mf_report_worker {
    const char *name;
    uint64_t mutations;
    double mutations_per_second; /* over the job's chain phase */
};

struct mf_report_farm {
    const char *job;
    int worker_count;
    const struct mf_report_worker *workers;
    uint64_t leases_issued, leases_reissued, leases_moved;
    uint64_t leases_split;    /* split in two for a worker that held none */
    uint64_t leases;          /* slices of the groups' chains at the end */
    double max_reissue_delay; /* seconds a silent holder kept a lease before it moved */
    uint64_t deltas_applied, stale_deltas, duplicate_deltas, unknown_deltas, malformed_deltas;
    uint64_t deltas_in_memory; /* of those admitted: films left in memory by the embedded worker */
    int restarts;              /* coordinator restarts the job was resumed after */
    double lost_mutations; /* merged after a checkpoint and lost to those restarts (estimated) */
    /* Chains' states handed back with leases (kept, refused), and chains
     * first run by a holder from a handed-back state or from their pool
     * start ("chains" in the report). */
    uint64_t chains_handed_back, handbacks_refused, chains_continued, chains_from_pool;
};

/* The report's name of a stop reason (its "stop" field), which readers of
 * a report compare with. */
const char *mf_report_stop_name(enum mf_engine_stop s);

/* Batches the diagnostics need before the error estimate counts as mature. */
#define MF_REPORT_MATURE_BATCHES 8

/* A depth class holding at least MF_REPORT_THIN_SHARE of b* whose pool
 * weights have an effective sample size below MF_REPORT_THIN_ESS: its se
 * is then no guide to its error (measured on ../shared/scenes/coffee at
 * 80x100, seed 3, 8 s: depth 10's b* was 0.036 +- 100 % from one sample,
 * 25 times the 0.0014 of a 3.4 M-sample pool). Returns the class with the
 * smallest such ESS, or -1. An ESS of 0 with b* > 0 is unknown (a prep
 * record from before it was kept), not thin. */
#define MF_REPORT_THIN_SHARE 0.01
#define MF_REPORT_THIN_ESS 10.0
int mf_report_thin_class(const struct mf_engine_result *r);

/* An estimate of which one pixel holds more than MF_REPORT_TOP_SHARE is
 * that pixel's term alone: its denominator comes from neighbours that
 * need not resemble it (measured on ../shared/scenes/staircase at 90x160,
 * 8 s of MMLT: one pixel of a one-pixel highlight held 70 % of an
 * estimate 3.3 times the true error). */
#define MF_REPORT_TOP_SHARE 0.5

/* Why the error estimate is not yet reliable (a static string), or NULL
 * when it is: the diagnostics have MF_REPORT_MATURE_BATCHES batches, no
 * tile is flagged, no depth class is thin (mf_report_thin_class) and no
 * single pixel holds more than MF_REPORT_TOP_SHARE of the estimate. */
const char *mf_report_estimate_note(const struct mf_engine_result *r);

/* Which tiles are flagged and why, in one sentence ("3 tiles not mixing
 * between groups (worst: pixels ...)"), into out; returns 0 and writes ""
 * when none is. Used by render's summary and the farm's JobStatus. */
int mf_report_flag_sentence(const struct mf_engine_result *r, char *out, size_t n);

/* Writes the report atomically (temporary file + rename); farm may be
 * NULL for a render in one process. */
int mf_report_write(const char *path, const char *scene, const struct mf_engine_options *opt,
                    const struct mf_engine_result *res, const struct mf_report_farm *farm);

#endif
