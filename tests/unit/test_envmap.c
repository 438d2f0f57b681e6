/* The equal-area square (round trips both ways, constant Jacobian), the
 * piecewise-constant 2D distribution (density integrates to one, samples
 * follow it), environment images and lights (sampled directions follow the
 * density, which integrates to one over the sphere) and reading them from
 * files. Statistical tests use chi-square at a false-alarm rate of 1e-4. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "base/error.h"
#include "base/rng.h"
#include "render/envmap.h"
#include "render/light.h"
#include "render/warp.h"
#include "tstat.h"

static float uniform(struct mf_rng *r)
{
    return (float)mf_rng_next_double(r);
}

static void test_envmap_equal_area_round_trips(void **state)
{
    (void)state;
    struct mf_rng r;
    mf_rng_seed(&r, 1, 2);
    double worst_w = 0.0, worst_uv = 0.0;
    for (int i = 0; i < 200000; i++) {
        struct mf_v3 w = mf_warp_uniform_sphere(uniform(&r), uniform(&r));
        float u, v;
        mf_warp_equal_area_square(w, &u, &v);
        assert_true(u >= 0.0f && u <= 1.0f && v >= 0.0f && v <= 1.0f);
        struct mf_v3 back = mf_warp_equal_area_sphere(u, v);
        worst_w = fmax(worst_w, (double)mf_v3_length(mf_v3_sub(back, w)));
        float su = uniform(&r), sv = uniform(&r), bu, bv;
        struct mf_v3 d = mf_warp_equal_area_sphere(su, sv);
        assert_true(fabsf(mf_v3_length(d) - 1.0f) < 1e-5f);
        mf_warp_equal_area_square(d, &bu, &bv);
        /* The poles (the centre, the corners) have no angle to keep. */
        float a = 2.0f * su - 1.0f, b = 2.0f * sv - 1.0f;
        if (fabsf(a) + fabsf(b) > 1e-3f && 2.0f - fabsf(a) - fabsf(b) > 1e-3f)
            worst_uv = fmax(worst_uv, fmax(fabs((double)(bu - su)), fabs((double)(bv - sv))));
    }
    printf("equal-area: sphere -> square -> sphere within %.2g, square -> sphere -> square "
           "within %.2g\n",
           worst_w, worst_uv);
    assert_true(worst_w < 2e-5);
    assert_true(worst_uv < 2e-5);
    /* The orientation pbrt-v4's images use: the centre is +z, the corners
     * -z, and (1, 0.5) is +x, (0.5, 1) is +y. */
    struct mf_v3 c = mf_warp_equal_area_sphere(0.5f, 0.5f), x = mf_warp_equal_area_sphere(1, 0.5f);
    struct mf_v3 y = mf_warp_equal_area_sphere(0.5f, 1), k = mf_warp_equal_area_sphere(0, 0);
    assert_true(c.z > 0.9999f && x.x > 0.9999f && y.y > 0.9999f && k.z < -0.9999f);
}

/* The Jacobian by finite differences away from the seams (the axes and
 * the diamond's edge, where the map's derivative jumps): |dw/du x dw/dv| =
 * 4 pi. And uniform directions land in equal numbers in the cells of a
 * grid on the square (chi-square). */
static void test_envmap_equal_area_constant_jacobian(void **state)
{
    (void)state;
    struct mf_rng r;
    mf_rng_seed(&r, 3, 4);
    const float h = 1e-3f;
    double worst = 0.0;
    int checked = 0;
    for (int i = 0; i < 20000; i++) {
        float u = uniform(&r), v = uniform(&r);
        float a = 2.0f * u - 1.0f, b = 2.0f * v - 1.0f;
        if (fabsf(a) < 8 * h || fabsf(b) < 8 * h || fabsf(fabsf(a) + fabsf(b) - 1.0f) < 8 * h ||
            u < 4 * h || u > 1 - 4 * h || v < 4 * h || v > 1 - 4 * h)
            continue;
        struct mf_v3 du =
            mf_v3_sub(mf_warp_equal_area_sphere(u + h, v), mf_warp_equal_area_sphere(u - h, v));
        struct mf_v3 dv =
            mf_v3_sub(mf_warp_equal_area_sphere(u, v + h), mf_warp_equal_area_sphere(u, v - h));
        double j = (double)mf_v3_length(mf_v3_cross(du, dv)) / (4.0 * (double)h * (double)h);
        worst = fmax(worst, fabs(j / (4.0 * M_PI) - 1.0));
        checked++;
    }
    printf("equal-area Jacobian: worst relative deviation from 4 pi %.3g over %d points\n", worst,
           checked);
    assert_true(checked > 10000);
    assert_true(worst < 0.01);

    enum { K = 16, N = 400000 };
    static int count[K * K];
    memset(count, 0, sizeof(count));
    for (int i = 0; i < N; i++) {
        float u, v;
        mf_warp_equal_area_square(mf_warp_uniform_sphere(uniform(&r), uniform(&r)), &u, &v);
        int cx = (int)fminf(u * K, K - 1), cy = (int)fminf(v * K, K - 1);
        count[cy * K + cx]++;
    }
    double chi2 = 0.0, e = (double)N / (K * K);
    for (int i = 0; i < K * K; i++)
        chi2 += ((double)count[i] - e) * ((double)count[i] - e) / e;
    double bound = tstat_chi2_quantile(1e-4, K * K - 1);
    printf("uniform directions over %d cells of the square: chi2 %.1f (bound %.1f)\n", K * K, chi2,
           bound);
    assert_true(chi2 < bound);
}

static void random_weights(float *w, int n, struct mf_rng *r)
{
    for (int i = 0; i < n; i++) {
        float x = uniform(r);
        /* Some zeros, some large: the shape of a sky with a sun. */
        w[i] = x < 0.2f ? 0.0f : (x > 0.98f ? 50.0f * x : x);
    }
}

static void test_envmap_distrib2d(void **state)
{
    (void)state;
    enum { W = 7, H = 5, N = 300000 };
    float w[W * H];
    struct mf_rng r;
    mf_rng_seed(&r, 5, 6);
    random_weights(w, W * H, &r);
    struct mf_distrib2d d;
    assert_int_equal(mf_distrib2d_init(&d, w, W, H), 0);
    /* The density integrates to one (on a grid finer than the cells). */
    double integral = 0.0;
    for (int y = 0; y < 10 * H; y++)
        for (int x = 0; x < 10 * W; x++)
            integral += (double)mf_distrib2d_pdf(&d, (x + 0.5f) / (10 * W), (y + 0.5f) / (10 * H));
    integral /= 100.0 * W * H;
    printf("distrib2d: density integrates to %.7f\n", integral);
    assert_true(fabs(integral - 1.0) < 1e-5);
    /* Samples land in the cells in proportion to their weights. */
    double total = 0.0;
    for (int i = 0; i < W * H; i++)
        total += (double)w[i];
    static int count[W * H];
    memset(count, 0, sizeof(count));
    for (int i = 0; i < N; i++) {
        float x, y, pdf;
        mf_distrib2d_sample(&d, uniform(&r), uniform(&r), &x, &y, &pdf);
        assert_true(x >= 0.0f && x < 1.0f && y >= 0.0f && y < 1.0f);
        assert_true(pdf > 0.0f);
        assert_true(fabsf(pdf - mf_distrib2d_pdf(&d, x, y)) <= 1e-6f * pdf);
        count[(int)(y * H) * W + (int)(x * W)]++;
    }
    double chi2 = 0.0;
    int dof = -1;
    for (int i = 0; i < W * H; i++) {
        double e = N * (double)w[i] / total;
        if (e == 0.0) {
            assert_int_equal(count[i], 0);
            continue;
        }
        chi2 += ((double)count[i] - e) * ((double)count[i] - e) / e;
        dof++;
    }
    double bound = tstat_chi2_quantile(1e-4, dof);
    printf("distrib2d: chi2 %.1f over %d dof (bound %.1f)\n", chi2, dof, bound);
    assert_true(chi2 < bound);
    mf_distrib2d_close(&d);
    float zero[4] = {0, 0, 0, 0};
    assert_int_equal(mf_distrib2d_init(&d, zero, 2, 2), MF_EINVAL);
}

/* A 12 x 12 image: random colours, black patches and one bright pixel. */
static struct mf_envmap *make_map(void)
{
    enum { S = 12 };
    float rgb[S * S * 3];
    struct mf_rng r;
    mf_rng_seed(&r, 7, 8);
    random_weights(rgb, S * S * 3, &r);
    rgb[3 * (4 * S + 9)] = 500.0f;
    struct mf_envmap *m = malloc(sizeof(*m));
    assert_non_null(m);
    assert_int_equal(mf_envmap_init(m, rgb, S), 0);
    return m;
}

/* The light's density per steradian integrates to one over the sphere,
 * and the directions it samples follow it: chi-square over the cells of a
 * grid on the light's equal-area square, each cell's probability taken
 * from the density itself. */
static void check_light(const struct mf_light *l, const char *what)
{
    /* Cells and sub-points aligned with the 12 x 12 image's pixels. */
    enum { K = 12, SUB = 8, N = 400000 };
    static double expect[K * K];
    double integral = 0.0;
    for (int cy = 0; cy < K; cy++)
        for (int cx = 0; cx < K; cx++) {
            double p = 0.0;
            for (int j = 0; j < SUB; j++)
                for (int i = 0; i < SUB; i++) {
                    float u = (cx + (i + 0.5f) / SUB) / K, v = (cy + (j + 0.5f) / SUB) / K;
                    struct mf_v3 w = mf_frame_to_world(&l->frame, mf_warp_equal_area_sphere(u, v));
                    p += (double)mf_light_pdf_infinite(l, w);
                }
            /* Each sub-point stands for 4 pi / (K SUB)^2 steradians. */
            expect[cy * K + cx] = p * 4.0 * M_PI / ((double)K * K * SUB * SUB);
            integral += expect[cy * K + cx];
        }
    printf("%s: density integrates to %.6f over the sphere\n", what, integral);
    assert_true(fabs(integral - 1.0) < 1e-4);
    static int count[K * K];
    memset(count, 0, sizeof(count));
    struct mf_rng r;
    mf_rng_seed(&r, 9, 10);
    for (int i = 0; i < N; i++) {
        float pdf, u, v;
        struct mf_v3 w = mf_light_sample_infinite(l, uniform(&r), uniform(&r), &pdf);
        assert_true(fabsf(mf_v3_length(w) - 1.0f) < 1e-4f);
        assert_true(pdf > 0.0f);
        assert_true(fabsf(pdf - mf_light_pdf_infinite(l, w)) <= 1e-4f * pdf);
        assert_false(mf_rgb_is_black(mf_light_infinite_radiance(l, w)));
        mf_warp_equal_area_square(mf_frame_to_local(&l->frame, w), &u, &v);
        count[(int)fminf(v * K, K - 1) * K + (int)fminf(u * K, K - 1)]++;
    }
    double chi2 = 0.0;
    int dof = -1;
    for (int i = 0; i < K * K; i++) {
        double e = N * expect[i];
        if (e < 5.0)
            continue;
        chi2 += ((double)count[i] - e) * ((double)count[i] - e) / e;
        dof++;
    }
    double bound = tstat_chi2_quantile(1e-4, dof);
    printf("%s: sampled directions chi2 %.1f over %d dof (bound %.1f)\n", what, chi2, dof, bound);
    assert_true(chi2 < bound);
}

static void test_envmap_light_sampling(void **state)
{
    (void)state;
    /* Light space turned and mirrored, as a pbrt CTM may be. */
    struct mf_v3 n = mf_v3_normalize(mf_v3(0.3f, 0.8f, -0.5f)), s, t;
    mf_v3_basis(n, &s, &t);
    struct mf_light l = {.type = MF_LIGHT_INFINITE, .radiance = mf_rgb(1, 2, 3)};
    l.frame = (struct mf_frame){mf_v3_neg(s), t, n};
    l.map = make_map();
    check_light(&l, "image environment");
    mf_envmap_close(l.map);
    free(l.map);
    l.map = NULL;
    check_light(&l, "constant environment");
}

/* What an upward-facing patch receives from a map (pbrt-v4's
 * "illuminance" normalisation): pi L for a constant one, none from a map
 * that is black above the horizon. */
static void test_envmap_upper_irradiance(void **state)
{
    (void)state;
    enum { S = 32 };
    static float rgb[S * S * 3];
    for (int i = 0; i < S * S * 3; i++)
        rgb[i] = 2.0f;
    struct mf_envmap m;
    assert_int_equal(mf_envmap_init(&m, rgb, S), 0);
    double e = mf_envmap_upper_irradiance(&m);
    printf("constant map L = 2: upper irradiance %.5f, exact 2 pi = %.5f\n", e, 2.0 * M_PI);
    assert_true(fabs(e / (2.0 * M_PI) - 1.0) < 0.01);
    mf_envmap_close(&m);
    /* Only the -z hemisphere (the corners beyond the diamond) lit. */
    for (int y = 0; y < S; y++)
        for (int x = 0; x < S; x++) {
            float u = (x + 0.5f) / S, v = (y + 0.5f) / S;
            int lower = fabsf(2 * u - 1) + fabsf(2 * v - 1) > 1.0f;
            for (int c = 0; c < 3; c++)
                rgb[3 * (y * S + x) + c] = lower ? 1.0f : 0.0f;
        }
    assert_int_equal(mf_envmap_init(&m, rgb, S), 0);
    assert_true(mf_envmap_upper_irradiance(&m) == 0.0);
    mf_envmap_close(&m);
}

/* Writes a PFM of w x h colour pixels, row 0 the top (stored last). */
static void write_pfm(const char *path, int w, int h, const float *rgb)
{
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    fprintf(f, "PF\n%d %d\n-1.0\n", w, h);
    for (int y = h - 1; y >= 0; y--)
        assert_int_equal(fwrite(rgb + 3 * (size_t)y * w, sizeof(float), 3 * (size_t)w, f),
                         3 * (size_t)w);
    fclose(f);
}

static void test_envmap_read(void **state)
{
    (void)state;
    char dir[] = "/tmp/mf_envmap_XXXXXX", path[256], err[512];
    assert_non_null(mkdtemp(dir));
    snprintf(path, sizeof(path), "%s/env.pfm", dir);
    float rgb[8 * 4 * 3];
    for (int i = 0; i < 8 * 4 * 3; i++)
        rgb[i] = 0.25f + (float)(i % 7);
    struct mf_envmap *m;
    struct mf_rgb c;
    int w, h;
    /* Square: read as stored, row 0 at the top (the PFM stores it last). */
    write_pfm(path, 4, 4, rgb);
    assert_int_equal(mf_envmap_read(path, &m, &c, &w, &h, err, sizeof(err)), 0);
    assert_non_null(m);
    assert_int_equal(m->size, 4);
    assert_true(m->pixels[0].r == rgb[0] && m->pixels[5].g == rgb[16]);
    mf_envmap_close(m);
    free(m);
    /* Not square: refused with the reason. */
    write_pfm(path, 8, 4, rgb);
    assert_int_equal(mf_envmap_read(path, &m, &c, &w, &h, err, sizeof(err)), MF_EINVAL);
    printf("refused: %s\n", err);
    assert_non_null(strstr(err, "square"));
    /* Not square but constant: a constant L. */
    for (int i = 0; i < 8 * 4 * 3; i++)
        rgb[i] = i % 3 == 0 ? 1.0f : 0.5f;
    write_pfm(path, 8, 4, rgb);
    assert_int_equal(mf_envmap_read(path, &m, &c, &w, &h, err, sizeof(err)), 1);
    assert_null(m);
    assert_true(c.r == 1.0f && c.g == 0.5f && c.b == 0.5f && w == 8 && h == 4);
    unlink(path);
    rmdir(dir);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_envmap_equal_area_round_trips),
        cmocka_unit_test(test_envmap_equal_area_constant_jacobian),
        cmocka_unit_test(test_envmap_distrib2d),
        cmocka_unit_test(test_envmap_light_sampling),
        cmocka_unit_test(test_envmap_upper_irradiance),
        cmocka_unit_test(test_envmap_read),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
