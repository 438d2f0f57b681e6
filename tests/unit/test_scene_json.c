/* The JSON scene loader: good scenes load with what they say, bad ones get
 * one clear message that names the file, the place and what was expected,
 * and never crash. */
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
#include "render/scene_json.h"
#include "tstat.h"

#define CAMERA                                                                                     \
    "\"camera\": {\"position\": [0, 0, -3], \"look_at\": [0, 0, 0], \"fov\": 40, "                 \
    "\"resolution\": [8, 8]}"
#define WHITE "\"materials\": {\"white\": {\"type\": \"diffuse\", \"albedo\": 0.5}}"
#define QUAD                                                                                       \
    "{\"type\": \"quad\", \"material\": \"white\", \"vertices\": "                                 \
    "[[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]}"

/* Parses text expecting failure; checks the message holds every needle. */
static void expect_error(const char *text, const char *needle1, const char *needle2)
{
    struct mf_scene *scene = NULL;
    char err[1024] = "";
    int rc = mf_scene_json_parse(&scene, text, "bad.json", ".", err, sizeof(err));
    printf("  -> %s\n", err);
    assert_int_equal(rc, MF_ESCENE);
    assert_null(scene);
    assert_non_null(strstr(err, "bad.json"));
    assert_non_null(strstr(err, needle1));
    if (needle2)
        assert_non_null(strstr(err, needle2));
}

static struct mf_scene *expect_ok(const char *text)
{
    struct mf_scene *scene = NULL;
    char err[1024] = "";
    int rc = mf_scene_json_parse(&scene, text, "good.json", MF_SOURCE_DIR, err, sizeof(err));
    if (rc != 0)
        fail_msg("%s", err);
    return scene;
}

static void test_scene_json_truncated_names_line_and_column(void **state)
{
    (void)state;
    expect_error("{\n  " CAMERA ",\n  \"shapes\": [\n", "bad.json:4:", NULL);
}

static void test_scene_json_unknown_material_type(void **state)
{
    (void)state;
    expect_error("{" CAMERA ", \"materials\": {\"m\": {\"type\": \"plastic\"}}, \"shapes\": []}",
                 "materials.m.type", "plastic");
}

static void test_scene_json_unknown_material_reference(void **state)
{
    (void)state;
    expect_error("{" CAMERA ", " WHITE ", \"shapes\": [{\"type\": \"quad\", \"material\": "
                 "\"gold\", \"vertices\": [[0,0,0],[1,0,0],[1,1,0],[0,1,0]]}]}",
                 "shapes[0].material", "gold");
}

static void test_scene_json_missing_mesh_file(void **state)
{
    (void)state;
    expect_error("{" CAMERA ", " WHITE ", \"shapes\": [{\"type\": \"mesh\", \"material\": "
                 "\"white\", \"file\": \"no-such-mesh.obj\"}]}",
                 "shapes[0].file", "no-such-mesh.obj");
}

static void test_scene_json_nan_in_transform(void **state)
{
    (void)state;
    /* JSON has no NaN: the literal is a syntax error at its position. */
    expect_error("{" CAMERA ", " WHITE ",\n\"shapes\": [" QUAD
                 "],\n\"transform\": {\"scale\": NaN}}",
                 "bad.json:3:", NULL);
    /* A transform that overflows to infinity is caught where it is applied. */
    expect_error("{" CAMERA ", " WHITE ", \"shapes\": [{\"type\": \"quad\", \"material\": "
                 "\"white\", \"vertices\": [[1e30,0,0],[1,0,0],[1,1,0],[0,1,0]], "
                 "\"transform\": {\"scale\": 1e30}}]}",
                 "shapes[0]", "non-finite");
    expect_error("{" CAMERA ", " WHITE ", \"shapes\": [" QUAD "], \"transform\": "
                 "{\"matrix\": [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,1,1]}}",
                 "transform.matrix", "affine");
    /* One number for grey is held to single precision as a triple is. */
    expect_error("{" CAMERA ", \"materials\": {\"white\": {\"type\": \"diffuse\", "
                 "\"albedo\": 1e300}}, \"shapes\": [" QUAD "]}",
                 "albedo", "single precision");
}

static void test_scene_json_missing_required_key(void **state)
{
    (void)state;
    expect_error("{\"camera\": {\"position\": [0,0,-3], \"look_at\": [0,0,0], \"fov\": 40}, "
                 "\"shapes\": []}",
                 "camera.resolution", "missing");
    expect_error("{" CAMERA ", " WHITE ", \"shapes\": [{\"type\": \"sphere\", \"material\": "
                 "\"white\", \"center\": [0, 0, 0]}]}",
                 "shapes[0].radius", "missing");
    expect_error("{" CAMERA ", " WHITE ", \"shapes\": [{\"type\": \"box\", \"material\": "
                 "\"white\", \"min\": [0, 0, 0], \"max\": [1, \"x\", 1]}]}",
                 "shapes[0].max[1]", "number");
}

static void test_scene_json_empty_scene(void **state)
{
    (void)state;
    expect_error("{" CAMERA ", \"shapes\": []}", "no geometry", NULL);
}

static void test_scene_json_zero_area_triangles_are_dropped(void **state)
{
    (void)state;
    struct mf_scene *s = expect_ok(
        "{" CAMERA ", " WHITE ", \"shapes\": [" QUAD ", {\"type\": \"triangles\", "
        "\"material\": \"white\", \"positions\": [[0,0,0],[1,1,1],[2,2,2],[0,0,1]], "
        "\"indices\": [[0,1,2],[0,0,3],[0,1,3]]}], "
        "\"lights\": [{\"type\": \"point\", \"position\": [0, 0, -2], \"intensity\": 5}]}");
    assert_int_equal(s->triangle_count, 3);
    assert_int_equal(s->degenerate_dropped, 2);
    /* And the image of what is left is finite. */
    struct mf_bvh *bvh;
    assert_int_equal(mf_bvh_create(&bvh, s, MF_BVH_MEDIUM), 0);
    struct mf_film film;
    assert_int_equal(mf_film_init(&film, 8, 8), 0);
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.algo = MF_ALGO_BDPT;
    opt.spp = 4;
    struct mf_runner_result res;
    assert_int_equal(mf_runner_render(s, bvh, &opt, &film, &res), 0);
    double mean = mf_film_mean_luminance(&film, 0.25);
    assert_true(isfinite(mean) && mean > 0.0);
    assert_int_equal(res.nonfinite, 0);
    mf_film_close(&film);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(s);
}

static void test_scene_json_unknown_key_is_only_a_warning(void **state)
{
    (void)state;
    struct mf_scene *s =
        expect_ok("{" CAMERA ", " WHITE ", \"shapes\": [" QUAD "], \"colour_grading\": 1}");
    assert_int_equal(s->triangle_count, 2);
    mf_scene_destroy(s);
}

static void test_scene_json_shapes_materials_lights(void **state)
{
    (void)state;
    struct mf_scene *s = expect_ok(
        "{" CAMERA ", \"integrator\": {\"max_depth\": 7, \"rr_depth\": 2},"
        " \"materials\": {\"white\": {\"type\": \"diffuse\", \"albedo\": [0.1, 0.2, 0.3]},"
        "  \"gold\": {\"type\": \"conductor\", \"eta\": [0.2, 0.4, 1.4], \"k\": [3.6, 2.4, 1.8],"
        "   \"roughness\": [0.1, 0.3]},"
        "  \"glass\": {\"type\": \"dielectric\", \"ior\": 1.5}},"
        " \"shapes\": [" QUAD ","
        "  {\"type\": \"box\", \"min\": [0, 0, 0], \"max\": [1, 2, 3], \"material\": \"gold\","
        "   \"transform\": [{\"rotate\": {\"axis\": [0, 1, 0], \"angle\": 30}},"
        "                  {\"translate\": [1, 0, 0]}]},"
        "  {\"type\": \"sphere\", \"center\": [0, 0, 0], \"radius\": 0.05, \"emission\": [1, 2, 3],"
        "   \"transform\": [{\"scale\": 2}, {\"translate\": [0, 1, 0]}]},"
        "  {\"type\": \"sphere\", \"center\": [1, 1, 1], \"radius\": 0.5, \"material\": \"glass\"},"
        "  {\"type\": \"mesh\", \"file\": \"tests/scenes/tetrahedron.obj\", \"material\": "
        "\"white\","
        "   \"emission\": {\"radiance\": 2, \"two_sided\": true}}],"
        " \"lights\": [{\"type\": \"point\", \"position\": [0, 3, 0], \"intensity\": [1, 1, 1]}]}");
    assert_int_equal(s->integrator.max_depth, 7);
    assert_int_equal(s->integrator.rr_depth, 2);
    assert_int_equal(s->triangle_count, 2 + 12 + 4);
    assert_int_equal(s->sphere_count, 2);
    /* The emissive sphere was scaled then moved. */
    assert_true(fabsf(s->spheres[0].radius - 0.1f) < 1e-6f);
    assert_true(fabsf(s->spheres[0].center.y - 1.0f) < 1e-6f);
    /* 1 sphere light + 4 mesh triangles + 1 point light. */
    assert_int_equal(s->light_count, 6);
    assert_true(s->lights[1].two_sided);
    assert_true(fabsf(s->materials[1].alpha_v - 0.3f) < 1e-6f);
    /* Materials keep their names (the scene analysis quotes them). */
    assert_string_equal(mf_scene_material_name(s, 0), "white");
    assert_string_equal(mf_scene_material_name(s, 1), "gold");
    assert_string_equal(mf_scene_material_name(s, 2), "glass");
    assert_true(fabsf(s->light_cdf[s->light_count] - 1.0f) < 1e-6f);
    mf_scene_destroy(s);
}

static void test_scene_json_sphere_rejects_nonuniform_scale(void **state)
{
    (void)state;
    expect_error(
        "{" CAMERA ", " WHITE ", \"shapes\": [{\"type\": \"sphere\", \"material\": "
        "\"white\", \"center\": [0,0,0], \"radius\": 1, \"transform\": {\"scale\": [1, 2, 1]}}]}",
        "shapes[0]", "uniform");
}

/* Environment and distant lights: the world transform turns both, an
 * environment's own transform sets its axes (+z up), a distant light's
 * direction is where its light travels. */
static void test_scene_json_lights_at_infinity(void **state)
{
    (void)state;
    struct mf_scene *s =
        expect_ok("{" CAMERA ", " WHITE ", \"shapes\": [" QUAD "],"
                  " \"lights\": [{\"type\": \"environment\", \"radiance\": [0.5, 1, 2],"
                  "   \"transform\": {\"rotate\": {\"axis\": [1, 0, 0], \"angle\": -90}}},"
                  "  {\"type\": \"distant\", \"direction\": [0, 0, 2], \"irradiance\": 3}],"
                  " \"transform\": {\"rotate\": {\"axis\": [0, 1, 0], \"angle\": 90}}}");
    assert_int_equal(s->light_count, 2);
    assert_int_equal(s->env_count, 1);
    const struct mf_light *env = &s->lights[0], *sun = &s->lights[1];
    assert_int_equal(env->type, MF_LIGHT_INFINITE);
    /* -90 degrees about x takes +z to +y; the world turn keeps +y. */
    assert_true(env->frame.n.y > 0.9999f);
    assert_true(fabsf(env->radiance.b - 2.0f) < 1e-6f);
    assert_int_equal(sun->type, MF_LIGHT_DISTANT);
    /* Light travelling along +z, turned to +x: the light lies towards -x. */
    assert_true(sun->direction.x < -0.9999f);
    assert_true(fabsf(sun->radiance.g - 3.0f) < 1e-6f);
    mf_scene_destroy(s);
    expect_error("{" CAMERA ", " WHITE ", \"shapes\": [" QUAD "], \"lights\": [{\"type\": "
                 "\"environment\", \"transform\": {\"scale\": [1, 2, 1]}}]}",
                 "lights[0].transform", "rotations");
    expect_error("{" CAMERA ", " WHITE ", \"shapes\": [" QUAD "], \"lights\": [{\"type\": "
                 "\"distant\", \"direction\": [0, 0, 0]}]}",
                 "lights[0].direction", "non-zero");
    expect_error("{" CAMERA ", " WHITE ", \"shapes\": [" QUAD "], \"lights\": [{\"type\": "
                 "\"environment\", \"file\": \"no-such-sky.pfm\"}]}",
                 "lights[0].file", "no-such-sky.pfm");
}

static void test_scene_json_missing_texture_file(void **state)
{
    (void)state;
    expect_error("{" CAMERA ", \"textures\": {\"wood\": {\"type\": \"image\", \"file\": "
                 "\"no-such-texture.png\"}}, \"materials\": {\"m\": {\"type\": \"diffuse\", "
                 "\"albedo\": \"wood\"}}, \"shapes\": []}",
                 "textures.wood.file", "no-such-texture.png");
}

static void test_scene_json_bad_texture_references(void **state)
{
    (void)state;
    expect_error("{" CAMERA ", \"materials\": {\"m\": {\"type\": \"diffuse\", \"albedo\": "
                 "\"oak\"}}, \"shapes\": []}",
                 "materials.m.albedo", "unknown texture \"oak\"");
    expect_error("{" CAMERA ", \"textures\": {\"a\": {\"type\": \"checkerboard\", \"tex1\": "
                 "\"b\"}, \"b\": {\"type\": \"checkerboard\", \"tex2\": \"a\"}}, "
                 "\"shapes\": []}",
                 "textures.b.tex2", "made of itself");
    expect_error("{" CAMERA ", \"textures\": {\"a\": {\"type\": \"noise\"}}, \"shapes\": []}",
                 "textures.a.type", "checkerboard");
    expect_error("{" CAMERA ", \"textures\": {\"a\": {\"type\": \"image\", \"file\": "
                 "\"x.png\", \"encoding\": \"log\"}}, \"shapes\": []}",
                 "textures.a.encoding", "sRGB");
    expect_error("{" CAMERA ", " WHITE ", \"shapes\": [{\"type\": \"triangles\", \"material\": "
                 "\"white\", \"positions\": [[0,0,0],[1,0,0],[0,1,0]], \"indices\": [[0,1,2]], "
                 "\"uvs\": [[0,0],[1,0]]}]}",
                 "shapes[0].uvs", "one [u, v] a position");
}

/* A chain of textures, each a checkerboard of the next, is refused past
 * its depth limit (rather than recursing as deep as the file goes). */
static void test_scene_json_texture_chain_is_bounded(void **state)
{
    (void)state;
    char *text = malloc(1 << 16);
    assert_non_null(text);
    int n = snprintf(text, 1 << 16, "{" CAMERA ", \"textures\": {");
    for (int i = 0; i < 100; i++)
        n += snprintf(text + n, (size_t)((1 << 16) - n),
                      "\"t%d\": {\"type\": \"checkerboard\", \"tex1\": \"t%d\"}, ", i, i + 1);
    snprintf(text + n, (size_t)((1 << 16) - n),
             "\"t100\": {\"type\": \"constant\", \"value\": 1}}, \"shapes\": []}");
    expect_error(text, "textures nest deeper than 64", NULL);
    free(text);
}

/* Textures drive the slots pbrt-v4's do (albedo, roughness, bump), a
 * triangle list brings its normals (moved by the inverse transpose and
 * unit) and UVs, its triangles are wound to face their normals, and a
 * quad has UVs. */
static void test_scene_json_textures_normals_uvs(void **state)
{
    (void)state;
    struct mf_scene *s = expect_ok(
        "{" CAMERA ", \"textures\": {"
        "  \"check\": {\"type\": \"checkerboard\", \"tex1\": [0.8, 0.2, 0.2], \"tex2\": 0.1, "
        "            \"uscale\": 4, \"vscale\": 2},"
        "  \"rough\": {\"type\": \"constant\", \"value\": 0.3}},"
        " \"materials\": {"
        "  \"floor\": {\"type\": \"diffuse\", \"albedo\": \"check\", \"bump\": \"rough\"},"
        "  \"metal\": {\"type\": \"conductor\", \"roughness\": [\"rough\", 0.2]}},"
        " \"shapes\": ["
        "  {\"type\": \"quad\", \"material\": \"floor\", \"vertices\": "
        "   [[-1, -1, 0], [1, -1, 0], [1, 1, 0], [-1, 1, 0]]},"
        "  {\"type\": \"triangles\", \"material\": \"metal\", \"transform\": "
        "   {\"scale\": [2, 1, 1]},"
        "   \"positions\": [[0, 0, 1], [1, 0, 1], [0, 1, 1]], \"indices\": [[0, 1, 2]],"
        "   \"normals\": [[1, 0, -1], [1, 0, -1], [1, 0, -1]],"
        "   \"uvs\": [[0, 0], [1, 0], [0, 1]]}]}");
    assert_int_equal(s->material_count, 2);
    const struct mf_material *floor = &s->materials[0], *metal = &s->materials[1];
    assert_true(floor->textured && metal->textured);
    assert_true(floor->tex[MF_SLOT_ALBEDO] >= 0 && floor->tex[MF_SLOT_BUMP] >= 0);
    assert_int_equal(floor->tex[MF_SLOT_ALPHA_U], -1);
    const struct mf_texture *check = &s->textures[floor->tex[MF_SLOT_ALBEDO]];
    assert_int_equal(check->type, MF_TEXTURE_CHECKER);
    assert_true(check->su == 4.0f && check->sv == 2.0f);
    assert_true(metal->tex[MF_SLOT_ALPHA_U] >= 0);
    assert_int_equal(metal->tex[MF_SLOT_ALPHA_V], -1);
    assert_true(metal->alpha_v == 0.2f);
    assert_int_equal(metal->remap_roughness, 0);
    assert_int_equal(s->triangle_count, 3);
    assert_non_null(s->uvs);
    assert_non_null(s->normals);
    /* The quad's first corner has (u, v) = (0, 0), its third (1, 1). */
    assert_true(s->uvs[0] == 0.0f && s->uvs[1] == 0.0f && s->uvs[4] == 1.0f && s->uvs[5] == 1.0f);
    /* Normal (1, 0, -1) under scale (2, 1, 1): (1/2, 0, -1), made unit. */
    struct mf_v3 n = s->normals[4];
    float len = sqrtf(1.25f);
    assert_true(fabsf(n.x - 0.5f / len) < 1e-5f && fabsf(n.z + 1.0f / len) < 1e-5f);
    /* Wound as given the triangle faces +z, its normals -z: turned. */
    const uint32_t *t = s->indices + 3 * 2;
    struct mf_v3 a = s->positions[t[0]], b = s->positions[t[1]], c = s->positions[t[2]];
    struct mf_v3 ng = mf_v3_cross(mf_v3_sub(b, a), mf_v3_sub(c, a));
    assert_true(ng.z < 0.0f);
    mf_scene_destroy(s);
}

static void test_scene_json_demo_scene_loads(void **state)
{
    (void)state;
    struct mf_scene *s;
    char err[1024];
    assert_int_equal(
        mf_scene_json_load(&s, MF_SOURCE_DIR "/scenes/cornell-box.json", err, sizeof(err)), 0);
    assert_int_equal(s->light_count, 2);
    assert_int_equal(s->camera.width, 256);
    mf_scene_destroy(s);
    assert_int_equal(mf_scene_json_load(&s, "no/such/scene.json", err, sizeof(err)), MF_ESCENE);
    assert_non_null(strstr(err, "no/such/scene.json"));
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_scene_json_truncated_names_line_and_column),
        cmocka_unit_test(test_scene_json_unknown_material_type),
        cmocka_unit_test(test_scene_json_unknown_material_reference),
        cmocka_unit_test(test_scene_json_missing_mesh_file),
        cmocka_unit_test(test_scene_json_nan_in_transform),
        cmocka_unit_test(test_scene_json_missing_required_key),
        cmocka_unit_test(test_scene_json_empty_scene),
        cmocka_unit_test(test_scene_json_zero_area_triangles_are_dropped),
        cmocka_unit_test(test_scene_json_unknown_key_is_only_a_warning),
        cmocka_unit_test(test_scene_json_shapes_materials_lights),
        cmocka_unit_test(test_scene_json_sphere_rejects_nonuniform_scale),
        cmocka_unit_test(test_scene_json_lights_at_infinity),
        cmocka_unit_test(test_scene_json_missing_texture_file),
        cmocka_unit_test(test_scene_json_bad_texture_references),
        cmocka_unit_test(test_scene_json_texture_chain_is_bounded),
        cmocka_unit_test(test_scene_json_textures_normals_uvs),
        cmocka_unit_test(test_scene_json_demo_scene_loads),
    };
    return cmocka_run_group_tests(tests, NULL, NULL);
}
