#include "image/exr.h"

#include <openexr.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"
#include "base/log.h"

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

static int read_chunks(exr_context_t ctx, const char *layer, int width, int x0, int y0, int y1,
                       float *out)
{
    int32_t lines;
    if (exr_get_scanlines_per_chunk(ctx, 0, &lines) != EXR_ERR_SUCCESS)
        return MF_EEXR;
    exr_decode_pipeline_t dec;
    memset(&dec, 0, sizeof(dec));
    int initialized = 0, rc = 0;
    for (int y = y0; y <= y1; y += lines) {
        exr_chunk_info_t ci;
        if (exr_read_scanline_chunk_info(ctx, 0, y, &ci) != EXR_ERR_SUCCESS) {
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
        for (int i = 0; i < dec.channel_count; i++) {
            exr_coding_channel_info_t *ch = &dec.channels[i];
            ch->decode_to_ptr = NULL;
            for (int c = 0; c < 3; c++) {
                char name[128];
                channel_name(name, sizeof(name), layer, c);
                if (strcmp(name, ch->channel_name) != 0)
                    continue;
                ch->user_pixel_stride = 3 * sizeof(float);
                ch->user_line_stride = 3 * width * (int)sizeof(float);
                ch->user_bytes_per_element = sizeof(float);
                ch->user_data_type = EXR_PIXEL_FLOAT;
                size_t row = (size_t)(ci.start_y - y0);
                (void)x0;
                ch->decode_to_ptr = (uint8_t *)(out + 3 * row * (size_t)width + c);
            }
        }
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

static int has_channels(exr_context_t ctx, const char *layer)
{
    const exr_attr_chlist_t *list;
    if (exr_get_channels(ctx, 0, &list) != EXR_ERR_SUCCESS)
        return 0;
    int found = 0;
    for (int c = 0; c < 3; c++) {
        char name[128];
        channel_name(name, sizeof(name), layer, c);
        for (int i = 0; i < list->num_channels; i++)
            if (strcmp(list->entries[i].name.str, name) == 0) {
                found++;
                break;
            }
    }
    return found == 3;
}

int mf_exr_read(const char *path, const char *layer, int *width, int *height, float **rgb,
                char *err, size_t err_size)
{
    exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
    init.flags |= EXR_CONTEXT_FLAG_SILENT_HEADER_PARSE;
    exr_context_t ctx;
    exr_result_t r = exr_start_read(&ctx, path, &init);
    if (r != EXR_ERR_SUCCESS) {
        snprintf(err, err_size, "%s: cannot read as OpenEXR: %s", path,
                 exr_get_error_code_as_string(r));
        return MF_EEXR;
    }
    int rc = MF_EEXR;
    exr_storage_t storage;
    exr_attr_box2i_t dw;
    if (exr_get_storage(ctx, 0, &storage) != EXR_ERR_SUCCESS || storage != EXR_STORAGE_SCANLINE) {
        snprintf(err, err_size, "%s: only scanline EXR files are supported", path);
        goto done;
    }
    if (!has_channels(ctx, layer)) {
        snprintf(err, err_size, "%s: no %s%sR, G and B channels", path, layer, layer[0] ? "." : "");
        goto done;
    }
    if (exr_get_data_window(ctx, 0, &dw) != EXR_ERR_SUCCESS) {
        snprintf(err, err_size, "%s: no data window", path);
        goto done;
    }
    int w = dw.max.x - dw.min.x + 1, h = dw.max.y - dw.min.y + 1;
    if (w <= 0 || h <= 0 || (size_t)w * (size_t)h > ((size_t)1 << 28)) {
        snprintf(err, err_size, "%s: unreasonable image size %dx%d", path, w, h);
        goto done;
    }
    float *out = calloc((size_t)w * (size_t)h * 3, sizeof(float));
    if (out == NULL) {
        rc = MF_ENOMEM;
        goto done;
    }
    if ((rc = read_chunks(ctx, layer, w, dw.min.x, dw.min.y, dw.max.y, out)) < 0) {
        snprintf(err, err_size, "%s: corrupt or unreadable pixel data", path);
        free(out);
        goto done;
    }
    *width = w;
    *height = h;
    *rgb = out;
    rc = 0;
done:
    exr_finish(&ctx);
    return rc;
}
