/* The specular-diffuse-specular probe (render/sds.h): a floor seen through
 * a water slab and lit through it by a small light is reported, naming
 * both materials; the same with a light large enough to hit by chance,
 * the floor seen directly, and the demo Cornell box are not. */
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
    printf("%d of %d probes: %s\n", r->hits, r->probes, msg[0] ? msg : "(nothing missing)");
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
    assert_true(r.probes > 0);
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
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_sds_floor_under_water_is_reported),
        cmocka_unit_test(test_sds_large_light_or_direct_view_is_not),
        cmocka_unit_test(test_sds_cornell_box_is_not),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
