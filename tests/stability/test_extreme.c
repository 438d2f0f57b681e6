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
#include <jansson.h>

#include "base/rng.h"
#include "engine/engine.h"
#include "render/scene_json.h"
#include "render/transform.h"
#include "sched.h"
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
    /* MMLT: b* (the image's total, chains' part) agrees too. Its standard
     * error is not larger for the near-point light: every pool path
     * reaches the light by a connection, whose variance depends on the
     * light's position and power, not its size (paths that hit it by
     * chance carry MIS weights near zero). */
    struct mf_engine_result r[2];
    const char *json[2] = {ROOM(QUAD_LIGHT("1000", "0.03"), "0.7"),
                           ROOM(QUAD_LIGHT("1e9", "0.00003"), "0.7")};
    for (int i = 0; i < 2; i++) {
        struct mf_scene *s;
        struct mf_bvh *bvh;
        tstat_load(json[i], &s, &bvh);
        struct mf_engine_options o;
        mf_engine_options_init(&o);
        o.kind = MF_MLT_MMLT;
        o.seed = 40 + (uint64_t)i;
        o.mutations_per_pixel = 2000;
        assert_int_equal(mf_engine_render(s, bvh, &o, &r[i]), 0);
        assert_int_equal(r[i].film_nonfinite + r[i].nonfinite, 0);
        mf_bvh_destroy(bvh);
        mf_scene_destroy(s);
    }
    double bz =
        (r[0].pool_stats.b - r[1].pool_stats.b) /
        sqrt(r[0].pool_stats.se * r[0].pool_stats.se + r[1].pool_stats.se * r[1].pool_stats.se);
    double mz = (r[0].image_mean - r[1].image_mean) / sqrt(r[0].image_mean_se * r[0].image_mean_se +
                                                           r[1].image_mean_se * r[1].image_mean_se);
    printf("mmlt: b* %.5f +- %.2g vs %.5f +- %.2g (z %.2f), image mean z %.2f\n", r[0].pool_stats.b,
           r[0].pool_stats.se, r[1].pool_stats.b, r[1].pool_stats.se, bz, mz);
    assert_true(fabs(bz) < 3.0 && fabs(mz) < 3.0);
    /* Reported, finite and of the same order: not hidden, not blown up. */
    assert_true(r[1].pool_stats.se > 0.5 * r[0].pool_stats.se &&
                r[1].pool_stats.se < 2.0 * r[0].pool_stats.se);
    mf_engine_result_close(&r[0]);
    mf_engine_result_close(&r[1]);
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
    /* BDPT against the chains over the same paths: the caustic pass (which
     * the scene analysis would turn on for the floor seen through the
     * sphere) is test_caustic's. */
    e.caustics = MF_CAUSTICS_OFF;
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

/* 2^30 synthetic splats into a 2 x 2 film through the farm's own path: two
 * "leases" splat into their films (double), hand a float32 delta every 2^22
 * splats (what a worker sends), and the coordinator's merge adds the
 * deltas into the groups' films; the merged sums agree with a compensated
 * long-double sum of the same values to 1e-6 relative. */
enum { SPLAT_DELTA_EVERY = 1 << 22, SPLAT_DELTAS = 128 };

struct splat_job {
    struct mf_film film;
    float *deltas; /* SPLAT_DELTAS x 12 */
    long double sum[12], comp[12];
    uint64_t seed;
};

static void *on_splat_start(void *arg)
{
    struct splat_job *j = arg;
    struct mf_rng r;
    mf_rng_seed(&r, j->seed, 1);
    for (int d = 0; d < SPLAT_DELTAS; d++) {
        for (uint64_t i = 0; i < SPLAT_DELTA_EVERY; i++) {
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
        mf_film_take(&j->film, j->deltas + 12 * d);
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
        jobs[t].deltas = malloc(SPLAT_DELTAS * 12 * sizeof(float));
        assert_non_null(jobs[t].deltas);
        jobs[t].seed = 10 + (uint64_t)t;
        assert_int_equal(pthread_create(&tid[t], NULL, on_splat_start, &jobs[t]), 0);
    }
    for (int t = 0; t < 2; t++)
        pthread_join(tid[t], NULL);
    struct mf_sched_job sj;
    assert_int_equal(mf_sched_job_init(&sj, 2, 2, 2, 2, 1, 1), 0);
    for (int t = 0; t < 2; t++)
        mf_sched_issue(&sj, &sj.lease[t], t, 0.0, 1e9);
    for (int d = 0; d < SPLAT_DELTAS; d++)
        for (int t = 0; t < 2; t++) {
            struct mf_delta delta = {.lease = sj.lease[t].id,
                                     .epoch = sj.lease[t].epoch,
                                     .sequence = (uint64_t)d + 1,
                                     .mutations = SPLAT_DELTA_EVERY,
                                     .rgb = jobs[t].deltas + 12 * d,
                                     .floats = 12};
            assert_int_equal(mf_sched_merge(&sj, &delta, t), MF_MERGE_APPLIED);
        }
    struct mf_film merged;
    assert_int_equal(mf_film_init(&merged, 2, 2), 0);
    mf_film_add(&merged, &sj.film[0]);
    mf_film_add(&merged, &sj.film[1]);
    double worst = 0.0;
    for (int i = 0; i < 12; i++) {
        long double ref = jobs[0].sum[i] + jobs[1].sum[i];
        double rel = fabs((double)(((long double)merged.rgb[i] - ref) / ref));
        worst = fmax(worst, rel);
    }
    printf("2^30 splats in %d float32 deltas: worst relative difference %.3g\n", 2 * SPLAT_DELTAS,
           worst);
    assert_true(worst < 1e-6);
    assert_int_equal(merged.nonfinite, 0);
    assert_int_equal(sj.counts.applied, 2 * SPLAT_DELTAS);
    mf_film_close(&merged);
    mf_sched_job_close(&sj);
    for (int t = 0; t < 2; t++) {
        mf_film_close(&jobs[t].film);
        free(jobs[t].deltas);
    }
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

/* The demo box with a 4 x 4 emitter of radiance 1e4 on the back wall, at
 * 64 x 64 a seventh of one pixel, holding about half the image's
 * luminance. */
static void load_bright_pixel_scene(struct mf_scene **scene, struct mf_bvh **bvh,
                                    const struct mf_v3 corner[4])
{
    json_error_t e;
    json_t *root = json_load_file(MF_SOURCE_DIR "/scenes/cornell-box.json", 0, &e);
    assert_non_null(root);
    json_t *v = json_array();
    for (int k = 0; k < 4; k++)
        json_array_append_new(v, json_pack("[f, f, f]", (double)corner[k].x, (double)corner[k].y,
                                           (double)corner[k].z));
    json_array_append_new(
        json_object_get(root, "shapes"),
        json_pack("{s:s, s:f, s:o}", "type", "quad", "emission", 1e4, "vertices", v));
    char *text = json_dumps(root, 0);
    json_decref(root);
    tstat_load(text, scene, bvh);
    free(text);
    mf_bvh_destroy(*bvh);
    assert_int_equal(mf_camera_set_resolution(&(*scene)->camera, 64, 64), 0);
    assert_int_equal(mf_bvh_create(bvh, *scene, MF_BVH_MEDIUM), 0);
}

/* A one-pixel super-bright emitter seen directly. By default the separate
 * pass carries it, finds it from the emitter's projected footprint (a
 * 4-sample pilot misses a seventh of a pixel more often than not) and
 * gives its pixel thousands of stratified samples: the pixel's value is
 * L x (covered fraction) plus the wall around it, to 1 %. When the chains
 * are made to carry it instead (--chains-see-emitters), the pool finds it
 * rarely (se(b*) grows tenfold), groups that found it disagree with those
 * that did not, and the diagnostics flag its tile as not mixing. */
static void test_extreme_one_pixel_emitter(void **state)
{
    (void)state;
    const struct mf_v3 corner[4] = {{287.6f, 400.0f, 559.1f},
                                    {283.6f, 400.0f, 559.1f},
                                    {283.6f, 404.0f, 559.1f},
                                    {287.6f, 404.0f, 559.1f}};
    struct mf_scene *s;
    struct mf_bvh *bvh;
    load_bright_pixel_scene(&s, &bvh, corner);
    /* The emitter is parallel to the image plane: its footprint is the
     * quadrilateral of its projected corners. */
    double rx[4], ry[4], area = 0.0;
    for (int k = 0; k < 4; k++) {
        float x, y;
        assert_true(mf_camera_raster(
            &s->camera, mf_v3_normalize(mf_v3_sub(corner[k], s->camera.position)), &x, &y));
        rx[k] = x;
        ry[k] = y;
    }
    for (int k = 0; k < 4; k++)
        area += rx[k] * ry[(k + 1) % 4] - rx[(k + 1) % 4] * ry[k];
    area = fabs(area) / 2.0;
    int px = (int)rx[0], py = (int)ry[0];
    for (int k = 1; k < 4; k++)
        assert_true((int)rx[k] == px && (int)ry[k] == py); /* inside one pixel */
    int tile = (py / 16) * 4 + px / 16;
    printf("emitter covers %.4f of pixel (%d, %d), tile %d\n", area, px, py, tile);

    struct mf_engine_result r[2];
    for (int chains_see = 0; chains_see < 2; chains_see++) {
        struct mf_engine_options o;
        mf_engine_options_init(&o);
        o.kind = MF_MLT_MMLT;
        o.seed = 77;
        o.separate_emitters = !chains_see;
        o.segment = 2000; /* 16 rounds of 256 chains: reproducible batches */
        o.mutations_per_pixel = 16.0 * 2000.0 * 256.0 / (64.0 * 64.0);
        assert_int_equal(mf_engine_render(s, bvh, &o, &r[chains_see]), 0);
        assert_int_equal(r[chains_see].film_nonfinite + r[chains_see].nonfinite, 0);
        assert_true(r[chains_see].conv_valid);
    }
    /* The pixel: the emitter's share plus the wall's over the rest (the
     * mean of the four neighbours; the wall is smooth there). */
    const float *img = r[0].image;
    double wall = 0.0;
    const int nb[4][2] = {{-1, 0}, {1, 0}, {0, -1}, {0, 1}};
    for (int k = 0; k < 4; k++)
        wall += (double)img[3 * ((size_t)(py + nb[k][1]) * 64 + (size_t)(px + nb[k][0])) + 1] / 4;
    double got = (double)img[3 * ((size_t)py * 64 + (size_t)px) + 1];
    double expect = 1e4 * area + (1.0 - area) * wall;
    printf("pixel %.2f, expected %.2f (wall %.3f); separate pass refined %llu pixels\n", got,
           expect, wall, (unsigned long long)r[0].direct_refined);
    assert_true(fabs(got - expect) < 0.01 * expect);
    const struct mf_conv_summary *c[2] = {&r[0].conv, &r[1].conv};
    int flagged[2] = {0, 0};
    for (int i = 0; i < 2; i++) {
        for (int k = 0; k < c[i]->flags_kept; k++)
            flagged[i] |= c[i]->flags[k].tile == tile;
        printf("%s: se(b*)/b* %.3g, max R-hat %.3f, min ESS bulk %.0f tail %.0f, %d tiles "
               "flagged, emitter tile %s\n",
               i ? "chains see it" : "separate pass", r[i].pool_stats.se / r[i].pool_stats.b,
               c[i]->max_rhat, c[i]->min_ess_bulk, c[i]->min_ess_tail, c[i]->flagged,
               flagged[i] ? "flagged" : "not flagged");
    }
    /* The separate pass's estimate has no chain noise in it: the tile
     * mixes like any other. */
    assert_false(flagged[0]);
    assert_true(flagged[1]);
    assert_true(c[1]->worst_tile == tile || c[1]->worst_ess_tile == tile);
    assert_true(r[1].pool_stats.se / r[1].pool_stats.b >
                5.0 * r[0].pool_stats.se / r[0].pool_stats.b);
    mf_engine_result_close(&r[0]);
    mf_engine_result_close(&r[1]);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

/* The light shut in a closed box: every estimator gives an image of exact
 * zeros, and MCMC says why instead of dividing by b* = 0. */
static void test_extreme_black_scene(void **state)
{
    (void)state;
    const char *json = ROOM("{\"type\": \"quad\", \"emission\": 10, \"vertices\": [[-0.1, 0.5, "
                            "-0.1], [0.1, 0.5, -0.1], [0.1, 0.5, 0.1], [-0.1, 0.5, 0.1]]}, "
                            "{\"type\": \"box\", \"min\": [-0.2, 0.4, -0.2], \"max\": [0.2, 0.6, "
                            "0.2], \"material\": \"w\"}",
                            "0.7");
    struct mf_scene *s;
    struct mf_bvh *bvh;
    tstat_load(json, &s, &bvh);
    for (int a = 0; a < 2; a++) {
        struct mf_film film;
        assert_int_equal(mf_film_init(&film, 16, 16), 0);
        struct mf_runner_options o;
        mf_runner_options_init(&o);
        o.algo = a;
        o.spp = 16;
        struct mf_runner_result res;
        assert_int_equal(mf_runner_render(s, bvh, &o, &film, &res), 0);
        assert_int_equal(res.nonfinite, 0);
        double most = 0.0;
        for (size_t i = 0; i < 16 * 16 * 3; i++)
            most = fmax(most, fabs(film.rgb[i]));
        printf("%s: largest pixel sum %g\n", a ? "bdpt" : "pt", most);
        assert_true(most == 0.0);
        mf_film_close(&film);
    }
    for (int k = 0; k < 2; k++) {
        struct mf_engine_options o;
        mf_engine_options_init(&o);
        o.kind = k ? MF_MLT_MMLT : MF_MLT_PSSMLT;
        o.mutations_per_pixel = 16;
        struct mf_engine_result r;
        assert_int_equal(mf_engine_render(s, bvh, &o, &r), 0);
        assert_int_equal(r.stop, MF_STOP_NO_LIGHT);
        assert_true(r.pool_stats.b == 0.0 && r.image_mean == 0.0);
        assert_true(isfinite(r.image_mean_se));
        for (size_t i = 0; i < 16 * 16 * 3; i++)
            assert_true(r.image[i] == 0.0f);
        mf_engine_result_close(&r);
    }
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
        cmocka_unit_test(test_extreme_one_pixel_emitter),
        cmocka_unit_test(test_extreme_black_scene),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
