/* The parts of bench_scenes shared by its files: bench_scenes.c (the
 * renders and the table row), scenes_verdict.c (per-batch results and how
 * two algorithms' agreement is judged) and scenes_sheet.c (the contact
 * sheet and the PLY timings). */
#ifndef MF_BENCH_SCENES_H
#define MF_BENCH_SCENES_H

#include <stddef.h>
#include <stdint.h>

#include "stats/tiles.h"

#define TILE 16
#define ALPHA 1e-3

/* One algorithm's batches: the averaged image, tile means, and the masked
 * image mean per batch. */
struct scenes_result {
    const char *name;
    int ran;
    float *image;
    struct mf_tiles tiles;
    struct mf_tiles shape; /* the same of each batch's image over its own mean */
    double *masked;        /* per batch */
    double *batch_tiles;   /* per batch, every tile's mean (batches x tile count) */
    int batches;
    double seconds, work; /* work: samples or mutations */
    double per_pixel;     /* spp, or mutations per pixel */
    uint64_t nonfinite;
    char note[256];
};

double scenes_lum(const float *rgb);
/* The mean luminance over the pixels keep marks. */
double scenes_masked_mean(const float *rgb, const unsigned char *keep, size_t n);
/* For `batches` batches of w x h images; 0 or MF_ENOMEM. */
int scenes_result_init(struct scenes_result *r, const char *name, int w, int h, int batches);
void scenes_result_close(struct scenes_result *r);
/* Adds one batch's RGB image (weight 1 / batches in the average). */
int scenes_result_add(struct scenes_result *r, const float *rgb, const unsigned char *keep, int w,
                      int h, int batches);
/* Writes dir/tiles-NAME.txt: every batch's tile means. */
void scenes_write_tiles(const char *dir, const char *name, const struct scenes_result *r);
/* The table cells of a comparison (details to stdout): PT against BDPT,
 * and against MMLT (image means and tiles over the mean, apart). */
void scenes_verdict(char *dst, size_t size, const struct scenes_result *a,
                    const struct scenes_result *b);
void scenes_verdict_scaled(char *dst, size_t size, const struct scenes_result *a,
                           const struct scenes_result *b);
/* `bench_scenes judge OUT/NAME`; returns the exit status. */
int scenes_judge_main(const char *dir);
/* `bench_scenes sheet` and `bench_scenes ply`; return the exit status. */
int scenes_sheet_main(const char *png, const char *out, char **scenes, int count, int cell);
int scenes_ply_main(char **files, int count);

#endif
