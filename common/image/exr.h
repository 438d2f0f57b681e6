/* OpenEXR files through OpenEXR's C API (the only module that uses it).
 *
 * Images are interleaved float RGB, row-major from the top-left corner. */
#ifndef MF_IMAGE_EXR_H
#define MF_IMAGE_EXR_H

#include <stddef.h>
#include <stdint.h>

struct mf_teximage;

/* One RGB layer. An empty name gives channels R, G, B; "stderr" gives
 * stderr.R, stderr.G, stderr.B. rgb is borrowed for the call. */
struct mf_exr_layer {
    const char *name;
    const float *rgb;
};

/* Writes float32 channels, ZIP-compressed, to a temporary file next to path
 * and renames it into place, so readers never see half a file. */
int mf_exr_write(const char *path, int width, int height, const struct mf_exr_layer *layers,
                 int layer_count);

/* Reads layer `name` ("" for R, G, B) of a scanline EXR of any pixel type
 * as float RGB. *rgb is malloc'ed and owned by the caller. Refuses more
 * than 65536 pixels a side or 2^28 pixels, and chunks that claim more than
 * their compression can expand to. On failure, writes a reason to err. */
int mf_exr_read(const char *path, const char *name, int *width, int *height, float **rgb, char *err,
                size_t err_size);

/* Decodes a scanline EXR held in memory (bytes borrowed for the call; name
 * only labels messages) as a texture for mf_teximage_decode: channels R, G,
 * B and A give 4 channels, R, G, B give 3, Y and A give 4 (grey copied to
 * R, G and B), Y alone gives 1; any pixel type becomes float. Refuses more
 * than MF_TEXIMAGE_MAX_SIDE per side or MF_TEXIMAGE_MAX_PIXELS. On success
 * fills out, whose pixels the caller owns; on failure writes a reason to
 * err. */
int mf_exr_decode_texture(const uint8_t *bytes, size_t len, const char *name,
                          struct mf_teximage *out, char *err, size_t err_size);

#endif
