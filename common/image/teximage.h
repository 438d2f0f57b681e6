/* Texture and environment images decoded into linear float pixels.
 *
 * The format is chosen by the content, never by the file name: PNG, PFM and
 * OpenEXR by their magic bytes, and anything else that has a plausible TGA
 * header (TGA has no magic) as TGA. Supported:
 *   - TGA: 8 bits per channel (and 15/16-bit colour), grey, colour-mapped or
 *     true colour, uncompressed or RLE (stb_image);
 *   - PNG: 8 and 16 bits per channel, every colour type (stb_image);
 *   - PFM: grey "Pf" and colour "PF", either endianness; values are
 *     multiplied by |scale| when it is not 1, as pbrt-v4 does, and kept as
 *     stored otherwise (NaN and Inf are not filtered);
 *   - OpenEXR: scanline files, any pixel type, channels R, G, B [, A] or
 *     Y [, A] of the default layer (image/exr.c).
 * Hostile bytes give an error, never a crash, and a size beyond the limits
 * below, or beyond what the input could hold, is refused before any pixel
 * memory is allocated. */
#ifndef MF_IMAGE_TEXIMAGE_H
#define MF_IMAGE_TEXIMAGE_H

#include <stddef.h>
#include <stdint.h>

#define MF_TEXIMAGE_MAX_SIDE 16384
#define MF_TEXIMAGE_MAX_PIXELS ((size_t)1 << 28)

/* How 8- and 16-bit integer samples map to linear values (pbrt-v4's
 * "encoding" parameter). Alpha is always linear; float images (PFM, EXR)
 * are linear and ignore it. */
enum mf_teximage_encoding {
    MF_TEXIMAGE_SRGB,   /* the sRGB curve: c <= 0.04045 ? c/12.92 : ((c+0.055)/1.055)^2.4 */
    MF_TEXIMAGE_LINEAR, /* c */
    MF_TEXIMAGE_GAMMA   /* c^gamma */
};

struct mf_teximage {
    int width, height;
    int channels;  /* 1, 3 or 4 as stored (grey, RGB, RGBA); grey and alpha becomes 4 */
    float *pixels; /* width*height*channels floats, row-major from the top-left, linear */
};

/* Reads the image at path into out (pixels owned by the caller, freed by
 * mf_teximage_close). gamma is used only with MF_TEXIMAGE_GAMMA and must be
 * positive and finite. On failure returns a negative code (MF_EIO,
 * MF_EIMAGE for corrupt or truncated data, MF_EUNSUPPORTED, MF_ETOOBIG,
 * MF_ENOMEM, MF_EEXR, MF_EINVAL), leaves out zeroed and writes a reason
 * naming the file to err. */
int mf_teximage_read(const char *path, enum mf_teximage_encoding encoding, float gamma,
                     struct mf_teximage *out, char *err, size_t err_size);

/* The same from len bytes in memory, borrowed for the call; name labels the
 * messages. Every format, EXR included, decodes from memory. */
int mf_teximage_decode(const uint8_t *bytes, size_t len, const char *name,
                       enum mf_teximage_encoding encoding, float gamma, struct mf_teximage *out,
                       char *err, size_t err_size);

/* Frees the pixels and zeroes img; safe on a zeroed struct. */
void mf_teximage_close(struct mf_teximage *img);

#endif
