/* BSDF sampling against evaluation: the sampled directions follow the
 * evaluated pdf (chi-square over the sphere), the pdf integrates to at most
 * one, sample() reports what eval() and pdf() say, energy is conserved and
 * the adjoint (importance) BSDF is the transpose of the radiance one. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>

#include <cmocka.h>

#include "base/rng.h"
#include "render/bsdf.h"
#include "tstat.h"

#define NZ 24
#define NPHI 48
#define SUB 24

static struct mf_v3 dir_of(double z, double phi)
{
    double r = sqrt(fmax(0.0, 1.0 - z * z));
    return mf_v3((float)(r * cos(phi)), (float)(r * sin(phi)), (float)z);
}

static struct mf_v3 wo_at(double theta_deg, double phi_deg)
{
    double t = theta_deg * M_PI / 180.0, p = phi_deg * M_PI / 180.0;
    return mf_v3((float)(sin(t) * cos(p)), (float)(sin(t) * sin(p)), (float)cos(t));
}

/* Integrates the pdf over each (z, phi) cell: the sphere in equal areas. */
static double integrate_cells(const struct mf_material *m, struct mf_v3 wo, double *cells)
{
    double total = 0.0, dz = 2.0 / NZ, dphi = 2.0 * M_PI / NPHI;
    for (int i = 0; i < NZ; i++)
        for (int j = 0; j < NPHI; j++) {
            double sum = 0.0;
            for (int a = 0; a < SUB; a++)
                for (int b = 0; b < SUB; b++) {
                    double z = -1.0 + dz * (i + (a + 0.5) / SUB);
                    double phi = dphi * (j + (b + 0.5) / SUB);
                    sum += (double)mf_bsdf_pdf(m, wo, dir_of(z, phi));
                }
            cells[i * NPHI + j] = sum * dz * dphi / (SUB * SUB);
            total += cells[i * NPHI + j];
        }
    return total;
}

static int cell_of(struct mf_v3 w)
{
    int i = (int)((w.z + 1.0f) * 0.5f * NZ);
    double phi = atan2(w.y, w.x);
    if (phi < 0)
        phi += 2.0 * M_PI;
    int j = (int)(phi / (2.0 * M_PI) * NPHI);
    i = i < 0 ? 0 : (i >= NZ ? NZ - 1 : i);
    j = j < 0 ? 0 : (j >= NPHI ? NPHI - 1 : j);
    return i * NPHI + j;
}

static void chi2_check(const char *name, const struct mf_material *m, struct mf_v3 wo)
{
    enum { N = 400000 };
    static double expected[NZ * NPHI];
    static double observed[NZ * NPHI];
    double integral = integrate_cells(m, wo, expected);
    struct mf_rng rng;
    mf_rng_seed(&rng, 42, 7);
    int ok = 0;
    double albedo = 0.0, albedo2 = 0.0;
    for (int c = 0; c < NZ * NPHI; c++)
        observed[c] = 0.0;
    for (int k = 0; k < N; k++) {
        float u1 = mf_rng_next_float(&rng), u2 = mf_rng_next_float(&rng);
        float uc = mf_rng_next_float(&rng);
        struct mf_bsdf_sample s;
        if (!mf_bsdf_sample(m, wo, u1, u2, uc, MF_TRANSPORT_IMPORTANCE, &s))
            continue;
        /* What sample() returns agrees with eval() and pdf(). */
        float pdf = mf_bsdf_pdf(m, wo, s.wi);
        struct mf_rgb f = mf_bsdf_eval(m, wo, s.wi, MF_TRANSPORT_IMPORTANCE);
        assert_false(s.delta);
        assert_true(fabsf(pdf - s.pdf) <= 1e-3f * s.pdf + 1e-6f);
        assert_true(fabsf(f.g - s.f.g) <= 1e-3f * s.f.g + 1e-6f);
        double w = (double)(s.f.g * fabsf(s.wi.z) / s.pdf);
        albedo += w;
        albedo2 += w * w;
        observed[cell_of(s.wi)] += 1.0;
        ok++;
    }
    /* Pool cells expected to hold fewer than 5 samples. */
    double chi2 = 0.0, pooled_e = 0.0, pooled_o = 0.0;
    int dof = 0;
    for (int c = 0; c < NZ * NPHI; c++) {
        double e = expected[c] * N;
        if (e < 5.0) {
            pooled_e += e;
            pooled_o += observed[c];
            continue;
        }
        chi2 += (observed[c] - e) * (observed[c] - e) / e;
        dof++;
    }
    if (pooled_e >= 5.0) {
        chi2 += (pooled_o - pooled_e) * (pooled_o - pooled_e) / pooled_e;
        dof++;
    } else {
        /* Samples where the pdf says there is (almost) nothing. */
        assert_true(pooled_o <= 5.0 + 5.0 * pooled_e);
    }
    double bound = tstat_chi2_quantile(1e-4, dof - 1);
    double mean = albedo / N, se = sqrt((albedo2 / N - mean * mean) / N);
    printf("%s: integral %.4f, sampled fraction %.4f, chi2 %.1f (dof %d, bound %.1f), "
           "albedo %.4f +- %.4f\n",
           name, integral, (double)ok / N, chi2, dof - 1, bound, mean, se);
    assert_true(integral <= 1.0 + 2e-3);
    /* The pdf's mass is the chance that sampling produces a direction. */
    assert_true(fabs(integral - (double)ok / N) < 0.01);
    assert_true(chi2 < bound);
    assert_true(mean <= 1.0 + 3.0 * se);
    /* And the lobe carries energy at all (a black lobe passes the rest). */
    assert_true(mean > 0.3);
}

static void test_bsdf_rough_conductor_sampling_matches_pdf(void **state)
{
    (void)state;
    struct mf_material iso = {.type = MF_MATERIAL_CONDUCTOR,
                              .albedo = {1.0f, 1.0f, 1.0f},
                              .eta = {0.2f, 0.9f, 1.1f},
                              .k = {3.9f, 2.4f, 2.2f},
                              .alpha_u = 0.3f,
                              .alpha_v = 0.3f};
    chi2_check("conductor iso 0.3, 0 deg", &iso, wo_at(0, 0));
    chi2_check("conductor iso 0.3, 60 deg", &iso, wo_at(60, 30));
    chi2_check("conductor iso 0.3, from below", &iso, wo_at(140, 10));
    struct mf_material aniso = iso;
    aniso.alpha_u = 0.15f;
    aniso.alpha_v = 0.5f;
    chi2_check("conductor aniso 0.15/0.5, 45 deg", &aniso, wo_at(45, 70));
    chi2_check("conductor aniso 0.15/0.5, 80 deg", &aniso, wo_at(80, 200));
}

static void test_bsdf_rough_dielectric_sampling_matches_pdf(void **state)
{
    (void)state;
    struct mf_material d = {
        .type = MF_MATERIAL_DIELECTRIC, .ior = 1.5f, .alpha_u = 0.3f, .alpha_v = 0.3f};
    chi2_check("dielectric 0.3 outside, 20 deg", &d, wo_at(20, 0));
    chi2_check("dielectric 0.3 outside, 70 deg", &d, wo_at(70, 100));
    chi2_check("dielectric 0.3 inside, 160 deg", &d, wo_at(160, 40));
    chi2_check("dielectric 0.3 inside, near TIR", &d, wo_at(130, 250));
    struct mf_material a = d;
    a.alpha_u = 0.2f;
    a.alpha_v = 0.5f;
    a.ior = 1.33f;
    chi2_check("dielectric aniso, 50 deg", &a, wo_at(50, 300));
}

static void test_bsdf_diffuse_sampling_matches_pdf(void **state)
{
    (void)state;
    struct mf_material m = {.type = MF_MATERIAL_DIFFUSE, .albedo = {0.5f, 0.8f, 0.2f}};
    chi2_check("diffuse, 30 deg", &m, wo_at(30, 0));
    chi2_check("diffuse, from below", &m, wo_at(120, 0));
}

static struct mf_material coated(float alpha, float thickness, struct mf_rgb albedo)
{
    struct mf_material m;
    mf_material_init(&m, MF_MATERIAL_COATED_DIFFUSE);
    m.albedo = albedo;
    m.ior = 1.5f;
    m.alpha_u = m.alpha_v = alpha;
    m.thickness = thickness;
    mf_bsdf_prepare(&m);
    return m;
}

static void test_bsdf_coated_sampling_matches_pdf(void **state)
{
    (void)state;
    struct mf_material c = coated(0.1f, 0.01f, mf_rgb(0.8f, 0.9f, 0.6f));
    chi2_check("coated 0.1, 0 deg", &c, wo_at(0, 0));
    chi2_check("coated 0.1, 75 deg", &c, wo_at(75, 40));
    chi2_check("coated 0.1, from below", &c, wo_at(130, 200));
    struct mf_material smooth = coated(0.0f, 0.01f, mf_rgb(0.7f, 0.7f, 0.7f));
    chi2_check("coated smooth (min alpha), 40 deg", &smooth, wo_at(40, 10));
    struct mf_material rough = coated(0.6f, 0.0f, mf_rgb(0.3f, 0.9f, 0.3f));
    chi2_check("coated 0.6, 60 deg", &rough, wo_at(60, 300));
}

/* A white base under a clear coat of zero thickness loses only what the
 * single-scattering coat lobe does: the directional albedo stays near 1
 * (the closed form's diffuse part conserves energy to its quadrature, and
 * the macro-surface Fresnel makes it gain up to ~0.2 %) and falls at
 * grazing angles, where single-scattering GGX misses the multiply
 * scattered light (0.87 at 80 degrees with alpha 0.1, 0.74 with 0.3). */
static void test_bsdf_coated_energy(void **state)
{
    (void)state;
    for (int a = 0; a < 3; a++) {
        float alpha = a == 0 ? 0.01f : (a == 1 ? 0.1f : 0.3f);
        struct mf_material c = coated(alpha, 0.0f, mf_rgb(1, 1, 1));
        for (int t = 0; t <= 80; t += 20) {
            struct mf_v3 wo = wo_at(t, 0);
            struct mf_rng rng;
            mf_rng_seed(&rng, 9, (uint64_t)t);
            double sum = 0.0, sum2 = 0.0;
            const int n = 200000;
            for (int k = 0; k < n; k++) {
                struct mf_bsdf_sample bs;
                float u1 = mf_rng_next_float(&rng), u2 = mf_rng_next_float(&rng);
                float uc = mf_rng_next_float(&rng);
                if (!mf_bsdf_sample(&c, wo, u1, u2, uc, MF_TRANSPORT_RADIANCE, &bs))
                    continue;
                double w = (double)(bs.f.g * fabsf(bs.wi.z) / bs.pdf);
                sum += w;
                sum2 += w * w;
            }
            double mean = sum / n, se = sqrt((sum2 / n - mean * mean) / n);
            printf("coated white alpha %.2f, %d deg: albedo %.4f +- %.4f\n", (double)alpha, t, mean,
                   se);
            assert_true(mean <= 1.003 + 4.0 * se);
            assert_true(mean > (t == 80 ? 0.7 : 0.97));
        }
    }
}

/* The closed form is a function of its arguments alone: the same call
 * gives the same bits, so an MCMC state maps to one contribution. */
static void test_bsdf_coated_is_deterministic(void **state)
{
    (void)state;
    struct mf_material c = coated(0.2f, 0.01f, mf_rgb(0.5f, 0.6f, 0.7f));
    struct mf_v3 wo = wo_at(35, 20);
    struct mf_bsdf_sample a, b;
    assert_true(mf_bsdf_sample(&c, wo, 0.3f, 0.7f, 0.8f, MF_TRANSPORT_RADIANCE, &a));
    assert_true(mf_bsdf_sample(&c, wo, 0.3f, 0.7f, 0.8f, MF_TRANSPORT_RADIANCE, &b));
    assert_memory_equal(&a, &b, sizeof(a));
    struct mf_rgb f1 = mf_bsdf_eval(&c, wo, a.wi, MF_TRANSPORT_RADIANCE);
    struct mf_rgb f2 = mf_bsdf_eval(&c, wo, a.wi, MF_TRANSPORT_RADIANCE);
    assert_memory_equal(&f1, &f2, sizeof(f1));
    assert_true(mf_bsdf_pdf(&c, wo, a.wi) == mf_bsdf_pdf(&c, wo, a.wi));
}

static void test_bsdf_diffuse_transmission(void **state)
{
    (void)state;
    struct mf_material m;
    mf_material_init(&m, MF_MATERIAL_DIFFUSE_TRANSMISSION);
    m.albedo = mf_rgb(0.3f, 0.5f, 0.3f);
    m.transmittance = mf_rgb(0.6f, 0.2f, 0.6f);
    chi2_check("diffuse transmission, 20 deg", &m, wo_at(20, 0));
    chi2_check("diffuse transmission, from below", &m, wo_at(150, 90));
}

/* Reflection is symmetric; the importance BSDF is the transpose of the
 * radiance BSDF, transmission included (Veach 1997, ch. 5). */
static void test_bsdf_reciprocity_and_adjoint(void **state)
{
    (void)state;
    struct mf_material mats[] = {
        {.type = MF_MATERIAL_DIFFUSE, .albedo = {0.5f, 0.5f, 0.5f}},
        {.type = MF_MATERIAL_CONDUCTOR,
         .albedo = {1.0f, 1.0f, 1.0f},
         .eta = {0.2f, 0.9f, 1.1f},
         .k = {3.9f, 2.4f, 2.2f},
         .alpha_u = 0.2f,
         .alpha_v = 0.4f},
        {.type = MF_MATERIAL_DIELECTRIC, .ior = 1.5f, .alpha_u = 0.25f, .alpha_v = 0.25f},
        coated(0.15f, 0.01f, mf_rgb(0.5f, 0.5f, 0.5f)),
        {.type = MF_MATERIAL_DIFFUSE_TRANSMISSION,
         .albedo = {0.4f, 0.4f, 0.4f},
         .transmittance = {0.5f, 0.5f, 0.5f}},
    };
    struct mf_rng rng;
    mf_rng_seed(&rng, 3, 3);
    int checked = 0;
    for (size_t mi = 0; mi < sizeof(mats) / sizeof(mats[0]); mi++)
        for (int k = 0; k < 20000; k++) {
            struct mf_v3 a =
                dir_of(2.0 * mf_rng_next_double(&rng) - 1.0, 2.0 * M_PI * mf_rng_next_double(&rng));
            struct mf_v3 b =
                dir_of(2.0 * mf_rng_next_double(&rng) - 1.0, 2.0 * M_PI * mf_rng_next_double(&rng));
            struct mf_rgb rad = mf_bsdf_eval(&mats[mi], a, b, MF_TRANSPORT_RADIANCE);
            struct mf_rgb imp = mf_bsdf_eval(&mats[mi], b, a, MF_TRANSPORT_IMPORTANCE);
            /* Near-grazing microfacet configurations are ill-conditioned (1 - F
             * there is proportional to a tiny cosine), so small values get an
             * absolute floor; a missing eta^2 would still be off by 2.25x. */
            float tol = fminf(fabsf(a.z), fabsf(b.z)) > 0.1f ? 1e-3f : 5e-2f;
            if (!(fabsf(rad.r - imp.r) <= tol * fmaxf(rad.r, imp.r) + 1e-4f))
                fail_msg("material %zu: f(a, b) %g, adjoint f*(b, a) %g", mi, (double)rad.r,
                         (double)imp.r);
            if (a.z * b.z > 0.0f) {
                struct mf_rgb back = mf_bsdf_eval(&mats[mi], b, a, MF_TRANSPORT_RADIANCE);
                assert_true(fabsf(rad.g - back.g) <= 1e-3f * fmaxf(rad.g, back.g) + 1e-7f);
            }
            checked += rad.r > 1e-2f;
        }
    assert_true(checked > 20000);
}

/* Smooth surfaces: reflect or refract with the Fresnel probabilities. */
static void test_bsdf_smooth_dielectric_fresnel(void **state)
{
    (void)state;
    struct mf_material g = {.type = MF_MATERIAL_DIELECTRIC, .ior = 1.5f};
    assert_true(mf_bsdf_is_delta(&g));
    struct mf_v3 wo = wo_at(50, 10);
    float fr = mf_fresnel_dielectric(wo.z, 1.5f);
    /* Normal incidence: ((n - 1) / (n + 1))^2. */
    assert_true(fabsf(mf_fresnel_dielectric(1.0f, 1.5f) - 0.04f) < 1e-6f);
    struct mf_rng rng;
    mf_rng_seed(&rng, 9, 9);
    int reflected = 0, n = 100000;
    double energy = 0.0;
    for (int k = 0; k < n; k++) {
        struct mf_bsdf_sample s;
        assert_true(mf_bsdf_sample(&g, wo, 0.5f, 0.5f, mf_rng_next_float(&rng),
                                   MF_TRANSPORT_IMPORTANCE, &s));
        assert_true(s.delta);
        reflected += s.wi.z > 0.0f;
        energy += (double)(s.f.r * fabsf(s.wi.z) / s.pdf);
        if (s.wi.z < 0.0f) {
            /* Snell's law. */
            float sin_o = sqrtf(1 - wo.z * wo.z), sin_i = sqrtf(1 - s.wi.z * s.wi.z);
            assert_true(fabsf(sin_o - 1.5f * sin_i) < 1e-5f);
        }
    }
    double p = (double)reflected / n, se = sqrt((double)fr * (1.0 - (double)fr) / n);
    assert_true(fabs(p - (double)fr) < 4.0 * se);
    assert_true(fabs(energy / n - 1.0) < 1e-5);
    /* Total internal reflection beyond the critical angle from inside. */
    assert_true(mf_fresnel_dielectric(-cosf(45.0f * (float)M_PI / 180.0f), 1.5f) == 1.0f);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_bsdf_diffuse_sampling_matches_pdf),
        cmocka_unit_test(test_bsdf_rough_conductor_sampling_matches_pdf),
        cmocka_unit_test(test_bsdf_rough_dielectric_sampling_matches_pdf),
        cmocka_unit_test(test_bsdf_reciprocity_and_adjoint),
        cmocka_unit_test(test_bsdf_smooth_dielectric_fresnel),
        cmocka_unit_test(test_bsdf_coated_sampling_matches_pdf),
        cmocka_unit_test(test_bsdf_coated_energy),
        cmocka_unit_test(test_bsdf_coated_is_deterministic),
        cmocka_unit_test(test_bsdf_diffuse_transmission),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
