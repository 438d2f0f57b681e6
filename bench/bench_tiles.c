/* Compares two estimators tile by tile from independent renders of each
 * (different seeds): whether one is short of the other anywhere, beyond
 * what their noise explains.
 *
 *   build/bench/bench_tiles [--tile T] [--mask-above L] [--list] [--mean OUT.exr]
 *                           A1.exr,A2.exr,... B1.exr,B2.exr,...
 *
 * For every T x T tile (default 16) the mean luminance of each render; per
 * set, the mean over its renders and that mean's standard error from their
 * spread; per tile, the ratio A / B and z = (A - B) / sqrt(se_A^2 + se_B^2).
 * Prints one JSON line: the image means and their ratio, the tiles, the
 * lowest and highest ratio over the tiles that hold at least 1 % of the
 * image's mean (and their z), the largest |z| and how many tiles pass
 * |z| > 4 (--list: each of them), and the relMSE (epsilon 0.01) of B's mean image from the
 * spread of B's renders per pixel: the reference's own error, which every
 * relMSE measured against it carries on top of the run's own. With
 * --mean, writes B's mean image (the reference). --mask-above L leaves out
 * the tiles where B's mean has a pixel brighter than L (a directly seen
 * light, whose pixel coverage alone makes the tile's noise). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "image/exr.h"

#define MAX_IMAGES 16

struct set {
    int count, width, height;
    float *rgb[MAX_IMAGES];
};

static double lum(const float *p)
{
    return 0.2126 * (double)p[0] + 0.7152 * (double)p[1] + 0.0722 * (double)p[2];
}

/* Reads a comma-separated list of EXRs, all of one size. */
static int read_set(char *list, struct set *s)
{
    memset(s, 0, sizeof(*s));
    for (char *tok = strtok(list, ","); tok; tok = strtok(NULL, ",")) {
        char err[512];
        int w, h;
        if (s->count == MAX_IMAGES) {
            fprintf(stderr, "bench_tiles: more than %d images in a set\n", MAX_IMAGES);
            return -1;
        }
        if (mf_exr_read(tok, "", &w, &h, &s->rgb[s->count], err, sizeof(err)) < 0) {
            fprintf(stderr, "bench_tiles: %s: %s\n", tok, err);
            return -1;
        }
        if (s->count > 0 && (w != s->width || h != s->height)) {
            fprintf(stderr, "bench_tiles: %s is %dx%d, not %dx%d\n", tok, w, h, s->width,
                    s->height);
            return -1;
        }
        s->width = w;
        s->height = h;
        s->count++;
    }
    return s->count >= 2 ? 0 : -1;
}

/* Tile (tx, ty)'s mean luminance in image k. */
static double tile_mean(const struct set *s, int k, int tile, int tx, int ty)
{
    double sum = 0.0;
    int n = 0;
    for (int y = ty * tile; y < (ty + 1) * tile && y < s->height; y++)
        for (int x = tx * tile; x < (tx + 1) * tile && x < s->width; x++, n++)
            sum += lum(s->rgb[k] + 3 * ((size_t)y * (size_t)s->width + (size_t)x));
    return n > 0 ? sum / n : 0.0;
}

/* The set's mean over its renders of tile (tx, ty), and that mean's SE.
 * tile = 0: the whole image. */
static void set_mean(const struct set *s, int tile, int tx, int ty, double *mean, double *se)
{
    double v[MAX_IMAGES], m = 0.0, ss = 0.0;
    for (int k = 0; k < s->count; k++) {
        v[k] = tile > 0 ? tile_mean(s, k, tile, tx, ty)
                        : tile_mean(s, k, s->width > s->height ? s->width : s->height, 0, 0);
        m += v[k] / s->count;
    }
    for (int k = 0; k < s->count; k++)
        ss += (v[k] - m) * (v[k] - m);
    *mean = m;
    *se = sqrt(ss / (s->count - 1) / s->count);
}

/* The mean over pixels of var(B's mean) / (mean^2 + 0.01), in luminance. */
static double mean_relmse(const struct set *s)
{
    size_t pixels = (size_t)s->width * (size_t)s->height;
    double sum = 0.0;
    for (size_t p = 0; p < pixels; p++) {
        double v[MAX_IMAGES], m = 0.0, ss = 0.0;
        for (int k = 0; k < s->count; k++) {
            v[k] = lum(s->rgb[k] + 3 * p);
            m += v[k] / s->count;
        }
        for (int k = 0; k < s->count; k++)
            ss += (v[k] - m) * (v[k] - m);
        sum += ss / (s->count - 1) / s->count / (m * m + 0.01);
    }
    return sum / (double)pixels;
}

/* Whether tile (tx, ty) of the set's mean has a pixel above limit. */
static int tile_masked(const struct set *s, int tile, int tx, int ty, double limit)
{
    for (int y = ty * tile; y < (ty + 1) * tile && y < s->height; y++)
        for (int x = tx * tile; x < (tx + 1) * tile && x < s->width; x++) {
            double m = 0.0;
            for (int k = 0; k < s->count; k++)
                m += lum(s->rgb[k] + 3 * ((size_t)y * (size_t)s->width + (size_t)x)) / s->count;
            if (m > limit)
                return 1;
        }
    return 0;
}

static int write_mean(const struct set *s, const char *path)
{
    size_t n = 3 * (size_t)s->width * (size_t)s->height;
    float *rgb = calloc(n, sizeof(float));
    if (rgb == NULL)
        return -1;
    for (size_t i = 0; i < n; i++) {
        double sum = 0.0;
        for (int k = 0; k < s->count; k++)
            sum += (double)s->rgb[k][i];
        rgb[i] = (float)(sum / s->count);
    }
    struct mf_exr_layer layer = {"", rgb};
    int rc = mf_exr_write(path, s->width, s->height, &layer, 1);
    free(rgb);
    return rc;
}

int main(int argc, char **argv)
{
    int tile = 16, i = 1, list = 0;
    double limit = INFINITY;
    const char *mean_out = NULL;
    for (; i + 1 < argc && argv[i][0] == '-'; i += 2) {
        if (strcmp(argv[i], "--list") == 0) {
            list = 1;
            i--;
        } else if (strcmp(argv[i], "--tile") == 0) {
            tile = atoi(argv[i + 1]);
        } else if (strcmp(argv[i], "--mask-above") == 0) {
            limit = atof(argv[i + 1]);
        } else if (strcmp(argv[i], "--mean") == 0) {
            mean_out = argv[i + 1];
        }
    }
    struct set a, b;
    if (argc - i != 2 || tile < 1 || read_set(argv[i], &a) < 0 || read_set(argv[i + 1], &b) < 0 ||
        a.width != b.width || a.height != b.height) {
        fprintf(stderr, "usage: bench_tiles [--tile T] [--mean OUT.exr] A1.exr,A2.exr,... "
                        "B1.exr,B2.exr,... (at least 2 of one size in each)\n");
        return 2;
    }
    double ma, sa, mb, sb;
    set_mean(&a, 0, 0, 0, &ma, &sa);
    set_mean(&b, 0, 0, 0, &mb, &sb);
    int nx = (a.width + tile - 1) / tile, ny = (a.height + tile - 1) / tile, lit = 0, over4 = 0;
    int masked = 0;
    double lo = INFINITY, hi = -INFINITY, zlo = 0.0, zhi = 0.0, zmax = 0.0;
    for (int ty = 0; ty < ny; ty++)
        for (int tx = 0; tx < nx; tx++) {
            double ta, ea, tb, eb;
            if (tile_masked(&b, tile, tx, ty, limit)) {
                masked++;
                continue;
            }
            set_mean(&a, tile, tx, ty, &ta, &ea);
            set_mean(&b, tile, tx, ty, &tb, &eb);
            double se = sqrt(ea * ea + eb * eb);
            double z = se > 0.0 ? (ta - tb) / se : 0.0;
            zmax = fmax(zmax, fabs(z));
            over4 += fabs(z) > 4.0;
            if (list && fabs(z) > 4.0)
                printf("tile (%d, %d): A %.5g +- %.2g, B %.5g +- %.2g, ratio %.4f, z %.2f\n", tx,
                       ty, ta, ea, tb, eb, ta / tb, z);
            if (!(tb >= 0.01 * mb))
                continue;
            lit++;
            double r = ta / tb;
            if (r < lo) {
                lo = r;
                zlo = z;
            }
            if (r > hi) {
                hi = r;
                zhi = z;
            }
        }
    printf("{\"mean_a\": %.6g, \"mean_a_se\": %.3g, \"mean_b\": %.6g, \"mean_b_se\": %.3g, "
           "\"mean_ratio\": %.5f, \"tiles\": %d, \"tiles_masked\": %d, \"tiles_lit\": %d, "
           "\"ratio_lo\": %.4f, "
           "\"z_lo\": %.2f, \"ratio_hi\": %.4f, \"z_hi\": %.2f, \"max_abs_z\": %.2f, "
           "\"tiles_over_4_sigma\": %d, \"b_mean_relmse\": %.4g}\n",
           ma, sa, mb, sb, ma / mb, nx * ny, masked, lit, lo, zlo, hi, zhi, zmax, over4,
           mean_relmse(&b));
    if (mean_out && write_mean(&b, mean_out) < 0) {
        fprintf(stderr, "bench_tiles: cannot write %s\n", mean_out);
        return 1;
    }
    return 0;
}
