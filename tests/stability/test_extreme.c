/* Stiff and extreme cases: each states what a correct renderer shows and
 * checks it (zero non-finite splats, the mean within its standard errors of
 * the answer). */
#include <math.h>
#include <pthread.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "base/rng.h"
#include "engine/engine.h"
#include "render/transform.h"
#include "tstat.h"

static void render_mean(const char *json, enum mf_algo algo, int spp, int batches,
                        struct tstat_tiles *t)
{
    struct mf_scene *s;
    struct mf_bvh *bvh;
    tstat_load(json, &s, &bvh);
    struct mf_runner_options o;
    mf_runner_options_init(&o);
    o.algo = algo;
    o.spp = spp;
    o.seed = 3;
    assert_int_equal(tstat_render(s, bvh, &o, batches, 8, t), 0);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

#define ROOM(LIGHT, ALBEDO)                                                                        \
    "{\"camera\": {\"position\": [0, 0, -0.9], \"look_at\": [0, 0, 1], \"fov\": 70,"               \
    " \"resolution\": [16, 16]}, \"integrator\": {\"max_depth\": 16},"                             \
    " \"materials\": {\"w\": {\"type\": \"diffuse\", \"albedo\": " ALBEDO "}},"                    \
    " \"shapes\": [{\"type\": \"box\", \"min\": [-1, -1, -1], \"max\": [1, 1, 1], \"inward\": "    \
    "true, \"material\": \"w\"}, " LIGHT "]}"

#define QUAD_LIGHT(L, H)                                                                           \
    "{\"type\": \"quad\", \"emission\": " L ", \"vertices\": [[-" H ", 0.99, -" H "], [" H         \
    ", 0.99, -" H "], [" H ", 0.99, " H "], [-" H ", 0.99, " H "]]}"

/* Radiance x 1e6: the image x 1e6, exactly up to rounding (the estimators
 * are linear in the emission), with nothing overflowing. */
static void test_extreme_radiance_times_1e6(void **state)
{
    (void)state;
    for (int a = 0; a < 2; a++) {
        struct tstat_tiles lo, hi;
        render_mean(ROOM(QUAD_LIGHT("10", "0.3"), "0.7"), a, 4, 4, &lo);
        render_mean(ROOM(QUAD_LIGHT("1e7", "0.3"), "0.7"), a, 4, 4, &hi);
        double r = hi.image_mean / lo.image_mean;
        printf("%s: ratio %.9g\n", a ? "bdpt" : "pt", r);
        assert_true(fabs(r / 1e6 - 1.0) < 1e-5);
        tstat_tiles_close(&lo);
        tstat_tiles_close(&hi);
    }
}

/* The same power from a light of 1e-6 the area: the same image within
 * noise. */
static void test_extreme_near_point_light(void **state)
{
    (void)state;
    struct tstat_tiles big, tiny;
    render_mean(ROOM(QUAD_LIGHT("1000", "0.03"), "0.7"), MF_ALGO_BDPT, 8, 16, &big);
    /* Half-size 0.03 -> 0.00003: area 1e-6 times, radiance 1e6 times. */
    render_mean(ROOM(QUAD_LIGHT("1e9", "0.00003"), "0.7"), MF_ALGO_BDPT, 8, 16, &tiny);
    double z = (big.image_mean - tiny.image_mean) /
               sqrt(big.image_se * big.image_se + tiny.image_se * tiny.image_se);
    printf("area light %.5f +- %.2g, near-point %.5f +- %.2g, z %.2f\n", big.image_mean,
           big.image_se, tiny.image_mean, tiny.image_se, z);
    /* A 6 cm light and a point at its centre light a 2 m room alike to far
     * better than the noise. */
    assert_true(fabs(z) < 3.0);
    tstat_tiles_close(&big);
    tstat_tiles_close(&tiny);
}

/* Furnace with albedo 0.999 and max depth 1000: paths of ~600 vertices on
 * average; MIS ratios and throughputs stay finite and unbiased. */
static void test_extreme_furnace_albedo_0999(void **state)
{
    (void)state;
    const char *json =
        "{\"camera\": {\"position\": [0.1, -0.2, 0.05], \"look_at\": [0.3, 0.1, 1],"
        " \"fov\": 70, \"resolution\": [4, 4]}, \"integrator\": {\"max_depth\": 1000, "
        "\"rr_depth\": 1},"
        " \"materials\": {\"w\": {\"type\": \"diffuse\", \"albedo\": 0.999}},"
        " \"shapes\": [{\"type\": \"box\", \"min\": [-1, -1, -1], \"max\": [1, 1, 1],"
        " \"inward\": true, \"material\": \"w\", \"emission\": 1.0}]}";
    double exact = (1.0 - pow(0.999, 1001)) / 0.001;
    for (int a = 0; a < 2; a++) {
        struct tstat_tiles t;
        render_mean(json, a, a ? 1 : 64, 16, &t);
        /* BDPT's connections grow with the square of the path length: it
         * gets few samples, and a looser precision requirement. */
        double z = (t.image_mean - exact) / t.image_se;
        printf("%s: %.3f +- %.3f, exact %.3f, z %.2f\n", a ? "bdpt" : "pt", t.image_mean,
               t.image_se, exact, z);
        assert_true(isfinite(t.image_mean));
        assert_true(fabs(z) < 3.0);
        assert_true(t.image_se < (a ? 0.05 : 0.01) * exact);
        tstat_tiles_close(&t);
    }
}

/* Degenerate geometry contributes nothing and is never sampled as a
 * light: a zero-area emitter, duplicate and collinear vertices, a needle. */
static void test_extreme_degenerate_geometry(void **state)
{
    (void)state;
    const char *json =
        ROOM(QUAD_LIGHT(
                 "10", "0.3") ", {\"type\": \"triangles\", \"emission\": 1e6, "
                              "\"positions\": [[0,0,0],[0,0,0],[0.1,0.1,0.1],[0.2,0.2,0.2]], "
                              "\"indices\": [[0,1,2],[0,2,3],[1,1,1]]},"
                              "{\"type\": \"triangles\", \"material\": \"w\", "
                              "\"positions\": [[-0.5,-0.5,0.5],[0.5,-0.5,0.5],[0.5,-0.49999,0.5]], "
                              "\"indices\": [[0,1,2]]}",
             "0.7");
    struct mf_scene *s;
    struct mf_bvh *bvh;
    tstat_load(json, &s, &bvh);
    assert_int_equal(s->light_count, 2); /* the quad's two triangles only */
    assert_int_equal(s->degenerate_dropped, 3);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
    struct tstat_tiles with, without;
    render_mean(json, MF_ALGO_BDPT, 8, 8, &with);
    render_mean(ROOM(QUAD_LIGHT("10", "0.3"), "0.7"), MF_ALGO_BDPT, 8, 8, &without);
    assert_true(isfinite(with.image_mean));
    assert_true(tstat_tiles_agree("degenerate vs clean", &with, &without, 1e-3));
    tstat_tiles_close(&with);
    tstat_tiles_close(&without);
}

/* Point light, glass sphere, diffuse floor: a caustic only bidirectional
 * estimators can find (specular-diffuse-specular from the camera's side).
 * BDPT and PSSMLT agree on it, with no NaN from delta densities. */
static void test_extreme_point_light_caustic(void **state)
{
    (void)state;
    const char *json =
        "{\"camera\": {\"position\": [0, 2, -3], \"look_at\": [0, 0, 0], \"fov\": 40,"
        " \"resolution\": [32, 32]}, \"integrator\": {\"max_depth\": 6},"
        " \"materials\": {\"floor\": {\"type\": \"diffuse\", \"albedo\": 0.8},"
        "  \"glass\": {\"type\": \"dielectric\", \"ior\": 1.5}},"
        " \"shapes\": [{\"type\": \"quad\", \"material\": \"floor\", \"vertices\":"
        "  [[-3, 0, -3], [-3, 0, 3], [3, 0, 3], [3, 0, -3]]},"
        "  {\"type\": \"sphere\", \"center\": [0, 0.8, 0], \"radius\": 0.5, \"material\": "
        "\"glass\"}],"
        " \"lights\": [{\"type\": \"point\", \"position\": [0, 3, 0], \"intensity\": 20}]}";
    struct mf_scene *s;
    struct mf_bvh *bvh;
    tstat_load(json, &s, &bvh);
    struct mf_runner_options o;
    mf_runner_options_init(&o);
    o.algo = MF_ALGO_BDPT;
    o.spp = 16;
    o.seed = 8;
    struct tstat_tiles bd;
    assert_int_equal(tstat_render(s, bvh, &o, 16, 8, &bd), 0);
    struct mf_engine_options e;
    mf_engine_options_init(&e);
    e.mutations_per_pixel = 256;
    e.groups = 8;
    e.chains = 64;
    e.seed = 100;
    struct tstat_tiles ml;
    double b, b_se;
    tstat_mlt(s, bvh, &e, 8, 8, &ml, &b, &b_se);
    /* The caustic under the sphere is several times brighter than the
     * floor's far corner. */
    printf("caustic tile %.4f, corner tile %.4f\n", bd.mean[9], bd.mean[0]);
    assert_true(bd.mean[9] > 3.0 * bd.mean[0]);
    assert_true(tstat_tiles_agree("caustic bdpt vs pssmlt", &bd, &ml, 1e-3));
    tstat_tiles_close(&bd);
    tstat_tiles_close(&ml);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

/* 2^30 synthetic splats through the real film and merge code, on two
 * threads into a 2x2 film, against a compensated long-double sum. */
struct splat_job {
    struct mf_film film;
    long double sum[12], comp[12];
    uint64_t seed, n;
};

static void *on_splat_start(void *arg)
{
    struct splat_job *j = arg;
    struct mf_rng r;
    mf_rng_seed(&r, j->seed, 1);
    for (uint64_t i = 0; i < j->n; i++) {
        float v = mf_rng_next_float(&r) * 0.01f;
        int px = (int)(i & 3);
        mf_film_splat(&j->film, (float)(px & 1) + 0.5f, (float)(px >> 1) + 0.5f,
                      mf_rgb(v, 2.0f * v, 1e-3f * v));
        float c[3] = {v, 2.0f * v, 1e-3f * v};
        for (int k = 0; k < 3; k++) {
            /* Kahan in long double: the reference. */
            long double y = (long double)c[k] - j->comp[3 * px + k];
            long double t = j->sum[3 * px + k] + y;
            j->comp[3 * px + k] = (t - j->sum[3 * px + k]) - y;
            j->sum[3 * px + k] = t;
        }
    }
    return NULL;
}

static void test_extreme_billion_splats(void **state)
{
    (void)state;
    struct splat_job jobs[2];
    pthread_t tid[2];
    for (int t = 0; t < 2; t++) {
        memset(&jobs[t], 0, sizeof(jobs[t]));
        assert_int_equal(mf_film_init(&jobs[t].film, 2, 2), 0);
        jobs[t].seed = 10 + (uint64_t)t;
        jobs[t].n = (uint64_t)1 << 29;
        assert_int_equal(pthread_create(&tid[t], NULL, on_splat_start, &jobs[t]), 0);
    }
    for (int t = 0; t < 2; t++)
        pthread_join(tid[t], NULL);
    struct mf_film merged;
    assert_int_equal(mf_film_init(&merged, 2, 2), 0);
    mf_film_add(&merged, &jobs[0].film);
    mf_film_add(&merged, &jobs[1].film);
    double worst = 0.0;
    for (int i = 0; i < 12; i++) {
        long double ref = jobs[0].sum[i] + jobs[1].sum[i];
        double rel = fabs((double)(((long double)merged.rgb[i] - ref) / ref));
        worst = fmax(worst, rel);
    }
    printf("2^30 splats: worst relative difference %.3g\n", worst);
    assert_true(worst < 1e-6);
    assert_int_equal(merged.nonfinite, 0);
    mf_film_close(&merged);
    for (int t = 0; t < 2; t++)
        mf_film_close(&jobs[t].film);
}

/* All albedos 1e-3: the image is direct light plus a 1e-3-sized indirect
 * term, and Russian roulette from the first bounce (survival 1e-3, weight
 * 1e3) stays unbiased against no roulette at all. */
static void test_extreme_tiny_albedo_roulette(void **state)
{
    (void)state;
    struct mf_scene *s;
    struct mf_bvh *bvh;
    tstat_load(ROOM(QUAD_LIGHT("10", "0.3"), "0.001"), &s, &bvh);
    struct mf_runner_options o;
    mf_runner_options_init(&o);
    o.spp = 64;
    o.seed = 21;
    struct tstat_tiles direct, off, on, bd;
    o.max_depth = 1;
    assert_int_equal(tstat_render(s, bvh, &o, 16, 8, &direct), 0);
    o.max_depth = 16;
    o.rr_depth = 1000;
    assert_int_equal(tstat_render(s, bvh, &o, 16, 8, &off), 0);
    o.rr_depth = 1;
    o.seed = 22;
    assert_int_equal(tstat_render(s, bvh, &o, 16, 8, &on), 0);
    o.algo = MF_ALGO_BDPT;
    o.spp = 16;
    assert_int_equal(tstat_render(s, bvh, &o, 16, 8, &bd), 0);
    double indirect = off.image_mean - direct.image_mean;
    printf("direct %.6g, full %.6g (indirect %.3g), roulette %.6g +- %.2g, bdpt %.6g +- %.2g\n",
           direct.image_mean, off.image_mean, indirect, on.image_mean, on.image_se, bd.image_mean,
           bd.image_se);
    /* The indirect term is positive and about albedo times the direct. */
    assert_true(indirect > 0.0 && indirect < 0.01 * direct.image_mean);
    double z = (on.image_mean - off.image_mean) /
               sqrt(on.image_se * on.image_se + off.image_se * off.image_se);
    assert_true(fabs(z) < 3.0);
    assert_true(tstat_tiles_agree("tiny albedo bdpt vs pt", &bd, &off, 1e-3));
    tstat_tiles_close(&direct);
    tstat_tiles_close(&off);
    tstat_tiles_close(&on);
    tstat_tiles_close(&bd);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

/* Grazing camera and grazing light on a large plane, tilted and moved off
 * the axes so that hit points carry rounding error: direct light only, so
 * every pixel has a closed form, albedo / pi * I cos / r^2 at the point its
 * ray hits; shadow acne would darken whole stripes of pixels. */
static void test_extreme_grazing_plane(void **state)
{
    (void)state;
    const char *json =
        "{\"camera\": {\"position\": [0, 0.05, -10], \"look_at\": [0, 0, 10], \"fov\": 10,"
        " \"resolution\": [64, 32]}, \"integrator\": {\"max_depth\": 1},"
        " \"materials\": {\"w\": {\"type\": \"diffuse\", \"albedo\": 0.5}},"
        " \"shapes\": [{\"type\": \"quad\", \"material\": \"w\", \"vertices\":"
        "  [[-1000, 0, -1000], [-1000, 0, 1000], [1000, 0, 1000], [1000, 0, -1000]]}],"
        " \"lights\": [{\"type\": \"point\", \"position\": [0, 0.02, 30], \"intensity\": 1e4}],"
        " \"transform\": [{\"rotate\": {\"axis\": [1, 0.3, 0.2], \"angle\": 37}},"
        "  {\"translate\": [123.4, 56.7, -89.1]}]}";
    struct mf_scene *s;
    struct mf_bvh *bvh;
    tstat_load(json, &s, &bvh);
    struct mf_transform rot = mf_transform_rotate(37.0, mf_v3(1.0f, 0.3f, 0.2f));
    struct mf_transform move = mf_transform_translate(123.4, 56.7, -89.1);
    struct mf_transform t = mf_transform_mul(&move, &rot);
    struct mf_v3 p0 = mf_transform_point(&t, mf_v3(0, 0, 0));
    struct mf_v3 n = mf_v3_normalize(mf_transform_vector(&t, mf_v3(0, 1, 0)));
    struct mf_v3 light = mf_transform_point(&t, mf_v3(0, 0.02f, 30));
    struct mf_film film;
    assert_int_equal(mf_film_init(&film, 64, 32), 0);
    struct mf_runner_options o;
    mf_runner_options_init(&o);
    o.spp = 64;
    struct mf_runner_result res;
    assert_int_equal(mf_runner_render(s, bvh, &o, &film, &res), 0);
    assert_int_equal(res.nonfinite, 0);
    int checked = 0, over = 0, wx = 0, wy = 0;
    double worst = 0.0;
    struct mf_v3 org = s->camera.position;
    for (int y = 0; y < 32; y++)
        for (int x = 0; x < 64; x++) {
            double expect = 0.0, lo = HUGE_VAL, hi = 0.0;
            int hits = 0;
            for (int j = 0; j < 64; j++) {
                struct mf_v3 d =
                    mf_camera_direction(&s->camera, (float)x + ((float)(j % 8) + 0.5f) / 8.0f,
                                        (float)y + ((float)(j / 8) + 0.5f) / 8.0f);
                double dn = (double)mf_v3_dot(d, n);
                if (!(dn < 0.0))
                    continue;
                double tt = (double)mf_v3_dot(mf_v3_sub(p0, org), n) / dn;
                double q[3] = {(double)org.x + tt * (double)d.x, (double)org.y + tt * (double)d.y,
                               (double)org.z + tt * (double)d.z};
                double l[3] = {(double)light.x - q[0], (double)light.y - q[1],
                               (double)light.z - q[2]};
                double r2 = l[0] * l[0] + l[1] * l[1] + l[2] * l[2];
                double c =
                    (l[0] * (double)n.x + l[1] * (double)n.y + l[2] * (double)n.z) / sqrt(r2);
                double e = 0.5 / M_PI * 1e4 * c / r2;
                expect += e;
                lo = fmin(lo, e);
                hi = fmax(hi, e);
                hits++;
            }
            expect /= 64.0;
            /* Pixels on the horizon mix plane and sky, and pixels whose
             * irradiance varies by more than 2x inside them are too noisy
             * for a 64-sample comparison. */
            if (hits < 64 || hi > 2.0 * lo)
                continue;
            const double *d = film.rgb + 3 * ((size_t)y * 64 + x);
            double got = d[1] / o.spp;
            double rel = fabs(got - expect) / expect;
            if (rel > worst) {
                worst = rel;
                wx = x;
                wy = y;
            }
            over += rel > 0.05;
            checked++;
        }
    printf("grazing plane: %d pixels, worst relative error %.3g at (%d, %d), %d over 5 %%\n",
           checked, worst, wx, wy, over);
    assert_true(checked > 500);
    /* Jitter noise over 64 samples of a smooth field is well under 5 %. */
    assert_true(worst < 0.05);
    mf_film_close(&film);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_extreme_radiance_times_1e6),
        cmocka_unit_test(test_extreme_near_point_light),
        cmocka_unit_test(test_extreme_degenerate_geometry),
        cmocka_unit_test(test_extreme_point_light_caustic),
        cmocka_unit_test(test_extreme_furnace_albedo_0999),
        cmocka_unit_test(test_extreme_billion_splats),
        cmocka_unit_test(test_extreme_tiny_albedo_roulette),
        cmocka_unit_test(test_extreme_grazing_plane),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
