/* PNG previews of linear images.
 *
 * Tone map, documented in docs/scene-format.md: each channel is multiplied
 * by 2^exposure, clamped to [0, 1] and encoded with the sRGB transfer curve
 * into 8 bits. Non-finite values are written as 0. */
#ifndef MF_IMAGE_PNG_H
#define MF_IMAGE_PNG_H

#include <stddef.h>

/* rgb is interleaved linear float RGB, borrowed for the call. */
int mf_png_write_preview(const char *path, int width, int height, const float *rgb, float exposure);

/* The same PNG in memory: *out (malloc'd, the caller frees it) holds *len
 * bytes. */
int mf_png_encode_preview(int width, int height, const float *rgb, float exposure, void **out,
                          size_t *len);

/* The 8-bit value the tone map gives to linear v at exposure 0. */
unsigned char mf_png_tonemap(float v);

#endif
