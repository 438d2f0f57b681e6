/* The JSON scene format's light sources: point, environment and distant
 * lights (area lights are shapes with emission). */
#include <stdio.h>
#include <string.h>

#include "base/error.h"
#include "base/path.h"
#include "render/envmap.h"
#include "render/json_parse.h"

static int parse_point_light(struct mf_json_parser *p, const char *path, json_t *l,
                             const struct mf_transform *world)
{
    static const char *const known[] = {"type", "position", "intensity", NULL};
    mf_json_check_keys(p, path, l, known);
    char k[320];
    json_t *pos, *inten;
    struct mf_v3 at;
    struct mf_rgb in;
    int rc;
    if ((rc = mf_json_require(p, path, l, "position", &pos)) < 0 ||
        (rc = mf_json_require(p, path, l, "intensity", &inten)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "position");
    if ((rc = mf_json_vec3(p, k, pos, &at)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "intensity");
    if ((rc = mf_json_rgb(p, k, inten, &in)) < 0)
        return rc;
    if (!(in.r >= 0 && in.g >= 0 && in.b >= 0))
        return mf_json_fail(p, k, "intensity must not be negative");
    at = mf_transform_point(world, at);
    if (!mf_v3_is_finite(at))
        return mf_json_fail(p, path, "the transform makes the position non-finite");
    return mf_scene_add_point_light(p->scene, at, in);
}

/* An environment's image: *map, or (every pixel the same) *map NULL and
 * *radiance multiplied by that value. */
static int read_envmap(struct mf_json_parser *p, const char *path, json_t *file,
                       struct mf_envmap **map, struct mf_rgb *radiance)
{
    char k[320], full[4096], why[700];
    mf_json_join(k, sizeof(k), path, "file");
    if (json_string_value(file) == NULL)
        return mf_json_fail(p, k, "expected a file name");
    if (mf_path_resolve_inside(p->base_dir, json_string_value(file), p->root, full, sizeof(full)) <
        0)
        return mf_json_fail(p, k, "\"%.300s\" is not one of the scene's files",
                            json_string_value(file));
    char where[4400];
    snprintf(where, sizeof(where), "%s: %s", p->file, k);
    struct mf_rgb c;
    int rc = mf_envmap_read_for_scene(p->scene, full, where, map, &c, why, sizeof(why));
    if (rc == MF_ENOMEM)
        return rc;
    if (rc < 0)
        return mf_json_fail(p, k, "%s", why);
    if (rc == 1)
        *radiance = mf_rgb_mul(*radiance, c);
    return 0;
}

static int parse_environment(struct mf_json_parser *p, const char *path, json_t *l,
                             const struct mf_transform *world)
{
    static const char *const known[] = {"type", "radiance", "file", "transform", NULL};
    mf_json_check_keys(p, path, l, known);
    char k[320];
    struct mf_rgb radiance;
    struct mf_transform local, t;
    struct mf_frame frame;
    int rc;
    if ((rc = mf_json_colour(p, path, l, "radiance", mf_rgb(1, 1, 1), &radiance)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "transform");
    if ((rc = mf_json_transform(p, k, json_object_get(l, "transform"), &local)) < 0)
        return rc;
    t = mf_transform_mul(world, &local);
    if (!mf_transform_frame(&t, &frame))
        return mf_json_fail(p, k, "an environment accepts only rotations and uniform scales");
    struct mf_envmap *map = NULL;
    json_t *file = json_object_get(l, "file");
    if (file && (rc = read_envmap(p, path, file, &map, &radiance)) < 0)
        return rc;
    return mf_scene_add_infinite_light(p->scene, radiance, &frame, map);
}

static int parse_distant(struct mf_json_parser *p, const char *path, json_t *l,
                         const struct mf_transform *world)
{
    static const char *const known[] = {"type", "direction", "irradiance", NULL};
    mf_json_check_keys(p, path, l, known);
    char k[320];
    json_t *dir;
    struct mf_v3 d;
    struct mf_rgb e;
    int rc;
    if ((rc = mf_json_require(p, path, l, "direction", &dir)) < 0 ||
        (rc = mf_json_colour(p, path, l, "irradiance", mf_rgb(1, 1, 1), &e)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "direction");
    if ((rc = mf_json_vec3(p, k, dir, &d)) < 0)
        return rc;
    d = mf_transform_vector(world, d);
    if (!(mf_v3_length(d) > 0.0f) || !mf_v3_is_finite(d))
        return mf_json_fail(p, k, "expected a non-zero direction (after the transform)");
    return mf_scene_add_distant_light(p->scene, mf_v3_neg(d), e);
}

int mf_json_lights(struct mf_json_parser *p, json_t *v, const struct mf_transform *world)
{
    if (v == NULL)
        return 0;
    if (!json_is_array(v))
        return mf_json_fail(p, "lights", "expected a list of lights");
    for (size_t i = 0; i < json_array_size(v); i++) {
        char path[64], k[320];
        snprintf(path, sizeof(path), "lights[%zu]", i);
        json_t *l = json_array_get(v, i), *type;
        int rc;
        if (!json_is_object(l))
            return mf_json_fail(p, path, "expected an object");
        if ((rc = mf_json_require(p, path, l, "type", &type)) < 0)
            return rc;
        mf_json_join(k, sizeof(k), path, "type");
        const char *name = json_string_value(type) ? json_string_value(type) : "";
        if (strcmp(name, "point") == 0)
            rc = parse_point_light(p, path, l, world);
        else if (strcmp(name, "environment") == 0)
            rc = parse_environment(p, path, l, world);
        else if (strcmp(name, "distant") == 0)
            rc = parse_distant(p, path, l, world);
        else
            return mf_json_fail(p, k,
                                "unknown light type (expected \"point\", \"environment\" or "
                                "\"distant\"; area lights are shapes with \"emission\")");
        if (rc == MF_EINVAL)
            return mf_json_fail(p, path, "at most %d environment lights", MF_SCENE_MAX_ENV);
        if (rc < 0)
            return rc;
    }
    return 0;
}
