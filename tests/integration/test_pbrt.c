/* The pbrt-v4 importer: clear errors for what is outside the subset, and
 * the published third-party scenes rendered against their authors'
 * references (skipped, with a message, when ../shared/scenes is absent). */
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
#include "image/exr.h"
#include "render/envmap.h"
#include "render/scene_pbrt.h"
#include "tstat.h"

static void expect_error(const char *text, const char *needle1, const char *needle2)
{
    struct mf_scene *s = NULL;
    char err[1024] = "";
    int rc = mf_scene_pbrt_parse(&s, text, "bad.pbrt", ".", err, sizeof(err));
    printf("  -> %s\n", err);
    assert_int_equal(rc, MF_ESCENE);
    assert_null(s);
    assert_non_null(strstr(err, needle1));
    if (needle2)
        assert_non_null(strstr(err, needle2));
}

#define QUAD_LIGHT                                                                                 \
    "AttributeBegin\n AreaLightSource \"diffuse\" \"rgb L\" [1 1 1]\n"                             \
    " Shape \"trianglemesh\" \"point3 P\" [0 0 0 1 0 0 1 1 0] \"integer indices\" [0 1 2]\n"       \
    "AttributeEnd\n"

static void test_pbrt_errors_name_directive_and_line(void **state)
{
    (void)state;
    expect_error("Camera \"perspective\"\nWorldBegin\nCoordinateSystem \"x\"\n",
                 "bad.pbrt:3:", "CoordinateSystem");
    expect_error("WorldBegin\nShape \"disk\" \"float radius\" 1 \"float innerradius\" 2\n",
                 "bad.pbrt:2:", "disk");
    expect_error("WorldBegin\nShape \"sphere\" \"texture alpha\" \"a\"\n",
                 "bad.pbrt:2:", "alpha cut-outs");
    expect_error("WorldBegin\nMaterial \"coatedconductor\"\n", "bad.pbrt:2:", "coatedconductor");
    expect_error("WorldBegin\nMaterial \"conductor\" \"spectrum eta\" [300 0.2 800 0.3]\n",
                 "bad.pbrt:2:", "spectrum eta");
    expect_error("WorldBegin\nMakeNamedMedium \"fog\" \"string type\" \"homogeneous\"\n",
                 "bad.pbrt:2:", "MakeNamedMedium is not supported yet");
    expect_error("WorldBegin\nShape \"curve\" \"point3 P\" [0 0 0 1 0 0 1 1 0 0 1 0]\n",
                 "bad.pbrt:2:", "not supported yet");
    expect_error("WorldBegin\nMakeNamedMaterial \"h\" \"string type\" \"hair\"\n",
                 "bad.pbrt:2:", "\"hair\" is not supported yet");
    expect_error("WorldBegin\nMaterial \"interface\"\n", "bad.pbrt:2:", "not supported yet");
    expect_error("WorldBegin\nTexture \"t\" \"spectrum\" \"imagemap\" \"string filename\" "
                 "\"missing.png\"\n",
                 "bad.pbrt:2:", "missing.png");
    expect_error("WorldBegin\nTexture \"t\" \"spectrum\" \"marble\"\n",
                 "bad.pbrt:2:", "\"marble\" is not supported yet");
    expect_error("WorldBegin\nMaterial \"diffuse\" \"texture reflectance\" \"none\"\n",
                 "bad.pbrt:2:", "none");
    expect_error("WorldBegin\nNamedMaterial \"nope\"\n", "bad.pbrt:2:", "nope");
    expect_error("WorldBegin\nAttributeBegin\n" QUAD_LIGHT, "AttributeBegin without", NULL);
    expect_error("WorldBegin\nLightSource \"spot\"\n", "bad.pbrt:2:", "spot");
    expect_error("Camera \"perspective\" \"float lensradius\" 0.1\nWorldBegin\n",
                 "bad.pbrt:1:", "lensradius");
    expect_error("WorldBegin\nShape \"sphere\" \"float radius\" 1 \"float zmax\" 0.5\n",
                 "bad.pbrt:2:", "partial");
    expect_error("WorldBegin\nShape \"trianglemesh\" \"point3 P\" [0 0 0 1 0 0 1 1 0] "
                 "\"integer indices\" [0 1 7]\n",
                 "bad.pbrt:2:", "out of range");
    expect_error("WorldBegin\n\"stray\"\n", "bad.pbrt:2:", "directive");
    /* Found by fuzzing: a value beyond int's range is refused, not converted. */
    expect_error("Film \"rgb\" \"integer yresolution\" [ 3e49 ]\nWorldBegin\n",
                 "bad.pbrt:1:", "resolution");
    expect_error("Integrator \"path\" \"integer maxdepth\" 1e50\nWorldBegin\n",
                 "bad.pbrt:1:", "maxdepth");
}

/* A disk light's triangles cover pi r^2 to the stated 1e-4; an annulus
 * covers pi (r^2 - ri^2); a shape with alpha 0 is left out. */
static void test_pbrt_disk_and_alpha(void **state)
{
    (void)state;
    const char *text = "WorldBegin\nAttributeBegin\nAreaLightSource \"diffuse\" \"rgb L\" [1 1 1]\n"
                       "Translate 0 0 2\nShape \"disk\" \"float radius\" 0.5\nAttributeEnd\n"
                       "Shape \"disk\" \"float radius\" 2 \"float innerradius\" 1\n"
                       "Shape \"sphere\" \"float alpha\" 0\n";
    struct mf_scene *s = NULL;
    char err[512];
    assert_int_equal(mf_scene_pbrt_parse(&s, text, "disk.pbrt", ".", err, sizeof(err)), 0);
    double light_area = 0.0, other = 0.0;
    for (size_t i = 0; i < s->light_count; i++)
        light_area += (double)s->lights[i].area;
    for (size_t i = 0; i < s->triangle_count; i++) {
        if (s->tri_light[i] >= 0)
            continue;
        struct mf_v3 a, b, c;
        mf_scene_triangle(s, i, &a, &b, &c);
        other += 0.5 * (double)mf_v3_length(mf_v3_cross(mf_v3_sub(b, a), mf_v3_sub(c, a)));
        assert_true(fabsf(a.z) < 1e-6f);
    }
    printf("disk area %.6f (pi r^2 %.6f), annulus %.6f (%.6f)\n", light_area, M_PI * 0.25, other,
           M_PI * 3.0);
    assert_true(fabs(light_area / (M_PI * 0.25) - 1.0) < 3e-5);
    assert_true(fabs(other / (M_PI * 3.0) - 1.0) < 3e-5);
    assert_int_equal(s->sphere_count, 0);
    assert_non_null(s->uvs);
    mf_scene_destroy(s);
}

/* A named material followed by many unnamed ones: the names array is
 * shorter than the materials, and destroying the scene must not read past
 * it (found by fuzzing; ASan sees it). */
static void test_pbrt_names_then_more_materials(void **state)
{
    (void)state;
    char text[4096];
    int n = snprintf(text, sizeof(text),
                     "WorldBegin\nMakeNamedMaterial \"a\" \"string type\" "
                     "\"diffuse\"\n");
    for (int i = 0; i < 40; i++)
        n += snprintf(text + n, sizeof(text) - (size_t)n, "Material \"diffuse\"\n");
    snprintf(text + n, sizeof(text) - (size_t)n, "Shape \"sphere\"\n");
    struct mf_scene *s = NULL;
    char err[512];
    assert_int_equal(mf_scene_pbrt_parse(&s, text, "names.pbrt", ".", err, sizeof(err)), 0);
    assert_string_equal(mf_scene_material_name(s, 1), "a");
    assert_null(mf_scene_material_name(s, 30));
    mf_scene_destroy(s);
}

static void test_pbrt_subset_loads(void **state)
{
    (void)state;
    const char *text =
        "LookAt 0 0 -5  0 0 0  0 1 0\n"
        "Camera \"perspective\" \"float fov\" [ 30 ]\n"
        "Film \"rgb\" \"integer xresolution\" [ 40 ] \"integer yresolution\" [ 80 ]\n"
        "Integrator \"path\" \"integer maxdepth\" [ 7 ]\n"
        "WorldBegin\n"
        "MakeNamedMaterial \"m\" \"string type\" \"conductor\" \"rgb eta\" [0.2 0.9 1.1]\n"
        "  \"rgb k\" [3.9 2.4 2.1] \"float roughness\" 0.04\n"
        "Material \"dielectric\" \"float eta\" 1.33 \"float uroughness\" 0.1 \"float vroughness\" "
        "0.2 \"bool remaproughness\" false\n"
        "AttributeBegin\n  Translate 0 1 0\n  Scale 2 2 2\n  Shape \"sphere\" \"float radius\" "
        "0.5\nAttributeEnd\n"
        "NamedMaterial \"m\"\n" QUAD_LIGHT
        "LightSource \"point\" \"rgb I\" [ 5 5 5 ] \"point3 from\" [ 0 4 0 ]\n";
    struct mf_scene *s;
    char err[1024];
    int rc = mf_scene_pbrt_parse(&s, text, "ok.pbrt", ".", err, sizeof(err));
    if (rc < 0)
        fail_msg("%s", err);
    assert_int_equal(s->camera.width, 40);
    assert_int_equal(s->camera.height, 80);
    assert_int_equal(s->integrator.max_depth, 7);
    assert_int_equal(s->sphere_count, 1);
    assert_true(fabsf(s->spheres[0].radius - 1.0f) < 1e-6f);
    assert_true(fabsf(s->spheres[0].center.y - 1.0f) < 1e-6f);
    assert_int_equal(s->triangle_count, 1);
    assert_int_equal(s->light_count, 2);
    /* remaproughness defaults to true: alpha = sqrt(0.04). */
    assert_true(fabsf(s->materials[1].alpha_u - 0.2f) < 1e-6f);
    assert_true(fabsf(s->materials[2].alpha_v - 0.2f) < 1e-6f);
    assert_true(fabsf(s->materials[2].ior - 1.33f) < 1e-6f);
    /* fov 30 spans the shorter axis (x here): the vertical fov is wider. */
    assert_true(s->camera.tan_half_x < s->camera.tan_half_y);
    assert_true(fabsf(s->camera.tan_half_x - tanf(15.0f * (float)M_PI / 180.0f)) < 1e-5f);
    /* LookAt from -z towards the origin with +y up: forward is +z and, in
     * pbrt's left-handed camera space, image right is cross(up, forward),
     * +x. */
    assert_true(s->camera.frame.n.z > 0.99f);
    assert_true(s->camera.frame.s.x > 0.99f);
    assert_true(s->camera.frame.t.y > 0.99f);
    mf_scene_destroy(s);
}

static struct mf_scene *parse_ok(const char *text)
{
    struct mf_scene *s;
    char err[1024];
    if (mf_scene_pbrt_parse(&s, text, "ok.pbrt", MF_SHARED_SCENES_DIR, err, sizeof(err)) < 0)
        fail_msg("%s", err);
    return s;
}

static int close_to(struct mf_rgb c, float r, float g, float b)
{
    return fabsf(c.r - r) <= 1e-5f * fabsf(r) && fabsf(c.g - g) <= 1e-5f * fabsf(g) &&
           fabsf(c.b - b) <= 1e-5f * fabsf(b);
}

/* pbrt-v4's light parameters: distant from/to under the CTM, scale,
 * illuminance (distant: E on a facing surface; infinite: E on an
 * upward-facing one, pi L), power (point: I P / 4 pi; area: L P / (pi A)
 * for each shape, each triangle of a mesh being one) and the refusals. */
static void test_pbrt_lights(void **state)
{
    (void)state;
    struct mf_scene *s =
        parse_ok("WorldBegin\n"
                 "AttributeBegin\n Rotate 90 1 0 0\n"
                 " LightSource \"distant\" \"rgb L\" [2 2 2] \"float scale\" 1.5 \"point3 "
                 "from\" [0 1 0]"
                 " \"point3 to\" [0 0 0]\n"
                 " LightSource \"infinite\" \"rgb L\" [0.3 0.2 0.1] \"float scale\" 2\n"
                 "AttributeEnd\n"
                 "LightSource \"distant\" \"float illuminance\" 4\n"
                 "LightSource \"infinite\" \"float illuminance\" 6.2831853\n"
                 "LightSource \"point\" \"rgb I\" [1 2 1] \"float power\" 37.699112\n"
                 "AttributeBegin\n AreaLightSource \"diffuse\" \"rgb L\" [1 1 1] \"float "
                 "power\" 3.1415927\n"
                 " Shape \"trianglemesh\" \"point3 P\" [0 0 0 1 0 0 1 1 0 0 1 0] \"integer "
                 "indices\" "
                 "[0 1 2 0 2 3]\n"
                 " Shape \"sphere\" \"float radius\" 0.5\n"
                 "AttributeEnd\n");
    assert_int_equal(s->light_count, 8);
    const struct mf_light *l = s->lights;
    assert_int_equal(l[0].type, MF_LIGHT_DISTANT);
    /* from - to = +y, turned 90 degrees about x: +z. */
    assert_true(l[0].direction.z > 0.9999f);
    assert_true(close_to(l[0].radiance, 3, 3, 3));
    assert_int_equal(l[1].type, MF_LIGHT_INFINITE);
    assert_true(close_to(l[1].radiance, 0.6f, 0.4f, 0.2f));
    assert_null(l[1].map);
    /* Light-space +z (up) is world -y after the rotation. */
    assert_true(l[1].frame.n.y < -0.9999f);
    /* Default from (0 0 0) to (0 0 1): light arrives from -z. */
    assert_true(l[2].direction.z < -0.9999f && close_to(l[2].radiance, 4, 4, 4));
    assert_true(close_to(l[3].radiance, 2, 2, 2));
    assert_int_equal(l[4].type, MF_LIGHT_POINT);
    assert_true(close_to(l[4].radiance, 3, 6, 3));
    /* Each triangle of area 1/2 emits pi: L = 2; the sphere (area pi)
     * emits pi too: L = 1 / pi. */
    assert_true(l[5].type == MF_LIGHT_TRIANGLE && close_to(l[5].radiance, 2, 2, 2));
    assert_true(l[6].type == MF_LIGHT_TRIANGLE && close_to(l[6].radiance, 2, 2, 2));
    float ip = (float)(1.0 / M_PI);
    assert_true(l[7].type == MF_LIGHT_SPHERE && close_to(l[7].radiance, ip, ip, ip));
    assert_int_equal(s->env_count, 2);
    mf_scene_destroy(s);

    expect_error("WorldBegin\nLightSource \"infinite\" \"float power\" 3\n",
                 "bad.pbrt:2:", "illuminance");
    expect_error("WorldBegin\nLightSource \"distant\" \"float power\" 3\n", "bad.pbrt:2:", "power");
    expect_error("WorldBegin\nLightSource \"infinite\" \"rgb L\" [1 1 1] \"string filename\" "
                 "\"a.pfm\"\n",
                 "bad.pbrt:2:", "not both");
    expect_error(
        "WorldBegin\nLightSource \"infinite\" \"point3 portal\" [0 0 0 1 0 0 1 1 0 0 1 0]\n",
        "bad.pbrt:2:", "portal");
    expect_error("WorldBegin\nScale 1 2 1\nLightSource \"infinite\"\n", "bad.pbrt:3:", "rotation");
    expect_error("WorldBegin\nLightSource \"infinite\" \"string filename\" \"none.pfm\"\n",
                 "bad.pbrt:2:", "none.pfm");
}

/* The environment images of the shared scenes: material-testball's 64 x 32
 * constant substitute is taken as a constant L (with a warning), the
 * classroom's 512 x 512 sky is an image light, and both files go with the
 * scene. */
static void test_pbrt_shared_environment_images(void **state)
{
    (void)state;
    if (access(MF_SHARED_SCENES_DIR "/classroom/textures/Skydome.pfm", R_OK) != 0) {
        printf("skipped: %s is absent\n", MF_SHARED_SCENES_DIR);
        return;
    }
    struct mf_scene *s = parse_ok(
        "WorldBegin\n"
        "LightSource \"infinite\" \"string filename\" \"material-testball/textures/envmap.pfm\"\n"
        "LightSource \"infinite\" \"string filename\" \"classroom/textures/Skydome.pfm\"\n"
        "Shape \"sphere\"\n");
    assert_int_equal(s->env_count, 2);
    assert_null(s->lights[0].map);
    assert_true(close_to(s->lights[0].radiance, 1, 1, 1));
    assert_non_null(s->lights[1].map);
    assert_int_equal(s->lights[1].map->size, 512);
    assert_int_equal(s->file_count, 2);
    mf_scene_destroy(s);
}

/* Renders a shared scene with BDPT at a fraction of its resolution and
 * compares tile means with the reference render box-filtered to the same
 * size. */
/* Tiles whose centre lies above rows * height are compared (1: all). */
static void compare_with_reference(const char *dir, int shrink, int spp, int batches,
                                   double tol_tile, double tol_mean, double rows,
                                   float conductor_albedo)
{
    char path[1024], ref_path[1024], err[1024];
    snprintf(path, sizeof(path), "%s/%s/scene-v4.pbrt", MF_SHARED_SCENES_DIR, dir);
    snprintf(ref_path, sizeof(ref_path), "%s/%s/TungstenRender.exr", MF_SHARED_SCENES_DIR, dir);
    if (access(path, R_OK) != 0 || access(ref_path, R_OK) != 0) {
        printf("skipped: %s is not present (the shared third-party scenes are optional)\n", path);
        skip();
    }
    struct mf_scene *s;
    if (mf_scene_pbrt_load(&s, path, err, sizeof(err)) < 0)
        fail_msg("%s", err);
    for (size_t i = 0; i < s->material_count; i++)
        if (s->materials[i].type == MF_MATERIAL_CONDUCTOR)
            s->materials[i].albedo = mf_rgb(conductor_albedo, conductor_albedo, conductor_albedo);
    int rw, rh;
    float *ref;
    assert_int_equal(mf_exr_read(ref_path, "", &rw, &rh, &ref, err, sizeof(err)), 0);
    assert_int_equal(rw, s->camera.width);
    assert_int_equal(rh, s->camera.height);
    int w = rw / shrink, h = rh / shrink;
    assert_int_equal(mf_camera_set_resolution(&s->camera, w, h), 0);
    struct mf_bvh *bvh;
    assert_int_equal(mf_bvh_create(&bvh, s, MF_BVH_MEDIUM), 0);
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.algo = MF_ALGO_BDPT;
    opt.spp = spp;
    opt.seed = 5;
    const int tile = 8;
    struct tstat_tiles ours;
    assert_int_equal(tstat_render(s, bvh, &opt, batches, tile, &ours), 0);
    /* The reference's tiles of (tile * shrink)^2 pixels. */
    double worst = 0.0, ref_mean = 0.0, ours_sel = 0.0, ref_sel = 0.0;
    int worst_i = 0, counted = 0;
    double *rt = calloc((size_t)ours.count, sizeof(double));
    for (int y = 0; y < h * shrink; y++)
        for (int x = 0; x < w * shrink; x++) {
            const float *p = ref + 3 * ((size_t)y * rw + x);
            double l = 0.2126 * (double)p[0] + 0.7152 * (double)p[1] + 0.0722 * (double)p[2];
            rt[(y / shrink / tile) * ours.tiles_x + x / shrink / tile] +=
                l / ((double)tile * tile * shrink * shrink);
            ref_mean += l / ((double)w * h * shrink * shrink);
        }
    for (int t = 0; t < ours.count; t++) {
        if (((t / ours.tiles_x) + 0.5) * tile > rows * h)
            continue;
        /* Relative to the tile (with a floor at 5 % of the image mean, so
         * near-black tiles compare in absolute terms), after allowing four
         * of our standard errors; the reference's own noise is small. */
        double excess = fmax(fabs(ours.mean[t] - rt[t]) - 4.0 * ours.se[t], 0.0);
        double d = excess / fmax(rt[t], 0.05 * ref_mean);
        counted++;
        ours_sel += ours.mean[t];
        ref_sel += rt[t];
        if (d > worst) {
            worst = d;
            worst_i = t;
        }
    }
    double dm = fabs(ours_sel - ref_sel) / ref_sel;
    printf("%s: compared mean %.5f vs reference %.5f (%.2f %%; whole image %.5f vs %.5f); worst "
           "of %d tiles %.2f %% beyond 4 se at %d (%.4f vs %.4f, se %.2g)\n",
           dir, ours_sel / counted, ref_sel / counted, 100.0 * dm, ours.image_mean, ref_mean,
           counted, 100.0 * worst, worst_i, ours.mean[worst_i], rt[worst_i], ours.se[worst_i]);
    assert_true(dm < tol_mean);
    assert_true(worst < tol_tile);
    assert_true(fabs(ours.image_mean - ref_mean) < tol_mean * ref_mean);
    free(rt);
    free(ref);
    tstat_tiles_close(&ours);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

static void test_pbrt_cornell_box_matches_reference(void **state)
{
    (void)state;
    compare_with_reference("cornell-box", 8, 16, 8, 0.03, 0.01, 1.0, 1.0f);
}

/* Two things in the reference are not in the published pbrt-v4 file. Its
 * plates reflect uniformly 0.30 times the Fresnel reflectance of their eta
 * and k (measured: 2.125 vs 7.165 in red where the big light is mirrored),
 * an albedo the original scene gives its conductors; the test restores it.
 * And between the highlights the reference plates are black where GGX
 * tails are not (0.01 vs 0.03 in direct light alone), which points to a
 * lighter-tailed distribution in the original; pbrt-v4 has only GGX, and
 * the wall, lit partly by light the plates' tails reflect, comes out up to
 * 12 % brighter near the image's side edges. So this comparison is looser
 * than the Cornell box's: the whole image's mean within 1.5 % and the
 * tiles of the top fifth (the wall and the lights seen directly) within
 * 10 % beyond four standard errors. */
static void test_pbrt_veach_mis_matches_reference(void **state)
{
    (void)state;
    compare_with_reference("veach-mis", 8, 32, 8, 0.10, 0.015, 0.2, 0.3f);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_pbrt_errors_name_directive_and_line),
        cmocka_unit_test(test_pbrt_subset_loads),
        cmocka_unit_test(test_pbrt_disk_and_alpha),
        cmocka_unit_test(test_pbrt_names_then_more_materials),
        cmocka_unit_test(test_pbrt_lights),
        cmocka_unit_test(test_pbrt_shared_environment_images),
        cmocka_unit_test(test_pbrt_cornell_box_matches_reference),
        cmocka_unit_test(test_pbrt_veach_mis_matches_reference),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
