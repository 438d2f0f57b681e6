/* The JSON scene format's entry points, camera, integrator settings and the
 * order in which the top level is read (docs/scene-format.md). The parts
 * live in json_read.c (values and transforms), json_texture.c,
 * json_material.c, json_shape.c and json_light.c, sharing
 * render/json_parse.h. */
#include "render/scene_json.h"

#include <jansson.h>
#include <stdio.h>
#include <string.h>

#include "base/error.h"
#include "base/log.h"
#include "base/path.h"
#include "render/json_parse.h"

static int parse_camera(struct mf_json_parser *p, json_t *v, const struct mf_transform *world)
{
    int rc;
    if (v == NULL)
        return mf_json_fail(p, "camera", "required key is missing");
    if (!json_is_object(v))
        return mf_json_fail(p, "camera", "expected an object");
    static const char *const known[] = {"position", "look_at", "up", "fov", "resolution", NULL};
    mf_json_check_keys(p, "camera", v, known);
    json_t *pos, *at, *fov, *res, *up = json_object_get(v, "up");
    if ((rc = mf_json_require(p, "camera", v, "position", &pos)) < 0 ||
        (rc = mf_json_require(p, "camera", v, "look_at", &at)) < 0 ||
        (rc = mf_json_require(p, "camera", v, "fov", &fov)) < 0 ||
        (rc = mf_json_require(p, "camera", v, "resolution", &res)) < 0)
        return rc;
    struct mf_v3 o, l, u = mf_v3(0, 1, 0);
    double f;
    if ((rc = mf_json_vec3(p, "camera.position", pos, &o)) < 0 ||
        (rc = mf_json_vec3(p, "camera.look_at", at, &l)) < 0 ||
        (up && (rc = mf_json_vec3(p, "camera.up", up, &u)) < 0) ||
        (rc = mf_json_number(p, "camera.fov", fov, &f)) < 0)
        return rc;
    if (!json_is_array(res) || json_array_size(res) != 2 ||
        !json_is_integer(json_array_get(res, 0)) || !json_is_integer(json_array_get(res, 1)))
        return mf_json_fail(p, "camera.resolution", "expected [width, height] in pixels");
    json_int_t w = json_integer_value(json_array_get(res, 0));
    json_int_t h = json_integer_value(json_array_get(res, 1));
    if (w <= 0 || h <= 0 || w > 32768 || h > 32768)
        return mf_json_fail(p, "camera.resolution", "width and height must be between 1 and 32768");
    if (!(f > 0.0 && f < 180.0))
        return mf_json_fail(p, "camera.fov",
                            "expected a vertical field of view in (0, 180) degrees");
    o = mf_transform_point(world, o);
    l = mf_transform_point(world, l);
    u = mf_transform_vector(world, u);
    if (mf_camera_init(&p->scene->camera, o, l, u, (float)f, (int)w, (int)h) < 0)
        return mf_json_fail(p, "camera", "position equals look_at, or up is parallel to the view");
    return 0;
}

static int parse_int_in(struct mf_json_parser *p, const char *key, json_t *v, int lo, int hi,
                        int *out)
{
    if (v == NULL)
        return 0;
    if (!json_is_integer(v) || json_integer_value(v) < lo || json_integer_value(v) > hi)
        return mf_json_fail(p, key, "expected an integer between %d and %d", lo, hi);
    *out = (int)json_integer_value(v);
    return 0;
}

static int parse_integrator(struct mf_json_parser *p, json_t *v)
{
    if (v == NULL)
        return 0;
    if (!json_is_object(v))
        return mf_json_fail(p, "integrator", "expected an object");
    static const char *const known[] = {"max_depth", "rr_depth", NULL};
    mf_json_check_keys(p, "integrator", v, known);
    struct mf_integrator_settings *s = &p->scene->integrator;
    int rc = parse_int_in(p, "integrator.max_depth", json_object_get(v, "max_depth"), 0, 4096,
                          &s->max_depth);
    if (rc < 0)
        return rc;
    return parse_int_in(p, "integrator.rr_depth", json_object_get(v, "rr_depth"), 0, 1 << 30,
                        &s->rr_depth);
}

static int parse_root(struct mf_json_parser *p, json_t *root)
{
    if (!json_is_object(root))
        return mf_json_fail(p, "(top level)", "expected an object");
    static const char *const known[] = {"camera", "integrator", "textures",  "materials",
                                        "shapes", "lights",     "transform", NULL};
    mf_json_check_keys(p, "", root, known);
    struct mf_transform world;
    int rc;
    if ((rc = mf_json_transform(p, "transform", json_object_get(root, "transform"), &world)) < 0 ||
        (rc = parse_camera(p, json_object_get(root, "camera"), &world)) < 0 ||
        (rc = parse_integrator(p, json_object_get(root, "integrator"))) < 0 ||
        (rc = mf_json_textures(p, json_object_get(root, "textures"))) < 0 ||
        (rc = mf_json_materials(p, json_object_get(root, "materials"))) < 0 ||
        (rc = mf_json_shapes(p, json_object_get(root, "shapes"), &world)) < 0 ||
        (rc = mf_json_lights(p, json_object_get(root, "lights"), &world)) < 0)
        return rc;
    char why[400];
    if ((rc = mf_scene_finalize(p->scene, why, sizeof(why))) < 0)
        return rc == MF_ESCENE ? mf_json_fail(p, "shapes", "%s", why) : rc;
    if (p->scene->light_count == 0)
        mf_log_warn("%s: the scene has no emitters; the image will be black", p->file);
    return 0;
}

static int parse_json(struct mf_scene **out, json_t *root, const char *name, const char *base_dir,
                      const char *confine, char *err, size_t err_size)
{
    struct mf_json_parser p = {
        .file = name, .base_dir = base_dir, .root = confine, .err = err, .err_size = err_size};
    int rc = mf_scene_create(&p.scene);
    if (rc < 0)
        return rc;
    p.material_names = json_object();
    p.texture_names = json_object();
    rc = p.material_names && p.texture_names ? parse_root(&p, root) : MF_ENOMEM;
    json_decref(p.material_names);
    json_decref(p.texture_names);
    mf_loader_images_close(&p.images);
    if (rc < 0) {
        if (rc == MF_ENOMEM)
            snprintf(err, err_size, "%s: out of memory", name);
        mf_scene_destroy(p.scene);
        return rc;
    }
    *out = p.scene;
    return 0;
}

int mf_scene_json_parse(struct mf_scene **out, const char *text, const char *name,
                        const char *base_dir, char *err, size_t err_size)
{
    json_error_t je;
    json_t *root = json_loads(text, JSON_REJECT_DUPLICATES, &je);
    if (root == NULL) {
        snprintf(err, err_size, "%s:%d:%d: %s", name, je.line, je.column, je.text);
        return MF_ESCENE;
    }
    int rc = parse_json(out, root, name, base_dir, NULL, err, err_size);
    json_decref(root);
    return rc;
}

int mf_scene_json_load(struct mf_scene **out, const char *path, char *err, size_t err_size)
{
    return mf_scene_json_load_in(out, path, NULL, err, err_size);
}

int mf_scene_json_load_in(struct mf_scene **out, const char *path, const char *confine, char *err,
                          size_t err_size)
{
    json_error_t je;
    json_t *root = json_load_file(path, JSON_REJECT_DUPLICATES, &je);
    if (root == NULL) {
        if (je.line <= 0)
            snprintf(err, err_size, "%s: %s", path, je.text);
        else
            snprintf(err, err_size, "%s:%d:%d: %s", path, je.line, je.column, je.text);
        return MF_ESCENE;
    }
    char dir[4096];
    mf_path_dirname(path, dir, sizeof(dir));
    int rc = parse_json(out, root, path, dir, confine, err, err_size);
    json_decref(root);
    return rc;
}
