/* The scene as the renderer sees it: flat arrays of triangles and spheres,
 * materials, lights and the camera. Everything is in world space; loaders
 * (scene_json.c, later importers) apply transforms before adding shapes.
 *
 * A scene is built single-threaded, then frozen by mf_scene_finalize();
 * after that it is read-only and may be shared by any number of threads. */
#ifndef MF_RENDER_SCENE_H
#define MF_RENDER_SCENE_H

#include <stddef.h>
#include <stdint.h>

#include "base/v3.h"
#include "render/camera.h"

enum mf_material_type {
    MF_MATERIAL_DIFFUSE,
    MF_MATERIAL_CONDUCTOR,
    MF_MATERIAL_DIELECTRIC,
    MF_MATERIAL_COATED_DIFFUSE,       /* a rough dielectric coat over a diffuse base */
    MF_MATERIAL_DIFFUSE_TRANSMISSION, /* Lambertian reflection and transmission */
};

/* Roughness below this GGX alpha is treated as a perfect (delta) surface. */
#define MF_MATERIAL_SMOOTH_ALPHA 1e-3f

/* The slots of a material that a texture can drive (struct mf_material's
 * tex[] is indexed by these). */
enum mf_material_slot {
    MF_SLOT_ALBEDO,        /* albedo */
    MF_SLOT_TRANSMITTANCE, /* transmittance */
    MF_SLOT_ALPHA_U,       /* alpha_u (a roughness; remapped when remap_roughness) */
    MF_SLOT_ALPHA_V,       /* alpha_v */
    MF_SLOT_BUMP,          /* a displacement along the normal, in scene units */
    MF_SLOT_COUNT,
};

struct mf_material {
    enum mf_material_type type;
    struct mf_rgb albedo;        /* diffuse, coated: reflectance; conductor: a factor on Fresnel */
    struct mf_rgb transmittance; /* diffuse transmission */
    struct mf_rgb eta, k;        /* conductor: complex index of refraction */
    float ior;                   /* dielectric, coat: interior over exterior index */
    float alpha_u, alpha_v;      /* GGX roughness along the tangent / bitangent */
    float thickness;             /* coat: optical depth of its (non-scattering) layer */
    /* Coat constants derived by mf_bsdf_prepare(): the diffuse internal
     * reflectance of the coat seen from below and the layer's diffuse
     * one-way transmittance. */
    float coat_fdr_int, coat_t_diffuse;
    /* Texture index per slot, or -1 where the constant above holds. A
     * textured roughness is remapped (pbrt-v4's RoughnessToAlpha) when
     * remap_roughness is set. */
    int32_t tex[MF_SLOT_COUNT];
    int remap_roughness;
    int textured; /* some tex[] is >= 0 */
};

struct mf_emission {
    struct mf_rgb radiance; /* all zero: not an emitter */
    int two_sided;          /* 0: emits only on the side the normal faces */
};

/* Lights at infinity: MF_LIGHT_INFINITE (an environment, radiance arriving
 * from every direction, constant or from an image) and MF_LIGHT_DISTANT
 * (parallel light from one direction, delta like a point light). */
enum mf_light_type {
    MF_LIGHT_TRIANGLE,
    MF_LIGHT_SPHERE,
    MF_LIGHT_POINT,
    MF_LIGHT_INFINITE,
    MF_LIGHT_DISTANT
};

struct mf_envmap;

struct mf_light {
    enum mf_light_type type;
    uint32_t prim; /* triangle or sphere index */
    /* Area lights: emitted radiance; point: intensity; infinite: radiance
     * (a factor on the image's, with one); distant: the irradiance it gives
     * a surface facing it. */
    struct mf_rgb radiance;
    int two_sided;
    struct mf_v3 position;  /* point lights */
    float area;             /* area lights */
    struct mf_v3 normal;    /* triangle lights: the unit geometric normal */
    struct mf_v3 direction; /* distant: unit, from the scene towards the light */
    struct mf_frame frame;  /* infinite: the light's axes in world space (+z up) */
    struct mf_envmap *map;  /* infinite: the image, or NULL; owned by the scene */
};

/* At most this many environment lights (their radiance adds up). */
#define MF_SCENE_MAX_ENV 4

struct mf_sphere {
    struct mf_v3 center;
    float radius;
    uint32_t material;
    int32_t light; /* index into lights, or -1 */
};

/* Image pixels for textures: linear float, row 0 at the top. */
struct mf_image {
    int width, height, channels; /* channels: 1, 3 or 4 */
    float *pixels;
};

enum mf_texture_type {
    MF_TEXTURE_CONSTANT, /* value */
    MF_TEXTURE_IMAGE,    /* image, looked up bilinearly at the mapped (u, v) */
    MF_TEXTURE_CHECKER,  /* a where floor(s) + floor(t) is even, else b (textures) */
    MF_TEXTURE_SCALE,    /* a times b (textures) */
    MF_TEXTURE_MIX,      /* (1 - amount) a + amount b; amount is texture c */
};

enum mf_texture_wrap { MF_WRAP_REPEAT, MF_WRAP_CLAMP, MF_WRAP_BLACK };

struct mf_texture {
    enum mf_texture_type type;
    struct mf_rgb value;
    float su, sv, du, dv; /* (s, t) = (su u + du, sv v + dv) */
    int32_t image;
    enum mf_texture_wrap wrap;
    float scale; /* image: a factor on the looked-up value */
    int invert;  /* image: 1 - value (after scale), clamped at 0 */
    int32_t a, b, c;
};

/* Per-triangle flags: which vertex attributes the triangle's mesh brought. */
#define MF_TRI_NORMALS 1u
#define MF_TRI_UV 2u

struct mf_integrator_settings {
    int max_depth; /* most scattering vertices on a path; 0 = emitters seen directly */
    int rr_depth;  /* Russian roulette starts after this many vertices */
};

struct mf_scene {
    struct mf_camera camera;
    struct mf_integrator_settings integrator;

    struct mf_v3 *positions;
    size_t vertex_count, vertex_cap;
    uint32_t *indices; /* three per triangle */
    uint32_t *tri_material;
    int32_t *tri_light; /* index into lights, or -1 */
    size_t triangle_count;
    size_t index_cap, tri_material_cap, tri_light_cap; /* in triangles */
    size_t degenerate_dropped; /* zero-area triangles left out while loading */
    /* Vertex attributes parallel to positions, allocated (and kept the same
     * length) once some mesh brings them; tri_flags says which a triangle
     * has. A triangle without UVs gets pbrt's (0,0), (1,0), (1,1). */
    struct mf_v3 *normals;
    float *uvs; /* two per vertex */
    uint8_t *tri_flags;
    size_t normal_cap, uv_cap, tri_flags_cap;

    struct mf_sphere *spheres;
    size_t sphere_count, sphere_cap;

    struct mf_material *materials;
    size_t material_count, material_cap;
    char **material_names; /* parallel to materials (NULL entries: unnamed), or NULL */
    size_t material_name_cap;

    struct mf_texture *textures;
    size_t texture_count, texture_cap;
    struct mf_image *images; /* owned: pixels are freed with the scene */
    size_t image_count, image_cap;

    struct mf_light *lights;
    size_t light_count, light_cap;
    float *light_cdf; /* light_count + 1 entries, by emitted power */
    float total_power;

    struct mf_v3 bounds_min, bounds_max;
    /* A sphere around all geometry: lights at infinity shoot their light
     * paths from a disk of this radius (set by mf_scene_finalize). */
    struct mf_v3 sphere_center;
    float sphere_radius;
    int env_light[MF_SCENE_MAX_ENV]; /* indices of the MF_LIGHT_INFINITE lights */
    int env_count;

    /* Every file the loaders read besides the scene file itself (meshes),
     * as they were opened: what a client uploads with the scene. */
    char **files;
    size_t file_count, file_cap;
};

/* 1 when some light has area, so that a camera path can end on one (the
 * BDPT strategies with s = 0); 0 with point lights only. */
int mf_scene_has_area_light(const struct mf_scene *scene);

/* 1 when a camera path can end on some light: an area light, or an
 * environment that paths escaping the scene collect. 0 when every light is
 * a point or distant light; then the BDPT strategies with s = 0 are zero. */
int mf_scene_has_hittable_light(const struct mf_scene *scene);

/* Allocates an empty scene with a default camera (256x256, fov 45) and
 * integrator (max depth 64, roulette after 5). */
int mf_scene_create(struct mf_scene **out);
void mf_scene_destroy(struct mf_scene *scene);

/* Records a file the scene depends on (duplicates are kept once). */
int mf_scene_add_file(struct mf_scene *scene, const char *path);

/* Returns the new material's index, or a negative code. */
int mf_scene_add_material(struct mf_scene *scene, const struct mf_material *m);

/* Names material m (as its scene file does) for messages; copied. */
int mf_scene_name_material(struct mf_scene *scene, size_t m, const char *name);
/* The name given, or NULL. */
const char *mf_scene_material_name(const struct mf_scene *scene, size_t m);

/* Copies the triangles in. Zero-area triangles are skipped and counted in
 * degenerate_dropped. emission may be NULL. Returns 0 or a negative code. */
int mf_scene_add_triangles(struct mf_scene *scene, const struct mf_v3 *positions,
                           size_t vertex_count, const uint32_t *indices, size_t triangle_count,
                           uint32_t material, const struct mf_emission *emission);

/* A triangle mesh with optional per-vertex shading normals (unit, or zero
 * where a vertex has none) and UVs (two floats a vertex); borrowed. */
struct mf_scene_mesh {
    const struct mf_v3 *positions, *normals;
    const float *uvs;
    size_t vertex_count;
    const uint32_t *indices;
    size_t triangle_count;
};
int mf_scene_add_mesh(struct mf_scene *scene, const struct mf_scene_mesh *mesh, uint32_t material,
                      const struct mf_emission *emission);

/* Returns the new texture's index, or a negative code. */
int mf_scene_add_texture(struct mf_scene *scene, const struct mf_texture *t);
/* Takes ownership of image->pixels (also on failure). Returns the index. */
int mf_scene_add_image(struct mf_scene *scene, struct mf_image *image);

/* A material with every slot untextured and the given type. */
void mf_material_init(struct mf_material *m, enum mf_material_type type);

int mf_scene_add_sphere(struct mf_scene *scene, struct mf_v3 center, float radius,
                        uint32_t material, const struct mf_emission *emission);

int mf_scene_add_point_light(struct mf_scene *scene, struct mf_v3 position,
                             struct mf_rgb intensity);

/* An environment light: radiance L(w) = radiance * map(w) arriving from
 * world direction w, where map is looked up in the light's space (frame:
 * its orthonormal axes in world space) and is 1 everywhere when map is NULL.
 * Takes ownership of map (an initialized mf_envmap from malloc), also on
 * failure. Fails with MF_EINVAL past MF_SCENE_MAX_ENV environments. */
int mf_scene_add_infinite_light(struct mf_scene *scene, struct mf_rgb radiance,
                                const struct mf_frame *frame, struct mf_envmap *map);

/* A distant light: parallel light arriving from unit direction
 * towards_light, giving irradiance `radiance` to a surface facing it. */
int mf_scene_add_distant_light(struct mf_scene *scene, struct mf_v3 towards_light,
                               struct mf_rgb radiance);

/* Builds the light distribution and bounds. Call once, after the last add.
 * Fails with MF_ESCENE (and a message in err) for a scene with nothing in it. */
int mf_scene_finalize(struct mf_scene *scene, char *err, size_t err_size);

/* The three corners of triangle i. */
static inline void mf_scene_triangle(const struct mf_scene *s, size_t i, struct mf_v3 *a,
                                     struct mf_v3 *b, struct mf_v3 *c)
{
    const uint32_t *t = s->indices + 3 * i;
    *a = s->positions[t[0]];
    *b = s->positions[t[1]];
    *c = s->positions[t[2]];
}

#endif
