#include "render/scene.h"

#include <float.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/error.h"
#include "render/bsdf.h"
#include "render/envmap.h"

int mf_scene_create(struct mf_scene **out)
{
    struct mf_scene *s = calloc(1, sizeof(*s));
    if (s == NULL)
        return MF_ENOMEM;
    mf_camera_init(&s->camera, mf_v3(0, 0, 0), mf_v3(0, 0, -1), mf_v3(0, 1, 0), 45.0f, 256, 256);
    s->integrator.max_depth = 64;
    s->integrator.rr_depth = 5;
    *out = s;
    return 0;
}

void mf_scene_destroy(struct mf_scene *s)
{
    if (s == NULL)
        return;
    free(s->positions);
    free(s->indices);
    free(s->tri_material);
    free(s->tri_light);
    free(s->normals);
    free(s->uvs);
    free(s->tri_flags);
    free(s->textures);
    for (size_t i = 0; i < s->image_count; i++)
        free(s->images[i].pixels);
    free(s->images);
    free(s->spheres);
    /* The names array is as long as the materials were when one was last
     * named (material_name_cap), not as material_count. */
    for (size_t i = 0; s->material_names && i < s->material_name_cap; i++)
        free(s->material_names[i]);
    free(s->material_names);
    free(s->materials);
    for (size_t i = 0; i < s->light_count; i++)
        if (s->lights[i].map) {
            mf_envmap_close(s->lights[i].map);
            free(s->lights[i].map);
        }
    free(s->lights);
    free(s->light_cdf);
    for (size_t i = 0; i < s->file_count; i++)
        free(s->files[i]);
    free(s->files);
    free(s);
}

int mf_scene_add_file(struct mf_scene *s, const char *path)
{
    for (size_t i = 0; i < s->file_count; i++)
        if (strcmp(s->files[i], path) == 0)
            return 0;
    if (mf_array_reserve((void **)&s->files, &s->file_cap, s->file_count + 1, sizeof(char *)) < 0)
        return MF_ENOMEM;
    char *copy = strdup(path);
    if (copy == NULL)
        return MF_ENOMEM;
    s->files[s->file_count++] = copy;
    return 0;
}

int mf_scene_add_material(struct mf_scene *s, const struct mf_material *m)
{
    int rc = mf_array_reserve((void **)&s->materials, &s->material_cap, s->material_count + 1,
                              sizeof(*m));
    if (rc < 0)
        return rc;
    s->materials[s->material_count] = *m;
    mf_bsdf_prepare(&s->materials[s->material_count]);
    return (int)s->material_count++;
}

int mf_scene_name_material(struct mf_scene *s, size_t m, const char *name)
{
    if (m >= s->material_count)
        return MF_EINVAL;
    size_t before = s->material_name_cap;
    if (mf_array_reserve((void **)&s->material_names, &s->material_name_cap, s->material_count,
                         sizeof(char *)) < 0)
        return MF_ENOMEM;
    for (size_t i = before; i < s->material_name_cap; i++)
        s->material_names[i] = NULL;
    char *copy = strdup(name);
    if (copy == NULL)
        return MF_ENOMEM;
    free(s->material_names[m]);
    s->material_names[m] = copy;
    return 0;
}

const char *mf_scene_material_name(const struct mf_scene *s, size_t m)
{
    return s->material_names && m < s->material_name_cap ? s->material_names[m] : NULL;
}

static int add_light(struct mf_scene *s, const struct mf_light *l)
{
    int rc = mf_array_reserve((void **)&s->lights, &s->light_cap, s->light_count + 1, sizeof(*l));
    if (rc < 0)
        return rc;
    s->lights[s->light_count] = *l;
    return (int)s->light_count++;
}

static int is_emitter(const struct mf_emission *e)
{
    return e != NULL && !mf_rgb_is_black(e->radiance);
}

static float triangle_area(struct mf_v3 a, struct mf_v3 b, struct mf_v3 c)
{
    return 0.5f * mf_v3_length(mf_v3_cross(mf_v3_sub(b, a), mf_v3_sub(c, a)));
}

/* Grows an attribute array to the vertex capacity, zero-filling new
 * entries, so that it stays parallel to positions. */
static int grow_attribute(void **array, size_t *cap, size_t want, size_t elem)
{
    size_t before = *cap;
    int rc = mf_array_reserve(array, cap, want, elem);
    if (rc < 0)
        return rc;
    if (*cap > before)
        memset((char *)*array + before * elem, 0, (*cap - before) * elem);
    return 0;
}

/* Keeps every allocated attribute array at least as long as positions. */
static int grow_attributes(struct mf_scene *s, size_t need, const struct mf_scene_mesh *m)
{
    int rc;
    if ((m->normals != NULL || s->normals != NULL) &&
        (rc = grow_attribute((void **)&s->normals, &s->normal_cap, need, sizeof(*s->normals))) < 0)
        return rc;
    if ((m->uvs != NULL || s->uvs != NULL) &&
        (rc = grow_attribute((void **)&s->uvs, &s->uv_cap, need, 2 * sizeof(float))) < 0)
        return rc;
    return 0;
}

/* The unit normal is the one mf_light_sample_point used to compute per
 * sample, from the same corners in the same order, so the same bits. */
static int add_triangle_light(struct mf_scene *s, const struct mf_emission *emission, float area,
                              const struct mf_v3 *p, const uint32_t *t)
{
    struct mf_v3 a = p[t[0]], b = p[t[1]], c = p[t[2]];
    struct mf_light l = {.type = MF_LIGHT_TRIANGLE,
                         .prim = (uint32_t)s->triangle_count,
                         .radiance = emission->radiance,
                         .two_sided = emission->two_sided,
                         .area = area,
                         .normal = mf_v3_normalize(mf_v3_cross(mf_v3_sub(b, a), mf_v3_sub(c, a)))};
    return add_light(s, &l);
}

int mf_scene_add_mesh(struct mf_scene *s, const struct mf_scene_mesh *m, uint32_t material,
                      const struct mf_emission *emission)
{
    size_t v0 = s->vertex_count, nt = s->triangle_count;
    int rc;
    /* Validate first, so that bad input leaves the scene as it was. */
    for (size_t i = 0; i < 3 * m->triangle_count; i++)
        if (m->indices[i] >= m->vertex_count)
            return MF_EINVAL;
    size_t need = nt + m->triangle_count;
    if ((rc = mf_array_reserve((void **)&s->positions, &s->vertex_cap, v0 + m->vertex_count,
                               sizeof(*s->positions))) < 0 ||
        (rc = grow_attributes(s, s->vertex_cap, m)) < 0 ||
        (rc = mf_array_reserve((void **)&s->indices, &s->index_cap, need, 3 * sizeof(uint32_t))) <
            0 ||
        (rc = mf_array_reserve((void **)&s->tri_material, &s->tri_material_cap, need,
                               sizeof(uint32_t))) < 0 ||
        (rc = mf_array_reserve((void **)&s->tri_light, &s->tri_light_cap, need, sizeof(int32_t))) <
            0 ||
        (rc = mf_array_reserve((void **)&s->tri_flags, &s->tri_flags_cap, need, 1)) < 0)
        return rc;
    memcpy(s->positions + v0, m->positions, m->vertex_count * sizeof(*m->positions));
    if (s->normals != NULL && m->normals != NULL)
        memcpy(s->normals + v0, m->normals, m->vertex_count * sizeof(*m->normals));
    else if (s->normals != NULL)
        memset(s->normals + v0, 0, m->vertex_count * sizeof(*s->normals));
    if (s->uvs != NULL && m->uvs != NULL)
        memcpy(s->uvs + 2 * v0, m->uvs, m->vertex_count * 2 * sizeof(float));
    s->vertex_count += m->vertex_count;
    uint8_t flags = (uint8_t)((m->normals ? MF_TRI_NORMALS : 0u) | (m->uvs ? MF_TRI_UV : 0u));
    for (size_t i = 0; i < m->triangle_count; i++) {
        const uint32_t *t = m->indices + 3 * i;
        float area = triangle_area(m->positions[t[0]], m->positions[t[1]], m->positions[t[2]]);
        if (!(area > 0.0f) || !isfinite(area)) {
            s->degenerate_dropped++;
            continue;
        }
        uint32_t *dst = s->indices + 3 * s->triangle_count;
        for (int k = 0; k < 3; k++)
            dst[k] = (uint32_t)v0 + t[k];
        s->tri_material[s->triangle_count] = material;
        s->tri_light[s->triangle_count] = -1;
        s->tri_flags[s->triangle_count] = flags;
        if (is_emitter(emission)) {
            if ((rc = add_triangle_light(s, emission, area, m->positions, t)) < 0)
                return rc;
            s->tri_light[s->triangle_count] = rc;
        }
        s->triangle_count++;
    }
    return 0;
}

int mf_scene_add_triangles(struct mf_scene *s, const struct mf_v3 *positions, size_t vertex_count,
                           const uint32_t *indices, size_t triangle_count, uint32_t material,
                           const struct mf_emission *emission)
{
    struct mf_scene_mesh m = {.positions = positions,
                              .vertex_count = vertex_count,
                              .indices = indices,
                              .triangle_count = triangle_count};
    return mf_scene_add_mesh(s, &m, material, emission);
}

int mf_scene_add_texture(struct mf_scene *s, const struct mf_texture *t)
{
    int rc =
        mf_array_reserve((void **)&s->textures, &s->texture_cap, s->texture_count + 1, sizeof(*t));
    if (rc < 0)
        return rc;
    s->textures[s->texture_count] = *t;
    return (int)s->texture_count++;
}

int mf_scene_add_image(struct mf_scene *s, struct mf_image *image)
{
    int rc =
        mf_array_reserve((void **)&s->images, &s->image_cap, s->image_count + 1, sizeof(*image));
    if (rc < 0) {
        free(image->pixels);
        image->pixels = NULL;
        return rc;
    }
    s->images[s->image_count] = *image;
    image->pixels = NULL;
    return (int)s->image_count++;
}

void mf_material_init(struct mf_material *m, enum mf_material_type type)
{
    memset(m, 0, sizeof(*m));
    m->type = type;
    for (int i = 0; i < MF_SLOT_COUNT; i++)
        m->tex[i] = -1;
    m->remap_roughness = 1;
}

int mf_scene_add_sphere(struct mf_scene *s, struct mf_v3 center, float radius, uint32_t material,
                        const struct mf_emission *emission)
{
    if (!(radius > 0.0f) || !isfinite(radius) || !mf_v3_is_finite(center))
        return MF_EINVAL;
    int rc = mf_array_reserve((void **)&s->spheres, &s->sphere_cap, s->sphere_count + 1,
                              sizeof(*s->spheres));
    if (rc < 0)
        return rc;
    struct mf_sphere *sp = &s->spheres[s->sphere_count];
    sp->center = center;
    sp->radius = radius;
    sp->material = material;
    sp->light = -1;
    if (is_emitter(emission)) {
        struct mf_light l = {.type = MF_LIGHT_SPHERE,
                             .prim = (uint32_t)s->sphere_count,
                             .radiance = emission->radiance,
                             .two_sided = 0,
                             .area = 4.0f * MF_PI * radius * radius};
        if ((rc = add_light(s, &l)) < 0)
            return rc;
        sp->light = rc;
    }
    s->sphere_count++;
    return 0;
}

int mf_scene_add_point_light(struct mf_scene *s, struct mf_v3 position, struct mf_rgb intensity)
{
    struct mf_light l = {.type = MF_LIGHT_POINT, .radiance = intensity, .position = position};
    int rc = add_light(s, &l);
    return rc < 0 ? rc : 0;
}

int mf_scene_add_infinite_light(struct mf_scene *s, struct mf_rgb radiance,
                                const struct mf_frame *frame, struct mf_envmap *map)
{
    int rc = MF_EINVAL;
    if (s->env_count < MF_SCENE_MAX_ENV) {
        struct mf_light l = {
            .type = MF_LIGHT_INFINITE, .radiance = radiance, .frame = *frame, .map = map};
        rc = add_light(s, &l);
    }
    if (rc < 0) {
        if (map)
            mf_envmap_close(map);
        free(map);
        return rc;
    }
    s->env_light[s->env_count++] = rc;
    return 0;
}

int mf_scene_add_distant_light(struct mf_scene *s, struct mf_v3 towards_light,
                               struct mf_rgb radiance)
{
    if (!(mf_v3_length(towards_light) > 0.0f) || !mf_v3_is_finite(towards_light))
        return MF_EINVAL;
    struct mf_light l = {.type = MF_LIGHT_DISTANT,
                         .radiance = radiance,
                         .direction = mf_v3_normalize(towards_light)};
    int rc = add_light(s, &l);
    return rc < 0 ? rc : 0;
}

/* Emitted power up to a constant factor pi, in luminance. A light at
 * infinity sends its power into the scene through the disk of the bounding
 * sphere that faces each direction (area pi r^2): a distant light's power is
 * pi r^2 E, an environment's the integral of pi r^2 L(w) over the sphere,
 * pi r^2 4 pi L_avg. */
static float light_power(const struct mf_scene *s, const struct mf_light *l)
{
    struct mf_rgb c = l->radiance;
    if (l->type == MF_LIGHT_INFINITE && l->map)
        c = mf_rgb_mul(c, l->map->average);
    float y = fmaxf(mf_rgb_luminance(c), 1e-3f * mf_rgb_max(c));
    float r2 = s->sphere_radius * s->sphere_radius;
    switch (l->type) {
    case MF_LIGHT_POINT:
        return 4.0f * y;
    case MF_LIGHT_DISTANT:
        return y * r2;
    case MF_LIGHT_INFINITE:
        return 4.0f * MF_PI * y * r2;
    default:
        return y * l->area * (l->two_sided ? 2.0f : 1.0f);
    }
}

/* pbrt's bounding sphere of the bounds: the box's centre and half diagonal
 * (never zero, so that a scene of one point still has a disk). */
static void bounding_sphere(struct mf_scene *s)
{
    struct mf_v3 c = mf_v3_scale(mf_v3_add(s->bounds_min, s->bounds_max), 0.5f);
    float r = mf_v3_length(mf_v3_sub(s->bounds_max, c));
    s->sphere_center = c;
    s->sphere_radius = r > 0.0f ? r : fmaxf(mf_v3_max_component(mf_v3_abs(c)), 1.0f) * 1e-3f;
}

static void grow_bounds(struct mf_scene *s, struct mf_v3 p, float r)
{
    s->bounds_min = mf_v3(fminf(s->bounds_min.x, p.x - r), fminf(s->bounds_min.y, p.y - r),
                          fminf(s->bounds_min.z, p.z - r));
    s->bounds_max = mf_v3(fmaxf(s->bounds_max.x, p.x + r), fmaxf(s->bounds_max.y, p.y + r),
                          fmaxf(s->bounds_max.z, p.z + r));
}

int mf_scene_finalize(struct mf_scene *s, char *err, size_t err_size)
{
    if (s->triangle_count == 0 && s->sphere_count == 0) {
        snprintf(err, err_size, "the scene has no geometry (no shapes, or only degenerate ones)");
        return MF_ESCENE;
    }
    s->bounds_min = mf_v3(FLT_MAX, FLT_MAX, FLT_MAX);
    s->bounds_max = mf_v3(-FLT_MAX, -FLT_MAX, -FLT_MAX);
    for (size_t i = 0; i < s->triangle_count * 3; i++)
        grow_bounds(s, s->positions[s->indices[i]], 0.0f);
    for (size_t i = 0; i < s->sphere_count; i++)
        grow_bounds(s, s->spheres[i].center, s->spheres[i].radius);
    bounding_sphere(s);
    free(s->light_cdf);
    s->light_cdf = malloc((s->light_count + 1) * sizeof(float));
    if (s->light_cdf == NULL)
        return MF_ENOMEM;
    /* Accumulate in double so that many small lights keep their share. */
    double sum = 0.0;
    s->light_cdf[0] = 0.0f;
    for (size_t i = 0; i < s->light_count; i++) {
        sum += (double)light_power(s, &s->lights[i]);
        s->light_cdf[i + 1] = (float)sum;
    }
    s->total_power = (float)sum;
    for (size_t i = 1; i <= s->light_count; i++)
        s->light_cdf[i] = (float)((double)s->light_cdf[i] / sum);
    if (s->light_count > 0)
        s->light_cdf[s->light_count] = 1.0f;
    return 0;
}

int mf_scene_has_area_light(const struct mf_scene *scene)
{
    for (size_t i = 0; i < scene->light_count; i++)
        if (scene->lights[i].type == MF_LIGHT_TRIANGLE || scene->lights[i].type == MF_LIGHT_SPHERE)
            return 1;
    return 0;
}

int mf_scene_has_hittable_light(const struct mf_scene *scene)
{
    return scene->env_count > 0 || mf_scene_has_area_light(scene);
}
