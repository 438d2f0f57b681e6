/* The JSON scene format's shapes: quads, boxes, triangle lists, mesh files
 * and spheres, with their emission (docs/scene-format.md). */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/error.h"
#include "base/log.h"
#include "base/path.h"
#include "render/json_parse.h"
#include "render/mesh_import.h"

static int parse_emission(struct mf_json_parser *p, const char *key, json_t *v,
                          struct mf_emission *e)
{
    memset(e, 0, sizeof(*e));
    if (v == NULL)
        return 0;
    int rc;
    if (json_is_object(v)) {
        static const char *const known[] = {"radiance", "two_sided", NULL};
        mf_json_check_keys(p, key, v, known);
        json_t *r;
        if ((rc = mf_json_require(p, key, v, "radiance", &r)) < 0)
            return rc;
        char k[320];
        mf_json_join(k, sizeof(k), key, "radiance");
        if ((rc = mf_json_rgb(p, k, r, &e->radiance)) < 0)
            return rc;
        json_t *ts = json_object_get(v, "two_sided");
        if (ts && !json_is_boolean(ts)) {
            mf_json_join(k, sizeof(k), key, "two_sided");
            return mf_json_fail(p, k, "expected true or false");
        }
        e->two_sided = ts && json_is_true(ts);
    } else if ((rc = mf_json_rgb(p, key, v, &e->radiance)) < 0) {
        return mf_json_fail(p, key,
                            "expected [r, g, b] or {\"radiance\": [r, g, b], \"two_sided\": bool}");
    }
    if (!(e->radiance.r >= 0 && e->radiance.g >= 0 && e->radiance.b >= 0))
        return mf_json_fail(p, key, "radiance must not be negative");
    return 0;
}

static int lookup_material(struct mf_json_parser *p, const char *path, json_t *shape,
                           const struct mf_emission *e, uint32_t *out)
{
    char k[320];
    mf_json_join(k, sizeof(k), path, "material");
    json_t *v = json_object_get(shape, "material");
    if (v == NULL) {
        if (mf_rgb_is_black(e->radiance))
            return mf_json_fail(p, k, "required key is missing");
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
        return mf_json_fail(p, k, "expected the name of a material");
    json_t *idx = json_object_get(p->material_names, name);
    if (idx == NULL)
        return mf_json_fail(p, k, "unknown material \"%s\" (define it under \"materials\")", name);
    *out = (uint32_t)json_integer_value(idx);
    return 0;
}

/* A shape's triangles as they are read: fixed arrays for quads and boxes,
 * allocated ones for triangle lists, a mesh file's own. */
struct geometry {
    struct mf_v3 *pos, *normals;
    float *uvs;
    uint32_t *idx;
    size_t nv, nt;
    struct mf_v3 fixed_pos[8];
    uint32_t fixed_idx[36];
    float fixed_uvs[8];
    struct mf_mesh mesh; /* a mesh file's arrays, owned */
};

static void geometry_close(struct geometry *g)
{
    if (g->pos != g->fixed_pos && g->pos != g->mesh.positions)
        free(g->pos);
    if (g->idx != g->fixed_idx && g->idx != g->mesh.indices)
        free(g->idx);
    if (g->normals != g->mesh.normals)
        free(g->normals);
    if (g->uvs != g->fixed_uvs && g->uvs != g->mesh.uvs)
        free(g->uvs);
    mf_mesh_close(&g->mesh);
}

/* Transforms positions and normals in place, winds the triangles to face
 * their normals when there are any (pbrt-v4's rule, so that a mesh file
 * means the same here as in a pbrt-v4 scene), and adds them; checks that
 * the positions stay finite. */
static int add_transformed(struct mf_json_parser *p, const char *path, struct geometry *g,
                           const struct mf_transform *t, uint32_t material,
                           const struct mf_emission *e)
{
    for (size_t i = 0; i < g->nv; i++) {
        g->pos[i] = mf_transform_point(t, g->pos[i]);
        if (!mf_v3_is_finite(g->pos[i]))
            return mf_json_fail(p, path, "the transform makes vertex %zu non-finite", i);
    }
    if (g->normals && mf_loader_normals(t, g->normals, g->nv) < 0)
        return mf_json_fail(p, path, "the transform is singular");
    if (g->normals)
        mf_loader_orient(g->pos, g->nv, g->idx, g->nt, g->normals, 0);
    size_t before = p->scene->degenerate_dropped;
    struct mf_scene_mesh m = {.positions = g->pos,
                              .normals = g->normals,
                              .uvs = g->uvs,
                              .vertex_count = g->nv,
                              .indices = g->idx,
                              .triangle_count = g->nt};
    int rc = mf_scene_add_mesh(p->scene, &m, material, e);
    if (rc == MF_EINVAL)
        return mf_json_fail(p, path, "a triangle index is out of range");
    if (rc < 0)
        return rc;
    size_t dropped = p->scene->degenerate_dropped - before;
    if (dropped > 0)
        mf_log_warn("%s: %s: %zu zero-area triangle%s left out", p->file, path, dropped,
                    dropped == 1 ? "" : "s");
    return 0;
}

/* Four corners; (u, v) runs from (0, 0) at the first to (1, 1) at the
 * third. */
static int parse_quad(struct mf_json_parser *p, const char *path, json_t *s, struct mf_v3 *pos,
                      uint32_t *idx, float *uvs)
{
    json_t *v;
    char k[320];
    int rc;
    if ((rc = mf_json_require(p, path, s, "vertices", &v)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "vertices");
    if (!json_is_array(v) || json_array_size(v) != 4)
        return mf_json_fail(p, k,
                            "expected four corners [[x, y, z], ...] in order around the quad");
    for (size_t i = 0; i < 4; i++) {
        char ki[340];
        snprintf(ki, sizeof(ki), "%s[%zu]", k, i);
        if ((rc = mf_json_vec3(p, ki, json_array_get(v, i), &pos[i])) < 0)
            return rc;
    }
    static const uint32_t q[6] = {0, 1, 2, 0, 2, 3};
    static const float uv[8] = {0, 0, 1, 0, 1, 1, 0, 1};
    memcpy(idx, q, sizeof(q));
    memcpy(uvs, uv, sizeof(uv));
    return 0;
}

/* Twelve triangles with normals facing out (or in, when inward is true). */
static int parse_box(struct mf_json_parser *p, const char *path, json_t *s, struct mf_v3 *pos,
                     uint32_t *idx)
{
    json_t *lo_v, *hi_v;
    struct mf_v3 lo, hi;
    char k[320];
    int rc;
    if ((rc = mf_json_require(p, path, s, "min", &lo_v)) < 0 ||
        (rc = mf_json_require(p, path, s, "max", &hi_v)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "min");
    if ((rc = mf_json_vec3(p, k, lo_v, &lo)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "max");
    if ((rc = mf_json_vec3(p, k, hi_v, &hi)) < 0)
        return rc;
    if (!(hi.x > lo.x && hi.y > lo.y && hi.z > lo.z))
        return mf_json_fail(p, k, "max must exceed min on every axis");
    for (int i = 0; i < 8; i++)
        pos[i] = mf_v3(i & 1 ? hi.x : lo.x, i & 2 ? hi.y : lo.y, i & 4 ? hi.z : lo.z);
    /* Counter-clockwise seen from outside. */
    static const uint32_t faces[36] = {0, 2, 3, 0, 3, 1, 4, 5, 7, 4, 7, 6, 0, 1, 5, 0, 5, 4,
                                       2, 6, 7, 2, 7, 3, 0, 4, 6, 0, 6, 2, 1, 3, 7, 1, 7, 5};
    memcpy(idx, faces, sizeof(faces));
    json_t *inward = json_object_get(s, "inward");
    if (inward && !json_is_boolean(inward)) {
        mf_json_join(k, sizeof(k), path, "inward");
        return mf_json_fail(p, k, "expected true or false");
    }
    if (inward && json_is_true(inward))
        for (int t = 0; t < 12; t++) {
            uint32_t tmp = idx[3 * t + 1];
            idx[3 * t + 1] = idx[3 * t + 2];
            idx[3 * t + 2] = tmp;
        }
    return 0;
}

static int parse_triangle_list(struct mf_json_parser *p, const char *path, json_t *s,
                               struct mf_v3 **pos, size_t *nv, uint32_t **idx, size_t *nt)
{
    json_t *pv, *iv;
    char k[320];
    int rc;
    if ((rc = mf_json_require(p, path, s, "positions", &pv)) < 0 ||
        (rc = mf_json_require(p, path, s, "indices", &iv)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "positions");
    if (!json_is_array(pv) || json_array_size(pv) == 0)
        return mf_json_fail(p, k, "expected a non-empty list of [x, y, z]");
    *nv = json_array_size(pv);
    mf_json_join(k, sizeof(k), path, "indices");
    if (!json_is_array(iv) || json_array_size(iv) == 0)
        return mf_json_fail(p, k, "expected a non-empty list of [i, j, k]");
    *nt = json_array_size(iv);
    *pos = malloc(*nv * sizeof(**pos));
    *idx = malloc(*nt * 3 * sizeof(**idx));
    if (*pos == NULL || *idx == NULL)
        return MF_ENOMEM;
    for (size_t i = 0; i < *nv; i++) {
        snprintf(k, sizeof(k), "%s.positions[%zu]", path, i);
        if ((rc = mf_json_vec3(p, k, json_array_get(pv, i), &(*pos)[i])) < 0)
            return rc;
    }
    for (size_t i = 0; i < *nt; i++) {
        json_t *t = json_array_get(iv, i);
        snprintf(k, sizeof(k), "%s.indices[%zu]", path, i);
        if (!json_is_array(t) || json_array_size(t) != 3)
            return mf_json_fail(p, k, "expected three vertex indices");
        for (size_t c = 0; c < 3; c++) {
            json_t *e = json_array_get(t, c);
            if (!json_is_integer(e) || json_integer_value(e) < 0 ||
                (size_t)json_integer_value(e) >= *nv)
                return mf_json_fail(p, k, "expected indices between 0 and %zu", *nv - 1);
            (*idx)[3 * i + c] = (uint32_t)json_integer_value(e);
        }
    }
    return 0;
}

/* An optional list of one value a vertex, each `width` numbers ([x, y, z]
 * or [u, v]), into a new array (NULL when the key is absent). */
static int vertex_values(struct mf_json_parser *p, const char *path, json_t *s, const char *key,
                         size_t nv, size_t width, float **out)
{
    json_t *v = json_object_get(s, key);
    char k[320];
    mf_json_join(k, sizeof(k), path, key);
    *out = NULL;
    if (v == NULL)
        return 0;
    if (!json_is_array(v) || json_array_size(v) != nv)
        return mf_json_fail(p, k, "expected one %s a position (%zu)",
                            width == 3 ? "[x, y, z]" : "[u, v]", nv);
    if ((*out = malloc(nv * width * sizeof(float))) == NULL)
        return MF_ENOMEM;
    for (size_t i = 0; i < nv; i++) {
        json_t *e = json_array_get(v, i);
        char ki[340];
        snprintf(ki, sizeof(ki), "%s[%zu]", k, i);
        if (!json_is_array(e) || json_array_size(e) != width)
            return mf_json_fail(p, ki, "expected %zu numbers", width);
        for (size_t c = 0; c < width; c++) {
            double d;
            int rc = mf_json_number(p, ki, json_array_get(e, c), &d);
            if (rc < 0)
                return rc;
            if (fabs(d) > 1e30)
                return mf_json_fail(p, ki, "number out of range for single precision");
            (*out)[width * i + c] = (float)d;
        }
    }
    return 0;
}

/* A triangle list's optional shading normals and UVs. */
static int parse_attributes(struct mf_json_parser *p, const char *path, json_t *s,
                            struct geometry *g)
{
    float *n;
    int rc = vertex_values(p, path, s, "normals", g->nv, 3, &n);
    g->normals = (struct mf_v3 *)n;
    return rc < 0 ? rc : vertex_values(p, path, s, "uvs", g->nv, 2, &g->uvs);
}

static int parse_mesh_file(struct mf_json_parser *p, const char *path, json_t *s,
                           struct geometry *g)
{
    json_t *f;
    char k[320], full[4096], why[600];
    int rc;
    if ((rc = mf_json_require(p, path, s, "file", &f)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "file");
    if (json_string_value(f) == NULL)
        return mf_json_fail(p, k, "expected a file name");
    if (mf_path_resolve_inside(p->base_dir, json_string_value(f), p->root, full, sizeof(full)) < 0)
        return mf_json_fail(p, k, "\"%.300s\" is not one of the scene's files",
                            json_string_value(f));
    if ((rc = mf_mesh_import(&g->mesh, full, why, sizeof(why))) < 0)
        return mf_json_fail(p, k, "%s", why);
    if (mf_scene_add_file(p->scene, full) < 0)
        return mf_json_fail(p, k, "out of memory");
    g->pos = g->mesh.positions;
    g->idx = g->mesh.indices;
    g->normals = g->mesh.normals;
    g->uvs = g->mesh.uvs;
    g->nv = g->mesh.vertex_count;
    g->nt = g->mesh.triangle_count;
    return 0;
}

static int parse_sphere(struct mf_json_parser *p, const char *path, json_t *s,
                        const struct mf_transform *t, uint32_t material,
                        const struct mf_emission *e)
{
    json_t *cv, *rv;
    struct mf_v3 c;
    double r, scale;
    char k[320];
    int rc;
    if ((rc = mf_json_require(p, path, s, "center", &cv)) < 0 ||
        (rc = mf_json_require(p, path, s, "radius", &rv)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "center");
    if ((rc = mf_json_vec3(p, k, cv, &c)) < 0)
        return rc;
    mf_json_join(k, sizeof(k), path, "radius");
    if ((rc = mf_json_number(p, k, rv, &r)) < 0)
        return rc;
    if (!(r > 0.0))
        return mf_json_fail(p, k, "expected a positive radius");
    if (!mf_transform_uniform_scale(t, &scale))
        return mf_json_fail(p, path,
                            "spheres accept only rotations, translations and uniform scales");
    c = mf_transform_point(t, c);
    float radius = (float)(r * scale);
    if (!mf_v3_is_finite(c) || !(radius > 0.0f) || !isfinite(radius))
        return mf_json_fail(p, path, "the transform makes the sphere degenerate or non-finite");
    return mf_scene_add_sphere(p->scene, c, radius, material, e);
}

static int parse_shape(struct mf_json_parser *p, size_t index, json_t *s,
                       const struct mf_transform *world)
{
    char path[64], k[320];
    snprintf(path, sizeof(path), "shapes[%zu]", index);
    if (!json_is_object(s))
        return mf_json_fail(p, path, "expected an object");
    static const char *const known[] = {
        "type",      "material", "emission", "transform", "vertices", "min",    "max",    "inward",
        "positions", "indices",  "normals",  "uvs",       "file",     "center", "radius", NULL};
    mf_json_check_keys(p, path, s, known);
    json_t *type;
    int rc;
    if ((rc = mf_json_require(p, path, s, "type", &type)) < 0)
        return rc;
    struct mf_emission e;
    mf_json_join(k, sizeof(k), path, "emission");
    if ((rc = parse_emission(p, k, json_object_get(s, "emission"), &e)) < 0)
        return rc;
    uint32_t mat = 0;
    if ((rc = lookup_material(p, path, s, &e, &mat)) < 0)
        return rc;
    struct mf_transform local, t;
    mf_json_join(k, sizeof(k), path, "transform");
    if ((rc = mf_json_transform(p, k, json_object_get(s, "transform"), &local)) < 0)
        return rc;
    t = mf_transform_mul(world, &local);
    const char *ty = json_string_value(type);
    mf_json_join(k, sizeof(k), path, "type");
    if (ty == NULL)
        return mf_json_fail(p, k, "expected a string");
    if (strcmp(ty, "sphere") == 0)
        return parse_sphere(p, path, s, &t, mat, &e);
    struct geometry g;
    memset(&g, 0, sizeof(g));
    g.pos = g.fixed_pos;
    g.idx = g.fixed_idx;
    if (strcmp(ty, "quad") == 0) {
        g.uvs = g.fixed_uvs;
        rc = parse_quad(p, path, s, g.pos, g.idx, g.uvs);
        g.nv = 4;
        g.nt = 2;
    } else if (strcmp(ty, "box") == 0) {
        rc = parse_box(p, path, s, g.pos, g.idx);
        g.nv = 8;
        g.nt = 12;
    } else if (strcmp(ty, "triangles") == 0) {
        g.pos = NULL;
        g.idx = NULL;
        rc = parse_triangle_list(p, path, s, &g.pos, &g.nv, &g.idx, &g.nt);
        if (rc == 0)
            rc = parse_attributes(p, path, s, &g);
    } else if (strcmp(ty, "mesh") == 0) {
        rc = parse_mesh_file(p, path, s, &g);
    } else {
        return mf_json_fail(
            p, k, "unknown shape type \"%s\" (expected quad, box, triangles, mesh or sphere)", ty);
    }
    if (rc == 0)
        rc = add_transformed(p, path, &g, &t, mat, &e);
    geometry_close(&g);
    return rc;
}

int mf_json_shapes(struct mf_json_parser *p, json_t *v, const struct mf_transform *world)
{
    if (v == NULL)
        return 0;
    if (!json_is_array(v))
        return mf_json_fail(p, "shapes", "expected a list of shapes");
    for (size_t i = 0; i < json_array_size(v); i++) {
        int rc = parse_shape(p, i, json_array_get(v, i), world);
        if (rc < 0)
            return rc;
    }
    return 0;
}
