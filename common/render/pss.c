#include "render/pss.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/error.h"
#include "base/v3.h"

void mf_pss_options_init(struct mf_pss_options *opt)
{
    opt->p_large = 0.3f;
    opt->kernel = MF_PSS_KELEMEN;
    opt->s1 = 1.0f / 1024.0f;
    opt->s2 = 1.0f / 64.0f;
    opt->sigma = 0.01f;
}

static float wrap01(float v)
{
    v -= floorf(v);
    /* floorf can leave exactly 1 for tiny negative v. */
    return v < 1.0f ? v : 0.0f;
}

static float on_next_pss(struct mf_sampler *self, enum mf_stream stream);

void mf_pss_init(struct mf_pss *pss, const struct mf_pss_options *opt, uint64_t key)
{
    memset(pss, 0, sizeof(*pss));
    pss->base.next = on_next_pss;
    pss->opt = *opt;
    pss->log_s_ratio = logf(opt->s2 / opt->s1);
    mf_rng_seed(&pss->rng, key, 0x9e55u);
}

void mf_pss_close(struct mf_pss *pss)
{
    for (int i = 0; i < MF_STREAM_COUNT; i++)
        free(pss->s[i].x);
    free(pss->touched);
    memset(pss, 0, sizeof(*pss));
}

void mf_pss_reseed(struct mf_pss *pss, uint64_t key)
{
    mf_rng_seed(&pss->rng, key, 0x9e56u);
}

void mf_pss_rewind(struct mf_pss *pss)
{
    for (int i = 0; i < MF_STREAM_COUNT; i++)
        pss->s[i].next = 0;
}

static struct mf_pss_coord *coord_at(struct mf_pss *pss, enum mf_stream stream, size_t idx)
{
    struct mf_pss_stream *st = &pss->s[stream];
    if (idx >= st->size) {
        if (mf_array_reserve((void **)&st->x, &st->cap, idx + 1, sizeof(*st->x)) < 0)
            return NULL;
        /* A new coordinate is a uniform number stamped 0, as if set by the
         * start state: read in iteration 0 it is returned as is (replaying
         * the start), read later it is mutated like any other. */
        for (size_t i = st->size; i <= idx; i++) {
            st->x[i].value = mf_rng_next_float(&pss->rng);
            st->x[i].modified = 0;
            st->x[i].backup = st->x[i].value;
            st->x[i].backup_modified = 0;
        }
        st->size = idx + 1;
    }
    return &st->x[idx];
}

int mf_pss_preset(struct mf_pss *pss, enum mf_stream stream, size_t idx, float value)
{
    struct mf_pss_coord *c = coord_at(pss, stream, idx);
    if (c == NULL)
        return MF_ENOMEM;
    c->value = c->backup = wrap01(value);
    return 0;
}

static int remember(struct mf_pss *pss, enum mf_stream stream, size_t idx)
{
    if (pss->touched_count == pss->touched_cap &&
        mf_array_reserve((void **)&pss->touched, &pss->touched_cap, pss->touched_count + 1,
                         sizeof(*pss->touched)) < 0)
        return MF_ENOMEM;
    pss->touched[pss->touched_count++] = ((uint32_t)stream << 28) | (uint32_t)idx;
    return 0;
}

static float small_step(struct mf_pss *pss, float v)
{
    float u = mf_rng_next_float(&pss->rng);
    if (pss->opt.kernel == MF_PSS_GAUSSIAN) {
        /* Box-Muller; u2 in (0, 1] keeps the log finite. */
        float u2 = 1.0f - mf_rng_next_float(&pss->rng);
        float g = sqrtf(-2.0f * logf(u2)) * cosf(2.0f * MF_PI * u);
        return wrap01(v + pss->opt.sigma * g);
    }
    float w = mf_rng_next_float(&pss->rng);
    float d = pss->opt.s2 * expf(-pss->log_s_ratio * w);
    return wrap01(u < 0.5f ? v + d : v - d);
}

/* Brings a coordinate up to the current iteration before the path reads it.
 * A coordinate skipped by several small steps gets one step: each step is
 * symmetric, so the proposal stays symmetric, and coordinates the path does
 * not read cannot change the target. */
static float on_next_pss(struct mf_sampler *self, enum mf_stream stream)
{
    struct mf_pss *pss = (struct mf_pss *)self;
    struct mf_pss_stream *st = &pss->s[stream];
    size_t idx = st->next++;
    if (idx >= (1u << 28)) {
        pss->oom = 1;
        return 0.5f;
    }
    /* Only a new coordinate takes the call that grows the stream. */
    struct mf_pss_coord *c = idx < st->size ? &st->x[idx] : coord_at(pss, stream, idx);
    if (c == NULL) {
        pss->oom = 1;
        return 0.5f;
    }
    if (c->modified == pss->iteration)
        return c->value;
    if (c->modified < pss->last_large) {
        c->value = mf_rng_next_float(&pss->rng);
        c->modified = pss->last_large;
    }
    c->backup = c->value;
    c->backup_modified = c->modified;
    if (remember(pss, stream, idx) < 0)
        pss->oom = 1;
    c->value = pss->large ? mf_rng_next_float(&pss->rng) : small_step(pss, c->value);
    c->modified = pss->iteration;
    return c->value;
}

int mf_pss_start_iteration(struct mf_pss *pss)
{
    pss->iteration++;
    pss->large = mf_rng_next_float(&pss->rng) < pss->opt.p_large;
    pss->touched_count = 0;
    mf_pss_rewind(pss);
    return pss->large;
}

void mf_pss_accept(struct mf_pss *pss)
{
    if (pss->large)
        pss->last_large = pss->iteration;
    pss->touched_count = 0;
}

void mf_pss_reject(struct mf_pss *pss)
{
    for (size_t i = 0; i < pss->touched_count; i++) {
        uint32_t t = pss->touched[i];
        struct mf_pss_coord *c = &pss->s[t >> 28].x[t & ((1u << 28) - 1)];
        c->value = c->backup;
        c->modified = c->backup_modified;
    }
    pss->touched_count = 0;
    pss->iteration--;
}
