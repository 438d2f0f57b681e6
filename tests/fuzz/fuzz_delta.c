/* A FilmDelta from a worker, as the coordinator takes a tiled one: the
 * input is one Envelope payload; a film delta's tiles are decoded for a
 * 100 x 70 film (odd sizes, partial tiles) with the tile size and codec it
 * names, and what decodes is merged, as sched.c's patches, into a job of
 * one group. Nothing the input says may read or write outside the film. */
#include <stdint.h>
#include <stdlib.h>

#include "net/delta_codec.h"
#include "net/frame.h"
#include "sched.h"

#define W 100
#define H 70

static void merge(const Metrofarm__V1__FilmDelta *d)
{
    struct mf_delta_decoder dec = {0};
    char why[300];
    struct mf_delta_patch *patches = calloc(d->n_tiles + 1, sizeof(*patches));
    float *rgb = malloc((size_t)MF_DELTA_TILE_MAX * MF_DELTA_TILE_MAX * 3 * sizeof(float));
    float *films = NULL;
    size_t n = 0;
    if (patches == NULL || rgb == NULL ||
        mf_delta_codec_decoder_init(&dec, W, H, (int)d->tile_size, (int)d->tile_codec, why,
                                    sizeof(why)) < 0)
        goto done;
    /* Distinct tiles hold at most the film's floats. */
    films = malloc((size_t)W * H * 3 * sizeof(float));
    size_t used = 0;
    for (size_t i = 0; films && i < d->n_tiles; i++) {
        struct mf_delta_rect r;
        if (mf_delta_codec_decode_tile(&dec, d->tiles[i]->index, d->tiles[i]->data.data,
                                       d->tiles[i]->data.len, rgb, &r, why, sizeof(why)) < 0)
            break;
        size_t k = (size_t)r.w * (size_t)r.h * 3;
        if (used + k > (size_t)W * H * 3)
            abort(); /* a tile twice, which the decoder must refuse */
        for (size_t j = 0; j < k; j++)
            films[used + j] = rgb[j];
        patches[n++] = (struct mf_delta_patch){r.x, r.y, r.w, r.h, films + used};
        used += k;
    }
    struct mf_sched_job job;
    if (mf_sched_job_init(&job, 1, 1, W, H, 1, 1) == 0) {
        mf_sched_issue(&job, &job.lease[0], 0, 0.0, 1.0);
        struct mf_delta md = {0};
        md.lease = 1;
        md.epoch = 1;
        md.sequence = 1;
        md.mutations = d->mutations;
        md.patches = patches;
        md.patch_count = n;
        (void)mf_sched_merge(&job, &md, 0);
        mf_sched_job_close(&job);
    }
done:
    mf_delta_codec_decoder_close(&dec);
    free(films);
    free(rgb);
    free(patches);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    mf_envelope_t *env;
    if (mf_frame_unpack(data, size, mf_frame_budget(size), &env) < 0)
        return 0;
    if (env->body_case == METROFARM__V1__ENVELOPE__BODY_FILM_DELTA)
        merge(env->film_delta);
    mf_frame_free(env);
    return 0;
}
