#include "image/teximage.h"

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"
#include "image/exr.h"

/* stb_image decodes only TGA and PNG here, from memory; this is the one
 * file that compiles it. Its header is a system header (see CMakeLists.txt),
 * so the project's warnings do not apply to its code. */
#define STBI_ONLY_PNG
#define STBI_ONLY_TGA
#define STBI_NO_STDIO
#define STBI_NO_LINEAR
#define STBI_MAX_DIMENSIONS MF_TEXIMAGE_MAX_SIDE
#define STB_IMAGE_IMPLEMENTATION
#include <stb_image.h>

/* A whole file is read into memory, and no texture needs more. */
#define MAX_FILE_BYTES ((size_t)1 << 32)

/* Deflate cannot expand one input byte to more than 1032 output bytes,
 * whatever the encoder, so a PNG whose rows exceed that many times its IDAT
 * bytes is corrupt, and is refused before stb_image allocates for them. */
#define DEFLATE_MAX_RATIO 1032

#define TGA_HEADER_SIZE 18

static const uint8_t png_magic[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1a, '\n'};
static const uint8_t exr_magic[4] = {0x76, 0x2f, 0x31, 0x01};

static int check_size(const char *name, uint64_t w, uint64_t h, char *err, size_t err_size)
{
    if (w == 0 || h == 0) {
        snprintf(err, err_size, "%s: empty image (%llux%llu)", name, (unsigned long long)w,
                 (unsigned long long)h);
        return MF_EIMAGE;
    }
    if (w > MF_TEXIMAGE_MAX_SIDE || h > MF_TEXIMAGE_MAX_SIDE || w * h > MF_TEXIMAGE_MAX_PIXELS) {
        snprintf(err, err_size,
                 "%s: image too large (%llux%llu; at most %d per side and %zu pixels)", name,
                 (unsigned long long)w, (unsigned long long)h, MF_TEXIMAGE_MAX_SIDE,
                 MF_TEXIMAGE_MAX_PIXELS);
        return MF_ETOOBIG;
    }
    return 0;
}

static int truncated(const char *name, const char *what, char *err, size_t err_size)
{
    snprintf(err, err_size, "%s: truncated %s", name, what);
    return MF_EIMAGE;
}

/* The sRGB decoding curve, or a plain power, of c in [0, 1]. */
static float to_linear(double c, enum mf_teximage_encoding encoding, float gamma)
{
    switch (encoding) {
    case MF_TEXIMAGE_LINEAR:
        return (float)c;
    case MF_TEXIMAGE_GAMMA:
        return (float)pow(c, (double)gamma);
    case MF_TEXIMAGE_SRGB:
    default:
        return (float)(c <= 0.04045 ? c / 12.92 : pow((c + 0.055) / 1.055, 2.4));
    }
}

/* Converts n pixels of `channels` integer samples (8 or 16 bits) to linear
 * floats; the fourth channel is alpha and stays linear. */
static void convert_samples(const void *samples, int bits, size_t n, int channels,
                            enum mf_teximage_encoding encoding, float gamma, float *out)
{
    if (bits == 8) {
        float table[256];
        for (int v = 0; v < 256; v++)
            table[v] = to_linear(v / 255.0, encoding, gamma);
        const uint8_t *s = samples;
        for (size_t i = 0; i < n * (size_t)channels; i++)
            out[i] = (int)(i % (size_t)channels) == 3 ? (float)s[i] / 255.0f : table[s[i]];
        return;
    }
    const uint16_t *s = samples;
    for (size_t i = 0; i < n * (size_t)channels; i++)
        out[i] = (int)(i % (size_t)channels) == 3 ? (float)s[i] / 65535.0f
                                                  : to_linear(s[i] / 65535.0, encoding, gamma);
}

/* Decodes a TGA or PNG whose size has been checked. Grey and alpha is
 * widened to RGBA by stb_image. */
static int decode_stb(const uint8_t *bytes, size_t len, const char *name, const char *format,
                      enum mf_teximage_encoding encoding, float gamma, struct mf_teximage *out,
                      char *err, size_t err_size)
{
    int w, h, comp;
    if (!stbi_info_from_memory(bytes, (int)len, &w, &h, &comp)) {
        snprintf(err, err_size, "%s: corrupt %s: %s", name, format, stbi_failure_reason());
        return MF_EIMAGE;
    }
    int channels = comp == 2 ? 4 : comp;
    int bits = stbi_is_16_bit_from_memory(bytes, (int)len) ? 16 : 8;
    void *samples = bits == 16
                        ? (void *)stbi_load_16_from_memory(bytes, (int)len, &w, &h, &comp, channels)
                        : (void *)stbi_load_from_memory(bytes, (int)len, &w, &h, &comp, channels);
    if (samples == NULL) {
        snprintf(err, err_size, "%s: corrupt or truncated %s: %s", name, format,
                 stbi_failure_reason());
        return MF_EIMAGE;
    }
    size_t n = (size_t)w * (size_t)h;
    out->pixels = malloc(n * (size_t)channels * sizeof(float));
    if (out->pixels == NULL) {
        stbi_image_free(samples);
        snprintf(err, err_size, "%s: out of memory for %dx%d pixels", name, w, h);
        return MF_ENOMEM;
    }
    convert_samples(samples, bits, n, channels, encoding, gamma, out->pixels);
    stbi_image_free(samples);
    out->width = w;
    out->height = h;
    out->channels = channels;
    return 0;
}

static uint32_t read_be32(const uint8_t *p)
{
    return (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3];
}

/* Walks the chunks (length, type, data, CRC) up to a complete IEND, which
 * stb_image does not require, and adds up the IDAT lengths. Returns 0 if the
 * file ends first. */
static int png_chunks_complete(const uint8_t *b, size_t len, uint64_t *idat_bytes)
{
    size_t pos = sizeof(png_magic);
    *idat_bytes = 0;
    while (len - pos >= 12) {
        uint32_t n = read_be32(b + pos);
        if (n > len - pos - 12)
            return 0;
        if (memcmp(b + pos + 4, "IDAT", 4) == 0)
            *idat_bytes += n;
        if (memcmp(b + pos + 4, "IEND", 4) == 0)
            return 1;
        pos += 12 + (size_t)n;
    }
    return 0;
}

/* The IHDR chunk comes first: 8 bytes of magic, length and type, then
 * width, height, bit depth and colour type. */
static int decode_png(const uint8_t *bytes, size_t len, const char *name,
                      enum mf_teximage_encoding encoding, float gamma, struct mf_teximage *out,
                      char *err, size_t err_size)
{
    if (len < 33)
        return truncated(name, "PNG header", err, err_size);
    if (memcmp(bytes + 12, "IHDR", 4) != 0) {
        snprintf(err, err_size, "%s: corrupt PNG: no IHDR chunk first", name);
        return MF_EIMAGE;
    }
    uint64_t w = read_be32(bytes + 16), h = read_be32(bytes + 20);
    int rc = check_size(name, w, h, err, err_size);
    if (rc < 0)
        return rc;
    static const int samples_per_type[7] = {1, 0, 3, 1, 2, 0, 4};
    unsigned depth = bytes[24], type = bytes[25];
    uint64_t spp = type < 7 ? (uint64_t)samples_per_type[type] : 0;
    if (spp == 0 || depth == 0 || depth > 16) {
        snprintf(err, err_size, "%s: corrupt PNG: bit depth %u, colour type %u", name, depth, type);
        return MF_EIMAGE;
    }
    uint64_t idat;
    if (!png_chunks_complete(bytes, len, &idat))
        return truncated(name, "PNG (it ends before its IEND chunk)", err, err_size);
    uint64_t raw = h * (1 + (w * spp * depth + 7) / 8);
    if (raw / DEFLATE_MAX_RATIO > idat) {
        snprintf(err, err_size, "%s: corrupt PNG: %llu bytes of pixel data cannot hold %llux%llu",
                 name, (unsigned long long)idat, (unsigned long long)w, (unsigned long long)h);
        return MF_EIMAGE;
    }
    return decode_stb(bytes, len, name, "PNG", encoding, gamma, out, err, err_size);
}

/* The header fields of a TGA that stb_image accepts (its own test), or 0. */
static int tga_header_plausible(const uint8_t *b, size_t len)
{
    if (len < TGA_HEADER_SIZE || b[1] > 1)
        return 0;
    unsigned type = b[2], bpp = b[16];
    if (b[1] == 1 && type != 1 && type != 9)
        return 0;
    if (b[1] == 0 && type != 2 && type != 3 && type != 10 && type != 11)
        return 0;
    if (b[1] == 1 && bpp != 8 && bpp != 16)
        return 0;
    return bpp == 8 || bpp == 15 || bpp == 16 || bpp == 24 || bpp == 32;
}

/* stb_image reads past the end of a TGA as zeros, so the pixel data is
 * measured here: raw pixels, or RLE packets (a count byte, then one pixel
 * for a run or `count` pixels) until every pixel is covered. */
static int tga_data_complete(const uint8_t *b, size_t len, uint64_t pixels)
{
    size_t bytes_pp = (b[16] + 7u) / 8u;
    size_t pos = TGA_HEADER_SIZE + b[0];
    if (b[1] == 1) {
        /* stb_image skips `first` bytes, then reads the palette. */
        size_t first = (size_t)b[3] | (size_t)b[4] << 8;
        size_t entries = (size_t)b[5] | (size_t)b[6] << 8;
        pos += first + entries * ((b[7] + 7u) / 8u);
    }
    if (pos > len)
        return 0;
    if (b[2] < 9)
        return (len - pos) / bytes_pp >= pixels;
    uint64_t covered = 0;
    while (covered < pixels) {
        if (pos >= len)
            return 0;
        size_t count = (b[pos] & 0x7fu) + 1u;
        size_t data = b[pos] & 0x80u ? bytes_pp : count * bytes_pp;
        pos++;
        if (len - pos < data)
            return 0;
        pos += data;
        covered += count;
    }
    return 1;
}

static int decode_tga(const uint8_t *bytes, size_t len, const char *name,
                      enum mf_teximage_encoding encoding, float gamma, struct mf_teximage *out,
                      char *err, size_t err_size)
{
    uint64_t w = bytes[12] | (uint64_t)bytes[13] << 8, h = bytes[14] | (uint64_t)bytes[15] << 8;
    int rc = check_size(name, w, h, err, err_size);
    if (rc < 0)
        return rc;
    if (!tga_data_complete(bytes, len, w * h))
        return truncated(name, "TGA pixel data", err, err_size);
    return decode_stb(bytes, len, name, "TGA", encoding, gamma, out, err, err_size);
}

static int is_space(uint8_t c)
{
    return c == ' ' || c == '\t' || c == '\r' || c == '\n';
}

/* Skips white space, then copies one token of at most n - 1 bytes to buf.
 * Returns 0 when the token is missing or too long. */
static int pfm_token(const uint8_t *b, size_t len, size_t *pos, char *buf, size_t n)
{
    while (*pos < len && is_space(b[*pos]))
        (*pos)++;
    size_t k = 0;
    while (*pos < len && !is_space(b[*pos])) {
        if (k + 1 >= n)
            return 0;
        buf[k++] = (char)b[(*pos)++];
    }
    buf[k] = '\0';
    return k > 0 && *pos < len;
}

static int parse_dimension(const char *s, uint64_t *v)
{
    *v = 0;
    for (const char *p = s; *p; p++) {
        if (*p < '0' || *p > '9' || p - s >= 9)
            return 0;
        *v = *v * 10 + (uint64_t)(*p - '0');
    }
    return 1;
}

static float pfm_sample(const uint8_t *p, int little_endian)
{
    uint32_t u = little_endian ? (uint32_t)p[0] | (uint32_t)p[1] << 8 | (uint32_t)p[2] << 16 |
                                     (uint32_t)p[3] << 24
                               : read_be32(p);
    float f;
    memcpy(&f, &u, sizeof(f));
    return f;
}

/* "PF" (colour) or "Pf" (grey), width, height and scale separated by white
 * space, one white-space byte, then rows of 32-bit floats from the bottom
 * up, little-endian when the scale is negative. */
static int decode_pfm(const uint8_t *b, size_t len, const char *name, struct mf_teximage *out,
                      char *err, size_t err_size)
{
    char tok[4][32];
    size_t pos = 0;
    for (int i = 0; i < 4; i++)
        if (!pfm_token(b, len, &pos, tok[i], sizeof(tok[i])))
            return truncated(name, "or corrupt PFM header", err, err_size);
    pos++; /* the one white-space byte before the pixels */
    uint64_t w, h;
    char *end;
    double scale = strtod(tok[3], &end);
    int channels = strcmp(tok[0], "PF") == 0 ? 3 : strcmp(tok[0], "Pf") == 0 ? 1 : 0;
    if (channels == 0 || !parse_dimension(tok[1], &w) || !parse_dimension(tok[2], &h) ||
        *end != '\0' || !isfinite(scale) || scale == 0.0) {
        snprintf(err, err_size,
                 "%s: corrupt PFM header (expected PF or Pf, width, height and "
                 "a non-zero scale)",
                 name);
        return MF_EIMAGE;
    }
    int rc = check_size(name, w, h, err, err_size);
    if (rc < 0)
        return rc;
    size_t n = (size_t)(w * h) * (size_t)channels;
    if ((len - pos) / 4 < n)
        return truncated(name, "PFM pixel data", err, err_size);
    out->pixels = malloc(n * sizeof(float));
    if (out->pixels == NULL) {
        snprintf(err, err_size, "%s: out of memory", name);
        return MF_ENOMEM;
    }
    size_t row = (size_t)w * (size_t)channels;
    float k = (float)fabs(scale);
    for (size_t y = 0; y < h; y++) {
        const uint8_t *src = b + pos + 4 * row * ((size_t)h - 1 - y);
        for (size_t i = 0; i < row; i++) {
            float v = pfm_sample(src + 4 * i, scale < 0.0);
            out->pixels[y * row + i] = k == 1.0f ? v : v * k;
        }
    }
    out->width = (int)w;
    out->height = (int)h;
    out->channels = channels;
    return 0;
}

enum format { FORMAT_UNKNOWN, FORMAT_EXR, FORMAT_PNG, FORMAT_PFM, FORMAT_TGA };

static enum format detect_format(const uint8_t *b, size_t len)
{
    if (len >= sizeof(exr_magic) && memcmp(b, exr_magic, sizeof(exr_magic)) == 0)
        return FORMAT_EXR;
    if (len >= sizeof(png_magic) && memcmp(b, png_magic, sizeof(png_magic)) == 0)
        return FORMAT_PNG;
    if (len >= 2 && b[0] == 'P' && (b[1] == 'F' || b[1] == 'f'))
        return FORMAT_PFM;
    return tga_header_plausible(b, len) ? FORMAT_TGA : FORMAT_UNKNOWN;
}

static int decode_format(const uint8_t *bytes, size_t len, const char *name,
                         enum mf_teximage_encoding encoding, float gamma, struct mf_teximage *out,
                         char *err, size_t err_size)
{
    enum format format = detect_format(bytes, len);
    if ((format == FORMAT_PNG || format == FORMAT_TGA) && len > INT_MAX) {
        snprintf(err, err_size, "%s: file too large for the PNG and TGA decoder", name);
        return MF_ETOOBIG;
    }
    switch (format) {
    case FORMAT_EXR:
        return mf_exr_decode_texture(bytes, len, name, out, err, err_size);
    case FORMAT_PNG:
        return decode_png(bytes, len, name, encoding, gamma, out, err, err_size);
    case FORMAT_PFM:
        return decode_pfm(bytes, len, name, out, err, err_size);
    case FORMAT_TGA:
        return decode_tga(bytes, len, name, encoding, gamma, out, err, err_size);
    case FORMAT_UNKNOWN:
    default:
        snprintf(err, err_size, "%s: not a TGA, PNG, PFM or OpenEXR image", name);
        return MF_EUNSUPPORTED;
    }
}

int mf_teximage_decode(const uint8_t *bytes, size_t len, const char *name,
                       enum mf_teximage_encoding encoding, float gamma, struct mf_teximage *out,
                       char *err, size_t err_size)
{
    memset(out, 0, sizeof(*out));
    if (encoding == MF_TEXIMAGE_GAMMA && !(gamma > 0.0f && isfinite(gamma))) {
        snprintf(err, err_size, "%s: gamma must be positive and finite", name);
        return MF_EINVAL;
    }
    int rc = decode_format(bytes, len, name, encoding, gamma, out, err, err_size);
    if (rc < 0)
        mf_teximage_close(out);
    return rc;
}

static int read_file(const char *path, uint8_t **bytes, size_t *len, char *err, size_t err_size)
{
    FILE *f = fopen(path, "rb");
    if (f == NULL) {
        snprintf(err, err_size, "%s: cannot open: %s", path, strerror(errno));
        return MF_EIO;
    }
    int rc = MF_EIO;
    long size;
    if (fseek(f, 0, SEEK_END) != 0 || (size = ftell(f)) < 0 || fseek(f, 0, SEEK_SET) != 0) {
        snprintf(err, err_size, "%s: cannot read: %s", path, strerror(errno));
        goto done;
    }
    if ((unsigned long)size > MAX_FILE_BYTES) {
        snprintf(err, err_size, "%s: file too large (%ld bytes)", path, size);
        rc = MF_ETOOBIG;
        goto done;
    }
    *len = (size_t)size;
    *bytes = malloc(*len > 0 ? *len : 1);
    if (*bytes == NULL) {
        snprintf(err, err_size, "%s: out of memory for %ld bytes", path, size);
        rc = MF_ENOMEM;
        goto done;
    }
    if (fread(*bytes, 1, *len, f) != *len) {
        snprintf(err, err_size, "%s: cannot read: %s", path, strerror(errno));
        free(*bytes);
        goto done;
    }
    rc = 0;
done:
    fclose(f);
    return rc;
}

int mf_teximage_read(const char *path, enum mf_teximage_encoding encoding, float gamma,
                     struct mf_teximage *out, char *err, size_t err_size)
{
    memset(out, 0, sizeof(*out));
    uint8_t *bytes;
    size_t len;
    int rc = read_file(path, &bytes, &len, err, err_size);
    if (rc < 0)
        return rc;
    rc = mf_teximage_decode(bytes, len, path, encoding, gamma, out, err, err_size);
    free(bytes);
    return rc;
}

void mf_teximage_close(struct mf_teximage *img)
{
    free(img->pixels);
    memset(img, 0, sizeof(*img));
}
