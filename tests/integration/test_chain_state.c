/* A chain handed from one holder to the next: saved between two
 * mutations, carried through its wire message, and resumed on another
 * thread's scratch space, it makes exactly the mutations it would have
 * made uninterrupted (the same film to the bit, the same counters and the
 * same state after), for PSSMLT and MMLT; with reseed it goes on from the
 * same sample with other random numbers; states a peer could forge are
 * refused with a reason. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "base/error.h"
#include "engine/engine.h"
#include "net/wire.h"
#include "render/mlt.h"
#include "tstat.h"

struct rig {
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    struct mf_mlt_setup setup;
    struct mf_mlt_worker w[2];
};

static void rig_open(struct rig *r, enum mf_mlt_kind kind)
{
    tstat_load_demo(&r->scene, &r->bvh, 32);
    struct mf_engine_options o;
    mf_engine_options_init(&o);
    o.kind = kind;
    o.max_depth = 8;
    o.seed = 4242;
    mf_engine_setup(r->scene, &o, &r->setup);
    for (int i = 0; i < 2; i++)
        assert_int_equal(mf_mlt_worker_init(&r->w[i], &r->setup, r->scene, r->bvh), 0);
}

static void rig_close(struct rig *r)
{
    for (int i = 0; i < 2; i++)
        mf_mlt_worker_close(&r->w[i]);
    mf_bvh_destroy(r->bvh);
    mf_scene_destroy(r->scene);
}

/* A pool sample with a positive C* to start chains from. */
static uint64_t live_index(struct rig *r, int depth, float *weight)
{
    struct mf_pss scratch;
    for (uint64_t i = 0; i < 10000; i++) {
        *weight = mf_mlt_pool_weight(&r->w[0], &r->setup, &scratch, depth, i);
        if (*weight > 0.0f)
            return i;
    }
    fail_msg("no pool sample with light");
    return 0;
}

static void assert_same_chain(const struct mf_chain *a, const struct mf_chain *b)
{
    assert_int_equal(a->mutations, b->mutations);
    assert_int_equal(a->small_accepted + a->large_accepted, b->small_accepted + b->large_accepted);
    assert_true(a->c_cur == b->c_cur);
    assert_int_equal(a->pss.rng.state, b->pss.rng.state);
    assert_int_equal(a->pss.iteration, b->pss.iteration);
    for (int s = 0; s < MF_STREAM_COUNT; s++) {
        assert_int_equal(a->pss.s[s].size, b->pss.s[s].size);
        for (size_t k = 0; k < a->pss.s[s].size; k++) {
            assert_true(a->pss.s[s].x[k].value == b->pss.s[s].x[k].value);
            assert_int_equal(a->pss.s[s].x[k].modified, b->pss.s[s].x[k].modified);
        }
    }
}

/* State -> message -> packed bytes -> message -> state, as on the wire. */
static Metrofarm__V1__ChainState *through_the_wire(const struct mf_chain_state *s)
{
    Metrofarm__V1__ChainState m;
    Metrofarm__V1__PssStream streams[MF_STREAM_COUNT], *ptrs[MF_STREAM_COUNT];
    mf_wire_chain_state_to_msg(&m, streams, ptrs, s);
    size_t n = metrofarm__v1__chain_state__get_packed_size(&m);
    uint8_t *buf = malloc(n + 1);
    assert_non_null(buf);
    metrofarm__v1__chain_state__pack(&m, buf);
    Metrofarm__V1__ChainState *back = metrofarm__v1__chain_state__unpack(NULL, n, buf);
    free(buf);
    assert_non_null(back);
    return back;
}

static void continues_exactly(enum mf_mlt_kind kind)
{
    struct rig r;
    rig_open(&r, kind);
    int depth = kind == MF_MLT_MMLT ? 3 : 0;
    float weight;
    uint64_t index = live_index(&r, depth, &weight);
    struct mf_film fa, fb;
    assert_int_equal(mf_film_init(&fa, 32, 32), 0);
    assert_int_equal(mf_film_init(&fb, 32, 32), 0);
    struct mf_chain a, b, c;
    memset(&a, 0, sizeof(a));
    memset(&b, 0, sizeof(b));
    memset(&c, 0, sizeof(c));
    /* Uninterrupted: 4000 mutations. */
    assert_int_equal(mf_chain_start(&a, &r.w[0], &r.setup, 7, index, depth, weight), 0);
    assert_int_equal(mf_chain_run(&a, &r.w[0], &r.setup, 4000, &fa), 0);
    /* Handed over after 1500 (on the other scratch space). */
    assert_int_equal(mf_chain_start(&b, &r.w[0], &r.setup, 7, index, depth, weight), 0);
    assert_int_equal(mf_chain_run(&b, &r.w[0], &r.setup, 1500, &fb), 0);
    struct mf_chain_state saved, view;
    assert_int_equal(mf_chain_save(&b, &saved), 0);
    saved.id = 3;
    Metrofarm__V1__ChainState *m = through_the_wire(&saved);
    char why[200] = "";
    assert_int_equal(mf_wire_chain_state_from_msg(&view, m, why, sizeof(why)), 0);
    assert_int_equal(view.id, 3);
    assert_int_equal(mf_chain_resume(&c, &r.w[1], &r.setup, index, depth, &view, 0, 99), 0);
    assert_int_equal(mf_chain_run(&c, &r.w[1], &r.setup, 2500, &fb), 0);
    size_t n = (size_t)32 * 32 * 3;
    assert_memory_equal(fa.rgb, fb.rgb, n * sizeof(double));
    c.small_accepted += b.small_accepted;
    c.large_accepted += b.large_accepted;
    assert_same_chain(&a, &c);
    printf("%s: 4000 mutations, handed over after 1500: films equal to the bit; the state held "
           "%zu + %zu + %zu coordinates\n",
           kind == MF_MLT_MMLT ? "mmlt" : "pssmlt", saved.count[0], saved.count[1], saved.count[2]);
    /* Reseeded: the same start sample, other random numbers. */
    struct mf_chain d;
    memset(&d, 0, sizeof(d));
    assert_int_equal(mf_chain_resume(&d, &r.w[1], &r.setup, index, depth, &view, 1, 99), 0);
    assert_true(d.c_cur == b.c_cur);
    assert_true(d.pss.rng.state != b.pss.rng.state);
    metrofarm__v1__chain_state__free_unpacked(m, NULL);
    mf_chain_state_close(&saved);
    mf_chain_close(&a);
    mf_chain_close(&b);
    mf_chain_close(&c);
    mf_chain_close(&d);
    mf_film_close(&fa);
    mf_film_close(&fb);
    rig_close(&r);
}

static void test_chain_state_pssmlt_continues_exactly(void **state)
{
    (void)state;
    continues_exactly(MF_MLT_PSSMLT);
}

static void test_chain_state_mmlt_continues_exactly(void **state)
{
    (void)state;
    continues_exactly(MF_MLT_MMLT);
}

/* Each forgery of a real state is refused, with a reason. */
static void test_chain_state_forgeries_are_refused(void **state)
{
    (void)state;
    struct rig r;
    rig_open(&r, MF_MLT_PSSMLT);
    float weight;
    uint64_t index = live_index(&r, 0, &weight);
    struct mf_chain a;
    memset(&a, 0, sizeof(a));
    struct mf_film f;
    assert_int_equal(mf_film_init(&f, 32, 32), 0);
    assert_int_equal(mf_chain_start(&a, &r.w[0], &r.setup, 1, index, 0, weight), 0);
    assert_int_equal(mf_chain_run(&a, &r.w[0], &r.setup, 300, &f), 0);
    struct mf_chain_state good, bad;
    assert_int_equal(mf_chain_save(&a, &good), 0);
    char why[200];
    assert_int_equal(mf_chain_state_check(&good, why, sizeof(why)), 0);
    for (int k = 0; k < 7; k++) {
        assert_int_equal(mf_chain_state_copy(&bad, &good), 0);
        switch (k) {
        case 0:
            bad.value[0][0] = NAN;
            break;
        case 1:
            bad.value[1][0] = 1.0f;
            break;
        case 2:
            bad.modified[0][0] = bad.iteration + 1;
            break;
        case 3:
            bad.last_large = bad.iteration + 1;
            break;
        case 4:
            bad.target = INFINITY;
            break;
        case 5:
            bad.rng_inc &= ~(uint64_t)1;
            break;
        case 6:
            bad.count[2] = MF_CHAIN_STATE_MAX_COORDS + 1;
            break;
        }
        size_t keep = good.count[2];
        why[0] = 0;
        if (k == 6) {
            /* Only the count is checked before the values are read. */
            float *v = calloc(bad.count[2], sizeof(float));
            uint64_t *s = calloc(bad.count[2], sizeof(uint64_t));
            free(bad.value[2]);
            free(bad.modified[2]);
            bad.value[2] = v;
            bad.modified[2] = s;
        }
        assert_int_equal(mf_chain_state_check(&bad, why, sizeof(why)), MF_EPROTO);
        printf("forgery %d refused: %s\n", k, why);
        assert_true(why[0] != 0);
        (void)keep;
        mf_chain_state_close(&bad);
    }
    /* A message with streams of unequal lengths is refused before any
     * value is read. */
    Metrofarm__V1__ChainState *m = through_the_wire(&good);
    m->streams[1]->n_modified--;
    struct mf_chain_state view;
    assert_int_equal(mf_wire_chain_state_from_msg(&view, m, why, sizeof(why)), MF_EPROTO);
    printf("unequal stream: %s\n", why);
    m->streams[1]->n_modified++;
    m->n_streams = 2;
    assert_int_equal(mf_wire_chain_state_from_msg(&view, m, why, sizeof(why)), MF_EPROTO);
    m->n_streams = 3;
    metrofarm__v1__chain_state__free_unpacked(m, NULL);
    /* A state whose C* does not replay is not continued. */
    assert_int_equal(mf_chain_state_copy(&bad, &good), 0);
    bad.target *= 2.0f;
    struct mf_chain c;
    memset(&c, 0, sizeof(c));
    assert_int_equal(mf_chain_resume(&c, &r.w[1], &r.setup, index, 0, &bad, 0, 5), 1);
    mf_chain_close(&c);
    mf_chain_state_close(&bad);
    mf_chain_state_close(&good);
    mf_chain_close(&a);
    mf_film_close(&f);
    rig_close(&r);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_chain_state_pssmlt_continues_exactly),
        cmocka_unit_test(test_chain_state_mmlt_continues_exactly),
        cmocka_unit_test(test_chain_state_forgeries_are_refused),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
