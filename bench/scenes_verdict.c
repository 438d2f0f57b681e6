/* bench_scenes: one algorithm's batches and the agreement of two (see
 * scenes.h). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"
#include "scenes.h"

double scenes_lum(const float *p)
{
    return 0.2126 * (double)p[0] + 0.7152 * (double)p[1] + 0.0722 * (double)p[2];
}

double scenes_masked_mean(const float *rgb, const unsigned char *keep, size_t n)
{
    double sum = 0.0;
    size_t used = 0;
    for (size_t p = 0; p < n; p++)
        if (keep[p]) {
            sum += scenes_lum(rgb + 3 * p);
            used++;
        }
    return used ? sum / (double)used : 0.0;
}

int scenes_result_init(struct scenes_result *r, const char *name, int w, int h, int batches)
{
    memset(r, 0, sizeof(*r));
    r->name = name;
    r->image = calloc(3 * (size_t)w * h, sizeof(float));
    r->masked = calloc((size_t)batches, sizeof(double));
    size_t tiles = (size_t)((w + TILE - 1) / TILE) * ((h + TILE - 1) / TILE);
    r->batch_tiles = calloc((size_t)batches * tiles, sizeof(double));
    if (r->image == NULL || r->masked == NULL || r->batch_tiles == NULL)
        return MF_ENOMEM;
    int rc = mf_tiles_init(&r->tiles, w, h, TILE);
    return rc < 0 ? rc : mf_tiles_init(&r->shape, w, h, TILE);
}

void scenes_result_close(struct scenes_result *r)
{
    free(r->image);
    free(r->masked);
    free(r->batch_tiles);
    mf_tiles_close(&r->tiles);
    mf_tiles_close(&r->shape);
}

/* Adds one batch's image (weight 1 / batches in the average). */
int scenes_result_add(struct scenes_result *r, const float *rgb, const unsigned char *keep, int w,
                      int h, int batches)
{
    size_t n = (size_t)w * h;
    double *lum = malloc(n * sizeof(double));
    if (lum == NULL)
        return MF_ENOMEM;
    for (size_t p = 0; p < n; p++) {
        lum[p] = scenes_lum(rgb + 3 * p);
        for (int c = 0; c < 3; c++)
            r->image[3 * p + c] += rgb[3 * p + c] / (float)batches;
    }
    mf_tiles_add(&r->tiles, lum);
    /* mf_tiles_add leaves this batch's tile sums in cur. */
    double *bt = r->batch_tiles + (size_t)r->batches * r->tiles.count;
    for (int i = 0; i < r->tiles.count; i++)
        bt[i] = r->tiles.cur[i] / ((double)TILE * TILE);
    r->masked[r->batches++] = scenes_masked_mean(rgb, keep, n);
    double img = 0.0;
    for (size_t p = 0; p < n; p++)
        img += lum[p];
    img /= (double)n;
    for (size_t p = 0; p < n; p++)
        lum[p] = img > 0.0 ? lum[p] / img : 0.0;
    mf_tiles_add(&r->shape, lum);
    free(lum);
    return 0;
}

/* Each tile's z, a minus b over the combined standard error, as a grid in
 * the log: whether the tiles that stand out cluster (a region, a material)
 * or scatter. */
static void print_z_grid(const char *what, const struct mf_tiles *a, const struct mf_tiles *b)
{
    printf("  %s: t per %dx%d tile:\n", what, TILE, TILE);
    for (int y = 0; y < a->tiles_y; y++) {
        printf("   ");
        for (int x = 0; x < a->tiles_x; x++) {
            int i = y * a->tiles_x + x;
            double s = hypot(a->se[i], b->se[i]);
            printf(" %5.1f", s > 0 ? (a->mean[i] - b->mean[i]) / s : 0.0);
        }
        printf("\n");
    }
}

static void print_verdict(const char *what, const struct mf_tiles *a, const struct mf_tiles *b,
                          const struct mf_tiles_verdict *v)
{
    int tx = v->worst_tile % a->tiles_x, ty = v->worst_tile / a->tiles_x;
    printf("  %s: %d tiles, worst z %.2f at tile (%d, %d) (%.5g +- %.2g vs %.5g +- %.2g), "
           "bound %.2f; sum z^2 %.1f, bound %.1f; image %.5g +- %.2g vs %.5g +- %.2g\n",
           what, v->used, v->worst_z, tx, ty, a->mean[v->worst_tile], a->se[v->worst_tile],
           b->mean[v->worst_tile], b->se[v->worst_tile], v->bound, v->chi2, v->chi2_bound,
           a->image_mean, a->image_se, b->image_mean, b->image_se);
    print_z_grid(what, a, b);
}

/* PT against BDPT: their batches are independent in every pixel. */
void scenes_verdict(char *dst, size_t size, const struct scenes_result *a,
                    const struct scenes_result *b)
{
    if (!a->ran || !b->ran) {
        snprintf(dst, size, "–");
        return;
    }
    struct mf_tiles_verdict v;
    mf_tiles_compare(&a->tiles, &b->tiles, ALPHA, &v);
    char what[64];
    snprintf(what, sizeof(what), "%s vs %s", a->name, b->name);
    print_verdict(what, &a->tiles, &b->tiles, &v);
    int tx = v.worst_tile % a->tiles.tiles_x, ty = v.worst_tile / a->tiles.tiles_x;
    snprintf(dst, size, "%s: worst z %.1f at (%d, %d) (bound %.1f), Σz² %.0f (bound %.0f) of %d",
             v.agree ? "agree" : "**differ**", v.worst_z, tx, ty, v.bound, v.chi2, v.chi2_bound,
             v.used);
}

/* Against MMLT, in two parts at half the rate each. An MMLT job's whole
 * image carries the error of its own b* (the normalisation from its seed
 * pool, 1-30 % a job on these scenes), so its tiles err together and a
 * sum of z^2 that takes them as independent raises false alarms. The
 * image means are compared on their own (a t with the smaller side's
 * batches - 1 degrees of freedom), and the tiles of every batch's image
 * divided by its own mean, where that common factor cancels. */
void scenes_verdict_scaled(char *dst, size_t size, const struct scenes_result *a,
                           const struct scenes_result *b)
{
    if (!a->ran || !b->ran) {
        snprintf(dst, size, "–");
        return;
    }
    const struct mf_tiles *ia = &a->tiles, *ib = &b->tiles;
    double t = (ia->image_mean - ib->image_mean) / hypot(ia->image_se, ib->image_se);
    int n = a->batches < b->batches ? a->batches : b->batches;
    double p = mf_tiles_t_tail(t, n - 1.0);
    int image_ok = !(p < 0.5 * ALPHA);
    printf(
        "  %s vs %s: image %.5g +- %.2g vs %.5g +- %.2g: t %.2f, two-sided p %.3g (bound %.2g)\n",
        a->name, b->name, ia->image_mean, ia->image_se, ib->image_mean, ib->image_se, t, p,
        0.5 * ALPHA);
    struct mf_tiles_verdict v;
    mf_tiles_compare(&a->shape, &b->shape, 0.5 * ALPHA, &v);
    char what[96];
    snprintf(what, sizeof(what), "%s vs %s, each image over its mean", a->name, b->name);
    print_verdict(what, &a->shape, &b->shape, &v);
    int tx = v.worst_tile % a->shape.tiles_x, ty = v.worst_tile / a->shape.tiles_x;
    snprintf(dst, size,
             "%s: image t %.1f (p %.2g); over the mean: worst z %.1f at (%d, %d) (bound %.1f), "
             "Σz² %.0f (bound %.0f) of %d",
             image_ok && v.agree ? "agree" : "**differ**", t, p, v.worst_z, tx, ty, v.bound, v.chi2,
             v.chi2_bound, v.used);
}

/* Every batch's tile means, one batch a line, tiles row-major (so that
 * another test of agreement can be run on a render without repeating it). */
void scenes_write_tiles(const char *dir, const char *name, const struct scenes_result *r)
{
    char path[4096];
    snprintf(path, sizeof(path), "%s/tiles-%s.txt", dir, name);
    FILE *f = fopen(path, "w");
    if (f == NULL) {
        fprintf(stderr, "bench_scenes: cannot write %s\n", path);
        return;
    }
    fprintf(f, "# %s: %d batches of %dx%d tiles\n", r->name, r->batches, r->tiles.tiles_x,
            r->tiles.tiles_y);
    for (int b = 0; b < r->batches; b++)
        for (int i = 0; i < r->tiles.count; i++)
            fprintf(f, "%.9g%c", r->batch_tiles[(size_t)b * r->tiles.count + i],
                    i + 1 < r->tiles.count ? ' ' : '\n');
    fclose(f);
}

/* Reads OUT/NAME/tiles-WHAT.txt back as batches of a pixel image in which
 * every tile is its mean (the partial tiles filled out: every mean and
 * standard error stays as written, the image mean changes by a factor the
 * comparisons cancel). */
static int read_batch_tiles(const char *dir, const char *what, const char *name,
                            struct scenes_result *r)
{
    char path[4096];
    snprintf(path, sizeof(path), "%s/tiles-%s.txt", dir, what);
    FILE *f = fopen(path, "r");
    int batches, tx, ty, rc = MF_EIO;
    if (f == NULL || fscanf(f, "# %*s %d batches of %dx%d tiles", &batches, &tx, &ty) != 3 ||
        batches < 2 || tx <= 0 || ty <= 0 || tx > 4096 || ty > 4096 || batches > 100000) {
        fprintf(stderr, "bench_scenes: cannot read %s\n", path);
        goto done;
    }
    int w = tx * TILE, h = ty * TILE;
    unsigned char *keep = calloc((size_t)w * h, 1);
    float *rgb = malloc(3 * (size_t)w * h * sizeof(float));
    if (keep == NULL || rgb == NULL || (rc = scenes_result_init(r, name, w, h, batches)) < 0)
        goto free_images;
    for (int b = 0; b < batches && rc == 0; b++) {
        for (int i = 0; i < tx * ty; i++) {
            double m;
            if (fscanf(f, "%lf", &m) != 1) {
                fprintf(stderr, "bench_scenes: %s: batch %d is short\n", path, b);
                rc = MF_EIO;
                break;
            }
            for (int y = 0; y < TILE; y++)
                for (int x = 0; x < TILE; x++)
                    for (int c = 0; c < 3; c++)
                        rgb[3 * ((size_t)((i / tx) * TILE + y) * w + (i % tx) * TILE + x) + c] =
                            (float)m;
        }
        if (rc == 0)
            rc = scenes_result_add(r, rgb, keep, w, h, batches);
    }
    if (rc == 0) {
        mf_tiles_finish(&r->tiles);
        mf_tiles_finish(&r->shape);
        r->ran = 1;
    }
free_images:
    free(keep);
    free(rgb);
done:
    if (f)
        fclose(f);
    return rc;
}

/* Judges a finished render again from its tile files, without rendering. */
int scenes_judge_main(const char *dir)
{
    struct scenes_result alg[3];
    memset(alg, 0, sizeof(alg));
    const char *files[3] = {"pt", "bdpt", "mmlt"}, *names[3] = {"PT", "BDPT", "MMLT"};
    int rc = 0;
    for (int a = 0; a < 3 && rc == 0; a++)
        rc = read_batch_tiles(dir, files[a], names[a], &alg[a]);
    if (rc == 0) {
        char cell[512];
        scenes_verdict_scaled(cell, sizeof(cell), &alg[0], &alg[2]);
        printf("PT vs MMLT: %s\n", cell);
        scenes_verdict(cell, sizeof(cell), &alg[0], &alg[1]);
        printf("PT vs BDPT: %s\n", cell);
    }
    for (int a = 0; a < 3; a++)
        scenes_result_close(&alg[a]);
    return rc < 0;
}
