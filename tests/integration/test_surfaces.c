/* Surfaces of real scenes, tested against closed forms and between
 * estimators: a textured furnace (an sRGB image texture drives the
 * albedo), in the pbrt-v4 and in the JSON format, a bump-mapped furnace,
 * and PT against BDPT per tile on a scene of smooth-normal meshes (glass,
 * rough metal, a coat, a checkerboard, and a mesh wound against its
 * normals). Scenes are text written by the test, with their images and
 * meshes in a temporary folder. */
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "render/scene_json.h"
#include "render/scene_pbrt.h"
#include "tstat.h"

struct text {
    char *s;
    size_t len, cap;
};

__attribute__((format(printf, 2, 3))) static void put(struct text *t, const char *fmt, ...)
{
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(NULL, 0, fmt, ap);
    va_end(ap);
    if (t->len + (size_t)n + 1 > t->cap) {
        t->cap = 2 * (t->len + (size_t)n + 1);
        t->s = realloc(t->s, t->cap);
        assert_non_null(t->s);
    }
    va_start(ap, fmt);
    vsnprintf(t->s + t->len, (size_t)n + 1, fmt, ap);
    va_end(ap);
    t->len += (size_t)n;
}

static char folder[64];

static void write_file(const char *name, const void *bytes, size_t n)
{
    char path[256];
    snprintf(path, sizeof(path), "%s/%s", folder, name);
    FILE *f = fopen(path, "wb");
    assert_non_null(f);
    assert_int_equal(fwrite(bytes, 1, n, f), n);
    fclose(f);
}

/* An uncompressed 8-bit grey-as-RGB TGA, every pixel `value`. */
static void write_tga(const char *name, int w, int h, unsigned char value)
{
    unsigned char hdr[18] = {0, 0, 2};
    hdr[12] = (unsigned char)w;
    hdr[14] = (unsigned char)h;
    hdr[16] = 24;
    size_t n = 18 + 3 * (size_t)w * (size_t)h;
    unsigned char *b = malloc(n);
    assert_non_null(b);
    memcpy(b, hdr, 18);
    memset(b + 18, value, n - 18);
    write_file(name, b, n);
    free(b);
}

/* A grey PFM height field h(x, y) = amp sin(2 pi x / w) cos(2 pi y / h). */
static void write_height_pfm(const char *name, int w, int h, float amp)
{
    char hdr[64];
    int hl = snprintf(hdr, sizeof(hdr), "Pf\n%d %d\n-1.0\n", w, h);
    size_t n = (size_t)hl + sizeof(float) * (size_t)w * (size_t)h;
    unsigned char *b = malloc(n);
    assert_non_null(b);
    memcpy(b, hdr, (size_t)hl);
    for (int y = 0; y < h; y++)
        for (int x = 0; x < w; x++) {
            float v = amp * sinf(2.0f * (float)M_PI * (float)x / (float)w) *
                      cosf(2.0f * (float)M_PI * (float)y / (float)h);
            memcpy(b + hl + sizeof(float) * (size_t)(y * w + x), &v, sizeof(v));
        }
    write_file(name, b, n);
    free(b);
}

/* An axis-aligned box as a trianglemesh (two-sided use: winding free). */
static void put_box(struct text *t, double r)
{
    put(t, "Shape \"trianglemesh\" \"point3 P\" [");
    for (int i = 0; i < 8; i++)
        put(t, " %g %g %g", i & 1 ? r : -r, i & 2 ? r : -r, i & 4 ? r : -r);
    put(t, "] \"integer indices\" [0 1 3 0 3 2  4 6 7 4 7 5  0 4 5 0 5 1  2 3 7 2 7 6"
           "  0 2 6 0 6 4  1 5 7 1 7 3]\n");
}

/* A UV sphere with smooth normals and UVs; reversed winds every triangle
 * against its normals (the importer must turn it back). */
static void put_sphere(struct text *t, double cx, double cy, double cz, double r, int reversed)
{
    enum { NT = 6, NP = 8 };
    put(t, "Shape \"trianglemesh\" \"point3 P\" [");
    for (int i = 0; i <= NT; i++)
        for (int j = 0; j <= NP; j++) {
            double th = M_PI * i / NT, ph = 2.0 * M_PI * j / NP;
            put(t, " %.6f %.6f %.6f", cx + r * sin(th) * cos(ph), cy + r * cos(th),
                cz + r * sin(th) * sin(ph));
        }
    put(t, "] \"normal N\" [");
    for (int i = 0; i <= NT; i++)
        for (int j = 0; j <= NP; j++) {
            double th = M_PI * i / NT, ph = 2.0 * M_PI * j / NP;
            put(t, " %.6f %.6f %.6f", sin(th) * cos(ph), cos(th), sin(th) * sin(ph));
        }
    put(t, "] \"point2 uv\" [");
    for (int i = 0; i <= NT; i++)
        for (int j = 0; j <= NP; j++)
            put(t, " %.4f %.4f", (double)j / NP, (double)i / NT);
    put(t, "] \"integer indices\" [");
    for (int i = 0; i < NT; i++)
        for (int j = 0; j < NP; j++) {
            int a = i * (NP + 1) + j, b = a + 1, c = a + NP + 1, d = c + 1;
            if (reversed)
                put(t, " %d %d %d %d %d %d", a, b, d, a, d, c);
            else
                put(t, " %d %d %d %d %d %d", a, d, b, a, c, d);
        }
    put(t, "]\n");
}

static void load(const char *text, struct mf_scene **scene, struct mf_bvh **bvh)
{
    char err[1024];
    if (mf_scene_pbrt_parse(scene, text, "test.pbrt", folder, err, sizeof(err)) < 0)
        fail_msg("scene: %s", err);
    assert_int_equal(mf_bvh_create(bvh, *scene, MF_BVH_MEDIUM), 0);
}

static const char *furnace_camera = "LookAt 0.1 -0.2 0.05  0.3 0.1 1  0 1 0\n"
                                    "Camera \"perspective\" \"float fov\" 70\n"
                                    "Film \"rgb\" \"integer xresolution\" 16 "
                                    "\"integer yresolution\" 16\n"
                                    "Integrator \"path\" \"integer maxdepth\" 4096\n"
                                    "WorldBegin\n";

/* Renders and checks the image mean against exact within 3.5 sigma (and
 * that sigma is under 1 % of it). */
static void expect_mean(const char *what, struct mf_scene *scene, struct mf_bvh *bvh,
                        enum mf_algo algo, double exact)
{
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.algo = algo;
    opt.spp = algo == MF_ALGO_PT ? 16 : 4;
    opt.seed = 5;
    struct tstat_tiles t;
    assert_int_equal(tstat_render(scene, bvh, &opt, 16, 16, &t), 0);
    double z = (t.image_mean - exact) / t.image_se;
    printf("%s %s: %.5f +- %.5f, exact %.5f, z %.2f\n", what, algo == MF_ALGO_PT ? "pt" : "bdpt",
           t.image_mean, t.image_se, exact, z);
    assert_true(t.image_se < 0.01 * exact);
    assert_true(fabs(z) < 3.5);
    tstat_tiles_close(&t);
}

static double srgb_to_linear(double c)
{
    return c <= 0.04045 ? c / 12.92 : pow((c + 0.055) / 1.055, 2.4);
}

/* A closed box whose walls emit 1 on both sides and reflect with an albedo
 * read from an 8-bit sRGB texture: L = 1 / (1 - rho) everywhere. */
static void test_surfaces_textured_furnace(void **state)
{
    (void)state;
    write_tga("grey.tga", 4, 4, 180);
    struct text t = {0};
    put(&t, "%s", furnace_camera);
    put(&t, "Texture \"g\" \"spectrum\" \"imagemap\" \"string filename\" \"grey.tga\"\n"
            "AttributeBegin\nAreaLightSource \"diffuse\" \"rgb L\" [1 1 1] \"bool twosided\" true\n"
            "Material \"diffuse\" \"texture reflectance\" \"g\"\n");
    put_box(&t, 1.0);
    put(&t, "AttributeEnd\n");
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    load(t.s, &scene, &bvh);
    double rho = srgb_to_linear(180.0 / 255.0);
    expect_mean("textured furnace", scene, bvh, MF_ALGO_PT, 1.0 / (1.0 - rho));
    expect_mean("textured furnace", scene, bvh, MF_ALGO_BDPT, 1.0 / (1.0 - rho));
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
    free(t.s);
}

/* A PLY box of half-side r with a UV per corner (its faces' UVs are
 * skewed, which a uniform texture does not see). */
static void write_box_ply(const char *name, double r)
{
    struct text t = {0};
    put(&t, "ply\nformat ascii 1.0\nelement vertex 8\nproperty float x\nproperty float y\n"
            "property float z\nproperty float u\nproperty float v\nelement face 12\n"
            "property list uchar int vertex_indices\nend_header\n");
    for (int i = 0; i < 8; i++)
        put(&t, "%g %g %g %g %g\n", i & 1 ? r : -r, i & 2 ? r : -r, i & 4 ? r : -r,
            (i & 1) * 0.7 + (i & 4) * 0.05, (i & 2) * 0.4);
    static const int faces[36] = {0, 1, 3, 0, 3, 2, 4, 6, 7, 4, 7, 5, 0, 4, 5, 0, 5, 1,
                                  2, 3, 7, 2, 7, 6, 0, 2, 6, 0, 6, 4, 1, 5, 7, 1, 7, 3};
    for (int f = 0; f < 12; f++)
        put(&t, "3 %d %d %d\n", faces[3 * f], faces[3 * f + 1], faces[3 * f + 2]);
    write_file(name, t.s, t.len);
    free(t.s);
}

/* The textured furnace in the JSON format: the walls' albedo is a
 * checkerboard of an sRGB image texture (scaled by 0.8) and the same value
 * as a linear number, on a PLY mesh with UVs: L = 1 / (1 - rho). */
static void test_surfaces_json_textured_furnace(void **state)
{
    (void)state;
    write_tga("grey.tga", 4, 4, 180);
    write_box_ply("box.ply", 1.0);
    double rho = 0.8 * srgb_to_linear(180.0 / 255.0);
    struct text t = {0};
    put(&t,
        "{\"camera\": {\"position\": [0.1, -0.2, 0.05], \"look_at\": [0.3, 0.1, 1], "
        "\"fov\": 70, \"resolution\": [16, 16]}, \"integrator\": {\"max_depth\": 4096},"
        "\"textures\": {\"grey\": {\"type\": \"image\", \"file\": \"grey.tga\", "
        "\"scale\": 0.8}, \"walls\": {\"type\": \"checkerboard\", \"tex1\": \"grey\", "
        "\"tex2\": %.9f, \"uscale\": 4, \"vscale\": 4}},"
        "\"materials\": {\"walls\": {\"type\": \"diffuse\", \"albedo\": \"walls\"}},"
        "\"shapes\": [{\"type\": \"mesh\", \"file\": \"box.ply\", \"material\": "
        "\"walls\", \"emission\": {\"radiance\": 1, \"two_sided\": true}}]}",
        rho);
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    char err[1024];
    if (mf_scene_json_parse(&scene, t.s, "test.json", folder, err, sizeof(err)) < 0)
        fail_msg("scene: %s", err);
    assert_non_null(scene->uvs);
    assert_int_equal(mf_bvh_create(&bvh, scene, MF_BVH_MEDIUM), 0);
    expect_mean("json textured furnace", scene, bvh, MF_ALGO_PT, 1.0 / (1.0 - rho));
    expect_mean("json textured furnace", scene, bvh, MF_ALGO_BDPT, 1.0 / (1.0 - rho));
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
    free(t.s);
}

/* The same furnace with a bumpy inner box: bump mapping tilts the shading
 * normals, so some scattered rays leave the inner box through its walls;
 * an outer box that emits and reflects alike catches them, and the closed
 * form L = 1 / (1 - rho) still holds if shading normals are handled
 * consistently (the adjoint correction for light paths included). */
static void test_surfaces_bump_furnace(void **state)
{
    (void)state;
    write_height_pfm("height.pfm", 32, 32, 0.15f);
    struct text t = {0};
    put(&t, "%s", furnace_camera);
    put(&t, "Texture \"h\" \"float\" \"imagemap\" \"string filename\" \"height.pfm\"\n"
            "AttributeBegin\nAreaLightSource \"diffuse\" \"rgb L\" [1 1 1] \"bool twosided\" true\n"
            "Material \"diffuse\" \"rgb reflectance\" [0.5 0.5 0.5] \"texture displacement\" "
            "\"h\"\n");
    put_box(&t, 1.0);
    put(&t, "Material \"diffuse\" \"rgb reflectance\" [0.5 0.5 0.5]\n");
    put_box(&t, 2.0);
    put(&t, "AttributeEnd\n");
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    load(t.s, &scene, &bvh);
    expect_mean("bump furnace", scene, bvh, MF_ALGO_PT, 2.0);
    expect_mean("bump furnace", scene, bvh, MF_ALGO_BDPT, 2.0);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
    free(t.s);
}

/* Smooth-normal meshes of glass, rough metal and diffuse (one wound
 * against its normals), a coated back wall and a checkerboard floor, lit
 * by a small quad: PT and BDPT per 8x8 tile, family-wise rate 1e-3. */
static void test_surfaces_smooth_normals_pt_matches_bdpt(void **state)
{
    (void)state;
    struct text t = {0};
    put(&t, "LookAt 0 1 3.2  0 0.9 0  0 1 0\nCamera \"perspective\" \"float fov\" 45\n"
            "Film \"rgb\" \"integer xresolution\" 32 \"integer yresolution\" 32\n"
            "Integrator \"path\" \"integer maxdepth\" 8\nWorldBegin\n"
            "Texture \"check\" \"spectrum\" \"checkerboard\" \"float uscale\" 4 "
            "\"float vscale\" 4 \"rgb tex1\" [0.8 0.8 0.8] \"rgb tex2\" [0.2 0.3 0.6]\n"
            "AttributeBegin\nAreaLightSource \"diffuse\" \"rgb L\" [12 12 12] "
            "\"bool twosided\" true\n"
            "Shape \"trianglemesh\" \"point3 P\" [-0.3 1.95 -0.3 0.3 1.95 -0.3 0.3 1.95 0.3 "
            "-0.3 1.95 0.3] \"integer indices\" [0 1 2 0 2 3]\nAttributeEnd\n"
            "Material \"diffuse\" \"texture reflectance\" \"check\"\n"
            "Shape \"trianglemesh\" \"point3 P\" [-1 0 -1 1 0 -1 1 0 1 -1 0 1] "
            "\"point2 uv\" [0 0 1 0 1 1 0 1] \"integer indices\" [0 2 1 0 3 2]\n"
            "Material \"coateddiffuse\" \"rgb reflectance\" [0.6 0.2 0.2] "
            "\"float roughness\" 0.05 \"bool remaproughness\" false\n"
            "Shape \"trianglemesh\" \"point3 P\" [-1 0 -1 1 0 -1 1 2 -1 -1 2 -1] "
            "\"integer indices\" [0 1 2 0 2 3]\n"
            "Material \"diffuse\" \"rgb reflectance\" [0.7 0.7 0.7]\n"
            "Shape \"trianglemesh\" \"point3 P\" [-1 2 -1 1 2 -1 1 2 1 -1 2 1 -1 0 1 -1 0 -1 "
            "1 0 -1 1 0 1] \"integer indices\" [0 1 2 0 2 3  5 4 3 5 3 0  6 1 2 6 2 7]\n"
            "Material \"dielectric\" \"float eta\" 1.5\n");
    put_sphere(&t, -0.45, 0.35, 0.1, 0.3, 0);
    put(&t, "Material \"conductor\" \"spectrum eta\" \"metal-Au-eta\" \"spectrum k\" "
            "\"metal-Au-k\" \"float roughness\" 0.1\n");
    put_sphere(&t, 0.45, 0.35, -0.2, 0.3, 0);
    put(&t, "Material \"diffuse\" \"rgb reflectance\" [0.3 0.8 0.3]\n");
    put_sphere(&t, 0.1, 1.2, -0.5, 0.25, 1);
    struct mf_scene *scene;
    struct mf_bvh *bvh;
    load(t.s, &scene, &bvh);
    assert_non_null(scene->normals);
    struct mf_runner_options opt;
    mf_runner_options_init(&opt);
    opt.spp = 16;
    opt.seed = 1;
    struct tstat_tiles pt, bd;
    assert_int_equal(tstat_render(scene, bvh, &opt, 24, 8, &pt), 0);
    opt.algo = MF_ALGO_BDPT;
    opt.spp = 8;
    opt.seed = 2;
    assert_int_equal(tstat_render(scene, bvh, &opt, 24, 8, &bd), 0);
    assert_true(tstat_tiles_agree("smooth normals pt vs bdpt", &pt, &bd, 1e-3));
    assert_true(pt.image_se < 0.01 * pt.image_mean && bd.image_se < 0.01 * bd.image_mean);
    tstat_tiles_close(&pt);
    tstat_tiles_close(&bd);
    mf_bvh_destroy(bvh);
    mf_scene_destroy(scene);
    free(t.s);
}

static int setup(void **state)
{
    (void)state;
    snprintf(folder, sizeof(folder), "/tmp/mf_surfacesXXXXXX");
    return mkdtemp(folder) == NULL ? -1 : 0;
}

static int teardown(void **state)
{
    (void)state;
    const char *names[] = {"grey.tga", "height.pfm", "box.ply"};
    char path[256];
    for (size_t i = 0; i < 3; i++) {
        snprintf(path, sizeof(path), "%s/%s", folder, names[i]);
        remove(path);
    }
    return rmdir(folder);
}

int main(void)
{
    const struct CMUnitTest tests[] = {
        cmocka_unit_test(test_surfaces_textured_furnace),
        cmocka_unit_test(test_surfaces_json_textured_furnace),
        cmocka_unit_test(test_surfaces_bump_furnace),
        cmocka_unit_test(test_surfaces_smooth_normals_pt_matches_bdpt),
    };
    return cmocka_run_group_tests(tests, setup, teardown);
}
