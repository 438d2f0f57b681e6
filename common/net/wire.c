/* Owns the name tables' lookups and the two conversions each way. */
#include "net/wire.h"

#include <stdio.h>
#include <string.h>

#include "base/error.h"

struct name_row {
    int value;
    const char *name;
};

static const char *name_of(const struct name_row *t, size_t n, int value)
{
    for (size_t i = 0; i < n; i++)
        if (t[i].value == value)
            return t[i].name;
    return NULL;
}

static int value_of(const struct name_row *t, size_t n, const char *name, int *value)
{
    for (size_t i = 0; name && i < n; i++)
        if (strcmp(t[i].name, name) == 0) {
            *value = t[i].value;
            return 0;
        }
    return MF_EINVAL;
}

#define MF_WIRE_ROW(value, name) {(int)(value), name},
#define MF_WIRE_STOP_ROW(value, name, message) {(int)(value), name},
#define MF_WIRE_LOOKUPS(kind, type, rows)                                                          \
    static const struct name_row kind##_rows[] = {rows};                                           \
    const char *mf_wire_##kind##_name(type v)                                                      \
    {                                                                                              \
        return name_of(kind##_rows, sizeof(kind##_rows) / sizeof(kind##_rows[0]), (int)v);         \
    }                                                                                              \
    int mf_wire_##kind##_parse(const char *name, type *out)                                        \
    {                                                                                              \
        int v = 0;                                                                                 \
        int rc = value_of(kind##_rows, sizeof(kind##_rows) / sizeof(kind##_rows[0]), name, &v);    \
        if (rc == 0)                                                                               \
            *out = (type)v;                                                                        \
        return rc;                                                                                 \
    }

MF_WIRE_LOOKUPS(algo, enum mf_algo, MF_WIRE_ALGOS(MF_WIRE_ROW))
MF_WIRE_LOOKUPS(kind, enum mf_mlt_kind, MF_WIRE_KINDS(MF_WIRE_ROW))
MF_WIRE_LOOKUPS(kernel, enum mf_pss_kernel, MF_WIRE_KERNELS(MF_WIRE_ROW))
MF_WIRE_LOOKUPS(mis, enum mf_mis, MF_WIRE_MIS(MF_WIRE_ROW))
MF_WIRE_LOOKUPS(sampler, enum mf_sampler_kind, MF_WIRE_SAMPLERS(MF_WIRE_ROW))
MF_WIRE_LOOKUPS(caustics, enum mf_caustics, MF_WIRE_CAUSTICS(MF_WIRE_ROW))
MF_WIRE_LOOKUPS(job_state, enum mf_wire_job_state, MF_WIRE_JOB_STATES(MF_WIRE_ROW))
MF_WIRE_LOOKUPS(stop, enum mf_engine_stop, MF_WIRE_STOPS(MF_WIRE_STOP_ROW))

const char *mf_wire_stop_message(enum mf_engine_stop v)
{
#define MF_WIRE_MESSAGE_ROW(value, name, message) {(int)(value), message},
    static const struct name_row rows[] = {MF_WIRE_STOPS(MF_WIRE_MESSAGE_ROW)};
#undef MF_WIRE_MESSAGE_ROW
    return name_of(rows, sizeof(rows) / sizeof(rows[0]), (int)v);
}

int mf_wire_job_state_ended(const char *name)
{
    enum mf_wire_job_state s = MF_WIRE_JOB_QUEUED;
    return mf_wire_job_state_parse(name, &s) == 0 && s >= MF_WIRE_JOB_DONE;
}

int mf_wire_job_state_is(const char *name, enum mf_wire_job_state s)
{
    enum mf_wire_job_state got = MF_WIRE_JOB_QUEUED;
    return mf_wire_job_state_parse(name, &got) == 0 && got == s;
}

void mf_wire_setup_to_msg(Metrofarm__V1__RenderSetup *rs, const struct mf_mlt_setup *s)
{
    rs->kind = (uint32_t)s->kind;
    rs->max_depth = s->max_depth;
    rs->min_depth = s->min_depth;
    rs->rr_depth = s->rr_depth;
    rs->mis = (uint32_t)s->mis;
    rs->width = (uint32_t)s->width;
    rs->height = (uint32_t)s->height;
    rs->seed = s->seed;
    rs->p_large = (double)s->pss.p_large;
    rs->kernel = (uint32_t)s->pss.kernel;
    rs->s_min = (double)s->pss.s1;
    rs->s_max = (double)s->pss.s2;
    rs->sigma = (double)s->pss.sigma;
    rs->skip_s0 = s->skip_s0;
    rs->caustic_pass = s->caustic_pass;
}

void mf_wire_setup_from_msg(struct mf_mlt_setup *s, const Metrofarm__V1__RenderSetup *rs)
{
    s->kind = rs->kind == 1 ? MF_MLT_MMLT : MF_MLT_PSSMLT;
    s->max_depth = rs->max_depth;
    s->min_depth = rs->min_depth;
    s->rr_depth = rs->rr_depth;
    s->mis = (enum mf_mis)(rs->mis <= 2 ? rs->mis : 0);
    s->width = (int)rs->width;
    s->height = (int)rs->height;
    s->seed = rs->seed;
    mf_pss_options_init(&s->pss);
    s->pss.p_large = (float)rs->p_large;
    s->pss.kernel = (enum mf_pss_kernel)rs->kernel;
    s->pss.s1 = (float)rs->s_min;
    s->pss.s2 = (float)rs->s_max;
    s->pss.sigma = (float)rs->sigma;
    s->skip_s0 = rs->skip_s0;
    s->caustic_pass = rs->caustic_pass;
}

void mf_wire_options_to_msg(Metrofarm__V1__JobOptions *o, const struct mf_engine_options *e,
                            int width, int height)
{
    o->algo = (char *)mf_wire_kind_name(e->kind);
    o->time_budget = e->time_budget;
    o->target_rel_error = e->target_rel_error;
    o->mutations_per_pixel = e->mutations_per_pixel;
    o->chains = (uint32_t)e->chains;
    o->groups = (uint32_t)e->groups;
    o->seed = e->seed;
    o->max_depth = e->max_depth;
    o->width = (uint32_t)width;
    o->height = (uint32_t)height;
    o->pool_size = e->pool.size;
    o->p_large = (double)e->pss.p_large;
    o->kernel = (char *)mf_wire_kernel_name(e->pss.kernel);
    o->chains_see_emitters = !e->separate_emitters;
    o->separate_direct = e->separate_direct;
    o->mis = (char *)mf_wire_mis_name(e->mis == MF_MIS_BALANCE ? MF_MIS_BALANCE : MF_MIS_POWER);
    o->rhat_max = e->rhat_max;
    o->keep_all = e->keep_all;
    o->caustics = (uint32_t)e->caustics;
    struct mf_pss_options def;
    mf_pss_options_init(&def);
    o->step_scale = e->pss.kernel == MF_PSS_GAUSSIAN ? (double)(e->pss.sigma / def.sigma)
                                                     : (double)(e->pss.s2 / def.s2);
}

int mf_wire_options_from_msg(struct mf_engine_options *e, const Metrofarm__V1__JobOptions *o,
                             char *why, size_t n)
{
    mf_engine_options_init(e);
    e->kind = MF_MLT_PSSMLT; /* no name, or an empty one */
    if (o->algo != NULL && o->algo[0] != '\0' && mf_wire_kind_parse(o->algo, &e->kind) < 0) {
        snprintf(why, n, "algo '%s': the farm renders pssmlt or mmlt", o->algo);
        return MF_EINVAL;
    }
    e->time_budget = o->time_budget;
    e->target_rel_error = o->target_rel_error;
    e->mutations_per_pixel = o->mutations_per_pixel;
    if (o->groups)
        e->groups = (int)o->groups;
    e->chains = (int)o->chains;
    e->seed = o->seed;
    e->max_depth = o->max_depth > 0 ? o->max_depth : -1;
    e->pool.size = (size_t)o->pool_size;
    if (o->p_large > 0 && o->p_large <= 1)
        e->pss.p_large = (float)o->p_large;
    mf_wire_kernel_parse(o->kernel, &e->pss.kernel);
    mf_wire_mis_parse(o->mis, &e->mis);
    e->separate_emitters = !o->chains_see_emitters;
    e->separate_direct = o->separate_direct;
    if (o->rhat_max > 1.0)
        e->rhat_max = o->rhat_max;
    e->keep_all = o->keep_all;
    if (o->caustics > MF_CAUSTICS_OFF) {
        snprintf(why, n, "caustics %u: expected 0 (auto), 1 (on) or 2 (off)", o->caustics);
        return MF_EINVAL;
    }
    e->caustics = (enum mf_caustics)o->caustics;
    if (o->step_scale != 0.0 &&
        !(o->step_scale >= MF_PSS_STEP_SCALE_MIN && o->step_scale <= MF_PSS_STEP_SCALE_MAX)) {
        snprintf(why, n,
                 "step_scale %g: expected 0 (the default) or a number " MF_PSS_STEP_SCALE_RANGE,
                 o->step_scale);
        return MF_EINVAL;
    }
    mf_pss_scale_steps(&e->pss, o->step_scale > 0.0 ? (float)o->step_scale : 1.0f);
    return 0;
}

void mf_wire_chain_state_to_msg(Metrofarm__V1__ChainState *m, Metrofarm__V1__PssStream *streams,
                                Metrofarm__V1__PssStream **ptrs, const struct mf_chain_state *s)
{
    metrofarm__v1__chain_state__init(m);
    m->id = s->id;
    m->rng_state = s->rng_state;
    m->rng_inc = s->rng_inc;
    m->iteration = s->iteration;
    m->last_large = s->last_large;
    m->mutations = s->mutations;
    m->target = s->target;
    for (int i = 0; i < MF_STREAM_COUNT; i++) {
        metrofarm__v1__pss_stream__init(&streams[i]);
        streams[i].n_value = streams[i].n_modified = s->count[i];
        streams[i].value = s->value[i];
        streams[i].modified = s->modified[i];
        ptrs[i] = &streams[i];
    }
    m->n_streams = MF_STREAM_COUNT;
    m->streams = ptrs;
}

int mf_wire_chain_state_from_msg(struct mf_chain_state *s, const Metrofarm__V1__ChainState *m,
                                 char *why, size_t n)
{
    memset(s, 0, sizeof(*s));
    if (m->n_streams != MF_STREAM_COUNT) {
        snprintf(why, n, "it has %zu sample streams, not %d", m->n_streams, MF_STREAM_COUNT);
        return MF_EPROTO;
    }
    for (int i = 0; i < MF_STREAM_COUNT; i++) {
        const Metrofarm__V1__PssStream *st = m->streams[i];
        if (st->n_value != st->n_modified) {
            snprintf(why, n, "stream %d has %zu coordinates but %zu stamps", i, st->n_value,
                     st->n_modified);
            return MF_EPROTO;
        }
        s->count[i] = st->n_value;
        s->value[i] = st->value;
        s->modified[i] = st->modified;
    }
    s->id = m->id;
    s->rng_state = m->rng_state;
    s->rng_inc = m->rng_inc;
    s->iteration = m->iteration;
    s->last_large = m->last_large;
    s->mutations = m->mutations;
    s->target = m->target;
    return mf_chain_state_check(s, why, n);
}
