#include "stats/convergence.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"

static double lum(const double *d)
{
    return mf_conv_luminance(d);
}

/* Luminance summed over each tile of a w x h RGB film, into sums[tiles]. */
static void tile_sums(const double *film, int w, int h, int tile, double *sums)
{
    int tx = (w + tile - 1) / tile, ty = (h + tile - 1) / tile;
    for (int t = 0; t < tx * ty; t++)
        sums[t] = 0.0;
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++)
            sums[(y / tile) * tx + x / tile] += lum(film + 3 * ((size_t)y * w + x));
}

int mf_conv_init(struct mf_conv *c, int groups, int width, int height, int tile, int max_batches)
{
    memset(c, 0, sizeof(*c));
    if (groups < 2 || width <= 0 || height <= 0 || tile <= 0 || max_batches < 8 || max_batches % 2)
        return MF_EINVAL;
    c->groups = groups;
    c->width = width;
    c->height = height;
    c->tile = tile;
    c->tiles_x = (width + tile - 1) / tile;
    c->tiles_y = (height + tile - 1) / tile;
    c->tiles = c->tiles_x * c->tiles_y;
    c->max_batches = max_batches;
    size_t gt = (size_t)groups * (size_t)c->tiles;
    c->series = calloc(gt * (size_t)max_batches, sizeof(double));
    c->lengths = calloc((size_t)groups * (size_t)max_batches, sizeof(uint64_t));
    c->prev_sum = calloc(gt * 2, sizeof(double));
    c->prev_mut = calloc((size_t)groups, sizeof(uint64_t));
    if (!c->series || !c->lengths || !c->prev_sum || !c->prev_mut) {
        mf_conv_close(c);
        return MF_ENOMEM;
    }
    return 0;
}

void mf_conv_close(struct mf_conv *c)
{
    free(c->series);
    free(c->lengths);
    free(c->prev_sum);
    free(c->prev_mut);
    memset(c, 0, sizeof(*c));
}

static double *series_at(const struct mf_conv *c, int tile, int group)
{
    return c->series + ((size_t)tile * c->groups + (size_t)group) * c->max_batches;
}

/* Halves the number of batches by merging neighbours, weighted by length. */
static void merge_pairs(struct mf_conv *c)
{
    int half = c->batches / 2;
    for (int g = 0; g < c->groups; g++) {
        uint64_t *len = c->lengths + (size_t)g * c->max_batches;
        for (int t = 0; t < c->tiles; t++) {
            double *s = series_at(c, t, g);
            for (int b = 0; b < half; b++) {
                double n0 = (double)len[2 * b], n1 = (double)len[2 * b + 1];
                s[b] = (s[2 * b] * n0 + s[2 * b + 1] * n1) / (n0 + n1);
            }
        }
        for (int b = 0; b < half; b++)
            len[b] = len[2 * b] + len[2 * b + 1];
    }
    c->batches = half;
}

/* this: groups x tiles luminance sums, or NULL to compute them into the
 * scratch half of prev_sum. */
static void add_batch(struct mf_conv *c, const double *const *films, const double *this,
                      const uint64_t *mutations)
{
    for (int g = 0; g < c->groups; g++)
        if (mutations[g] <= c->prev_mut[g])
            return;
    if (c->batches == c->max_batches)
        merge_pairs(c);
    double *sums = c->prev_sum + (size_t)c->groups * c->tiles; /* second half: this batch */
    for (int g = 0; g < c->groups; g++) {
        double *ts = sums + (size_t)g * c->tiles;
        if (this)
            memcpy(ts, this + (size_t)g * c->tiles, (size_t)c->tiles * sizeof(double));
        else
            tile_sums(films[g], c->width, c->height, c->tile, ts);
        double dn = (double)(mutations[g] - c->prev_mut[g]);
        double *prev = c->prev_sum + (size_t)g * c->tiles;
        for (int t = 0; t < c->tiles; t++) {
            series_at(c, t, g)[c->batches] = (ts[t] - prev[t]) / dn;
            prev[t] = ts[t];
        }
        c->lengths[(size_t)g * c->max_batches + c->batches] = mutations[g] - c->prev_mut[g];
        c->prev_mut[g] = mutations[g];
    }
    c->batches++;
}

void mf_conv_add_batch(struct mf_conv *c, const double *const *films, const uint64_t *mutations)
{
    add_batch(c, films, NULL, mutations);
}

void mf_conv_add_batch_sums(struct mf_conv *c, const struct mf_conv_sums *s,
                            const uint64_t *mutations)
{
    add_batch(c, NULL, s->tile_sum, mutations);
}

int mf_conv_sums_init(struct mf_conv_sums *s, int groups, int width, int height, int tile, int nx,
                      int ny)
{
    memset(s, 0, sizeof(*s));
    s->groups = groups;
    s->width = width;
    s->height = height;
    s->tile = tile;
    s->tiles_x = (width + tile - 1) / tile;
    s->tiles = s->tiles_x * ((height + tile - 1) / tile);
    s->nx = nx;
    s->ny = ny;
    s->tile_sum = calloc((size_t)groups * (size_t)s->tiles, sizeof(double));
    s->region_sum = calloc((size_t)groups * (size_t)(nx * ny), sizeof(double));
    s->region_count = calloc((size_t)(nx * ny), sizeof(size_t));
    if (s->tile_sum == NULL || s->region_sum == NULL || s->region_count == NULL) {
        mf_conv_sums_close(s);
        return MF_ENOMEM;
    }
    for (int y = 0; y < height; y++)
        for (int x = 0; x < width; x++)
            s->region_count[(y * ny / height) * nx + x * nx / width]++;
    return 0;
}

void mf_conv_sums_close(struct mf_conv_sums *s)
{
    free(s->tile_sum);
    free(s->region_sum);
    free(s->region_count);
    memset(s, 0, sizeof(*s));
}

/* Each pixel's luminance once, into its tile's and its region's sums. */
void mf_conv_sums_update(struct mf_conv_sums *s, const double *const *films)
{
    int regions = s->nx * s->ny, w = s->width, h = s->height;
    for (int g = 0; g < s->groups; g++) {
        double *ts = s->tile_sum + (size_t)g * s->tiles;
        double *rs = s->region_sum + (size_t)g * regions;
        memset(ts, 0, (size_t)s->tiles * sizeof(double));
        memset(rs, 0, (size_t)regions * sizeof(double));
        for (int y = 0; y < h; y++) {
            const double *f = films[g] + 3 * (size_t)y * (size_t)w;
            double *trow = ts + (size_t)(y / s->tile) * s->tiles_x;
            double *rrow = rs + (size_t)(y * s->ny / h) * s->nx;
            for (int x = 0; x < w; x++) {
                double l = lum(f + 3 * (size_t)x);
                trow[x / s->tile] += l;
                rrow[x * s->nx / w] += l;
            }
        }
    }
}

static int cmp_double(const void *a, const void *b)
{
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

void mf_conv_tile_rect(const struct mf_conv *c, int tile, int *x, int *y, int *w, int *h)
{
    *x = (tile % c->tiles_x) * c->tile;
    *y = (tile / c->tiles_x) * c->tile;
    *w = c->width - *x < c->tile ? c->width - *x : c->tile;
    *h = c->height - *y < c->tile ? c->height - *y : c->tile;
}

/* Counts a flagged tile and keeps the worst MF_CONV_FLAGS_KEPT by R-hat. */
static void keep_flag(struct mf_conv_summary *s, const struct mf_conv_flag *f)
{
    s->flagged++;
    int at = s->flags_kept;
    if (at == MF_CONV_FLAGS_KEPT) {
        if (!(f->rhat > s->flags[at - 1].rhat))
            return;
        at--;
    } else {
        s->flags_kept++;
    }
    while (at > 0 && f->rhat > s->flags[at - 1].rhat) {
        s->flags[at] = s->flags[at - 1];
        at--;
    }
    s->flags[at] = *f;
}

/* R-hat and ESS of one tile's series, gathered into draws (groups x
 * batches of the caller's: c is only read, so diagnoses may run side by
 * side). */
static int tile_rhat(const struct mf_conv *c, struct mf_rhat_work *w, double *draws, int t,
                     struct mf_rhat *r)
{
    for (int g = 0; g < c->groups; g++)
        memcpy(draws + (size_t)g * c->batches, series_at(c, t, g),
               (size_t)c->batches * sizeof(double));
    return mf_rhat_compute_in(w, draws, r);
}

static double flag_bound(const struct mf_conv *c)
{
    return mf_rhat_null_bound(c->groups, c->batches, MF_CONV_FLAG_ALPHA / (2.0 * c->tiles));
}

/* The flag's rule (convergence.h, MF_CONV_FLAG_ALPHA). */
static int tile_flagged(const struct mf_conv *c, const struct mf_rhat *r, double bound,
                        int *by_rhat, int *by_ess)
{
    double draws = (double)c->groups * (double)c->batches;
    *by_rhat = r->rhat > bound;
    *by_ess = fmin(r->ess_bulk, r->ess_tail) < MF_CONV_FLAG_ESS * draws;
    return *by_rhat || *by_ess;
}

int mf_conv_diagnose_all(const struct mf_conv *c, struct mf_conv_summary *out,
                         struct mf_rhat *per_tile, unsigned char *flagged)
{
    if (c->batches < 4)
        return MF_EINVAL;
    struct mf_conv_summary s = {.max_rhat_bulk = 0,
                                .max_rhat_tail = 0,
                                .max_rhat = 0,
                                .min_ess_bulk = HUGE_VAL,
                                .min_ess_tail = HUGE_VAL,
                                .batches = c->batches};
    s.rhat_bound = flag_bound(c);
    double *ess = malloc((size_t)c->tiles * sizeof(double));
    double *draws = malloc((size_t)c->groups * (size_t)c->batches * sizeof(double));
    struct mf_rhat_work w;
    if (ess == NULL || draws == NULL || mf_rhat_work_init(&w, c->groups, c->batches) < 0) {
        free(ess);
        free(draws);
        return MF_ENOMEM;
    }
    int rc = 0;
    for (int t = 0; t < c->tiles && rc == 0; t++) {
        struct mf_rhat r;
        if ((rc = tile_rhat(c, &w, draws, t, &r)) < 0)
            break;
        if (r.rhat > s.max_rhat) {
            s.max_rhat = r.rhat;
            s.worst_tile = t;
        }
        if (fmin(r.ess_bulk, r.ess_tail) < fmin(s.min_ess_bulk, s.min_ess_tail))
            s.worst_ess_tile = t;
        s.max_rhat_bulk = fmax(s.max_rhat_bulk, r.rhat_bulk);
        s.max_rhat_tail = fmax(s.max_rhat_tail, r.rhat_tail);
        s.min_ess_bulk = fmin(s.min_ess_bulk, r.ess_bulk);
        s.min_ess_tail = fmin(s.min_ess_tail, r.ess_tail);
        ess[t] = r.ess_bulk;
        int by_rhat, by_ess, flag = tile_flagged(c, &r, s.rhat_bound, &by_rhat, &by_ess);
        if (per_tile)
            per_tile[t] = r;
        if (flagged)
            flagged[t] = (unsigned char)flag;
        if (flag) {
            struct mf_conv_flag f = {.tile = t,
                                     .rhat = r.rhat,
                                     .ess_bulk = r.ess_bulk,
                                     .ess_tail = r.ess_tail,
                                     .by_rhat = by_rhat,
                                     .by_ess = by_ess};
            mf_conv_tile_rect(c, t, &f.x, &f.y, &f.width, &f.height);
            keep_flag(&s, &f);
        }
    }
    mf_rhat_work_close(&w);
    free(draws);
    if (rc == 0) {
        qsort(ess, (size_t)c->tiles, sizeof(double), cmp_double);
        s.median_ess_bulk = ess[c->tiles / 2];
        if (out)
            *out = s;
    }
    free(ess);
    return rc;
}

int mf_conv_diagnose(const struct mf_conv *c, struct mf_conv_summary *out)
{
    return mf_conv_diagnose_all(c, out, NULL, NULL);
}

void mf_conv_compare(const float *image, const float *reference, size_t pixels,
                     struct mf_conv_metrics *out)
{
    double rel = 0.0, mse = 0.0, smape = 0.0, rel_rgb = 0.0;
    for (size_t p = 0; p < pixels; p++) {
        const float *a = image + 3 * p, *b = reference + 3 * p;
        for (int k = 0; k < 3; k++) {
            double dk = (double)a[k] - (double)b[k];
            rel_rgb += dk * dk / ((double)b[k] * (double)b[k] + 0.01);
        }
        double la = 0.2126 * (double)a[0] + 0.7152 * (double)a[1] + 0.0722 * (double)a[2];
        double lb = 0.2126 * (double)b[0] + 0.7152 * (double)b[1] + 0.0722 * (double)b[2];
        double d = la - lb;
        mse += d * d;
        rel += d * d / (lb * lb + 0.01);
        double den = fabs(la) + fabs(lb);
        smape += den > 0.0 ? fabs(d) / den : 0.0;
    }
    out->relmse = rel / (double)pixels;
    out->mse = mse / (double)pixels;
    out->smape = 2.0 * smape / (double)pixels;
    out->relmse_rgb = rel_rgb / (3.0 * (double)pixels);
}

static double lum_f(const float *p)
{
    return 0.2126 * (double)p[0] + 0.7152 * (double)p[1] + 0.0722 * (double)p[2];
}

/* Clears keep[] in the (2 ring + 1)^2 square around (x, y), clipped. */
static void clear_square(unsigned char *keep, int w, int h, int x, int y, int ring)
{
    for (int yy = y - ring; yy <= y + ring; yy++)
        for (int xx = x - ring; xx <= x + ring; xx++)
            if (xx >= 0 && yy >= 0 && xx < w && yy < h)
                keep[(size_t)yy * w + xx] = 0;
}

size_t mf_conv_mask_bright(const float *reference, const float *image, int width, int height,
                           double above, int ring, unsigned char *keep)
{
    size_t n = (size_t)width * (size_t)height, bright = 0;
    for (size_t p = 0; p < n; p++)
        keep[p] =
            isfinite(lum_f(reference + 3 * p)) && (image == NULL || isfinite(lum_f(image + 3 * p)));
    if (!(above > 0))
        return 0;
    for (int y = 0; y < height; y++)
        for (int x = 0; x < width; x++)
            if (lum_f(reference + 3 * ((size_t)y * width + x)) > above) {
                bright++;
                clear_square(keep, width, height, x, y, ring);
            }
    return bright;
}

/* tiles: groups x nt luminance sums, then merged[nt], scaled in place. */
static void agreement(double *tiles, const uint64_t *mutations, int groups, int nt, double scale,
                      double *rms)
{
    double *merged = tiles + (size_t)groups * nt;
    uint64_t total = 0;
    for (int g = 0; g < groups; g++)
        total += mutations[g];
    for (int g = 0; g < groups; g++) {
        double *tg = tiles + (size_t)g * nt;
        for (int t = 0; t < nt; t++) {
            merged[t] += total ? scale * tg[t] / (double)total : 0.0;
            tg[t] = mutations[g] ? scale * tg[t] / (double)mutations[g] : 0.0;
        }
    }
    for (int g = 0; g < groups; g++) {
        double sum = 0.0;
        for (int t = 0; t < nt; t++) {
            double d = (tiles[(size_t)g * nt + t] - merged[t]) / (fabs(merged[t]) + 1e-3);
            sum += d * d;
        }
        rms[g] = sqrt(sum / nt);
    }
}

int mf_conv_group_agreement(const double *const *films, const uint64_t *mutations, int groups,
                            int width, int height, int tile, double scale, double *rms)
{
    int nt = ((width + tile - 1) / tile) * ((height + tile - 1) / tile);
    double *tiles = calloc((size_t)nt * (size_t)(groups + 1), sizeof(double));
    if (tiles == NULL)
        return MF_ENOMEM;
    for (int g = 0; g < groups; g++)
        tile_sums(films[g], width, height, tile, tiles + (size_t)g * nt);
    agreement(tiles, mutations, groups, nt, scale, rms);
    free(tiles);
    return 0;
}

int mf_conv_group_agreement_sums(const struct mf_conv_sums *s, const uint64_t *mutations,
                                 double scale, double *rms)
{
    size_t gt = (size_t)s->groups * (size_t)s->tiles;
    double *tiles = calloc(gt + (size_t)s->tiles, sizeof(double));
    if (tiles == NULL)
        return MF_ENOMEM;
    memcpy(tiles, s->tile_sum, gt * sizeof(double));
    agreement(tiles, mutations, s->groups, s->tiles, scale, rms);
    free(tiles);
    return 0;
}

void mf_conv_group_means_sums(const struct mf_conv_sums *s, const uint64_t *mutations, double scale,
                              double *means)
{
    size_t pixels = (size_t)s->width * (size_t)s->height;
    for (int g = 0; g < s->groups; g++) {
        double l = 0.0;
        for (int t = 0; t < s->tiles; t++)
            l += s->tile_sum[(size_t)g * s->tiles + t];
        means[g] = mutations[g] ? scale * l / ((double)mutations[g] * (double)pixels) : 0.0;
    }
}

void mf_conv_group_means(const double *const *films, const uint64_t *mutations, int groups,
                         size_t pixels, double scale, double *means, double *sums)
{
    for (int g = 0; g < groups; g++) {
        double l = 0.0;
        for (size_t p = 0; p < pixels; p++)
            l += lum(films[g] + 3 * p);
        if (sums)
            sums[g] = l;
        means[g] = mutations[g] ? scale * l / ((double)mutations[g] * (double)pixels) : 0.0;
    }
}

/* sum: groups x regions luminance sums; count: pixels per region. */
static void regions(const double *sum, const size_t *count, const uint64_t *mutations, int groups,
                    int regions_n, double scale, double *group_means, double *merged, double *sd)
{
    uint64_t total = 0;
    for (int g = 0; g < groups; g++)
        total += mutations[g];
    for (int r = 0; r < regions_n; r++) {
        double all = 0.0, s1 = 0.0, s2 = 0.0;
        int n = 0;
        for (int g = 0; g < groups; g++) {
            double v = sum[(size_t)g * regions_n + r];
            all += v;
            double m = mutations[g] && count[r]
                           ? scale * v / ((double)mutations[g] * (double)count[r])
                           : (double)NAN;
            group_means[(size_t)g * regions_n + r] = m;
            if (isfinite(m)) {
                s1 += m;
                s2 += m * m;
                n++;
            }
        }
        merged[r] =
            total && count[r] ? scale * all / ((double)total * (double)count[r]) : (double)NAN;
        sd[r] = n > 1 ? sqrt(fmax(0.0, (s2 - s1 * s1 / n) / (n - 1))) : (double)NAN;
    }
}

int mf_conv_region_means(const double *const *films, const uint64_t *mutations, int groups,
                         int width, int height, double scale, int nx, int ny, double *group_means,
                         double *merged, double *sd)
{
    int regions_n = nx * ny;
    size_t *count = calloc((size_t)regions_n, sizeof(size_t));
    double *sum = calloc((size_t)groups * (size_t)regions_n, sizeof(double));
    if (count == NULL || sum == NULL) {
        free(count);
        free(sum);
        return MF_ENOMEM;
    }
    for (int y = 0; y < height; y++)
        for (int x = 0; x < width; x++)
            count[(y * ny / height) * nx + x * nx / width]++;
    for (int g = 0; g < groups; g++)
        for (int y = 0; y < height; y++) {
            double *row = sum + (size_t)g * regions_n + (size_t)(y * ny / height) * nx;
            const double *f = films[g] + 3 * (size_t)y * (size_t)width;
            for (int x = 0; x < width; x++)
                row[x * nx / width] += lum(f + 3 * (size_t)x);
        }
    regions(sum, count, mutations, groups, regions_n, scale, group_means, merged, sd);
    free(count);
    free(sum);
    return 0;
}

void mf_conv_region_means_sums(const struct mf_conv_sums *s, const uint64_t *mutations,
                               double scale, double *group_means, double *merged, double *sd)
{
    regions(s->region_sum, s->region_count, mutations, s->groups, s->nx * s->ny, scale, group_means,
            merged, sd);
}

double mf_conv_mean(const double *const *films, const uint64_t *mutations, int groups,
                    size_t pixels, double scale, double *se)
{
    double means[256], sums[256];
    int n = groups < 256 ? groups : 256;
    mf_conv_group_means(films, mutations, n, pixels, scale, means, sums);
    double sum = 0.0, sum2 = 0.0, merged = 0.0;
    uint64_t total = 0;
    int used = 0;
    for (int g = 0; g < n; g++) {
        merged += sums[g];
        total += mutations[g];
        if (mutations[g] == 0)
            continue;
        sum += means[g];
        sum2 += means[g] * means[g];
        used++;
    }
    if (used < 2 || total == 0) {
        *se = HUGE_VAL;
        return total ? scale * merged / ((double)total * (double)pixels) : 0.0;
    }
    double mean = sum / used, var = fmax(sum2 / used - mean * mean, 0.0) * used / (used - 1);
    *se = sqrt(var / used);
    return scale * merged / ((double)total * (double)pixels);
}
