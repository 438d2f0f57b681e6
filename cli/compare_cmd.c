/* metrofarm compare IMAGE REFERENCE: relMSE (epsilon 0.01), MSE and SMAPE
 * of an image against a reference, in luminance, and relMSE per colour
 * channel, over the pixels the mask keeps: non-finite reference pixels are
 * left out, and with --mask-above L also every pixel within --ring R
 * pixels (default 3) of a reference pixel brighter than L (directly seen
 * emitters, whose filtered edges differ between renderers). No outlier is
 * trimmed otherwise.
 *
 * Either image may be OpenEXR, PFM or PNG (image/teximage.c decides by the
 * content), so another renderer's PFM compares as it is. A reference k
 * times the image's size in both directions (k a whole number) is first
 * box-filtered down to it, so a published full-size reference serves a
 * smaller render. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "image/teximage.h"
#include "render_cmd.h"
#include "stats/convergence.h"

#define USAGE "usage: metrofarm compare IMAGE REFERENCE [--mask-above L] [--ring R]\n"

/* The image's pixels as RGB (grey repeated, alpha dropped); NULL when out
 * of memory. */
static float *rgb_of(const struct mf_teximage *t)
{
    size_t n = (size_t)t->width * (size_t)t->height;
    float *rgb = malloc(3 * n * sizeof(float));
    for (size_t p = 0; rgb && p < n; p++)
        for (int k = 0; k < 3; k++)
            rgb[3 * p + k] = t->pixels[(size_t)t->channels * p + (t->channels >= 3 ? k : 0)];
    return rgb;
}

static int read_rgb(const char *path, int *w, int *h, float **rgb)
{
    struct mf_teximage t;
    char err[600];
    if (mf_teximage_read(path, MF_TEXIMAGE_SRGB, 1.0f, &t, err, sizeof(err)) < 0) {
        fprintf(stderr, "metrofarm compare: %s\n", err);
        return -1;
    }
    *w = t.width;
    *h = t.height;
    *rgb = rgb_of(&t);
    mf_teximage_close(&t);
    if (*rgb == NULL) {
        fprintf(stderr, "metrofarm compare: out of memory for %s\n", path);
        return -1;
    }
    return 0;
}

/* The k x k box filter of a (w k) x (h k) image, in place. */
static void box_down(float *rgb, int w, int h, int k)
{
    int rw = w * k;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            for (int c = 0; c < 3; c++) {
                double sum = 0.0;
                for (int dy = 0; dy < k; dy++)
                    for (int dx = 0; dx < k; dx++)
                        sum +=
                            (double)rgb[3 * ((size_t)(y * k + dy) * rw + (size_t)(x * k + dx)) + c];
                rgb[3 * ((size_t)y * w + x) + c] = (float)(sum / (k * k));
            }
}

/* The factor the reference is larger by: 1 when the sizes match, k when it
 * is k times the image in both directions, 0 otherwise. */
static int size_factor(int w, int h, int rw, int rh)
{
    if (w <= 0 || h <= 0 || rw % w != 0 || rh % h != 0 || rw / w != rh / h)
        return 0;
    return rw / w;
}

static int compare(const float *img, const float *ref, int w, int h, double above, int ring,
                   int factor)
{
    size_t n = (size_t)w * (size_t)h;
    unsigned char *keep = malloc(n);
    float *a = malloc(3 * n * sizeof(float)), *b = malloc(3 * n * sizeof(float));
    if (!keep || !a || !b) {
        fprintf(stderr, "metrofarm compare: out of memory\n");
        free(keep);
        free(a);
        free(b);
        return MF_EXIT_FAILURE;
    }
    size_t bright = mf_conv_mask_bright(ref, img, w, h, above, ring, keep);
    size_t m = 0;
    for (size_t p = 0; p < n; p++)
        if (keep[p]) {
            memcpy(a + 3 * m, img + 3 * p, 3 * sizeof(float));
            memcpy(b + 3 * m, ref + 3 * p, 3 * sizeof(float));
            m++;
        }
    struct mf_conv_metrics met = {0, 0, 0, 0};
    if (m > 0)
        mf_conv_compare(a, b, m, &met);
    printf("{\"relmse\": %.9g, \"mse\": %.9g, \"smape\": %.9g, \"relmse_rgb\": %.9g, "
           "\"pixels_used\": %zu, \"pixels_left_out\": %zu, \"bright_pixels\": %zu, "
           "\"reference_box\": %d}\n",
           met.relmse, met.mse, met.smape, met.relmse_rgb, m, n - m, bright, factor);
    free(keep);
    free(a);
    free(b);
    return m > 0 ? MF_EXIT_OK : MF_EXIT_FAILURE;
}

int mf_compare_cmd_main(int argc, char **argv)
{
    const char *img_path = NULL, *ref_path = NULL;
    double above = -1.0;
    int ring = 3;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--help") == 0 || strcmp(argv[i], "-h") == 0) {
            printf(USAGE
                   "Prints relMSE (epsilon 0.01), MSE and SMAPE in luminance, and relMSE per\n"
                   "colour channel, as one JSON line. Images: OpenEXR, PFM or PNG; a reference\n"
                   "k times the image's size is box-filtered down to it first.\n"
                   "  --mask-above L  leave out pixels within R of a reference pixel above L\n"
                   "  --ring R        the radius for --mask-above, 0..64 (default 3)\n"
                   "  -h, --help      this text\n");
            return MF_EXIT_OK;
        }
        if (strcmp(argv[i], "--mask-above") == 0 && i + 1 < argc)
            above = atof(argv[++i]);
        else if (strcmp(argv[i], "--ring") == 0 && i + 1 < argc)
            ring = atoi(argv[++i]);
        else if (argv[i][0] != '-' && img_path == NULL)
            img_path = argv[i];
        else if (argv[i][0] != '-' && ref_path == NULL)
            ref_path = argv[i];
        else {
            fprintf(stderr, USAGE);
            return MF_EXIT_USAGE;
        }
    }
    if (img_path == NULL || ref_path == NULL || ring < 0 || ring > 64) {
        fprintf(stderr, USAGE);
        return MF_EXIT_USAGE;
    }
    int w, h, rw, rh;
    float *img = NULL, *ref = NULL;
    if (read_rgb(img_path, &w, &h, &img) < 0)
        return MF_EXIT_FAILURE;
    if (read_rgb(ref_path, &rw, &rh, &ref) < 0) {
        free(img);
        return MF_EXIT_FAILURE;
    }
    int factor = size_factor(w, h, rw, rh);
    if (factor == 0) {
        fprintf(stderr,
                "metrofarm compare: %s is %dx%d, %s is %dx%d: the reference must be the "
                "image's size or a whole multiple of it in both directions\n",
                img_path, w, h, ref_path, rw, rh);
        free(img);
        free(ref);
        return MF_EXIT_USAGE;
    }
    if (factor > 1)
        box_down(ref, w, h, factor);
    int rc = compare(img, ref, w, h, above, ring, factor);
    free(img);
    free(ref);
    return rc;
}
