/* The JSON scene format's textures: the "textures" section's named image,
 * checkerboard and constant textures, each read when a material (or
 * another texture) first names it, so that the section's order does not
 * matter (docs/scene-format.md). Images go through render/loader.h, as the
 * pbrt-v4 importer's do. */
#include <stdio.h>
#include <string.h>

#include "base/error.h"
#include "base/path.h"
#include "render/json_parse.h"

/* The most textures one texture may be built of, nested. */
#define JSON_TEXTURE_DEPTH 64

/* An optional number under key into *out (left alone when absent). */
static int optional_number(struct mf_json_parser *p, const char *path, json_t *t, const char *key,
                           double *out)
{
    json_t *v = json_object_get(t, key);
    char k[400];
    mf_json_join(k, sizeof(k), path, key);
    return v ? mf_json_number(p, k, v, out) : 0;
}

/* An optional string under key into *out (left alone when absent). */
static int optional_string(struct mf_json_parser *p, const char *path, json_t *t, const char *key,
                           const char **out)
{
    json_t *v = json_object_get(t, key);
    char k[400];
    mf_json_join(k, sizeof(k), path, key);
    if (v && json_string_value(v) == NULL)
        return mf_json_fail(p, k, "expected a string");
    if (v)
        *out = json_string_value(v);
    return 0;
}

static int parse_image(struct mf_json_parser *p, const char *path, json_t *def,
                       struct mf_texture *t)
{
    static const char *const known[] = {"type",   "file",   "encoding", "wrap",   "scale", "invert",
                                        "uscale", "vscale", "udelta",   "vdelta", NULL};
    mf_json_check_keys(p, path, def, known);
    const char *file = NULL, *encoding = "sRGB", *wrap = "repeat";
    double scale = 1.0;
    char k[400], full[4096], why[700];
    json_t *file_v, *invert = json_object_get(def, "invert");
    int rc;
    if ((rc = mf_json_require(p, path, def, "file", &file_v)) < 0 ||
        (rc = optional_string(p, path, def, "file", &file)) < 0 ||
        (rc = optional_string(p, path, def, "encoding", &encoding)) < 0 ||
        (rc = optional_string(p, path, def, "wrap", &wrap)) < 0 ||
        (rc = optional_number(p, path, def, "scale", &scale)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "invert");
    if (invert && !json_is_boolean(invert))
        return mf_json_fail(p, k, "expected true or false");
    t->type = MF_TEXTURE_IMAGE;
    t->scale = (float)scale;
    t->invert = invert && json_is_true(invert);
    mf_json_join(k, sizeof(k), path, "wrap");
    if (mf_loader_wrap(wrap, &t->wrap) < 0)
        return mf_json_fail(p, k, "expected \"repeat\", \"clamp\" or \"black\"");
    enum mf_teximage_encoding enc;
    float gamma;
    mf_json_join(k, sizeof(k), path, "encoding");
    if (mf_loader_encoding(encoding, &enc, &gamma) < 0)
        return mf_json_fail(p, k, "expected \"sRGB\", \"linear\" or \"gamma G\"");
    mf_json_join(k, sizeof(k), path, "file");
    if (mf_path_resolve_inside(p->base_dir, file, p->root, full, sizeof(full)) < 0)
        return mf_json_fail(p, k, "\"%.300s\" is not one of the scene's files", file);
    rc = mf_loader_image(&p->images, p->scene, full, enc, gamma, &t->image, why, sizeof(why));
    if (rc == MF_ENOMEM)
        return rc;
    return rc < 0 ? mf_json_fail(p, k, "%s", why) : 0;
}

/* A checkerboard's operand: a number or [r, g, b] (made a constant
 * texture), or the name of another texture. */
static int operand(struct mf_json_parser *p, const char *path, json_t *def, const char *key,
                   float fallback, int32_t *out)
{
    char k[400];
    mf_json_join(k, sizeof(k), path, key);
    json_t *v = json_object_get(def, key);
    if (v && json_is_string(v))
        return mf_json_texture(p, k, json_string_value(v), out);
    struct mf_texture c = {.type = MF_TEXTURE_CONSTANT,
                           .value = {fallback, fallback, fallback},
                           .image = -1,
                           .a = -1,
                           .b = -1,
                           .c = -1};
    int rc = v ? mf_json_rgb(p, k, v, &c.value) : 0;
    if (rc < 0)
        return mf_json_fail(p, k, "expected a number, [r, g, b] or the name of a texture");
    if ((rc = mf_scene_add_texture(p->scene, &c)) < 0)
        return rc;
    *out = rc;
    return 0;
}

static int parse_class(struct mf_json_parser *p, const char *path, json_t *def,
                       struct mf_texture *t)
{
    json_t *type;
    char k[400];
    int rc;
    if ((rc = mf_json_require(p, path, def, "type", &type)) < 0)
        return rc;
    const char *name = json_string_value(type) ? json_string_value(type) : "";
    if (strcmp(name, "image") == 0)
        return parse_image(p, path, def, t);
    if (strcmp(name, "checkerboard") == 0) {
        static const char *const known[] = {"type",   "tex1",   "tex2",   "uscale",
                                            "vscale", "udelta", "vdelta", NULL};
        mf_json_check_keys(p, path, def, known);
        t->type = MF_TEXTURE_CHECKER;
        if ((rc = operand(p, path, def, "tex1", 1.0f, &t->a)) < 0)
            return rc;
        return operand(p, path, def, "tex2", 0.0f, &t->b);
    }
    if (strcmp(name, "constant") == 0) {
        static const char *const known[] = {"type", "value", NULL};
        mf_json_check_keys(p, path, def, known);
        json_t *v;
        t->type = MF_TEXTURE_CONSTANT;
        mf_json_join(k, sizeof(k), path, "value");
        if ((rc = mf_json_require(p, path, def, "value", &v)) < 0)
            return rc;
        return mf_json_rgb(p, k, v, &t->value);
    }
    mf_json_join(k, sizeof(k), path, "type");
    return mf_json_fail(p, k, "expected \"image\", \"checkerboard\" or \"constant\"");
}

/* Reads textures.NAME (def) and adds it to the scene. */
static int parse_texture(struct mf_json_parser *p, const char *name, json_t *def, int32_t *out)
{
    char path[300];
    snprintf(path, sizeof(path), "textures.%s", name);
    if (!json_is_object(def))
        return mf_json_fail(p, path, "expected an object");
    struct mf_texture t = {.su = 1, .sv = 1, .scale = 1, .image = -1, .a = -1, .b = -1, .c = -1};
    double su = 1, sv = 1, du = 0, dv = 0;
    int rc;
    if ((rc = parse_class(p, path, def, &t)) < 0 ||
        (rc = optional_number(p, path, def, "uscale", &su)) < 0 ||
        (rc = optional_number(p, path, def, "vscale", &sv)) < 0 ||
        (rc = optional_number(p, path, def, "udelta", &du)) < 0 ||
        (rc = optional_number(p, path, def, "vdelta", &dv)) < 0)
        return rc;
    t.su = (float)su;
    t.sv = (float)sv;
    t.du = (float)du;
    t.dv = (float)dv;
    if ((rc = mf_scene_add_texture(p->scene, &t)) < 0)
        return rc;
    *out = rc;
    return 0;
}

int mf_json_texture(struct mf_json_parser *p, const char *key, const char *name, int32_t *out)
{
    json_t *idx = json_object_get(p->texture_names, name);
    if (idx != NULL && json_integer_value(idx) < 0)
        return mf_json_fail(p, key, "texture \"%s\" is made of itself", name);
    if (idx != NULL) {
        *out = (int32_t)json_integer_value(idx);
        return 0;
    }
    json_t *def = p->textures ? json_object_get(p->textures, name) : NULL;
    if (def == NULL)
        return mf_json_fail(p, key, "unknown texture \"%s\" (define it under \"textures\")", name);
    /* -1 marks the texture as being read, to refuse a cycle; the depth
     * bounds the recursion a long chain of textures would make. */
    if (p->texture_depth >= JSON_TEXTURE_DEPTH)
        return mf_json_fail(p, key, "textures nest deeper than %d", JSON_TEXTURE_DEPTH);
    if (json_object_set_new(p->texture_names, name, json_integer(-1)) < 0)
        return MF_ENOMEM;
    p->texture_depth++;
    int rc = parse_texture(p, name, def, out);
    p->texture_depth--;
    if (rc < 0)
        return rc;
    return json_object_set_new(p->texture_names, name, json_integer(*out)) < 0 ? MF_ENOMEM : 0;
}

int mf_json_textures(struct mf_json_parser *p, json_t *v)
{
    if (v != NULL && !json_is_object(v))
        return mf_json_fail(p, "textures", "expected an object of named textures");
    p->textures = v;
    if (v == NULL)
        return 0;
    /* Every texture is read, also one no material names, so that its
     * mistakes are reported. */
    const char *name;
    json_t *def;
    json_object_foreach(v, name, def)
    {
        int32_t idx;
        char k[300];
        snprintf(k, sizeof(k), "textures.%s", name);
        int rc = mf_json_texture(p, k, name, &idx);
        if (rc < 0)
            return rc;
    }
    return 0;
}
