#include "render/mlt.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"

int mf_mlt_worker_init(struct mf_mlt_worker *w, const struct mf_mlt_setup *setup,
                       const struct mf_scene *scene, const struct mf_bvh *bvh)
{
    memset(w, 0, sizeof(*w));
    struct mf_bdpt_options o = {.max_depth = setup->max_depth,
                                .min_depth = setup->min_depth,
                                .rr_depth = setup->kind == MF_MLT_MMLT ? 1 << 30 : setup->rr_depth,
                                .mis = setup->mis,
                                .only_s = -1,
                                .only_t = -1,
                                .skip_s0 = setup->skip_s0,
                                .caustic_pass = setup->caustic_pass};
    w->ctx.scene = scene;
    w->ctx.bvh = bvh;
    return mf_bdpt_create(&w->bdpt, &o);
}

void mf_mlt_worker_close(struct mf_mlt_worker *w)
{
    mf_bdpt_destroy(w->bdpt);
    mf_splats_close(&w->prop);
    memset(w, 0, sizeof(*w));
}

float mf_mlt_target(const struct mf_splats *s)
{
    struct mf_rgb sum = mf_rgb(0, 0, 0);
    float biggest = 0.0f;
    for (size_t i = 0; i < s->count; i++) {
        struct mf_rgb v = s->items[i].value;
        if (!mf_rgb_is_finite(v))
            return NAN;
        sum = mf_rgb_add(sum, v);
        /* Finite values here, so plain comparisons give fmaxf's results
         * without its calls. */
        float m = fabsf(v.r) > fabsf(v.g) ? fabsf(v.r) : fabsf(v.g);
        m = m > fabsf(v.b) ? m : fabsf(v.b);
        biggest = biggest > m ? biggest : m;
    }
    float lum = mf_rgb_luminance(sum), floor_lum = 1e-3f * biggest;
    return lum > floor_lum ? lum : floor_lum;
}

float mf_mlt_eval(struct mf_mlt_worker *w, const struct mf_mlt_setup *setup, struct mf_pss *pss,
                  int depth, struct mf_splats *out)
{
    mf_pss_rewind(pss);
    struct mf_sampler *smp = &pss->base;
    float r[2];
    int rc;
    out->count = 0;
    if (setup->kind == MF_MLT_PSSMLT) {
        mf_sampler_next_n(smp, MF_STREAM_CAMERA, r, 2);
        float rx = r[0] * (float)setup->width, ry = r[1] * (float)setup->height;
        rc = mf_bdpt_sample(w->bdpt, &w->ctx, smp, rx, ry, out);
    } else {
        /* The first connection coordinate picks one of depth + 2 strategies
         * (depth + 1 when s = 0 cannot contribute); the chosen one is
         * weighted by that count. */
        int s0 = setup->skip_s0 ? 1 : 0, n = depth + 2 - s0;
        int s = (int)(mf_sampler_next(smp, MF_STREAM_CONNECT) * (float)n);
        s = s0 + (s < n ? s : n - 1);
        int t = depth + 2 - s;
        if (s == 1 && t == 1)
            return 0.0f;
        /* With t = 1 the connection puts the point on the image itself. */
        mf_sampler_next_used(smp, MF_STREAM_CAMERA, r, 2, t > 1 ? 3u : 0u);
        float rx = r[0] * (float)setup->width, ry = r[1] * (float)setup->height;
        rc = mf_bdpt_sample_strategy(w->bdpt, &w->ctx, smp, rx, ry, s, t, out);
        if (rc == 0 && out->count == 1)
            out->items[0].value = mf_rgb_scale(out->items[0].value, (float)n);
    }
    if (rc < 0 || pss->oom) {
        out->count = 0;
        return 0.0f;
    }
    return mf_mlt_target(out);
}

int mf_mlt_pool_state(struct mf_pss *pss, const struct mf_mlt_setup *setup, int depth,
                      uint64_t index)
{
    uint64_t key = mf_rng_hash3(setup->seed, (uint64_t)depth + 1, index);
    mf_pss_init(pss, &setup->pss, key);
    /* R2 sequence (Roberts 2018) with a per-job Cranley-Patterson shift. */
    const double a1 = 0.75487766624669276005, a2 = 0.56984029099805326591;
    struct mf_rng r;
    mf_rng_seed(&r, setup->seed, 0x52u);
    double o1 = mf_rng_next_double(&r), o2 = mf_rng_next_double(&r);
    double x = fmod(o1 + a1 * (double)index, 1.0), y = fmod(o2 + a2 * (double)index, 1.0);
    int rc = mf_pss_preset(pss, MF_STREAM_CAMERA, 0, (float)x);
    if (rc == 0)
        rc = mf_pss_preset(pss, MF_STREAM_CAMERA, 1, (float)y);
    return rc;
}

float mf_mlt_pool_weight(struct mf_mlt_worker *w, const struct mf_mlt_setup *setup,
                         struct mf_pss *pss, int depth, uint64_t index)
{
    if (mf_mlt_pool_state(pss, setup, depth, index) < 0)
        return 0.0f;
    float c = mf_mlt_eval(w, setup, pss, depth, &w->prop);
    mf_pss_close(pss);
    return isfinite(c) ? c : 0.0f;
}

static int copy_splats(struct mf_splats *dst, const struct mf_splats *src)
{
    dst->count = 0;
    for (size_t i = 0; i < src->count; i++)
        if (mf_splats_push(dst, src->items[i].x, src->items[i].y, src->items[i].value) < 0)
            return MF_ENOMEM;
    return 0;
}

int mf_chain_start(struct mf_chain *c, struct mf_mlt_worker *w, const struct mf_mlt_setup *setup,
                   uint64_t id, uint64_t pool_index, int depth, float expected)
{
    mf_pss_close(&c->pss);
    struct mf_splats keep = c->cur;
    memset(c, 0, sizeof(*c));
    c->cur = keep;
    c->id = id;
    c->pool_index = pool_index;
    c->depth = depth;
    int rc = mf_mlt_pool_state(&c->pss, setup, depth, pool_index);
    if (rc < 0)
        return rc;
    c->c_cur = mf_mlt_eval(w, setup, &c->pss, depth, &w->prop);
    if ((rc = copy_splats(&c->cur, &w->prop)) < 0)
        return rc;
    /* From here on the chain mutates with its own random numbers. */
    mf_pss_reseed(&c->pss, mf_rng_hash3(setup->seed, 0xc4a1u, id));
    if (!(fabsf(c->c_cur - expected) <= 1e-4f * fabsf(expected)) || !(c->c_cur > 0.0f))
        return 1;
    return 0;
}

void mf_chain_close(struct mf_chain *c)
{
    mf_pss_close(&c->pss);
    mf_splats_close(&c->cur);
}

int mf_chain_run(struct mf_chain *c, struct mf_mlt_worker *w, const struct mf_mlt_setup *setup,
                 uint64_t n, struct mf_film *film)
{
    struct mf_splat_queue q;
    mf_splat_queue_init(&q, film);
    for (uint64_t i = 0; i < n; i++) {
        int large = mf_pss_start_iteration(&c->pss);
        float cp = mf_mlt_eval(w, setup, &c->pss, c->depth, &w->prop);
        if (c->pss.oom) {
            mf_splat_queue_flush(&q);
            return MF_ENOMEM;
        }
        if (setup->inject_nonfinite && (c->mutations + 1) % setup->inject_nonfinite == 0 &&
            w->prop.count > 0) {
            w->prop.items[0].value.g = NAN;
            cp = mf_mlt_target(&w->prop);
        }
        if (!isfinite(cp)) {
            /* Dropped: the proposal contributes nothing and is rejected. */
            c->nonfinite++;
            cp = 0.0f;
            w->prop.count = 0;
        }
        float a = c->c_cur > 0.0f ? mf_minf(1.0f, cp / c->c_cur) : 1.0f;
        if (a > 0.0f && cp > 0.0f)
            mf_splat_queue_all(&q, &w->prop, a / cp);
        if (a < 1.0f && c->c_cur > 0.0f)
            mf_splat_queue_all(&q, &c->cur, (1.0f - a) / c->c_cur);
        if (large)
            c->large_proposed++;
        else
            c->small_proposed++;
        if (mf_rng_next_float(&c->pss.rng) < a) {
            struct mf_splats tmp = c->cur;
            c->cur = w->prop;
            w->prop = tmp;
            c->c_cur = cp;
            mf_pss_accept(&c->pss);
            if (large)
                c->large_accepted++;
            else
                c->small_accepted++;
        } else {
            mf_pss_reject(&c->pss);
        }
        c->mutations++;
    }
    mf_splat_queue_flush(&q);
    return 0;
}

void mf_chain_state_close(struct mf_chain_state *s)
{
    for (int i = 0; i < MF_STREAM_COUNT; i++) {
        free(s->value[i]);
        free(s->modified[i]);
    }
    memset(s, 0, sizeof(*s));
}

/* Allocates s's vectors for the counts it holds. */
static int alloc_streams(struct mf_chain_state *s)
{
    for (int i = 0; i < MF_STREAM_COUNT; i++) {
        size_t n = s->count[i] > 0 ? s->count[i] : 1;
        s->value[i] = malloc(n * sizeof(float));
        s->modified[i] = malloc(n * sizeof(uint64_t));
        if (s->value[i] == NULL || s->modified[i] == NULL)
            return MF_ENOMEM;
    }
    return 0;
}

int mf_chain_save(const struct mf_chain *c, struct mf_chain_state *s)
{
    memset(s, 0, sizeof(*s));
    s->id = c->id;
    s->rng_state = c->pss.rng.state;
    s->rng_inc = c->pss.rng.inc;
    s->iteration = c->pss.iteration;
    s->last_large = c->pss.last_large;
    s->mutations = c->mutations;
    s->target = c->c_cur;
    for (int i = 0; i < MF_STREAM_COUNT; i++)
        s->count[i] = c->pss.s[i].size;
    if (alloc_streams(s) < 0) {
        mf_chain_state_close(s);
        return MF_ENOMEM;
    }
    for (int i = 0; i < MF_STREAM_COUNT; i++)
        for (size_t k = 0; k < s->count[i]; k++) {
            s->value[i][k] = c->pss.s[i].x[k].value;
            s->modified[i][k] = c->pss.s[i].x[k].modified;
        }
    return 0;
}

int mf_chain_state_copy(struct mf_chain_state *dst, const struct mf_chain_state *src)
{
    *dst = *src;
    for (int i = 0; i < MF_STREAM_COUNT; i++)
        dst->value[i] = NULL, dst->modified[i] = NULL;
    if (alloc_streams(dst) < 0) {
        mf_chain_state_close(dst);
        return MF_ENOMEM;
    }
    for (int i = 0; i < MF_STREAM_COUNT; i++)
        if (src->count[i] > 0) {
            memcpy(dst->value[i], src->value[i], src->count[i] * sizeof(float));
            memcpy(dst->modified[i], src->modified[i], src->count[i] * sizeof(uint64_t));
        }
    return 0;
}

int mf_chain_state_check(const struct mf_chain_state *s, char *why, size_t why_len)
{
    if (!isfinite(s->target) || !(s->target > 0.0f)) {
        snprintf(why, why_len, "its C* is not a positive number");
        return MF_EPROTO;
    }
    if (s->last_large > s->iteration || (s->rng_inc & 1u) == 0) {
        snprintf(why, why_len, "its iteration counters or random number state are impossible");
        return MF_EPROTO;
    }
    for (int i = 0; i < MF_STREAM_COUNT; i++) {
        if (s->count[i] > MF_CHAIN_STATE_MAX_COORDS) {
            snprintf(why, why_len, "stream %d holds %zu coordinates, more than %d", i, s->count[i],
                     MF_CHAIN_STATE_MAX_COORDS);
            return MF_EPROTO;
        }
        for (size_t k = 0; k < s->count[i]; k++) {
            float v = s->value[i][k];
            if (!(v >= 0.0f && v < 1.0f)) {
                snprintf(why, why_len, "coordinate %zu of stream %d is not in [0, 1)", k, i);
                return MF_EPROTO;
            }
            if (s->modified[i][k] > s->iteration) {
                snprintf(why, why_len,
                         "coordinate %zu of stream %d was modified after the last "
                         "iteration",
                         k, i);
                return MF_EPROTO;
            }
        }
    }
    return 0;
}

int mf_chain_resume(struct mf_chain *c, struct mf_mlt_worker *w, const struct mf_mlt_setup *setup,
                    uint64_t pool_index, int depth, const struct mf_chain_state *s, int reseed,
                    uint64_t key)
{
    mf_pss_close(&c->pss);
    struct mf_splats keep = c->cur;
    memset(c, 0, sizeof(*c));
    c->cur = keep;
    c->cur.count = 0;
    c->id = s->id;
    c->pool_index = pool_index;
    c->depth = depth;
    c->mutations = s->mutations;
    mf_pss_init(&c->pss, &setup->pss, 0);
    for (int i = 0; i < MF_STREAM_COUNT; i++) {
        int rc = mf_pss_load_stream(&c->pss, (enum mf_stream)i, s->value[i], s->modified[i],
                                    s->count[i]);
        if (rc < 0)
            return rc;
    }
    c->pss.iteration = s->iteration;
    c->pss.last_large = s->last_large;
    c->pss.rng.state = s->rng_state;
    c->pss.rng.inc = s->rng_inc;
    c->c_cur = mf_mlt_eval(w, setup, &c->pss, depth, &w->prop);
    int rc = copy_splats(&c->cur, &w->prop);
    if (rc < 0)
        return rc;
    if (reseed)
        mf_pss_reseed(&c->pss, key);
    if (!(fabsf(c->c_cur - s->target) <= 1e-4f * s->target) || !(c->c_cur > 0.0f))
        return 1;
    return 0;
}
