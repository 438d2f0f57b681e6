#include "render/scene_json.h"

#include <jansson.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"
#include "base/log.h"
#include "base/path.h"
#include "render/envmap.h"
#include "render/mesh_import.h"
#include "render/transform.h"

struct parser {
    const char *file;
    const char *base_dir;
    const char *root; /* NULL, or the folder every named file must lie in */
    char *err;
    size_t err_size;
    struct mf_scene *scene;
    json_t *material_names; /* name -> index */
};

__attribute__((format(printf, 3, 4))) static int fail(struct parser *p, const char *key,
                                                      const char *fmt, ...)
{
    char msg[512];
    va_list ap;
    va_start(ap, fmt);
    vsnprintf(msg, sizeof(msg), fmt, ap);
    va_end(ap);
    snprintf(p->err, p->err_size, "%s: %s: %s", p->file, key, msg);
    return MF_ESCENE;
}

/* Warns about keys of obj that are not in the NULL-terminated list. */
static void check_keys(struct parser *p, const char *path, json_t *obj, const char *const *known)
{
    const char *key;
    json_t *val;
    json_object_foreach(obj, key, val)
    {
        int ok = 0;
        for (const char *const *k = known; *k && !ok; k++)
            ok = strcmp(*k, key) == 0;
        if (!ok)
            mf_log_warn("%s: %s%s%s: unknown key, ignored", p->file, path, path[0] ? "." : "", key);
    }
}

static void join(char *out, size_t n, const char *path, const char *key)
{
    snprintf(out, n, "%s.%s", path, key);
}

static int get_number(struct parser *p, const char *key, json_t *v, double *out)
{
    if (!json_is_number(v))
        return fail(p, key, "expected a number");
    double d = json_number_value(v);
    if (!isfinite(d))
        return fail(p, key, "expected a finite number");
    *out = d;
    return 0;
}

static int get_vec3(struct parser *p, const char *key, json_t *v, struct mf_v3 *out)
{
    if (!json_is_array(v) || json_array_size(v) != 3)
        return fail(p, key, "expected an array of three numbers");
    double c[3];
    for (size_t i = 0; i < 3; i++) {
        char k[300];
        snprintf(k, sizeof(k), "%s[%zu]", key, i);
        int rc = get_number(p, k, json_array_get(v, i), &c[i]);
        if (rc < 0)
            return rc;
        if (fabs(c[i]) > 1e30)
            return fail(p, k, "number out of range for single precision");
    }
    *out = mf_v3((float)c[0], (float)c[1], (float)c[2]);
    return 0;
}

/* An RGB triple, or one number for grey. */
static int get_rgb(struct parser *p, const char *key, json_t *v, struct mf_rgb *out)
{
    if (json_is_number(v)) {
        double d;
        int rc = get_number(p, key, v, &d);
        if (rc < 0)
            return rc;
        *out = mf_rgb((float)d, (float)d, (float)d);
        return 0;
    }
    struct mf_v3 c;
    int rc = get_vec3(p, key, v, &c);
    if (rc < 0)
        return fail(p, key, "expected a number or an array of three numbers (r, g, b)");
    *out = mf_rgb(c.x, c.y, c.z);
    return 0;
}

static int require(struct parser *p, const char *path, json_t *obj, const char *key, json_t **out)
{
    *out = json_object_get(obj, key);
    if (*out == NULL) {
        char k[300];
        join(k, sizeof(k), path, key);
        return fail(p, k, "required key is missing");
    }
    return 0;
}

static int parse_transform_step(struct parser *p, const char *key, json_t *step,
                                struct mf_transform *out)
{
    if (!json_is_object(step) || json_object_size(step) != 1)
        return fail(p, key, "expected an object with one of translate, rotate, scale, matrix");
    const char *op = json_object_iter_key(json_object_iter(step));
    json_t *v = json_object_iter_value(json_object_iter(step));
    char k[300];
    join(k, sizeof(k), key, op);
    struct mf_v3 a;
    int rc;
    if (strcmp(op, "translate") == 0) {
        if ((rc = get_vec3(p, k, v, &a)) < 0)
            return rc;
        *out = mf_transform_translate(a.x, a.y, a.z);
    } else if (strcmp(op, "scale") == 0) {
        double s;
        if (json_is_number(v)) {
            if ((rc = get_number(p, k, v, &s)) < 0)
                return rc;
            a = mf_v3((float)s, (float)s, (float)s);
        } else if ((rc = get_vec3(p, k, v, &a)) < 0) {
            return rc;
        }
        *out = mf_transform_scale(a.x, a.y, a.z);
    } else if (strcmp(op, "rotate") == 0) {
        double angle;
        json_t *axis, *ang;
        if (!json_is_object(v))
            return fail(p, k, "expected {\"axis\": [x, y, z], \"angle\": degrees}");
        if ((rc = require(p, k, v, "axis", &axis)) < 0 ||
            (rc = require(p, k, v, "angle", &ang)) < 0)
            return rc;
        if ((rc = get_vec3(p, k, axis, &a)) < 0 || (rc = get_number(p, k, ang, &angle)) < 0)
            return rc;
        if (mf_v3_length(a) == 0.0f)
            return fail(p, k, "the rotation axis must not be zero");
        *out = mf_transform_rotate(angle, a);
    } else if (strcmp(op, "matrix") == 0) {
        if (!json_is_array(v) || json_array_size(v) != 16)
            return fail(p, k, "expected 16 numbers, row by row");
        for (int i = 0; i < 16; i++) {
            char ki[320];
            snprintf(ki, sizeof(ki), "%s[%d]", k, i);
            if ((rc = get_number(p, ki, json_array_get(v, (size_t)i), &out->m[i / 4][i % 4])) < 0)
                return rc;
        }
        if (!mf_transform_is_affine(out))
            return fail(p, k, "the last row must be 0 0 0 1 (affine transforms only)");
    } else {
        return fail(p, k, "unknown transform step (expected translate, rotate, scale or matrix)");
    }
    return 0;
}

/* A list of steps applied in order, or a single step. */
static int parse_transform(struct parser *p, const char *key, json_t *v, struct mf_transform *out)
{
    *out = mf_transform_identity();
    if (v == NULL)
        return 0;
    if (json_is_object(v))
        return parse_transform_step(p, key, v, out);
    if (!json_is_array(v))
        return fail(p, key, "expected a list of transform steps");
    for (size_t i = 0; i < json_array_size(v); i++) {
        char k[300];
        snprintf(k, sizeof(k), "%s[%zu]", key, i);
        struct mf_transform step;
        int rc = parse_transform_step(p, k, json_array_get(v, i), &step);
        if (rc < 0)
            return rc;
        *out = mf_transform_mul(&step, out);
    }
    return 0;
}

static int parse_roughness(struct parser *p, const char *key, json_t *v, struct mf_material *m)
{
    m->alpha_u = m->alpha_v = 0.0f;
    if (v == NULL)
        return 0;
    double a, b;
    int rc;
    if (json_is_array(v) && json_array_size(v) == 2) {
        if ((rc = get_number(p, key, json_array_get(v, 0), &a)) < 0 ||
            (rc = get_number(p, key, json_array_get(v, 1), &b)) < 0)
            return rc;
    } else {
        if ((rc = get_number(p, key, v, &a)) < 0)
            return fail(p, key, "expected a GGX alpha, or [alpha_u, alpha_v]");
        b = a;
    }
    if (a < 0.0 || b < 0.0 || a > 1.0 || b > 1.0)
        return fail(p, key, "GGX alpha must be in [0, 1]");
    m->alpha_u = (float)a;
    m->alpha_v = (float)b;
    return 0;
}

static int parse_material(struct parser *p, const char *name, json_t *v)
{
    char path[300], k[320];
    snprintf(path, sizeof(path), "materials.%s", name);
    if (!json_is_object(v))
        return fail(p, path, "expected an object");
    json_t *type;
    int rc;
    if ((rc = require(p, path, v, "type", &type)) < 0)
        return rc;
    struct mf_material m;
    memset(&m, 0, sizeof(m));
    const char *t = json_string_value(type);
    join(k, sizeof(k), path, "type");
    if (t == NULL)
        return fail(p, k, "expected a string");
    if (strcmp(t, "diffuse") == 0) {
        static const char *const known[] = {"type", "albedo", NULL};
        check_keys(p, path, v, known);
        m.type = MF_MATERIAL_DIFFUSE;
        m.albedo = mf_rgb(0.5f, 0.5f, 0.5f);
        json_t *a = json_object_get(v, "albedo");
        join(k, sizeof(k), path, "albedo");
        if (a && (rc = get_rgb(p, k, a, &m.albedo)) < 0)
            return rc;
        if (!(m.albedo.r >= 0 && m.albedo.g >= 0 && m.albedo.b >= 0) || mf_rgb_max(m.albedo) > 1.0f)
            return fail(p, k, "albedo must be in [0, 1]");
    } else if (strcmp(t, "conductor") == 0) {
        static const char *const known[] = {"type", "eta", "k", "roughness", "albedo", NULL};
        check_keys(p, path, v, known);
        m.type = MF_MATERIAL_CONDUCTOR;
        m.albedo = mf_rgb(1, 1, 1);
        json_t *al = json_object_get(v, "albedo");
        join(k, sizeof(k), path, "albedo");
        if (al && (rc = get_rgb(p, k, al, &m.albedo)) < 0)
            return rc;
        if (!(m.albedo.r >= 0 && m.albedo.g >= 0 && m.albedo.b >= 0) || mf_rgb_max(m.albedo) > 1.0f)
            return fail(p, k, "albedo must be in [0, 1]");
        /* Default: an ideal mirror-like metal (eta 0, k large is undefined;
         * use aluminium-like values). */
        m.eta = mf_rgb(1.66f, 0.88f, 0.52f);
        m.k = mf_rgb(9.22f, 6.27f, 4.84f);
        json_t *e = json_object_get(v, "eta"), *kk = json_object_get(v, "k");
        join(k, sizeof(k), path, "eta");
        if (e && (rc = get_rgb(p, k, e, &m.eta)) < 0)
            return rc;
        join(k, sizeof(k), path, "k");
        if (kk && (rc = get_rgb(p, k, kk, &m.k)) < 0)
            return rc;
        join(k, sizeof(k), path, "roughness");
        if ((rc = parse_roughness(p, k, json_object_get(v, "roughness"), &m)) < 0)
            return rc;
    } else if (strcmp(t, "dielectric") == 0) {
        static const char *const known[] = {"type", "ior", "roughness", NULL};
        check_keys(p, path, v, known);
        m.type = MF_MATERIAL_DIELECTRIC;
        double ior = 1.5;
        json_t *i = json_object_get(v, "ior");
        join(k, sizeof(k), path, "ior");
        if (i && (rc = get_number(p, k, i, &ior)) < 0)
            return rc;
        if (!(ior > 0.0) || ior == 1.0)
            return fail(p, k,
                        "ior must be positive and not 1 (index-matched surfaces are "
                        "invisible; leave them out)");
        m.ior = (float)ior;
        join(k, sizeof(k), path, "roughness");
        if ((rc = parse_roughness(p, k, json_object_get(v, "roughness"), &m)) < 0)
            return rc;
    } else {
        return fail(p, k,
                    "unknown material type \"%s\" (expected diffuse, conductor or dielectric)", t);
    }
    if ((rc = mf_scene_add_material(p->scene, &m)) < 0)
        return rc;
    json_object_set_new(p->material_names, name, json_integer(rc));
    return 0;
}

static int parse_materials(struct parser *p, json_t *v)
{
    if (v == NULL)
        return 0;
    if (!json_is_object(v))
        return fail(p, "materials", "expected an object of named materials");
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

static int parse_emission(struct parser *p, const char *key, json_t *v, struct mf_emission *e)
{
    memset(e, 0, sizeof(*e));
    if (v == NULL)
        return 0;
    int rc;
    if (json_is_object(v)) {
        static const char *const known[] = {"radiance", "two_sided", NULL};
        check_keys(p, key, v, known);
        json_t *r;
        if ((rc = require(p, key, v, "radiance", &r)) < 0)
            return rc;
        char k[320];
        join(k, sizeof(k), key, "radiance");
        if ((rc = get_rgb(p, k, r, &e->radiance)) < 0)
            return rc;
        json_t *ts = json_object_get(v, "two_sided");
        if (ts && !json_is_boolean(ts)) {
            join(k, sizeof(k), key, "two_sided");
            return fail(p, k, "expected true or false");
        }
        e->two_sided = ts && json_is_true(ts);
    } else if ((rc = get_rgb(p, key, v, &e->radiance)) < 0) {
        return fail(p, key, "expected [r, g, b] or {\"radiance\": [r, g, b], \"two_sided\": bool}");
    }
    if (!(e->radiance.r >= 0 && e->radiance.g >= 0 && e->radiance.b >= 0))
        return fail(p, key, "radiance must not be negative");
    return 0;
}

static int lookup_material(struct parser *p, const char *path, json_t *shape,
                           const struct mf_emission *e, uint32_t *out)
{
    char k[320];
    join(k, sizeof(k), path, "material");
    json_t *v = json_object_get(shape, "material");
    if (v == NULL) {
        if (mf_rgb_is_black(e->radiance))
            return fail(p, k, "required key is missing");
        /* A pure emitter reflects nothing. */
        struct mf_material black = {.type = MF_MATERIAL_DIFFUSE};
        int rc = mf_scene_add_material(p->scene, &black);
        if (rc < 0)
            return rc;
        *out = (uint32_t)rc;
        return 0;
    }
    const char *name = json_string_value(v);
    if (name == NULL)
        return fail(p, k, "expected the name of a material");
    json_t *idx = json_object_get(p->material_names, name);
    if (idx == NULL)
        return fail(p, k, "unknown material \"%s\" (define it under \"materials\")", name);
    *out = (uint32_t)json_integer_value(idx);
    return 0;
}

/* Transforms positions in place and adds them; checks they stay finite. */
static int add_transformed(struct parser *p, const char *path, struct mf_v3 *pos, size_t nv,
                           const uint32_t *idx, size_t nt, const struct mf_transform *t,
                           uint32_t material, const struct mf_emission *e)
{
    for (size_t i = 0; i < nv; i++) {
        pos[i] = mf_transform_point(t, pos[i]);
        if (!mf_v3_is_finite(pos[i]))
            return fail(p, path, "the transform makes vertex %zu non-finite", i);
    }
    size_t before = p->scene->degenerate_dropped;
    int rc = mf_scene_add_triangles(p->scene, pos, nv, idx, nt, material, e);
    if (rc == MF_EINVAL)
        return fail(p, path, "a triangle index is out of range");
    if (rc < 0)
        return rc;
    size_t dropped = p->scene->degenerate_dropped - before;
    if (dropped > 0)
        mf_log_warn("%s: %s: %zu zero-area triangle%s left out", p->file, path, dropped,
                    dropped == 1 ? "" : "s");
    return 0;
}

static int parse_quad(struct parser *p, const char *path, json_t *s, struct mf_v3 *pos,
                      uint32_t *idx)
{
    json_t *v;
    char k[320];
    int rc;
    if ((rc = require(p, path, s, "vertices", &v)) < 0)
        return rc;
    join(k, sizeof(k), path, "vertices");
    if (!json_is_array(v) || json_array_size(v) != 4)
        return fail(p, k, "expected four corners [[x, y, z], ...] in order around the quad");
    for (size_t i = 0; i < 4; i++) {
        char ki[340];
        snprintf(ki, sizeof(ki), "%s[%zu]", k, i);
        if ((rc = get_vec3(p, ki, json_array_get(v, i), &pos[i])) < 0)
            return rc;
    }
    static const uint32_t q[6] = {0, 1, 2, 0, 2, 3};
    memcpy(idx, q, sizeof(q));
    return 0;
}

/* Twelve triangles with normals facing out (or in, when inward is true). */
static int parse_box(struct parser *p, const char *path, json_t *s, struct mf_v3 *pos,
                     uint32_t *idx)
{
    json_t *lo_v, *hi_v;
    struct mf_v3 lo, hi;
    char k[320];
    int rc;
    if ((rc = require(p, path, s, "min", &lo_v)) < 0 ||
        (rc = require(p, path, s, "max", &hi_v)) < 0)
        return rc;
    join(k, sizeof(k), path, "min");
    if ((rc = get_vec3(p, k, lo_v, &lo)) < 0)
        return rc;
    join(k, sizeof(k), path, "max");
    if ((rc = get_vec3(p, k, hi_v, &hi)) < 0)
        return rc;
    if (!(hi.x > lo.x && hi.y > lo.y && hi.z > lo.z))
        return fail(p, k, "max must exceed min on every axis");
    for (int i = 0; i < 8; i++)
        pos[i] = mf_v3(i & 1 ? hi.x : lo.x, i & 2 ? hi.y : lo.y, i & 4 ? hi.z : lo.z);
    /* Counter-clockwise seen from outside. */
    static const uint32_t faces[36] = {0, 2, 3, 0, 3, 1, 4, 5, 7, 4, 7, 6, 0, 1, 5, 0, 5, 4,
                                       2, 6, 7, 2, 7, 3, 0, 4, 6, 0, 6, 2, 1, 3, 7, 1, 7, 5};
    memcpy(idx, faces, sizeof(faces));
    json_t *inward = json_object_get(s, "inward");
    if (inward && !json_is_boolean(inward)) {
        join(k, sizeof(k), path, "inward");
        return fail(p, k, "expected true or false");
    }
    if (inward && json_is_true(inward))
        for (int t = 0; t < 12; t++) {
            uint32_t tmp = idx[3 * t + 1];
            idx[3 * t + 1] = idx[3 * t + 2];
            idx[3 * t + 2] = tmp;
        }
    return 0;
}

static int parse_triangle_list(struct parser *p, const char *path, json_t *s, struct mf_v3 **pos,
                               size_t *nv, uint32_t **idx, size_t *nt)
{
    json_t *pv, *iv;
    char k[320];
    int rc;
    if ((rc = require(p, path, s, "positions", &pv)) < 0 ||
        (rc = require(p, path, s, "indices", &iv)) < 0)
        return rc;
    join(k, sizeof(k), path, "positions");
    if (!json_is_array(pv) || json_array_size(pv) == 0)
        return fail(p, k, "expected a non-empty list of [x, y, z]");
    *nv = json_array_size(pv);
    join(k, sizeof(k), path, "indices");
    if (!json_is_array(iv) || json_array_size(iv) == 0)
        return fail(p, k, "expected a non-empty list of [i, j, k]");
    *nt = json_array_size(iv);
    *pos = malloc(*nv * sizeof(**pos));
    *idx = malloc(*nt * 3 * sizeof(**idx));
    if (*pos == NULL || *idx == NULL)
        return MF_ENOMEM;
    for (size_t i = 0; i < *nv; i++) {
        snprintf(k, sizeof(k), "%s.positions[%zu]", path, i);
        if ((rc = get_vec3(p, k, json_array_get(pv, i), &(*pos)[i])) < 0)
            return rc;
    }
    for (size_t i = 0; i < *nt; i++) {
        json_t *t = json_array_get(iv, i);
        snprintf(k, sizeof(k), "%s.indices[%zu]", path, i);
        if (!json_is_array(t) || json_array_size(t) != 3)
            return fail(p, k, "expected three vertex indices");
        for (size_t c = 0; c < 3; c++) {
            json_t *e = json_array_get(t, c);
            if (!json_is_integer(e) || json_integer_value(e) < 0 ||
                (size_t)json_integer_value(e) >= *nv)
                return fail(p, k, "expected indices between 0 and %zu", *nv - 1);
            (*idx)[3 * i + c] = (uint32_t)json_integer_value(e);
        }
    }
    return 0;
}

static int parse_sphere(struct parser *p, const char *path, json_t *s, const struct mf_transform *t,
                        uint32_t material, const struct mf_emission *e)
{
    json_t *cv, *rv;
    struct mf_v3 c;
    double r, scale;
    char k[320];
    int rc;
    if ((rc = require(p, path, s, "center", &cv)) < 0 ||
        (rc = require(p, path, s, "radius", &rv)) < 0)
        return rc;
    join(k, sizeof(k), path, "center");
    if ((rc = get_vec3(p, k, cv, &c)) < 0)
        return rc;
    join(k, sizeof(k), path, "radius");
    if ((rc = get_number(p, k, rv, &r)) < 0)
        return rc;
    if (!(r > 0.0))
        return fail(p, k, "expected a positive radius");
    if (!mf_transform_uniform_scale(t, &scale))
        return fail(p, path, "spheres accept only rotations, translations and uniform scales");
    c = mf_transform_point(t, c);
    float radius = (float)(r * scale);
    if (!mf_v3_is_finite(c) || !(radius > 0.0f) || !isfinite(radius))
        return fail(p, path, "the transform makes the sphere degenerate or non-finite");
    return mf_scene_add_sphere(p->scene, c, radius, material, e);
}

static int parse_shape(struct parser *p, size_t index, json_t *s, const struct mf_transform *world)
{
    char path[64], k[320];
    snprintf(path, sizeof(path), "shapes[%zu]", index);
    if (!json_is_object(s))
        return fail(p, path, "expected an object");
    static const char *const known[] = {"type", "material", "emission", "transform", "vertices",
                                        "min",  "max",      "inward",   "positions", "indices",
                                        "file", "center",   "radius",   NULL};
    check_keys(p, path, s, known);
    json_t *type;
    int rc;
    if ((rc = require(p, path, s, "type", &type)) < 0)
        return rc;
    struct mf_emission e;
    join(k, sizeof(k), path, "emission");
    if ((rc = parse_emission(p, k, json_object_get(s, "emission"), &e)) < 0)
        return rc;
    uint32_t mat = 0;
    if ((rc = lookup_material(p, path, s, &e, &mat)) < 0)
        return rc;
    struct mf_transform local, t;
    join(k, sizeof(k), path, "transform");
    if ((rc = parse_transform(p, k, json_object_get(s, "transform"), &local)) < 0)
        return rc;
    t = mf_transform_mul(world, &local);
    const char *ty = json_string_value(type);
    join(k, sizeof(k), path, "type");
    if (ty == NULL)
        return fail(p, k, "expected a string");
    if (strcmp(ty, "sphere") == 0)
        return parse_sphere(p, path, s, &t, mat, &e);
    struct mf_v3 fixed_pos[8], *pos = fixed_pos;
    uint32_t fixed_idx[36], *idx = fixed_idx;
    size_t nv = 0, nt = 0;
    struct mf_mesh mesh = {0};
    if (strcmp(ty, "quad") == 0) {
        rc = parse_quad(p, path, s, pos, idx);
        nv = 4;
        nt = 2;
    } else if (strcmp(ty, "box") == 0) {
        rc = parse_box(p, path, s, pos, idx);
        nv = 8;
        nt = 12;
    } else if (strcmp(ty, "triangles") == 0) {
        pos = NULL;
        idx = NULL;
        rc = parse_triangle_list(p, path, s, &pos, &nv, &idx, &nt);
    } else if (strcmp(ty, "mesh") == 0) {
        json_t *f;
        if ((rc = require(p, path, s, "file", &f)) < 0)
            return rc;
        join(k, sizeof(k), path, "file");
        if (json_string_value(f) == NULL)
            return fail(p, k, "expected a file name");
        char full[4096], why[600];
        if (mf_path_resolve_inside(p->base_dir, json_string_value(f), p->root, full, sizeof(full)) <
            0)
            return fail(p, k, "\"%.300s\" is not one of the scene's files", json_string_value(f));
        if ((rc = mf_mesh_import(&mesh, full, why, sizeof(why))) < 0)
            return fail(p, k, "%s", why);
        if (mf_scene_add_file(p->scene, full) < 0) {
            mf_mesh_close(&mesh);
            return fail(p, k, "out of memory");
        }
        pos = mesh.positions;
        idx = mesh.indices;
        nv = mesh.vertex_count;
        nt = mesh.triangle_count;
    } else {
        return fail(
            p, k, "unknown shape type \"%s\" (expected quad, box, triangles, mesh or sphere)", ty);
    }
    if (rc == 0)
        rc = add_transformed(p, path, pos, nv, idx, nt, &t, mat, &e);
    if (pos != fixed_pos)
        free(pos);
    if (idx != fixed_idx)
        free(idx);
    return rc;
}

static int parse_shapes(struct parser *p, json_t *v, const struct mf_transform *world)
{
    if (v == NULL)
        return 0;
    if (!json_is_array(v))
        return fail(p, "shapes", "expected a list of shapes");
    for (size_t i = 0; i < json_array_size(v); i++) {
        int rc = parse_shape(p, i, json_array_get(v, i), world);
        if (rc < 0)
            return rc;
    }
    return 0;
}

static int parse_point_light(struct parser *p, const char *path, json_t *l,
                             const struct mf_transform *world)
{
    static const char *const known[] = {"type", "position", "intensity", NULL};
    check_keys(p, path, l, known);
    char k[320];
    json_t *pos, *inten;
    struct mf_v3 at;
    struct mf_rgb in;
    int rc;
    if ((rc = require(p, path, l, "position", &pos)) < 0 ||
        (rc = require(p, path, l, "intensity", &inten)) < 0)
        return rc;
    join(k, sizeof(k), path, "position");
    if ((rc = get_vec3(p, k, pos, &at)) < 0)
        return rc;
    join(k, sizeof(k), path, "intensity");
    if ((rc = get_rgb(p, k, inten, &in)) < 0)
        return rc;
    if (!(in.r >= 0 && in.g >= 0 && in.b >= 0))
        return fail(p, k, "intensity must not be negative");
    at = mf_transform_point(world, at);
    if (!mf_v3_is_finite(at))
        return fail(p, path, "the transform makes the position non-finite");
    return mf_scene_add_point_light(p->scene, at, in);
}

/* An optional non-negative colour under key (default: def). */
static int get_colour(struct parser *p, const char *path, json_t *l, const char *key,
                      struct mf_rgb def, struct mf_rgb *out)
{
    char k[320];
    json_t *v = json_object_get(l, key);
    *out = def;
    join(k, sizeof(k), path, key);
    int rc = v ? get_rgb(p, k, v, out) : 0;
    if (rc == 0 && !(out->r >= 0 && out->g >= 0 && out->b >= 0))
        return fail(p, k, "must not be negative");
    return rc;
}

/* An environment's image: *map, or (every pixel the same) *map NULL and
 * *radiance multiplied by that value. */
static int read_envmap(struct parser *p, const char *path, json_t *file, struct mf_envmap **map,
                       struct mf_rgb *radiance)
{
    char k[320], full[4096], why[700];
    join(k, sizeof(k), path, "file");
    if (json_string_value(file) == NULL)
        return fail(p, k, "expected a file name");
    if (mf_path_resolve_inside(p->base_dir, json_string_value(file), p->root, full, sizeof(full)) <
        0)
        return fail(p, k, "\"%.300s\" is not one of the scene's files", json_string_value(file));
    char where[4400];
    snprintf(where, sizeof(where), "%s: %s", p->file, k);
    struct mf_rgb c;
    int rc = mf_envmap_read_for_scene(p->scene, full, where, map, &c, why, sizeof(why));
    if (rc == MF_ENOMEM)
        return rc;
    if (rc < 0)
        return fail(p, k, "%s", why);
    if (rc == 1)
        *radiance = mf_rgb_mul(*radiance, c);
    return 0;
}

static int parse_environment(struct parser *p, const char *path, json_t *l,
                             const struct mf_transform *world)
{
    static const char *const known[] = {"type", "radiance", "file", "transform", NULL};
    check_keys(p, path, l, known);
    char k[320];
    struct mf_rgb radiance;
    struct mf_transform local, t;
    struct mf_frame frame;
    int rc;
    if ((rc = get_colour(p, path, l, "radiance", mf_rgb(1, 1, 1), &radiance)) < 0)
        return rc;
    join(k, sizeof(k), path, "transform");
    if ((rc = parse_transform(p, k, json_object_get(l, "transform"), &local)) < 0)
        return rc;
    t = mf_transform_mul(world, &local);
    if (!mf_transform_frame(&t, &frame))
        return fail(p, k, "an environment accepts only rotations and uniform scales");
    struct mf_envmap *map = NULL;
    json_t *file = json_object_get(l, "file");
    if (file && (rc = read_envmap(p, path, file, &map, &radiance)) < 0)
        return rc;
    return mf_scene_add_infinite_light(p->scene, radiance, &frame, map);
}

static int parse_distant(struct parser *p, const char *path, json_t *l,
                         const struct mf_transform *world)
{
    static const char *const known[] = {"type", "direction", "irradiance", NULL};
    check_keys(p, path, l, known);
    char k[320];
    json_t *dir;
    struct mf_v3 d;
    struct mf_rgb e;
    int rc;
    if ((rc = require(p, path, l, "direction", &dir)) < 0 ||
        (rc = get_colour(p, path, l, "irradiance", mf_rgb(1, 1, 1), &e)) < 0)
        return rc;
    join(k, sizeof(k), path, "direction");
    if ((rc = get_vec3(p, k, dir, &d)) < 0)
        return rc;
    d = mf_transform_vector(world, d);
    if (!(mf_v3_length(d) > 0.0f) || !mf_v3_is_finite(d))
        return fail(p, k, "expected a non-zero direction (after the transform)");
    return mf_scene_add_distant_light(p->scene, mf_v3_neg(d), e);
}

static int parse_lights(struct parser *p, json_t *v, const struct mf_transform *world)
{
    if (v == NULL)
        return 0;
    if (!json_is_array(v))
        return fail(p, "lights", "expected a list of lights");
    for (size_t i = 0; i < json_array_size(v); i++) {
        char path[64], k[320];
        snprintf(path, sizeof(path), "lights[%zu]", i);
        json_t *l = json_array_get(v, i), *type;
        int rc;
        if (!json_is_object(l))
            return fail(p, path, "expected an object");
        if ((rc = require(p, path, l, "type", &type)) < 0)
            return rc;
        join(k, sizeof(k), path, "type");
        const char *name = json_string_value(type) ? json_string_value(type) : "";
        if (strcmp(name, "point") == 0)
            rc = parse_point_light(p, path, l, world);
        else if (strcmp(name, "environment") == 0)
            rc = parse_environment(p, path, l, world);
        else if (strcmp(name, "distant") == 0)
            rc = parse_distant(p, path, l, world);
        else
            return fail(p, k,
                        "unknown light type (expected \"point\", \"environment\" or "
                        "\"distant\"; area lights are shapes with \"emission\")");
        if (rc == MF_EINVAL)
            return fail(p, path, "at most %d environment lights", MF_SCENE_MAX_ENV);
        if (rc < 0)
            return rc;
    }
    return 0;
}

static int parse_camera(struct parser *p, json_t *v, const struct mf_transform *world)
{
    int rc;
    if (v == NULL)
        return fail(p, "camera", "required key is missing");
    if (!json_is_object(v))
        return fail(p, "camera", "expected an object");
    static const char *const known[] = {"position", "look_at", "up", "fov", "resolution", NULL};
    check_keys(p, "camera", v, known);
    json_t *pos, *at, *fov, *res, *up = json_object_get(v, "up");
    if ((rc = require(p, "camera", v, "position", &pos)) < 0 ||
        (rc = require(p, "camera", v, "look_at", &at)) < 0 ||
        (rc = require(p, "camera", v, "fov", &fov)) < 0 ||
        (rc = require(p, "camera", v, "resolution", &res)) < 0)
        return rc;
    struct mf_v3 o, l, u = mf_v3(0, 1, 0);
    double f;
    if ((rc = get_vec3(p, "camera.position", pos, &o)) < 0 ||
        (rc = get_vec3(p, "camera.look_at", at, &l)) < 0 ||
        (up && (rc = get_vec3(p, "camera.up", up, &u)) < 0) ||
        (rc = get_number(p, "camera.fov", fov, &f)) < 0)
        return rc;
    if (!json_is_array(res) || json_array_size(res) != 2 ||
        !json_is_integer(json_array_get(res, 0)) || !json_is_integer(json_array_get(res, 1)))
        return fail(p, "camera.resolution", "expected [width, height] in pixels");
    json_int_t w = json_integer_value(json_array_get(res, 0));
    json_int_t h = json_integer_value(json_array_get(res, 1));
    if (w <= 0 || h <= 0 || w > 32768 || h > 32768)
        return fail(p, "camera.resolution", "width and height must be between 1 and 32768");
    if (!(f > 0.0 && f < 180.0))
        return fail(p, "camera.fov", "expected a vertical field of view in (0, 180) degrees");
    o = mf_transform_point(world, o);
    l = mf_transform_point(world, l);
    u = mf_transform_vector(world, u);
    if (mf_camera_init(&p->scene->camera, o, l, u, (float)f, (int)w, (int)h) < 0)
        return fail(p, "camera", "position equals look_at, or up is parallel to the view");
    return 0;
}

static int parse_int_in(struct parser *p, const char *key, json_t *v, int lo, int hi, int *out)
{
    if (v == NULL)
        return 0;
    if (!json_is_integer(v) || json_integer_value(v) < lo || json_integer_value(v) > hi)
        return fail(p, key, "expected an integer between %d and %d", lo, hi);
    *out = (int)json_integer_value(v);
    return 0;
}

static int parse_integrator(struct parser *p, json_t *v)
{
    if (v == NULL)
        return 0;
    if (!json_is_object(v))
        return fail(p, "integrator", "expected an object");
    static const char *const known[] = {"max_depth", "rr_depth", NULL};
    check_keys(p, "integrator", v, known);
    struct mf_integrator_settings *s = &p->scene->integrator;
    int rc = parse_int_in(p, "integrator.max_depth", json_object_get(v, "max_depth"), 0, 4096,
                          &s->max_depth);
    if (rc < 0)
        return rc;
    return parse_int_in(p, "integrator.rr_depth", json_object_get(v, "rr_depth"), 0, 1 << 30,
                        &s->rr_depth);
}

static int parse_root(struct parser *p, json_t *root)
{
    if (!json_is_object(root))
        return fail(p, "(top level)", "expected an object");
    static const char *const known[] = {"camera", "integrator", "materials", "shapes",
                                        "lights", "transform",  NULL};
    check_keys(p, "", root, known);
    struct mf_transform world;
    int rc;
    if ((rc = parse_transform(p, "transform", json_object_get(root, "transform"), &world)) < 0 ||
        (rc = parse_camera(p, json_object_get(root, "camera"), &world)) < 0 ||
        (rc = parse_integrator(p, json_object_get(root, "integrator"))) < 0 ||
        (rc = parse_materials(p, json_object_get(root, "materials"))) < 0 ||
        (rc = parse_shapes(p, json_object_get(root, "shapes"), &world)) < 0 ||
        (rc = parse_lights(p, json_object_get(root, "lights"), &world)) < 0)
        return rc;
    char why[400];
    if ((rc = mf_scene_finalize(p->scene, why, sizeof(why))) < 0)
        return rc == MF_ESCENE ? fail(p, "shapes", "%s", why) : rc;
    if (p->scene->light_count == 0)
        mf_log_warn("%s: the scene has no emitters; the image will be black", p->file);
    return 0;
}

static int parse_json(struct mf_scene **out, json_t *root, const char *name, const char *base_dir,
                      const char *confine, char *err, size_t err_size)
{
    struct parser p = {
        .file = name, .base_dir = base_dir, .root = confine, .err = err, .err_size = err_size};
    int rc = mf_scene_create(&p.scene);
    if (rc < 0)
        return rc;
    p.material_names = json_object();
    if (p.material_names == NULL) {
        mf_scene_destroy(p.scene);
        return MF_ENOMEM;
    }
    rc = parse_root(&p, root);
    json_decref(p.material_names);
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
