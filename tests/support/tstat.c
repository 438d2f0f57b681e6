#include "tstat.h"

#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>

#include <cmocka.h>

#include "render/scene_json.h"
#include "stats/tiles.h"

/* Hands a finished summary's arrays to the tests' struct. */
static void take_tiles(struct mf_tiles *t, struct tstat_tiles *out)
{
    out->tiles_x = t->tiles_x;
    out->tiles_y = t->tiles_y;
    out->count = t->count;
    out->batches = t->batches;
    out->mean = t->mean;
    out->se = t->se;
    out->image_mean = t->image_mean;
    out->image_se = t->image_se;
}

/* The tests' struct seen as a summary, for mf_tiles_compare. */
static struct mf_tiles tiles_view(const struct tstat_tiles *t)
{
    struct mf_tiles v = {.tiles_x = t->tiles_x,
                         .tiles_y = t->tiles_y,
                         .count = t->count,
                         .batches = t->batches,
                         .mean = t->mean,
                         .se = t->se,
                         .image_mean = t->image_mean,
                         .image_se = t->image_se};
    return v;
}

int tstat_render(const struct mf_scene *scene, const struct mf_bvh *bvh,
                 const struct mf_runner_options *opt, int batches, int tile,
                 struct tstat_tiles *out)
{
    int w = scene->camera.width, h = scene->camera.height;
    struct mf_tiles a;
    double *lum = malloc((size_t)w * h * sizeof(double));
    if (lum == NULL || mf_tiles_init(&a, w, h, tile) < 0)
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
        mf_tiles_add(&a, lum);
        mf_film_close(&film);
    }
    mf_tiles_finish(&a);
    take_tiles(&a, out);
    free(lum);
    return 0;
}

void tstat_mlt(const struct mf_scene *scene, const struct mf_bvh *bvh,
               const struct mf_engine_options *base, int runs, int tile, struct tstat_tiles *out,
               double *b_mean, double *b_se)
{
    int w = scene->camera.width, h = scene->camera.height;
    struct mf_tiles a;
    double *lum = malloc((size_t)w * h * sizeof(double));
    assert_non_null(lum);
    assert_int_equal(mf_tiles_init(&a, w, h, tile), 0);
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
        mf_tiles_add(&a, lum);
        mf_engine_result_close(&res);
    }
    mf_tiles_finish(&a);
    take_tiles(&a, out);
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
    return mf_tiles_normal_quantile(alpha);
}

double tstat_bonferroni(double alpha, int tests, double dof)
{
    return mf_tiles_bonferroni(alpha, tests, dof);
}

double tstat_chi2_quantile(double alpha, double k)
{
    return mf_tiles_chi2_quantile(alpha, k);
}

int tstat_tiles_agree(const char *what, const struct tstat_tiles *a, const struct tstat_tiles *b,
                      double alpha)
{
    struct mf_tiles va = tiles_view(a), vb = tiles_view(b);
    struct mf_tiles_verdict v;
    mf_tiles_compare(&va, &vb, alpha, &v);
    int i = v.worst_tile;
    printf("%s: %d tiles, worst z %.2f at tile %d (%.5g vs %.5g), bound %.2f; "
           "sum z^2 %.1f, bound %.1f; image %.5g +- %.2g vs %.5g +- %.2g\n",
           what, v.used, v.worst_z, i, a->mean[i], b->mean[i], v.bound, v.chi2, v.chi2_bound,
           a->image_mean, a->image_se, b->image_mean, b->image_se);
    return v.agree;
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
