#include "render/pss.h"

#include <math.h>
#include <pthread.h>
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

void mf_pss_scale_steps(struct mf_pss_options *opt, float k)
{
    struct mf_pss_options def;
    mf_pss_options_init(&def);
    opt->s1 = def.s1 * k;
    opt->s2 = def.s2 * k;
    opt->sigma = def.sigma * k;
}

static float wrap01(float v)
{
    v -= floorf(v);
    /* floorf can leave exactly 1 for tiny negative v. */
    return v < 1.0f ? v : 0.0f;
}

static float on_next_pss(struct mf_sampler *self, enum mf_stream stream);
static void on_next_n_pss(struct mf_sampler *self, enum mf_stream stream, float *u, int n);
static void on_next_used_pss(struct mf_sampler *self, enum mf_stream stream, float *u, int n,
                             unsigned used);

static float exp2_neg(float y);

/* The default kernel's step sizes over s2: 2^-(4 (i + 1/2) / n) for i < n
 * = MF_PSS_KELEMEN_SIZES, log-uniform between s1 = s2 / 16 and s2 (each
 * the middle of its n-th of the log range, so the sizes' log is uniform
 * over the range to within 1/(2n) of it). A step takes one of them from
 * its draw's low bits, independent of the point, as the computed size
 * was, so the kernel stays symmetric; looking the size up takes a load
 * and a multiply where the polynomial took about 25 instructions (a small
 * step reads it once for every coordinate it moves). Filled once, from
 * exp2_neg (no library call, so every machine of a farm has the same
 * sizes). */
static float kelemen_sizes[MF_PSS_KELEMEN_SIZES];
static pthread_once_t kelemen_once = PTHREAD_ONCE_INIT;

static void fill_kelemen_sizes(void)
{
    for (int i = 0; i < MF_PSS_KELEMEN_SIZES; i++)
        kelemen_sizes[i] = exp2_neg(4.0f * ((float)i + 0.5f) / (float)MF_PSS_KELEMEN_SIZES);
}

void mf_pss_init(struct mf_pss *pss, const struct mf_pss_options *opt, uint64_t key)
{
    memset(pss, 0, sizeof(*pss));
    pss->base.next = on_next_pss;
    pss->base.next_n = on_next_n_pss;
    pss->base.next_used = on_next_used_pss;
    pss->opt = *opt;
    float ratio = log2f(opt->s2 / opt->s1);
    pss->step_scale = ratio * 0x1p-24f;
    pss->fast_kelemen = opt->s1 > 0.0f && opt->s1 < 1.0f && opt->s2 > 0.0f && opt->s2 < 1.0f &&
                        ratio >= 0.0f && ratio < 100.0f;
    if (pss->fast_kelemen && fabsf(ratio - 4.0f) < 1e-6f) {
        pthread_once(&kelemen_once, fill_kelemen_sizes);
        pss->kelemen_sizes = kelemen_sizes;
    }
    mf_rng_seed(&pss->rng, key, 0x9e55u);
}

void mf_pss_close(struct mf_pss *pss)
{
    for (int i = 0; i < MF_STREAM_COUNT; i++)
        free(pss->s[i].x);
    memset(pss, 0, sizeof(*pss));
}

int mf_pss_load_stream(struct mf_pss *pss, enum mf_stream stream, const float *value,
                       const uint64_t *modified, size_t n)
{
    struct mf_pss_stream *st = &pss->s[stream];
    if (mf_array_reserve_lines((void **)&st->x, &st->cap, n, sizeof(*st->x)) < 0)
        return MF_ENOMEM;
    for (size_t i = 0; i < n; i++)
        st->x[i] = (struct mf_pss_coord){value[i], value[i], modified[i], modified[i]};
    st->size = n;
    st->next = st->high = 0;
    return 0;
}

void mf_pss_reseed(struct mf_pss *pss, uint64_t key)
{
    mf_rng_seed(&pss->rng, key, 0x9e56u);
}

void mf_pss_rewind(struct mf_pss *pss)
{
    for (int i = 0; i < MF_STREAM_COUNT; i++) {
        struct mf_pss_stream *st = &pss->s[i];
        if (st->next > st->high)
            st->high = st->next;
        st->next = 0;
    }
}

static struct mf_pss_coord *coord_at(struct mf_pss *pss, enum mf_stream stream, size_t idx)
{
    struct mf_pss_stream *st = &pss->s[stream];
    if (idx >= st->size) {
        if (mf_array_reserve_lines((void **)&st->x, &st->cap, idx + 1, sizeof(*st->x)) < 0)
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

/* 2^-y for 0 <= y < 125 from its bits: with n the integer part of y and
 * g = 1 - (y - n) in (0, 1], 2^-y = 2^-(n + 1) 2^g; the power of two goes
 * into the exponent field, 2^g through a degree-6 polynomial (interpolating
 * at Chebyshev nodes of [0, 1]; relative error below 1e-7, about one float
 * rounding), so no library call is made. */
static float exp2_neg(float y)
{
    int n = (int)y;
    float g = 1.0f - (y - (float)n);
    float p = 0.000218657849f;
    p = p * g + 0.00123913318f;
    p = p * g + 0.00968418643f;
    p = p * g + 0.0554806292f;
    p = p * g + 0.240230456f;
    p = p * g + 0.693146944f;
    p = p * g + 1.0f;
    uint32_t bits = (uint32_t)(126 - n) << 23;
    float scale;
    memcpy(&scale, &bits, sizeof(scale));
    return p * scale;
}

/* Kelemen's step: a size d = s2 (s1 / s2)^w = s2 2^-(w log2(s2 / s1)) with
 * w uniform (log-uniform between s1 and s2), in a direction chosen with
 * probability 1/2. One 32-bit draw gives both: its top bit the direction,
 * its low 24 bits w, or with the default ratio (sizes, kelemen_sizes) its
 * low 10 bits one of 1024 log-uniform sizes. Size and direction are
 * independent, so a step and its reverse (the same size, the other way)
 * are equally likely from any point of the circle: the kernel is
 * symmetric and needs no correction in the acceptance. This is the fast
 * case (see fast_kelemen), from rng, with step_scale, s2 and sizes as the
 * state holds them. */
static inline float kelemen_step_fast(struct mf_rng *rng, float step_scale, float s2,
                                      const float *sizes, float v)
{
    uint32_t bits = mf_rng_next_u32(rng);
    float d = sizes ? s2 * sizes[bits & (MF_PSS_KELEMEN_SIZES - 1)]
                    : s2 * exp2_neg((float)(bits & 0xffffffu) * step_scale);
    uint32_t db;
    memcpy(&db, &d, sizeof(db));
    db ^= bits & 0x80000000u;
    memcpy(&d, &db, sizeof(d));
    /* |d| < 1, so one wrap at most; v - |d| + 1 can round up to 1. */
    float r = v + d;
    if (r >= 1.0f)
        r -= 1.0f;
    else if (r < 0.0f)
        r += 1.0f;
    return r < 1.0f ? r : 0.0f;
}

static inline float kelemen_step(struct mf_pss *pss, float v)
{
    if (pss->fast_kelemen)
        return kelemen_step_fast(&pss->rng, pss->step_scale, pss->opt.s2, pss->kelemen_sizes, v);
    uint32_t bits = mf_rng_next_u32(&pss->rng);
    float y = (float)(bits & 0xffffffu) * pss->step_scale;
    float d = pss->opt.s2 * exp2f(-y);
    return wrap01(bits >> 31 ? v + d : v - d);
}

static inline float small_step(struct mf_pss *pss, float v)
{
    if (pss->opt.kernel != MF_PSS_GAUSSIAN)
        return kelemen_step(pss, v);
    /* Box-Muller; u2 in (0, 1] keeps the log finite. */
    float u = mf_rng_next_float(&pss->rng);
    float u2 = 1.0f - mf_rng_next_float(&pss->rng);
    float g = sqrtf(-2.0f * logf(u2)) * cosf(2.0f * MF_PI * u);
    return wrap01(v + pss->opt.sigma * g);
}

/* Brings a coordinate up to the current iteration before the path reads it.
 * The current state is the one made in the iteration before this one (a
 * rejection takes its iteration back), and the coordinates its path used
 * are exactly those stamped with that iteration. Those take one small step.
 * Any other coordinate is drawn afresh: the target does not depend on a
 * coordinate the current path does not use, so given the used ones it is
 * uniform, and a Gibbs step may redraw it before the symmetric step. Giving
 * it a small step from where an earlier path left it instead would carry
 * that path's memory back (an image position left behind while the chain
 * ran t = 1 strategies, which read none) and the chain would no longer
 * leave the target invariant. After an accepted large step this is also
 * what refreshes the coordinates it did not read. The stamp set here is
 * what a rejection looks for (mf_pss_reject). */
static inline float read_coord(struct mf_pss *pss, enum mf_stream stream)
{
    struct mf_pss_stream *st = &pss->s[stream];
    size_t idx = st->next++;
    /* Only a new coordinate takes the call that grows the stream. */
    struct mf_pss_coord *c = idx < st->size ? &st->x[idx] : coord_at(pss, stream, idx);
    if (c == NULL) {
        pss->oom = 1;
        return 0.5f;
    }
    if (c->modified == pss->iteration)
        return c->value;
    c->backup = c->value;
    c->backup_modified = c->modified;
    int fresh = pss->large || c->modified + 1 < pss->iteration;
    c->modified = pss->iteration;
    c->value = fresh ? mf_rng_next_float(&pss->rng) : small_step(pss, c->value);
    return c->value;
}

/* A coordinate the path does not use this time is neither mutated nor
 * backed up, as if the path had not reached it (which the lazy mutation
 * already allows for). It is still created in its turn, so that a new
 * state's coordinates are drawn in the same order whatever the path uses:
 * a pool sample replays the same numbers. */
static inline void pass_coord(struct mf_pss *pss, enum mf_stream stream)
{
    struct mf_pss_stream *st = &pss->s[stream];
    size_t idx = st->next++;
    if (idx >= st->size && coord_at(pss, stream, idx) == NULL)
        pss->oom = 1;
}

/* Every case: coordinates created as the path reaches them, either kernel. */
static void next_used_any(struct mf_pss *pss, enum mf_stream stream, float *u, int n, unsigned used)
{
    for (int i = 0; i < n; i++) {
        if (used >> i & 1u) {
            u[i] = read_coord(pss, stream);
        } else {
            pass_coord(pss, stream);
            u[i] = 0.5f;
        }
    }
}

/* The common case: all n coordinates exist and small steps are the fast
 * Kelemen kernel. The same rule as read_coord and the same draws in the
 * same order, with the iteration, the step's constants and the RNG held in
 * locals across the loop (stores to the coordinates would otherwise make
 * the compiler reload them for every coordinate). */
static void on_next_used_pss(struct mf_sampler *self, enum mf_stream stream, float *u, int n,
                             unsigned used)
{
    struct mf_pss *pss = (struct mf_pss *)self;
    struct mf_pss_stream *st = &pss->s[stream];
    if (n > 0 && (st->next + (size_t)n > st->size || !pss->fast_kelemen ||
                  pss->opt.kernel == MF_PSS_GAUSSIAN)) {
        next_used_any(pss, stream, u, n, used);
        return;
    }
    struct mf_pss_coord *x = st->x + st->next;
    st->next += (size_t)n;
    const uint64_t it = pss->iteration;
    const int large = pss->large;
    const float step_scale = pss->step_scale, s2 = pss->opt.s2;
    const float *sizes = pss->kelemen_sizes;
    struct mf_rng rng = pss->rng;
    for (int i = 0; i < n; i++) {
        struct mf_pss_coord *c = &x[i];
        if (!(used >> i & 1u)) {
            u[i] = 0.5f;
        } else if (c->modified == it) {
            u[i] = c->value;
        } else {
            c->backup = c->value;
            c->backup_modified = c->modified;
            int fresh = large || c->modified + 1 < it;
            c->modified = it;
            c->value = fresh ? mf_rng_next_float(&rng)
                             : kelemen_step_fast(&rng, step_scale, s2, sizes, c->value);
            u[i] = c->value;
        }
    }
    pss->rng = rng;
}

/* Through the loop above, so that the coordinate code is inlined once. */
static void on_next_n_pss(struct mf_sampler *self, enum mf_stream stream, float *u, int n)
{
    on_next_used_pss(self, stream, u, n, ~0u);
}

static float on_next_pss(struct mf_sampler *self, enum mf_stream stream)
{
    float u;
    on_next_used_pss(self, stream, &u, 1, 1u);
    return u;
}

int mf_pss_start_iteration(struct mf_pss *pss)
{
    pss->iteration++;
    pss->large = mf_rng_next_float(&pss->rng) < pss->opt.p_large;
    for (int i = 0; i < MF_STREAM_COUNT; i++)
        pss->s[i].high = pss->s[i].next = 0;
    return pss->large;
}

void mf_pss_accept(struct mf_pss *pss)
{
    if (pss->large)
        pss->last_large = pss->iteration;
}

/* The coordinates this iteration changed are exactly those stamped with it
 * (a stamp only takes the iteration's number when read in it, and a
 * rejected iteration's number is reused only after its stamps were put
 * back), all below the furthest any of its evaluations read. */
void mf_pss_reject(struct mf_pss *pss)
{
    for (int i = 0; i < MF_STREAM_COUNT; i++) {
        struct mf_pss_stream *st = &pss->s[i];
        size_t n = st->high > st->next ? st->high : st->next;
        if (n > st->size)
            n = st->size;
        for (size_t j = 0; j < n; j++) {
            struct mf_pss_coord *c = &st->x[j];
            if (c->modified == pss->iteration) {
                c->value = c->backup;
                c->modified = c->backup_modified;
            }
        }
    }
    pss->iteration--;
}
