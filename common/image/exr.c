#include "image/exr.h"

#include <openexr.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"
#include "base/log.h"
#include "image/teximage.h"

#define MAX_CHANNELS 48

static void channel_name(char *out, size_t n, const char *layer, int c)
{
    static const char rgb[] = "RGB";
    if (layer == NULL || layer[0] == '\0')
        snprintf(out, n, "%c", rgb[c]);
    else
        snprintf(out, n, "%s.%c", layer, rgb[c]);
}

/* Maps the encoder's channel list (sorted by name) back to our layers. */
static int bind_channels(exr_encode_pipeline_t *enc, int width, const struct mf_exr_layer *layers,
                         int layer_count, int y)
{
    for (int i = 0; i < enc->channel_count; i++) {
        exr_coding_channel_info_t *ch = &enc->channels[i];
        int found = 0;
        for (int l = 0; l < layer_count && !found; l++) {
            for (int c = 0; c < 3; c++) {
                char name[128];
                channel_name(name, sizeof(name), layers[l].name, c);
                if (strcmp(name, ch->channel_name) != 0)
                    continue;
                ch->user_pixel_stride = 3 * sizeof(float);
                ch->user_line_stride = 3 * width * (int)sizeof(float);
                ch->user_bytes_per_element = sizeof(float);
                ch->user_data_type = EXR_PIXEL_FLOAT;
                ch->encode_from_ptr =
                    (const uint8_t *)(layers[l].rgb + 3 * (size_t)y * (size_t)width + c);
                found = 1;
                break;
            }
        }
        if (!found)
            return MF_EEXR;
    }
    return 0;
}

/* OpenEXR 3.1 (Debian 12) keeps a chunk's zlib output when it is exactly
 * as long as the raw pixels, and its reader, seeing equal sizes, takes it
 * for raw pixels: one corrupt 16-line band in perhaps one image in ten
 * thousand. Such chunks are stored raw here, as later releases do
 * (OpenEXR issue 2306). The library's routine for this compression is
 * kept per thread, as writers may run on several. */
static _Thread_local exr_result_t (*library_compress)(exr_encode_pipeline_t *);

static exr_result_t compress_or_store(exr_encode_pipeline_t *enc)
{
    exr_result_t r = library_compress(enc);
    if (r == EXR_ERR_SUCCESS && enc->compressed_bytes == enc->packed_bytes &&
        enc->compressed_buffer != enc->packed_buffer)
        memcpy(enc->compressed_buffer, enc->packed_buffer, enc->packed_bytes);
    return r;
}

static int write_chunks(exr_context_t ctx, int width, int height, const struct mf_exr_layer *layers,
                        int layer_count)
{
    int32_t lines;
    if (exr_get_scanlines_per_chunk(ctx, 0, &lines) != EXR_ERR_SUCCESS)
        return MF_EEXR;
    exr_encode_pipeline_t enc;
    memset(&enc, 0, sizeof(enc));
    int initialized = 0, rc = 0;
    for (int y = 0; y < height; y += lines) {
        exr_chunk_info_t ci;
        if (exr_write_scanline_chunk_info(ctx, 0, y, &ci) != EXR_ERR_SUCCESS) {
            rc = MF_EEXR;
            break;
        }
        exr_result_t r = initialized ? exr_encoding_update(ctx, 0, &ci, &enc)
                                     : exr_encoding_initialize(ctx, 0, &ci, &enc);
        if (r != EXR_ERR_SUCCESS) {
            rc = MF_EEXR;
            break;
        }
        initialized = 1;
        if ((rc = bind_channels(&enc, width, layers, layer_count, y)) < 0)
            break;
        if (exr_encoding_choose_default_routines(ctx, 0, &enc) != EXR_ERR_SUCCESS) {
            rc = MF_EEXR;
            break;
        }
        if (enc.compress_fn) {
            library_compress = enc.compress_fn;
            enc.compress_fn = compress_or_store;
        }
        if (exr_encoding_run(ctx, 0, &enc) != EXR_ERR_SUCCESS) {
            rc = MF_EEXR;
            break;
        }
    }
    if (initialized)
        exr_encoding_destroy(ctx, &enc);
    return rc;
}

int mf_exr_write(const char *path, int width, int height, const struct mf_exr_layer *layers,
                 int layer_count)
{
    if (width <= 0 || height <= 0 || layer_count <= 0 || 3 * layer_count > MAX_CHANNELS)
        return MF_EINVAL;
    char tmp[4096];
    if (snprintf(tmp, sizeof(tmp), "%s.tmp", path) >= (int)sizeof(tmp))
        return MF_EINVAL;
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    exr_context_t ctx;
    if (exr_start_write(&ctx, tmp, EXR_WRITE_FILE_DIRECTLY, &init) != EXR_ERR_SUCCESS)
        return MF_EIO;
    int part, rc = MF_EEXR;
    if (exr_add_part(ctx, "", EXR_STORAGE_SCANLINE, &part) != EXR_ERR_SUCCESS ||
        exr_initialize_required_attr_simple(ctx, part, width, height, EXR_COMPRESSION_ZIP) !=
            EXR_ERR_SUCCESS)
        goto fail;
    for (int l = 0; l < layer_count; l++) {
        for (int c = 0; c < 3; c++) {
            char name[128];
            channel_name(name, sizeof(name), layers[l].name, c);
            if (exr_add_channel(ctx, part, name, EXR_PIXEL_FLOAT, EXR_PERCEPTUALLY_LOGARITHMIC, 1,
                                1) != EXR_ERR_SUCCESS)
                goto fail;
        }
    }
    if (exr_write_header(ctx) != EXR_ERR_SUCCESS)
        goto fail;
    if ((rc = write_chunks(ctx, width, height, layers, layer_count)) < 0)
        goto fail;
    if (exr_finish(&ctx) != EXR_ERR_SUCCESS) {
        remove(tmp);
        return MF_EIO;
    }
    if (rename(tmp, path) != 0) {
        remove(tmp);
        return MF_EIO;
    }
    return 0;
fail:
    exr_finish(&ctx);
    remove(tmp);
    return rc;
}

/* Where the channels of part 0 go in an interleaved float image: the
 * channel names[i] is decoded to element i of each pixel, and an element
 * whose name is empty is left alone. */
struct channel_map {
    char names[4][128];
    int stride;
};

static void bind_decoding(exr_decode_pipeline_t *dec, const struct channel_map *map, int width,
                          float *rows)
{
    for (int i = 0; i < dec->channel_count; i++) {
        exr_coding_channel_info_t *ch = &dec->channels[i];
        ch->decode_to_ptr = NULL;
        for (int c = 0; c < map->stride; c++) {
            if (map->names[c][0] == '\0' || strcmp(map->names[c], ch->channel_name) != 0)
                continue;
            ch->user_pixel_stride = map->stride * (int)sizeof(float);
            ch->user_line_stride = map->stride * width * (int)sizeof(float);
            ch->user_bytes_per_element = sizeof(float);
            ch->user_data_type = EXR_PIXEL_FLOAT;
            ch->decode_to_ptr = (uint8_t *)(rows + c);
        }
    }
}

static int read_chunks(exr_context_t ctx, const struct channel_map *map, int width, int y0, int y1,
                       float *out)
{
    int32_t lines;
    if (exr_get_scanlines_per_chunk(ctx, 0, &lines) != EXR_ERR_SUCCESS || lines <= 0)
        return MF_EEXR;
    exr_decode_pipeline_t dec;
    memset(&dec, 0, sizeof(dec));
    int initialized = 0, rc = 0;
    for (int64_t y = y0; y <= y1; y += lines) {
        exr_chunk_info_t ci;
        if (exr_read_scanline_chunk_info(ctx, 0, (int)y, &ci) != EXR_ERR_SUCCESS) {
            rc = MF_EEXR;
            break;
        }
        /* The chunk must lie inside the image it is decoded into. */
        if (ci.start_y < y0 || ci.height <= 0 || (int64_t)ci.start_y + ci.height - 1 > y1 ||
            ci.width != width) {
            rc = MF_EEXR;
            break;
        }
        exr_result_t r = initialized ? exr_decoding_update(ctx, 0, &ci, &dec)
                                     : exr_decoding_initialize(ctx, 0, &ci, &dec);
        if (r != EXR_ERR_SUCCESS) {
            rc = MF_EEXR;
            break;
        }
        initialized = 1;
        size_t row = (size_t)(ci.start_y - y0);
        bind_decoding(&dec, map, width, out + (size_t)map->stride * row * (size_t)width);
        if (exr_decoding_choose_default_routines(ctx, 0, &dec) != EXR_ERR_SUCCESS ||
            exr_decoding_run(ctx, 0, &dec) != EXR_ERR_SUCCESS) {
            rc = MF_EEXR;
            break;
        }
    }
    if (initialized)
        exr_decoding_destroy(ctx, &dec);
    return rc;
}

/* The most one stored byte of a chunk can expand to where the compression
 * bounds it by construction, or 0. Deflate (ZIP) cannot exceed 1032; PXR24
 * deflates at most 3 bytes of every 4; EXR's RLE turns two bytes into a
 * run of at most 128. */
static uint64_t max_expansion(uint8_t compression)
{
    switch (compression) {
    case EXR_COMPRESSION_NONE:
        return 1;
    case EXR_COMPRESSION_RLE:
        return 64;
    case EXR_COMPRESSION_ZIPS:
    case EXR_COMPRESSION_ZIP:
        return 1032;
    case EXR_COMPRESSION_PXR24:
        return 1376;
    default:
        return 0;
    }
}

/* Reads every chunk's leader before the image is allocated, so a few bytes
 * claiming a large image are refused: the file must hold a chunk for every
 * band of lines, none expanding more than its compression can. */
static int check_chunks(exr_context_t ctx, int y0, int y1)
{
    int32_t lines;
    if (exr_get_scanlines_per_chunk(ctx, 0, &lines) != EXR_ERR_SUCCESS || lines <= 0)
        return MF_EEXR;
    for (int64_t y = y0; y <= y1; y += lines) {
        exr_chunk_info_t ci;
        if (exr_read_scanline_chunk_info(ctx, 0, (int)y, &ci) != EXR_ERR_SUCCESS)
            return MF_EEXR;
        uint64_t k = max_expansion(ci.compression);
        if (k != 0 && ci.unpacked_size / k > ci.packed_size)
            return MF_EEXR;
    }
    return 0;
}

/* A channel of part 0 at full resolution, or NULL. Subsampled channels are
 * refused: the decoder would write them with the full image's strides. */
static const exr_attr_chlist_entry_t *find_channel(exr_context_t ctx, const char *name)
{
    const exr_attr_chlist_t *list;
    if (exr_get_channels(ctx, 0, &list) != EXR_ERR_SUCCESS)
        return NULL;
    for (int i = 0; i < list->num_channels; i++) {
        const exr_attr_chlist_entry_t *e = &list->entries[i];
        if (strcmp(e->name.str, name) == 0)
            return e->x_sampling == 1 && e->y_sampling == 1 ? e : NULL;
    }
    return NULL;
}

static int has_channels(exr_context_t ctx, const struct channel_map *map)
{
    for (int c = 0; c < map->stride; c++)
        if (map->names[c][0] != '\0' && find_channel(ctx, map->names[c]) == NULL)
            return 0;
    return 1;
}

/* Checks part 0 is a scanline image of at most max_pixels and decodes the
 * mapped channels into a calloc'ed image. */
static int read_part(exr_context_t ctx, const char *name, const struct channel_map *map,
                     size_t max_pixels, int *width, int *height, float **pixels, char *err,
                     size_t err_size)
{
    exr_storage_t storage;
    if (exr_get_storage(ctx, 0, &storage) != EXR_ERR_SUCCESS || storage != EXR_STORAGE_SCANLINE) {
        snprintf(err, err_size, "%s: only scanline EXR files are supported", name);
        return MF_EUNSUPPORTED;
    }
    exr_attr_box2i_t dw;
    if (exr_get_data_window(ctx, 0, &dw) != EXR_ERR_SUCCESS) {
        snprintf(err, err_size, "%s: no data window", name);
        return MF_EEXR;
    }
    int64_t w = (int64_t)dw.max.x - dw.min.x + 1, h = (int64_t)dw.max.y - dw.min.y + 1;
    if (w <= 0 || h <= 0 || w > INT32_MAX || h > INT32_MAX || (uint64_t)(w * h) > max_pixels) {
        snprintf(err, err_size, "%s: image too large or empty (%lldx%lld)", name, (long long)w,
                 (long long)h);
        return MF_ETOOBIG;
    }
    if (check_chunks(ctx, dw.min.y, dw.max.y) < 0) {
        snprintf(err, err_size, "%s: corrupt or truncated EXR chunk table", name);
        return MF_EEXR;
    }
    float *out = calloc((size_t)w * (size_t)h * (size_t)map->stride, sizeof(float));
    if (out == NULL) {
        snprintf(err, err_size, "%s: out of memory for %lldx%lld pixels", name, (long long)w,
                 (long long)h);
        return MF_ENOMEM;
    }
    int rc = read_chunks(ctx, map, (int)w, dw.min.y, dw.max.y, out);
    if (rc < 0) {
        snprintf(err, err_size, "%s: corrupt or truncated EXR pixel data", name);
        free(out);
        return rc;
    }
    *width = (int)w;
    *height = (int)h;
    *pixels = out;
    return 0;
}

static int start_read(exr_context_t *ctx, const char *path, exr_context_initializer_t *init,
                      char *err, size_t err_size)
{
    init->flags |= EXR_CONTEXT_FLAG_SILENT_HEADER_PARSE;
    exr_result_t r = exr_start_read(ctx, path, init);
    if (r != EXR_ERR_SUCCESS) {
        snprintf(err, err_size, "%s: cannot read as OpenEXR: %s", path,
                 exr_get_error_code_as_string(r));
        return MF_EEXR;
    }
    return 0;
}

int mf_exr_read(const char *path, const char *layer, int *width, int *height, float **rgb,
                char *err, size_t err_size)
{
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    exr_context_t ctx;
    int rc = start_read(&ctx, path, &init, err, err_size);
    if (rc < 0)
        return rc;
    struct channel_map map = {.stride = 3};
    for (int c = 0; c < 3; c++)
        channel_name(map.names[c], sizeof(map.names[c]), layer, c);
    if (!has_channels(ctx, &map)) {
        snprintf(err, err_size, "%s: no %s%sR, G and B channels", path, layer, layer[0] ? "." : "");
        rc = MF_EEXR;
    } else {
        rc = read_part(ctx, path, &map, (size_t)1 << 28, width, height, rgb, err, err_size);
    }
    exr_finish(&ctx);
    return rc;
}

struct memory_file {
    const uint8_t *bytes;
    size_t len;
};

static int64_t on_read(exr_const_context_t ctx, void *user, void *buffer, uint64_t sz,
                       uint64_t offset, exr_stream_error_func_ptr_t error_cb)
{
    (void)ctx;
    (void)error_cb;
    const struct memory_file *f = user;
    if (offset >= f->len)
        return 0;
    size_t n = f->len - (size_t)offset < sz ? f->len - (size_t)offset : (size_t)sz;
    memcpy(buffer, f->bytes + offset, n);
    return (int64_t)n;
}

static int64_t on_query_size(exr_const_context_t ctx, void *user)
{
    (void)ctx;
    const struct memory_file *f = user;
    return (int64_t)f->len;
}

/* A texture's caller gets one reason in err; OpenEXR's own messages would
 * only repeat it on stderr. */
static void on_error(exr_const_context_t ctx, exr_result_t code, const char *msg)
{
    (void)ctx;
    (void)code;
    (void)msg;
}

/* Texture channels in order of preference: colour with alpha, colour, grey
 * with alpha (spread to RGB after decoding), grey. */
static int choose_texture_channels(exr_context_t ctx, struct channel_map *map, int *grey)
{
    static const char *const choices[4][4] = {
        {"R", "G", "B", "A"}, {"R", "G", "B", ""}, {"Y", "", "", "A"}, {"Y", "", "", ""}};
    static const int strides[4] = {4, 3, 4, 1};
    for (int k = 0; k < 4; k++) {
        memset(map, 0, sizeof(*map));
        map->stride = strides[k];
        for (int c = 0; c < map->stride; c++)
            snprintf(map->names[c], sizeof(map->names[c]), "%s", choices[k][c]);
        if (has_channels(ctx, map)) {
            *grey = k >= 2;
            return 1;
        }
    }
    return 0;
}

int mf_exr_decode_texture(const uint8_t *bytes, size_t len, const char *name,
                          struct mf_teximage *out, char *err, size_t err_size)
{
    struct memory_file file = {bytes, len};
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.user_data = &file;
    init.read_fn = on_read;
    init.size_fn = on_query_size;
    init.error_handler_fn = on_error;
    init.max_image_width = MF_TEXIMAGE_MAX_SIDE;
    init.max_image_height = MF_TEXIMAGE_MAX_SIDE;
    exr_context_t ctx;
    int rc = start_read(&ctx, name, &init, err, err_size);
    if (rc < 0)
        return rc;
    struct channel_map map;
    int grey = 0;
    if (!choose_texture_channels(ctx, &map, &grey)) {
        snprintf(err, err_size, "%s: no full-resolution R, G, B or Y channels", name);
        rc = MF_EUNSUPPORTED;
        goto done;
    }
    int w, h;
    float *px;
    rc = read_part(ctx, name, &map, MF_TEXIMAGE_MAX_PIXELS, &w, &h, &px, err, err_size);
    if (rc < 0)
        goto done;
    if (grey && map.stride == 4)
        for (size_t i = 0; i < (size_t)w * (size_t)h; i++)
            px[4 * i + 1] = px[4 * i + 2] = px[4 * i];
    out->width = w;
    out->height = h;
    out->channels = map.stride;
    out->pixels = px;
done:
    exr_finish(&ctx);
    return rc;
}
