#include "delta_codec.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <zstd.h>

#include "base/array.h"
#include "base/error.h"

/* Level 1, zstd's fastest standard level: a delta is compressed once per
 * lease per second on a render thread. */
#define ZSTD_LEVEL 1

int mf_delta_codec_grid(struct mf_delta_grid *g, int width, int height, int tile)
{
    if (width < 1 || height < 1 || width > 65536 || height > 65536 || tile < MF_DELTA_TILE_MIN ||
        tile > MF_DELTA_TILE_MAX)
        return MF_EPROTO;
    g->width = width;
    g->height = height;
    g->tile = tile;
    g->cols = (uint32_t)((width + tile - 1) / tile);
    g->rows = (uint32_t)((height + tile - 1) / tile);
    return 0;
}

struct mf_delta_rect mf_delta_codec_rect(const struct mf_delta_grid *g, uint32_t index)
{
    struct mf_delta_rect r;
    r.x = (int)(index % g->cols) * g->tile;
    r.y = (int)(index / g->cols) * g->tile;
    r.w = g->width - r.x < g->tile ? g->width - r.x : g->tile;
    r.h = g->height - r.y < g->tile ? g->height - r.y : g->tile;
    return r;
}

/* Copies the tile's rows out of the film; returns whether any value is not
 * zero (a NaN counts as not zero, so the coordinator sees and refuses it). */
static int gather(const float *rgb, int width, struct mf_delta_rect r, float *out)
{
    int any = 0;
    size_t row = (size_t)r.w * 3;
    for (int y = 0; y < r.h; y++) {
        const float *src = rgb + ((size_t)(r.y + y) * (size_t)width + (size_t)r.x) * 3;
        memcpy(out + (size_t)y * row, src, row * sizeof(float));
        for (size_t i = 0; i < row && !any; i++)
            any = src[i] != 0.0f;
    }
    return any;
}

/* Byte planes: out[k * n + i] is byte k of float i. */
static void shuffle(const uint8_t *in, size_t n, uint8_t *out)
{
    for (size_t i = 0; i < n; i++)
        for (size_t k = 0; k < 4; k++)
            out[k * n + i] = in[i * 4 + k];
}

static void unshuffle(const uint8_t *in, size_t n, uint8_t *out)
{
    for (size_t i = 0; i < n; i++)
        for (size_t k = 0; k < 4; k++)
            out[i * 4 + k] = in[k * n + i];
}

struct scratch {
    ZSTD_CCtx *cctx;
    float *tile;
    uint8_t *plane, *packed;
    size_t bound;
};

static int known_codec(int codec)
{
    return codec == MF_DELTA_CODEC_ZSTD || codec == MF_DELTA_CODEC_SHUFFLE_ZSTD ||
           codec == MF_DELTA_CODEC_RAW;
}

/* Compresses one gathered tile of n floats onto the end of e's arena (a
 * raw tile is copied as it is). */
static int append_tile(struct mf_delta_encoding *e, size_t *arena_cap, struct scratch *s, size_t n,
                       uint32_t index, size_t *tiles_cap)
{
    const void *src = s->tile;
    size_t len = n * sizeof(float);
    if (e->codec == MF_DELTA_CODEC_SHUFFLE_ZSTD) {
        shuffle((const uint8_t *)s->tile, n, s->plane);
        src = s->plane;
    }
    if (e->codec != MF_DELTA_CODEC_RAW) {
        len = ZSTD_compressCCtx(s->cctx, s->packed, s->bound, src, len, ZSTD_LEVEL);
        if (ZSTD_isError(len))
            return MF_ENOMEM;
        src = s->packed;
    }
    if (mf_array_reserve((void **)&e->arena, arena_cap, e->bytes + len, 1) < 0 ||
        mf_array_reserve((void **)&e->tiles, tiles_cap, e->count + 1, sizeof(*e->tiles)) < 0)
        return MF_ENOMEM;
    memcpy(e->arena + e->bytes, src, len);
    /* data holds the offset until the arena stops moving. */
    e->tiles[e->count++] = (struct mf_delta_tile){index, (const uint8_t *)(uintptr_t)e->bytes, len};
    e->bytes += len;
    return 0;
}

int mf_delta_codec_encode(struct mf_delta_encoding *e, const float *rgb, int width, int height,
                          int tile, int codec)
{
    memset(e, 0, sizeof(*e));
    int rc = mf_delta_codec_grid(&e->grid, width, height, tile);
    if (rc < 0)
        return rc;
    if (!known_codec(codec))
        return MF_EPROTO;
    e->codec = codec;
    /* A raw tile needs only its gathered floats: no zstd context, planes
     * or output buffer for each delta. */
    size_t most = (size_t)tile * (size_t)tile * 3;
    int zstd = codec != MF_DELTA_CODEC_RAW;
    struct scratch s = {zstd ? ZSTD_createCCtx() : NULL, malloc(most * sizeof(float)),
                        zstd ? malloc(most * 4) : NULL, NULL,
                        ZSTD_compressBound(most * sizeof(float))};
    s.packed = zstd ? malloc(s.bound) : NULL;
    size_t arena_cap = 0, tiles_cap = 0;
    rc = s.tile && (!zstd || (s.cctx && s.plane && s.packed)) ? 0 : MF_ENOMEM;
    uint32_t total = e->grid.cols * e->grid.rows;
    for (uint32_t i = 0; i < total && rc == 0; i++) {
        struct mf_delta_rect r = mf_delta_codec_rect(&e->grid, i);
        if (gather(rgb, width, r, s.tile))
            rc = append_tile(e, &arena_cap, &s, (size_t)r.w * (size_t)r.h * 3, i, &tiles_cap);
    }
    for (size_t i = 0; i < e->count; i++)
        e->tiles[i].data = e->arena + (uintptr_t)e->tiles[i].data;
    ZSTD_freeCCtx(s.cctx);
    free(s.tile);
    free(s.plane);
    free(s.packed);
    return rc;
}

void mf_delta_codec_encoding_close(struct mf_delta_encoding *e)
{
    free(e->tiles);
    free(e->arena);
    memset(e, 0, sizeof(*e));
}

size_t mf_delta_codec_split(const struct mf_delta_encoding *e, size_t budget, size_t *starts)
{
    size_t parts = 0, used = 0;
    starts[0] = 0;
    for (size_t i = 0; i < e->count; i++) {
        if (i > starts[parts] && used + e->tiles[i].len > budget) {
            starts[++parts] = i;
            used = 0;
        }
        used += e->tiles[i].len;
    }
    starts[++parts] = e->count;
    return parts;
}

int mf_delta_codec_check_kind(struct mf_delta_grid *g, int width, int height, int tile, int codec,
                              char *why, size_t why_len)
{
    if (mf_delta_codec_grid(g, width, height, tile) < 0) {
        snprintf(why, why_len, "tile size %d for a %dx%d film (expected %d to %d)", tile, width,
                 height, MF_DELTA_TILE_MIN, MF_DELTA_TILE_MAX);
        return MF_EPROTO;
    }
    if (!known_codec(codec)) {
        snprintf(why, why_len, "unknown tile codec %d", codec);
        return MF_EPROTO;
    }
    return 0;
}

int mf_delta_codec_decoder_init(struct mf_delta_decoder *d, int width, int height, int tile,
                                int codec, char *why, size_t why_len)
{
    memset(d, 0, sizeof(*d));
    d->prev = UINT32_MAX;
    if (mf_delta_codec_check_kind(&d->grid, width, height, tile, codec, why, why_len) < 0)
        return MF_EPROTO;
    d->codec = codec;
    if (codec == MF_DELTA_CODEC_RAW)
        return 0; /* decoded by a copy: no zstd context or planes */
    d->dctx = ZSTD_createDCtx();
    d->planes = malloc((size_t)tile * (size_t)tile * 3 * sizeof(float));
    return d->dctx && d->planes ? 0 : MF_ENOMEM;
}

void mf_delta_codec_decoder_close(struct mf_delta_decoder *d)
{
    ZSTD_freeDCtx(d->dctx);
    free(d->planes);
    memset(d, 0, sizeof(*d));
}

int mf_delta_codec_check_tile(const struct mf_delta_grid *g, int codec, uint32_t prev,
                              uint32_t index, const uint8_t *data, size_t len,
                              struct mf_delta_rect *r, char *why, size_t why_len)
{
    uint64_t total = (uint64_t)g->cols * g->rows;
    if (index >= total || (prev != UINT32_MAX && index <= prev)) {
        snprintf(why, why_len, "tile %u out of range or not after tile %lld (%llu tiles)", index,
                 prev == UINT32_MAX ? -1LL : (long long)prev, (unsigned long long)total);
        return MF_EPROTO;
    }
    *r = mf_delta_codec_rect(g, index);
    size_t want = (size_t)r->w * (size_t)r->h * 3 * sizeof(float);
    if (codec == MF_DELTA_CODEC_RAW) {
        if (data != NULL && len == want)
            return 0;
        snprintf(why, why_len, "raw tile %u has %zu bytes, not %zu", index, len, want);
        return MF_EPROTO;
    }
    /* Exactly one frame, declaring the tile's exact size, before any work:
     * a frame that claims more cannot make this process allocate it. */
    if (data == NULL || len == 0 || ZSTD_findFrameCompressedSize(data, len) != len ||
        ZSTD_getFrameContentSize(data, len) != want) {
        snprintf(why, why_len, "tile %u is not one zstd frame of %zu bytes", index, want);
        return MF_EPROTO;
    }
    return 0;
}

int mf_delta_codec_decode_tile(struct mf_delta_decoder *d, uint32_t index, const uint8_t *data,
                               size_t len, float *out, struct mf_delta_rect *r, char *why,
                               size_t why_len)
{
    int rc =
        mf_delta_codec_check_tile(&d->grid, d->codec, d->prev, index, data, len, r, why, why_len);
    if (rc < 0)
        return rc;
    size_t n = (size_t)r->w * (size_t)r->h * 3, want = n * sizeof(float);
    if (d->codec == MF_DELTA_CODEC_RAW) {
        memcpy(out, data, want);
        d->prev = index;
        return 0;
    }
    void *dst = d->codec == MF_DELTA_CODEC_SHUFFLE_ZSTD ? (void *)d->planes : (void *)out;
    size_t got = ZSTD_decompressDCtx(d->dctx, dst, want, data, len);
    if (ZSTD_isError(got) || got != want) {
        snprintf(why, why_len, "tile %u does not decompress to %zu bytes", index, want);
        return MF_EPROTO;
    }
    if (d->codec == MF_DELTA_CODEC_SHUFFLE_ZSTD)
        unshuffle(d->planes, n, (uint8_t *)out);
    d->prev = index;
    return 0;
}
