/* The JSON scene format's materials (docs/scene-format.md). */
#include <stdio.h>
#include <string.h>

#include "base/error.h"
#include "render/json_parse.h"

static int parse_roughness(struct mf_json_parser *p, const char *key, json_t *v,
                           struct mf_material *m)
{
    m->alpha_u = m->alpha_v = 0.0f;
    if (v == NULL)
        return 0;
    double a, b;
    int rc;
    if (json_is_array(v) && json_array_size(v) == 2) {
        if ((rc = mf_json_number(p, key, json_array_get(v, 0), &a)) < 0 ||
            (rc = mf_json_number(p, key, json_array_get(v, 1), &b)) < 0)
            return rc;
    } else {
        if ((rc = mf_json_number(p, key, v, &a)) < 0)
            return mf_json_fail(p, key, "expected a GGX alpha, or [alpha_u, alpha_v]");
        b = a;
    }
    if (a < 0.0 || b < 0.0 || a > 1.0 || b > 1.0)
        return mf_json_fail(p, key, "GGX alpha must be in [0, 1]");
    m->alpha_u = (float)a;
    m->alpha_v = (float)b;
    return 0;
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
    memset(&m, 0, sizeof(m));
    const char *t = json_string_value(type);
    mf_json_join(k, sizeof(k), path, "type");
    if (t == NULL)
        return mf_json_fail(p, k, "expected a string");
    if (strcmp(t, "diffuse") == 0) {
        static const char *const known[] = {"type", "albedo", NULL};
        mf_json_check_keys(p, path, v, known);
        m.type = MF_MATERIAL_DIFFUSE;
        m.albedo = mf_rgb(0.5f, 0.5f, 0.5f);
        json_t *a = json_object_get(v, "albedo");
        mf_json_join(k, sizeof(k), path, "albedo");
        if (a && (rc = mf_json_rgb(p, k, a, &m.albedo)) < 0)
            return rc;
        if (!(m.albedo.r >= 0 && m.albedo.g >= 0 && m.albedo.b >= 0) || mf_rgb_max(m.albedo) > 1.0f)
            return mf_json_fail(p, k, "albedo must be in [0, 1]");
    } else if (strcmp(t, "conductor") == 0) {
        static const char *const known[] = {"type", "eta", "k", "roughness", "albedo", NULL};
        mf_json_check_keys(p, path, v, known);
        m.type = MF_MATERIAL_CONDUCTOR;
        m.albedo = mf_rgb(1, 1, 1);
        json_t *al = json_object_get(v, "albedo");
        mf_json_join(k, sizeof(k), path, "albedo");
        if (al && (rc = mf_json_rgb(p, k, al, &m.albedo)) < 0)
            return rc;
        if (!(m.albedo.r >= 0 && m.albedo.g >= 0 && m.albedo.b >= 0) || mf_rgb_max(m.albedo) > 1.0f)
            return mf_json_fail(p, k, "albedo must be in [0, 1]");
        /* Default: an ideal mirror-like metal (eta 0, k large is undefined;
         * use aluminium-like values). */
        m.eta = mf_rgb(1.66f, 0.88f, 0.52f);
        m.k = mf_rgb(9.22f, 6.27f, 4.84f);
        json_t *e = json_object_get(v, "eta"), *kk = json_object_get(v, "k");
        mf_json_join(k, sizeof(k), path, "eta");
        if (e && (rc = mf_json_rgb(p, k, e, &m.eta)) < 0)
            return rc;
        mf_json_join(k, sizeof(k), path, "k");
        if (kk && (rc = mf_json_rgb(p, k, kk, &m.k)) < 0)
            return rc;
        mf_json_join(k, sizeof(k), path, "roughness");
        if ((rc = parse_roughness(p, k, json_object_get(v, "roughness"), &m)) < 0)
            return rc;
    } else if (strcmp(t, "dielectric") == 0) {
        static const char *const known[] = {"type", "ior", "roughness", NULL};
        mf_json_check_keys(p, path, v, known);
        m.type = MF_MATERIAL_DIELECTRIC;
        double ior = 1.5;
        json_t *i = json_object_get(v, "ior");
        mf_json_join(k, sizeof(k), path, "ior");
        if (i && (rc = mf_json_number(p, k, i, &ior)) < 0)
            return rc;
        if (!(ior > 0.0) || ior == 1.0)
            return mf_json_fail(p, k,
                                "ior must be positive and not 1 (index-matched surfaces are "
                                "invisible; leave them out)");
        m.ior = (float)ior;
        mf_json_join(k, sizeof(k), path, "roughness");
        if ((rc = parse_roughness(p, k, json_object_get(v, "roughness"), &m)) < 0)
            return rc;
    } else {
        return mf_json_fail(
            p, k, "unknown material type \"%s\" (expected diffuse, conductor or dielectric)", t);
    }
    if ((rc = mf_scene_add_material(p->scene, &m)) < 0)
        return rc;
    json_object_set_new(p->material_names, name, json_integer(rc));
    return 0;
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
