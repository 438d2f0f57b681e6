/* The specular-diffuse-specular probe (render/sds.h): a floor seen through
 * a water slab and lit through it by a small light is reported, naming
 * both materials; a floor seen through a glass sphere, lit directly and by
 * way of the sphere by a small light, is reported as lit in part; the
 * same two with a light large enough to hit by chance, and the demo
 * Cornell box, are not. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>

#include <cmocka.h>

#include "render/scene_pbrt.h"
#include "render/sds.h"
#include "tstat.h"

/* A diffuse floor at y = 0 under a water slab (y in [0.5, 1]), a quad
 * light of half-side `half` at y = 3 facing down, the camera at `eye`. */
static void slab(double half, const char *eye, char *out, size_t n)
{
    snprintf(out, n,
             "LookAt %s  0 0 0  0 0 1\n"
             "Camera \"perspective\" \"float fov\" 40\n"
             "Film \"rgb\" \"integer xresolution\" 64 \"integer yresolution\" 64\n"
             "WorldBegin\n"
             "AttributeBegin\nAreaLightSource \"diffuse\" \"rgb L\" [10 10 10]\n"
             "Shape \"trianglemesh\" \"point3 P\" [%g 3 %g  %g 3 %g  %g 3 %g  %g 3 %g]"
             " \"integer indices\" [0 1 2 0 2 3]\nAttributeEnd\n"
             "MakeNamedMaterial \"Sand\" \"string type\" \"diffuse\"\n"
             "MakeNamedMaterial \"Water\" \"string type\" \"dielectric\" \"float eta\" 1.33\n"
             "NamedMaterial \"Sand\"\n"
             "Shape \"trianglemesh\" \"point3 P\" [-4 0 -4  4 0 -4  4 0 4  -4 0 4]"
             " \"integer indices\" [0 2 1 0 3 2]\n"
             "NamedMaterial \"Water\"\n"
             "Shape \"trianglemesh\" \"point3 P\" [-4 0.5 -4 4 0.5 -4 4 0.5 4 -4 0.5 4"
             " -4 1 -4 4 1 -4 4 1 4 -4 1 4]"
             " \"integer indices\" [0 1 2 0 2 3  4 6 5 4 7 6  0 4 5 0 5 1  1 5 6 1 6 2"
             "  2 6 7 2 7 3  3 7 4 3 4 0]\n",
             eye, -half, -half, half, -half, half, half, -half, half);
}

/* A diffuse floor at y = 0 with a glass sphere (radius 0.5, centre at
 * y = 0.6) on it, a quad light of half-side `half` at y = 3 above
 * (0, -2) facing down, the camera at (0, 1.2, 3) looking at the sphere:
 * the floor seen through the sphere lies behind it and the sphere's
 * shadow in front, so the floor it shows is lit directly and by way of
 * the sphere too. */
static void ball(double half, char *out, size_t n)
{
    snprintf(out, n,
             "LookAt 0 1.2 3  0 0.5 0  0 1 0\n"
             "Camera \"perspective\" \"float fov\" 30\n"
             "Film \"rgb\" \"integer xresolution\" 64 \"integer yresolution\" 64\n"
             "WorldBegin\n"
             "AttributeBegin\nAreaLightSource \"diffuse\" \"rgb L\" [10 10 10]\n"
             "Shape \"trianglemesh\" \"point3 P\" [%g 3 %g  %g 3 %g  %g 3 %g  %g 3 %g]"
             " \"integer indices\" [0 1 2 0 2 3]\nAttributeEnd\n"
             "MakeNamedMaterial \"Floor\" \"string type\" \"diffuse\"\n"
             "MakeNamedMaterial \"Glass\" \"string type\" \"dielectric\" \"float eta\" 1.5\n"
             "NamedMaterial \"Floor\"\n"
             "Shape \"trianglemesh\" \"point3 P\" [-4 0 -4  4 0 -4  4 0 4  -4 0 4]"
             " \"integer indices\" [0 2 1 0 3 2]\n"
             "AttributeBegin\nNamedMaterial \"Glass\"\nTranslate 0 0.6 0\n"
             "Shape \"sphere\" \"float radius\" 0.5\nAttributeEnd\n",
             -half, -2 - half, half, -2 - half, half, -2 + half, -half, -2 + half);
}

static void probe(const char *text, struct mf_sds_report *r, char *msg, size_t n)
{
    struct mf_scene *s = NULL;
    char err[512];
    if (mf_scene_pbrt_parse(&s, text, "slab.pbrt", ".", err, sizeof(err)) < 0)
        fail_msg("%s", err);
    struct mf_bvh *bvh;
    assert_int_equal(mf_bvh_create(&bvh, s, MF_BVH_MEDIUM), 0);
    mf_sds_analyze(s, bvh, r);
    mf_sds_describe(s, r, "BDPT", msg, n);
    printf("%d of %d probes lit only, %d in part (shadow rays %.2f, view %.2f): %s\n", r->hits,
           r->probes, r->partial, r->partial_blocked, r->partial_view,
           msg[0] ? msg : "(nothing missing)");
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

static void test_sds_floor_under_water_is_reported(void **state)
{
    (void)state;
    char text[4096], msg[600];
    struct mf_sds_report r;
    slab(0.05, "0 2.5 0.3", text, sizeof(text));
    probe(text, &r, msg, sizeof(msg));
    assert_true(r.fraction > 0.5);
    assert_int_equal(r.partial, 0); /* no floor point sees the light directly */
    assert_non_null(strstr(msg, "\"Sand\""));
    assert_non_null(strstr(msg, "\"Water\""));
    assert_non_null(strstr(msg, "BDPT"));
}

static void test_sds_large_light_or_direct_view_is_not(void **state)
{
    (void)state;
    char text[4096], msg[600];
    struct mf_sds_report r;
    /* A 4 x 4 light 2.5 above the floor fills ~1.2 sr of its sky: a
     * diffuse bounce through the water hits it often enough. */
    slab(2.0, "0 2.5 0.3", text, sizeof(text));
    probe(text, &r, msg, sizeof(msg));
    assert_string_equal(msg, "");
    assert_int_equal(r.probes, 48 * 48);
    assert_int_equal(r.hits, 0);
    assert_int_equal(r.partial, 0);
    /* A 3 x 3 light over the glass sphere: ~0.5 sr seen from the floor. */
    ball(1.5, text, sizeof(text));
    probe(text, &r, msg, sizeof(msg));
    assert_string_equal(msg, "");
    assert_int_equal(r.hits, 0);
    assert_int_equal(r.partial, 0);
}

static void test_sds_floor_past_glass_is_reported_in_part(void **state)
{
    (void)state;
    char text[4096], msg[600];
    struct mf_sds_report r;
    ball(0.05, text, sizeof(text));
    probe(text, &r, msg, sizeof(msg));
    /* No floor point seen through the sphere is in its shadow, and the
     * finding is bounded by the sphere's image: about 31 % of the frame
     * (angular radius 9.4 degrees in a 30-degree square). */
    assert_int_equal(r.hits, 0);
    assert_true(r.partial_fraction > 0.02 && r.partial_fraction < 0.31);
    assert_true(r.partial_view > 0.0 && r.partial_view < 1.0);
    assert_non_null(strstr(msg, "\"Floor\" through \"Glass\""));
    assert_non_null(strstr(msg, "in part"));
    assert_non_null(strstr(msg, "caustic light through or off \"Glass\" onto \"Floor\""));
    assert_non_null(strstr(msg, "BDPT"));
    assert_non_null(strstr(msg, "--caustics on"));
}

static void test_sds_cornell_box_is_not(void **state)
{
    (void)state;
    struct mf_scene *s;
    struct mf_bvh *bvh;
    tstat_load_demo(&s, &bvh, 32);
    struct mf_sds_report r;
    mf_sds_analyze(s, bvh, &r);
    assert_int_equal(r.hits, 0);
    assert_int_equal(r.partial, 0);
    char msg[600];
    mf_sds_describe(s, &r, "BDPT", msg, sizeof(msg));
    assert_string_equal(msg, "");
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_sds_floor_under_water_is_reported),
        cmocka_unit_test(test_sds_large_light_or_direct_view_is_not),
        cmocka_unit_test(test_sds_floor_past_glass_is_reported_in_part),
        cmocka_unit_test(test_sds_cornell_box_is_not),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
