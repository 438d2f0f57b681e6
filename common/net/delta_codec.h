/* Tiled, compressed film deltas (protocol 1.2, docs/protocol.md).
 *
 * A delta's film (3 little-endian float32 per pixel, row-major) is cut into
 * square tiles of MF_DELTA_TILE pixels a side, the last column and row
 * narrower when the size is not a multiple. Only tiles with a value other
 * than zero are kept; each is compressed on its own with zstd, after a
 * byte shuffle (all first bytes of the floats, then all second bytes, ...)
 * that puts the slowly varying sign and exponent bytes together; or, where
 * bandwidth costs nothing (a loopback coordinator), sent as its bytes are.
 * Every codec is lossless: a decoded tile is bit-identical to the encoded
 * one, and a skipped tile adds nothing to a sum. A delta whose tiles do not fit one
 * frame is sent as several parts, each a range of tiles.
 *
 * Pure: no I/O, no protobuf. The decoder takes every argument from the
 * network and refuses, with MF_EPROTO, any that does not fit the film it is
 * decoded for: an unknown codec, a tile size out of bounds, a tile index
 * out of range or not after the previous one (so no tile twice), a
 * compressed frame that is not exactly one zstd frame, or one that does not
 * declare and decompress to exactly the tile's size, or a raw tile of any
 * other length than the tile's. */
#ifndef MF_NET_DELTA_CODEC_H
#define MF_NET_DELTA_CODEC_H

#include <stddef.h>
#include <stdint.h>

#define MF_DELTA_TILE 64
#define MF_DELTA_TILE_MIN 8
#define MF_DELTA_TILE_MAX 512

/* FilmDelta.tile_codec */
enum mf_delta_codec_kind {
    MF_DELTA_CODEC_ZSTD = 1,         /* zstd of the float32 bytes as they are */
    MF_DELTA_CODEC_SHUFFLE_ZSTD = 2, /* zstd of the byte planes (the default) */
    MF_DELTA_CODEC_RAW = 3,          /* the float32 bytes as they are (loopback) */
};

/* The tiles of a width x height film. */
struct mf_delta_grid {
    int width, height, tile;
    uint32_t cols, rows;
};

/* A tile's pixel rectangle. */
struct mf_delta_rect {
    int x, y, w, h;
};

/* One encoded tile; data points into its encoding's arena. */
struct mf_delta_tile {
    uint32_t index;
    const uint8_t *data;
    size_t len;
};

/* What mf_delta_codec_encode produced: the non-zero tiles in increasing
 * index order. The encoding owns tiles and arena. */
struct mf_delta_encoding {
    struct mf_delta_grid grid;
    int codec;
    struct mf_delta_tile *tiles;
    size_t count;
    size_t bytes; /* the compressed bytes of all tiles */
    uint8_t *arena;
};

/* 0, or MF_EPROTO when the sizes or the tile size are out of bounds
 * (width, height 1 .. 65536; tile MF_DELTA_TILE_MIN .. MF_DELTA_TILE_MAX). */
int mf_delta_codec_grid(struct mf_delta_grid *g, int width, int height, int tile);
/* The pixels of tile index (index < cols * rows). */
struct mf_delta_rect mf_delta_codec_rect(const struct mf_delta_grid *g, uint32_t index);

/* Encodes rgb (borrowed, 3 * width * height floats). Returns 0, MF_ENOMEM,
 * or MF_EPROTO for a bad size or codec. Close the encoding with
 * mf_delta_codec_encoding_close (also after a failure). */
int mf_delta_codec_encode(struct mf_delta_encoding *e, const float *rgb, int width, int height,
                          int tile, int codec);
void mf_delta_codec_encoding_close(struct mf_delta_encoding *e);

/* Splits e's tiles into parts of at most budget compressed bytes each (a
 * tile larger than budget is a part of its own). Writes the first tile of
 * each part to starts and starts[parts] = e->count, so starts needs room
 * for e->count + 2 entries (an empty delta is one part without tiles:
 * starts = {0, 0}). Returns the number of parts, at least 1. */
size_t mf_delta_codec_split(const struct mf_delta_encoding *e, size_t budget, size_t *starts);

/* A delta's decoder: the grid and codec it was sent with, and the last
 * tile decoded, so that a tile that is not after it (a duplicate, also one
 * in a later part of the same delta) is refused. It owns its buffers. */
struct mf_delta_decoder {
    struct mf_delta_grid grid;
    int codec;
    uint32_t prev; /* UINT32_MAX before the first tile */
    void *dctx;
    uint8_t *planes;
};

/* 0, MF_ENOMEM, or MF_EPROTO (reason in why) for a size, tile size or codec
 * out of bounds. Close with mf_delta_codec_decoder_close (also after a
 * failure). */
int mf_delta_codec_decoder_init(struct mf_delta_decoder *d, int width, int height, int tile,
                                int codec, char *why, size_t why_len);
void mf_delta_codec_decoder_close(struct mf_delta_decoder *d);
/* The checks of mf_delta_codec_decoder_init alone, with no allocation:
 * fills g, or returns MF_EPROTO (reason in why). */
int mf_delta_codec_check_kind(struct mf_delta_grid *g, int width, int height, int tile, int codec,
                              char *why, size_t why_len);
/* The checks of mf_delta_codec_decode_tile that need no decompression
 * (prev is the last index taken, UINT32_MAX before the first; codec one
 * mf_delta_codec_check_kind took): writes the tile's rectangle to r and
 * returns 0, or MF_EPROTO (reason in why). A tile that passes them decodes
 * to exactly its rectangle's floats, or the decoder refuses it. */
int mf_delta_codec_check_tile(const struct mf_delta_grid *g, int codec, uint32_t prev,
                              uint32_t index, const uint8_t *data, size_t len,
                              struct mf_delta_rect *r, char *why, size_t why_len);

/* Decodes the next tile: index must be below the tile count and above the
 * last one decoded. Writes the tile's 3 * w * h floats to out, which has
 * room for 3 * tile * tile, and its rectangle to r. Returns 0, MF_ENOMEM
 * or MF_EPROTO (reason in why). */
int mf_delta_codec_decode_tile(struct mf_delta_decoder *d, uint32_t index, const uint8_t *data,
                               size_t len, float *out, struct mf_delta_rect *r, char *why,
                               size_t why_len);

#endif
