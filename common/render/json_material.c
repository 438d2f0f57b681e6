/* The JSON scene format's materials (docs/scene-format.md): diffuse,
 * conductor and dielectric, whose albedo, roughness and bump may be named
 * textures (json_texture.c). */
#include <stdio.h>
#include <string.h>

#include "base/error.h"
#include "render/json_parse.h"

/* Sets slot to the texture named by the string v. */
static int texture_slot(struct mf_json_parser *p, const char *key, json_t *v, struct mf_material *m,
                        enum mf_material_slot slot)
{
    int rc = mf_json_texture(p, key, json_string_value(v), &m->tex[slot]);
    if (rc == 0)
        m->textured = 1;
    return rc;
}

/* One GGX alpha in [0, 1], or a texture of them, into slot's constant. */
static int alpha(struct mf_json_parser *p, const char *key, json_t *v, struct mf_material *m,
                 enum mf_material_slot slot, float *out)
{
    if (json_is_string(v))
        return texture_slot(p, key, v, m, slot);
    double a;
    if (mf_json_number(p, key, v, &a) < 0)
        return mf_json_fail(p, key,
                            "expected a GGX alpha or a texture's name, or [alpha_u, alpha_v]");
    if (a < 0.0 || a > 1.0)
        return mf_json_fail(p, key, "GGX alpha must be in [0, 1]");
    *out = (float)a;
    return 0;
}

/* A GGX alpha, or [alpha_u, alpha_v]; each a number or a texture's name
 * (a texture's values are alphas: JSON roughness is never remapped). */
static int parse_roughness(struct mf_json_parser *p, const char *key, json_t *v,
                           struct mf_material *m)
{
    m->alpha_u = m->alpha_v = 0.0f;
    if (v == NULL)
        return 0;
    int rc;
    if (json_is_array(v) && json_array_size(v) == 2) {
        if ((rc = alpha(p, key, json_array_get(v, 0), m, MF_SLOT_ALPHA_U, &m->alpha_u)) < 0)
            return rc;
        return alpha(p, key, json_array_get(v, 1), m, MF_SLOT_ALPHA_V, &m->alpha_v);
    }
    if ((rc = alpha(p, key, v, m, MF_SLOT_ALPHA_U, &m->alpha_u)) < 0)
        return rc;
    m->alpha_v = m->alpha_u;
    m->tex[MF_SLOT_ALPHA_V] = m->tex[MF_SLOT_ALPHA_U];
    return 0;
}

/* An optional albedo under path: a colour in [0, 1] or a texture's name. */
static int parse_albedo(struct mf_json_parser *p, const char *path, json_t *v,
                        struct mf_material *m)
{
    char k[320];
    json_t *a = json_object_get(v, "albedo");
    mf_json_join(k, sizeof(k), path, "albedo");
    if (a && json_is_string(a))
        return texture_slot(p, k, a, m, MF_SLOT_ALBEDO);
    int rc;
    if (a && (rc = mf_json_rgb(p, k, a, &m->albedo)) < 0)
        return rc;
    if (!(m->albedo.r >= 0 && m->albedo.g >= 0 && m->albedo.b >= 0) || mf_rgb_max(m->albedo) > 1.0f)
        return mf_json_fail(p, k, "albedo must be in [0, 1]");
    return 0;
}

/* An optional bump map: the name of a texture of displacements along the
 * normal, in scene units. */
static int parse_bump(struct mf_json_parser *p, const char *path, json_t *v, struct mf_material *m)
{
    char k[320];
    json_t *b = json_object_get(v, "bump");
    mf_json_join(k, sizeof(k), path, "bump");
    if (b == NULL)
        return 0;
    if (!json_is_string(b))
        return mf_json_fail(p, k, "expected the name of a texture");
    return texture_slot(p, k, b, m, MF_SLOT_BUMP);
}

static int material_conductor(struct mf_json_parser *p, const char *path, json_t *v,
                              struct mf_material *m)
{
    static const char *const known[] = {"type", "eta", "k", "roughness", "albedo", "bump", NULL};
    mf_json_check_keys(p, path, v, known);
    char k[320];
    int rc;
    m->albedo = mf_rgb(1, 1, 1);
    if ((rc = parse_albedo(p, path, v, m)) < 0)
        return rc;
    /* Default: an ideal mirror-like metal (eta 0, k large is undefined;
     * use aluminium-like values). */
    m->eta = mf_rgb(1.66f, 0.88f, 0.52f);
    m->k = mf_rgb(9.22f, 6.27f, 4.84f);
    json_t *e = json_object_get(v, "eta"), *kk = json_object_get(v, "k");
    mf_json_join(k, sizeof(k), path, "eta");
    if (e && (rc = mf_json_rgb(p, k, e, &m->eta)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "k");
    if (kk && (rc = mf_json_rgb(p, k, kk, &m->k)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "roughness");
    return parse_roughness(p, k, json_object_get(v, "roughness"), m);
}

static int material_dielectric(struct mf_json_parser *p, const char *path, json_t *v,
                               struct mf_material *m)
{
    static const char *const known[] = {"type", "ior", "roughness", "bump", NULL};
    mf_json_check_keys(p, path, v, known);
    char k[320];
    int rc;
    double ior = 1.5;
    json_t *i = json_object_get(v, "ior");
    mf_json_join(k, sizeof(k), path, "ior");
    if (i && (rc = mf_json_number(p, k, i, &ior)) < 0)
        return rc;
    if (!(ior > 0.0) || ior == 1.0)
        return mf_json_fail(p, k,
                            "ior must be positive and not 1 (index-matched surfaces are "
                            "invisible; leave them out)");
    m->ior = (float)ior;
    mf_json_join(k, sizeof(k), path, "roughness");
    return parse_roughness(p, k, json_object_get(v, "roughness"), m);
}

static int parse_material(struct mf_json_parser *p, const char *name, json_t *v)
{
    char path[300], k[320];
    snprintf(path, sizeof(path), "materials.%s", name);
    if (!json_is_object(v))
        return mf_json_fail(p, path, "expected an object");
    json_t *type;
    int rc;
    if ((rc = mf_json_require(p, path, v, "type", &type)) < 0)
        return rc;
    struct mf_material m;
    const char *t = json_string_value(type);
    mf_json_join(k, sizeof(k), path, "type");
    if (t == NULL)
        return mf_json_fail(p, k, "expected a string");
    if (strcmp(t, "diffuse") == 0) {
        static const char *const known[] = {"type", "albedo", "bump", NULL};
        mf_json_check_keys(p, path, v, known);
        mf_material_init(&m, MF_MATERIAL_DIFFUSE);
        m.albedo = mf_rgb(0.5f, 0.5f, 0.5f);
        rc = parse_albedo(p, path, v, &m);
    } else if (strcmp(t, "conductor") == 0) {
        mf_material_init(&m, MF_MATERIAL_CONDUCTOR);
        rc = material_conductor(p, path, v, &m);
    } else if (strcmp(t, "dielectric") == 0) {
        mf_material_init(&m, MF_MATERIAL_DIELECTRIC);
        rc = material_dielectric(p, path, v, &m);
    } else {
        return mf_json_fail(
            p, k, "unknown material type \"%s\" (expected diffuse, conductor or dielectric)", t);
    }
    /* A textured roughness holds GGX alphas, as a constant one does. */
    m.remap_roughness = 0;
    if (rc < 0 || (rc = parse_bump(p, path, v, &m)) < 0 ||
        (rc = mf_scene_add_material(p->scene, &m)) < 0)
        return rc;
    json_object_set_new(p->material_names, name, json_integer(rc));
    return mf_scene_name_material(p->scene, (size_t)rc, name);
}

int mf_json_materials(struct mf_json_parser *p, json_t *v)
{
    if (v == NULL)
        return 0;
    if (!json_is_object(v))
        return mf_json_fail(p, "materials", "expected an object of named materials");
    const char *name;
    json_t *m;
    json_object_foreach(v, name, m)
    {
        int rc = parse_material(p, name, m);
        if (rc < 0)
            return rc;
    }
    return 0;
}
