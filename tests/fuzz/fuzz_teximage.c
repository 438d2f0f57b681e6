/* mf_teximage_decode (TGA, PNG, PFM and EXR from memory) on arbitrary
 * bytes; the last byte picks the encoding. */
#include <stdint.h>

#include "image/teximage.h"

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size);

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    static const enum mf_teximage_encoding encodings[3] = {MF_TEXIMAGE_SRGB, MF_TEXIMAGE_LINEAR,
                                                           MF_TEXIMAGE_GAMMA};
    enum mf_teximage_encoding e = encodings[size > 0 ? data[size - 1] % 3 : 0];
    struct mf_teximage img;
    char err[512];
    if (mf_teximage_decode(data, size, "fuzz.img", e, 2.2f, &img, err, sizeof(err)) == 0)
        mf_teximage_close(&img);
    return 0;
}
