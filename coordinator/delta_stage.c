/* Tiled deltas (protocol 1.2): the parts of one (lease, epoch, sequence)
 * are decoded as they arrive and merged only once the last has come, so a
 * delta is applied whole or not at all. Applying each part on its own
 * would add a part of a film whose mutations are counted once, in the
 * final part: if the worker went away in between, the group's film would
 * hold splats its mutation count does not, and its estimate would be
 * biased. sched.c's key stays (lease, epoch, sequence).
 *
 * Every field is the worker's word and is checked: the tile size and
 * codec (by the decoder, for this job's film), part numbers in order under
 * one sequence, tile indices increasing across all parts (so no pixel is
 * added twice), each tile's exact decompressed size. The decoded floats
 * are at most the film's own size, since no tile comes twice. */
#include "coord_int.h"

#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/error.h"
#include "base/log.h"

static void stage_reset(struct delta_stage *s)
{
    mf_delta_codec_decoder_close(&s->dec);
    s->active = 0;
    s->floats = 0;
    s->patch_count = 0;
}

void delta_stage_release(struct delta_stage *s)
{
    stage_reset(s);
    /* A 4K delta decodes to up to 100 MB: not kept for the next one. */
    if (s->floats_cap > (4u << 20)) {
        free(s->rgb);
        s->rgb = NULL;
        s->floats_cap = 0;
    }
}

void delta_stage_close(struct delta_stage *s)
{
    stage_reset(s);
    free(s->rgb);
    free(s->patches);
    free(s->offsets);
    memset(s, 0, sizeof(*s));
}

static int refuse(struct peer *p, struct job *j, const char *why)
{
    j->sj.counts.malformed++;
    mf_log_warn("coordinator: job %s: tiled delta from %s refused: %s", j->id, p->name, why);
    stage_reset(&p->stage);
    return MF_EPROTO;
}

/* The first part: a new stage. A delta the merge would refuse (an old
 * epoch, another holder, a sequence already applied) is not decoded. */
static int stage_begin(struct peer *p, struct job *j, const Metrofarm__V1__FilmDelta *d,
                       uint32_t parts, char *why, size_t why_len)
{
    struct delta_stage *s = &p->stage;
    stage_reset(s);
    int rc = mf_delta_codec_decoder_init(&s->dec, j->sj.width, j->sj.height, (int)d->tile_size,
                                         (int)d->tile_codec, why, why_len);
    if (rc < 0)
        return rc;
    uint64_t tiles = (uint64_t)s->dec.grid.cols * s->dec.grid.rows;
    if (parts > tiles) {
        snprintf(why, why_len, "%u parts for %llu tiles", parts, (unsigned long long)tiles);
        return MF_EPROTO;
    }
    const struct mf_lease *l = mf_sched_find(&j->sj, d->lease);
    s->skip = l == NULL || l->epoch != d->epoch || l->worker != p->worker_id ||
              d->sequence != l->last_seq + 1;
    s->active = 1;
    s->lease = d->lease;
    s->epoch = d->epoch;
    s->sequence = d->sequence;
    s->parts = parts;
    s->next = 0;
    return 0;
}

static int add_tile(struct delta_stage *s, const Metrofarm__V1__FilmTile *t, char *why,
                    size_t why_len)
{
    size_t most = (size_t)s->dec.grid.tile * (size_t)s->dec.grid.tile * 3;
    if (mf_array_reserve((void **)&s->rgb, &s->floats_cap, s->floats + most, sizeof(float)) < 0 ||
        mf_array_reserve((void **)&s->patches, &s->patch_cap, s->patch_count + 1,
                         sizeof(*s->patches)) < 0 ||
        mf_array_reserve((void **)&s->offsets, &s->offsets_cap, s->patch_count + 1,
                         sizeof(*s->offsets)) < 0) {
        snprintf(why, why_len, "out of memory");
        return MF_ENOMEM;
    }
    struct mf_delta_rect r;
    int rc = mf_delta_codec_decode_tile(&s->dec, t->index, t->data.data, t->data.len,
                                        s->rgb + s->floats, &r, why, why_len);
    if (rc < 0)
        return rc;
    s->patches[s->patch_count] = (struct mf_delta_patch){r.x, r.y, r.w, r.h, NULL};
    s->offsets[s->patch_count++] = s->floats;
    s->floats += (size_t)r.w * (size_t)r.h * 3;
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
    if (++s->next < parts)
        return 0;
    for (size_t i = 0; i < s->patch_count; i++)
        s->patches[i].rgb = s->rgb + s->offsets[i];
    mf_delta_codec_decoder_close(&s->dec);
    s->active = 0;
    return 1;
}
