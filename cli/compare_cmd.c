/* metrofarm compare IMAGE.exr REFERENCE.exr: relMSE (epsilon 0.01), MSE and
 * SMAPE of an image against a reference, in luminance, over the pixels the
 * mask keeps: non-finite reference pixels are left out, and with
 * --mask-above L also every pixel within --ring R pixels (default 3) of a
 * reference pixel brighter than L (directly seen emitters, whose filtered
 * edges differ between renderers). No outlier is trimmed otherwise. */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "image/exr.h"
#include "render_cmd.h"
#include "stats/convergence.h"

int mf_compare_cmd_main(int argc, char **argv)
{
    const char *img_path = NULL, *ref_path = NULL;
    double above = -1.0;
    int ring = 3;
    for (int i = 1; i < argc; i++) {
        if (strcmp(argv[i], "--help") == 0 || strcmp(argv[i], "-h") == 0) {
            printf("usage: metrofarm compare IMAGE.exr REFERENCE.exr [--mask-above L] [--ring R]\n"
                   "Prints relMSE (epsilon 0.01), MSE and SMAPE in luminance as one JSON line.\n"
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
            fprintf(stderr, "usage: metrofarm compare IMAGE.exr REFERENCE.exr [--mask-above L] "
                            "[--ring R]\n");
            return MF_EXIT_USAGE;
        }
    }
    if (img_path == NULL || ref_path == NULL || ring < 0 || ring > 64) {
        fprintf(stderr, "usage: metrofarm compare IMAGE.exr REFERENCE.exr [--mask-above L] "
                        "[--ring R]\n");
        return MF_EXIT_USAGE;
    }
    int w, h, rw, rh;
    float *img = NULL, *ref = NULL;
    char err[600];
    if (mf_exr_read(img_path, "", &w, &h, &img, err, sizeof(err)) < 0 ||
        mf_exr_read(ref_path, "", &rw, &rh, &ref, err, sizeof(err)) < 0) {
        fprintf(stderr, "metrofarm compare: %s\n", err);
        free(img);
        return MF_EXIT_FAILURE;
    }
    if (w != rw || h != rh) {
        fprintf(stderr, "metrofarm compare: %s is %dx%d, %s is %dx%d\n", img_path, w, h, ref_path,
                rw, rh);
        free(img);
        free(ref);
        return MF_EXIT_USAGE;
    }
    size_t n = (size_t)w * (size_t)h;
    unsigned char *keep = malloc(n);
    float *a = malloc(3 * n * sizeof(float)), *b = malloc(3 * n * sizeof(float));
    if (!keep || !a || !b) {
        fprintf(stderr, "metrofarm compare: out of memory\n");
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
    struct mf_conv_metrics met = {0, 0, 0};
    if (m > 0)
        mf_conv_compare(a, b, m, &met);
    printf("{\"relmse\": %.9g, \"mse\": %.9g, \"smape\": %.9g, \"pixels_used\": %zu, "
           "\"pixels_left_out\": %zu, \"bright_pixels\": %zu}\n",
           met.relmse, met.mse, met.smape, m, n - m, bright);
    free(keep);
    free(a);
    free(b);
    free(img);
    free(ref);
    return m > 0 ? MF_EXIT_OK : MF_EXIT_FAILURE;
}
