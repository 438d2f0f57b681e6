#include "engine/report.h"

#include <jansson.h>
#include <math.h>
#include <stdio.h>

#include "base/error.h"

const char *mf_report_stop_name(enum mf_engine_stop s)
{
    switch (s) {
    case MF_STOP_MUTATIONS:
        return "mutation budget";
    case MF_STOP_TIME:
        return "time budget";
    case MF_STOP_CONVERGED:
        return "converged";
    case MF_STOP_NO_LIGHT:
        return "no light reaches the camera";
    }
    return "unknown";
}

int mf_report_thin_class(const struct mf_engine_result *r)
{
    double total = r->pool_stats.b;
    int worst = -1;
    for (int k = 0; k < r->classes && total > 0.0; k++)
        if (r->class_b[k] >= MF_REPORT_THIN_SHARE * total && r->class_ess[k] > 0.0 &&
            r->class_ess[k] < MF_REPORT_THIN_ESS &&
            (worst < 0 || r->class_ess[k] < r->class_ess[worst]))
            worst = k;
    return worst;
}

const char *mf_report_estimate_note(const struct mf_engine_result *r)
{
    if (r->est_relmse < 0.0)
        return "no chain group delivered before the budget ended: no estimate";
    if (!r->conv_valid)
        return "fewer than 4 batches: no R-hat or ESS yet";
    if (r->conv.batches < MF_REPORT_MATURE_BATCHES)
        return "fewer than 8 batches: R-hat and ESS cannot yet catch groups that do not mix";
    if (r->conv.flagged > 0)
        return "tiles are flagged: their groups do not mix";
    if (mf_report_thin_class(r) >= 0)
        return "a depth class's b* rests on too few pool samples: where its light is, the "
               "image's scale is not yet known";
    if (r->est_top_share > MF_REPORT_TOP_SHARE)
        return "one pixel holds most of the estimate: its true value is not yet known from its "
               "neighbours, so the estimate may be far off (mostly too high)";
    return NULL;
}

int mf_report_flag_sentence(const struct mf_engine_result *r, char *out, size_t n)
{
    if (n > 0)
        out[0] = '\0';
    if (!r->conv_valid || r->conv.flagged <= 0 || r->conv.flags_kept <= 0)
        return 0;
    const struct mf_conv_flag *f = &r->conv.flags[0];
    const char *why = f->by_rhat && f->by_ess ? "R-hat and ESS" : f->by_rhat ? "R-hat" : "ESS";
    snprintf(out, n,
             "%d tile%s not mixing between groups (worst: pixels %d,%d %dx%d, flagged by %s: "
             "R-hat %.3g against a bound of %.3g, bulk ESS %.0f, tail ESS %.0f); their error bars "
             "are not yet trustworthy",
             r->conv.flagged, r->conv.flagged == 1 ? "" : "s", f->x, f->y, f->width, f->height, why,
             f->rhat, r->conv.rhat_bound, f->ess_bulk, f->ess_tail);
    return r->conv.flagged;
}

static double ratio(uint64_t a, uint64_t b)
{
    return b ? (double)a / (double)b : 0.0;
}

static json_t *pool_json(const struct mf_pool *p)
{
    return json_pack("{s:I, s:I, s:f, s:f, s:f, s:f, s:f, s:f, s:f, s:f, s:i}", "samples",
                     (json_int_t)p->total, "pilot_samples", (json_int_t)p->pilot_total, "b", p->b,
                     "b_se", p->se, "b_rel_se", p->b > 0 ? p->se / p->b : 0.0, "weight_cov", p->cov,
                     "weight_ess", p->ess, "max_share", p->max_share, "zero_fraction",
                     p->zero_fraction, "seconds", p->seconds, "tail_depth", p->tail_depth);
}

static json_t *trace_json(const struct mf_engine_result *r)
{
    json_t *a = json_array();
    for (size_t i = 0; i < r->trace_count; i++) {
        const struct mf_engine_trace *t = &r->trace[i];
        json_t *o = json_pack("{s:f, s:I, s:f, s:f, s:f}", "seconds", t->seconds, "mutations",
                              (json_int_t)t->mutations, "est_relmse", t->est_relmse, "max_rhat",
                              t->max_rhat, "b_rel_se", t->b_rel_se);
        if (t->true_relmse >= 0) {
            json_object_set_new(o, "true_relmse", json_real(t->true_relmse));
            json_object_set_new(o, "true_mse", json_real(t->true_mse));
            json_object_set_new(o, "true_smape", json_real(t->true_smape));
        }
        json_array_append_new(a, o);
    }
    return a;
}

static json_t *groups_json(const struct mf_engine_result *r)
{
    json_t *a = json_array();
    double worst = 0.0;
    for (int g = 0; g < r->groups; g++) {
        json_array_append_new(a, json_real(r->group_rel_rms[g]));
        worst = fmax(worst, r->group_rel_rms[g]);
    }
    return json_pack("{s:o, s:f, s:s}", "tile_rel_rms_per_group", a, "worst", worst, "meaning",
                     "RMS over tiles of (group image - merged image) / merged image");
}

static json_t *farm_json(const struct mf_report_farm *f)
{
    json_t *ws = json_array();
    for (int i = 0; i < f->worker_count; i++)
        json_array_append_new(ws,
                              json_pack("{s:s, s:I, s:f}", "name", f->workers[i].name, "mutations",
                                        (json_int_t)f->workers[i].mutations, "mutations_per_second",
                                        f->workers[i].mutations_per_second));
    json_t *o =
        json_pack("{s:s, s:o, s:I, s:I, s:I, s:f}", "job", f->job, "workers", ws, "leases_issued",
                  (json_int_t)f->leases_issued, "leases_reissued", (json_int_t)f->leases_reissued,
                  "leases_moved", (json_int_t)f->leases_moved, "max_reissue_delay_seconds",
                  f->max_reissue_delay);
    json_object_set_new(o, "leases_split", json_integer((json_int_t)f->leases_split));
    json_object_set_new(o, "leases", json_integer((json_int_t)f->leases));
    json_object_set_new(o, "deltas_applied", json_integer((json_int_t)f->deltas_applied));
    json_object_set_new(o, "stale_deltas_rejected", json_integer((json_int_t)f->stale_deltas));
    json_object_set_new(o, "duplicate_deltas_ignored",
                        json_integer((json_int_t)f->duplicate_deltas));
    json_object_set_new(o, "unknown_lease_deltas", json_integer((json_int_t)f->unknown_deltas));
    json_object_set_new(o, "malformed_deltas", json_integer((json_int_t)f->malformed_deltas));
    json_object_set_new(o, "deltas_in_memory", json_integer((json_int_t)f->deltas_in_memory));
    json_object_set_new(o, "restarts", json_integer(f->restarts));
    json_object_set_new(o, "lost_mutations_estimate", json_real(f->lost_mutations));
    json_object_set_new(
        o, "chains",
        json_pack("{s:I, s:I, s:I, s:I}", "handed_back", (json_int_t)f->chains_handed_back,
                  "handbacks_refused", (json_int_t)f->handbacks_refused, "continued",
                  (json_int_t)f->chains_continued, "from_pool", (json_int_t)f->chains_from_pool));
    return o;
}

/* JSON has no infinity: an error that cannot be estimated (a group that
 * never delivered, in a job whose budget ended first) is null. */
static json_t *finite_or_null(double v)
{
    return isfinite(v) ? json_real(v) : json_null();
}

/* An error estimate: null also where none was made (-1: no chain
 * delivered before the budget ended). */
static json_t *estimate_or_null(double v)
{
    return v >= 0.0 ? finite_or_null(v) : json_null();
}

int mf_report_write(const char *path, const char *scene, const struct mf_engine_options *opt,
                    const struct mf_engine_result *r, const struct mf_report_farm *farm)
{
    double cs = r->chain_seconds > 0 ? r->chain_seconds : 1e-9;
    json_t *root = json_pack(
        "{s:s, s:s, s:s, s:I, s:i, s:i, s:f, s:I, s:f, s:f, s:o}", "scene", scene, "algorithm",
        opt->kind == MF_MLT_MMLT ? "mmlt" : "pssmlt", "stop", mf_report_stop_name(r->stop), "seed",
        (json_int_t)opt->seed, "chains", r->chains, "groups", r->groups, "seconds", r->seconds,
        "mutations", (json_int_t)r->mutations, "mutations_per_second", (double)r->mutations / cs,
        "mutations_per_pixel", (double)r->mutations / ((double)r->width * r->height),
        "est_rel_error", estimate_or_null(r->rel_error));
    if (root == NULL)
        return MF_ENOMEM;
    json_t *pool = pool_json(&r->pool_stats);
    if (opt->kind == MF_MLT_MMLT && r->classes > 0) {
        json_t *per = json_array();
        int tail = r->pool_stats.tail_depth;
        for (int k = 0; k < r->classes; k++) /* a tail class's b = 0 is not "no light" */
            json_array_append_new(per, json_pack("{s:i, s:f, s:f, s:f, s:b}", "depth",
                                                 r->class_depth[k], "b", r->class_b[k], "b_se",
                                                 r->class_se[k], "ess", r->class_ess[k], "tail",
                                                 tail > 0 && r->class_depth[k] >= tail));
        json_object_set_new(pool, "per_depth", per);
    }
    json_object_set_new(root, "pool", pool);
    json_object_set_new(root, "acceptance",
                        json_pack("{s:f, s:f, s:f}", "small",
                                  ratio(r->small_accepted, r->small_proposed), "large",
                                  ratio(r->large_accepted, r->large_proposed), "all",
                                  ratio(r->small_accepted + r->large_accepted,
                                        r->small_proposed + r->large_proposed)));
    struct mf_pss_options def;
    mf_pss_options_init(&def);
    int gauss = opt->pss.kernel == MF_PSS_GAUSSIAN;
    json_object_set_new(
        root, "small_steps",
        json_pack("{s:s, s:f, s:f, s:f, s:f}", "kernel", gauss ? "gaussian" : "kelemen", "scale",
                  gauss ? (double)(opt->pss.sigma / def.sigma) : (double)(opt->pss.s2 / def.s2),
                  "s1", (double)opt->pss.s1, "s2", (double)opt->pss.s2, "p_large",
                  (double)opt->pss.p_large));
    json_object_set_new(root, "estimators",
                        json_pack("{s:s, s:f, s:f, s:f, s:f}", "separate_pass",
                                  opt->separate_direct
                                      ? "emitters seen directly and direct light (path tracing)"
                                  : opt->separate_emitters ? "emitters seen directly (path tracing)"
                                                           : "none",
                                  "separate_pass_share", r->direct_share, "separate_pass_seconds",
                                  r->direct_seconds, "pool_seconds", r->pool_seconds,
                                  "chain_seconds", r->chain_seconds));
    json_t *est = json_object_get(root, "estimators");
    json_object_set_new(est, "statistics_seconds", json_real(r->stats_seconds));
    json_object_set_new(est, "separate_pass_samples", json_integer((json_int_t)r->direct_samples));
    json_object_set_new(est, "separate_pass_refined_pixels",
                        json_integer((json_int_t)r->direct_refined));
    json_object_set_new(est, "separate_pass_variance_in_estimate",
                        json_boolean(!r->direct_var_unknown));
    if (r->caustic_on) {
        const struct mf_caustic_result *c = &r->caustic;
        json_t *cp =
            json_pack("{s:i, s:I, s:I, s:f, s:f, s:f, s:f, s:f}", "iterations", c->iterations,
                      "photons", (json_int_t)c->photons, "stored", (json_int_t)c->stored,
                      "radius_first", c->radius0, "radius_last", c->radius_last, "seconds",
                      c->seconds, "mean_luminance", c->mean, "mean_luminance_se", c->mean_se);
        json_object_set_new(cp, "round_seconds", json_real(c->round_seconds));
        json_object_set_new(cp, "first_round_seconds", json_real(c->first_round_seconds));
        json_object_set_new(cp, "round_cpu_seconds", json_real(c->round_cpu_seconds));
        if (c->planned_round_seconds > 0.0)
            json_object_set_new(
                cp, "plan",
                json_pack("{s:f, s:f, s:f, s:f, s:i}", "seconds", c->planned_seconds,
                          "round_seconds", c->planned_round_seconds, "round_cpu_seconds",
                          c->planned_round_cpu_seconds, "first_round_extra_seconds",
                          c->planned_setup_seconds, "iterations", c->planned_iterations));
        json_object_set_new(cp, "noise_rel_error", json_real(sqrt(c->noise_relmse)));
        json_object_set_new(cp, "bias_bound_rel_error", json_real(sqrt(c->bias_relmse)));
        json_object_set_new(cp, "meaning",
                            json_string("progressive photon mapping of the paths seen and lit "
                                        "through smooth surfaces, added to the image; noise "
                                        "from its 8 groups, the bias bound per tile from its "
                                        "estimates at r and r / sqrt(2); both, in quadrature, "
                                        "are in est_rel_error and the stop rule"));
        json_object_set_new(est, "caustic_pass", cp);
    }
    json_t *tech = json_array();
    for (int i = 0; i < r->plan.count; i++) {
        const struct mf_plan_item *it = &r->plan.item[i];
        json_array_append_new(
            tech, json_pack("{s:s, s:b, s:s}", "name", it->name, "used", it->used, "why", it->why));
    }
    json_object_set_new(root, "techniques", tech);
    json_object_set_new(root, "groups", groups_json(r));
    json_object_set_new(
        root, "image",
        json_pack(
            "{s:f, s:f, s:s}", "mean_luminance", r->image_mean, "mean_luminance_se",
            r->image_mean_se, "se_meaning",
            "between chain groups, with se(b*) and the separate pass's batches in quadrature"));
    if (!r->conv_valid)
        json_object_set_new(root, "convergence",
                            json_pack("{s:s, s:o}", "note",
                                      "fewer than 4 rounds: no R-hat or ESS yet", "est_relmse",
                                      estimate_or_null(r->est_relmse)));
    else
        json_object_set_new(
            root, "convergence",
            json_pack("{s:f, s:f, s:f, s:f, s:f, s:f, s:i, s:i, s:o}", "max_rhat_bulk",
                      r->conv.max_rhat_bulk, "max_rhat_tail", r->conv.max_rhat_tail, "max_rhat",
                      r->conv.max_rhat, "min_ess_bulk", r->conv.min_ess_bulk, "min_ess_tail",
                      r->conv.min_ess_tail, "median_ess_bulk", r->conv.median_ess_bulk,
                      "worst_tile", r->conv.worst_tile, "batches", r->conv.batches, "est_relmse",
                      estimate_or_null(r->est_relmse)));
    {
        /* The estimate's own standard error, and whether it can be trusted
         * yet: R-hat and ESS have had enough batches (8) to catch groups
         * that do not mix, and no tile was flagged. Below that the number
         * is printed, but said to be not yet reliable. */
        json_t *conv = json_object_get(root, "convergence");
        json_object_set_new(conv, "est_relmse_se",
                            isfinite(r->est_relmse_se) ? json_real(r->est_relmse_se) : json_null());
        json_object_set_new(conv, "est_top_pixel_share", json_real(r->est_top_share));
        json_t *before = r->look_pixels > 0 && isfinite(r->est_relmse_unlooked)
                             ? json_real(r->est_relmse_unlooked)
                             : json_null();
        json_object_set_new(conv, "second_look",
                            json_pack("{s:i, s:i, s:f, s:o}", "pixels", r->look_pixels, "known",
                                      r->look_known, "seconds", r->look_seconds,
                                      "est_relmse_before", before));
        const char *note = mf_report_estimate_note(r);
        json_object_set_new(conv, "estimate_mature", json_boolean(note == NULL));
        if (note)
            json_object_set_new(conv, "estimate_not_reliable", json_string(note));
    }
    if (r->conv_valid) {
        json_t *conv = json_object_get(root, "convergence");
        json_t *flags = json_array();
        for (int i = 0; i < r->conv.flags_kept; i++) {
            const struct mf_conv_flag *f = &r->conv.flags[i];
            const char *why = f->by_rhat && f->by_ess ? "rhat and ess"
                              : f->by_rhat            ? "rhat"
                                                      : "ess";
            json_array_append_new(
                flags, json_pack("{s:i, s:[i, i, i, i], s:f, s:f, s:f, s:s}", "tile", f->tile,
                                 "pixels", f->x, f->y, f->width, f->height, "rhat", f->rhat,
                                 "ess_bulk", f->ess_bulk, "ess_tail", f->ess_tail, "why", why));
        }
        json_object_set_new(conv, "worst_ess_tile", json_integer(r->conv.worst_ess_tile));
        json_object_set_new(conv, "flag_rhat_bound", json_real(r->conv.rhat_bound));
        json_object_set_new(conv, "flag_alpha", json_real(MF_CONV_FLAG_ALPHA));
        json_object_set_new(conv, "flagged_tiles", json_integer(r->conv.flagged));
        json_object_set_new(conv, "flagged", flags);
    }
    json_object_set_new(root, "counts",
                        json_pack("{s:I, s:I, s:I, s:I}", "nonfinite_proposals",
                                  (json_int_t)r->nonfinite, "nonfinite_splats",
                                  (json_int_t)r->film_nonfinite, "replay_mismatches",
                                  (json_int_t)r->replay_mismatches, "reseeded_chains",
                                  (json_int_t)r->reseeded_chains));
    json_object_set_new(root, "trace", trace_json(r));
    if (farm)
        json_object_set_new(root, "farm", farm_json(farm));
    char tmp[4096];
    snprintf(tmp, sizeof(tmp), "%s.tmp", path);
    int rc = json_dump_file(root, tmp, JSON_INDENT(2) | JSON_REAL_PRECISION(8));
    json_decref(root);
    if (rc != 0 || rename(tmp, path) != 0) {
        remove(tmp);
        return MF_EIO;
    }
    return 0;
}
