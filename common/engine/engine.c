#include "engine/engine.h"

#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/clock.h"
#include "base/error.h"
#include "base/fanout.h"
#include "base/log.h"
#include "base/rng.h"
#include "engine/caustics.h"
#include "engine/direct.h"
#include "engine/look.h"
#include "engine/stop.h"
#include "engine/tail.h"
#include "render/runner.h"
#include "render/sds.h"

/* Each on its own cache lines: the counters a thread bumps on every ray and
 * every mutation must not share a line with another thread's (measured:
 * without this, two threads ran MMLT at 0.70x the per-thread rate of one). */
struct worker_slot {
    _Alignas(64) struct mf_mlt_worker w;
};
struct chain_slot {
    _Alignas(64) struct mf_chain c;
};

struct job {
    const struct mf_scene *scene;
    const struct mf_engine_options *opt;
    struct mf_mlt_setup setup;
    int threads, chains, groups;
    struct worker_slot *workers;
    struct mf_mlt_worker **worker_ptrs; /* for the pool */
    struct chain_slot *chain;
    struct mf_film *film; /* one per group */
    pthread_mutex_t *lock;
    uint64_t *group_mutations;
    /* The separate pass (added to the chains' image), the pool and the
     * caustic pass's error, borrowed while the chains run. */
    const struct mf_engine_prep *prep;
    uint64_t pool_rays, pool_embree_ticks; /* worker counters after the pool */
    /* The current round. */
    atomic_int next;
    atomic_int error;
    atomic_uint_fast64_t thread_ticks;
    uint64_t per_chain;
};

/* The most of a time budget the seed pool (pilot and pool proper) takes,
 * so that the chains get at least the rest; its error target usually stops
 * it far sooner. Unbounded, the pool took 4-17 s of a 4-s job on deep
 * scenes (max depth 65, classroom). A smaller share (0.15 was tried) suits
 * large films, whose error is the chains', but leaves small ones with a b*
 * error of ~9 % at 5 s (the farm test's 32x32 box under load), where the
 * pool's error is most of the total. */
#define POOL_SHARE 0.5

struct round_arg {
    struct job *job;
    int worker;
};

void mf_engine_options_init(struct mf_engine_options *opt)
{
    memset(opt, 0, sizeof(*opt));
    opt->kind = MF_MLT_PSSMLT;
    opt->groups = 16;
    opt->max_depth = opt->rr_depth = -1;
    opt->mis = MF_MIS_POWER;
    mf_pss_options_init(&opt->pss);
    mf_pool_options_init(&opt->pool);
    opt->separate_emitters = 1;
    opt->direct_spp = 16;
    opt->rhat_max = 1.01;
    opt->tile = 16;
}

static void *on_round_start(void *arg)
{
    struct round_arg *ra = arg;
    struct job *j = ra->job;
    uint64_t t0 = mf_bvh_ticks();
    for (;;) {
        int k = atomic_fetch_add(&j->next, 1);
        if (k >= j->chains || atomic_load(&j->error) != 0)
            break;
        int g = k % j->groups;
        pthread_mutex_lock(&j->lock[g]);
        int rc = mf_chain_run(&j->chain[k].c, &j->workers[ra->worker].w, &j->setup, j->per_chain,
                              &j->film[g]);
        j->group_mutations[g] += j->per_chain;
        pthread_mutex_unlock(&j->lock[g]);
        if (rc < 0)
            atomic_store(&j->error, rc);
    }
    atomic_fetch_add(&j->thread_ticks, mf_bvh_ticks() - t0);
    return NULL;
}

/* Every chain advances per_chain mutations; a chain's segments never
 * overlap, so its trajectory does not depend on which thread runs it. */
static int run_round(struct job *j, uint64_t per_chain)
{
    atomic_store(&j->next, 0);
    j->per_chain = per_chain;
    struct round_arg args[MF_FANOUT_MAX];
    int n = j->threads < MF_FANOUT_MAX ? j->threads : MF_FANOUT_MAX;
    for (int t = 0; t < n; t++)
        args[t] = (struct round_arg){j, t};
    mf_fan_out(n, on_round_start, args, sizeof(args[0]));
    return atomic_load(&j->error);
}

/* Flattens the pool into one weight per sample as it enters b*. */
static double *flat_weights(const struct mf_pool *p)
{
    double *w = malloc(p->total * sizeof(double));
    if (w == NULL)
        return NULL;
    size_t o = 0;
    for (int k = 0; k < p->classes; k++)
        for (size_t i = 0; i < p->cls[k].count; i++)
            w[o++] = (double)p->cls[k].w[i] / (double)p->cls[k].count;
    return w;
}

static void locate(const struct mf_pool *p, uint64_t flat, int *cls, uint64_t *index)
{
    int k = 0;
    while (k + 1 < p->classes && flat >= p->cls[k].count) {
        flat -= p->cls[k].count;
        k++;
    }
    *cls = k;
    *index = flat;
}

/* One pool index drawn in proportion to weight, from u in [0, 1). */
static uint64_t draw_one(const double *w, size_t n, double u)
{
    uint64_t out;
    if (mf_pool_resample(w, n, 1, u, &out) < 0)
        return 0;
    return out;
}

/* Systematic resampling of the pool into chain starts, each checked by
 * replaying it: a start that does not reproduce its pool weight is never
 * used, another index is drawn for it instead. */
static int seed_chains(const struct mf_mlt_setup *setup, struct mf_mlt_worker *w, uint64_t seed,
                       struct mf_engine_prep *prep)
{
    const struct mf_pool *p = &prep->pool;
    double *wts = flat_weights(p);
    uint64_t *idx = malloc((size_t)prep->chains * sizeof(uint64_t));
    int rc = (wts && idx) ? 0 : MF_ENOMEM;
    struct mf_rng r;
    mf_rng_seed(&r, seed, 0x5eedu);
    if (rc == 0)
        rc = mf_pool_resample(wts, p->total, (size_t)prep->chains, mf_rng_next_double(&r), idx);
    struct mf_chain probe;
    memset(&probe, 0, sizeof(probe));
    for (int k = 0; k < prep->chains && rc >= 0; k++) {
        uint64_t flat = idx[k];
        for (int attempt = 0; attempt < 8; attempt++) {
            int cls;
            uint64_t i;
            locate(p, flat, &cls, &i);
            uint64_t key = p->cls[cls].first + i;
            prep->seeds[k] = (struct mf_engine_seed){key, p->cls[cls].depth, p->cls[cls].w[i]};
            rc = mf_chain_start(&probe, w, setup, (uint64_t)k, key, p->cls[cls].depth,
                                p->cls[cls].w[i]);
            if (rc <= 0)
                break;
            prep->replay_mismatches++;
            if (attempt == 0)
                prep->reseeded_chains++;
            flat = draw_one(wts, p->total, mf_rng_next_double(&r));
            rc = 0;
        }
    }
    mf_chain_close(&probe);
    free(wts);
    free(idx);
    return rc < 0 ? rc : 0;
}

void mf_engine_setup(const struct mf_scene *scene, const struct mf_engine_options *opt,
                     struct mf_mlt_setup *s)
{
    memset(s, 0, sizeof(*s));
    s->kind = opt->kind;
    s->max_depth = opt->max_depth >= 0 ? opt->max_depth : scene->integrator.max_depth;
    s->rr_depth = opt->rr_depth >= 0 ? opt->rr_depth : scene->integrator.rr_depth;
    s->min_depth = opt->separate_direct ? 2 : (opt->separate_emitters ? 1 : 0);
    s->mis = opt->mis;
    s->pss = opt->pss;
    s->width = scene->camera.width;
    s->height = scene->camera.height;
    s->seed = opt->seed;
    s->inject_nonfinite = opt->inject_nonfinite;
    s->skip_s0 = !opt->keep_all && !mf_scene_has_hittable_light(scene);
    s->caustic_pass = opt->caustics == MF_CAUSTICS_ON;
    if (s->min_depth > s->max_depth)
        s->min_depth = s->max_depth;
}

int mf_engine_prepare(const struct mf_scene *scene, const struct mf_bvh *bvh,
                      const struct mf_engine_options *opt, struct mf_mlt_worker *const *workers,
                      int threads, struct mf_engine_prep *prep)
{
    double t0 = mf_clock_now();
    memset(prep, 0, sizeof(*prep));
    prep->width = scene->camera.width;
    prep->height = scene->camera.height;
    prep->groups = opt->groups;
    prep->chains = opt->chains > 0 ? opt->chains : 16 * opt->groups;
    size_t n = (size_t)prep->width * (size_t)prep->height * 3;
    prep->direct = calloc(n, sizeof(float));
    prep->direct_var = calloc(n / 3, sizeof(float));
    prep->seeds = calloc((size_t)prep->chains, sizeof(*prep->seeds));
    if (prep->direct == NULL || prep->direct_var == NULL || prep->seeds == NULL) {
        mf_engine_prep_close(prep);
        return MF_ENOMEM;
    }
    int rc = 0;
    mf_plan_make(scene, opt, &prep->plan);
    struct mf_sds_report sds;
    mf_sds_analyze(scene, bvh, &sds);
    char missing[MF_PLAN_WHY];
    int caustics = opt->caustics == MF_CAUSTICS_ON;
    if (!caustics)
        mf_sds_describe(scene, &sds,
                        opt->kind == MF_MLT_MMLT ? "MMLT over BDPT" : "PSSMLT over BDPT", missing,
                        sizeof(missing));
    else
        missing[0] = '\0';
    mf_plan_note_missing(&prep->plan, missing);
    mf_caustics_note(&prep->plan, opt, &sds);
    if (prep->plan.separate_pass)
        rc = mf_direct_pass(scene, bvh, opt, threads, prep);
    struct mf_mlt_setup setup;
    mf_engine_setup(scene, opt, &setup);
    prep->direct_seconds = mf_clock_now() - t0;
    if (rc == 0) {
        struct mf_pool_options po = opt->pool;
        po.threads = threads;
        if (prep->plan.lean_pool) {
            /* A bigger job deserves a smaller b* error: a share of a time
             * budget for the pool, and a third of a target error. */
            if (opt->time_budget > 0) {
                po.seconds = 0.03 * opt->time_budget;
                po.budget = POOL_SHARE * opt->time_budget;
            }
            if (opt->target_rel_error > 0)
                po.rel_error = fmin(po.rel_error, opt->target_rel_error / 3.0);
            /* Not for a job with only a target error: the tail pass's
             * variance is fixed once it has run, and the chains could not
             * take the job's error below it. */
            po.tail = opt->kind == MF_MLT_MMLT && po.size == 0 &&
                      (opt->time_budget > 0 || opt->mutations_per_pixel > 0);
        } else {
            /* Sizing as it was before the pool stopped at its target. */
            po.pilot = 8192;
            po.min = 50000;
        }
        rc = mf_pool_build(&prep->pool, &setup, workers, &po);
    }
    if (rc == 0 && prep->pool.tail_depth > 0)
        rc = mf_tail_pass(scene, bvh, opt, &setup, threads, prep);
    if (rc == 0 && prep->pool.b > 0.0) {
        prep->scale_rel2 = malloc((size_t)prep->width * (size_t)prep->height * sizeof(float));
        if (prep->scale_rel2 == NULL)
            rc = MF_ENOMEM;
        else
            mf_pool_scale_rel2(&prep->pool, prep->width, prep->height, prep->scale_rel2);
    }
    if (rc == 0 && caustics)
        rc = mf_caustics_pass(scene, bvh, opt, &setup, threads, mf_clock_now() - t0, prep);
    if (rc == 0 && prep->pool.b > 0.0)
        rc = seed_chains(&setup, workers[0], opt->seed, prep);
    if (rc < 0)
        mf_engine_prep_close(prep);
    return rc;
}

void mf_engine_prep_close(struct mf_engine_prep *prep)
{
    free(prep->direct);
    free(prep->scale_rel2);
    free(prep->look_mean);
    free(prep->look_var);
    free(prep->direct_var);
    free(prep->seeds);
    mf_pool_close(&prep->pool);
    memset(prep, 0, sizeof(*prep));
}

static int job_init(struct job *j, const struct mf_scene *scene, const struct mf_bvh *bvh,
                    const struct mf_engine_options *opt)
{
    memset(j, 0, sizeof(*j));
    j->scene = scene;
    j->opt = opt;
    j->threads = opt->threads > 0 ? opt->threads : mf_runner_cpu_count();
    j->groups = opt->groups;
    j->chains = opt->chains > 0 ? opt->chains : 16 * opt->groups;
    struct mf_mlt_setup *s = &j->setup;
    mf_engine_setup(scene, opt, s);
    j->workers = aligned_alloc(64, (size_t)j->threads * sizeof(*j->workers));
    j->worker_ptrs = calloc((size_t)j->threads, sizeof(*j->worker_ptrs));
    j->chain = aligned_alloc(64, (size_t)j->chains * sizeof(*j->chain));
    if (j->workers)
        memset(j->workers, 0, (size_t)j->threads * sizeof(*j->workers));
    if (j->chain)
        memset(j->chain, 0, (size_t)j->chains * sizeof(*j->chain));
    j->film = calloc((size_t)j->groups, sizeof(*j->film));
    j->lock = calloc((size_t)j->groups, sizeof(*j->lock));
    j->group_mutations = calloc((size_t)j->groups, sizeof(uint64_t));
    if (!j->workers || !j->worker_ptrs || !j->chain || !j->film || !j->lock || !j->group_mutations)
        return MF_ENOMEM;
    for (int t = 0; t < j->threads; t++) {
        int rc = mf_mlt_worker_init(&j->workers[t].w, s, scene, bvh);
        if (rc < 0)
            return rc;
        j->workers[t].w.ctx.stats.profile = opt->profile;
        j->worker_ptrs[t] = &j->workers[t].w;
    }
    for (int g = 0; g < j->groups; g++) {
        int rc = mf_film_init(&j->film[g], s->width, s->height);
        if (rc < 0)
            return rc;
        pthread_mutex_init(&j->lock[g], NULL);
    }
    return 0;
}

static void job_close(struct job *j)
{
    if (j->workers)
        for (int t = 0; t < j->threads; t++)
            mf_mlt_worker_close(&j->workers[t].w);
    if (j->chain)
        for (int k = 0; k < j->chains; k++)
            mf_chain_close(&j->chain[k].c);
    if (j->film)
        for (int g = 0; g < j->groups; g++) {
            mf_film_close(&j->film[g]);
            pthread_mutex_destroy(&j->lock[g]);
        }
    free(j->workers);
    free(j->worker_ptrs);
    free(j->chain);
    free(j->film);
    free(j->lock);
    free(j->group_mutations);
}

static uint64_t total_mutations(const struct job *j)
{
    uint64_t n = 0;
    for (int g = 0; g < j->groups; g++)
        n += j->group_mutations[g];
    return n;
}

/* The groups' film sums, as the statistics take them (groups <= 256). */
static void group_films(const struct job *j, const double **films)
{
    for (int g = 0; g < j->groups; g++)
        films[g] = j->film[g].rgb;
}

static int add_trace(struct mf_engine_result *res, const struct mf_engine_trace *t)
{
    if (mf_array_reserve((void **)&res->trace, &res->trace_cap, res->trace_count + 1,
                         sizeof(*res->trace)) < 0)
        return MF_ENOMEM;
    res->trace[res->trace_count++] = *t;
    return 0;
}

/* The R-hat diagnosis of a round's batch, on a thread of its own while the
 * next round renders: it reads only the tile series (no film), and with
 * many batches it is most of the statistics (64 batches at 1024x1024:
 * about 0.2 s for 4096 tiles), time in which the other render threads
 * waited. The stop rule meanwhile takes the diagnosis of the round before
 * only while the error target is not met: once it is, the stop waits for
 * the round's own diagnosis; the trace's R-hat is each round's own,
 * filled in when its diagnosis is done. */
struct diag_async {
    const struct mf_conv *conv;
    struct mf_conv_summary s;
    int rc;
    int pending;     /* a diagnosis not yet taken */
    int threaded;    /* on d->thread (else it ran at once: no thread to be had) */
    size_t trace_at; /* the trace point it belongs to */
    pthread_t thread;
};

static void *on_diagnose(void *arg)
{
    struct diag_async *d = arg;
    d->rc = mf_conv_diagnose(d->conv, &d->s);
    return NULL;
}

/* Waits for the diagnosis under way and takes it into res. */
static void diag_join(struct diag_async *d, struct mf_engine_result *res)
{
    if (!d->pending)
        return;
    if (d->threaded)
        pthread_join(d->thread, NULL);
    d->pending = 0;
    res->conv_valid = d->rc == 0;
    if (res->conv_valid)
        res->conv = d->s;
    if (d->trace_at < res->trace_count)
        res->trace[d->trace_at].max_rhat = res->conv_valid ? res->conv.max_rhat : -1.0;
}

static void diag_start(struct diag_async *d, const struct mf_conv *conv,
                       const struct mf_engine_result *res)
{
    d->conv = conv;
    d->trace_at = res->trace_count - 1;
    d->pending = 1;
    d->threaded = pthread_create(&d->thread, NULL, on_diagnose, d) == 0;
    if (!d->threaded)
        on_diagnose(d);
}

/* After a round: the batch, the error estimate, the trace point and the
 * stop decision; the batch's diagnosis starts on its own thread (d).
 * Returns 1 to stop. */
static int after_round(struct job *j, struct mf_conv *conv, double t0, struct mf_engine_result *res,
                       struct diag_async *d)
{
    const struct mf_engine_options *opt = j->opt;
    size_t pixels = (size_t)j->setup.width * (size_t)j->setup.height;
    const double *films[256];
    group_films(j, films);
    diag_join(d, res); /* the batch below changes the series it reads */
    mf_conv_add_batch(conv, films, j->group_mutations);
    struct mf_stop_error e;
    mf_stop_measure(films, j->group_mutations, j->groups, j->prep, res->image, NULL, j->threads,
                    &e);
    res->est_relmse = e.est_relmse;
    res->est_top_share = e.est_top_share;
    res->rel_error = e.rel_error;
    struct mf_engine_trace t = {.seconds = mf_clock_now() - t0,
                                .mutations = total_mutations(j),
                                .est_relmse = res->est_relmse,
                                .max_rhat = -1.0, /* this batch's, once diagnosed */
                                .b_rel_se = e.b_rel_se,
                                .true_relmse = -1.0,
                                .true_mse = -1.0,
                                .true_smape = -1.0};
    if (opt->reference) {
        struct mf_conv_metrics m;
        for (size_t i = 0; i < 3 * pixels; i++)
            res->image[i] += j->prep->direct[i];
        mf_conv_compare(res->image, opt->reference, pixels, &m);
        t.true_relmse = m.relmse;
        t.true_mse = m.mse;
        t.true_smape = m.smape;
    }
    if (add_trace(res, &t) < 0)
        return -1;
    double rhat = res->conv_valid ? res->conv.max_rhat : -1.0; /* the round before's */
    if (opt->on_round)
        opt->on_round(opt->user, opt, t.seconds, t.mutations, res->rel_error, rhat);
    struct mf_stop_state st = {t.seconds,       t.mutations,    pixels,
                               res->conv_valid, res->rel_error, res->conv.max_rhat};
    int stop = mf_stop_check(opt, &st, &res->stop);
    diag_start(d, conv, res);
    if (opt->target_rel_error > 0 && res->rel_error <= opt->target_rel_error &&
        (stop == 0 || res->stop == MF_STOP_CONVERGED)) {
        /* The error is met: whether the job has converged is this batch's
         * R-hat's to say, not the round before's, so it is waited for. */
        diag_join(d, res);
        st.estimate_valid = res->conv_valid;
        st.max_rhat = res->conv.max_rhat;
        stop = mf_stop_check(opt, &st, &res->stop);
    }
    return stop;
}

/* Mutations per chain for the next round: rounds of about a second (one
 * statistics update each), adjusted every round from the last one's
 * rendering time, and trimmed to what a mutation budget has left. On a
 * large film the statistics cost more than a second's rendering (R-hat
 * per tile, the error estimate: at 1024x1024 they took several times the
 * round), so a round is made at least 30 times as long as the statistics'
 * wait took (about 3 % of the time: mf_stop_stats_period, the farm's
 * rule too), but no
 * longer than an eighth of a time budget (a run keeps about 8 batches for
 * R-hat), growing up to 64-fold a round while they dominate, and never
 * longer than what a time budget has left, since a round is not
 * interrupted. Rounds of 9 times the wait (about 10 %) were the rule
 * before; the waits' share stayed there however cheap the statistics got. */
static uint64_t next_segment(const struct job *j, uint64_t per, double render_seconds,
                             double stats_seconds, double elapsed)
{
    const struct mf_engine_options *opt = j->opt;
    if (opt->segment) {
        per = opt->segment;
    } else {
        double rate = (double)per / fmax(render_seconds, 1e-6); /* per chain per second */
        double target = mf_stop_stats_period(stats_seconds, 1.0);
        if (opt->time_budget > 0.0)
            target = fmin(target, fmax(1.0, opt->time_budget / 8.0));
        double grow = stats_seconds > render_seconds ? 64.0 : 4.0;
        double next = (double)per * fmin(fmax(target / fmax(render_seconds, 1e-6), 0.5), grow);
        if (opt->time_budget > 0.0) {
            double left = opt->time_budget - elapsed - stats_seconds;
            next = fmin(next, fmax(rate * left, 1.0));
        }
        per = (uint64_t)fmax(1.0, fmin(next, 1e7));
    }
    if (opt->mutations_per_pixel > 0) {
        size_t pixels = (size_t)j->setup.width * (size_t)j->setup.height;
        double budget = opt->mutations_per_pixel * (double)pixels;
        uint64_t cap = mf_stop_segment_cap(opt, pixels, j->chains);
        if (opt->segment == 0 && per > cap)
            per = cap;
        double left = budget - (double)total_mutations(j);
        uint64_t need = (uint64_t)ceil(fmax(left, 0.0) / j->chains);
        if (need < per)
            per = need > 0 ? need : 1;
    }
    return per;
}

static int run_chains(struct job *j, double t0, struct mf_engine_result *res)
{
    struct mf_conv conv;
    int rc = mf_conv_init(&conv, j->groups, j->setup.width, j->setup.height, j->opt->tile, 64);
    if (rc < 0)
        return rc;
    uint64_t segment = next_segment(j, 32, 1.0, 0.0, 0.0);
    struct diag_async diag = {.pending = 0};
    for (;;) {
        double r0 = mf_clock_now();
        if ((rc = run_round(j, segment)) < 0)
            break;
        double r1 = mf_clock_now();
        int stop = after_round(j, &conv, t0, res, &diag);
        double r2 = mf_clock_now();
        res->stats_seconds += r2 - r1;
        if (stop != 0) {
            rc = stop < 0 ? MF_ENOMEM : 0;
            break;
        }
        segment = next_segment(j, segment, r1 - r0, r2 - r1, r2 - t0);
    }
    /* The last batch's diagnosis is the result's. */
    double r3 = mf_clock_now();
    diag_join(&diag, res);
    res->stats_seconds += mf_clock_now() - r3;
    mf_conv_close(&conv);
    return rc;
}

/* The second look (engine/look.h) at the pixels whose error terms rest
 * most on a window of neighbours, for the final measure. One that fails
 * costs the estimate its help, not the render its chains. */
static void second_look(struct job *j, const struct mf_bvh *bvh, struct mf_engine_prep *prep,
                        struct mf_engine_result *res)
{
    const double *films[256];
    group_films(j, films);
    struct mf_look_result look;
    int rc = mf_look_take(films, j->group_mutations, j->groups, j->scene, bvh, j->opt, &j->setup,
                          j->threads, MF_LOOK_SHARE * res->chain_seconds, prep, &look);
    if (rc < 0)
        mf_log_warn("the second look failed (%s); the error estimate keeps its window "
                    "denominators",
                    mf_strerror(rc));
    mf_look_report(&look, res);
}

static void finish(struct job *j, struct mf_engine_result *res)
{
    size_t pixels = (size_t)j->setup.width * (size_t)j->setup.height;
    const double *films[256];
    group_films(j, films);
    mf_engine_chain_image(res, films, j->group_mutations, j->groups, j->opt->tile, j->prep);
    for (size_t i = 0; i < 3 * pixels; i++)
        res->image[i] += j->prep->direct[i];
    for (int k = 0; k < j->chains; k++) {
        const struct mf_chain *c = &j->chain[k].c;
        res->small_proposed += c->small_proposed;
        res->small_accepted += c->small_accepted;
        res->large_proposed += c->large_proposed;
        res->large_accepted += c->large_accepted;
        res->nonfinite += c->nonfinite;
    }
    for (int g = 0; g < j->groups; g++)
        res->film_nonfinite += j->film[g].nonfinite;
    res->mutations = total_mutations(j);
    /* Worker counters include the pool's rays: report the chains' alone. */
    for (int t = 0; t < j->threads; t++) {
        res->rays += j->workers[t].w.ctx.stats.rays;
        res->embree_ticks += j->workers[t].w.ctx.stats.embree_ticks;
    }
    res->rays -= j->pool_rays;
    res->embree_ticks -= j->pool_embree_ticks;
    res->thread_ticks = atomic_load(&j->thread_ticks);
}

static int alloc_result(struct mf_engine_result *res, const struct mf_scene *scene, int groups)
{
    memset(res, 0, sizeof(*res));
    res->est_relmse_unlooked = NAN;
    res->width = scene->camera.width;
    res->height = scene->camera.height;
    size_t n = (size_t)res->width * (size_t)res->height * 3;
    res->image = calloc(n, sizeof(float));
    res->stderr_rgb = calloc(n, sizeof(float));
    res->group_rel_rms = calloc((size_t)groups, sizeof(double));
    return res->image && res->stderr_rgb && res->group_rel_rms ? 0 : MF_ENOMEM;
}

void mf_engine_image_mean(struct mf_engine_result *res, const double *const *films,
                          const uint64_t *mutations, int groups, double scale,
                          const struct mf_pool *pool, double direct_mean, double direct_mean_se)
{
    size_t pixels = (size_t)res->width * (size_t)res->height;
    double se, m = mf_conv_mean(films, mutations, groups, pixels, scale, &se);
    double brel = pool->b > 0 ? pool->se / pool->b : 0.0;
    res->image_mean = m + direct_mean;
    res->image_mean_se = sqrt(se * se + m * m * brel * brel + direct_mean_se * direct_mean_se);
}

void mf_engine_chain_image(struct mf_engine_result *res, const double *const *films,
                           const uint64_t *mutations, int groups, int tile,
                           const struct mf_engine_prep *prep)
{
    size_t pixels = (size_t)res->width * (size_t)res->height;
    const struct mf_pool *pool = &prep->pool;
    const float *direct = prep->direct;
    double scale = (double)pixels * pool->b;
    struct mf_stop_error e;
    mf_stop_measure(films, mutations, groups, prep, res->image, res->stderr_rgb, 1, &e);
    res->est_relmse = e.est_relmse;
    res->est_relmse_se = e.est_relmse_se;
    res->est_top_share = e.est_top_share;
    res->rel_error = e.rel_error;
    double chain_mean = 0.0, direct_mean = 0.0;
    for (size_t i = 0; i < pixels; i++) {
        const float *a = res->image + 3 * i, *d = direct + 3 * i;
        chain_mean += 0.2126 * (double)a[0] + 0.7152 * (double)a[1] + 0.0722 * (double)a[2];
        direct_mean += 0.2126 * (double)d[0] + 0.7152 * (double)d[1] + 0.0722 * (double)d[2];
    }
    res->direct_share = direct_mean / fmax(chain_mean + direct_mean, 1e-300);
    mf_engine_image_mean(res, films, mutations, groups, scale, pool, direct_mean / (double)pixels,
                         prep->direct_mean_se);
    mf_conv_group_agreement(films, mutations, groups, res->width, res->height, tile, scale,
                            res->group_rel_rms);
}

int mf_engine_result_set_pool(struct mf_engine_result *res, const struct mf_pool *pool)
{
    struct mf_pool summary = *pool;
    summary.cls = NULL;
    summary.classes = 0;
    res->pool_stats = summary;
    res->pool_seconds = pool->seconds;
    /* Called again (the farm sets it when chains start and when the job
     * ends): the earlier copy goes. */
    free(res->class_depth);
    free(res->class_b);
    free(res->class_se);
    free(res->class_ess);
    res->class_depth = NULL;
    res->class_b = res->class_se = res->class_ess = NULL;
    res->classes = 0;
    if (pool->classes == 0)
        return 0;
    res->class_depth = calloc((size_t)pool->classes, sizeof(int));
    res->class_b = calloc((size_t)pool->classes, sizeof(double));
    res->class_se = calloc((size_t)pool->classes, sizeof(double));
    res->class_ess = calloc((size_t)pool->classes, sizeof(double));
    if (!res->class_depth || !res->class_b || !res->class_se || !res->class_ess)
        return MF_ENOMEM;
    res->classes = pool->classes;
    for (int k = 0; k < pool->classes; k++) {
        res->class_depth[k] = pool->cls[k].depth;
        res->class_b[k] = pool->cls[k].b;
        res->class_se[k] = pool->cls[k].se;
        res->class_ess[k] = pool->cls[k].ess;
    }
    return 0;
}

static int start_chains(struct job *j, const struct mf_engine_prep *prep)
{
    for (int k = 0; k < j->chains; k++) {
        const struct mf_engine_seed *sd = &prep->seeds[k];
        int rc = mf_chain_start(&j->chain[k].c, &j->workers[0].w, &j->setup, (uint64_t)k,
                                sd->pool_index, sd->depth, sd->weight);
        if (rc < 0)
            return rc;
    }
    return 0;
}

int mf_engine_render(const struct mf_scene *scene, const struct mf_bvh *bvh,
                     const struct mf_engine_options *opt, struct mf_engine_result *res)
{
    if (opt->groups < 2 || opt->groups > 256 || opt->chains < 0 ||
        (opt->chains > 0 && opt->chains < opt->groups) ||
        !(opt->mutations_per_pixel > 0 || opt->time_budget > 0 || opt->target_rel_error > 0))
        return MF_EINVAL;
    double t0 = mf_clock_now();
    struct mf_engine_options resolved = *opt;
    mf_engine_caustics_resolve(scene, bvh, &resolved);
    opt = &resolved;
    struct job j;
    int rc = job_init(&j, scene, bvh, opt);
    if (rc == 0)
        rc = alloc_result(res, scene, j.groups);
    res->chains = j.chains;
    res->groups = j.groups;
    size_t n = (size_t)res->width * (size_t)res->height * 3;
    struct mf_engine_prep prep;
    memset(&prep, 0, sizeof(prep));
    if (rc == 0)
        rc = mf_engine_prepare(scene, bvh, opt, j.worker_ptrs, j.threads, &prep);
    res->direct_seconds = prep.direct_seconds;
    res->direct_samples = prep.direct_samples;
    res->direct_refined = prep.direct_refined;
    res->direct_var_unknown = prep.direct_var == NULL;
    res->plan = prep.plan;
    res->caustic_on = prep.caustic_on;
    res->caustic = prep.caustic;
    if (rc == 0)
        rc = mf_engine_result_set_pool(res, &prep.pool);
    if (rc == 0 && !(prep.pool.b > 0.0)) {
        /* Nothing for the chains: the image is the direct pass alone. */
        res->stop = MF_STOP_NO_LIGHT;
        memcpy(res->image, prep.direct, n * sizeof(float));
        double sum = 0.0;
        for (size_t i = 0; i < n; i += 3)
            sum += 0.2126 * (double)prep.direct[i] + 0.7152 * (double)prep.direct[i + 1] +
                   0.0722 * (double)prep.direct[i + 2];
        res->image_mean = sum / (double)(n / 3);
        res->image_mean_se = prep.direct_mean_se;
        struct mf_stop_error e;
        mf_stop_measure(NULL, NULL, 0, &prep, NULL, NULL, 1, &e);
        res->est_relmse = e.est_relmse;
        res->est_relmse_se = e.est_relmse_se; /* NAN: the report writes null */
        res->est_top_share = e.est_top_share;
        res->rel_error = e.rel_error;
    } else if (rc == 0) {
        for (int t = 0; t < j.threads; t++) {
            j.pool_rays += j.workers[t].w.ctx.stats.rays;
            j.pool_embree_ticks += j.workers[t].w.ctx.stats.embree_ticks;
        }
        res->replay_mismatches = prep.replay_mismatches;
        res->reseeded_chains = prep.reseeded_chains;
        rc = start_chains(&j, &prep);
        double c0 = mf_clock_now();
        j.prep = &prep;
        if (rc == 0)
            rc = run_chains(&j, t0, res);
        res->chain_seconds = mf_clock_now() - c0;
        if (rc == 0)
            second_look(&j, bvh, &prep, res);
        if (rc == 0)
            finish(&j, res);
    }
    mf_engine_prep_close(&prep);
    job_close(&j);
    res->seconds = mf_clock_now() - t0;
    if (rc < 0)
        mf_engine_result_close(res);
    return rc;
}

void mf_engine_result_close(struct mf_engine_result *res)
{
    free(res->image);
    free(res->stderr_rgb);
    free(res->group_rel_rms);
    free(res->class_depth);
    free(res->class_b);
    free(res->class_se);
    free(res->class_ess);
    free(res->trace);
    memset(res, 0, sizeof(*res));
}
