/* Owns w->out_head, w->out_tail and w->queued_bytes: the queue of film
 * deltas from the executor to the loop. */
#include "wdelta.h"

#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/clock.h"
#include "base/error.h"
#include "net/local_film.h"
#include "net/wire.h"

#include "session.h"
#include "wlease.h"

/* The chains' counters since the last delta, into the final part. */
static void take_counters(struct wlease *l, Metrofarm__V1__FilmDelta *d)
{
    d->mutations = l->mutations;
    d->replay_mismatches = l->replay_mismatches;
    for (size_t i = 0; i < l->chain_count; i++) {
        struct wchain *c = &l->chains[i];
        d->small_proposed += c->c.small_proposed - c->reported_small_p;
        d->small_accepted += c->c.small_accepted - c->reported_small_a;
        d->large_proposed += c->c.large_proposed - c->reported_large_p;
        d->large_accepted += c->c.large_accepted - c->reported_large_a;
        d->nonfinite += c->c.nonfinite - c->reported_nonfinite;
        c->reported_small_p = c->c.small_proposed;
        c->reported_small_a = c->c.small_accepted;
        c->reported_large_p = c->c.large_proposed;
        c->reported_large_a = c->c.large_accepted;
        c->reported_nonfinite = c->c.nonfinite;
    }
    d->chains_continued = l->continued;
    d->chains_from_pool = l->from_pool;
    l->mutations = 0;
    l->replay_mismatches = 0;
    l->continued = l->from_pool = 0;
}

/* A chain's state for its next holder: where it is, or, not started yet,
 * the state it was issued with (kept for the one after). 0: it has none
 * (never started, or stuck at C* = 0: its pool start is as good). */
static int chain_state(struct wchain *c, struct mf_chain_state *s)
{
    if (c->started && c->c.c_cur > 0.0f) {
        if (mf_chain_save(&c->c, s) < 0)
            return 0;
        s->id = c->id;
        return 1;
    }
    if (!c->started && c->has_handed) {
        *s = c->handed;
        memset(&c->handed, 0, sizeof(c->handed));
        c->has_handed = 0;
        return 1;
    }
    return 0;
}

/* The lease goes back: its chains' states into m's final part. Out of
 * memory, they are left out and the chains restart from their pool
 * samples. */
static void take_states(struct wdelta *m, struct wlease *l)
{
    size_t n = l->chain_count;
    m->states = calloc(n + 1, sizeof(*m->states));
    m->state_msgs = calloc(n + 1, sizeof(*m->state_msgs));
    m->state_ptrs = calloc(n + 1, sizeof(*m->state_ptrs));
    m->streams = calloc((n + 1) * MF_STREAM_COUNT, sizeof(*m->streams));
    m->stream_ptrs = calloc((n + 1) * MF_STREAM_COUNT, sizeof(*m->stream_ptrs));
    if (!m->states || !m->state_msgs || !m->state_ptrs || !m->streams || !m->stream_ptrs)
        return;
    for (size_t i = 0; i < n; i++) {
        struct mf_chain_state *s = &m->states[m->state_count];
        if (!chain_state(&l->chains[i], s))
            continue;
        size_t k = m->state_count++;
        mf_wire_chain_state_to_msg(&m->state_msgs[k], &m->streams[k * MF_STREAM_COUNT],
                                   &m->stream_ptrs[k * MF_STREAM_COUNT], s);
        m->state_ptrs[k] = &m->state_msgs[k];
        for (int st = 0; st < MF_STREAM_COUNT; st++)
            m->bytes_states += s->count[st] * 10 + 8;
    }
    m->head.n_chains = m->state_count;
    m->head.chains = m->state_ptrs;
}

static int alloc_parts(struct wdelta *m, size_t parts)
{
    m->parts = parts;
    m->env = calloc(parts, sizeof(*m->env));
    m->d = calloc(parts, sizeof(*m->d));
    if (m->env == NULL || m->d == NULL)
        return MF_ENOMEM;
    for (size_t p = 0; p < parts; p++) {
        metrofarm__v1__film_delta__init(&m->d[p]);
        metrofarm__v1__envelope__init(&m->env[p]);
        m->env[p].body_case = WIRE(FILM_DELTA);
        m->env[p].film_delta = &m->d[p];
    }
    return 0;
}

/* The film's non-zero tiles, compressed, a part per frame budget. */
static int encode_tiles(struct mf_worker *w, struct wdelta *m, int width, int height)
{
    struct mf_delta_encoding *e = &m->enc;
    int rc = mf_delta_codec_encode(e, m->rgb, width, height, MF_DELTA_TILE, m->codec);
    size_t *starts = rc == 0 ? malloc((e->count + 2) * sizeof(*starts)) : NULL;
    m->tiles = calloc(e->count + 1, sizeof(*m->tiles));
    m->tile_ptrs = calloc(e->count + 1, sizeof(*m->tile_ptrs));
    if (rc == 0 && (starts == NULL || m->tiles == NULL || m->tile_ptrs == NULL))
        rc = MF_ENOMEM;
    size_t budget = w->opt.delta_part_bytes ? w->opt.delta_part_bytes : w->opt.frame_limit / 4;
    if (rc == 0)
        rc = alloc_parts(m, mf_delta_codec_split(e, budget, starts));
    for (size_t i = 0; rc == 0 && i < e->count; i++) {
        metrofarm__v1__film_tile__init(&m->tiles[i]);
        m->tiles[i].index = e->tiles[i].index;
        m->tiles[i].data.data = (uint8_t *)e->tiles[i].data;
        m->tiles[i].data.len = e->tiles[i].len;
        m->tile_ptrs[i] = &m->tiles[i];
    }
    for (size_t p = 0; rc == 0 && p < m->parts; p++) {
        m->d[p].tile_size = MF_DELTA_TILE;
        m->d[p].tile_codec = (uint32_t)e->codec;
        m->d[p].part = (uint32_t)p;
        m->d[p].parts = (uint32_t)m->parts;
        m->d[p].n_tiles = starts[p + 1] - starts[p];
        m->d[p].tiles = m->tile_ptrs + starts[p];
    }
    free(starts);
    /* The frames' own fields are a few bytes a tile and a part. */
    m->bytes = e->bytes + 16 * e->count + 128 * m->parts;
    return rc;
}

struct wdelta *mf_wdelta_take(struct mf_worker *w, struct wlease *l, double seconds, int last)
{
    size_t n = (size_t)l->film.width * (size_t)l->film.height * 3;
    struct wdelta *m = calloc(1, sizeof(*m));
    if (m == NULL || (m->rgb = mf_alloc_film(n * sizeof(float))) == NULL) {
        free(m);
        return NULL;
    }
    m->film = &l->film;
    m->width = l->film.width;
    m->height = l->film.height;
    m->dense_bytes = n * sizeof(float);
    m->tiled = atomic_load(&w->tiled);
    m->local = atomic_load(&w->local);
    m->codec = atomic_load(&w->raw) ? MF_DELTA_CODEC_RAW : MF_DELTA_CODEC_SHUFFLE_ZSTD;
    metrofarm__v1__film_delta__init(&m->head);
    m->head.lease = l->id;
    m->head.epoch = l->epoch;
    m->head.sequence = ++l->sequence;
    m->head.render_seconds = seconds;
    m->head.last = last;
    take_counters(l, &m->head);
    if (last && atomic_load(&w->handback))
        take_states(m, l);
    return m;
}

/* The one frame of a dense delta (a 1.1 coordinator's, or when the tiles
 * cannot be allocated: then a film past the frame limit is lost, as it
 * was before 1.2). */
static int dense_part(struct wdelta *m)
{
    if (alloc_parts(m, 1) < 0)
        return MF_ENOMEM;
    m->d[0].rgb.data = (uint8_t *)m->rgb;
    m->d[0].rgb.len = m->dense_bytes;
    m->bytes = m->dense_bytes;
    return 0;
}

int mf_wdelta_encode(struct mf_worker *w, struct wdelta *m)
{
    if (m == NULL)
        return 0;
    if (m->film) {
        mf_film_take(m->film, m->rgb);
        m->film = NULL;
    }
    if (m->local) {
        /* One frame; its film is named when it is sent (send_delta). */
        if (alloc_parts(m, 1) < 0)
            return MF_ENOMEM;
        m->bytes = m->dense_bytes;
    } else if (!m->tiled || encode_tiles(w, m, m->width, m->height) < 0) {
        free(m->env);
        free(m->d);
        m->env = NULL;
        m->d = NULL;
        if (dense_part(m) < 0)
            return MF_ENOMEM;
    } else {
        free(m->rgb);
        m->rgb = NULL;
    }
    for (size_t p = 0; p < m->parts; p++) {
        Metrofarm__V1__FilmDelta *d = &m->d[p];
        d->lease = m->head.lease;
        d->epoch = m->head.epoch;
        d->sequence = m->head.sequence;
    }
    /* The counters, the mutations and last go in the final part. */
    Metrofarm__V1__FilmDelta *fin = &m->d[m->parts - 1], keep = *fin;
    *fin = m->head;
    fin->rgb = keep.rgb;
    fin->tile_size = keep.tile_size;
    fin->tile_codec = keep.tile_codec;
    fin->n_tiles = keep.n_tiles;
    fin->tiles = keep.tiles;
    fin->part = keep.part;
    fin->parts = keep.parts;
    m->bytes += m->bytes_states;
    return 0;
}

void mf_wdelta_push(struct mf_worker *w, struct wdelta *m)
{
    if (m == NULL)
        return;
    atomic_fetch_add(&w->queued_bytes, m->bytes);
    if (w->out_tail)
        w->out_tail->next = m;
    else
        w->out_head = m;
    w->out_tail = m;
}

void mf_wdelta_free(struct wdelta *m)
{
    free(m->env);
    free(m->d);
    free(m->tiles);
    free(m->tile_ptrs);
    mf_delta_codec_encoding_close(&m->enc);
    free(m->rgb);
    for (size_t i = 0; i < m->state_count; i++)
        mf_chain_state_close(&m->states[i]);
    free(m->states);
    free(m->state_msgs);
    free(m->state_ptrs);
    free(m->streams);
    free(m->stream_ptrs);
    free(m);
}

/* A film kept in memory goes to the registry only as its frame is sent:
 * a delta dropped before (the connection went) leaves nothing there, nor
 * does a frame that could not be queued (the film is taken back and
 * freed). Without memory for the registry's entry, or when this
 * connection's coordinator is not of this process (the delta was taken
 * under an earlier one), the film goes dense on the wire. */
static void leave_film(struct mf_worker *w, struct wdelta *m)
{
    uint64_t token = atomic_load(&w->local)
                         ? mf_local_film_put(w, w->session, m->rgb, m->dense_bytes / sizeof(float))
                         : 0;
    if (token) {
        m->d[0].local_film = token;
        m->rgb = NULL;
    } else {
        m->d[0].rgb.data = (uint8_t *)m->rgb;
        m->d[0].rgb.len = m->dense_bytes;
    }
}

static void send_delta(struct mf_worker *w, struct wdelta *m)
{
    size_t bytes = 0;
    int sent = 1;
    if (m->local && m->rgb)
        leave_film(w, m);
    for (size_t p = 0; p < m->parts; p++) {
        bytes += 4 + metrofarm__v1__envelope__get_packed_size(&m->env[p]);
        uint64_t token = m->d[p].local_film;
        size_t floats;
        if (mf_session_send(w, &m->env[p]) < 0) {
            sent = 0;
            if (token)
                free(mf_local_film_take(token, w->session, &floats));
        }
    }
    if (!sent)
        return;
    uint64_t ms = (uint64_t)(mf_clock_now() * 1e3);
    pthread_mutex_lock(&w->lock);
    struct mf_worker_delta_counts *c = &w->sent;
    if (c->deltas++ == 0)
        c->first_ms = ms;
    c->last_ms = ms;
    c->frames += m->parts;
    c->bytes += bytes;
    c->dense_bytes += m->dense_bytes;
    pthread_mutex_unlock(&w->lock);
}

void mf_wdelta_flush(struct mf_worker *w)
{
    pthread_mutex_lock(&w->lock);
    struct wdelta *m = w->out_head;
    w->out_head = w->out_tail = NULL;
    pthread_mutex_unlock(&w->lock);
    while (m) {
        struct wdelta *next = m->next;
        atomic_fetch_sub(&w->queued_bytes, m->bytes);
        if (w->ready)
            send_delta(w, m);
        mf_wdelta_free(m);
        m = next;
    }
}

void mf_worker_get_delta_counts(struct mf_worker *w, struct mf_worker_delta_counts *out)
{
    pthread_mutex_lock(&w->lock);
    *out = w->sent;
    pthread_mutex_unlock(&w->lock);
}

void mf_wdelta_send_refusal(struct mf_worker *w, uint64_t lease, uint64_t epoch, uint64_t seq,
                            const char *refused)
{
    Metrofarm__V1__FilmDelta d = METROFARM__V1__FILM_DELTA__INIT;
    d.lease = lease;
    d.epoch = epoch;
    d.sequence = seq;
    d.last = 1;
    d.refused = (char *)(refused ? refused : "");
    mf_envelope_t env = METROFARM__V1__ENVELOPE__INIT;
    env.body_case = WIRE(FILM_DELTA);
    env.film_delta = &d;
    mf_session_send(w, &env);
}
