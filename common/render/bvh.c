#include "render/bvh.h"

#include <embree3/rtcore.h>
#include <float.h>
#include <stdlib.h>
#include <string.h>
#include <x86intrin.h>

#include "base/error.h"
#include "base/log.h"

enum { GEOM_TRIANGLES = 0, GEOM_SPHERES = 1 };

struct mf_bvh {
    RTCDevice device;
    RTCScene scene;
    const struct mf_scene *src;
    unsigned triangle_geom, sphere_geom;
    /* Each triangle's unit geometric normal, computed once here by the
     * expression a hit would otherwise evaluate (so the same bits). */
    struct mf_v3 *tri_n;
};

static void on_embree_error(void *user, enum RTCError code, const char *str)
{
    (void)user;
    mf_log_error("Embree error %d: %s", (int)code, str ? str : "");
}

static int add_triangles(struct mf_bvh *bvh, enum RTCBuildQuality q)
{
    const struct mf_scene *s = bvh->src;
    RTCGeometry g = rtcNewGeometry(bvh->device, RTC_GEOMETRY_TYPE_TRIANGLE);
    if (g == NULL)
        return MF_EEMBREE;
    rtcSetGeometryBuildQuality(g, q);
    /* Embree-allocated buffers carry the padding its SIMD loads need. */
    float *v = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT3,
                                       3 * sizeof(float), s->vertex_count);
    unsigned *idx = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_INDEX, 0, RTC_FORMAT_UINT3,
                                            3 * sizeof(unsigned), s->triangle_count);
    if (v == NULL || idx == NULL) {
        rtcReleaseGeometry(g);
        return MF_EEMBREE;
    }
    for (size_t i = 0; i < s->vertex_count; i++) {
        v[3 * i] = s->positions[i].x;
        v[3 * i + 1] = s->positions[i].y;
        v[3 * i + 2] = s->positions[i].z;
    }
    memcpy(idx, s->indices, 3 * sizeof(unsigned) * s->triangle_count);
    bvh->tri_n = malloc(s->triangle_count * sizeof(*bvh->tri_n));
    if (bvh->tri_n == NULL) {
        rtcReleaseGeometry(g);
        return MF_ENOMEM;
    }
    for (size_t i = 0; i < s->triangle_count; i++) {
        struct mf_v3 a, b, c;
        mf_scene_triangle(s, i, &a, &b, &c);
        bvh->tri_n[i] = mf_v3_normalize(mf_v3_cross(mf_v3_sub(b, a), mf_v3_sub(c, a)));
    }
    rtcCommitGeometry(g);
    bvh->triangle_geom = rtcAttachGeometry(bvh->scene, g);
    rtcReleaseGeometry(g);
    return 0;
}

static int add_spheres(struct mf_bvh *bvh, enum RTCBuildQuality q)
{
    const struct mf_scene *s = bvh->src;
    RTCGeometry g = rtcNewGeometry(bvh->device, RTC_GEOMETRY_TYPE_SPHERE_POINT);
    if (g == NULL)
        return MF_EEMBREE;
    rtcSetGeometryBuildQuality(g, q);
    float *v = rtcSetNewGeometryBuffer(g, RTC_BUFFER_TYPE_VERTEX, 0, RTC_FORMAT_FLOAT4,
                                       4 * sizeof(float), s->sphere_count);
    if (v == NULL) {
        rtcReleaseGeometry(g);
        return MF_EEMBREE;
    }
    for (size_t i = 0; i < s->sphere_count; i++) {
        v[4 * i] = s->spheres[i].center.x;
        v[4 * i + 1] = s->spheres[i].center.y;
        v[4 * i + 2] = s->spheres[i].center.z;
        v[4 * i + 3] = s->spheres[i].radius;
    }
    rtcCommitGeometry(g);
    bvh->sphere_geom = rtcAttachGeometry(bvh->scene, g);
    rtcReleaseGeometry(g);
    return 0;
}

int mf_bvh_create(struct mf_bvh **out, const struct mf_scene *scene, enum mf_bvh_quality quality)
{
    static const enum RTCBuildQuality qualities[] = {
        RTC_BUILD_QUALITY_LOW, RTC_BUILD_QUALITY_MEDIUM, RTC_BUILD_QUALITY_HIGH};
    int rc = MF_EEMBREE;
    struct mf_bvh *bvh = calloc(1, sizeof(*bvh));
    if (bvh == NULL)
        return MF_ENOMEM;
    bvh->src = scene;
    bvh->triangle_geom = bvh->sphere_geom = RTC_INVALID_GEOMETRY_ID;
    bvh->device = rtcNewDevice(NULL);
    if (bvh->device == NULL)
        goto fail_device;
    rtcSetDeviceErrorFunction(bvh->device, on_embree_error, NULL);
    bvh->scene = rtcNewScene(bvh->device);
    if (bvh->scene == NULL)
        goto fail_scene;
    rtcSetSceneBuildQuality(bvh->scene, qualities[quality]);
    if (scene->triangle_count > 0 && (rc = add_triangles(bvh, qualities[quality])) < 0)
        goto fail_geometry;
    if (scene->sphere_count > 0 && (rc = add_spheres(bvh, qualities[quality])) < 0)
        goto fail_geometry;
    rtcCommitScene(bvh->scene);
    if (rtcGetDeviceError(bvh->device) != RTC_ERROR_NONE) {
        rc = MF_EEMBREE;
        goto fail_geometry;
    }
    *out = bvh;
    return 0;
fail_geometry:
    free(bvh->tri_n);
    rtcReleaseScene(bvh->scene);
fail_scene:
    rtcReleaseDevice(bvh->device);
fail_device:
    free(bvh);
    return rc;
}

void mf_bvh_destroy(struct mf_bvh *bvh)
{
    if (bvh == NULL)
        return;
    rtcReleaseScene(bvh->scene);
    rtcReleaseDevice(bvh->device);
    free(bvh->tri_n);
    free(bvh);
}

uint64_t mf_bvh_ticks(void)
{
    return __rdtsc();
}

static void init_ray(struct RTCRay *r, const struct mf_v3 *o, const struct mf_v3 *d, float tmax)
{
    r->org_x = o->x;
    r->org_y = o->y;
    r->org_z = o->z;
    r->dir_x = d->x;
    r->dir_y = d->y;
    r->dir_z = d->z;
    r->tnear = 0.0f;
    r->tfar = tmax;
    r->time = 0.0f;
    r->mask = 0xffffffffu;
    r->id = 0;
    r->flags = 0;
}

/* Interpolates the triangle's vertex normals and UVs at barycentrics
 * (w, u, v). The shading normal is put on the geometric normal's side: the
 * loaders already wind each triangle to face its vertex normals (pbrt-v4's
 * rule), so this only matters where a triangle's own normals disagree. */
static void shading_attributes(const struct mf_scene *s, unsigned prim, float w, float u, float v,
                               struct mf_hit *hit)
{
    const uint32_t *t = s->indices + 3 * prim;
    uint8_t flags = s->tri_flags ? s->tri_flags[prim] : 0;
    hit->ns = hit->n;
    if (flags & MF_TRI_NORMALS) {
        struct mf_v3 n =
            mf_v3_add(mf_v3_add(mf_v3_scale(s->normals[t[0]], w), mf_v3_scale(s->normals[t[1]], u)),
                      mf_v3_scale(s->normals[t[2]], v));
        float len = mf_v3_length(n);
        if (len > 0.0f && isfinite(len)) {
            n = mf_v3_scale(n, 1.0f / len);
            hit->ns = mf_v3_dot(n, hit->n) < 0.0f ? mf_v3_neg(n) : n;
        }
    }
    if (!s->materials[hit->material].textured) {
        /* Nothing looks them up (render/surface.c). */
        hit->u = hit->v = 0.0f;
    } else if (flags & MF_TRI_UV) {
        const float *a = s->uvs + 2 * t[0], *b = s->uvs + 2 * t[1], *c = s->uvs + 2 * t[2];
        hit->u = w * a[0] + u * b[0] + v * c[0];
        hit->v = w * a[1] + u * b[1] + v * c[1];
    } else {
        /* pbrt's default corners (0,0), (1,0), (1,1). */
        hit->u = u + v;
        hit->v = v;
    }
}

/* Recomputes the hit point from the primitive rather than o + t d, so its
 * error is bounded by the primitive's own coordinates. */
static void fill_triangle_hit(const struct mf_bvh *bvh, unsigned prim, float u, float v,
                              struct mf_hit *hit)
{
    const struct mf_scene *s = bvh->src;
    struct mf_v3 a, b, c;
    mf_scene_triangle(s, prim, &a, &b, &c);
    float w = 1.0f - u - v;
    struct mf_v3 pa = mf_v3_scale(a, w), pb = mf_v3_scale(b, u), pc = mf_v3_scale(c, v);
    hit->p = mf_v3_add(mf_v3_add(pa, pb), pc);
    struct mf_v3 mag = mf_v3_add(mf_v3_add(mf_v3_abs(pa), mf_v3_abs(pb)), mf_v3_abs(pc));
    hit->err = 32.0f * FLT_EPSILON * mf_v3_max_component(mag);
    hit->n = bvh->tri_n[prim];
    hit->material = s->tri_material[prim];
    hit->light = s->tri_light[prim];
    hit->prim = prim;
    hit->sphere = 0;
    shading_attributes(s, prim, w, u, v, hit);
}

/* Reprojects onto the sphere so that the point's error is a few ulps of the
 * centre and radius, independent of how far the ray travelled. */
static void fill_sphere_hit(const struct mf_scene *s, unsigned prim, struct mf_v3 p,
                            struct mf_hit *hit)
{
    const struct mf_sphere *sp = &s->spheres[prim];
    struct mf_v3 n = mf_v3_normalize(mf_v3_sub(p, sp->center));
    hit->p = mf_v3_add(sp->center, mf_v3_scale(n, sp->radius));
    hit->n = n;
    hit->err = 32.0f * FLT_EPSILON * (mf_v3_max_component(mf_v3_abs(sp->center)) + sp->radius);
    hit->material = sp->material;
    hit->light = sp->light;
    hit->ns = n;
    hit->prim = prim;
    hit->sphere = 1;
    if (!s->materials[hit->material].textured) {
        hit->u = hit->v = 0.0f;
        return;
    }
    /* pbrt's sphere parameterisation, about the world's z axis. */
    float phi = atan2f(n.y, n.x);
    if (phi < 0.0f)
        phi += 2.0f * MF_PI;
    hit->u = phi / (2.0f * MF_PI);
    hit->v = 1.0f - acosf(fminf(1.0f, fmaxf(-1.0f, n.z))) / MF_PI;
}

int mf_bvh_intersect_at(const struct mf_bvh *bvh, const struct mf_v3 *o, const struct mf_v3 *d,
                        float tmax, struct mf_hit *hit, struct mf_trace_stats *stats)
{
    struct RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    struct RTCRayHit rh;
    init_ray(&rh.ray, o, d, tmax);
    rh.hit.geomID = RTC_INVALID_GEOMETRY_ID;
    rh.hit.instID[0] = RTC_INVALID_GEOMETRY_ID;
    stats->rays++;
    if (stats->profile) {
        uint64_t t0 = __rdtsc();
        rtcIntersect1(bvh->scene, &ctx, &rh);
        stats->embree_ticks += __rdtsc() - t0;
    } else {
        rtcIntersect1(bvh->scene, &ctx, &rh);
    }
    if (rh.hit.geomID == RTC_INVALID_GEOMETRY_ID)
        return 0;
    hit->t = rh.ray.tfar;
    if (rh.hit.geomID == bvh->triangle_geom) {
        fill_triangle_hit(bvh, rh.hit.primID, rh.hit.u, rh.hit.v, hit);
    } else {
        struct mf_v3 p = mf_v3_add(*o, mf_v3_scale(*d, rh.ray.tfar));
        fill_sphere_hit(bvh->src, rh.hit.primID, p, hit);
    }
    return 1;
}

int mf_bvh_occluded_at(const struct mf_bvh *bvh, const struct mf_v3 *o, const struct mf_v3 *d,
                       float tmax, struct mf_trace_stats *stats)
{
    struct RTCIntersectContext ctx;
    rtcInitIntersectContext(&ctx);
    struct RTCRay r;
    init_ray(&r, o, d, tmax);
    stats->rays++;
    if (stats->profile) {
        uint64_t t0 = __rdtsc();
        rtcOccluded1(bvh->scene, &ctx, &r);
        stats->embree_ticks += __rdtsc() - t0;
    } else {
        rtcOccluded1(bvh->scene, &ctx, &r);
    }
    /* Embree marks an occluded ray by setting tfar to -inf. */
    return r.tfar < 0.0f;
}
