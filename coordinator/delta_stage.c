/* Tiled deltas (protocol 1.2): the parts of one (lease, epoch, sequence)
 * are checked as they arrive and merged only once the last has come, so a
 * delta is applied whole or not at all. Applying each part on its own
 * would add a part of a film whose mutations are counted once, in the
 * final part: if the worker went away in between, the group's film would
 * hold splats its mutation count does not, and its estimate would be
 * biased. sched.c's key stays (lease, epoch, sequence).
 *
 * Every field is the worker's word and is checked: the tile size and
 * codec (by the decoder, for this job's film), part numbers in order under
 * one sequence, tile indices increasing across all parts (so no pixel is
 * added twice), each tile one zstd frame declaring its exact size. The
 * tiles stay compressed here: they are decoded on the thread pool
 * (merge.c), where a frame that does not decompress to what it declared
 * makes the whole delta malformed. Their bytes are at most a few parts'
 * frames, and the decoded floats at most the film's own size, since no
 * tile comes twice. */
#include "coord_int.h"

#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/clock.h"
#include "base/error.h"
#include "base/log.h"

static void stage_reset(struct delta_stage *s)
{
    s->active = 0;
    s->byte_count = 0;
    s->tile_count = 0;
}

void delta_stage_close(struct delta_stage *s)
{
    free(s->bytes);
    free(s->index);
    free(s->start);
    memset(s, 0, sizeof(*s));
}

void delta_stage_take(struct delta_stage *s, struct merge_item *m)
{
    m->grid = s->grid;
    m->codec = s->codec;
    m->bytes = s->bytes;
    m->byte_count = s->byte_count;
    m->index = s->index;
    m->start = s->start;
    m->tile_count = s->tile_count;
    s->bytes = NULL;
    s->index = NULL;
    s->start = NULL;
    s->byte_cap = s->index_cap = s->start_cap = 0;
    stage_reset(s);
}

static int refuse(struct peer *p, struct job *j, const char *why)
{
    j->sj.counts.malformed++;
    mf_log_warn("coordinator: job %s: tiled delta from %s refused: %s", j->id, p->name, why);
    stage_reset(&p->stage);
    return MF_EPROTO;
}

/* The first part: a new stage. A delta the merge would refuse (an old
 * epoch, another holder, a sequence already applied) is not kept. */
static int stage_begin(struct peer *p, struct job *j, const Metrofarm__V1__FilmDelta *d,
                       uint32_t parts, char *why, size_t why_len)
{
    struct delta_stage *s = &p->stage;
    stage_reset(s);
    int rc = mf_delta_codec_check_kind(&s->grid, j->sj.width, j->sj.height, (int)d->tile_size,
                                       (int)d->tile_codec, why, why_len);
    if (rc < 0)
        return rc;
    uint64_t tiles = (uint64_t)s->grid.cols * s->grid.rows;
    if (parts > tiles) {
        snprintf(why, why_len, "%u parts for %llu tiles", parts, (unsigned long long)tiles);
        return MF_EPROTO;
    }
    const struct mf_lease *l = mf_sched_find(&j->sj, d->lease);
    s->skip = l == NULL || l->epoch != d->epoch || l->worker != p->worker_id ||
              d->sequence != l->last_seq + 1;
    s->codec = (int)d->tile_codec;
    s->prev = UINT32_MAX;
    s->active = 1;
    s->lease = d->lease;
    s->epoch = d->epoch;
    s->sequence = d->sequence;
    s->parts = parts;
    s->next = 0;
    p->stage_at = mf_clock_now();
    return 0;
}

static int add_tile(struct delta_stage *s, const Metrofarm__V1__FilmTile *t, char *why,
                    size_t why_len)
{
    struct mf_delta_rect r;
    int rc = mf_delta_codec_check_tile(&s->grid, s->codec, s->prev, t->index, t->data.data,
                                       t->data.len, &r, why, why_len);
    if (rc < 0)
        return rc;
    if (mf_array_reserve((void **)&s->bytes, &s->byte_cap, s->byte_count + t->data.len, 1) < 0 ||
        mf_array_reserve((void **)&s->index, &s->index_cap, s->tile_count + 1, sizeof(*s->index)) <
            0 ||
        mf_array_reserve((void **)&s->start, &s->start_cap, s->tile_count + 1, sizeof(*s->start)) <
            0) {
        snprintf(why, why_len, "out of memory");
        return MF_ENOMEM;
    }
    memcpy(s->bytes + s->byte_count, t->data.data, t->data.len);
    s->index[s->tile_count] = t->index;
    s->start[s->tile_count++] = s->byte_count;
    s->byte_count += t->data.len;
    s->prev = t->index;
    return 0;
}

int delta_stage_add(struct peer *p, struct job *j, const Metrofarm__V1__FilmDelta *d)
{
    struct delta_stage *s = &p->stage;
    char why[300];
    uint32_t parts = d->parts > 0 ? d->parts : 1;
    if (d->part >= parts)
        return refuse(p, j, "a part number past its count");
    if (d->part == 0) {
        if (stage_begin(p, j, d, parts, why, sizeof(why)) < 0)
            return refuse(p, j, why);
    } else if (!s->active || s->lease != d->lease || s->epoch != d->epoch ||
               s->sequence != d->sequence || s->parts != parts || s->next != d->part) {
        return refuse(p, j, "a part out of order");
    }
    if (d->rgb.len > 0)
        return refuse(p, j, "dense floats in a tiled delta");
    for (size_t i = 0; i < d->n_tiles && !s->skip; i++)
        if (add_tile(s, d->tiles[i], why, sizeof(why)) < 0)
            return refuse(p, j, why);
    /* A part from the holder is a sign of life: a large delta's parts can
     * take longer than the lease timeout to come, with the worker's
     * heartbeats queued behind them on the same stream. */
    if (!s->skip)
        mf_sched_renew(&j->sj, d->lease, d->epoch, p->worker_id, mf_clock_now(),
                       p->co->opt.lease_timeout);
    if (++s->next < parts)
        return 0;
    s->active = 0;
    return 1;
}
