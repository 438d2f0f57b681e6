/* pbrt-v4 shapes and area lights: Shape (trianglemesh, plymesh, sphere,
 * disk) and AreaLightSource, with their orientation rule. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "base/array.h"
#include "base/error.h"
#include "base/log.h"
#include "render/mesh_import.h"
#include "render/pbrt_parse.h"

static double det3(const struct mf_transform *t)
{
    const double(*m)[4] = t->m;
    return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) -
           m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
           m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
}

static const struct mf_emission *current_emission(const struct mf_pbrt_parser *p)
{
    return p->gs.has_area ? &p->gs.area : NULL;
}

/* pbrt-v4's "power" P on an area light: every shape gets its own light
 * (each triangle of a mesh is one), emitting P: radiance L P / (pi A sides)
 * for a shape of area A. */
static struct mf_emission powered(const struct mf_pbrt_parser *p, double area)
{
    struct mf_emission e = p->gs.area;
    double k = M_PI * area * (e.two_sided ? 2.0 : 1.0);
    e.radiance = mf_rgb_scale(e.radiance, (float)(p->gs.area_power / k));
    return e;
}

/* Triangle by triangle, each with the radiance its area gives it. */
static int add_powered_triangles(struct mf_pbrt_parser *p, const struct mf_v3 *pos, size_t nv,
                                 const uint32_t *idx, size_t nt)
{
    for (size_t i = 0; i < nt; i++) {
        /* Each triangle alone, so that its three corners are all it copies. */
        const uint32_t *t = idx + 3 * i, corner[3] = {0, 1, 2};
        if (t[0] >= nv || t[1] >= nv || t[2] >= nv)
            return MF_EINVAL;
        struct mf_v3 v[3] = {pos[t[0]], pos[t[1]], pos[t[2]]};
        double area =
            0.5 * (double)mf_v3_length(mf_v3_cross(mf_v3_sub(v[1], v[0]), mf_v3_sub(v[2], v[0])));
        struct mf_emission e = powered(p, area);
        int rc = mf_scene_add_triangles(p->scene, v, 3, corner, 1, (uint32_t)p->gs.material,
                                        area > 0.0 ? &e : NULL);
        if (rc < 0)
            return rc;
    }
    return 0;
}

/* Adds a mesh in object space; transforms positions and normals (both
 * changed in place). normals and uvs may be NULL. */
static int add_mesh(struct mf_pbrt_parser *p, int line, struct mf_v3 *pos, size_t nv, uint32_t *idx,
                    size_t nt, struct mf_v3 *normals, const float *uvs)
{
    for (size_t i = 0; i < nv; i++) {
        pos[i] = mf_transform_point(&p->gs.ctm, pos[i]);
        if (!mf_v3_is_finite(pos[i]))
            return mf_pbrt_fail(p, line, "Shape: the transform makes vertex %zu non-finite", i);
    }
    if (normals && mf_loader_normals(&p->gs.ctm, normals, nv) < 0)
        return mf_pbrt_fail(p, line, "Shape: the transform is singular");
    /* Facing the shading normals when the mesh has them, else flipped by
     * ReverseOrientation and by a handedness-swapping transform. */
    mf_loader_orient(pos, nv, idx, nt, normals, p->gs.reverse ^ (det3(&p->gs.ctm) < 0.0));
    int rc;
    size_t before = p->scene->degenerate_dropped;
    struct mf_scene_mesh m = {.positions = pos,
                              .normals = normals,
                              .uvs = uvs,
                              .vertex_count = nv,
                              .indices = idx,
                              .triangle_count = nt};
    /* A powered light's triangles are added one by one, each with its own
     * radiance (without shading attributes: emission does not use them). */
    if (p->gs.has_area && p->gs.area_power > 0.0)
        rc = add_powered_triangles(p, pos, nv, idx, nt);
    else
        rc = mf_scene_add_mesh(p->scene, &m, (uint32_t)p->gs.material, current_emission(p));
    if (rc == MF_EINVAL)
        return mf_pbrt_fail(p, line, "Shape: a vertex index is out of range");
    if (p->scene->degenerate_dropped > before)
        mf_log_warn("%s:%d: %zu zero-area triangles left out", p->file, line,
                    p->scene->degenerate_dropped - before);
    return rc;
}

/* "normal N" and "point2 uv" of a trianglemesh as floats (NULL if absent). */
static int mesh_attributes(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, int line, size_t nv,
                           struct mf_v3 **normals, float **uvs)
{
    struct mf_pbrt_param *N = mf_pbrt_find(ps, "N"), *UV = mf_pbrt_find(ps, "uv");
    if (UV == NULL)
        UV = mf_pbrt_find(ps, "st");
    *normals = NULL;
    *uvs = NULL;
    if (N && N->count != 3 * nv)
        return mf_pbrt_fail(p, line,
                            "Shape \"trianglemesh\": \"normal N\" needs one normal a vertex");
    if (UV && UV->count != 2 * nv)
        return mf_pbrt_fail(p, line,
                            "Shape \"trianglemesh\": \"point2 uv\" needs one pair a vertex");
    if (N && (*normals = malloc(nv * sizeof(**normals))) == NULL)
        return MF_ENOMEM;
    if (UV && (*uvs = malloc(2 * nv * sizeof(**uvs))) == NULL)
        return MF_ENOMEM;
    for (size_t i = 0; N && i < nv; i++)
        (*normals)[i] =
            mf_v3((float)N->nums[3 * i], (float)N->nums[3 * i + 1], (float)N->nums[3 * i + 2]);
    for (size_t i = 0; UV && i < 2 * nv; i++)
        (*uvs)[i] = (float)UV->nums[i];
    return 0;
}

static int shape_trianglemesh(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, int line)
{
    struct mf_pbrt_param *P = mf_pbrt_find(ps, "P"), *I = mf_pbrt_find(ps, "indices");
    if (P == NULL || P->count == 0 || P->count % 3)
        return mf_pbrt_fail(p, line,
                            "Shape \"trianglemesh\": needs \"point3 P\" with 3 numbers a vertex");
    size_t nv = P->count / 3;
    if (I == NULL && nv != 3)
        return mf_pbrt_fail(p, line, "Shape \"trianglemesh\": needs \"integer indices\"");
    size_t nt = I ? I->count / 3 : 1;
    if (I && I->count % 3)
        return mf_pbrt_fail(p, line, "Shape \"trianglemesh\": indices must come in threes");
    struct mf_v3 *normals = NULL;
    float *uvs = NULL;
    int rc = mesh_attributes(p, ps, line, nv, &normals, &uvs);
    struct mf_v3 *pos = malloc(nv * sizeof(*pos));
    uint32_t *idx = malloc(nt * 3 * sizeof(*idx));
    if (rc == 0 && (pos == NULL || idx == NULL))
        rc = MF_ENOMEM;
    for (size_t i = 0; rc == 0 && i < nv; i++)
        pos[i] = mf_v3((float)P->nums[3 * i], (float)P->nums[3 * i + 1], (float)P->nums[3 * i + 2]);
    for (size_t i = 0; rc == 0 && i < 3 * nt; i++) {
        double v = I ? I->nums[i] : (double)i;
        if (!(v >= 0 && v < (double)nv))
            rc = mf_pbrt_fail(p, line, "Shape \"trianglemesh\": index %g out of range", v);
        else
            idx[i] = (uint32_t)v;
    }
    if (rc == 0)
        rc = add_mesh(p, line, pos, nv, idx, nt, normals, uvs);
    free(pos);
    free(idx);
    free(normals);
    free(uvs);
    return rc;
}

static int shape_plymesh(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, int line)
{
    struct mf_pbrt_param *f = mf_pbrt_find(ps, "filename");
    if (f == NULL || f->nstr != 1)
        return mf_pbrt_fail(p, line, "Shape \"plymesh\": needs \"string filename\"");
    if (mf_pbrt_find(ps, "displacement"))
        return mf_pbrt_fail(p, line, "Shape \"plymesh\": displacement is not supported yet");
    char full[4096], why[600];
    if (mf_pbrt_resolve(p, f->strs[0], full, sizeof(full)) < 0)
        return mf_pbrt_fail(
            p, line, "Shape \"plymesh\": \"%.300s\" is not one of the scene's files", f->strs[0]);
    struct mf_mesh m;
    if (mf_mesh_import(&m, full, why, sizeof(why)) < 0)
        return mf_pbrt_fail(p, line, "Shape \"plymesh\": %s", why);
    if (mf_scene_add_file(p->scene, full) < 0) {
        mf_mesh_close(&m);
        return mf_pbrt_fail(p, line, "out of memory");
    }
    int rc = add_mesh(p, line, m.positions, m.vertex_count, m.indices, m.triangle_count, m.normals,
                      m.uvs);
    mf_mesh_close(&m);
    return rc;
}

static int shape_sphere(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, int line)
{
    double r = 1.0, zmin = -1e30, zmax = 1e30, phimax = 360.0, scale;
    int rc;
    if ((rc = mf_pbrt_float(p, ps, "radius", &r)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "zmin", &zmin)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "zmax", &zmax)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "phimax", &phimax)) < 0)
        return rc;
    if (zmin > -r || zmax < r || phimax < 360.0)
        return mf_pbrt_fail(p, line,
                            "Shape \"sphere\": partial spheres (zmin, zmax, phimax) are not "
                            "supported");
    if (!(r > 0.0))
        return mf_pbrt_fail(p, line, "Shape \"sphere\": the radius must be positive");
    if (!mf_transform_uniform_scale(&p->gs.ctm, &scale))
        return mf_pbrt_fail(p, line,
                            "Shape \"sphere\": only rotations, translations and uniform scales");
    if (p->gs.has_area && (p->gs.reverse ^ (det3(&p->gs.ctm) < 0.0)))
        return mf_pbrt_fail(p, line,
                            "Shape \"sphere\": inward-facing sphere lights are not supported");
    struct mf_v3 c = mf_transform_point(&p->gs.ctm, mf_v3(0, 0, 0));
    double radius = r * scale;
    struct mf_emission e = powered(p, 4.0 * M_PI * radius * radius);
    const struct mf_emission *em = current_emission(p);
    if (em && p->gs.area_power > 0.0)
        em = &e;
    rc = mf_scene_add_sphere(p->scene, c, (float)radius, (uint32_t)p->gs.material, em);
    return rc == MF_EINVAL
               ? mf_pbrt_fail(p, line, "Shape \"sphere\": degenerate after the transform")
               : rc;
}

/* A disk (or annulus) in the z = height plane, normal +z, as a fan of
 * DISK_SEGMENTS triangles: its area is short of the circle's by
 * (2 pi / N)^2 / 6 = 2.5e-5 (relative), below any render's noise. UVs are
 * pbrt-v4's: u = phi / phimax, v = (radius - r) / (radius - innerradius). */
#define DISK_SEGMENTS 512

static int shape_disk(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, int line)
{
    double h = 0.0, r = 1.0, ri = 0.0, phimax = 360.0;
    int rc;
    if ((rc = mf_pbrt_float(p, ps, "height", &h)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "radius", &r)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "innerradius", &ri)) < 0 ||
        (rc = mf_pbrt_float(p, ps, "phimax", &phimax)) < 0)
        return rc;
    if (!(r > 0.0) || !(ri >= 0.0) || !(ri < r) || !(phimax > 0.0 && phimax <= 360.0))
        return mf_pbrt_fail(
            p, line, "Shape \"disk\": needs 0 <= innerradius < radius and 0 < phimax <= 360");
    int n = (int)ceil(DISK_SEGMENTS * phimax / 360.0);
    size_t nv = 2 * (size_t)(n + 1), nt = 2 * (size_t)n;
    struct mf_v3 *pos = malloc(nv * sizeof(*pos)), *nrm = malloc(nv * sizeof(*nrm));
    float *uv = malloc(2 * nv * sizeof(*uv));
    uint32_t *idx = malloc(3 * nt * sizeof(*idx));
    rc = pos && nrm && uv && idx ? 0 : MF_ENOMEM;
    for (int i = 0; rc == 0 && i <= n; i++) {
        double phi = phimax * M_PI / 180.0 * i / n;
        for (int k = 0; k < 2; k++) {
            double rr = k == 0 ? r : ri;
            size_t v = 2 * (size_t)i + (size_t)k;
            pos[v] = mf_v3((float)(rr * cos(phi)), (float)(rr * sin(phi)), (float)h);
            nrm[v] = mf_v3(0, 0, 1);
            uv[2 * v] = (float)i / (float)n;
            uv[2 * v + 1] = (float)((r - rr) / (r - ri));
        }
    }
    /* Each segment is a quad between the rims, counter-clockwise seen from
     * +z; for a full disk only its outer half (the inner one has no area). */
    size_t t = 0;
    for (int i = 0; rc == 0 && i < n; i++) {
        uint32_t o0 = (uint32_t)(2 * i), i0 = o0 + 1, o1 = o0 + 2, i1 = o0 + 3;
        uint32_t tri[6] = {o0, o1, i1, o0, i1, i0};
        int count = ri > 0.0 ? 6 : 3;
        for (int k = 0; k < count; k++)
            idx[t++] = tri[k];
    }
    if (rc == 0)
        rc = add_mesh(p, line, pos, nv, idx, t / 3, nrm, uv);
    free(pos);
    free(nrm);
    free(uv);
    free(idx);
    return rc;
}

/* pbrt-v4's "alpha": a constant 1 changes nothing and a constant 0 hides
 * the shape; a texture would need cut-outs. Returns 1 to skip the shape. */
static int shape_alpha(struct mf_pbrt_parser *p, struct mf_pbrt_params *ps, int line)
{
    struct mf_pbrt_param *a = mf_pbrt_find(ps, "alpha");
    if (a == NULL)
        return 0;
    if (strcmp(a->type, "float") == 0 && a->count == 1 && (a->nums[0] == 1.0 || a->nums[0] == 0.0))
        return a->nums[0] == 0.0;
    return mf_pbrt_fail(p, line, "Shape: alpha cut-outs (\"%s alpha\") are not supported yet",
                        a->type);
}

int mf_pbrt_shape(struct mf_pbrt_parser *p, int line)
{
    char type[64];
    struct mf_pbrt_params ps;
    int rc = mf_pbrt_read_typed(p, "Shape", type, sizeof(type), &ps);
    if (rc < 0)
        return rc;
    if ((rc = shape_alpha(p, &ps, line)) != 0) {
        mf_pbrt_params_free(&ps);
        return rc < 0 ? rc : 0;
    }
    if (strcmp(type, "trianglemesh") == 0)
        rc = shape_trianglemesh(p, &ps, line);
    else if (strcmp(type, "plymesh") == 0)
        rc = shape_plymesh(p, &ps, line);
    else if (strcmp(type, "sphere") == 0)
        rc = shape_sphere(p, &ps, line);
    else if (strcmp(type, "disk") == 0)
        rc = shape_disk(p, &ps, line);
    else
        rc = mf_pbrt_fail(
            p, line,
            "Shape \"%s\" is not supported yet (trianglemesh, plymesh, sphere and disk "
            "are)",
            type);
    if (rc == 0)
        mf_pbrt_warn_unused(p, &ps, "Shape");
    mf_pbrt_params_free(&ps);
    return rc;
}

int mf_pbrt_area_light(struct mf_pbrt_parser *p, int line)
{
    char type[64];
    struct mf_pbrt_params ps;
    int rc = mf_pbrt_read_typed(p, "AreaLightSource", type, sizeof(type), &ps);
    if (rc < 0)
        return rc;
    if (strcmp(type, "diffuse") != 0) {
        mf_pbrt_params_free(&ps);
        return mf_pbrt_fail(p, line, "AreaLightSource \"%s\" is not supported yet (\"diffuse\" is)",
                            type);
    }
    struct mf_rgb l = mf_rgb(1, 1, 1);
    double scale = 1.0, power = -1.0;
    int two = 0;
    if (mf_pbrt_find(&ps, "filename"))
        rc = mf_pbrt_fail(p, line, "AreaLightSource: image emission is not supported");
    if (rc == 0 && (rc = mf_pbrt_rgb(p, &ps, "L", &l)) == 0 &&
        (rc = mf_pbrt_float(p, &ps, "scale", &scale)) == 0 &&
        (rc = mf_pbrt_float(p, &ps, "power", &power)) == 0 &&
        (rc = mf_pbrt_bool(p, &ps, "twosided", &two)) == 0)
        mf_pbrt_warn_unused(p, &ps, "AreaLightSource");
    mf_pbrt_params_free(&ps);
    if (rc < 0)
        return rc;
    p->gs.has_area = 1;
    p->gs.area.radiance = mf_rgb_scale(l, (float)scale);
    p->gs.area.two_sided = two;
    p->gs.area_power = power;
    if (!(l.r >= 0 && l.g >= 0 && l.b >= 0 && scale >= 0))
        return mf_pbrt_fail(p, line, "AreaLightSource: radiance must not be negative");
    return 0;
}

/* pbrt-v4 scales every light to 1 nit before "scale", "power" and
 * "illuminance" apply; for an RGB value that normalisation is the colour
 * space's illuminant alone (pbrt-v4 leaves the RGB multiplier as given), so
 * in this RGB renderer an "rgb" value is used as it stands. */
