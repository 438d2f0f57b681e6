#include "tstat.h"

#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>

#include <cmocka.h>

#include "render/scene_json.h"

/* Per-tile and image means over independent batches of an image. */
struct acc {
    int w, h, tile, batches;
    struct tstat_tiles *out;
    double *sum2, *cur;
    double img, img2;
};

static int acc_init(struct acc *a, int w, int h, int tile, int batches, struct tstat_tiles *out)
{
    a->w = w;
    a->h = h;
    a->tile = tile;
    a->batches = batches;
    a->out = out;
    a->img = a->img2 = 0.0;
    out->tiles_x = (w + tile - 1) / tile;
    out->tiles_y = (h + tile - 1) / tile;
    out->count = out->tiles_x * out->tiles_y;
    out->batches = batches;
    out->mean = calloc((size_t)out->count, sizeof(double));
    out->se = calloc((size_t)out->count, sizeof(double));
    a->sum2 = calloc((size_t)out->count, sizeof(double));
    a->cur = calloc((size_t)out->count, sizeof(double));
    return out->mean && out->se && a->sum2 && a->cur ? 0 : -1;
}

/* One batch: lum holds every pixel's luminance. */
static void acc_add(struct acc *a, const double *lum)
{
    struct tstat_tiles *out = a->out;
    for (int i = 0; i < out->count; i++)
        a->cur[i] = 0.0;
    double img = 0.0;
    for (int y = 0; y < a->h; y++)
        for (int x = 0; x < a->w; x++) {
            double l = lum[(size_t)y * a->w + x];
            a->cur[(y / a->tile) * out->tiles_x + x / a->tile] += l;
            img += l;
        }
    img /= (double)a->w * a->h;
    a->img += img;
    a->img2 += img * img;
    for (int i = 0; i < out->count; i++) {
        double v = a->cur[i] / ((double)a->tile * a->tile);
        out->mean[i] += v;
        a->sum2[i] += v * v;
    }
}

static void acc_finish(struct acc *a)
{
    struct tstat_tiles *out = a->out;
    int n = a->batches;
    for (int i = 0; i < out->count; i++) {
        double m = out->mean[i] / n;
        double var = (a->sum2[i] / n - m * m) * n / (n - 1);
        out->mean[i] = m;
        out->se[i] = sqrt(fmax(var, 0.0) / n);
    }
    out->image_mean = a->img / n;
    double var = (a->img2 / n - out->image_mean * out->image_mean) * n / (n - 1);
    out->image_se = sqrt(fmax(var, 0.0) / n);
    free(a->sum2);
    free(a->cur);
}

int tstat_render(const struct mf_scene *scene, const struct mf_bvh *bvh,
                 const struct mf_runner_options *opt, int batches, int tile,
                 struct tstat_tiles *out)
{
    int w = scene->camera.width, h = scene->camera.height;
    struct acc a;
    double *lum = malloc((size_t)w * h * sizeof(double));
    if (lum == NULL || acc_init(&a, w, h, tile, batches, out) < 0)
        return -1;
    for (int b = 0; b < batches; b++) {
        struct mf_film film;
        if (mf_film_init(&film, w, h) < 0)
            return -1;
        struct mf_runner_options o = *opt;
        o.seed = opt->seed + 1000u * (uint64_t)b;
        struct mf_runner_result res;
        int rc = mf_runner_render(scene, bvh, &o, &film, &res);
        if (rc < 0)
            return rc;
        for (size_t p = 0; p < (size_t)w * h; p++) {
            const double *d = film.rgb + 3 * p;
            lum[p] = (0.2126 * d[0] + 0.7152 * d[1] + 0.0722 * d[2]) / o.spp;
        }
        acc_add(&a, lum);
        mf_film_close(&film);
    }
    acc_finish(&a);
    free(lum);
    return 0;
}

void tstat_mlt(const struct mf_scene *scene, const struct mf_bvh *bvh,
               const struct mf_engine_options *base, int runs, int tile, struct tstat_tiles *out,
               double *b_mean, double *b_se)
{
    int w = scene->camera.width, h = scene->camera.height;
    struct acc a;
    double *lum = malloc((size_t)w * h * sizeof(double));
    assert_non_null(lum);
    assert_int_equal(acc_init(&a, w, h, tile, runs, out), 0);
    double b = 0.0, b2 = 0.0;
    for (int r = 0; r < runs; r++) {
        struct mf_engine_options o = *base;
        o.seed = base->seed + (uint64_t)r;
        struct mf_engine_result res;
        assert_int_equal(mf_engine_render(scene, bvh, &o, &res), 0);
        assert_int_equal(res.replay_mismatches, 0);
        assert_int_equal(res.nonfinite, 0);
        assert_int_equal(res.film_nonfinite, 0);
        b += res.pool_stats.b / runs;
        b2 += res.pool_stats.b * res.pool_stats.b / runs;
        for (size_t p = 0; p < (size_t)w * h; p++) {
            const float *c = res.image + 3 * p;
            assert_true(isfinite(c[0]) && isfinite(c[1]) && isfinite(c[2]));
            lum[p] = 0.2126 * (double)c[0] + 0.7152 * (double)c[1] + 0.0722 * (double)c[2];
        }
        acc_add(&a, lum);
        mf_engine_result_close(&res);
    }
    acc_finish(&a);
    free(lum);
    *b_mean = b;
    *b_se = sqrt(fmax(b2 - b * b, 0.0) / (runs - 1));
}

void tstat_tiles_close(struct tstat_tiles *t)
{
    free(t->mean);
    free(t->se);
    t->mean = t->se = NULL;
}

double tstat_normal_quantile(double alpha)
{
    /* Bisection on the complementary error function: plenty for tests. */
    double lo = 0.0, hi = 40.0;
    for (int i = 0; i < 200; i++) {
        double mid = 0.5 * (lo + hi);
        if (0.5 * erfc(mid / sqrt(2.0)) > alpha)
            lo = mid;
        else
            hi = mid;
    }
    return 0.5 * (lo + hi);
}

double tstat_bonferroni(double alpha, int tests, double dof)
{
    double z = tstat_normal_quantile(alpha / (2.0 * tests));
    /* Cornish-Fisher expansion of the Student-t quantile. */
    double z3 = z * z * z, z5 = z3 * z * z;
    return z + (z3 + z) / (4.0 * dof) + (5.0 * z5 + 16.0 * z3 + 3.0 * z) / (96.0 * dof * dof);
}

double tstat_chi2_quantile(double alpha, double k)
{
    double z = tstat_normal_quantile(alpha);
    double a = 2.0 / (9.0 * k);
    double c = 1.0 - a + z * sqrt(a);
    return k * c * c * c;
}

int tstat_tiles_agree(const char *what, const struct tstat_tiles *a, const struct tstat_tiles *b,
                      double alpha)
{
    double dof = (double)(a->batches - 1) + (double)(b->batches - 1);
    double bound = tstat_bonferroni(alpha, a->count, dof);
    double chi2 = 0.0, worst = 0.0;
    int worst_i = 0, used = 0;
    for (int i = 0; i < a->count; i++) {
        double s = sqrt(a->se[i] * a->se[i] + b->se[i] * b->se[i]);
        if (s == 0.0) {
            if (a->mean[i] != b->mean[i])
                return 0;
            continue;
        }
        double z = (a->mean[i] - b->mean[i]) / s;
        chi2 += z * z;
        used++;
        if (fabs(z) > fabs(worst)) {
            worst = z;
            worst_i = i;
        }
    }
    /* z^2 of a t statistic has mean dof / (dof - 2). */
    double chi2_bound = tstat_chi2_quantile(alpha, used) * dof / (dof - 2.0);
    printf("%s: %d tiles, worst z %.2f at tile %d (%.5g vs %.5g), bound %.2f; "
           "sum z^2 %.1f, bound %.1f; image %.5g +- %.2g vs %.5g +- %.2g\n",
           what, used, worst, worst_i, a->mean[worst_i], b->mean[worst_i], bound, chi2, chi2_bound,
           a->image_mean, a->image_se, b->image_mean, b->image_se);
    return fabs(worst) < bound && chi2 < chi2_bound;
}

void tstat_load(const char *json, struct mf_scene **scene, struct mf_bvh **bvh)
{
    char err[1024];
    int rc = mf_scene_json_parse(scene, json, "test-scene", MF_SOURCE_DIR, err, sizeof(err));
    if (rc < 0)
        fail_msg("scene: %s", err);
    rc = mf_bvh_create(bvh, *scene, MF_BVH_MEDIUM);
    assert_int_equal(rc, 0);
}

void tstat_load_demo(struct mf_scene **scene, struct mf_bvh **bvh, int res)
{
    char err[1024];
    int rc = mf_scene_json_load(scene, MF_SOURCE_DIR "/scenes/cornell-box.json", err, sizeof(err));
    if (rc < 0)
        fail_msg("%s", err);
    assert_int_equal(mf_camera_set_resolution(&(*scene)->camera, res, res), 0);
    assert_int_equal(mf_bvh_create(bvh, *scene, MF_BVH_MEDIUM), 0);
}
