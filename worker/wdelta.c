/* Owns w->out_head, w->out_tail and w->queued_bytes: the queue of film
 * deltas from the executor to the loop. */
#include "wdelta.h"

#include <stdlib.h>

#include "session.h"
#include "wlease.h"

struct wdelta *mf_wdelta_take(struct wlease *l, double seconds, int last)
{
    size_t n = (size_t)l->film.width * (size_t)l->film.height * 3;
    struct wdelta *m = calloc(1, sizeof(*m));
    float *rgb = m ? malloc(n * sizeof(float)) : NULL;
    if (rgb == NULL) {
        free(m);
        return NULL;
    }
    mf_film_take(&l->film, rgb);
    metrofarm__v1__film_delta__init(&m->d);
    m->rgb = rgb;
    m->d.lease = l->id;
    m->d.epoch = l->epoch;
    m->d.sequence = ++l->sequence;
    m->d.mutations = l->mutations;
    m->d.rgb.data = (uint8_t *)rgb;
    m->d.rgb.len = n * sizeof(float);
    m->d.render_seconds = seconds;
    m->d.last = last;
    m->d.replay_mismatches = l->replay_mismatches;
    for (size_t i = 0; i < l->chain_count; i++) {
        struct wchain *c = &l->chains[i];
        m->d.small_proposed += c->c.small_proposed - c->reported_small_p;
        m->d.small_accepted += c->c.small_accepted - c->reported_small_a;
        m->d.large_proposed += c->c.large_proposed - c->reported_large_p;
        m->d.large_accepted += c->c.large_accepted - c->reported_large_a;
        m->d.nonfinite += c->c.nonfinite - c->reported_nonfinite;
        c->reported_small_p = c->c.small_proposed;
        c->reported_small_a = c->c.small_accepted;
        c->reported_large_p = c->c.large_proposed;
        c->reported_large_a = c->c.large_accepted;
        c->reported_nonfinite = c->c.nonfinite;
    }
    l->mutations = 0;
    l->replay_mismatches = 0;
    metrofarm__v1__envelope__init(&m->env);
    m->env.body_case = WIRE(FILM_DELTA);
    m->env.film_delta = &m->d;
    return m;
}

void mf_wdelta_push(struct mf_worker *w, struct wdelta *m)
{
    if (m == NULL)
        return;
    atomic_fetch_add(&w->queued_bytes, m->d.rgb.len);
    if (w->out_tail)
        w->out_tail->next = m;
    else
        w->out_head = m;
    w->out_tail = m;
}

void mf_wdelta_free(struct wdelta *m)
{
    free(m->rgb);
    free(m);
}

void mf_wdelta_flush(struct mf_worker *w)
{
    pthread_mutex_lock(&w->lock);
    struct wdelta *m = w->out_head;
    w->out_head = w->out_tail = NULL;
    pthread_mutex_unlock(&w->lock);
    while (m) {
        struct wdelta *next = m->next;
        atomic_fetch_sub(&w->queued_bytes, m->d.rgb.len);
        if (w->ready)
            mf_session_send(w, &m->env);
        mf_wdelta_free(m);
        m = next;
    }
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
