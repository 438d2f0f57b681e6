#include "tstat.h"

#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>

#include <cmocka.h>

#include "render/scene_json.h"

int tstat_render(const struct mf_scene *scene, const struct mf_bvh *bvh,
                 const struct mf_runner_options *opt, int batches, int tile,
                 struct tstat_tiles *out)
{
    int w = scene->camera.width, h = scene->camera.height;
    out->tiles_x = (w + tile - 1) / tile;
    out->tiles_y = (h + tile - 1) / tile;
    out->count = out->tiles_x * out->tiles_y;
    out->batches = batches;
    out->mean = calloc((size_t)out->count, sizeof(double));
    out->se = calloc((size_t)out->count, sizeof(double));
    double *sum2 = calloc((size_t)out->count, sizeof(double));
    double *cur = calloc((size_t)out->count, sizeof(double));
    if (!out->mean || !out->se || !sum2 || !cur)
        return -1;
    double img_sum = 0.0, img_sum2 = 0.0;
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
        for (int i = 0; i < out->count; i++)
            cur[i] = 0.0;
        double img = 0.0;
        for (int y = 0; y < h; y++)
            for (int x = 0; x < w; x++) {
                const double *d = film.rgb + 3 * ((size_t)y * w + x);
                double l = (0.2126 * d[0] + 0.7152 * d[1] + 0.0722 * d[2]) / o.spp;
                cur[(y / tile) * out->tiles_x + x / tile] += l;
                img += l;
            }
        img /= (double)w * h;
        img_sum += img;
        img_sum2 += img * img;
        for (int i = 0; i < out->count; i++) {
            double v = cur[i] / ((double)tile * tile);
            out->mean[i] += v;
            sum2[i] += v * v;
        }
        mf_film_close(&film);
    }
    for (int i = 0; i < out->count; i++) {
        double m = out->mean[i] / batches;
        double var = (sum2[i] / batches - m * m) * batches / (batches - 1);
        out->mean[i] = m;
        out->se[i] = sqrt(fmax(var, 0.0) / batches);
    }
    out->image_mean = img_sum / batches;
    double var = (img_sum2 / batches - out->image_mean * out->image_mean) * batches / (batches - 1);
    out->image_se = sqrt(fmax(var, 0.0) / batches);
    free(sum2);
    free(cur);
    return 0;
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
