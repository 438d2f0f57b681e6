/* The caustic pass (render/caustic.h) against an answer computed here,
 * independently of the renderer's light transport: a diffuse floor
 * (albedo RHO) at y = 0 under a flat water surface (a single smooth
 * dielectric quad, n = 1.33, at y = H_WATER), lit from above by a point or
 * area light at y = H_LIGHT and seen through the water.
 *
 * With paths of depth 2 and 3 only (camera - water - floor - water -
 * light), every pixel sees the floor through the water, and the floor is
 * lit only through it: the whole image is specular-diffuse-specular. Its
 * pixel value is
 *
 *     T(camera ray) / n^2 * RHO / pi * E(x)
 *
 * (1 / n^2: radiance leaving water for air, the renderer's convention for
 * camera paths), with E(x) the floor's irradiance, found by 1-D root
 * finding of the refracted ray from each light point to x (Snell), with
 * Fresnel transmittance and the flux-tube area ratio of a point source
 * seen through a flat interface, integrated over the light's area.
 *
 * Checks: PT and BDPT without the pass give the point-lit image no light
 * at all; the pass agrees with the answer within z * SE (from its groups,
 * Student-t, false-alarm rate 1e-3 per comparison) plus its own bias bound;
 * with a light large enough for PT, PT agrees with the answer and with the
 * pass; and PT and BDPT with the pass on leave the whole image to it. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "render/caustic.h"
#include "render/film.h"
#include "tstat.h"

#define RHO 0.6
#define IOR 1.33
#define H_WATER 0.5
#define H_LIGHT 3.0
#define RES 32
#define GROUPS 8

/* Unpolarized Fresnel transmittance through an interface of relative
 * index n, from the air side at cos_i (the same from the other side at
 * the refracted angle). */
static double transmit(double cos_i, double n)
{
    double sin2 = (1.0 - cos_i * cos_i) / (n * n);
    double cos_t = sqrt(1.0 - sin2);
    double rs = (cos_i - n * cos_t) / (cos_i + n * cos_t);
    double rp = (n * cos_i - cos_t) / (n * cos_i + cos_t);
    return 1.0 - 0.5 * (rs * rs + rp * rp);
}

/* Horizontal distance travelled from the light to the floor by a ray
 * leaving the light at angle ta from the vertical, and its derivative. */
static double reach(double ta, double *d_reach)
{
    double tw = asin(sin(ta) / IOR), up = H_LIGHT - H_WATER;
    double dtw = cos(ta) / (IOR * cos(tw));
    *d_reach = up / (cos(ta) * cos(ta)) + H_WATER / (cos(tw) * cos(tw)) * dtw;
    return up * tan(ta) + H_WATER * tan(tw);
}

/* Irradiance at the floor at horizontal distance r from a point source of
 * intensity i_of(ta) (per steradian, towards angle ta): flux into the cone
 * sin(ta) dta dphi lands on the ring r dr dphi. */
static double irradiance_point(double r, double intensity_cos_power)
{
    /* Newton's method from the paraxial guess: reach() is increasing and
     * convex in ta, so the iterates approach the root from above. */
    double d, ta = atan(r / (H_LIGHT - H_WATER + H_WATER / IOR));
    for (int it = 0; it < 12; it++) {
        double step = (reach(ta, &d) - r) / d;
        ta = fmin(fmax(ta - step, 0.0), 1.5707);
        if (fabs(step) < 1e-13)
            break;
    }
    reach(ta, &d);
    double emit = pow(cos(ta), intensity_cos_power), t = transmit(cos(ta), IOR);
    if (r < 1e-9)
        return emit * t / (d * d);
    return emit * t * sin(ta) / (r * d);
}

/* Irradiance at floor point (x, z): a point light of intensity le at
 * (0, H_LIGHT, 0) for half == 0, else a downward one-sided quad of
 * radiance le and half-side `half` (midpoint rule, 32 x 32). */
static double irradiance(double x, double z, double half, double le)
{
    if (half == 0.0)
        return le * irradiance_point(hypot(x, z), 0.0);
    enum { Q = 32 };
    double h = 2.0 * half / Q, sum = 0.0;
    for (int i = 0; i < Q; i++)
        for (int j = 0; j < Q; j++) {
            double lx = -half + (i + 0.5) * h, lz = -half + (j + 0.5) * h;
            sum += irradiance_point(hypot(x - lx, z - lz), 1.0);
        }
    return le * sum * h * h;
}

/* The image's mean, averaged over 2 x 2 positions in every pixel. */
static double reference_mean(const struct mf_scene *s, double half, double le)
{
    double sum = 0.0;
    for (int py = 0; py < RES; py++)
        for (int px = 0; px < RES; px++)
            for (int k = 0; k < 4; k++) {
                float rx = (float)px + ((float)(k % 2) + 0.5f) / 2.0f;
                float ry = (float)py + ((float)(k / 2) + 0.5f) / 2.0f;
                struct mf_v3 d = mf_v3_normalize(mf_camera_direction(&s->camera, rx, ry));
                struct mf_v3 o = s->camera.position;
                double t = (H_WATER - (double)o.y) / (double)d.y;
                double wx = (double)o.x + t * (double)d.x, wz = (double)o.z + t * (double)d.z;
                double cos_i = -(double)d.y, sin_i = sqrt(1.0 - cos_i * cos_i);
                double sin_t = sin_i / IOR, tan_t = sin_t / sqrt(1.0 - sin_t * sin_t);
                double hl = hypot((double)d.x, (double)d.z);
                double fx = wx + H_WATER * tan_t * (double)d.x / hl;
                double fz = wz + H_WATER * tan_t * (double)d.z / hl;
                double l =
                    transmit(cos_i, IOR) / (IOR * IOR) * RHO / M_PI * irradiance(fx, fz, half, le);
                sum += l / 4.0;
            }
    return sum / (RES * RES);
}

static void water_scene(double half, double le, struct mf_scene **scene, struct mf_bvh **bvh)
{
    char light[512], json[4096];
    if (half == 0.0)
        snprintf(light, sizeof(light),
                 "\"lights\": [{\"type\": \"point\", \"position\": [0, %g, 0],"
                 " \"intensity\": [%g, %g, %g]}],",
                 H_LIGHT, le, le, le);
    snprintf(json, sizeof(json),
             "{\"camera\": {\"position\": [0, 2.4, -2.6], \"look_at\": [0, 0, 0],"
             " \"fov\": 30, \"resolution\": [%d, %d]},"
             " \"integrator\": {\"max_depth\": 3, \"rr_depth\": 64},"
             " \"materials\": {\"sand\": {\"type\": \"diffuse\", \"albedo\": %g},"
             "  \"water\": {\"type\": \"dielectric\", \"ior\": %g},"
             "  \"black\": {\"type\": \"diffuse\", \"albedo\": 0}},"
             " %s"
             " \"shapes\": ["
             "  {\"type\": \"quad\", \"material\": \"sand\","
             "   \"vertices\": [[-4, 0, -4], [-4, 0, 4], [4, 0, 4], [4, 0, -4]]},"
             "  {\"type\": \"quad\", \"material\": \"water\","
             "   \"vertices\": [[-4, %g, -4], [-4, %g, 4], [4, %g, 4], [4, %g, -4]]}]}",
             RES, RES, RHO, IOR, half == 0.0 ? light : "", H_WATER, H_WATER, H_WATER, H_WATER);
    if (half > 0.0) {
        /* The area light: a quad facing down. */
        char *end = json + strlen(json) - 2; /* before "]}" */
        snprintf(end, sizeof(json) - (size_t)(end - json),
                 ", {\"type\": \"quad\", \"material\": \"black\","
                 " \"emission\": [%g, %g, %g],"
                 " \"vertices\": [[%g, %g, %g], [%g, %g, %g], [%g, %g, %g], [%g, %g, %g]]}]}",
                 le, le, le, -half, H_LIGHT, -half, half, H_LIGHT, -half, half, H_LIGHT, half,
                 -half, H_LIGHT, half);
    }
    tstat_load(json, scene, bvh);
}

struct estimate {
    double mean, se, bias; /* image mean luminance, its SE, a bound on its bias */
};

static void caustic_pass(const struct mf_scene *s, const struct mf_bvh *bvh, int iterations,
                         uint64_t photons, struct estimate *out)
{
    struct mf_caustic_options opt;
    mf_caustic_options_init(&opt);
    opt.max_depth = 3;
    opt.min_depth = 2;
    opt.groups = GROUPS;
    opt.iterations = iterations;
    opt.photons = photons;
    opt.seed = 17;
    opt.threads = 2;
    size_t pixels = RES * RES;
    float *image = malloc(pixels * 3 * sizeof(float));
    float *groups = malloc(GROUPS * pixels * 3 * sizeof(float));
    float *bias = malloc(pixels * sizeof(float));
    assert_non_null(image);
    assert_non_null(groups);
    assert_non_null(bias);
    struct mf_caustic_result res;
    assert_int_equal(mf_caustic_render(s, bvh, &opt, NULL, image, groups, bias, &res), 0);
    assert_int_equal(res.iterations, iterations);
    assert_true(res.stored > 0);
    assert_int_equal(res.nonfinite, 0);
    double gm[GROUPS], m = 0.0, v = 0.0, b = 0.0;
    for (int g = 0; g < GROUPS; g++) {
        gm[g] = 0.0;
        for (size_t p = 0; p < pixels; p++) {
            const float *c = groups + ((size_t)g * pixels + p) * 3;
            gm[g] += (0.2126 * (double)c[0] + 0.7152 * (double)c[1] + 0.0722 * (double)c[2]) /
                     (double)pixels;
        }
        m += gm[g] / GROUPS;
    }
    for (int g = 0; g < GROUPS; g++)
        v += (gm[g] - m) * (gm[g] - m);
    for (size_t p = 0; p < pixels; p++)
        b += (double)bias[p] / (double)pixels;
    out->mean = m;
    out->se = sqrt(v / (GROUPS * (GROUPS - 1.0)));
    out->bias = b;
    printf("caustic pass: %d iterations x %d groups, r %.4f -> %.4f, %.2f s: mean %.6f +- %.6f,"
           " bias bound %.6f (reported: mean %.6f +- %.6f, noise relMSE %.2e, bias relMSE %.2e)\n",
           res.iterations, GROUPS, res.radius0, res.radius_last, res.seconds, m, out->se, b,
           res.mean, res.mean_se, res.noise_relmse, res.bias_relmse);
    assert_true(fabs(res.mean - m) <= 1e-6 * fabs(m) + 1e-12);
    free(image);
    free(groups);
    free(bias);
}

/* PT or BDPT over `batches` independent images: the image mean and SE. */
static void runner_mean(const struct mf_scene *s, const struct mf_bvh *bvh, enum mf_algo algo,
                        int spp, int batches, int caustic, struct estimate *out)
{
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.algo = algo;
    opt.spp = spp;
    opt.seed = 5;
    opt.threads = 2;
    opt.min_depth = 2;
    opt.caustic_pass = caustic;
    struct tstat_tiles t;
    assert_int_equal(tstat_render(s, bvh, &opt, batches, 16, &t), 0);
    out->mean = t.image_mean;
    out->se = t.image_se;
    out->bias = 0.0;
    tstat_tiles_close(&t);
}

static double critical(void)
{
    return tstat_bonferroni(1e-3, 1, GROUPS - 1);
}

/* The pass agrees with the answer: |error| <= z SE + bias bound, and the
 * test could see a 10 % error. */
static void check_against(const char *what, const struct estimate *e, double exact)
{
    double z = critical(), allowed = z * e->se + e->bias;
    printf("%s: %.6f, exact %.6f, ratio %.4f, allowed +- %.6f (z %.2f x se %.6f + bias %.6f)\n",
           what, e->mean, exact, e->mean / exact, allowed, z, e->se, e->bias);
    assert_true(allowed < 0.1 * exact);
    assert_true(fabs(e->mean - exact) <= allowed);
}

static void test_caustic_point_light_under_water(void **state)
{
    (void)state;
    struct mf_scene *s;
    struct mf_bvh *bvh;
    water_scene(0.0, 20.0, &s, &bvh);
    double exact = reference_mean(s, 0.0, 20.0);
    struct estimate pt, bdpt, pm;
    runner_mean(s, bvh, MF_ALGO_PT, 4, 4, 0, &pt);
    runner_mean(s, bvh, MF_ALGO_BDPT, 4, 4, 0, &bdpt);
    printf("point light: exact %.6f, PT %.6f, BDPT %.6f\n", exact, pt.mean, bdpt.mean);
    /* No strategy samples these paths: both miss all of it. */
    assert_true(exact > 0.01);
    assert_true(pt.mean < 0.01 * exact);
    assert_true(bdpt.mean < 0.01 * exact);
    caustic_pass(s, bvh, 24, 20000, &pm);
    check_against("point light, caustic pass", &pm, exact);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

static void test_caustic_large_light_agrees_with_pt(void **state)
{
    (void)state;
    struct mf_scene *s;
    struct mf_bvh *bvh;
    water_scene(1.0, 2.0, &s, &bvh);
    double exact = reference_mean(s, 1.0, 2.0);
    struct estimate pt, pm, left;
    runner_mean(s, bvh, MF_ALGO_PT, 64, 8, 0, &pt);
    double z = tstat_bonferroni(1e-3, 1, 7);
    printf("large light: exact %.6f, PT %.6f +- %.6f (ratio %.4f)\n", exact, pt.mean, pt.se,
           pt.mean / exact);
    assert_true(z * pt.se < 0.05 * exact);
    assert_true(fabs(pt.mean - exact) <= z * pt.se);
    caustic_pass(s, bvh, 24, 20000, &pm);
    check_against("large light, caustic pass", &pm, exact);
    double d = pm.mean - pt.mean, sd = sqrt(pm.se * pm.se + pt.se * pt.se);
    printf("pass - PT: %.6f, allowed %.6f\n", d, z * sd + pm.bias);
    assert_true(fabs(d) <= z * sd + pm.bias);
    /* With the pass on, every path here is the pass's: PT and BDPT leave
     * them all out (one rule, in every strategy). */
    runner_mean(s, bvh, MF_ALGO_PT, 4, 2, 1, &left);
    assert_true(left.mean == 0.0);
    runner_mean(s, bvh, MF_ALGO_BDPT, 4, 2, 1, &left);
    assert_true(left.mean == 0.0);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_caustic_point_light_under_water),
        cmocka_unit_test(test_caustic_large_light_agrees_with_pt),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
