/* An image accumulator: double-precision RGB sums per pixel. Splats with a
 * non-finite component are counted and dropped, never added.
 *
 * A film is not thread-safe: give each thread its own and merge them with
 * mf_film_add(). */
#ifndef MF_RENDER_FILM_H
#define MF_RENDER_FILM_H

#include <stddef.h>
#include <stdint.h>

#include "base/v3.h"

struct mf_film {
    int width, height;
    double *rgb; /* 3 * width * height sums */
    uint64_t nonfinite;
};

/* A contribution to the image at raster position (x, y). */
struct mf_splat {
    float x, y;
    struct mf_rgb value;
};

/* A growable list of splats. */
struct mf_splats {
    struct mf_splat *items;
    size_t count, cap;
};

int mf_film_init(struct mf_film *film, int width, int height);
void mf_film_close(struct mf_film *film);
void mf_film_clear(struct mf_film *film);

/* Adds value to the pixel containing raster point (x, y); points outside
 * the image are ignored. Returns 0, or 1 if the splat was non-finite. */
int mf_film_splat(struct mf_film *film, float x, float y, struct mf_rgb value);
/* Adds value to pixel (px, py), which must be inside the image. Returns 0,
 * or 1 if the value was non-finite (counted, not added). */
int mf_film_splat_pixel(struct mf_film *film, int px, int py, struct mf_rgb value);

/* Adds value (already scaled) to every splat's pixel. */
void mf_film_splat_all(struct mf_film *film, const struct mf_splats *splats, float scale);

/* Splats on their way to one film: each is checked and its pixel
 * prefetched when queued, and added once MF_SPLAT_QUEUE later ones have
 * been queued, or at mf_splat_queue_flush, so that the pixel's cache miss
 * overlaps the path work in between (a chain's large steps and light
 * subpaths splat anywhere on a film of megabytes). A pixel receives its
 * adds in the order they were queued, so the sums are those of
 * mf_film_splat_all, bit for bit. Until the flush the film must not be
 * read or written otherwise. */
#define MF_SPLAT_QUEUE 16

struct mf_splat_queue {
    struct mf_film *film;
    unsigned head, count;
    double *at[MF_SPLAT_QUEUE];
    float value[MF_SPLAT_QUEUE][3];
};

void mf_splat_queue_init(struct mf_splat_queue *q, struct mf_film *film);

/* mf_film_splat_all through the queue. */
void mf_splat_queue_all(struct mf_splat_queue *q, const struct mf_splats *splats, float scale);

/* Adds what is queued; the queue is then empty. */
void mf_splat_queue_flush(struct mf_splat_queue *q);

/* dst += src; the sizes must match. */
void mf_film_add(struct mf_film *dst, const struct mf_film *src);

/* Moves the sums into out as float32, the precision a film delta carries
 * over the network, and zeroes the film for the next delta. */
void mf_film_take(struct mf_film *film, float *out);

/* Writes scale * sums as interleaved float RGB (3 * width * height). */
void mf_film_to_float(const struct mf_film *film, double scale, float *out);

/* Mean of scale * luminance over all pixels. */
double mf_film_mean_luminance(const struct mf_film *film, double scale);

int mf_splats_push(struct mf_splats *s, float x, float y, struct mf_rgb value);
void mf_splats_close(struct mf_splats *s);

#endif
