/* The Sobol pairs and the stratified sampler (render/sobol.h,
 * render/sampler.h): the generator matrix follows its recurrence, every
 * scrambled prefix of 2^m points is a (0, m, 2)-net, index permutations
 * are bijections, numbers of different pairs are uncorrelated and
 * uniform, a smooth 2D integral's variance falls well below the
 * independent sampler's, every pair of the sampler is a net over a
 * pixel's samples, and its three ways of drawing agree. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

#include <cmocka.h>

#include "base/rng.h"
#include "render/sampler.h"
#include "render/sobol.h"

static void test_sobol_matrix_follows_its_recurrence(void **state)
{
    (void)state;
    uint32_t m = 1;
    for (int k = 1; k <= 32; k++) {
        if (k > 1)
            m = (m << 1) ^ m;
        assert_int_equal(mf_sobol_u32(1u << (k - 1), 1), m << (32 - k));
        assert_int_equal(mf_sobol_u32(1u << (k - 1), 0), 1u << (32 - k));
    }
    /* The first points of dimension 1: 0, 1/2, 3/4, 1/4, 5/8. */
    const double want[] = {0, 0.5, 0.75, 0.25, 0.625};
    for (uint32_t i = 0; i < 5; i++)
        assert_true(fabs(mf_sobol_u32(i, 1) * 0x1p-32 - want[i]) < 1e-12);
}

/* Every elementary interval of area 2^-m holds exactly one of the first
 * 2^m points, scrambled or not. */
static void test_sobol_prefixes_are_nets(void **state)
{
    (void)state;
    static int count[1 << 12];
    for (uint32_t seed = 0; seed < 4; seed++)
        for (int m = 0; m <= 12; m++) {
            uint32_t n = 1u << m;
            for (int j = 0; j <= m; j++) {
                memset(count, 0, sizeof(int) * n);
                for (uint32_t i = 0; i < n; i++) {
                    uint32_t x = mf_sobol_u32(i, 0), y = mf_sobol_u32(i, 1);
                    if (seed) {
                        x = mf_sobol_owen(x, seed * 0x9e3779b9u);
                        y = mf_sobol_owen(y, seed * 0x85ebca6bu);
                    }
                    uint32_t a = j ? x >> (32 - j) : 0, b = m - j ? y >> (32 - (m - j)) : 0;
                    count[(a << (m - j)) | b]++;
                }
                for (uint32_t c = 0; c < n; c++)
                    assert_int_equal(count[c], 1);
            }
        }
}

static void test_sobol_permutations_are_bijections(void **state)
{
    (void)state;
    static int seen[1000];
    const uint32_t sizes[] = {1, 2, 3, 7, 16, 100, 1000};
    for (size_t k = 0; k < sizeof(sizes) / sizeof(sizes[0]); k++)
        for (uint32_t seed = 1; seed < 50; seed++) {
            uint32_t n = sizes[k];
            memset(seen, 0, sizeof(seen));
            for (uint32_t i = 0; i < n; i++) {
                uint32_t j = mf_sampler_permute(i, n, seed * 2654435761u);
                assert_true(j < n);
                seen[j]++;
            }
            for (uint32_t i = 0; i < n; i++)
                assert_int_equal(seen[i], 1);
        }
}

/* One sample's numbers from different pairs must be independent (the same
 * index behind two scrambles would tie their leading bits): over many
 * pixels, the correlation of dimension 0 with 2 and of 1 with 3 is that of
 * independent uniforms, and each number's mean is 1/2. */
static void test_sobol_pairs_are_independent(void **state)
{
    (void)state;
    const int pixels = 20000, spp = 16;
    double s[4] = {0}, s02 = 0, s13 = 0;
    long n = 0;
    for (int p = 0; p < pixels; p++)
        for (int i = 0; i < spp; i++) {
            struct mf_sobol_sampler ss;
            mf_sobol_sampler_init(&ss, 7, (uint64_t)p, (uint32_t)i, (uint32_t)spp);
            double u[4];
            for (int d = 0; d < 4; d++) {
                u[d] = mf_sampler_next(&ss.base, MF_STREAM_CAMERA);
                assert_true(u[d] >= 0.0 && u[d] < 1.0);
                s[d] += u[d];
            }
            s02 += (u[0] - 0.5) * (u[2] - 0.5);
            s13 += (u[1] - 0.5) * (u[3] - 0.5);
            n++;
        }
    /* Independent uniforms: each mean has sd sqrt(1/12 / n), each product
     * term has variance 1/144; 4.5 sigma. */
    double sd_mean = sqrt(1.0 / 12.0 / (double)n), sd_prod = sqrt(1.0 / 144.0 / (double)n);
    for (int d = 0; d < 4; d++)
        assert_true(fabs(s[d] / (double)n - 0.5) < 4.5 * sd_mean);
    printf("corr(0,2) %.5f, corr(1,3) %.5f (sd %.5f)\n", s02 / (double)n * 12.0,
           s13 / (double)n * 12.0, sd_prod * 12.0);
    assert_true(fabs(s02 / (double)n) < 4.5 * sd_prod);
    assert_true(fabs(s13 / (double)n) < 4.5 * sd_prod);
}

/* The integral of a smooth function over the unit square from 64 samples:
 * unbiased with both samplers, and the stratified one's variance over
 * seeds at least ten times lower. */
static void test_sobol_beats_independent_on_a_smooth_integrand(void **state)
{
    (void)state;
    const int runs = 400, spp = 64;
    const double exact = (1.0 - cos(1.0)) * (exp(1.0) - 1.0);
    double mean[2] = {0}, var[2] = {0};
    for (int kind = 0; kind < 2; kind++) {
        double sum = 0, sum2 = 0;
        for (int r = 0; r < runs; r++) {
            double est = 0;
            for (int i = 0; i < spp; i++) {
                struct mf_sobol_sampler ss;
                struct mf_independent_sampler is;
                struct mf_sampler *smp;
                if (kind == 0) {
                    mf_sobol_sampler_init(&ss, (uint64_t)r, 3, (uint32_t)i, (uint32_t)spp);
                    smp = &ss.base;
                } else {
                    mf_independent_sampler_init(&is, mf_rng_hash3((uint64_t)r, 3, (uint64_t)i));
                    smp = &is.base;
                }
                double x = mf_sampler_next(smp, MF_STREAM_CAMERA);
                double y = mf_sampler_next(smp, MF_STREAM_CAMERA);
                est += sin(x) * exp(y) / spp;
            }
            sum += est;
            sum2 += est * est;
        }
        mean[kind] = sum / runs;
        var[kind] = sum2 / runs - mean[kind] * mean[kind];
        double z = (mean[kind] - exact) / sqrt(var[kind] / runs);
        printf("%s: mean %.6f (exact %.6f, z %.2f), variance %.3g\n",
               kind ? "independent" : "sobol", mean[kind], exact, z, var[kind]);
        assert_true(fabs(z) < 4.0);
    }
    assert_true(var[0] < 0.1 * var[1]);
}

/* The sampler's pairs over one pixel's 2^m samples are scrambled nets:
 * for every pair of the path, each elementary interval of area 2^-m holds
 * exactly one sample's point (24-bit floats keep the leading 6 bits). */
static void test_sobol_sampler_pairs_are_nets_over_a_pixel(void **state)
{
    (void)state;
    enum { M = 6, N = 1 << M, PAIRS = 5 };
    float u[N][2 * PAIRS];
    for (uint64_t pixel = 0; pixel < 8; pixel++) {
        for (int i = 0; i < N; i++) {
            struct mf_sobol_sampler ss;
            mf_sobol_sampler_init(&ss, 11, pixel, (uint32_t)i, N);
            mf_sampler_next_n(&ss.base, MF_STREAM_LIGHT, u[i], 2 * PAIRS);
        }
        for (int k = 0; k < PAIRS; k++)
            for (int j = 0; j <= M; j++) {
                int count[N] = {0};
                for (int i = 0; i < N; i++) {
                    int a = (int)(u[i][2 * k] * (float)(1 << j));
                    int b = (int)(u[i][2 * k + 1] * (float)(1 << (M - j)));
                    count[(a << (M - j)) | b]++;
                }
                for (int c = 0; c < N; c++)
                    assert_int_equal(count[c], 1);
            }
    }
}

/* One number at a time, in runs of any length, or only the used ones: a
 * stream gives the same numbers; a pair none of whose numbers is used may
 * be left at 0.5; another stream's draws change nothing. */
static void test_sobol_sampler_calls_agree(void **state)
{
    (void)state;
    enum { N = 14 };
    struct mf_sobol_sampler a, b, c;
    mf_sobol_sampler_init(&a, 5, 77, 3, 10);
    mf_sobol_sampler_init(&b, 5, 77, 3, 10);
    mf_sobol_sampler_init(&c, 5, 77, 3, 10);
    float ua[N], ub[N], uc[N];
    for (int i = 0; i < N; i++) {
        ua[i] = mf_sampler_next(&a.base, MF_STREAM_CAMERA);
        mf_sampler_next(&a.base, MF_STREAM_LIGHT);
    }
    const int runs[] = {3, 4, 1, 6};
    const unsigned used[] = {0x4u, 0x0u, 0x1u, 0x30u};
    for (int r = 0, o = 0; r < 4; o += runs[r], r++) {
        mf_sampler_next_n(&b.base, MF_STREAM_CAMERA, ub + o, runs[r]);
        mf_sampler_next_used(&c.base, MF_STREAM_CAMERA, uc + o, runs[r], used[r]);
    }
    for (int i = 0; i < N; i++)
        assert_true(ua[i] == ub[i]);
    /* Used: 2 (run 0), 7 (run 2), 12 and 13 (run 3); the pairs (4, 5) of
     * run 1 and (8, 9) of run 3 are whole inside their runs and unused. */
    const int want[] = {2, 7, 12, 13};
    for (int k = 0; k < 4; k++)
        assert_true(uc[want[k]] == ua[want[k]]);
    for (int i = 4; i < 6; i++)
        assert_true(uc[i] == 0.5f && uc[i + 4] == 0.5f);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_sobol_matrix_follows_its_recurrence),
        cmocka_unit_test(test_sobol_prefixes_are_nets),
        cmocka_unit_test(test_sobol_permutations_are_bijections),
        cmocka_unit_test(test_sobol_pairs_are_independent),
        cmocka_unit_test(test_sobol_beats_independent_on_a_smooth_integrand),
        cmocka_unit_test(test_sobol_sampler_pairs_are_nets_over_a_pixel),
        cmocka_unit_test(test_sobol_sampler_calls_agree),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
